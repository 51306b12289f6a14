"""Tiny real datasets, generated once per test session with the real MuJoCo pipeline, and tiny
untrained networks saved as real weights files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch

from stow.config import load_config
from stow.model.stow import STOW
from stow.sim.generate import GenerateConfig, generate
from stow.weights import save_weights

TINY = dict(width=96, height=72)
BENCHMARKS = Path(__file__).parents[1] / "benchmarks"
TINY_NETWORK = ["model.pretrained=false", "model.hidden_dim=32", "model.num_queries=8", "model.nheads=2",
                "model.dim_feedforward=64", "model.dec_layers=2", "model.mask_dim=16", "model.track_dim=16"]


def benchmark_script(name: str):
    """benchmarks/NAME.py imported as a module, to test its functions (the folder is not a package)."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tiny_network(multi_frame: bool = True, in_channels: int = 3) -> STOW:
    """An untrained STOW network of TINY_NETWORK's size, the same for every call."""
    torch.manual_seed(0)
    overrides = [f"model.multi_frame={str(multi_frame).lower()}", f"model.in_channels={in_channels}"]
    return STOW.from_config(load_config(None, TINY_NETWORK + overrides).model)


def tiny_weights(path: Path, multi_frame: bool = True, in_channels: int = 3) -> Path:
    """tiny_network saved with stow's own save_weights, for an input size of 64x48."""
    model = tiny_network(multi_frame, in_channels)
    return save_weights(path, model, model.cfg, info={"input_size": "64x48"})


@pytest.fixture(scope="session")
def tabletop_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tabletop")
    generate(GenerateConfig(scene="tabletop", split="train", sequences=2, frames=6, seed=3, **TINY), out, progress=False)
    return out


@pytest.fixture(scope="session")
def plain_tabletop_dir(tmp_path_factory) -> Path:
    """tabletop_dir's sequences in the plain look: at the tiny test size the realistic look's noise and
    blur leave too little signal for the tracking terms to fall within a short test run."""
    out = tmp_path_factory.mktemp("tabletop-plain")
    generate(GenerateConfig(scene="tabletop", split="train", sequences=2, frames=6, seed=3, look="plain", **TINY), out,
             progress=False)
    return out


@pytest.fixture(scope="session")
def shelf_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("shelf")
    generate(GenerateConfig(scene="shelf", split="test", sequences=2, frames=4, seed=3, **TINY), out, progress=False)
    return out
