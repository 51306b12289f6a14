"""`stow data check`: validate a YouTube-VIS dataset folder (ours or a user's real one) and
summarise it. The first problem found is reported as one sentence naming the file and the fault."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from stow.data import ytvis
from stow.data.images import imread


class DatasetError(ValueError):
    """A dataset does not follow the format; the message says where and how."""


@dataclass
class Summary:
    videos: int
    frames: int
    objects: int
    objects_per_frame_mean: float
    objects_per_frame_max: int
    hidden_rate: float  # share of object-frames, between an object's first and last appearance, where it is not visible
    mean_visible_area: float  # pixels
    scenes: dict[str, int]
    splits: dict[str, int]

    def lines(self) -> list[str]:
        return [
            f"videos: {self.videos}",
            f"frames: {self.frames}",
            f"objects (tracks): {self.objects}",
            f"visible objects per frame: mean {self.objects_per_frame_mean:.2f}, max {self.objects_per_frame_max}",
            f"occlusion rate (hidden while between first and last appearance): {100 * self.hidden_rate:.1f}%",
            f"mean visible mask area: {self.mean_visible_area:.0f} px",
        ] + ([f"scenes: {self.scenes}"] if self.scenes else []) + ([f"splits: {self.splits}"] if self.splits else [])


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise DatasetError(message)


def _check_image(path: Path, width: int, height: int, depth: bool) -> None:
    _require(path.is_file(), f"frame file {path} is missing")
    image = imread(path, cv2.IMREAD_UNCHANGED)
    _require(image is not None, f"frame file {path} cannot be read as an image")
    _require(image.shape[:2] == (height, width),
             f"frame file {path} is {image.shape[1]}x{image.shape[0]} but its video says {width}x{height}")
    if depth:
        _require(image.dtype == np.uint16 and image.ndim == 2, f"depth file {path} is not a 16-bit single-channel PNG")


def _check_area_and_box(annotation: dict, t: int, rle: dict, where: str) -> None:
    """A stated area or box must be the mask's own (a box within a pixel, for rounding by other tools)."""
    area, box = ytvis.mask_area_and_box(rle)
    stated = (annotation.get("areas") or [None] * (t + 1))[t]
    _require(stated is None or (isinstance(stated, (int, float)) and not isinstance(stated, bool) and stated == area),
             f"{where} has the area {stated!r} but its mask covers {area} pixels; fix or drop 'areas'")
    stated = (annotation.get("bboxes") or [None] * (t + 1))[t]
    _require(stated is None or (isinstance(stated, list) and len(stated) == 4
                                and all(isinstance(x, (int, float)) and abs(x - y) <= 1 for x, y in zip(stated, box))),
             f"{where} has the bbox {stated!r} but its mask's box is {box} ([x, y, w, h]); fix or drop 'bboxes'")


