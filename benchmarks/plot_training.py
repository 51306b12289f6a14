"""Loss curves of a training run: every loss term of log.csv (moving average) and of val.csv.

    python benchmarks/plot_training.py runs/cpu-tabletop --out docs/images/training-cpu-tabletop.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

TERMS = ("class", "mask", "dice", "contrastive", "softmax", "total")


def read(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]} if rows else {}


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(values)))
    return np.convolve(values, np.ones(window) / window, mode="valid")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--window", type=int, default=50, help="moving-average width, in logged rows")
    args = parser.parse_args()
    train = read(args.run / "log.csv")
    val = read(args.run / "val.csv") if (args.run / "val.csv").exists() else {}
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), constrained_layout=True)
    for ax, term in zip(axes.ravel(), TERMS):
        y = smooth(train[term], args.window)
        ax.plot(train["iteration"][len(train["iteration"]) - len(y):], y, label="train (moving average)")
        if val:
            ax.plot(val["iteration"], val[term], "o-", label="held-out")
        ax.set_title(term)
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle(f"{args.run}: loss terms (unweighted; class/mask/dice summed over decoder blocks)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
