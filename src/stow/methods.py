"""The registry of methods: every method stow can train and track with, by name.

A method is a network (the class a weights file's model.architecture names, trained by its own
objective) read out by a tracker (how the network's output becomes tracks), with the tracker
settings it fixes and the config overrides of the run that trains it. Training, `stow track
--method`, `stow benchmark` and `stow pick` all look methods up here, so nothing below this module
branches on a method's name: the networks, criteria and trackers only know their own part.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import torch

from stow.baselines.minvis import MinVIS
from stow.baselines.sift import SiftTracker
from stow.baselines.video_queries import VideoQueryTracker
from stow.config import Config, ModelConfig, TrackerConfig, tracker_config
from stow.model.mask2former_video import Mask2FormerVideo
from stow.model.stow import STOW, SegmentationNetwork
from stow.model.vita import VITA
from stow.names import chosen
from stow.track.tracker import STOWTracker
from stow.train.losses import STOWCriterion
from stow.train.loop import run_training
from stow.train.video_losses import VideoCriterion, VITACriterion
from stow.weights import input_size, load_weights, saved_model_config, tracker_settings


@dataclass(frozen=True)
class Architecture:
    """A network family, as model.architecture names it: its class and the objective that trains it."""

    name: str
    network: type[SegmentationNetwork]
    criterion: type[torch.nn.Module]


ARCHITECTURES = {a.name: a for a in (
    Architecture("stow", STOW, STOWCriterion),
    Architecture("mask2former_video", Mask2FormerVideo, VideoCriterion),
    Architecture("vita", VITA, VITACriterion),
)}

# no multi-frame attention and no tracking terms: MinVIS's image model; in VITA, its frame decoder's objective
FRAME_LOSSES_ONLY = ("model.multi_frame=false", "loss.contrastive_weight=0", "loss.softmax_weight=0")


# where each of a method's `paper` figures (AP, AP50) comes from
PAPER_SOURCES = {
    "shelf_real": "Table 1: shelf, trained on synthetic data, tested on real data, ResNet-50",
    "tabletop_real": "Table 1: tabletop, trained on synthetic data, tested on real data, ResNet-50",
    "tabletop_syn": "appendix table: synthetic tabletop validation set (unseen objects), video AP",
    "tabletop_syn_image": "appendix table: synthetic tabletop validation set, image AP (UCN for segment-then-track)",
}


@dataclass(frozen=True)
class Method:
    name: str
    title: str
    tracker: type  # a stow.track.tracks.Tracker, built as tracker(network, input_size, settings)
    architecture: str = "stow"  # the network it tracks with (a key of ARCHITECTURES)
    training: tuple[str, ...] = ()  # config overrides, besides the architecture, of the run that trains it
    run: str = "stow"  # that run's name: methods that differ only in how they track share one
    settings: dict = field(default_factory=dict)  # tracker settings it fixes, over the weights file's
    requires: dict = field(default_factory=dict)  # network settings (model.*) the weights must have been trained with
    paper: dict = field(default_factory=dict)  # the paper's figures for it, by PAPER_SOURCES key

    @property
    def overrides(self) -> tuple[str, ...]:
        """The config overrides of its training run, on top of a scene's config."""
        named = () if self.architecture == ModelConfig.architecture else (f"model.architecture={self.architecture}",)
        return named + self.training


