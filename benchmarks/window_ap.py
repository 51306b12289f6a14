"""Video AP of the trackers against the multi-frame attention window: offline (`STOWTracker`, clips of
`window` frames) and online (`TrackingSession`, the `window` most recent frames), each window
against full-sequence attention (a window as long as the longest sequence).

Writes one YouTube-VIS results file per tracker and window into --out and scores each with
`stow eval`'s metrics; `stow eval --gt DATA/annotations.json --results OUT/<name>/results.json`
gives the same figures (with `--videos N`, `--gt OUT/annotations.json`: those N videos' annotations).

    python benchmarks/window_ap.py --data /tmp/trk/tabletop-test --windows 2 4 8 [--weights W] [--modes offline] [--out /tmp/trk/window-ap]
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from stow.data import ytvis
from stow.eval.evaluate import evaluate
from stow.methods import load_tracker
from stow.track.run import read_video, results_entries
from stow.track.tracker import TrackingSession
from stow.track.tracks import Track

HERE = Path(__file__).resolve().parents[1]


def online_tracks(session: TrackingSession, images: list) -> list[Track]:
    """What a robot gets from a session, frame by frame, as tracks (score = mean over the frames seen, as offline)."""
    masks, scores = {}, {}
    for t, image in enumerate(images):
        for seen in session.step(image):
            masks.setdefault(seen.id, [None] * len(images))[t] = seen.mask
            scores.setdefault(seen.id, []).append(seen.score)
    return [Track(id=i, score=statistics.mean(scores[i]), masks=masks[i]) for i in sorted(masks)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a test set folder (YouTube-VIS)")
    parser.add_argument("--weights", type=Path, default=HERE / "src/stow/pretrained/tabletop-cpu.safetensors")
    parser.add_argument("--windows", type=int, nargs="+", default=[2, 4, 8])
    parser.add_argument("--modes", nargs="+", choices=["offline", "online"], default=["offline", "online"])
    parser.add_argument("--out", type=Path, default=Path("/tmp/stow-window-ap"))
    parser.add_argument("--videos", type=int, metavar="N",
                        help="only the first N videos (on one kind of CPU, those of a larger set made with the same seed "
                             "are the smaller set)")
    args = parser.parse_args()
    data = ytvis.load(args.data / "annotations.json")
    if args.videos is not None:
        if not 0 < args.videos <= len(data["videos"]):
            parser.error(f"--videos must be between 1 and the dataset's {len(data['videos'])} videos")
        data = ytvis.videos_subset(data, data["videos"][:args.videos])
        args.out.mkdir(parents=True, exist_ok=True)
        ytvis.write_json_atomic(args.out / "annotations.json", data)
    full = max(video["length"] for video in data["videos"])
    print(f"# {args.weights.name} on {args.data} ({len(data['videos'])} videos, up to {full} frames); "
          f"window {full} = full-sequence attention")
    print("| tracker | window | video AP | AP50 | AP75 | HOTA | IDF1 | IDSW |")
    print("|---|---|---|---|---|---|---|---|")
    for mode in args.modes:
        for window in sorted(set(args.windows) | {full}, reverse=True):
            tracker = load_tracker(args.weights, window=window)
            results = []
            for video in data["videos"]:
                images, depths = read_video(args.data, video, tracker.model.cfg.in_channels)
                if mode == "offline":
                    tracks = tracker.track(images, depths)
                else:
                    tracks = online_tracks(TrackingSession(tracker.model, tracker.input_size, tracker.settings), images)
                results += results_entries(tracks, video["id"])
            path = args.out / f"{mode}-{window}" / "results.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            ytvis.write_json_atomic(path, results)
            m = evaluate(data, path)
            print(f"| {mode} | {window}{' (full)' if window == full else ''} | {100 * m['video']['AP']:.1f} | "
                  f"{100 * m['video']['AP50']:.1f} | {100 * m['video']['AP75']:.1f} | {100 * m['tracking']['HOTA']:.1f} | "
                  f"{100 * m['tracking']['IDF1']:.1f} | {m['tracking']['IDSW']} |", flush=True)


if __name__ == "__main__":
    main()
