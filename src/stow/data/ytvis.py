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


def coco_rle(rle: dict) -> dict:
    """The form pycocotools' functions take, from a JSON RLE (compressed text or uncompressed counts)."""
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


def has_depth(videos: list[dict]) -> bool:
    """Whether every video lists depth images (stow's depth_file_names)."""
    return all("depth_file_names" in v for v in videos)


def load(path: Path) -> dict:
    with open(path) as f:
        return json.load(f)
