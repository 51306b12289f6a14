"""Tiny real datasets, generated once per test session with the real MuJoCo pipeline."""

from __future__ import annotations

from pathlib import Path

import pytest

from stow.sim.generate import GenerateConfig, generate

TINY = dict(width=96, height=72)
TINY_NETWORK = ["model.pretrained=false", "model.hidden_dim=32", "model.num_queries=8", "model.nheads=2",
                "model.dim_feedforward=64", "model.dec_layers=2", "model.mask_dim=16", "model.track_dim=16"]


@pytest.fixture(scope="session")
def tabletop_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tabletop")
    generate(GenerateConfig(scene="tabletop", split="train", sequences=2, frames=6, seed=3, **TINY), out, progress=False)
    return out


@pytest.fixture(scope="session")
def shelf_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("shelf")
    generate(GenerateConfig(scene="shelf", split="test", sequences=2, frames=4, seed=3, **TINY), out, progress=False)
    return out
