"""Choose a STOW weights file's tracker settings on a validation set, and write them into the file.

The paper's delta_score 0.6 and delta_match 0.2 were chosen for its network; a smaller network,
trained for fewer steps, is less sure of its objects, and its best thresholds differ. This script
decodes every validation video once, then associates the tokens under each (delta_score,
delta_match, similarity rule, overlap weight, colour weight) of a grid and scores the tracks with
the video AP of `stow eval`. The rule and the weights default to the file's own, so only the
thresholds are swept unless `--similarities`, `--overlaps` or `--colours` name more. The validation set must not be the test
set the figures are reported on: use another seed, e.g.

    stow generate --scene tabletop --split test --sequences 50 --seed 200 --out VAL
    python benchmarks/tune_tracker.py --weights W --data VAL --write W

`--write` stores the best settings (by video AP50, then AP) in the file's tracker settings, which
`stow track` uses unless told otherwise; the network's tensors are copied unchanged.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import asdict, replace
from pathlib import Path

from safetensors.torch import load_file, save_file
from tqdm import tqdm

from stow.config import SIMILARITIES, reachable_similarity
from stow.data import ytvis
from stow.eval.inputs import load_inputs
from stow.eval.vis_ap import ap_figures, match_tracks
from stow.fileio import atomic_write
from stow.methods import load_tracker
from stow.track.run import read_video, results_entries
from stow.track.tracker import associate, frame_tokens
from stow.weights import read_metadata, tracker_settings

SWEPT = ("delta_score", "delta_match", "similarity", "overlap_weight", "colour_weight")  # what a grid point holds


def sweep(weights: Path, data: Path, scores: list[float], matches: list[float], similarities: list[str],
          overlaps: list[float], colours: list[float]) -> dict[tuple, dict]:
    """Video AP figures for every grid point (the SWEPT settings) on the dataset, but those whose
    delta_match no token can reach (at least 1 + overlap weight + colour weight): with them every
    token would start a new track."""
    tracker = load_tracker(weights)  # with the file's own window
    gt = ytvis.load(data / "annotations.json")
    videos = []
    for video in tqdm(gt["videos"], desc="decoding", unit="video"):
        images, depths = read_video(data, video, tracker.model.cfg.in_channels)
        # the colour term reads the frames again for each delta_score: kept only then (200 x 15 at 320x240: 0.7 GB)
        videos.append((video["id"], images if any(colours) else [None] * len(images),
                       [im.shape[:2] for im in images], list(tracker.decoded_frames(images, depths))))
    figures = {}
    for delta_score in tqdm(scores, desc="delta_score"):
        tokens = {vid: [frame_tokens(final, t, shape, delta_score, k, tracker.settings.mask_threshold,
                                     footprints=any(overlaps), image=image)
                        for k, ((final, t), shape, image)
                        in enumerate(zip(frames, shapes, images))] for vid, images, shapes, frames in videos}
        for point in itertools.product([delta_score], matches, similarities, overlaps, colours):
            settings = replace(tracker.settings, **dict(zip(SWEPT, point)))
            if settings.delta_match >= reachable_similarity(settings):
                continue  # no token could join a trajectory: refused by check_tracker, left out of the table
            results = [entry for vid, *_ in videos
                       for entry in results_entries(associate(tokens[vid], settings), vid)]
            figures[point] = ap_figures(match_tracks(load_inputs(gt, results)))
    if not figures:
        raise ValueError("every grid point's delta_match is at least 1 + overlap weight + colour weight, "
                         "which no token reaches: give smaller --matches")
    return figures


def write_settings(weights: Path, out: Path, point: tuple, chosen_on: str) -> None:
    """A copy of `weights` whose tracker settings hold the chosen grid point, and the name of the
    dataset it was chosen on."""
    metadata = read_metadata(weights)
    settings = replace(tracker_settings(weights), **dict(zip(SWEPT, point)))
    metadata.update(tracker=json.dumps(asdict(settings)), tracker_chosen_on=chosen_on)
    tensors = load_file(str(weights))
    atomic_write(out, lambda tmp: save_file(tensors, tmp, metadata=metadata))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True, help="a validation dataset (not the test set)")
    parser.add_argument("--scores", type=float, nargs="+", default=[0.5, 0.6, 0.7, 0.8, 0.9])
    parser.add_argument("--matches", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    parser.add_argument("--similarities", nargs="+", choices=SIMILARITIES, help="default: the file's rule")
    parser.add_argument("--overlaps", type=float, nargs="+", help="overlap weights (default: the file's)")
    parser.add_argument("--colours", type=float, nargs="+", help="colour weights (default: the file's)")
    parser.add_argument("--write", type=Path, help="write the weights with the best settings here (may be --weights)")
    args = parser.parse_args()
    own = tracker_settings(args.weights)
    figures = sweep(args.weights, args.data, args.scores, args.matches, args.similarities or [own.similarity],
                    args.overlaps or [own.overlap_weight], args.colours or [own.colour_weight])
    print("delta_score delta_match similarity overlap_weight colour_weight  video AP50  video AP")
    for (delta_score, delta_match, similarity, overlap, colour), f in sorted(figures.items()):
        print(f"{delta_score:11.2f} {delta_match:11.2f} {similarity:>10} {overlap:14.2f} {colour:13.2f} "
              f"{100 * f['AP50']:11.1f} {100 * f['AP']:9.1f}")
    best = max(figures, key=lambda key: (figures[key]["AP50"], figures[key]["AP"]))
    print("best: " + ", ".join(f"{name} {value}" for name, value in zip(SWEPT, best))
          + f" (video AP50 {100 * figures[best]['AP50']:.1f}, AP {100 * figures[best]['AP']:.1f})")
    if args.write:
        write_settings(args.weights, args.write, best, chosen_on=args.data.resolve().name)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
