"""Where to put the suction cup on a mask, from the depth image.

Both rules fit a plane to the mask's 3-D points under the cup's footprint around a pixel (local
least squares: the smallest principal axis of the points' covariance is the normal) and aim at where
that pixel's ray meets the plane, so a depth hole or a noisy reading at the point itself does not
matter; the cup approaches along the plane's normal.

- `centre`, the paper's rule: the centre (centroid) of the mask.
- `flat-interior`, ours: the pixel of the mask farthest from the edge of the region where the cup
  would seal, which excludes the mask's boundary, creases, holes and curved parts. The seal is
  predicted from the cup's make: the rim ring is laid on the fitted plane, and the (lightly
  smoothed) measured surface under each rim point must lie on the mask and within the lip's
  travel of the others along the normal, so the whole lip closes onto it once its first point
  touches. Surfaces seen more obliquely than MAX_OBLIQUITY are left out (their depth and normals
  are unreliable). Where no pixel is predicted to seal, the one with the smallest predicted gap is
  taken, or where the rim fits nowhere, the pixel farthest from the mask's boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stow.robot.suction import LIP_TRAVEL, RIM_RADIUS, RIM_SPHERE

RULES = ("centre", "flat-interior")
FOOTPRINT = RIM_RADIUS + RIM_SPHERE + 0.001  # metres: the plane under the cup is fitted over this radius
RING_SAMPLES = 16  # rim points the seal is predicted at (the cup has 8, at an orientation the rule does not choose)
MAX_OBLIQUITY = np.radians(60)
MIN_POINTS = 6  # a plane needs this many points under the footprint


@dataclass
class Grasp:
    pixel: tuple[int, int]  # (x, y) in the image
    point: np.ndarray  # camera frame, metres (OpenCV: x right, y down, z forward)
    normal: np.ndarray  # camera frame, unit, pointing out of the surface towards the camera
    rim_gap: float  # predicted largest gap under the lip when its first point touches, metres (inf: off the mask)


def check_rule(rule: str) -> None:
    if rule not in RULES:
        raise ValueError(f"grasp rule must be one of {RULES}, not {rule!r}")


def camera_points(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    """[H, W, 3] camera-frame points of a depth image (distance along the optical axis)."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    return np.stack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth], axis=-1)


def _box(image: np.ndarray, radius: int) -> np.ndarray:
    return cv2.boxFilter(image, cv2.CV_64F, (2 * radius + 1,) * 2, normalize=False, borderType=cv2.BORDER_CONSTANT)


