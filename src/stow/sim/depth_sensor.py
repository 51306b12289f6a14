"""What a depth camera makes of the exact rendered depth: the plain look's simple noise, and the
realistic look's active stereo camera like a RealSense D400.

A stereo camera measures disparity, the shift of a point between its two imagers, and its depth is
focal * baseline / disparity. So its error is in disparity: noise and sub-pixel quantisation of a
fixed size there grow with depth squared. The right imager, one baseline to the right, cannot see
the background just left of a foreground object (the stereo shadow, widened by the matching window);
and dark, shiny, steeply slanted or too distant surfaces give no reading. No reading is written as 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

MIN_RANGE = 0.15  # metres: closer than this the two views do not overlap
DEPTH_JUMP = 0.03  # a step to a neighbour of this share of the depth, well above the steps beside it, is an edge


def plain_depth_noise(depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The plain look's noise: sigma grows with depth squared, plus a few lost readings."""
    sigma = rng.uniform(0.001, 0.003) * depth**2
    noisy = depth + rng.normal(0.0, 1.0, depth.shape) * sigma
    noisy[rng.random(depth.shape) < 0.003] = 0
    noisy[depth <= 0] = 0
    return noisy


def stereo_shadow(depth: np.ndarray, focal: float, baseline: float) -> np.ndarray:
    """Pixels the right imager cannot see: a point at column u lands at u - focal * baseline / z in
    the right image, and is hidden there when a point to its right lands at or left of it."""
    width = depth.shape[1]
    disparity = np.where(depth > 0, focal * baseline / np.where(depth > 0, depth, 1.0), 0.0)
    right_column = np.arange(width, dtype=np.float64)[None, :] - disparity
    leftmost_to_the_right = np.minimum.accumulate(right_column[:, ::-1], axis=1)[:, ::-1]
    beyond = np.concatenate([leftmost_to_the_right[:, 1:], np.full((depth.shape[0], 1), np.inf)], axis=1)
    return (beyond <= right_column) & (depth > 0)


def _jumps(depth: np.ndarray, axis: int) -> np.ndarray:
    """For each pair of neighbours along `axis`, whether depth jumps between them: by more than
    DEPTH_JUMP of the farther one, and by much more than the steps beside it (a steep but
    continuous surface, like a shelf board seen edge-on, changes by similar steps)."""
    z = np.moveaxis(depth, axis, -1)
    step = np.abs(np.diff(z, axis=-1))
    padded = np.pad(step, [(0, 0), (1, 1)], mode="edge")
    beside = np.minimum(padded[:, :-2], padded[:, 2:])
    jump = (step > DEPTH_JUMP * np.maximum(z[:, :-1], z[:, 1:])) & (step > 3 * beside)
    return np.moveaxis(jump, -1, axis)


def background_left_of_edge(depth: np.ndarray) -> np.ndarray:
    """Pixels whose right neighbour is across a jump and nearer: where the stereo shadow starts
    even when it is narrower than a pixel, so that the matching window widens it at any frame size."""
    nearer_right = np.zeros(depth.shape, bool)
    nearer_right[:, :-1] = _jumps(depth, 1) & (depth[:, 1:] > 0) & (depth[:, 1:] < depth[:, :-1])
    return nearer_right


def depth_edges(depth: np.ndarray) -> np.ndarray:
    """Pixels next to a jump in depth, where the matching window straddles two surfaces."""
    edges = np.zeros(depth.shape, bool)
    across, down = _jumps(depth, 1), _jumps(depth, 0)
    edges[:, :-1] |= across
    edges[:, 1:] |= across
    edges[:-1] |= down
    edges[1:] |= down
    return edges


def _widen_left(mask: np.ndarray, pixels: int) -> np.ndarray:
    """Grow a mask `pixels` to the left and one pixel to the right."""
    kernel = np.ones((1, pixels + 2), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel, anchor=(1, 0)).astype(bool)


