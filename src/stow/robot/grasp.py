"""Where to put the suction cup on a mask, from the depth image.

Both rules fit a plane to the mask's 3-D points under the cup's footprint around a pixel (local
least squares: the smallest principal axis of the points' covariance is the normal, its spread the
roughness) and aim at where that pixel's ray meets the plane, so a depth hole or noisy pixel at the
point itself does not matter.

- `centre`, the paper's rule: the centre (centroid) of the mask.
- `flat-interior`, ours: the pixel of the mask farthest from everything the cup cannot seal on, that
  is the mask's boundary, depth holes, and surface rougher than FLAT_RMS or seen too obliquely.
  When no part of the mask is flat enough, the pixel farthest from the mask's boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

RULES = ("centre", "flat-interior")
FOOTPRINT = 0.016  # metres: the rim's outer radius plus a little
FLAT_RMS = 0.002  # metres: a surface whose points stray more than this from their plane cannot be sealed
MAX_OBLIQUITY = np.radians(70)  # surfaces seen more obliquely than this have unreliable depth and normals
MIN_POINTS = 6  # a plane needs this many points under the footprint


@dataclass
class Grasp:
    pixel: tuple[int, int]  # (x, y) in the image
    point: np.ndarray  # camera frame, metres (OpenCV: x right, y down, z forward)
    normal: np.ndarray  # camera frame, unit, pointing out of the surface towards the camera
    roughness: float  # RMS distance of the footprint's points to the plane, metres


def check_rule(rule: str) -> None:
    if rule not in RULES:
        raise ValueError(f"grasp rule must be one of {RULES}, not {rule!r}")


def camera_points(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """[H, W, 3] camera-frame points of a depth image (distance along the optical axis)."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    return np.stack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth], axis=-1)


def local_planes(points: np.ndarray, valid: np.ndarray, radius_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel, the plane through the valid points in the (2r+1)-square around it: normal
    [H, W, 3] (towards the camera), RMS distance of those points to it [H, W] and their count [H, W].
    Moments are summed with box filters, so the cost does not grow with the footprint."""
    size = (2 * radius_px + 1,) * 2
    box = lambda image: cv2.boxFilter(image, cv2.CV_64F, size, normalize=False, borderType=cv2.BORDER_CONSTANT)  # noqa: E731
    weight = valid.astype(np.float64)
    origin = points[valid].mean(axis=0) if valid.any() else np.zeros(3)
    centred = np.where(valid[..., None], points - origin, 0.0)
    count = box(weight)
    safe = np.maximum(count, 1)[..., None]
    mean = np.stack([box(centred[..., a]) for a in range(3)], axis=-1) / safe
    second = np.empty(points.shape[:2] + (3, 3))
    for a in range(3):
        for b in range(a, 3):
            second[..., a, b] = second[..., b, a] = box(centred[..., a] * centred[..., b])
    covariance = second / safe[..., None] - mean[..., :, None] * mean[..., None, :]
    values, vectors = np.linalg.eigh(covariance)
    normal = vectors[..., :, 0]
    towards = np.einsum("hwc,hwc->hw", normal, origin + mean) > 0  # a normal points back along the view ray
    normal[towards] *= -1
    return normal, np.sqrt(np.maximum(values[..., 0], 0.0)), count


def grasp_point(mask: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray, rule: str = "flat-interior") -> Grasp | None:
    """The cup's target on `mask` (bool [H, W]) by `rule`, or None when the mask has too few depth
    readings to fit a plane anywhere."""
    check_rule(rule)
    valid = mask & (depth > 0)
    if valid.sum() < MIN_POINTS:
        return None
    radius_px = max(1, int(round(intrinsics[0, 0] * FOOTPRINT / np.median(depth[valid]))))
    ys, xs = np.nonzero(mask)
    top, left = int(max(0, ys.min() - radius_px)), int(max(0, xs.min() - radius_px))
    crop = (slice(top, ys.max() + radius_px + 1), slice(left, xs.max() + radius_px + 1))
    mask, valid, points = mask[crop], valid[crop], camera_points(depth, intrinsics)[crop]
    normal, roughness, count = local_planes(points, valid, radius_px)
    fitted = mask & (count >= MIN_POINTS)
    if not fitted.any():
        return None
    if rule == "centre":
        x, y = int(round(xs.mean())) - left, int(round(ys.mean())) - top
        if not fitted[y, x]:  # the centroid of a thin or curved mask can fall outside it: use the nearest fit
            fy, fx = np.nonzero(fitted)
            nearest = np.argmin((fx - x) ** 2 + (fy - y) ** 2)
            x, y = int(fx[nearest]), int(fy[nearest])
    else:
        ray = points / np.maximum(np.linalg.norm(points, axis=-1, keepdims=True), 1e-9)
        facing = -np.einsum("hwc,hwc->hw", normal, ray) > np.cos(MAX_OBLIQUITY)
        sealable = fitted & valid & (roughness <= FLAT_RMS) & facing
        region = sealable if sealable.any() else mask
        distance = cv2.distanceTransform(np.pad(region, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
        y, x = np.unravel_index(int(np.argmax(np.where(fitted, distance, -1))), mask.shape)
    pixel = (int(x) + left, int(y) + top)
    ray = np.array([(pixel[0] - intrinsics[0, 2]) / intrinsics[0, 0], (pixel[1] - intrinsics[1, 2]) / intrinsics[1, 1], 1.0])
    point = _on_plane(points, valid, normal[y, x], x, y, radius_px, ray)
    return Grasp(pixel, point, normal[y, x].copy(), float(roughness[y, x]))


def _on_plane(points: np.ndarray, valid: np.ndarray, normal: np.ndarray, x: int, y: int, radius_px: int,
              ray: np.ndarray) -> np.ndarray:
    """Where `ray` (through pixel (x, y)) meets the plane fitted around that pixel."""
    window = (slice(max(0, y - radius_px), y + radius_px + 1), slice(max(0, x - radius_px), x + radius_px + 1))
    centre = points[window][valid[window]].mean(axis=0)
    along = np.dot(normal, ray)
    return centre if abs(along) < 1e-6 else ray * np.dot(normal, centre) / along
