"""Train and test draw on disjoint objects and textures, and each video records its split."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stow.data import ytvis
from stow.sim.assets import PROCEDURAL_POOL_SIZE, object_pool
from stow.sim.generate import GenerateConfig, generate
from stow.sim.physics import Physics
from stow.sim.world import compile_world, sample_room


def test_pools_are_disjoint():
    train, test = object_pool("train"), object_pool("test")
    assert len(train) == PROCEDURAL_POOL_SIZE["train"] and len(test) == PROCEDURAL_POOL_SIZE["test"]
    assert not {a.asset_id for a in train} & {a.asset_id for a in test}
    assert not {a.texture_seed for a in train} & {a.texture_seed for a in test}
    assert {a.kind for a in train} == {"box", "can", "bottle", "pouch", "tube"}
    assert all(a.licence.startswith("MIT") for a in train + test)


def _pool_digest() -> list:
    return [[a.asset_id, a.kind, a.texture_seed, [list(p.size) for p in a.parts]]
            for split in ("train", "test") for a in object_pool(split)[::37]]


def test_pools_are_stable():
    """Another process, with another salt for Python's hash(), draws the very same objects."""
    code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            "from test_assets import _pool_digest; print(json.dumps(_pool_digest()))")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONHASHSEED"}  # a random salt there
    there = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert json.loads(there.stdout) == _pool_digest()


def test_datasets_use_only_their_split(tabletop_dir, shelf_dir):
    for root, split in ((tabletop_dir, "train"), (shelf_dir, "test")):
        pool = {a.asset_id for a in object_pool(split)}
        for video in ytvis.load(root / "annotations.json")["videos"]:
            assert video["split"] == split
            assert {o["asset_id"] for o in video["objects"]} <= pool


def test_scans_are_opt_in_and_carry_their_licence():
    assert all(a.source == "procedural" for a in object_pool("train"))
    with pytest.warns(UserWarning, match="non-commercial"):
        hope = object_pool("train", ("hope",))
    assert len(hope) == 5 and all("NC" in a.licence and a.mesh_file.is_file() for a in hope)
    with pytest.warns(UserWarning, match="non-commercial"):
        test_scans = object_pool("test", ("hope", "scanned"))
    assert not {a.asset_id for a in hope} & {a.asset_id for a in test_scans}
    with pytest.raises(ValueError, match="unknown asset sources"):
        object_pool("train", ("turbosquid",))


def test_scanned_objects_render_at_their_real_size(tmp_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        generate(GenerateConfig(scene="tabletop", split="train", sequences=1, frames=3, width=64, height=48,
                                sources=("hope",)), tmp_path, progress=False)
    data = ytvis.load(tmp_path / "annotations.json")
    assert {o["source"] for o in data["videos"][0]["objects"]} == {"hope"}
    assert sum(seg is not None for a in data["annotations"] for seg in a["segmentations"]) >= 3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        milk = [a for a in object_pool("test", ("hope",)) if a.asset_id == "hope-yellow_milk"]
    rng = np.random.default_rng(0)
    physics = Physics(compile_world(sample_room("tabletop", rng), milk, rng, 64, 48))
    assert 0.17 < 2 * physics.half_extents[0].max() < 0.21  # a 19 cm milk carton, not 19 m