@dataclass(frozen=True)
class DepthSensor:
    """One sequence's stereo depth camera (RealSense D415 / D435 / D455-like)."""

    baseline: float  # metres between the imagers
    focal: float  # the sensor's focal length in its own pixels: its disparities are in those pixels
    subpixel: float  # disparity quantisation step, sensor pixels
    disparity_noise: float  # standard deviation, sensor pixels
    window: float  # half width of the matching window, sensor pixels
    edge_loss: float  # share of depth-edge pixels that give no reading
    dark_level: float  # brightness (0-1, frame exposed to a mid grey) around which readings fail
    grazing_angle: float  # degrees between surface normal and sight line beyond which readings fail
    hole_share: float  # share of the frame lost to small random holes
    max_range: float  # metres

    @classmethod
    def sample(cls, rng: np.random.Generator) -> DepthSensor:
        return cls(
            baseline=float(rng.uniform(0.05, 0.095)),
            focal=float(rng.uniform(380, 640)),
            subpixel=float(1 / rng.uniform(16, 32)),
            disparity_noise=float(rng.uniform(0.03, 0.08)),
            window=float(rng.uniform(4, 9)),
            edge_loss=float(rng.uniform(0.05, 0.3)),
            dark_level=float(rng.uniform(0.04, 0.1)),
            grazing_angle=float(rng.uniform(75, 84)),
            hole_share=float(rng.uniform(0.0002, 0.0015)),
            max_range=float(rng.uniform(3.0, 6.0)),
        )

    def record(self) -> dict:
        return {k: round(v, 5) for k, v in asdict(self).items()}

    def measure(self, depth: np.ndarray, rgb: np.ndarray, shiny: np.ndarray, focal: float,
                rng: np.random.Generator) -> np.ndarray:
        """Depth in metres (0 = no reading) as this sensor sees the exact `depth` (metres, 0 where
        nothing is hit) of a frame rendered with focal length `focal` (pixels); `rgb` is the clean
        render (for dark surfaces and highlights), `shiny` the per-pixel specular of the material."""
        lost = self._lost(depth, rgb, shiny, focal, rng)
        z = np.where(depth > 0, depth, 1.0)
        height, width = depth.shape
        disparity = self.focal * self.baseline / z
        coarse = rng.standard_normal((max(2, height // 4), max(2, width // 4))).astype(np.float32)
        correlated = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR)  # the matching window's blobs
        disparity += self.disparity_noise * (0.7 * correlated + 0.7 * rng.standard_normal(depth.shape))
        disparity = np.maximum(np.round(disparity / self.subpixel), 1) * self.subpixel
        return np.where((depth > 0) & ~lost, self.focal * self.baseline / disparity, 0.0)

    def _lost(self, depth: np.ndarray, rgb: np.ndarray, shiny: np.ndarray, focal: float,
              rng: np.random.Generator) -> np.ndarray:
        """Pixels without a reading: stereo shadow, depth edges, grazing, dark and shiny surfaces,
        small random holes, out of range."""
        scale = focal / self.focal  # frame pixels per sensor pixel
        z = np.where(depth > 0, depth, 1.0)
        shadow = stereo_shadow(depth, focal, self.baseline) | background_left_of_edge(depth)
        lost = _widen_left(shadow, max(1, round(self.window * scale)))
        edges = depth_edges(depth)
        lost |= edges & (rng.random(depth.shape) < self.edge_loss)
        blobs = cv2.GaussianBlur(rng.random(depth.shape).astype(np.float32), (0, 0), 3 * max(1.0, scale))
        blobs = (blobs - blobs.mean()) / (blobs.std() + 1e-6)  # smooth thresholds, so holes come as blobs, not salt
        gy, gx = np.gradient(z)
        slant = np.degrees(np.arctan(np.hypot(gx, gy) * focal / z))  # angle between surface normal and sight line
        lost |= ~edges & (slant > self.grazing_angle + 3 * blobs)
        brightness = (rgb.astype(np.float32) / 255).mean(axis=-1)
        albedo = brightness * (0.45 / (brightness.mean() + 1e-6))  # as if exposed to a mid grey, like the IR imagers
        lost |= albedo < self.dark_level * (0.5 - 0.3 * blobs)
        highlights = ((brightness > 0.92) & (shiny > 0.4)).astype(np.uint8)
        lost |= cv2.dilate(highlights, np.ones((3, 3), np.uint8)).astype(bool)
        seeds = (rng.random(depth.shape) < self.hole_share / 5).astype(np.uint8)
        lost |= cv2.dilate(seeds, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))).astype(bool)
        return lost | (depth < MIN_RANGE) | (depth > self.max_range)
