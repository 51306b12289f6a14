"""Tracks of the video-query baselines (Mask2Former-video, VITA): the network runs once over the
whole sequence and each video query is one track, so identity needs no association step. A
track's score is its query's object probability; its mask in a frame is where the mask probability
exceeds the tracker settings' mask_threshold, or None where that is empty. Queries with no mask in
any frame are left out.
"""

from __future__ import annotations

import numpy as np
import torch

from stow.config import TrackerConfig, check_tracker
from stow.model.stow import STOW
from stow.track.readout import object_masks, object_scores
from stow.track.tracker import sequence_input
from stow.track.tracks import Track


def query_tracks(scores: np.ndarray, masks: list[np.ndarray]) -> list[Track]:
    """scores [Q] and per frame bool masks [Q, H, W] -> one Track per query that has a mask in some
    frame, numbered in order of first appearance (ties by score)."""
    per_query = [[frame[q] if frame[q].any() else None for frame in masks] for q in range(len(scores))]
    seen = [q for q, track in enumerate(per_query) if any(m is not None for m in track)]
    seen.sort(key=lambda q: (next(t for t, m in enumerate(per_query[q]) if m is not None), -scores[q]))
    return [Track(id=i + 1, score=float(scores[q]), masks=per_query[q]) for i, q in enumerate(seen)]


class VideoQueryTracker:
    """The video queries of a network that has them (Mask2Former-video, VITA) as tracks; of the tracker
    settings, only mask_threshold applies."""

    name = "video_queries"  # as results records name it

    def __init__(self, model, input_size: tuple[int, int], settings: TrackerConfig | None = None):
        if isinstance(model, STOW):
            raise ValueError("video-query tracking needs the weights of a network with video queries "
                             "(Mask2Former-video, VITA), not STOW's")
        self.model, self.input_size, self.settings = model.eval(), input_size, settings or TrackerConfig()
        check_tracker(self.settings)  # before any frame is read

    @torch.no_grad()
    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        final = self.model(sequence_input(self.model, images, self.input_size, depths)[None])["video_layers"][-1]
        scores = object_scores(final["logits"][0]).cpu().numpy()
        frame_masks = [object_masks(final["masks"][0, t], image.shape[:2], self.settings.mask_threshold).cpu().numpy()
                       for t, image in enumerate(images)]
        return query_tracks(scores, frame_masks)
