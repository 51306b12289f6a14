"""How many video AP points a weights file's association loses: its tokens associated by an oracle.

    python benchmarks/association_oracle.py --weights W --data VAL

Decodes every video once, keeps each frame's tokens as the tracker does (the file's delta_score
and mask read-out), then scores two associations of the same tokens with the video AP of `stow
eval`: the file's own tracker settings, and an oracle that puts each token in the trajectory of
the ground-truth object its mask overlaps most (IoU at least 0.5) and leaves every other token on a
trajectory of its own. The gap between the two is what association loses; what remains under the
oracle is segmentation's share.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stow.data import ytvis
from stow.eval.inputs import load_inputs
from stow.eval.vis_ap import ap_figures, match_tracks
from stow.methods import load_tracker
from stow.track.associator import Associator, Token, Trajectory
from stow.track.run import read_video, results_entries
from stow.track.tracker import associate, associated_tracks, settings_tokens
from stow.track.tracks import Track

MIN_IOU = 0.5


def truth_masks(gt: dict, video_id: int) -> dict[int, list[np.ndarray | None]]:
    """Each ground-truth object's mask per frame (None where it is not seen)."""
    return {a["id"]: [ytvis.decode_mask(rle).astype(bool) if rle else None for rle in a["segmentations"]]
            for a in gt["annotations"] if a["video_id"] == video_id}


def oracle_tracks(tokens_per_frame: list[list[Token]], truth: dict[int, list]) -> list[Track]:
    """The tokens associated by their overlap with the ground truth. A frame's masks are exclusive, so
    no two of its tokens reach IoU 0.5 with one object (each would need more than half of it)."""
    groups: dict[int, list[Token]] = {}
    alone: list[list[Token]] = []
    for t, tokens in enumerate(tokens_per_frame):
        for token in tokens:
            ious = {oid: (masks[t] & token.payload).sum() / max(1, (masks[t] | token.payload).sum())
                    for oid, masks in truth.items() if masks[t] is not None}
            oid = max(ious, key=ious.get, default=None)
            if oid is None or ious[oid] < MIN_IOU or any(m.frame == t for m in groups.get(oid, [])):
                alone.append([token])
            else:
                groups.setdefault(oid, []).append(token)
    associator = Associator()
    associator.trajectories = [Trajectory(id=k + 1, members=members)
                               for k, members in enumerate(list(groups.values()) + alone)]
    return associated_tracks(associator, len(tokens_per_frame))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True)
    args = parser.parse_args()
    tracker = load_tracker(args.weights)
    settings = tracker.settings
    gt = ytvis.load(args.data / "annotations.json")
    own, oracle = [], []
    for video in tqdm(gt["videos"], desc="tracking", unit="video"):
        images, depths = read_video(args.data, video, tracker.model.cfg.in_channels)
        tokens = [settings_tokens(final, t, images[k], k, settings)
                  for k, (final, t) in enumerate(tracker.decoded_frames(images, depths))]
        own += results_entries(associate(tokens, settings), video["id"])
        oracle += results_entries(oracle_tracks(tokens, truth_masks(gt, video["id"])), video["id"])
    print(f"# {args.weights} on {args.data}: {len(gt['videos'])} videos; {settings}")
    print("association            video AP50  video AP")
    for name, results in (("the file's settings", own), ("oracle", oracle)):
        figures = ap_figures(match_tracks(load_inputs(gt, results)))
        print(f"{name:20s} {100 * figures['AP50']:11.1f} {100 * figures['AP']:9.1f}")


if __name__ == "__main__":
    main()
