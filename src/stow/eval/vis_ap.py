"""Video AP, the YouTube-VIS protocol: COCO-style AP in which a predicted track is matched to a ground-truth
track as a whole, by their IoU over the sequence.

Sequence IoU = sum over frames of intersections / sum over frames of unions, so a frame where only one of the
two exists adds its area to the union. As the official evaluator (ytvoseval): IoU thresholds 0.50:0.05:0.95,
greedy matching by descending score per video and category, 101-point interpolated precision, at most
1/10/100 detections per video, and area ranges split at 128^2 and 256^2 pixels of a track's mean area over
the frames where it appears (not COCO's 32^2 and 96^2). A figure with no ground truth to measure is -1.
"""

from __future__ import annotations

import numpy as np

from stow.data import ytvis
from stow.eval.inputs import Inputs, Mask, ScoredTrack, load_inputs

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
RECALL_POINTS = np.linspace(0.0, 1.0, 101)
MAX_DETS = (1, 10, 100)
AREA_RANGES = {"all": (0.0, 1e5 ** 2), "small": (0.0, 128.0 ** 2), "medium": (128.0 ** 2, 256.0 ** 2),
               "large": (256.0 ** 2, 1e5 ** 2)}


def _masks(masks: list[Mask | None], shape: tuple[int, int]) -> np.ndarray:
    """Flattened masks as float rows (zeros where absent), so that a matrix product counts intersections."""
    out = np.zeros((len(masks), shape[0] * shape[1]))
    for i, mask in enumerate(masks):
        if mask is not None:
            out[i] = ytvis.decode_mask(mask.rle).ravel()
    return out


def sequence_ious(predicted: list[list[Mask | None]], truth: list[list[Mask | None]],
                  shape: tuple[int, int]) -> np.ndarray:
    """IoU over the sequence of each predicted track (rows) with each ground-truth track (columns), from
    their masks frame by frame. Its own computation, not pycocotools' per-frame IoU (tracking.py, HOTA's
    similarity) or COCOeval's (image_ap.py, the official image AP): a sequence's IoU sums intersections
    and unions over the frames before dividing, which per-frame IoUs cannot give back exactly."""
    inter = np.zeros((len(predicted), len(truth)))
    union = np.zeros_like(inter)
    if inter.size == 0:
        return inter
    for frame in zip(*predicted, *truth):
        if all(mask is None for mask in frame):
            continue
        d, g = _masks(frame[:len(predicted)], shape), _masks(frame[len(predicted):], shape)
        i = d @ g.T
        inter += i
        union += d.sum(1)[:, None] + g.sum(1)[None, :] - i
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def _mean_area(track: ScoredTrack, given: bool = False) -> float:
    """Mean area over the frames where the track appears (0 if it never does); with `given`, the
    track's own "areas" where it has them (ground truth's)."""
    areas = track.entry.get("areas") if given else None
    if areas is None:
        areas = [mask.area if mask is not None else None for mask in track.masks]
    present = [a for a in areas if a]
    return float(np.mean(present)) if present else 0.0


