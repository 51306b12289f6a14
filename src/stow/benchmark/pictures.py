"""The picture beside the tables: one test video as the ground truth and as each method tracked
it, a row each, so identity switches and missed objects can be seen rather than inferred."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from stow.data import ytvis
from stow.data.images import read_rgb
from stow.eval.tracking import DEFAULT_SCORE_THRESHOLD
from stow.viz import caption, grid, overlay


def _row(images: dict[int, np.ndarray], entries: list[dict], title: str) -> list[np.ndarray]:
    """Tiles of the chosen frames (index -> image) with the entries' masks resized to the tiles,
    numbered 1, 2, ... in the entries' order."""
    tiles = []
    for k, (t, image) in enumerate(images.items()):
        size = (image.shape[1], image.shape[0])
        masks = {i + 1: cv2.resize(ytvis.decode_mask(e["segmentations"][t]).astype(np.uint8), size,
                                   interpolation=cv2.INTER_NEAREST) > 0
                 for i, e in enumerate(entries) if e["segmentations"][t] is not None}
        tiles.append(caption(overlay(image, masks), f"{title}, frame {t}" if k == 0 else f"frame {t}"))
    return tiles


def comparison_sheet(test_data: Path, results: dict[str, Path], video_index: int = 0, max_frames: int = 8,
                     scale: float = 0.6) -> np.ndarray:
    """Rows: the ground truth, then each method's tracks scoring at least the tracking metrics'
    threshold (so the picture shows what HOTA and IDF1 score). Colours and numbers are per row:
    the same number along a row is the same track."""
    gt = ytvis.load(Path(test_data) / "annotations.json")
    video = gt["videos"][video_index]
    chosen = sorted({int(round(t)) for t in np.linspace(0, video["length"] - 1, min(video["length"], max_frames))})
    size = (int(video["width"] * scale), int(video["height"] * scale))
    images = {t: cv2.resize(read_rgb(Path(test_data) / video["file_names"][t]), size, interpolation=cv2.INTER_AREA)
              for t in chosen}
    truth = sorted((a for a in gt["annotations"] if a["video_id"] == video["id"]), key=lambda a: a["id"])
    tiles = _row(images, truth, "ground truth")
    for title, path in results.items():
        entries = [r for r in ytvis.load(path) if r["video_id"] == video["id"] and r["score"] >= DEFAULT_SCORE_THRESHOLD]
        tiles += _row(images, entries, title)
    return grid(tiles, len(chosen))
