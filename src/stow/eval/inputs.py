"""A results list and its ground truth as every metric reads them: loaded and checked once, each
track's masks converted once into pycocotools' form with their areas and boxes, and the tracks of
each video together. Video AP, image AP and the tracking metrics all score one `Inputs`."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from stow.data import ytvis


@dataclass
class Mask:
    """One frame's mask of a track: its RLE as pycocotools takes it, its area and box [x, y, w, h]."""

    rle: dict
    area: int
    box: list[float]


@dataclass
class ScoredTrack:
    """A ground-truth annotation or a results entry, with one Mask or None per frame of its video."""

    entry: dict  # as read: video_id, category_id, and a score for predictions (areas, maybe, for ground truth)
    masks: list[Mask | None]


@dataclass
class VideoTracks:
    id: int
    length: int  # frames
    shape: tuple[int, int]  # (height, width)
    truth: list[ScoredTrack]  # in the ground truth's order
    predicted: list[ScoredTrack]  # in the results' order


@dataclass
class Inputs:
    categories: list[dict]  # the ground truth's, as given
    videos: list[VideoTracks]  # in the ground truth's order, each with its own tracks
    truth: list[ScoredTrack]  # every video's, in the file's order (image AP numbers them so, as COCO does)
    predicted: list[ScoredTrack]


def load_inputs(gt, results) -> Inputs:
    """`gt` (a path or the dict) and `results` (a path or the list), checked, their masks converted."""
    gt_file, results_file = (source if isinstance(source, (str, Path)) else None for source in (gt, results))
    gt = _load(gt, "ground-truth", dict)
    results = _load(results, "results", list)
    check_inputs(gt, results, gt_file, results_file)
    videos = {v["id"]: VideoTracks(v["id"], v["length"], (v["height"], v["width"]), [], []) for v in gt["videos"]}
    truth = [ScoredTrack(entry, [mask_of(rle) for rle in entry["segmentations"]]) for entry in gt["annotations"]]
    predicted = [ScoredTrack(entry, [mask_of(rle) for rle in entry["segmentations"]]) for entry in results]
    for track in truth:
        videos[track.entry["video_id"]].truth.append(track)
    for track in predicted:
        videos[track.entry["video_id"]].predicted.append(track)
    return Inputs(gt["categories"], list(videos.values()), truth, predicted)


def mask_of(rle: dict | None) -> Mask | None:
    """A results file's RLE (or None) as a Mask (or None)."""
    if rle is None:
        return None
    encoded = ytvis.coco_rle(rle)  # converted once: the area and box read this form as it is
    return Mask(encoded, *ytvis.mask_area_and_box(encoded))


def _load(source, kind: str, expected: type):
    """A file path is read here so that a missing or malformed file is reported by name."""
    if not isinstance(source, (str, Path)):
        data, name = source, kind
    else:
        if Path(source).is_dir():
            raise ValueError(f"the {kind} file {source} is a folder; give the JSON file in it (e.g. annotations.json)")
        if not Path(source).is_file():
            raise FileNotFoundError(f"the {kind} file {source} does not exist")
        try:
            data, name = ytvis.load(Path(source)), f"the {kind} file {source}"
        except json.JSONDecodeError as e:
            raise ValueError(f"the {kind} file {source} is not valid JSON ({e})") from None
    if not isinstance(data, expected):
        raise ValueError(f"{name} must be a JSON {'list' if expected is list else 'object'}")
    return data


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
                problem = ytvis.rle_problem(rle)
                if problem is not None:
                    raise ValueError(f"{name}, frame {t} {problem}")
