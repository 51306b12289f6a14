"""Segment-then-track, standing in for the paper's UCN + SIFT: masks from the STOW network run on
each frame alone, then each new mask is linked to the track whose most recent mask shares the most
SIFT matches with it, if at least min_matches; otherwise it starts a new track.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from stow.baselines import segment_frames
from stow.config import TrackerConfig, check_tracker
from stow.track.tracker import check_stow_network, frame_tokens
from stow.track.tracks import Track

RULES = ("hungarian", "greedy")


def descriptors(sift, gray: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """SIFT descriptors [N, 128] of the keypoints inside a boolean mask of a grey uint8 image."""
    _, found = sift.detectAndCompute(gray, mask.astype(np.uint8) * 255)
    return np.zeros((0, 128), np.float32) if found is None else found


def count_matches(query: np.ndarray, reference: np.ndarray, ratio: float = 0.75) -> int:
    """How many query descriptors pass Lowe's ratio test against the reference: nearest neighbour
    closer than ratio x the second nearest (no second neighbour, no test, no match)."""
    if len(query) == 0 or len(reference) < 2:
        return 0
    nearest = np.partition(cdist(query, reference), 1, axis=1)[:, :2]
    return int((nearest[:, 0] < ratio * nearest[:, 1]).sum())


def check_rule(rule: str) -> None:
    if rule not in RULES:
        raise ValueError(f"rule must be one of {RULES}, not {rule!r}")


def assign(counts: np.ndarray, min_matches: int = 5, rule: str = "hungarian") -> np.ndarray:
    """counts [tracks, masks] of matches -> for each mask the track it continues, or -1 for a new
    track. Pairs under min_matches are never linked; "hungarian" maximises the total count of the
    linked pairs, "greedy" links the largest remaining count first."""
    check_rule(rule)
    counts = np.asarray(counts)
    allowed = counts >= min_matches
    linked = np.full(counts.shape[1], -1, dtype=np.int64)
    if rule == "hungarian":
        tracks, masks = linear_sum_assignment(np.where(allowed, counts, 0), maximize=True)
        keep = allowed[tracks, masks]
        linked[masks[keep]] = tracks[keep]
        return linked
    left = np.where(allowed, counts, -1)
    while left.size and left.max() >= 0:
        track, mask = np.unravel_index(np.argmax(left), left.shape)
        linked[mask] = track
        left[track, :] = left[:, mask] = -1
    return linked


def link(images: list[np.ndarray], detections: list[list[tuple[float, np.ndarray]]], min_matches: int = 5,
         rule: str = "hungarian", ratio: float = 0.75) -> list[Track]:
    """Tracks from per-frame (score, boolean mask) detections of RGB images; a track's score is the
    mean score of its detections."""
    sift = cv2.SIFT_create()
    latest: list[np.ndarray] = []  # descriptors of each track's most recent mask
    members: list[list[tuple[int, float, np.ndarray]]] = []
    for t, (image, found) in enumerate(zip(images, detections, strict=True)):
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        new = [descriptors(sift, gray, mask) for _, mask in found]
        counts = np.array([[count_matches(d, ref, ratio) for d in new] for ref in latest])
        counts = counts.reshape(len(latest), len(new))
        for k, track in enumerate(assign(counts, min_matches, rule)):
            if track < 0:
                track = len(members)
                latest.append(new[k])
                members.append([])
            else:
                latest[track] = new[k]
            members[track].append((t, *found[k]))
    tracks = []
    for i, seen in enumerate(members):
        masks = [None] * len(images)
        for t, _, mask in seen:
            masks[t] = mask
        tracks.append(Track(id=i + 1, score=float(np.mean([score for _, score, _ in seen])), masks=masks))
    return tracks


class SiftTracker:
    """Segment-then-track with the tracker's interface: per-frame tokens above the settings' delta_score with
    exclusive masks, as STOWTracker keeps them, linked by SIFT matches."""

    name = "sift"  # as results records name it

    def __init__(self, model, input_size: tuple[int, int], settings: TrackerConfig | None = None, min_matches: int = 5,
                 rule: str = "hungarian", ratio: float = 0.75):
        check_rule(rule)  # fail at construction, not at the first sequence
        check_stow_network(model)
        self.model, self.input_size, self.settings = model.eval(), input_size, settings or TrackerConfig()
        check_tracker(self.settings)  # before any frame is read
        self.min_matches, self.rule, self.ratio = min_matches, rule, ratio

    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        layer = segment_frames(self.model, images, self.input_size, depths)
        detections = [[(token.score, token.payload)
                       for token in frame_tokens(layer, t, image.shape[:2], self.settings.delta_score,
                                                 mask_threshold=self.settings.mask_threshold)]
                      for t, image in enumerate(images)]
        return link(images, detections, self.min_matches, self.rule, self.ratio)