def local_planes(points: np.ndarray, valid: np.ndarray, radius_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For every pixel, the plane through the valid points in the (2r+1)-square around it: its unit
    normal [H, W, 3] (towards the camera), the points' mean [H, W, 3] and their count [H, W].
    Moments are summed with box filters, so the cost does not grow with the footprint."""
    origin = points[valid].mean(axis=0) if valid.any() else np.zeros(3)
    centred = np.where(valid[..., None], points - origin, 0.0)
    count = _box(valid.astype(np.float64), radius_px)
    safe = np.maximum(count, 1)[..., None]
    mean = np.stack([_box(centred[..., a], radius_px) for a in range(3)], axis=-1) / safe
    second = np.empty(points.shape[:2] + (3, 3))
    for a in range(3):
        for b in range(a, 3):
            second[..., a, b] = second[..., b, a] = _box(centred[..., a] * centred[..., b], radius_px)
    covariance = second / safe[..., None] - mean[..., :, None] * mean[..., None, :]
    normal = np.linalg.eigh(covariance)[1][..., :, 0]
    away = np.einsum("hwc,hwc->hw", normal, origin + mean) > 0  # a normal points back along the view ray
    normal[away] *= -1
    return normal, origin + mean, count


def _rays(xs: np.ndarray, ys: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    return np.stack([(xs - intrinsics[0, 2]) / intrinsics[0, 0], (ys - intrinsics[1, 2]) / intrinsics[1, 1],
                     np.ones(len(xs))], axis=-1)


def _on_planes(rays: np.ndarray, normals: np.ndarray, through: np.ndarray) -> np.ndarray:
    """Where each ray meets the plane with that normal through that point ([N, 3] each)."""
    along = np.einsum("nc,nc->n", normals, rays)
    scale = np.einsum("nc,nc->n", normals, through) / np.where(np.abs(along) < 1e-9, 1e-9, along)
    return rays * scale[:, None]


def rim_gaps(points: np.ndarray, normals: np.ndarray, surface: np.ndarray, on_mask: np.ndarray,
             intrinsics: np.ndarray, offset: tuple[int, int]) -> np.ndarray:
    """For cups at `points` [N, 3] with axes along `normals` [N, 3]: the largest gap under the rim,
    along the normal, when its first point touches the surface (`surface`: [h, w, 3] smoothed
    points of the crop at `offset` (top, left); `on_mask`: where they are the object's). Inf where a
    rim point falls off the mask."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    first = np.cross(normals, helper)
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    second = np.cross(normals, first)
    angles = 2 * np.pi * np.arange(RING_SAMPLES) / RING_SAMPLES
    ring = points[:, None] + RIM_RADIUS * (np.cos(angles)[None, :, None] * first[:, None]
                                           + np.sin(angles)[None, :, None] * second[:, None])
    depth = np.maximum(ring[..., 2], 1e-6)
    u = np.round(intrinsics[0, 0] * ring[..., 0] / depth + intrinsics[0, 2]).astype(int) - offset[1]
    v = np.round(intrinsics[1, 1] * ring[..., 1] / depth + intrinsics[1, 2]).astype(int) - offset[0]
    inside = (u >= 0) & (v >= 0) & (u < on_mask.shape[1]) & (v < on_mask.shape[0])
    u, v = np.where(inside, u, 0), np.where(inside, v, 0)
    height = np.einsum("nkc,nc->nk", surface[v, u] - points[:, None], normals)
    gap = height.max(axis=1) - height.min(axis=1)
    return np.where((inside & on_mask[v, u]).all(axis=1), gap, np.inf)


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
    normal, mean, count = local_planes(points, valid, radius_px)
    fitted = mask & (count >= MIN_POINTS)
    if not fitted.any():
        return None
    smooth = max(1, radius_px // 3)  # the surface under a rim point, less the sensor's noise
    near = _box(valid.astype(np.float64), smooth)
    surface = np.stack([_box(np.where(valid, points[..., a], 0.0), smooth) for a in range(3)], -1) / np.maximum(near, 1)[..., None]
    on_mask = mask & (near > 0)

    def candidates(cy: np.ndarray, cx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points on the fitted planes under these crop pixels, and the rim's predicted gaps there."""
        at = _on_planes(_rays(cx + left, cy + top, intrinsics), normal[cy, cx], mean[cy, cx])
        return at, rim_gaps(at, normal[cy, cx], surface, on_mask, intrinsics, (top, left))

    if rule == "centre":
        x, y = int(round(xs.mean())) - left, int(round(ys.mean())) - top
        if not fitted[y, x]:  # the centroid of a thin or curved mask can fall off it: take the nearest fit
            fy, fx = np.nonzero(fitted)
            nearest = np.argmin((fx - x) ** 2 + (fy - y) ** 2)
            y, x = int(fy[nearest]), int(fx[nearest])
        at, gaps = candidates(np.array([y]), np.array([x]))
        best = 0
    else:
        cy, cx = np.nonzero(fitted)
        ray = _rays(cx + left, cy + top, intrinsics)
        facing = -np.einsum("nc,nc->n", normal[cy, cx], ray / np.linalg.norm(ray, axis=1, keepdims=True))
        keep = facing > np.cos(MAX_OBLIQUITY)
        if keep.any():
            cy, cx = cy[keep], cx[keep]
        at, gaps = candidates(cy, cx)
        sealing = gaps <= LIP_TRAVEL
        region = np.zeros_like(mask)
        region[cy[sealing], cx[sealing]] = True
        inside = cv2.distanceTransform(np.pad(region if sealing.any() else mask, 1).astype(np.uint8), cv2.DIST_L2,
                                       5)[1:-1, 1:-1][cy, cx]
        if sealing.any():  # the middle of the surface the cup seals on: farthest from its edges, creases and holes
            best = int(np.argmax(np.where(sealing, inside, -1)))
        else:  # the smallest gap; where the rim is off the mask everywhere, the widest place
            best = int(np.argmin(gaps)) if np.isfinite(gaps).any() else int(np.argmax(inside))
        y, x = int(cy[best]), int(cx[best])
    return Grasp((x + left, y + top), at[best], normal[y, x].copy(), float(gaps[best]))
