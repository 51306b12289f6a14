"""The realistic look changes how frames look and nothing else: objects, poses, events and masks are
those of the plain look; its depth behaves like a stereo camera; its photos ship with the package."""

from __future__ import annotations

import fnmatch
import importlib.resources
import json
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from stow.benchmark.run import describe_data
from stow.data import ytvis
from stow.sim.camera_effects import CameraResponse
from stow.sim.depth_sensor import DepthSensor, stereo_shadow
from stow.sim.generate import GenerateConfig, _build_scene, generate
from stow.sim.lighting import BRIGHTNESS_CHANGE, KELVIN_CHANGE, emitters, kelvin_to_rgb, relight, sample_lights
from stow.sim.materials import PHOTOS, photo
from stow.sim.world import set_lights

from conftest import TINY

FLAT_SENSOR = DepthSensor(baseline=0.055, focal=600.0, subpixel=1 / 32, disparity_noise=0.06, window=4.0,
                          edge_loss=0.0, dark_level=0.05, grazing_angle=80.0, hole_share=0.0, max_range=6.0)


@pytest.fixture(scope="module")
def plain_twins(tmp_path_factory, tabletop_dir, shelf_dir):
    """The first sequence of each session dataset (realistic, the default) made again in the plain look."""
    twins = {}
    for root, scene, split, frames in ((tabletop_dir, "tabletop", "train", 6), (shelf_dir, "shelf", "test", 4)):
        out = tmp_path_factory.mktemp(f"plain-{scene}")
        cfg = GenerateConfig(scene=scene, split=split, sequences=1, frames=frames, seed=3, look="plain", **TINY)
        generate(cfg, out, progress=False)
        twins[scene] = (root, out)
    return twins


def _first_video(root: Path) -> tuple[dict, list[dict]]:
    data = ytvis.load(root / "annotations.json")
    video = data["videos"][0]
    return video, [a for a in data["annotations"] if a["video_id"] == video["id"]]


@pytest.mark.parametrize("scene", ["tabletop", "shelf"])
def test_looks_share_objects_poses_events_and_masks_but_not_pixels(plain_twins, scene):
    realistic_root, plain_root = plain_twins[scene]
    realistic, realistic_masks = _first_video(realistic_root)
    plain, plain_masks = _first_video(plain_root)
    assert realistic["objects"] == plain["objects"] and realistic["frames"] == plain["frames"]
    assert realistic["camera"] == plain["camera"]
    assert realistic["room"]["placement_region"] == plain["room"]["placement_region"]
    assert realistic_masks == plain_masks  # camera effects never reach the masks
    assert realistic["look"]["name"] == "realistic" and "look" not in plain
    assert realistic["room"]["lights"] != plain["room"]["lights"]
    for key in ("file_names", "depth_file_names"):
        for a, b in zip(realistic[key], plain[key]):
            assert (realistic_root / a).read_bytes() != (plain_root / b).read_bytes(), a


def test_resuming_with_another_look_is_refused_and_datasets_from_before_looks_are_plain(tmp_path):
    cfg = GenerateConfig(scene="shelf", split="train", sequences=1, frames=2, look="plain", **TINY)
    generate(cfg, tmp_path, progress=False)
    with pytest.raises(ValueError, match="other arguments"):
        generate(GenerateConfig(scene="shelf", split="train", sequences=1, frames=2, **TINY), tmp_path, progress=False)
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    del manifest["config"]["look"], manifest["config"]["light_change"]  # as written before either existed
    (tmp_path / "dataset.json").write_text(json.dumps(manifest))
    generate(cfg, tmp_path, progress=False)
    with pytest.raises(ValueError, match="other arguments"):
        generate(GenerateConfig(scene="shelf", split="train", sequences=1, frames=2, **TINY), tmp_path, progress=False)


