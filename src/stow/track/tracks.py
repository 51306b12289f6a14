"""What every tracker makes, and what makes one a tracker: `stow track`, the benchmark and the picking
experiment run any `Tracker` (STOW's, the baselines') the same way, a whole sequence in, tracks out."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from stow.config import TrackerConfig
from stow.model.stow import SegmentationNetwork


@dataclass
class Track:
    """One object through a sequence: its id (1, 2, ... in order of first appearance), its score
    (mean existence score over the frames it was seen in) and one mask or None per frame."""

    id: int
    score: float
    masks: list = field(default_factory=list)


class Tracker(Protocol):
    name: str  # the tracking rule, as results records name it
    model: SegmentationNetwork
    input_size: tuple[int, int]  # (w, h) the network takes
    settings: TrackerConfig

    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        """RGB frames of one sequence (and depth images in metres, for RGB-D networks) -> its tracks."""
