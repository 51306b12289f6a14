"""Which mask each method names for "the object placed k-th", in a trial's last snapshot.

A tracker sees the whole sequence and returns tracks; the robot knows after which snapshot each
placement was photographed, so the k-th placed object is the track that first appears in that
snapshot (the highest-scoring one if several do), and its mask in the last snapshot is the answer,
or none when that track is not seen there, or no track starts there. `oracle` answers from the
ground truth, which separates perception from grasping.

Learned methods are those of the registry (stow.methods). Only weights of STOW's own training
run ship (stow.pretrained); the others need the weights of their run, e.g. from `stow benchmark`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stow.methods import METHODS, Method, load_tracker
from stow.names import chosen
from stow.pretrained import describe, shipped, weights_for_data
from stow.robot.trial import VISIBLE_PIXELS, Trial
from stow.track.tracks import Track

ORACLE = "oracle"
ALIASES = {"stow-no-mfa": "stow-single-frame"}  # the name for the ablation
SHIPPED_RUN = "stow"  # the training run whose weights stow ships


def newborn_track(tracks: list[Track], frame: int) -> Track | None:
    """The highest-scoring track first seen in `frame`, or None if no track starts there."""
    born = [t for t in tracks if next((i for i, m in enumerate(t.masks) if m is not None), None) == frame]
    return max(born, key=lambda t: (t.score, -t.id), default=None)


class Oracle:
    name = ORACLE
    weights = None

    def name_target(self, trial: Trial) -> np.ndarray | None:
        mask = trial.truth == trial.target
        return mask if mask.sum() >= VISIBLE_PIXELS else None


class TrackingMethod:
    """A benchmark method with its weights, naming the k-th placed object from its tracks."""

    def __init__(self, method: Method, weights: Path, device: str = "cpu"):
        self.name, self.weights = method.name, Path(weights)
        self.tracker = load_tracker(weights, device, method=method.name)  # with the weights' tracker settings, as stow track

    def name_target(self, trial: Trial) -> np.ndarray | None:
        depths = trial.depths if self.tracker.model.cfg.in_channels == 4 else None
        track = newborn_track(self.tracker.track(trial.images, depths), trial.target_frame)
        return None if track is None else track.masks[-1]


def _missing_weights(method: Method, scene: str) -> str:
    training = " ".join(method.overrides) or "the scene's config as it is"
    return (f"--method {method.name} has no shipped weights (stow ships those of STOW's own training run only); pass "
            f"--weights {method.name}=FILE with the weights of its training run '{method.run}' ({training}), e.g. "
            f"runs/benchmark/{scene}/{method.run}/weights.safetensors as `stow benchmark --scene {scene}` writes them")


def default_weights(method: Method, scene: str) -> Path:
    """The shipped weights a method uses without --weights: those of its scene, RGB-D where shipped."""
    if method.run != SHIPPED_RUN:
        raise ValueError(_missing_weights(method, scene))
    if not any(s == scene for s, _ in shipped()):
        present = ", ".join(describe(*key) for key in shipped()) or "none"
        raise ValueError(f"--method {method.name}: no shipped {scene} weights in this installation (shipped: {present}); "
                         f"pass --weights {method.name}=FILE, e.g. the weights.safetensors of a `stow train` run on "
                         f"{scene} data")
    return weights_for_data(scene, has_depth=True)


def parse_weights(items: list[str], learned: list[str]) -> dict[str, Path]:
    """--weights arguments: METHOD=FILE, or one bare FILE when a single learned method is asked for."""
    files: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep:
            if len(learned) != 1:
                raise ValueError(f"--weights {item}: with {len(learned)} learned methods, say whose weights these are, "
                                 "as --weights METHOD=FILE")
            name, path = learned[0], item
        name = ALIASES.get(name, name)
        if name not in learned:
            raise ValueError(f"--weights {item}: {name!r} is not one of the learned methods asked for "
                             f"({', '.join(learned) or 'none'})")
        files[name] = Path(path)
    return files


def resolve_methods(names: str, scene: str, weights: list[str] = (), device: str = "cpu") -> list:
    """The methods of a comma-separated list, each with its weights, in the order given; every
    name and weights file is checked before any is loaded."""
    choices = {ORACLE: ORACLE, **{name: name for name in METHODS}, **ALIASES}
    asked = chosen(names, choices, "--method")
    if len(set(asked)) != len(asked):
        raise ValueError(f"--method {names} names a method twice")
    learned = [n for n in asked if n != ORACLE]
    given = parse_weights(list(weights), learned)
    files = {n: given.get(n) or default_weights(METHODS[n], scene) for n in learned}
    for name, path in files.items():
        if not Path(path).is_file():
            raise FileNotFoundError(f"--weights for {name}: {path} not found")
    return [Oracle() if n == ORACLE else TrackingMethod(METHODS[n], files[n], device) for n in asked]
