"""Scoring picks. A pick succeeds when the requested object, and only it, is lifted, or when the
method says the object is not in view and it is not. Failures are split by their cause:

- wrong object: the method named a mask of another object, or of anything when the requested
  object is not in view (a tracking error);
- failed grasp: the mask is mostly the requested object, but the cup did not lift it alone
  (segmentation or grasp point: no contact, no seal, dropped, or other objects came along);
- nothing found: the requested object is in view but the method names no mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest

from stow.robot.suction import PickResult
from stow.robot.trial import Trial

OUTCOMES = ("success", "wrong object", "failed grasp", "nothing found")


@dataclass
class Outcome:
    outcome: str  # one of OUTCOMES
    detail: str  # what happened, in a few words


def mask_owner(mask: np.ndarray, truth: np.ndarray) -> int:
    """The object (pool index) most of a mask's pixels show, or -1 when most show none."""
    ids = truth[mask]
    if ids.size == 0:
        return -1
    values, counts = np.unique(ids, return_counts=True)
    return int(values[np.argmax(counts)])


def score_pick(trial: Trial, mask: np.ndarray | None, result: PickResult | None) -> Outcome:
    """The outcome of a method's answer `mask` and, when it named one, the cup's `result` (None
    when no grasp point could be found on the mask)."""
    if mask is None:
        return Outcome("nothing found", "object in view") if trial.target_visible else Outcome("success", "absent, said so")
    if not trial.target_visible:
        reason = "removed" if not trial.physics.active[trial.target] else "hidden"
        return Outcome("wrong object", f"object {reason}, a mask named")
    if result is not None and result.lifted == [trial.target]:
        return Outcome("success", "lifted")
    owner = mask_owner(mask, trial.truth)
    if owner != trial.target:
        return Outcome("wrong object", "mask on another object" if owner >= 0 else "mask on no object")
    if result is None:
        return Outcome("failed grasp", "no depth on the mask")
    if result.failure is not None:
        return Outcome("failed grasp", result.failure)
    return Outcome("failed grasp", "lifted another object" if trial.target not in result.lifted else "lifted several")


def success_interval(successes: int, trials: int) -> tuple[float, float]:
    """The 95% Wilson score interval of a success rate."""
    interval = binomtest(successes, trials).proportion_ci(confidence_level=0.95, method="wilson")
    return float(interval.low), float(interval.high)


def format_rate(successes: int, trials: int) -> str:
    """e.g. 'success: 83.0% (78.1-87.2, 200 trials)'."""
    if trials == 0:
        return "success: - (0 trials)"
    low, high = success_interval(successes, trials)
    return f"success: {100 * successes / trials:.1f}% ({100 * low:.1f}-{100 * high:.1f}, {trials} trials)"
