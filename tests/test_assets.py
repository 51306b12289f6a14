"""Train and test draw on disjoint objects and textures, and each video records its split."""

from __future__ import annotations

from stow.data import ytvis
from stow.sim.assets import PROCEDURAL_POOL_SIZE, object_pool


def test_pools_are_disjoint():
    train, test = object_pool("train"), object_pool("test")
    assert len(train) == PROCEDURAL_POOL_SIZE["train"] and len(test) == PROCEDURAL_POOL_SIZE["test"]
    assert not {a.asset_id for a in train} & {a.asset_id for a in test}
    assert not {a.texture_seed for a in train} & {a.texture_seed for a in test}
    assert {a.kind for a in train} == {"box", "can", "bottle", "pouch", "tube"}
    assert all(a.licence.startswith("MIT") for a in train + test)


def test_pools_are_stable():
    assert object_pool("test")[7] == object_pool("test")[7]


def test_datasets_use_only_their_split(tabletop_dir, shelf_dir):
    for root, split in ((tabletop_dir, "train"), (shelf_dir, "test")):
        pool = {a.asset_id for a in object_pool(split)}
        for video in ytvis.load(root / "annotations.json")["videos"]:
            assert video["split"] == split
            assert {o["asset_id"] for o in video["objects"]} <= pool
