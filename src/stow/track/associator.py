"""The STOW associator (paper, appendix "Associator").

Frame by frame: keep the object tokens whose score exceeds delta_score; compare each with every
trajectory in the bank (similarity = the largest cosine between the token's tracking embedding and
any member of the trajectory); solve a Hungarian assignment that maximises total similarity, with
one false-alarm row per token at the constant similarity delta_match; tokens assigned to a
false-alarm row open new trajectories.

The paper's public code compares only each trajectory's latest member; `similarity="latest"`
reproduces that. `similarity="mean"` compares the token with the mean of the trajectory's members
(its direction), which one odd view moves less than it moves the max.

Two further cues, off by default as in the paper. `colour_weight` adds that weight times the
similarity of the token's colour histogram (stow.track.colour) with the trajectory's, by the same
rule as the embeddings: appearance a learnt embedding may hold too little of, a depth-fed
network's least. `overlap_weight` adds that weight times the IoU of the token's footprint (its
mask, coarsened) with its trajectory's latest one, so an object that stays where it was keeps its
id when its appearance drifts. It needs a camera that stays put between frames; a moved object
gets no bonus and is matched on appearance alone. The risk is the converse: a new object put where
a removed one stood gets the bonus of the old trajectory (whose footprint stays until it is seen
again), and takes its id unless its appearance says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from stow.config import TrackerConfig, check_tracker


@dataclass
class Token:
    """One object token of one frame: its score, unit tracking embedding and anything to carry."""

    frame: int
    score: float
    embedding: np.ndarray
    payload: object = None  # e.g. the token's mask; the associator never looks at it
    footprint: np.ndarray | None = None  # where it is in its frame, a boolean map of one size for a sequence
    colour: np.ndarray | None = None  # its colour histogram, a unit vector (stow.track.colour)


@dataclass
class Trajectory:
    id: int
    members: list[Token] = field(default_factory=list)
    footprint: np.ndarray | None = None  # its latest member's, kept when members drop theirs

    @property
    def score(self) -> float:
        return float(np.mean([m.score for m in self.members]))


class Associator:
    def __init__(self, delta_score: float = TrackerConfig.delta_score, delta_match: float = TrackerConfig.delta_match,
                 similarity: str = TrackerConfig.similarity, overlap_weight: float = TrackerConfig.overlap_weight,
                 colour_weight: float = TrackerConfig.colour_weight):
        check_tracker(TrackerConfig(delta_score=delta_score, delta_match=delta_match, similarity=similarity,
                                    overlap_weight=overlap_weight, colour_weight=colour_weight), "associator")
        self.delta_score, self.delta_match, self.similarity = delta_score, delta_match, similarity
        self.overlap_weight, self.colour_weight = overlap_weight, colour_weight
        self.trajectories: list[Trajectory] = []

    @classmethod
    def of(cls, settings: TrackerConfig) -> Associator:
        """An associator with a tracker's settings."""
        return cls(settings.delta_score, settings.delta_match, settings.similarity, settings.overlap_weight,
                   settings.colour_weight)

    def _similarity(self, tokens: list[Token]) -> np.ndarray:
        """[trajectories, tokens] similarities of the embeddings under the chosen rule, plus the colour
        and overlap terms."""
        similarity = self._by_rule(tokens, "embedding")
        if self.colour_weight and self.trajectories:
            similarity += self.colour_weight * self._by_rule(tokens, "colour")
        if self.overlap_weight and self.trajectories:
            similarity += self.overlap_weight * self._overlap(tokens)
        return similarity

    def _by_rule(self, tokens: list[Token], vector: str) -> np.ndarray:
        """[trajectories, tokens] cosines of the tokens' unit vectors `vector` (an attribute of Token)
        with each trajectory's members' under the chosen rule: the largest, the latest's, or the mean's."""
        ours = np.stack([getattr(t, vector) for t in tokens]).astype(np.float64)
        rows = []
        for trajectory in self.trajectories:
            if self.similarity == "mean":
                mean = np.sum([getattr(m, vector) for m in trajectory.members], axis=0)
                rows.append(mean / max(np.linalg.norm(mean), 1e-12) @ ours.T)
                continue
            members = [trajectory.members[-1]] if self.similarity == "latest" else trajectory.members
            bank = np.stack([getattr(m, vector) for m in members])
            rows.append((bank @ ours.T).max(axis=0))
        return np.array(rows).reshape(len(self.trajectories), len(tokens))

    def _overlap(self, tokens: list[Token]) -> np.ndarray:
        """[trajectories, tokens] IoU of each token's footprint with each trajectory's latest one."""
        ours = np.stack([t.footprint.ravel() for t in tokens]).astype(np.float32)
        theirs = np.stack([t.footprint.ravel() for t in self.trajectories]).astype(np.float32)
        intersection = theirs @ ours.T
        union = theirs.sum(1)[:, None] + ours.sum(1)[None, :] - intersection
        return intersection / np.maximum(union, 1)

    def step(self, tokens: list[Token]) -> list[int]:
        """Associate one frame's tokens; returns the trajectory id of each kept token, in the order
        of `tokens`, and -1 for tokens below delta_score."""
        kept = [k for k, token in enumerate(tokens) if token.score > self.delta_score]
        ids = [-1] * len(tokens)
        if not kept:
            return ids
        if self.overlap_weight and any(tokens[k].footprint is None for k in kept):
            raise ValueError("overlap_weight needs every token's footprint (Token.footprint)")
        if self.colour_weight and any(tokens[k].colour is None for k in kept):
            raise ValueError("colour_weight needs every token's colour histogram (Token.colour)")
        similarity = np.vstack([self._similarity([tokens[k] for k in kept]),
                                np.full((len(kept), len(kept)), self.delta_match)])
        rows, cols = linear_sum_assignment(-similarity)
        existing = len(self.trajectories)
        for row, col in sorted(zip(rows, cols), key=lambda rc: rc[1]):
            token = tokens[kept[col]]
            if row < existing:
                trajectory = self.trajectories[row]
            else:
                trajectory = Trajectory(id=len(self.trajectories) + 1)
                self.trajectories.append(trajectory)
            trajectory.members.append(token)
            trajectory.footprint = token.footprint
            ids[kept[col]] = trajectory.id
        return ids
