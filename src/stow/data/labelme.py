"""labelme's annotation files, one JSON per image: their shapes as masks, and masks as the polygon
shapes labelme itself writes, so that labelme opens stow's pre-labels and stow reads what a person
corrected in labelme.

A file holds version, flags, shapes, imagePath (relative to the file), imageData (the image as
base64, or null), imageHeight and imageWidth; a shape holds label, points ([x, y] pixel
coordinates, pixel centres at integers), group_id (int or null), description, shape_type, flags
and mask (a base64 PNG, for shape_type "mask" only). Written with labelme's key order and layout
(indent 2, non-ASCII kept) and checked against the reader of labelme 7.9.1.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from pathlib import Path, PureWindowsPath

import cv2
import numpy as np
import PIL.Image
import PIL.ImageDraw
from scipy.spatial import cKDTree

from stow.fileio import atomic_write_text

VERSION = "7.9.1"  # the labelme release whose reader these files were checked against
POINT_COUNTS = {"rectangle": 2, "circle": 2, "mask": 2, "oriented_rectangle": 4}  # polygons: 3 or more
AREA_SHAPES = ("polygon", "rectangle", "circle", "oriented_rectangle", "mask")


@dataclass
class Shape:
    label: str
    group_id: int | None
    shape_type: str
    points: np.ndarray  # [n, 2] float x, y
    mask: np.ndarray | None = None  # shape_type "mask": the boolean patch whose top-left pixel is points[0], truncated

    @property
    def identity(self) -> tuple[str, int | None]:
        """Which object the shape belongs to: shapes sharing label and group id are one object."""
        return self.label, self.group_id

    def same_drawing(self, other: Shape) -> bool:
        return (self.shape_type == other.shape_type and np.array_equal(self.points, other.points)
                and (self.mask is None) == (other.mask is None)
                and (self.mask is None or np.array_equal(self.mask, other.mask)))


@dataclass
class LabelFile:
    path: Path
    image_path: Path  # the image it labels, resolved against the file's folder
    image_data: bytes | None  # the embedded image, which labelme shows instead of image_path
    height: int | None
    width: int | None
    shapes: list[Shape]


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _size(data: dict, key: str, path: Path) -> int | None:
    value = data.get(key)
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value <= 0):
        raise ValueError(f"{path}: {key} is {value!r}, not a positive whole number of pixels")
    return value


def _decode_patch(text: str, where: str) -> np.ndarray:
    try:
        patch = cv2.imdecode(np.frombuffer(base64.b64decode(text, validate=True), np.uint8), cv2.IMREAD_GRAYSCALE)
    except (ValueError, cv2.error):
        patch = None
    if patch is None:
        raise ValueError(f"{where} has a mask that is not a base64-encoded PNG")
    return patch > 0


def _shape(raw, index: int, path: Path) -> Shape:
    where = f"{path}: shape {index}"
    if not isinstance(raw, dict):
        raise ValueError(f"{where} is not a JSON object")
    label, group_id = raw.get("label"), raw.get("group_id")
    if not isinstance(label, str):
        raise ValueError(f"{where} has the label {label!r}; every shape needs a text label")
    where = f"{path}: shape {index} ({label!r})"
    if group_id is not None and (isinstance(group_id, bool) or not isinstance(group_id, int)):
        raise ValueError(f"{where} has the group_id {group_id!r}; give a whole number or null")
    shape_type = raw.get("shape_type") or "polygon"  # labelme before 3.x wrote polygons without a type
    if shape_type not in AREA_SHAPES:
        raise ValueError(f"{where} is a {shape_type!r}, which covers no area; stow reads {', '.join(AREA_SHAPES)} "
                         "shapes: redraw it as a polygon or delete it")
    points = raw.get("points")
    if not (isinstance(points, list) and points
            and all(isinstance(p, list) and len(p) == 2 and all(_number(v) for v in p) for p in points)):
        raise ValueError(f"{where} has points that are not a list of [x, y] numbers")
    wanted = POINT_COUNTS.get(shape_type)
    if (wanted is not None and len(points) != wanted) or (wanted is None and len(points) < 3):
        raise ValueError(f"{where}: a {shape_type} needs {wanted or 'at least 3'} points, not {len(points)}")
    mask = None
    if shape_type == "mask":
        if not isinstance(raw.get("mask"), str):
            raise ValueError(f"{where} is a mask shape without its base64 PNG 'mask'")
        mask = _decode_patch(raw["mask"], where)
    return Shape(label, group_id, shape_type, np.array(points, float), mask)


def read_label_file(path: str | Path) -> LabelFile:
    """A labelme file, checked as labelme checks it; each fault is one sentence naming the file."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a UTF-8 text file, so not a labelme JSON file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON ({e.msg} at line {e.lineno}, column {e.colno})") from None
    if not isinstance(data, dict) or not isinstance(data.get("shapes"), list):
        raise ValueError(f"{path} is not a labelme file: it has no 'shapes' list")
    if not isinstance(data.get("imagePath"), str) or not data["imagePath"]:
        raise ValueError(f"{path} has no imagePath naming the image it labels")
    image_data = data.get("imageData")
    if image_data is not None:
        try:
            image_data = base64.b64decode(image_data, validate=True)
        except (TypeError, ValueError):
            raise ValueError(f"{path}: imageData is neither null nor a base64-encoded image") from None
    image_path = path.parent / PureWindowsPath(data["imagePath"]).as_posix()  # labelme on Windows writes backslashes
    return LabelFile(path, image_path, image_data, _size(data, "imageHeight", path), _size(data, "imageWidth", path),
                     [_shape(s, i, path) for i, s in enumerate(data["shapes"])])


