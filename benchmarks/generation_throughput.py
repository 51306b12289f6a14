"""Generation throughput of `stow generate`: frames per second by scene, frame size and workers.

Each setting makes the same dataset several times from scratch (a fresh folder each run) and the
median is reported, since speeds on a shared machine are noisy. Run:

    python benchmarks/generation_throughput.py [--sequences 4] [--repeats 3] [--looks realistic plain] [--sizes 320x240 640x480]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import tempfile
import time
from pathlib import Path

from stow.sim.generate import GenerateConfig, generate


def measure(scene: str, size: tuple[int, int], workers: int, sequences: int, repeats: int,
            look: str = "realistic") -> list[float]:
    frames = 15 if scene == "tabletop" else 5
    cfg = GenerateConfig(scene=scene, sequences=sequences, frames=frames, width=size[0], height=size[1], seed=0,
                         look=look)
    rates = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            generate(cfg, Path(tmp), workers=workers, progress=False)
            rates.append(sequences * frames / (time.perf_counter() - start))
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--looks", nargs="+", default=["realistic"], choices=["realistic", "plain"])
    parser.add_argument("--sizes", nargs="+", default=["320x240", "640x480"])
    args = parser.parse_args()
    print(f"# machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    print(f"# {args.sequences} sequences per run (tabletop 15 frames, shelf 5), median of {args.repeats} runs")
    print("| scene | size | workers | look | frames/s (median) | runs |")
    print("|---|---|---|---|---|---|")
    for scene in ("tabletop", "shelf"):
        for size in args.sizes:
            width, height = (int(v) for v in size.split("x"))
            for workers in (1, 2):
                for look in args.looks:
                    rates = measure(scene, (width, height), workers, args.sequences, args.repeats, look)
                    runs = ", ".join(f"{r:.1f}" for r in rates)
                    print(f"| {scene} | {size} | {workers} | {look} | {statistics.median(rates):.1f} | {runs} |",
                          flush=True)


if __name__ == "__main__":
    main()