def _match(ious: np.ndarray, gt_ignored: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching at every IoU threshold: each detection, best score first, takes the free ground truth it
    overlaps most; a match to an ignored ground truth (outside the area range) is itself ignored.

    Returns (matched, ignored), both [thresholds x detections]; ground truth must come non-ignored first.
    """
    n_dt, n_gt = ious.shape
    matched = np.zeros((len(IOU_THRESHOLDS), n_dt), bool)
    ignored = np.zeros_like(matched)
    for ti, threshold in enumerate(IOU_THRESHOLDS):
        taken = np.zeros(n_gt, bool)
        for d in range(n_dt):
            best, best_iou = -1, min(threshold, 1 - 1e-10)
            for g in range(n_gt):
                if taken[g]:
                    continue
                if best >= 0 and not gt_ignored[best] and gt_ignored[g]:
                    break  # a regular match beats any ignored one
                if ious[d, g] >= best_iou:
                    best, best_iou = g, ious[d, g]
            if best >= 0:
                taken[best] = True
                matched[ti, d] = True
                ignored[ti, d] = gt_ignored[best]
    return matched, ignored


def _evaluate_video(gts: list[ScoredTrack], dts: list[ScoredTrack], shape: tuple[int, int]) -> list[dict]:
    """Matches of one video and category, per area range, for its best-scored MAX_DETS[-1] detections."""
    dts = [dts[i] for i in np.argsort([-d.entry["score"] for d in dts], kind="stable")][:MAX_DETS[-1]]
    ious = sequence_ious([d.masks for d in dts], [g.masks for g in gts], shape)
    gt_areas = np.array([_mean_area(g, given=True) for g in gts])
    dt_areas = np.array([_mean_area(d) for d in dts])
    scores = np.array([d.entry["score"] for d in dts], float)
    out = []
    for lo, hi in AREA_RANGES.values():
        gt_ignored = (gt_areas < lo) | (gt_areas > hi)
        order = np.argsort(gt_ignored, kind="stable")
        matched, ignored = _match(ious[:, order], gt_ignored[order])
        ignored |= ~matched & ((dt_areas < lo) | (dt_areas > hi))[None, :]
        out.append({"scores": scores, "matched": matched, "ignored": ignored, "n_gt": int((~gt_ignored).sum())})
    return out


def _precision_recall(evals: list[dict], max_det: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Interpolated precision [thresholds x RECALL_POINTS] and final recall [thresholds] over videos."""
    n_gt = sum(e["n_gt"] for e in evals)
    if n_gt == 0:
        return None
    order = np.argsort(-np.concatenate([e["scores"][:max_det] for e in evals]), kind="stable")
    matched = np.concatenate([e["matched"][:, :max_det] for e in evals], axis=1)[:, order]
    ignored = np.concatenate([e["ignored"][:, :max_det] for e in evals], axis=1)[:, order]
    tp = np.cumsum(matched & ~ignored, axis=1, dtype=float)
    fp = np.cumsum(~matched & ~ignored, axis=1, dtype=float)
    n_dt = tp.shape[1]
    precision = np.zeros((len(IOU_THRESHOLDS), len(RECALL_POINTS)))
    recall = np.zeros(len(IOU_THRESHOLDS))
    for t in range(len(IOU_THRESHOLDS)):
        if n_dt == 0:
            continue
        rc = tp[t] / n_gt
        pr = np.maximum.accumulate((tp[t] / (tp[t] + fp[t] + np.spacing(1)))[::-1])[::-1]
        idx = np.searchsorted(rc, RECALL_POINTS, side="left")
        precision[t] = np.where(idx < n_dt, pr[np.minimum(idx, n_dt - 1)], 0.0)
        recall[t] = rc[-1]
    return precision, recall


def _mean(values: list[np.ndarray]) -> float:
    return float(np.mean(values)) if values else -1.0


def match_tracks(inputs: Inputs) -> dict:
    """The costly step, done once for every figure and curve: {(area range, max detections):
    [(precision, recall) per category with ground truth]}."""
    per_range = {(name, m): [] for name in AREA_RANGES for m in MAX_DETS}  # one entry per category with ground truth
    videos = sorted(inputs.videos, key=lambda v: v.id)
    for category in sorted({c["id"] for c in inputs.categories}):
        evals = [_evaluate_video([g for g in v.truth if g.entry["category_id"] == category],
                                 [d for d in v.predicted if d.entry["category_id"] == category], v.shape)
                 for v in videos]
        for a, name in enumerate(AREA_RANGES):
            for m in MAX_DETS:
                pr = _precision_recall([e[a] for e in evals], m)
                if pr is not None:
                    per_range[name, m].append(pr)
    return per_range


def precision_recall_curve(per_range: dict) -> dict[str, list[float]]:
    """From match_tracks: the interpolated precision at each of the 101 recall points, at IoU 0.5
    ("AP50") and averaged over IoU 0.50:0.95 ("AP"), mean over categories; the areas under these
    curves are AP50 and AP."""
    curves = [p for p, _ in per_range["all", MAX_DETS[-1]]]
    if not curves:
        return {"recall": RECALL_POINTS.tolist(), "AP50": [], "AP": []}
    mean = np.mean(curves, axis=0)
    return {"recall": RECALL_POINTS.tolist(), "AP50": mean[0].tolist(), "AP": mean.mean(axis=0).tolist()}


def video_ap(gt, results) -> dict:
    """AP (IoU 0.50:0.95), AP50, AP75, APs/APm/APl and AR1/AR10/AR100 of a YouTube-VIS results list
    (a path or the list) against its ground truth (a path or the dict)."""
    return ap_figures(match_tracks(load_inputs(gt, results)))


def ap_figures(per_range: dict) -> dict:
    """video_ap's figures from match_tracks."""
    best = MAX_DETS[-1]
    return {
        "AP": _mean([p for p, _ in per_range["all", best]]),
        "AP50": _mean([p[0] for p, _ in per_range["all", best]]),
        "AP75": _mean([p[5] for p, _ in per_range["all", best]]),
        **{f"AP{name[0]}": _mean([p for p, _ in per_range[name, best]]) for name in ("small", "medium", "large")},
        **{f"AR{m}": _mean([r for _, r in per_range["all", m]]) for m in MAX_DETS},
    }