def shape_mask(shape: Shape, height: int, width: int) -> np.ndarray:
    """The pixels a shape covers in a height x width image, its outline included, drawn with Pillow as
    labelme's own exporters draw it, so both give the same mask; the parts outside the image are cut
    off, as labelme's exporters do."""
    if shape.shape_type == "mask":
        canvas = np.zeros((height, width), bool)
        x, y = shape.points[0].astype(int)  # labelme places the patch at its first point, truncated
        patch = shape.mask
        top, left = max(y, 0), max(x, 0)
        bottom, right = min(y + patch.shape[0], height), min(x + patch.shape[1], width)
        if top < bottom and left < right:
            canvas[top:bottom, left:right] = patch[top - y : bottom - y, left - x : right - x]
        return canvas
    image = PIL.Image.new("1", (width, height), 0)
    draw = PIL.ImageDraw.Draw(image)
    points = [(float(x), float(y)) for x, y in shape.points]
    if shape.shape_type == "circle":
        (cx, cy), (px, py) = points
        r = math.hypot(px - cx, py - cy)
        draw.ellipse([(cx - r, cy - r), (cx + r, cy + r)], fill=1, outline=1)
    elif shape.shape_type == "rectangle":
        (x0, y0), (x1, y1) = points
        draw.rectangle([(min(x0, x1), min(y0, y1)), (max(x0, x1), max(y0, y1))], fill=1, outline=1)
    else:  # polygon, oriented_rectangle
        draw.polygon(points, fill=1, outline=1)
    return np.array(image, bool)


def shape_json(label: str, points: np.ndarray, group_id: int | None, shape_type: str, description: str = "") -> dict:
    """One shape as labelme writes it, keys in its order."""
    return {"label": label, "points": [[float(x), float(y)] for x, y in points], "group_id": group_id,
            "description": description, "shape_type": shape_type, "flags": {}, "mask": None}


def with_holes(outline: np.ndarray, holes: list[np.ndarray]) -> np.ndarray:
    """One polygon of an outline and its holes: each hole is entered along a slit from the nearest
    point of the polygon so far and walked round, then the slit is walked back. labelme's Qt canvas
    and Pillow fill polygons even-odd, so the holes stay empty; where a slit's drawing adds or loses
    pixels after all, mask_shapes notices and draws the part another way."""
    points = outline
    for hole in holes:
        distances, nearest = cKDTree(points).query(hole)  # memory linear in the points, not their product
        j = int(np.argmin(distances))
        i = int(nearest[j])
        loop = np.concatenate([hole[j:], hole[: j + 1]])
        points = np.concatenate([points[: i + 1], loop, points[i:]])
    return points


