"""Tiny real datasets, generated once per test session with the real MuJoCo pipeline."""

from __future__ import annotations

from pathlib import Path

import pytest

from stow.sim.generate import GenerateConfig, generate

TINY = dict(width=96, height=72)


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