def check_dataset(root: Path, annotations: Path | None = None, read_images: bool = True, progress: bool = True) -> Summary:
    """Validate `root` (frames relative to it) against its annotations file; return a summary."""
    root = Path(root)
    path = Path(annotations) if annotations else root / "annotations.json"
    _require(root.is_dir(), f"dataset folder {root} does not exist")
    _require(path.is_file(), f"annotations file {path} is missing")
    try:
        data = ytvis.load(path)
    except json.JSONDecodeError as e:
        raise DatasetError(f"annotations file {path} is not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from e
    _require(isinstance(data, dict), f"annotations file {path} must hold a JSON object")
    for key in ("videos", "annotations", "categories"):
        _require(isinstance(data.get(key), list), f"annotations file {path} has no '{key}' list")

    videos = {}
    for i, v in enumerate(data["videos"]):
        _require(isinstance(v, dict), f"{path}: videos entry {i} is not a JSON object")
        vid = v.get("id")
        _require(isinstance(vid, int) and vid not in videos, f"{path}: video id {vid!r} is missing, not an integer, or repeated")
        for key in ("width", "height", "length"):
            _require(isinstance(v.get(key), int) and v[key] > 0, f"{path}: video {vid} has no positive integer '{key}'")
        names = v.get("file_names")
        _require(isinstance(names, list) and len(names) == v["length"],
                 f"{path}: video {vid} lists {len(names) if isinstance(names, list) else 'no'} file_names for length {v['length']}")
        depth = v.get("depth_file_names")
        _require(depth is None or (isinstance(depth, list) and len(depth) == v["length"]),
                 f"{path}: video {vid} lists a wrong number of depth_file_names for length {v['length']}")
        videos[vid] = v

    if read_images:
        files = [(root / n, v, False) for v in videos.values() for n in v["file_names"]]
        files += [(root / n, v, True) for v in videos.values() for n in v.get("depth_file_names") or []]
        for file, v, is_depth in tqdm(files, desc="reading frames", unit="img", disable=not progress, leave=False):
            _check_image(file, v["width"], v["height"], is_depth)

    visible = {vid: np.zeros(v["length"], int) for vid, v in videos.items()}
    ids, hidden, spans, areas = set(), 0, 0, []
    for i, a in enumerate(data["annotations"]):
        _require(isinstance(a, dict), f"{path}: annotations entry {i} is not a JSON object")
        aid = a.get("id")
        _require(isinstance(aid, int) and not isinstance(aid, bool),
                 f"{path}: annotations entry {i} has the id {aid!r}; every annotation needs an integer id")
        _require(aid not in ids, f"{path}: annotation id {aid!r} is repeated")
        ids.add(aid)
        v = videos.get(a.get("video_id"))
        _require(v is not None, f"{path}: annotation {aid} refers to video {a.get('video_id')!r}, which is not listed")
        segs = a.get("segmentations")
        _require(isinstance(segs, list) and len(segs) == v["length"],
                 f"{path}: annotation {aid} has {len(segs) if isinstance(segs, list) else 'no'} segmentations "
                 f"for the {v['length']} frames of video {v['id']}")
        for key in ("areas", "bboxes"):  # optional in YouTube-VIS; when present, one per frame
            values = a.get(key)
            _require(values is None or (isinstance(values, list) and len(values) == v["length"]),
                     f"{path}: annotation {aid} has {len(values) if isinstance(values, list) else 'no list of'} {key} "
                     f"for the {v['length']} frames of video {v['id']}")
        present = []
        for t, rle in enumerate(segs):
            if rle is None:
                present.append(False)
                continue
            size = rle.get("size") if isinstance(rle, dict) else None  # a missing size is rle_problem's to name
            _require(size is None or size == [v["height"], v["width"]],
                     f"{path}: annotation {aid} frame {t} has mask size {size}, "
                     f"but video {v['id']} is {v['height']}x{v['width']} (height x width)")
            problem = ytvis.rle_problem(rle)
            _require(problem is None, f"{path}: annotation {aid} frame {t} {problem}")
            mask = ytvis.decode_mask(rle)  # rle_problem has refused what pycocotools cannot decode
            _check_area_and_box(a, t, rle, f"{path}: annotation {aid} frame {t}")
            present.append(bool(mask.any()))
            if mask.any():
                areas.append(int(mask.sum()))
        present = np.array(present)
        visible[v["id"]] += present
        if present.any():
            first, last = np.flatnonzero(present)[[0, -1]]
            spans += last - first + 1
            hidden += int((~present[first : last + 1]).sum())

    per_frame = np.concatenate(list(visible.values())) if visible else np.zeros(0, int)
    count = lambda key: {k: sum(1 for v in videos.values() if v.get(key) == k)  # noqa: E731
                         for k in sorted({v[key] for v in videos.values() if key in v})}
    return Summary(
        videos=len(videos),
        frames=int(per_frame.size),
        objects=len(ids),
        objects_per_frame_mean=float(per_frame.mean()) if per_frame.size else 0.0,
        objects_per_frame_max=int(per_frame.max()) if per_frame.size else 0,
        hidden_rate=hidden / spans if spans else 0.0,
        mean_visible_area=float(np.mean(areas)) if areas else 0.0,
        scenes=count("scene"),
        splits=count("split"),
    )
