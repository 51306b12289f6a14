"""Track a test dataset with one or more weights files, score them, and draw one tracked sequence.

    python benchmarks/evaluate_weights.py --weights src/stow/pretrained/tabletop-cpu.safetensors \
        --data data/tabletop-test --sheet docs/images/tabletop-tracked.png
    python benchmarks/evaluate_weights.py --weights A.safetensors B.safetensors --data data/test-200 --blocks 50

Prints the video AP / image AP / HOTA table of `stow eval` and the tracking time per sequence
(median over the dataset's videos) for each file. `--blocks N` also scores each run of N
consecutive videos on its own (on one kind of CPU, the first block of a larger set generated
with the same seed is the smaller set), and with two or more files the paired difference of each
file from the first, block by block, with its mean and standard error: files a few points apart
are ranked only as well as the blocks agree.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from stow.config import SIMILARITIES
from stow.data import ytvis
from stow.eval.evaluate import evaluate, format_table, percent
from stow.methods import load_tracker
from stow.track.run import read_video, results_entries
from stow.viz import save_png, tracks_sheet

BLOCK_FIGURES = (("video AP", "video", "AP"), ("AP50", "video", "AP50"), ("image AP", "image", "AP"),
                 ("HOTA", "tracking", "HOTA"))


def track_all(weights: Path, gt: dict, data: Path, similarity: str | None, sheet: Path | None) -> list:
    """YouTube-VIS results of one weights file over every video of `gt`."""
    tracker = load_tracker(weights, **({"similarity": similarity} if similarity else {}))
    results, seconds = [], []
    for k, video in enumerate(gt["videos"]):
        images, depths = read_video(data, video, tracker.model.cfg.in_channels)
        start = time.perf_counter()
        tracks = tracker.track(images, depths)
        seconds.append(time.perf_counter() - start)
        results += results_entries(tracks, video["id"])
        if k == 0 and sheet:
            save_png(sheet, tracks_sheet(images, tracks))
    print(f"# {weights} on {data}: {len(gt['videos'])} videos, similarity={tracker.settings.similarity}, "
          f"overlap_weight={tracker.settings.overlap_weight}, colour_weight={tracker.settings.colour_weight}")
    print(f"# tracking: median {statistics.median(seconds):.2f} s per {gt['videos'][0]['length']}-frame sequence")
    return results


def block_figures(gt: dict, results: list, size: int) -> list[dict]:
    """The BLOCK_FIGURES of each run of `size` consecutive videos (a last, shorter run is left out)."""
    blocks = []
    for start in range(0, len(gt["videos"]) - size + 1, size):
        videos = gt["videos"][start:start + size]
        ids = {video["id"] for video in videos}
        metrics = evaluate(ytvis.videos_subset(gt, videos), [r for r in results if r["video_id"] in ids])
        blocks.append({name: metrics[group][key] for name, group, key in BLOCK_FIGURES})
    return blocks


def print_blocks(label: str, blocks: list[dict]) -> None:
    print(f"# {label}: " + " | ".join(name for name, _, _ in BLOCK_FIGURES) + ", block by block")
    for k, figures in enumerate(blocks):
        print(f"block {k}: " + " | ".join(percent(figures[name]) for name, _, _ in BLOCK_FIGURES))


def print_differences(label: str, blocks: list[dict], first: list[dict]) -> None:
    """Each figure's block-by-block difference from the first file's, its mean and standard error
    (over the blocks where both are defined: an undefined figure is negative)."""
    print(f"# {label} minus the first file, in points, block by block; mean (standard error)")
    for name, _, _ in BLOCK_FIGURES:
        diffs = [100 * (mine[name] - theirs[name]) for mine, theirs in zip(blocks, first)
                 if mine[name] >= 0 and theirs[name] >= 0]
        if not diffs:
            print(f"{name}: undefined in every block")
            continue
        std_error = statistics.stdev(diffs) / len(diffs) ** 0.5 if len(diffs) > 1 else float("nan")
        print(f"{name}: " + " ".join(f"{d:+.1f}" for d in diffs)
              + f"; mean {statistics.mean(diffs):+.1f} ({std_error:.1f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, nargs="+", required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--sheet", type=Path, help="draw the first video's tracks here (one weights file only)")
    parser.add_argument("--similarity", choices=SIMILARITIES, help="default: the weights' tracker setting")
    parser.add_argument("--blocks", type=int, metavar="N", help="also score each run of N consecutive videos")
    args = parser.parse_args()
    if args.sheet and len(args.weights) > 1:
        parser.error("--sheet draws one file's tracks: give one --weights file with it")
    gt = ytvis.load(args.data / "annotations.json")
    if args.blocks is not None and not 0 < args.blocks <= len(gt["videos"]):
        parser.error(f"--blocks must be between 1 and the dataset's {len(gt['videos'])} videos")
    first = None
    for weights in args.weights:
        results = track_all(weights, gt, args.data, args.similarity, args.sheet)
        print(format_table(evaluate(gt, results)))
        if args.blocks:
            blocks = block_figures(gt, results, args.blocks)
            print_blocks(weights.name, blocks)
            if first is None:
                first = blocks
            else:
                print_differences(weights.name, blocks, first)


if __name__ == "__main__":
    main()
