"""The corrections of docs/own-data.md: what a person fixes in labelme on the pre-labels of the real
frames in ../shared/real/uois-tabletop/, written down as a script so that the guide can be rerun.

For each frame, OBJECTS lists what stands on the table, back to front: its name (the label: one name
per object, the same name in two frames of a sequence is the same object), where it is (a box x0, y0,
x1, y1 in pixels of the 640x480 frame, read off the frame; for thin markers a polygon of [x, y]
points drawn round it) and the pre-label tracks that lie on it: the track ids that the shipped
weights PRELABEL_WEIGHTS give (`stow track --labelme` without --weights). GrabCut (OpenCV) cuts each
object out of that region, starting from those tracks' pixels (and a polygon's core) as certain
object; the cut becomes the object's polygons (one per part, as labelme writes them), which share
the object's group id: its number in the sequence. Everything else the
pre-labels hold (table legs, chairs, the floor, the room behind) is dropped, objects the shipped
weights missed are added, and objects split over several tracks, or given another track's id, get
one name each.

    python benchmarks/own_data_corrections.py PRELABEL LABELS CHECK

reads PRELABEL/SEQUENCE/labelme/NNN.json (from stow track --labelme) and writes LABELS/SPLIT/SEQUENCE/NNN.json
with its frame beside it (SPLIT: train, or heldout for scoring), and CHECK/SEQUENCE-NNN.png: the corrected
masks over the frame, numbered and named, to look at.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import cv2
import numpy as np

from stow.data.images import read_rgb
from stow.data.import_labelme import identity_masks, read_frame
from stow.data.labelme import label_file_json, mask_shapes, read_label_file, shape_mask, write_label_file
from stow.viz import caption, grid, overlay, save_png

PRELABEL_WEIGHTS = "src/stow/pretrained/tabletop-cpu.safetensors"  # whose track ids OBJECTS names
SPLITS = {"table-a": "train", "table-b": "heldout", "table-c": "train", "table-d": "train"}
OBJECTS = {  # sequence -> frame -> [(name, box or polygon, pre-label tracks on it)], back to front
    "table-a": {"000": [
        ("wipes", (178, 12, 298, 224), [4, 6]),
        ("cashews", (377, 122, 475, 225), [7, 8]),
        ("purple-cup", (417, 217, 521, 344), [5]),
        ("yellow-brick", (207, 227, 286, 368), [3]),
    ]},
    "table-b": {
        "000": [
            ("coffee-bag", (66, 48, 184, 128), [1]),
            ("small-red-box", (198, 64, 289, 186), [3]),
            ("big-red-box", (336, 136, 554, 269), [4]),
        ],
        "001": [
            ("wipes", (82, 36, 208, 194), [8]),
            ("coffee-bag", (26, 154, 144, 266), [1]),
            ("black-marker", [[185, 187], [197, 196], [132, 246], [121, 236]], []),
            ("small-red-box", (214, 145, 336, 276), [9]),
            ("r2d2", (206, 62, 294, 184), []),
            ("eraser", (221, 164, 329, 229), [10]),
            ("purple-cup", (334, 131, 399, 214), []),
            ("big-red-box", [[422, 229], [530, 152], [563, 154], [597, 172], [606, 188], [603, 205], [592, 235],
                             [563, 254], [537, 281], [517, 298], [473, 308], [440, 291], [424, 258]], [4]),
            ("yellow-brick", (397, 153, 445, 249), [6]),
            ("green-marker", [[561, 248], [570, 249], [622, 318], [616, 331], [607, 331], [557, 258]], [7]),
            ("mug", (322, 246, 412, 351), [5]),
            ("blue-marker", [[388, 265], [402, 270], [402, 279], [376, 307], [364, 302]], []),
            ("purple-cup-2", (486, 329, 579, 436), [3]),
        ],
    },
    "table-c": {"000": [
        ("purple-cup", (326, 56, 382, 126), [5]),
        ("mug", (184, 84, 269, 186), [6]),
        ("black-marker", [[361, 144], [420, 142], [434, 143], [436, 151], [432, 156], [362, 158]], []),
        ("blue-marker", [[477, 127], [490, 129], [488, 140], [481, 160], [470, 226], [455, 226], [458, 200],
                         [468, 160], [473, 140]], []),
        ("yellow-brick", (16, 199, 176, 322), [4]),
    ]},
    "table-d": {"000": [
        ("yellow-brick", (312, 152, 398, 194), []),
        ("teal-bottle", (322, 48, 392, 212), [4]),
        ("red-box", (452, 138, 542, 212), []),
        ("r2d2", (401, 126, 472, 232), [6]),
        ("black-marker", [[471, 176], [480, 177], [481, 198], [476, 252], [463, 252], [466, 210], [469, 198]], []),
        ("green-mug", [[309, 207], [335, 204], [362, 208], [366, 235], [365, 255], [352, 262], [343, 262], [342, 292],
                       [310, 294]], []),
        ("orange-mug", [[337, 198], [362, 190], [392, 186], [425, 190], [426, 262], [412, 272], [370, 272], [362, 262],
                        [362, 240], [345, 235], [337, 220]], [9]),
        ("blue-marker", [[392, 249], [400, 249], [403, 258], [402, 275], [401, 345], [388, 345], [388, 275],
                         [389, 258]], [2]),
        ("purple-cup", (109, 228, 184, 320), []),
        ("wipes", (196, 171, 316, 406), [3, 7]),
    ]},
}


def region_mask(where, height: int, width: int) -> np.ndarray:
    """The pixels of a box (x0, y0, x1, y1) or of a polygon [[x, y], ...]."""
    mask = np.zeros((height, width), np.uint8)
    if isinstance(where[0], (list, tuple)):
        cv2.fillPoly(mask, [np.array(where, np.int32)], 1)
    else:
        x0, y0, x1, y1 = where
        mask[y0:y1, x0:x1] = 1
    return mask.astype(bool)


def cut_out(image: np.ndarray, where, seeds: np.ndarray) -> np.ndarray:
    """GrabCut of the object in its region: outside is background; the seeds (eroded, as pre-labels
    overrun edges) and a polygon's core are object; the rest is left to the colour models."""
    inside = region_mask(where, *image.shape[:2])
    labels = np.where(inside, cv2.GC_PR_FGD, cv2.GC_BGD).astype(np.uint8)
    core = inside if isinstance(where[0], (list, tuple)) else np.zeros_like(inside)
    sure = cv2.erode(((seeds & inside) | core).astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    labels[sure] = cv2.GC_FGD
    background, foreground = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)
    cv2.grabCut(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), labels, None, background, foreground, 6, cv2.GC_INIT_WITH_MASK)
    cut = np.isin(labels, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.uint8)
    count, parts, stats, _ = cv2.connectedComponentsWithStats(cut)
    if count <= 1:
        raise ValueError(f"GrabCut found nothing in {where}")
    largest = stats[1:, cv2.CC_STAT_AREA].max()
    keep = [k for k in range(1, count) if stats[k, cv2.CC_STAT_AREA] >= 0.1 * largest]  # an occluded object's parts
    return np.isin(parts, keep)


