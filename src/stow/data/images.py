"""Frames on disk: reading RGB images and 16-bit depth PNGs (one clear error per unreadable file),
their order by name, and the names stow gives the frames it writes."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}  # what stow reads as frames


def name_order(path: str | Path) -> tuple:
    """Sort key of a frame's file name in capture order as people number frames: the numbers in it by
    value (img2 before img10), the rest as text, and the whole name last (img2 before img02)."""
    name = Path(path).name
    return [(0, int(part), "") if part.isdigit() else (1, 0, part) for part in re.split(r"(\d+)", name)], name


def frame_stems(count: int) -> list[str]:
    """The names of `count` frames that stow writes: 000, 001, ..., with as many digits as the last needs."""
    digits = max(3, len(str(count - 1)))
    return [f"{t:0{digits}d}" for t in range(count)]


def imread(path: str | Path, flags: int) -> np.ndarray | None:
    """cv2.imread, with OpenCV's refusals (an image over its pixel limit) as one error naming the file."""
    try:
        return cv2.imread(str(path), flags)
    except cv2.error as e:
        raise ValueError(f"OpenCV refuses to read {path} ({e.err}); is it an image of a sensible size?") from None


def read_rgb(path: str | Path) -> np.ndarray:
    """HxWx3 uint8 RGB."""
    bgr = imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read {path} as an image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, scale: float = 0.001) -> np.ndarray:
    """HxW float32 metres from a single-channel depth image (`scale` metres per unit; 0 = no reading)."""
    raw = imread(path, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.ndim != 2:
        raise ValueError(f"cannot read {path} as a single-channel depth image")
    return raw.astype(np.float32) * scale


def network_rgb(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """An HxWx3 uint8 RGB frame as the network sees it: resized to `size` (w, h), float in [0, 1].
    Training and tracking both go through here, so they resize alike."""
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


def network_depth(depth: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Depth in metres resized to `size` (w, h); nearest neighbour, so no depth is invented at edges."""
    return cv2.resize(depth.astype(np.float32), size, interpolation=cv2.INTER_NEAREST)
