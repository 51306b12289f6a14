"""Seconds per training iteration of `stow train` (the real loop: data loading, forward, losses,
backward, optimiser), and the loss terms it logs, for this source tree and optionally others.

Each repeat runs `train()` in a fresh subprocess per tree, interleaved (tree A, tree B, tree A, ...),
so a comparison sees the same machine load; the first `--warmup` iterations are not timed. Each tree
trains with its own copy of `--config` (the path is read relative to the tree's checkout). With
`--compare SRC`, the losses logged by the two trees at the same seed are compared term by term:
a speed-up that keeps the maths must give the same numbers up to float rounding.

    python benchmarks/train_speed.py [--config configs/cpu-tabletop.yaml] [--iterations 40] [--repeats 3]
        [--compare /path/to/old/checkout/src] [--this key=value] [--data DIR] [key=value ...]

Positional overrides apply to every tree, `--this` ones to this tree only (e.g. a key the other
tree does not have).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE_SRC = Path(__file__).resolve().parents[1] / "src"


def worker(args: argparse.Namespace) -> None:
    """Train `--iterations` iterations and print seconds per iteration after the warm-up, and the log."""
    from stow.config import load_config
    try:  # stow.methods has it since the method registry; older trees under --compare do not
        from stow.methods import train
    except ImportError:
        from stow.train.loop import train

    out = Path(args.out)
    overrides = [f"train.data={args.data}", "train.val_data=null", f"train.out={out}",
                 f"train.iterations={args.iterations}", "train.log_every=1", f"train.checkpoint_every={10**9}",
                 *args.overrides]
    cfg = load_config(args.config, overrides)
    train(cfg, progress=False)
    with open(out / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    seconds = {int(r["iteration"]): float(r["seconds"]) for r in rows}
    timed = (seconds[args.iterations] - seconds[args.warmup]) / (args.iterations - args.warmup)
    print(json.dumps({"seconds_per_iteration": timed, "log": rows, "config": cfg.to_dict()}))


def run_tree(src: Path, args: argparse.Namespace, data: Path, tmp: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    overrides = args.overrides + (args.this if src == HERE_SRC else [])
    command = [sys.executable, __file__, "--worker", "--out", str(tmp / "run"), "--data", str(data), "--config",
               str(src.parent / args.config), "--iterations", str(args.iterations), "--warmup", str(args.warmup),
               *overrides]
    subprocess.run(["rm", "-rf", str(tmp / "run")], check=True)
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"training with {src} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def largest_difference(a: list[dict], b: list[dict]) -> tuple[float, str]:
    """Largest relative difference of any logged loss term at any iteration, and its name."""
    worst, name = 0.0, ""
    for row_a, row_b in zip(a, b):
        for key in row_a.keys() - {"iteration", "seconds", "lr"}:
            x, y = float(row_a[key]), float(row_b[key])
            difference = abs(x - y) / max(abs(x), 1e-3)
            if difference > worst:
                worst, name = difference, f"{key} at iteration {row_a['iteration']}"
    return worst, name


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Keys whose values differ between two resolved configs (keys only one has included)."""
    keys = sorted(a.keys() | b.keys())
    out = []
    for key in keys:
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) and isinstance(y, dict):
            out += config_differences(x, y, f"{prefix}{key}.")
        elif x != y and key != "out":
            out.append(f"{prefix}{key}: {x} / {y}")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/cpu-tabletop.yaml")
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--compare", type=Path, help="another tree's src folder (e.g. a worktree of an older commit)")
    parser.add_argument("--this", action="append", default=[], metavar="KEY=VALUE", help="an override for this tree only (repeatable)")
    parser.add_argument("--data", type=Path, help="training data (default: 8 fresh tabletop sequences)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("overrides", nargs="*", help="config overrides for every tree, e.g. train.frames=2")
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    trees = [HERE_SRC] + ([args.compare.resolve()] if args.compare else [])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = args.data
        if data is None:
            from stow.sim.generate import GenerateConfig, generate

            data = tmp / "data"
            generate(GenerateConfig(scene="tabletop", split="train", sequences=8, frames=15, seed=0), data,
                     progress=False)
        results: dict[Path, list[dict]] = {tree: [] for tree in trees}
        for _ in range(args.repeats):
            for tree in trees:
                results[tree].append(run_tree(tree, args, data, tmp))
    import torch

    print(f"# {args.config} {' '.join(args.overrides)} (this tree also: {' '.join(args.this) or 'nothing'}); "
          f"{args.iterations - args.warmup} timed iterations, median of {args.repeats} runs; "
          f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| source | s / iteration (median) | it/s | runs (s / iteration) |")
    print("|---|---|---|---|")
    for tree, runs in results.items():
        times = [r["seconds_per_iteration"] for r in runs]
        median = statistics.median(times)
        print(f"| {tree} | {median:.3f} | {1 / median:.2f} | {', '.join(f'{t:.3f}' for t in times)} |")
    if args.compare:
        differences = config_differences(results[trees[0]][0]["config"], results[trees[1]][0]["config"])
        print(f"resolved configs differ in: {'; '.join(differences) or 'nothing'}")
        worst, where = largest_difference(results[trees[0]][0]["log"], results[trees[1]][0]["log"])
        print(f"largest relative difference of a logged loss term between the trees: {worst:.2e} ({where})")


if __name__ == "__main__":
    main()
