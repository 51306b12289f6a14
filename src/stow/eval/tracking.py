"""Tracking metrics (HOTA, DetA, AssA, IDF1, ID switches) through the `trackeval` package's metric classes.

Each video becomes trackeval's per-timestep data (ids present in each frame and their mask IoU), so the
metric code stays trackeval's own. Unlike AP, these metrics take a fixed set of tracks: predictions scoring
below `score_threshold` are dropped first. Class-agnostic, as the objects are.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
from pycocotools import mask as mask_utils

from stow.eval.inputs import Inputs, ScoredTrack

DEFAULT_SCORE_THRESHOLD = 0.5


def _metric_classes():
    """trackeval's HOTA, CLEAR and Identity, imported only when needed, as a clear error where it is missing."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # it prints notices about optional datasets on import
            from trackeval.metrics import CLEAR, HOTA, Identity
    except ImportError as e:
        raise RuntimeError(f"tracking metrics need the trackeval package (pip install trackeval==1.3.0): {e}") from None
    quiet = {"THRESHOLD": 0.5, "PRINT_CONFIG": False}
    return HOTA(), CLEAR(dict(quiet)), Identity(dict(quiet))



def _frame_ids(tracks: list[ScoredTrack], length: int) -> list[np.ndarray]:
    """Per frame, the ids of the tracks present there, numbered 0.. over the tracks that ever appear."""
    present = [i for i, track in enumerate(tracks) if any(mask is not None for mask in track.masks)]
    new_id = {i: k for k, i in enumerate(present)}
    return [np.array([new_id[i] for i in present if tracks[i].masks[t] is not None], int) for t in range(length)]


def sequence_data(gts: list[ScoredTrack], dts: list[ScoredTrack], length: int) -> dict:
    """trackeval's input for one video: ids per frame and their similarity, the mask IoU [gt x tracker]."""
    gt_ids, tracker_ids = _frame_ids(gts, length), _frame_ids(dts, length)
    similarity = []
    for t in range(length):
        g = [track.masks[t].rle for track in gts if track.masks[t] is not None]
        d = [track.masks[t].rle for track in dts if track.masks[t] is not None]
        iou = np.asarray(mask_utils.iou(d, g, [0] * len(g)), float).reshape(len(d), len(g))
        similarity.append(iou.T)
    return {
        "num_timesteps": length, "gt_ids": gt_ids, "tracker_ids": tracker_ids, "similarity_scores": similarity,
        "num_gt_ids": len({i for ids in gt_ids for i in ids}),
        "num_tracker_ids": len({i for ids in tracker_ids for i in ids}),
        "num_gt_dets": sum(len(ids) for ids in gt_ids), "num_tracker_dets": sum(len(ids) for ids in tracker_ids),
    }


def tracking_metrics(inputs: Inputs, score_threshold: float = DEFAULT_SCORE_THRESHOLD) -> dict:
    """HOTA, DetA, AssA (each averaged over trackeval's localisation thresholds), IDF1 and ID switches of the
    predictions scoring at least `score_threshold`, combined over all videos."""
    metrics = _metric_classes()
    per_video = {metric: {} for metric in metrics}
    for video in inputs.videos:
        kept = [d for d in video.predicted if d.entry["score"] >= score_threshold]
        data = sequence_data(video.truth, kept, video.length)
        for metric in metrics:
            per_video[metric][str(video.id)] = metric.eval_sequence(data)
    hota, clear, identity = (metric.combine_sequences(per_video[metric]) for metric in metrics)
    return {"HOTA": float(np.mean(hota["HOTA"])), "DetA": float(np.mean(hota["DetA"])),
            "AssA": float(np.mean(hota["AssA"])), "IDF1": float(identity["IDF1"]), "IDSW": int(clear["IDSW"])}
