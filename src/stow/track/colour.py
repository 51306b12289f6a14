"""A token's colour: the histogram of its pixels' chroma, for the associator's colour term.

Each pixel's CIELAB a* and b* (lightness left out, so shading and exposure move it less) vote in a
BINS x BINS grid of cells, bilinearly between the four nearest cell centres, so a colour near a cell
border does not jump between cells when the light changes a little. A token's histogram over its
mask is normalised to sum 1, and its square root is a unit vector, so the dot product of two
tokens' colours is the Bhattacharyya coefficient of their histograms: 1 for the same colours, 0
for none in common. It is the appearance cue a depth-fed network's embedding carries least of.
Lightness left out, every grey, white and black pixel falls at the centre of the grid: objects
without colour all look alike to it.
A frame's exclusive masks do not overlap, so all its tokens are counted in one pass.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

BINS = 8  # cells along each of a* and b*: 64 in all


def colour_histograms(image: np.ndarray, labels: torch.Tensor, count: int) -> np.ndarray:
    """image: RGB uint8 [H, W, 3]; labels: long [H, W], the token each pixel belongs to (0 .. count - 1)
    or -1 for none, as a frame's exclusive masks give -> float32 [count, BINS * BINS] unit vectors
    (zero for a token without pixels). One pass over the pixels, however many tokens."""
    if image.shape[:2] != tuple(labels.shape):
        raise ValueError(f"the labels are {tuple(labels.shape)} but the image is {image.shape[:2]}")
    if labels.numel() and int(labels.max()) >= count:
        raise ValueError(f"a pixel belongs to token {int(labels.max())} of {count}")
    lab = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2LAB).reshape(-1, 3)  # a*, b*: 0..255
    owner = labels.reshape(-1).cpu()
    inside = (owner >= 0).numpy()
    b_votes = _votes(lab[inside, 2])
    votes = [(a_cell * BINS + b_cell, a_weight * b_weight) for a_cell, a_weight in _votes(lab[inside, 1])
             for b_cell, b_weight in b_votes]  # the four nearest cells of each pixel
    slots = np.tile(owner.numpy()[inside], len(votes)) * (BINS * BINS) + np.concatenate([c for c, _ in votes])
    counts = np.bincount(slots, np.concatenate([w for _, w in votes]), minlength=count * BINS * BINS)
    counts = counts.reshape(count, BINS * BINS)
    return np.sqrt(counts / np.maximum(counts.sum(1, keepdims=True), 1e-12)).astype(np.float32)


def _votes(values: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Each 0..255 value's two nearest cells along one axis (centres at (i + 0.5) * 256 / BINS), with
    their bilinear weights; at the ends of the axis both votes go to the end cell."""
    position = values.astype(np.float32) * (BINS / 256.0) - 0.5
    low = np.floor(position)
    high_weight = position - low
    low_cell = np.clip(low, 0, BINS - 1).astype(np.int64)
    high_cell = np.clip(low + 1, 0, BINS - 1).astype(np.int64)
    return (low_cell, 1.0 - high_weight), (high_cell, high_weight)