def _draws(shape_type: str, points: np.ndarray, part: np.ndarray) -> bool:
    """Whether the shape, drawn as stow data import (and labelme) draw it, covers exactly `part`."""
    return np.array_equal(shape_mask(Shape("", None, shape_type, points.astype(float)), *part.shape), part)


def _halves(part: np.ndarray) -> list[np.ndarray]:
    """The connected pieces of a part cut in two across the longer side of its box (through a hole
    there, if it has one: the hole then opens to the outside of both halves)."""
    ys, xs = np.nonzero(part)
    axis = 1 if np.ptp(xs) >= np.ptp(ys) else 0
    low, high = (xs.min(), xs.max()) if axis else (ys.min(), ys.max())
    cut = (low + high + 1) // 2
    index = np.arange(part.shape[axis]) < cut
    side = index[None, :] if axis else index[:, None]
    pieces = []
    for half in (part & side, part & ~side):
        count, labels = cv2.connectedComponents(half.astype(np.uint8), connectivity=8)
        pieces += [labels == k for k in range(1, count)]
    return pieces


def part_shapes(part: np.ndarray) -> list[tuple[int, str, np.ndarray]]:
    """(pixels, shape_type, points) of shapes that together cover exactly the pixels of `part`, one 8-connected
    part of a mask: a polygon through its boundary pixels, holes included (see with_holes), when it
    draws back to the part; else the shapes of its two halves. A part one pixel thin and straight is a
    polygon there and back (labelme wants 3 points); a single pixel is a rectangle on it."""
    contours, hierarchy = cv2.findContours(part.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    outline = next(c[:, 0, :] for c, h in zip(contours, hierarchy[0]) if h[3] == -1)
    if len(outline) == 1:
        return [(1, "rectangle", outline[[0, 0]])]
    holes = [c[:, 0, :] for c, h in zip(contours, hierarchy[0]) if h[3] != -1]
    points = with_holes(outline if len(outline) >= 3 else outline[[0, 1, 0]], holes)
    if _draws("polygon", points, part):
        return [(int(part.sum()), "polygon", points)]
    return [shape for piece in _halves(part) for shape in part_shapes(piece)]


def mask_shapes(mask: np.ndarray, label: str, group_id: int | None, description: str = "") -> list[tuple[int, dict]]:
    """(pixels, shape) of shapes that draw back to the mask exactly, pixel for pixel (see part_shapes):
    one polygon per connected part where it can be."""
    count, parts = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    shapes = []
    for k in range(1, count):
        part = parts == k
        for pixels, shape_type, points in part_shapes(part):
            shapes.append((pixels, shape_json(label, points, group_id, shape_type, description)))
    return shapes


def frame_shapes(masks: dict[int, np.ndarray], scores: dict[int, float], label: str = "object") -> list[dict]:
    """The shapes of one frame's tracked masks, identity = track id as the group id, largest first, so
    that labelme draws small objects over the large ones around them (each shape covers its own
    object's pixels only, so the order changes no mask)."""
    shapes = [s for track_id, mask in masks.items()
              for s in mask_shapes(mask, label, track_id, f"stow track {track_id}, score {scores[track_id]:.2f}")]
    return [shape for _, shape in sorted(shapes, key=lambda s: -s[0])]


def label_file_json(shapes: list[dict], image_name: str, height: int, width: int) -> dict:
    """A whole labelme file for an image beside it (imageData null: the image is read from imagePath)."""
    return {"version": VERSION, "flags": {}, "shapes": shapes, "imagePath": image_name, "imageData": None,
            "imageHeight": int(height), "imageWidth": int(width)}


def write_label_file(path: str | Path, payload: dict) -> Path:
    return atomic_write_text(path, json.dumps(payload, ensure_ascii=False, indent=2))