def group_ids(frames: dict) -> dict[str, int]:
    """Each object of a sequence numbered 1, 2, ... in order of first appearance: its group id in every frame."""
    names = dict.fromkeys(name for objects in frames.values() for name, _, _ in objects)
    return {name: k for k, name in enumerate(names, start=1)}


def correct_frame(prelabel: Path, objects: list, groups: dict[str, int], out: Path, check: Path) -> None:
    """Write the corrected labelme file of one frame, its image beside it, and a picture to check."""
    label_file = read_label_file(prelabel)
    image = read_rgb(label_file.image_path)
    height, width = image.shape[:2]
    tracks = {}
    for shape in label_file.shapes:
        tracks[shape.group_id] = tracks.get(shape.group_id, np.zeros((height, width), bool)) | \
            shape_mask(shape, height, width)
    shapes = []
    for name, where, seeds in objects:
        seed = np.zeros((height, width), bool)
        for track_id in seeds:
            if track_id not in tracks:
                raise SystemExit(f"{prelabel} has no track {track_id}, which OBJECTS puts on the {name}: its ids are "
                                 f"those of the shipped weights {PRELABEL_WEIGHTS}, so pre-label with those (stow "
                                 "track --labelme without --weights), or read the ids afresh off your pre-labels")
            seed |= tracks[track_id]
        shapes += [shape for _, shape in mask_shapes(cut_out(image, where, seed), name, groups[name])]
    out.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(label_file.image_path, out.with_suffix(label_file.image_path.suffix))
    write_label_file(out, label_file_json(shapes, out.with_suffix(label_file.image_path.suffix).name, height, width))
    masks = identity_masks(read_frame(out))  # as stow data import will read them
    numbered = {k + 1: mask for k, mask in enumerate(masks.values())}
    tiles = [caption(object_tile(image, mask, width // 4 - 4), f"{k}: {identity[0]}")  # 4 across the frame's width
             for k, (identity, mask) in enumerate(masks.items(), start=1)]
    save_png(check, np.concatenate([overlay(image, numbered), grid(tiles, 4)], axis=0))


def object_tile(image: np.ndarray, mask: np.ndarray, size: int) -> np.ndarray:
    """One object up close: the frame around its mask, the mask's outline drawn on it."""
    ys, xs = np.nonzero(mask)
    y0, y1 = max(ys.min() - 12, 0), min(ys.max() + 13, image.shape[0])
    x0, x1 = max(xs.min() - 12, 0), min(xs.max() + 13, image.shape[1])
    crop = image[y0:y1, x0:x1].copy()
    contours, _ = cv2.findContours(mask[y0:y1, x0:x1].astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    scale = size / max(crop.shape[:2])
    crop = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    cv2.drawContours(crop, [np.round(c * scale).astype(np.int32) for c in contours], -1, (255, 0, 255), 1)
    tile = np.full((size, size, 3), 255, np.uint8)
    tile[: crop.shape[0], : crop.shape[1]] = crop
    return tile


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("prelabel", type=Path, help="the folder of stow track --labelme outputs, one per sequence")
    parser.add_argument("labels", type=Path, help="where the corrected labelme files go: SPLIT/SEQUENCE/")
    parser.add_argument("check", type=Path, help="where the pictures of the corrected masks go")
    args = parser.parse_args()
    for sequence, frames in OBJECTS.items():
        groups = group_ids(frames)
        for frame, objects in frames.items():
            out = args.labels / SPLITS[sequence] / sequence / f"{frame}.json"
            correct_frame(args.prelabel / sequence / "labelme" / f"{frame}.json", objects, groups, out,
                          args.check / f"{sequence}-{frame}.png")
            print(f"{out}: {len(objects)} objects")


if __name__ == "__main__":
    main()
