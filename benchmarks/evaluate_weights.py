"""Track a test dataset with a weights file, score it, and draw one tracked sequence.

    python benchmarks/evaluate_weights.py --weights src/stow/pretrained/tabletop-cpu.safetensors \
        --data data/tabletop-test --sheet docs/images/tabletop-tracked.png

Prints the video AP / image AP / HOTA table of `stow eval` and the tracking time per sequence
(median over the dataset's videos).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from stow.data import ytvis
from stow.eval.evaluate import evaluate, format_table
from stow.methods import load_tracker
from stow.track.run import read_video, results_entries
from stow.viz import save_png, tracks_sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--sheet", type=Path, help="draw the first video's tracks here")
    parser.add_argument("--similarity", choices=["max", "latest"], help="default: the weights' tracker setting")
    args = parser.parse_args()
    tracker = load_tracker(args.weights, **({"similarity": args.similarity} if args.similarity else {}))
    gt = ytvis.load(args.data / "annotations.json")
    results, seconds = [], []
    for k, video in enumerate(gt["videos"]):
        images, depths = read_video(args.data, video, tracker.model.cfg.in_channels)
        start = time.perf_counter()
        tracks = tracker.track(images, depths)
        seconds.append(time.perf_counter() - start)
        results += results_entries(tracks, video["id"])
        if k == 0 and args.sheet:
            save_png(args.sheet, tracks_sheet(images, tracks))
    print(f"# {args.weights} on {args.data}: {len(gt['videos'])} videos, similarity={tracker.settings.similarity}")
    print(f"# tracking: median {statistics.median(seconds):.2f} s per {gt['videos'][0]['length']}-frame sequence")
    print(format_table(evaluate(gt, results)))


if __name__ == "__main__":
    main()