def test_depth_holes_lie_left_of_objects_in_real_renders(tabletop_dir):
    """The right imager's stereo shadow: lost readings gather just left of objects, not right."""
    video, annotations = _first_video(tabletop_dir)
    left = right = 0
    for t, name in enumerate(video["depth_file_names"]):
        holes = cv2.imread(str(tabletop_dir / name), cv2.IMREAD_UNCHANGED) == 0
        objects = np.zeros(holes.shape, bool)
        for a in annotations:
            if a["segmentations"][t]:
                objects |= ytvis.decode_mask(a["segmentations"][t])
        beside = cv2.dilate(objects.astype(np.uint8), np.ones((1, 5), np.uint8)).astype(bool) & ~objects
        left_of = beside & np.roll(objects, -2, axis=1)  # a pixel whose neighbour two to the right is an object
        right_of = beside & np.roll(objects, 2, axis=1)
        left += holes[left_of & ~right_of].sum()
        right += holes[right_of & ~left_of].sum()
    assert left > 3 * max(right, 1)


def test_stereo_shadow_is_as_wide_as_the_disparity_step():
    depth = np.full((4, 200), 2.0)
    depth[:, 100:140] = 1.0  # a box 1 m away in front of a wall 2 m away
    shadow = stereo_shadow(depth, focal=400.0, baseline=0.05)
    expected = 400 * 0.05 * (1 / 1.0 - 1 / 2.0)  # 10 pixels
    columns = np.flatnonzero(shadow[0])
    assert columns.max() == 99 and abs(len(columns) - expected) <= 1
    assert not shadow[:, 100:].any()


def test_depth_error_grows_with_distance_squared():
    rng = np.random.default_rng(0)
    grey = np.full((120, 160, 3), 128, np.uint8)
    errors = {}
    for z in (0.5, 1.0, 2.0):
        depth = np.full((120, 160), z)
        measured = FLAT_SENSOR.measure(depth, grey, np.zeros((120, 160)), 300.0, rng)
        assert (measured > 0).mean() > 0.99
        errors[z] = np.std(measured[measured > 0] - z)
        step = np.diff(np.unique(measured)).min()
        assert step > 0.2 * FLAT_SENSOR.subpixel * z**2 / (FLAT_SENSOR.focal * FLAT_SENSOR.baseline)
    assert 2.5 < errors[1.0] / errors[0.5] < 6 and 2.5 < errors[2.0] / errors[1.0] < 6
    assert 0.0005 < errors[1.0] < 0.005  # a few millimetres at a metre, like a D415


def test_dark_and_shiny_surfaces_lose_readings():
    rng = np.random.default_rng(1)
    depth = np.full((60, 80), 1.0)
    rgb = np.full((60, 80, 3), 140, np.uint8)
    rgb[:, :20] = 1  # a black cloth
    rgb[20:30, 50:60] = 255  # a highlight ...
    shiny = np.zeros((60, 80))
    shiny[:, 40:] = 0.8  # ... on a metal surface
    measured = FLAT_SENSOR.measure(depth, rgb, shiny, 300.0, rng)
    assert (measured[:, :20] == 0).mean() > 0.8
    assert (measured[20:30, 50:60] == 0).all()
    assert (measured[:, 25:40] == 0).mean() < 0.02


def test_camera_exposes_dim_renders_and_draws_its_noise_from_the_stream():
    rng = np.random.default_rng(2)
    camera = CameraResponse.sample(rng, 96)
    dim = np.random.default_rng(3).integers(10, 40, (72, 96, 3)).astype(np.uint8)
    first = camera.apply(dim, np.random.default_rng(4))
    assert first.shape == dim.shape and first.dtype == np.uint8
    assert first.mean() > 2 * dim.mean()  # auto exposure
    assert np.array_equal(first, camera.apply(dim, np.random.default_rng(4)))
    assert not np.array_equal(first, camera.apply(dim, np.random.default_rng(5)))


def test_light_colours_follow_their_temperature():
    assert np.allclose(kelvin_to_rgb(2700), [1.0, 0.66, 0.34], atol=0.03)  # tabulated black-body sRGB, #ffa957
    assert kelvin_to_rgb(6500).min() > 0.95  # daylight is about white
    assert kelvin_to_rgb(4000)[2] < kelvin_to_rgb(5000)[2] < kelvin_to_rgb(6500)[2]
    rng = np.random.default_rng(6)
    for scene in ("tabletop", "shelf") * 30:
        lights, ambient = sample_lights(scene, (0.36, 0.26, 0.22), rng)
        assert 1 <= len(lights) <= 4 and lights[0]["shadow"]
        assert len([e for li in lights for e in emitters(li)]) <= 7  # OpenGL's 8 lights, less the headlight


