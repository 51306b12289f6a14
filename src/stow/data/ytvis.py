"""YouTube-VIS annotation files: masks as compressed RLE, atomic writes, one file per dataset.

Schema (the one MinVIS, VITA, Mask2Former-video and STOW read), with stow's extra keys per video:
  videos:      id, width, height, length, file_names (relative to the dataset folder), and
               stow metadata (scene, split, camera, frames: events/poses/visibility, objects)
  annotations: id, video_id, category_id (1), iscrowd, height, width, length, and per frame
               segmentations (RLE or null), areas (int or null), bboxes ([x, y, w, h] or null)
  categories:  [{"id": 1, "name": "object"}]
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pycocotools import mask as mask_utils

from stow.fileio import atomic_write_text

CATEGORIES = [{"id": 1, "name": "object", "supercategory": "object"}]


def encode_mask(mask: np.ndarray) -> dict:
    """Compressed RLE of a binary HxW mask, JSON-ready (counts as text)."""
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}


def rle_counts(counts: str) -> list[int]:
    """The run lengths of COCO's compressed RLE text: each run in 5-bit groups (chars from '0'), a 0x20
    bit for "more groups follow", a sign bit in the last group, and runs after the second stored as the
    difference from the run two before."""
    runs, i = [], 0
    while i < len(counts):
        value, shift, more = 0, 0, True
        while more:
            if i == len(counts):
                raise ValueError("its compressed counts end in the middle of a run")
            c = ord(counts[i]) - 48
            value |= (c & 0x1F) << shift
            more, shift, i = bool(c & 0x20), shift + 5, i + 1
            if not more and c & 0x10:
                value |= -1 << shift
        runs.append(value + (runs[-2] if len(runs) > 2 else 0))
    return runs


def rle_problem(rle) -> str | None:
    """What makes `rle` not an RLE of its own size (None if it is one): pycocotools reads past the
    end of counts that cover fewer than height x width pixels, and then returns garbage or hangs."""
    if not isinstance(rle, dict) or "size" not in rle or "counts" not in rle:
        return "is not an RLE mask (a JSON object with 'size' and 'counts')"
    size, counts = rle["size"], rle["counts"]
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        return f"has the RLE size {size!r}, not [height, width]"
    if isinstance(counts, list):
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in counts):
            return "has RLE counts that are not all whole numbers"
        runs = counts
    elif isinstance(counts, str):
        try:
            runs = rle_counts(counts)
        except ValueError as e:
            return f"has an RLE that cannot be decoded ({e})"
    else:
        return "has RLE counts that are neither a compressed string nor a list of run lengths"
    if any(v < 0 for v in runs) or sum(runs) != size[0] * size[1]:
        return (f"has RLE counts covering {sum(runs)} pixels, not the {size[0]} x {size[1]} = {size[0] * size[1]} "
                "of its size")
    return None


def coco_rle(rle: dict) -> dict:
    """The form pycocotools' functions take, from a JSON RLE (compressed text or uncompressed counts);
    an RLE already in that form (counts as bytes) is returned as it is."""
    if isinstance(rle["counts"], bytes):
        return rle
    if isinstance(rle["counts"], list):
        return mask_utils.frPyObjects(rle, *rle["size"])
    return {"size": rle["size"], "counts": rle["counts"].encode("ascii")}


def decode_mask(rle: dict) -> np.ndarray:
    """Binary HxW mask (bool) of a compressed or uncompressed RLE."""
    return mask_utils.decode(coco_rle(rle)).astype(bool)


def mask_area_and_box(rle: dict) -> tuple[int, list[float]]:
    """Area (pixels) and [x, y, w, h] box of an RLE."""
    encoded = coco_rle(rle)
    return int(mask_utils.area(encoded)), [float(v) for v in mask_utils.toBbox(encoded)]


def write_json_atomic(path: Path, payload) -> Path:
    """Write JSON so that readers see the old file or the new one, never half of one."""
    return atomic_write_text(path, json.dumps(payload, separators=(",", ":")))


def dataset_file(videos: list[dict], annotations: list[dict], info: dict) -> dict:
    """A whole YouTube-VIS annotations file, videos and annotations in id order."""
    return {
        "info": info,
        "licenses": [],
        "categories": CATEGORIES,
        "videos": sorted(videos, key=lambda v: v["id"]),
        "annotations": sorted(annotations, key=lambda a: a["id"]),
    }


def videos_subset(dataset: dict, videos: list[dict]) -> dict:
    """An annotations file cut down to `videos` and their annotations: e.g. the first 50 videos of a
    200-video set, which on one kind of CPU are the 50-video set of the same seed (sequence k
    depends only on the seed, scene, split and k)."""
    ids = {video["id"] for video in videos}
    return dict(dataset, videos=videos, annotations=[a for a in dataset["annotations"] if a["video_id"] in ids])


def has_depth(videos: list[dict]) -> bool:
    """Whether every video lists depth images (stow's depth_file_names)."""
    return all("depth_file_names" in v for v in videos)


def load(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a UTF-8 text file, so not a JSON annotations or results file") from None
