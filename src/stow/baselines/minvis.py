"""MinVIS (Huang et al., NeurIPS 2022): segment each frame alone, then carry every query slot through
the video by matching each frame's query embeddings to the previous frame's.

The segmenter is the STOW network trained as an image model, with no multi-frame attention and no
tracking losses, which is a config, not separate training code:
`stow train ... model.multi_frame=false loss.contrastive_weight=0 loss.softmax_weight=0`.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from stow.baselines import segment_frames
from stow.config import TrackerConfig, check_tracker
from stow.track.readout import object_masks, object_scores
from stow.track.tracker import check_stow_network
from stow.track.tracks import Track


def match_queries(embeddings: np.ndarray) -> np.ndarray:
    """embeddings [T, Q, C] -> order [T, Q]: order[t, j] is the query of frame t on query-track j.

    Frame 0 keeps its slots; frame t is matched to the track's query at t - 1 (not to frame 0, so
    slow drift is followed) by the Hungarian algorithm on 1 - cosine over all Q queries.
    """
    unit = embeddings / np.maximum(np.linalg.norm(embeddings, axis=-1, keepdims=True), 1e-12)
    frames, queries = unit.shape[:2]
    order = np.empty((frames, queries), dtype=np.int64)
    order[0] = np.arange(queries)
    for t in range(1, frames):
        previous = unit[t - 1, order[t - 1]]
        tracks, slots = linear_sum_assignment(1.0 - previous @ unit[t].T)
        order[t, tracks] = slots
    return order


def track_scores(probabilities: np.ndarray, order: np.ndarray) -> np.ndarray:
    """probabilities [T, Q] object probabilities per frame and query, order from match_queries ->
    [Q] the score of each query-track: its mean probability over all frames."""
    return np.take_along_axis(probabilities, order, axis=1).mean(axis=0)


class MinVIS:
    """MinVIS with the tracker's interface; a frame's mask of a query-track is None where its query
    has object probability at or below the settings' delta_score or an empty mask. Query-tracks with no mask in
    any frame are left out."""

    name = "minvis"  # as results records name it

    def __init__(self, model, input_size: tuple[int, int], settings: TrackerConfig | None = None):
        check_stow_network(model)
        self.model, self.input_size, self.settings = model.eval(), input_size, settings or TrackerConfig()
        check_tracker(self.settings)  # before any frame is read

    @torch.no_grad()
    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        layer = segment_frames(self.model, images, self.input_size, depths)
        order = match_queries(layer["queries"][0].float().cpu().numpy())
        probabilities = object_scores(layer["logits"][0]).cpu().numpy()
        scores = track_scores(probabilities, order)
        masks = [[None] * len(images) for _ in range(order.shape[1])]
        for t, image in enumerate(images):
            frame = object_masks(layer["masks"][0, t], image.shape[:2], self.settings.mask_threshold).cpu().numpy()
            for j, q in enumerate(order[t]):
                if probabilities[t, q] > self.settings.delta_score and frame[q].any():
                    masks[j][t] = frame[q]
        seen = [j for j in range(order.shape[1]) if any(m is not None for m in masks[j])]
        seen.sort(key=lambda j: next(t for t, m in enumerate(masks[j]) if m is not None))
        return [Track(id=i + 1, score=float(scores[j]), masks=masks[j]) for i, j in enumerate(seen)]
