"""The STOW associator (paper, appendix "Associator").

Frame by frame: keep the object tokens whose score exceeds delta_score; compare each with every
trajectory in the bank (similarity = the largest cosine between the token's tracking embedding and
any member of the trajectory); solve a Hungarian assignment that maximises total similarity, with
one false-alarm row per token at the constant similarity delta_match; tokens assigned to a
false-alarm row open new trajectories.

The paper's public code compares only each trajectory's latest member; `similarity="latest"`
reproduces that.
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


@dataclass
class Trajectory:
    id: int
    members: list[Token] = field(default_factory=list)

    @property
    def score(self) -> float:
        return float(np.mean([m.score for m in self.members]))


class Associator:
    def __init__(self, delta_score: float = TrackerConfig.delta_score, delta_match: float = TrackerConfig.delta_match,
                 similarity: str = TrackerConfig.similarity):
        check_tracker(TrackerConfig(delta_score=delta_score, delta_match=delta_match, similarity=similarity),
                      "associator")
        self.delta_score, self.delta_match, self.similarity = delta_score, delta_match, similarity
        self.trajectories: list[Trajectory] = []

    def _similarity(self, embeddings: np.ndarray) -> np.ndarray:
        """[trajectories, tokens] similarities under the chosen rule."""
        rows = []
        for trajectory in self.trajectories:
            members = [trajectory.members[-1]] if self.similarity == "latest" else trajectory.members
            bank = np.stack([m.embedding for m in members])
            rows.append((bank @ embeddings.T).max(axis=0))
        return np.array(rows).reshape(len(self.trajectories), len(embeddings))

    def step(self, tokens: list[Token]) -> list[int]:
        """Associate one frame's tokens; returns the trajectory id of each kept token, in the order
        of `tokens`, and -1 for tokens below delta_score."""
        kept = [k for k, token in enumerate(tokens) if token.score > self.delta_score]
        ids = [-1] * len(tokens)
        if not kept:
            return ids
        embeddings = np.stack([tokens[k].embedding for k in kept]).astype(np.float64)
        similarity = np.vstack([self._similarity(embeddings), np.full((len(kept), len(kept)), self.delta_match)])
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
            ids[kept[col]] = trajectory.id
        return ids
