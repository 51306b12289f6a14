"""`stow data import labelme`: a folder of frames labelled in labelme becomes a YouTube-VIS dataset.

The folder holds one labelme file per frame (a sequence, in name order: numbers by value, img2
before img10), or one sub-folder per sequence. An object's identity is its (label, group_id) pair:
shapes sharing both are one object in a frame (its parts), and the same pair in another frame of the
sequence is the same object, so both "mug-1, mug-2" labels and "item" with group ids work. Shapes
are painted in file order, later ones over earlier ones, as labelme draws them, so each pixel
belongs to one object. Frames are read, copied and their masks RLE-encoded one at a time, so memory
holds one frame's pixels, not a sequence's.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stow.data import ytvis
from stow.data.images import IMAGE_SUFFIXES, imread, name_order
from stow.data.labelme import LabelFile, Shape, read_label_file, shape_mask
from stow.fileio import replace_folder

SOURCE = "labelme"  # info.source of an imported dataset: a rerun may replace such a folder


@dataclass
class LabelledFrame:
    """A labelme file and the size of the image it labels."""

    label_file: LabelFile
    height: int
    width: int

    def copy_image(self, path: Path) -> None:
        """The frame's image as it is: the embedded one, or the file at imagePath."""
        if self.label_file.image_data is not None:
            path.write_bytes(self.label_file.image_data)
        else:
            shutil.copyfile(self.label_file.image_path, path)


def sequences(root: Path) -> list[tuple[str, list[Path]]]:
    """(name, labelme files in name order) of each sequence: ROOT itself, or each sub-folder of it."""
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder of labelme files")
    files = sorted(root.glob("*.json"), key=name_order)
    folders = sorted((d for d in root.iterdir() if d.is_dir() and any(d.glob("*.json"))), key=name_order)
    if files and folders:
        raise ValueError(f"{root} holds labelme files and sub-folders of them ({folders[0].name}/); put every "
                         "sequence in its own sub-folder, or all frames of one sequence in the folder itself")
    found = [(root.resolve().name, files)] if files else [(d.name, sorted(d.glob("*.json"), key=name_order))
                                                          for d in folders]
    if not found:
        raise ValueError(f"{root} holds no labelme files (*.json), neither in it nor in its sub-folders")
    for name, paths in found:
        labelled = {p.stem for p in paths}
        folder = paths[0].parent
        unlabelled = sorted(p for p in folder.iterdir()
                            if p.suffix.lower() in IMAGE_SUFFIXES and p.stem not in labelled)
        if unlabelled:
            raise ValueError(f"frame {unlabelled[0]} has no labelme file {unlabelled[0].stem}.json beside it; label it "
                             "in labelme (save it even with no objects) or move it out of the sequence's folder")
    return found


def read_frame(path: Path) -> LabelledFrame:
    """A labelme file and its image: the embedded imageData where there is one (labelme shows that
    one), else the file at imagePath; its size must be the one the labelme file states."""
    label_file = read_label_file(path)
    if label_file.image_data is not None:
        source = f"the image embedded in {path} (imageData)"
        image = cv2.imdecode(np.frombuffer(label_file.image_data, np.uint8), cv2.IMREAD_COLOR)
    elif label_file.image_path.is_file():
        source = f"its image {label_file.image_path}"
        image = imread(label_file.image_path, cv2.IMREAD_COLOR)
    else:
        raise ValueError(f"{path} labels the image {label_file.image_path}, which is missing; put the frame there "
                         "or fix imagePath")
    if image is None:
        raise ValueError(f"{path}: {source} cannot be read as an image")
    height, width = image.shape[:2]
    stated = (label_file.height, label_file.width)
    if None in stated and stated != (None, None):
        given, missing = ("imageHeight", "imageWidth") if label_file.width is None else ("imageWidth", "imageHeight")
        raise ValueError(f"{path} gives {given} but no {missing}; give both (its image is {width}x{height}, width x "
                         "height) or neither")
    if stated != (None, None) and stated != (height, width):
        raise ValueError(f"{path} says its image is {label_file.width}x{label_file.height}, but {source} is "
                         f"{width}x{height}; the labels were made on another image (width x height)")
    return LabelledFrame(label_file, height, width)


