"""Video AP, the YouTube-VIS protocol: COCO-style AP in which a predicted track is matched to a ground-truth
track as a whole, by their IoU over the sequence.

Sequence IoU = sum over frames of intersections / sum over frames of unions, so a frame where only one of the
two exists adds its area to the union. As the official evaluator (ytvoseval): IoU thresholds 0.50:0.05:0.95,
greedy matching by descending score per video and category, 101-point interpolated precision, at most
1/10/100 detections per video, and area ranges split at 128^2 and 256^2 pixels of a track's mean area over
the frames where it appears (not COCO's 32^2 and 96^2). A figure with no ground truth to measure is -1.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

from stow.data.ytvis import decode_mask, mask_area_and_box, rle_problem

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
RECALL_POINTS = np.linspace(0.0, 1.0, 101)
MAX_DETS = (1, 10, 100)
AREA_RANGES = {"all": (0.0, 1e5 ** 2), "small": (0.0, 128.0 ** 2), "medium": (128.0 ** 2, 256.0 ** 2),
               "large": (256.0 ** 2, 1e5 ** 2)}


def check_inputs(gt: dict, results: list, gt_file=None, results_file=None) -> None:
    """Refuse, with the offending entry (and its file, where given) named, what the official evaluator would
    silently zip or drop."""
    gt_name = f"{gt_file}: " if gt_file else ""
    for i, v in enumerate(gt.get("videos", [])):
        if not (isinstance(v, dict) and all(isinstance(v.get(k), int) for k in ("id", "length", "height", "width"))):
            raise ValueError(f"{gt_name}video {i} is not a JSON object with integer id, length, height and width")
    videos = {v["id"]: v for v in gt.get("videos", [])}
    if not videos:
        raise ValueError(f"{gt_name}the ground truth has no videos")
    categories = {c.get("id") for c in gt.get("categories", []) if isinstance(c, dict)}
    for where, tracks, scored in ((f"{gt_name}ground-truth annotation", gt.get("annotations", []), False),
                                  (f"{results_file}: results entry" if results_file else "results entry", results, True)):
        for i, track in enumerate(tracks):
            if not isinstance(track, dict):
                raise ValueError(f"{where} {i} is not a JSON object")
            name = f"{where} {i} (video {track.get('video_id')})"
            video = videos.get(track.get("video_id"))
            if video is None:
                raise ValueError(f"{name}: the video id is not in the ground truth")
            if track.get("category_id") not in categories:
                raise ValueError(f"{name}: category {track.get('category_id')} is not in the ground truth")
            score = track.get("score")
            if scored and (isinstance(score, bool) or not isinstance(score, (int, float)) or not math.isfinite(score)):
                raise ValueError(f"{name} has the score {score!r}; a score is a finite number")
            segmentations = track.get("segmentations")
            if not isinstance(segmentations, list) or len(segmentations) != video["length"]:
                n = len(segmentations) if isinstance(segmentations, list) else 0
                raise ValueError(f"{name} has {n} segmentations but the video has {video['length']} frames")
            size = [video["height"], video["width"]]
            for t, rle in enumerate(segmentations):
                if rle is None:
                    continue
                if isinstance(rle, dict) and rle.get("size", size) != size:
                    raise ValueError(f"{name}, frame {t}: mask size {rle['size']} is not the video's {size}")
                problem = rle_problem(rle)
                if problem is not None:
                    raise ValueError(f"{name}, frame {t} {problem}")


def _masks(rles: list, shape: tuple[int, int]) -> np.ndarray:
    """Flattened masks as float rows (zeros where absent), so that a matrix product counts intersections."""
    out = np.zeros((len(rles), shape[0] * shape[1]))
    for i, rle in enumerate(rles):
        if rle is not None:
            out[i] = decode_mask(rle).ravel()
    return out


def sequence_ious(predicted: list[list], truth: list[list], shape: tuple[int, int]) -> np.ndarray:
    """IoU over the sequence of each predicted track (rows) with each ground-truth track (columns)."""
    inter = np.zeros((len(predicted), len(truth)))
    union = np.zeros_like(inter)
    if inter.size == 0:
        return inter
    for frame in zip(*predicted, *truth):
        if all(rle is None for rle in frame):
            continue
        d, g = _masks(frame[:len(predicted)], shape), _masks(frame[len(predicted):], shape)
        i = d @ g.T
        inter += i
        union += d.sum(1)[:, None] + g.sum(1)[None, :] - i
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def _mean_area(track: dict, areas: list | None = None) -> float:
    """Mean area over the frames where the track appears (0 if it never does); ground truth gives its areas."""
    if areas is None:
        areas = [mask_area_and_box(rle)[0] if rle is not None else None for rle in track["segmentations"]]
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


def _evaluate_video(gts: list[dict], dts: list[dict], shape: tuple[int, int]) -> list[dict]:
    """Matches of one video and category, per area range, for its best-scored MAX_DETS[-1] detections."""
    dts = [dts[i] for i in np.argsort([-d["score"] for d in dts], kind="stable")][:MAX_DETS[-1]]
    ious = sequence_ious([d["segmentations"] for d in dts], [g["segmentations"] for g in gts], shape)
    gt_areas = np.array([_mean_area(g, g.get("areas")) for g in gts])
    dt_areas = np.array([_mean_area(d) for d in dts])
    scores = np.array([d["score"] for d in dts], float)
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


def match_tracks(gt: dict, results: list) -> dict:
    """The costly step, done once for every figure and curve: {(area range, max detections):
    [(precision, recall) per category with ground truth]}."""
    check_inputs(gt, results)
    shapes = {v["id"]: (v["height"], v["width"]) for v in gt["videos"]}
    tracks = {"gt": defaultdict(list), "dt": defaultdict(list)}
    for kind, entries in (("gt", gt["annotations"]), ("dt", results)):
        for entry in entries:
            tracks[kind][entry["video_id"], entry["category_id"]].append(entry)
    per_range = {(name, m): [] for name in AREA_RANGES for m in MAX_DETS}  # one entry per category with ground truth
    for category in sorted({c["id"] for c in gt["categories"]}):
        evals = [_evaluate_video(tracks["gt"][v, category], tracks["dt"][v, category], shapes[v])
                 for v in sorted(shapes)]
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


def video_ap(gt: dict, results: list) -> dict:
    """AP (IoU 0.50:0.95), AP50, AP75, APs/APm/APl and AR1/AR10/AR100 of a YouTube-VIS results list."""
    return ap_figures(match_tracks(gt, results))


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
