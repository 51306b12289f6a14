"""The picture of one trial: what was asked, what each method named, and what the cup did.

First row: the snapshot after the requested placement with that object outlined, the last snapshot
with it outlined (if still in view), and the last depth image. Then one row per method: its mask
in the last snapshot with both grasp points (mask centre: red x, flat interior: green +), and the
scene after the cup picked at each point, captioned with the outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from stow.robot.trial import Trial
from stow.viz import caption, grid, overlay

MARKERS = {"centre": ((255, 40, 40), cv2.MARKER_TILTED_CROSS), "flat-interior": ((40, 255, 40), cv2.MARKER_CROSS)}
TARGET = 1  # overlay colour id of the requested object


@dataclass
class StripRow:
    method: str
    mask: np.ndarray | None
    picks: list = field(default_factory=list)  # (rule, Grasp or None, Outcome, RGB after the pick or None)


def depth_picture(depth: np.ndarray) -> np.ndarray:
    """Depth as grey (near = bright), holes black."""
    valid = depth > 0
    if not valid.any():
        return np.zeros(depth.shape + (3,), np.uint8)
    near, far = np.percentile(depth[valid], [1, 99])
    grey = np.where(valid, 255 - 225 * np.clip((depth - near) / max(far - near, 1e-6), 0, 1), 0).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2RGB)


def trial_strip(trial: Trial, rows: list[StripRow]) -> np.ndarray:
    placed_at, last = trial.target_frame, len(trial.images) - 1
    target_then = trial.truths[placed_at] == trial.target
    target_now = trial.truth == trial.target
    tiles = [
        caption(overlay(trial.images[placed_at], {TARGET: target_then}, {TARGET: str(trial.k)}),
                f"{trial.level}: placement {trial.k} of {len(trial.placements)}, snapshot {placed_at}"),
        caption(overlay(trial.images[last], {TARGET: target_now} if trial.target_visible else {}, {TARGET: str(trial.k)}),
                f"last snapshot ({last}): " + ("in view" if trial.target_visible else "not in view")),
        caption(depth_picture(trial.depths[last]), "last depth image"),
    ]
    for row in rows:
        named = overlay(trial.images[last], {} if row.mask is None else {TARGET + 1: row.mask}, {TARGET + 1: ""})
        for rule, grasp, _, _ in row.picks:
            if grasp is not None:
                colour, marker = MARKERS[rule]
                cv2.drawMarker(named, grasp.pixel, colour, marker, 12, 2)
        tiles.append(caption(named, f"{row.method}: " + ("no mask named" if row.mask is None else "named mask")))
        for rule, _, outcome, after in row.picks:
            picture = after if after is not None else np.full_like(trial.images[last], 60)
            tiles.append(caption(picture, f"{rule}: {outcome.outcome} ({outcome.detail})"))
    return grid(tiles, 3)
