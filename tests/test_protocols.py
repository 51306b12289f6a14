"""The paper's two protocols on real MuJoCo worlds: schedules, settling, no interpenetration."""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
import pytest

from stow.data import ytvis
from stow.sim.assets import object_pool
from stow.sim.generate import SHELF_KIND_WEIGHT, GenerateConfig, generate
from stow.sim.physics import Physics, matrix_from_quat
from stow.sim.protocols import MAX_PENETRATION, EventRates, ShelfBin, Tabletop, place_occluder
from stow.sim.render import Camera
from stow.sim.world import compile_world, sample_room


def _world(scene, count, seed, split="train"):
    """A world drawn as `generate` draws one: shelf bins get mostly boxes."""
    rng = np.random.default_rng(seed)
    room = sample_room(scene, rng)
    pool = object_pool(split)
    weights = np.array([SHELF_KIND_WEIGHT[a.kind] if scene == "shelf" else 1.0 for a in pool])
    chosen = [pool[k] for k in rng.choice(len(pool), size=count, replace=False, p=weights / weights.sum())]
    return Physics(compile_world(room, chosen, rng, 64, 48)), room, chosen, rng


def test_tabletop_schedule_adds_ten_then_shuffles(tmp_path):
    generate(GenerateConfig(scene="tabletop", sequences=1, frames=15, width=48, height=36, seed=11), tmp_path, progress=False)
    video = ytvis.load(tmp_path / "annotations.json")["videos"][0]
    added = [len(f["events"]["added"]) for f in video["frames"]]
    assert added == [1] * 10 + [0] * 5
    assert len(video["objects"]) == 10
    for frame in video["frames"][10:]:
        events = frame["events"]
        assert events["moved"] or events["flipped"] or events["removed"]
    assert sum(len(f["events"]["moved"]) + len(f["events"]["flipped"]) for f in video["frames"][1:10]) > 0


def test_tabletop_scenes_settle_without_interpenetration():
    physics, room, chosen, rng = _world("tabletop", 8, seed=5)
    protocol = Tabletop(physics, room, [a.kind for a in chosen], rng, EventRates(move=0.5, flip=0.3, remove=0.0))
    for t, events in enumerate(protocol.frames(12)):
        assert physics.max_penetration() <= MAX_PENETRATION
        active = np.flatnonzero(physics.active)
        assert len(active) == min(t + 1, 8)
        later = copy.copy(physics.data)
        mujoco.mj_step(physics.model, later, nstep=250)  # half a second more changes nothing: settled
        for i in active:
            pos, _ = physics.pose(i)
            adr = physics.qpos_adr[i]
            assert pos[2] > 0, "objects rest on the table, not below it"
            assert np.linalg.norm(later.qpos[adr : adr + 3] - pos) < 0.003


def test_shelf_starts_nearly_full_and_keeps_books_upright():
    physics, room, chosen, rng = _world("shelf", 16, seed=2)
    protocol = ShelfBin(physics, room, rng, EventRates(remove=0.0))
    frames = protocol.frames(6)
    first = next(frames)
    assert len(first.added) == max(3, protocol.capacity - 1)  # this bin has room for that many
    for i in first.added:
        _, quat = physics.pose(i)
        shortest = matrix_from_quat(quat)[:, np.argmin(physics.half_extents[i])]
        assert abs(shortest[0]) > 0.7, "books stand with their shortest side along the row; they may lean"
    assert physics.max_penetration() <= MAX_PENETRATION
    for events in frames:
        assert not events.removed
        assert physics.max_penetration() <= MAX_PENETRATION
    width, depth, _ = room.bin_size
    for i in np.flatnonzero(physics.active):
        pos, _ = physics.pose(i)
        assert -width / 2 - 0.005 < pos[0] < width / 2 + 0.005 and 0 < pos[1] < depth
    assert int(physics.active.sum()) <= protocol.capacity <= 5 and len(protocol.stowed) == int(physics.active.sum())


def test_shelf_tries_every_candidate_until_one_fits():
    # in these worlds the first, thickness-matched candidate does not fit at some point: in the first
    # frame of the first one, for the later insertion in the second
    for seed in (2, 0):
        physics, room, _, rng = _world("shelf", 16, seed, split="test")
        protocol = ShelfBin(physics, room, rng, EventRates(insert=1.0, remove=0.0))
        frames = protocol.frames(4)
        assert len(next(frames).added) == max(3, protocol.capacity - 1)
        list(frames)
        assert len(protocol.stowed) == protocol.capacity


def test_shelf_without_a_fitting_object_says_so():
    physics, room, _, rng = _world("shelf", 4, seed=0)
    tiny_bin = dataclasses.replace(room, bin_size=(0.05, 0.05, 0.05))
    with pytest.raises(ValueError, match="fits its shelf bin"):
        next(ShelfBin(physics, tiny_bin, rng, EventRates()).frames(2))


def test_visible_fractions_leave_the_occluder_in_place():
    physics, room, chosen, rng = _world("tabletop", 3, seed=1)
    protocol = Tabletop(physics, room, [a.kind for a in chosen], rng, EventRates())
    next(protocol.frames(3))
    place_occluder(physics, room, rng)
    body = physics.model.body("occluder").id
    pose = physics.data.xpos[body].copy(), physics.data.xquat[body].copy()
    camera = Camera(physics, 64, 48)
    try:
        camera.visible_fractions()
    finally:
        camera.close()
    assert np.array_equal(physics.data.xpos[body], pose[0]) and np.array_equal(physics.data.xquat[body], pose[1])


def test_removals_and_occluder_can_be_forced_and_switched_off(tmp_path):
    cfg = GenerateConfig(scene="tabletop", sequences=1, frames=8, width=48, height=36,
                         rates=EventRates(remove=1.0, occlude=1.0))
    generate(cfg, tmp_path / "on", progress=False)
    frames = ytvis.load(tmp_path / "on/annotations.json")["videos"][0]["frames"]
    assert any(f["events"]["removed"] for f in frames) and all(f["occluder"] for f in frames)
    cfg = GenerateConfig(scene="tabletop", sequences=1, frames=8, width=48, height=36,
                         rates=EventRates(remove=0.0, occlude=0.0))
    generate(cfg, tmp_path / "off", progress=False)
    frames = ytvis.load(tmp_path / "off/annotations.json")["videos"][0]["frames"]
    assert not any(f["events"]["removed"] or f["occluder"] for f in frames)