def test_a_changing_light_changes_the_frames_after_the_first_and_nothing_else(tmp_path):
    frames = {}
    for change in (0.0, 1.0):
        out = tmp_path / str(change)
        generate(GenerateConfig(scene="tabletop", split="test", sequences=1, frames=3, seed=4, light_change=change,
                                **TINY), out, progress=False)
        frames[change] = out
    (steady, steady_masks), (changing, changing_masks) = (_first_video(frames[c]) for c in (0.0, 1.0))
    assert steady_masks == changing_masks
    assert steady["frames"] == changing["frames"] and steady["objects"] == changing["objects"]
    assert changing["relit_frames"] == [1, 2] and "relit_frames" not in steady
    same = [(frames[0.0] / a).read_bytes() == (frames[1.0] / b).read_bytes()
            for a, b in zip(steady["file_names"], changing["file_names"])]
    assert same == [True, False, False]  # the camera's own per-frame draws are those of the steady light
    remake = {c: describe_data(frames[c])["command"] for c in (0.0, 1.0)}  # as a benchmark report prints it
    assert "--light-change 1.0 " in remake[1.0] and "--light-change" not in remake[0.0]
    for bad, match in ((dict(light_change=1.5), "probability"), (dict(light_change=0.5, look="plain"), "realistic")):
        with pytest.raises(ValueError, match=match):
            GenerateConfig(**bad)


def test_a_changed_light_stays_near_the_one_drawn_for_the_sequence():
    rng = np.random.default_rng(8)
    lights, ambient = sample_lights("tabletop", None, rng)
    for _ in range(20):  # each change is drawn around the sequence's own light, so changes never drift
        changed, changed_ambient = relight(lights, ambient, rng)
        for before, after in zip(lights, changed):
            assert abs(after["kelvin"] - before["kelvin"]) <= KELVIN_CHANGE
            assert 1 / BRIGHTNESS_CHANGE <= after["diffuse"].max() / before["diffuse"].max() <= BRIGHTNESS_CHANGE
            assert np.array_equal(after["pos"], before["pos"]) and after["emitters"] == before["emitters"]
        assert np.all(changed_ambient > 0)


def test_setting_a_world_s_own_lights_gives_back_the_compiled_ones():
    """set_lights writes each fitting's emitters into the model lights compiled for them, in order:
    seed 6's first sequence has four fittings of different colours (six emitters)."""
    scene = _build_scene(GenerateConfig(scene="tabletop", split="test", sequences=1, frames=2, seed=6, **TINY), 0, 0)
    model, appearance = scene.physics.model, scene.appearance
    assert len(appearance.lights) == 4
    compiled = [a.copy() for a in (model.light_diffuse, model.light_specular, model.vis.headlight.ambient)]
    model.light_diffuse[:], model.light_specular[:], model.vis.headlight.ambient[:] = 0, 0, 0
    set_lights(model, appearance.lights, appearance.ambient)
    for written, expected in zip((model.light_diffuse, model.light_specular, model.vis.headlight.ambient), compiled):
        assert np.allclose(written, expected, atol=1e-4)
    with pytest.raises(ValueError, match="the world has 6 lights"):
        set_lights(model, appearance.lights[:3], appearance.ambient)


def test_photos_ship_with_the_package_and_object_photos_are_split():
    shipped = Path(str(importlib.resources.files("stow.sim") / "photos"))
    files = sorted(p.name for p in shipped.iterdir())
    assert "LICENSE-robosuite" in files and "MIT License" in (shipped / "LICENSE-robosuite").read_text()
    assert {f"{name}.jpg" for name in PHOTOS} <= set(files)
    root = Path(__file__).resolve().parents[1]
    patterns = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["stow.sim"]
    assert all(any(fnmatch.fnmatch(f"photos/{name}", p) for p in patterns) for name in files)
    assert sum((shipped / name).stat().st_size for name in files) < 2_000_000
    for name, info in PHOTOS.items():
        assert photo(name).shape[0] <= 512 and not {"object-train", "object-test"} <= set(info.roles)