def identity_masks(frame: LabelledFrame) -> dict[tuple, np.ndarray]:
    """{identity: mask} of one frame, in order of first shape; later shapes win overlapping pixels."""
    path, shapes = frame.label_file.path, frame.label_file.shapes
    by_identity: dict[tuple, list[Shape]] = {}
    for shape in shapes:
        by_identity.setdefault(shape.identity, []).append(shape)
    for (label, group_id), same in by_identity.items():
        if group_id is None and any(not s.same_drawing(same[0]) for s in same[1:]):
            raise ValueError(f"{path}: {len(same)} shapes are labelled {label!r} without a group id, so it is not "
                             f"clear whether they are one object or several (labelme counts them as several); give "
                             f"each object its own label ({label}-1, {label}-2, ...) or group id, and the parts of one "
                             "object the same group id")
    owner = np.full((frame.height, frame.width), -1, np.int32)
    order = list(by_identity)
    for index, shape in enumerate(shapes):
        mask = shape_mask(shape, frame.height, frame.width)
        if not mask.any():
            x0, y0 = shape.points.min(0)
            x1, y1 = shape.points.max(0)
            raise ValueError(f"{path}: shape {index} ({shape.label!r}, {shape.shape_type}) spans x {x0:g}..{x1:g}, "
                             f"y {y0:g}..{y1:g}, outside the {frame.width}x{frame.height} image; move or delete it")
        owner[mask] = order.index(shape.identity)
    return {identity: owner == k for k, identity in enumerate(order)}


def _annotation(identity: tuple, segmentations: list[dict | None], video: dict) -> dict:
    boxes = [ytvis.mask_area_and_box(s) if s else (None, None) for s in segmentations]
    return {"video_id": video["id"], "category_id": 1, "iscrowd": 0, "height": video["height"],
            "width": video["width"], "length": video["length"], "segmentations": segmentations,
            "areas": [a for a, _ in boxes], "bboxes": [b for _, b in boxes],
            "identity": {"label": identity[0], "group_id": identity[1]}}


def import_sequence(folder: Path, video_id: int, name: str, paths: list[Path]) -> tuple[dict, list[dict]]:
    """The video and annotations (ids from 1) of one sequence, its frames copied into FOLDER/videos/NAME/rgb/."""
    file_names, seen = [], {}  # seen: identity -> {frame index: RLE}, identities in order of first shape
    for t, path in enumerate(paths):
        frame = read_frame(path)
        if t == 0:
            width, height = frame.width, frame.height
        elif (frame.width, frame.height) != (width, height):
            raise ValueError(f"frame {path} is {frame.width}x{frame.height} but the first frame of its sequence, "
                             f"{paths[0]}, is {width}x{height}; every frame of a sequence must have one size")
        file_names.append(f"videos/{name}/rgb/{path.stem}{frame.label_file.image_path.suffix.lower()}")
        (folder / file_names[-1]).parent.mkdir(parents=True, exist_ok=True)
        frame.copy_image(folder / file_names[-1])
        for identity, mask in identity_masks(frame).items():
            seen.setdefault(identity, {})
            if mask.any():  # an object painted over here is not seen here
                seen[identity][t] = ytvis.encode_mask(mask)
    video = {"id": video_id, "name": name, "width": width, "height": height, "length": len(paths),
             "file_names": file_names}
    annotations = [_annotation(identity, [rles.get(t) for t in range(len(paths))], video)
                   for identity, rles in seen.items() if rles]  # an object painted over everywhere is seen nowhere
    return video, annotations


def check_output(out: Path) -> None:
    """The import replaces --out whole, so it must be new, empty, or an earlier import."""
    if out.is_file():
        raise ValueError(f"--out {out} is a file; give a folder for the dataset")
    if not out.is_dir() or not any(out.iterdir()):
        return
    annotations = out / "annotations.json"
    info = ytvis.load(annotations).get("info", {}) if annotations.is_file() else {}
    if not (isinstance(info, dict) and info.get("source") == SOURCE):
        raise ValueError(f"--out {out} holds files that are not an earlier labelme import, and would be replaced "
                         "whole; give a new folder")


def import_labelme(root: str | Path, out: str | Path) -> Path:
    """Write OUT/annotations.json and OUT/videos/SEQUENCE/rgb/FRAME (the frames, copied as they are)."""
    root, out = Path(root), Path(out)
    found = sequences(root)
    check_output(out)

    def write(folder: Path) -> None:
        videos, annotations = [], []
        for video_id, (name, paths) in enumerate(found, start=1):
            video, objects = import_sequence(folder, video_id, name, paths)
            videos.append(video)
            annotations += [{"id": len(annotations) + k, **a} for k, a in enumerate(objects, start=1)]
        info = {"description": f"imported from the labelme files in {root}", "source": SOURCE}
        ytvis.write_json_atomic(folder / "annotations.json", ytvis.dataset_file(videos, annotations, info))

    replace_folder(out, write)  # an error or a kill leaves an earlier import whole
    return out / "annotations.json"