METHODS = {m.name: m for m in (
    Method("stow", "STOW", STOWTracker,
           paper={"shelf_real": (55.6, 81.3), "tabletop_real": (49.7, 75.4), "tabletop_syn": (74.1, 89.3),
                  "tabletop_syn_image": (87.6, 95.3)}),
    Method("stow-single-frame", "STOW without multi-frame attention", STOWTracker,
           training=("model.multi_frame=false",), run="stow-single-frame", requires={"multi_frame": False},
           paper={"shelf_real": (51.8, 78.7), "tabletop_real": (44.4, 68.5)}),
    Method("stow-latest-member", "STOW, latest-member similarity (public code's rule)", STOWTracker,
           # the public code's associator, whatever the file's: with the extra terms off, the paper's delta_match too,
           # as a file's own is tuned for the summed similarity of its terms and may exceed any cosine
           settings={"similarity": "latest", "overlap_weight": 0.0, "colour_weight": 0.0,
                     "delta_match": TrackerConfig.delta_match}),
    Method("minvis", "MinVIS", MinVIS, training=FRAME_LOSSES_ONLY, run="per-frame", requires={"multi_frame": False},
           paper={"shelf_real": (6.3, 21.2), "tabletop_real": (0.7, 0.0), "tabletop_syn": (0.3, 2.6),
                  "tabletop_syn_image": (82.4, 91.8)}),
    Method("mask2former-video", "Mask2Former-video", VideoQueryTracker, "mask2former_video", FRAME_LOSSES_ONLY,
           run="mask2former-video",
           paper={"shelf_real": (35.0, 66.1), "tabletop_real": (27.7, 56.7), "tabletop_syn": (71.6, 83.7),
                  "tabletop_syn_image": (72.8, 82.6)}),
    Method("vita", "VITA", VideoQueryTracker, "vita", FRAME_LOSSES_ONLY, run="vita",
           paper={"shelf_real": (42.7, 70.1), "tabletop_real": (26.6, 55.0), "tabletop_syn": (69.4, 81.9),
                  "tabletop_syn_image": (70.6, 80.2)}),
    Method("sift", "Segment-then-track (SIFT)", SiftTracker, training=FRAME_LOSSES_ONLY, run="per-frame",
           paper={"tabletop_syn_image": (67.3, 82.9)}),  # the paper's UCN, image AP only
)}


def parse_methods(text: str | None) -> list[Method]:
    """A comma-separated list of method names (None = all), in the order given."""
    return list(METHODS.values()) if text is None else chosen(text, METHODS, "method")


def architecture(cfg: ModelConfig) -> Architecture:
    if cfg.architecture not in ARCHITECTURES:
        raise ValueError(f"model.architecture must be one of {sorted(ARCHITECTURES)}, not {cfg.architecture!r}")
    return ARCHITECTURES[cfg.architecture]


def build_network(cfg: ModelConfig) -> SegmentationNetwork:
    """The untrained network `cfg.architecture` names."""
    return architecture(cfg).network(cfg)


def load_network(path: str | Path, device: str | torch.device = "cpu") -> SegmentationNetwork:
    """The network a weights file describes, with its weights, ready to run."""
    cfg = saved_model_config(path)
    cfg.pretrained = False  # the file holds every weight; no ImageNet file needed
    return load_weights(build_network(cfg), path).to(device).eval()


def train(cfg: Config, resume: bool = False, progress: bool = True) -> Path:
    """Train the network cfg.model.architecture names with its own objective (stow.train.loop);
    returns the final weights file."""
    return run_training(cfg, architecture(cfg.model), resume, progress)


def default_method(cfg: ModelConfig) -> Method:
    """The method a network's weights track with when none is named: the first of its architecture."""
    return next(m for m in METHODS.values() if m.architecture == cfg.architecture)


def check_weights(method: Method, cfg: ModelConfig, weights: str | Path) -> None:
    """Refuse the weights of a network the method does not track with: another architecture, or one
    trained without the network settings it requires (stow-single-frame on multi-frame weights)."""
    pass_run = f"pass the weights of its training run ({' '.join(method.overrides) or 'the config as it is'})"
    if cfg.architecture != method.architecture:
        raise ValueError(f"--method {method.name} tracks with {method.architecture} weights, but {weights} holds a "
                         f"{cfg.architecture} network; {pass_run}")
    for name, value in method.requires.items():
        if getattr(cfg, name) != value:
            raise ValueError(f"--method {method.name} tracks with weights trained with model.{name}={_yaml(value)}, "
                             f"but {weights} holds a network with model.{name}={_yaml(getattr(cfg, name))}; {pass_run}")


def _yaml(value) -> str:
    """A setting as an override writes it (false, not False)."""
    return json.dumps(value)


def load_tracker(weights: str | Path, device: str | torch.device = "cpu", *, method: str | None = None, **settings):
    """A tracker of `method` (default: the one of the weights' network) for a weights file, at the input
    size the network was trained with. Tracker settings: the file's, then the method's, then `settings`."""
    if method is not None and method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    cfg = saved_model_config(weights)
    chosen_method = METHODS[method] if method is not None else default_method(cfg)
    check_weights(chosen_method, cfg, weights)
    network = load_network(weights, device)
    return chosen_method.tracker(network, input_size(weights), method_settings(weights, chosen_method, **settings))


def method_settings(weights: str | Path, method: Method, **settings) -> TrackerConfig:
    """The tracker settings `method` runs a weights file with: the file's, then the method's, then `settings`."""
    values = {**dataclasses.asdict(tracker_settings(weights)), **method.settings, **settings}
    return tracker_config(values, "tracker settings")
