"""The generated files follow YouTube-VIS plus stow's metadata, and the same arguments give the same bytes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from stow.data import ytvis
from stow.data.check import check_dataset
from stow.sim import cpu_kernels
from stow.sim.generate import GenerateConfig, generate, merge, sequence_rng

from conftest import TINY


def test_annotations_schema(tabletop_dir, shelf_dir):
    for root in (tabletop_dir, shelf_dir):
        data = ytvis.load(root / "annotations.json")
        assert data["categories"] == [{"id": 1, "name": "object", "supercategory": "object"}]
        assert [v["id"] for v in data["videos"]] == [1, 2]
        for video in data["videos"]:
            assert video["width"] == TINY["width"] and video["height"] == TINY["height"]
            assert len(video["file_names"]) == len(video["depth_file_names"]) == video["length"]
            assert len(video["frames"]) == video["length"]
            assert video["scene"] in ("tabletop", "shelf")
            k = np.array(video["camera"]["intrinsics"])
            expected_fy = (video["height"] / 2) / np.tan(np.radians(video["camera"]["fovy_degrees"]) / 2)
            assert np.isclose(k[1, 1], expected_fy, rtol=1e-4) and np.isclose(k[0, 0], k[1, 1])
            rot = np.array(video["camera"]["cam_to_world"])[:3, :3]
            assert np.allclose(rot.T @ rot, np.eye(3), atol=1e-4)
            orders = [o["placement_order"] for o in video["objects"]]
            assert orders == list(range(1, len(orders) + 1))
            assert all(o["licence"] and o["asset_id"] for o in video["objects"])
            for frame in video["frames"]:
                assert set(frame["events"]) == {"added", "moved", "flipped", "removed", "occluded"}
        by_video = {v["id"]: v for v in data["videos"]}
        for ann in data["annotations"]:
            video = by_video[ann["video_id"]]
            assert ann["category_id"] == 1 and ann["id"] in {o["id"] for o in video["objects"]}
            assert len(ann["segmentations"]) == len(ann["areas"]) == len(ann["bboxes"]) == video["length"]
            for seg, area in zip(ann["segmentations"], ann["areas"]):
                assert (seg is None) == (area is None)
                if seg is not None:
                    mask = ytvis.decode_mask(seg)
                    assert mask.shape == (video["height"], video["width"]) and mask.sum() == area
        check_dataset(root, progress=False)


def test_frames_are_rgb_and_metric_depth(tabletop_dir):
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    rgb = cv2.imread(str(tabletop_dir / video["file_names"][-1]), cv2.IMREAD_UNCHANGED)
    depth = cv2.imread(str(tabletop_dir / video["depth_file_names"][-1]), cv2.IMREAD_UNCHANGED)
    assert rgb.shape == (72, 96, 3) and rgb.dtype == np.uint8 and rgb.std() > 10
    assert depth.shape == (72, 96) and depth.dtype == np.uint16
    eye = np.array(video["camera"]["cam_to_world"])[:3, 3]
    valid = depth[depth > 0] / 1000.0
    # the table centre is straight ahead of the camera: its depth is about the camera's distance to it
    centre = depth[30:42, 40:56]
    assert valid.min() > 0.3 and valid.max() < 8.0
    assert abs(np.median(centre[centre > 0]) / 1000.0 - np.linalg.norm(eye)) < 0.25


def _assert_same_files(a, b, sequences: int = 2, frames: int = 6):
    """Every file (frames, sequence records, dataset.json, annotations.json) has the same bytes."""
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert len(files) == 2 + sequences * (1 + 2 * frames)  # each sequence: its record, rgb and depth frames
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_same_arguments_same_bytes_any_workers_or_shards(tmp_path, tabletop_dir):
    cfg = GenerateConfig(scene="tabletop", split="train", sequences=2, frames=6, seed=3, **TINY)
    generate(cfg, tmp_path / "again", workers=2, progress=False)
    _assert_same_files(tmp_path / "again", tabletop_dir)
    for i in range(2):
        generate(cfg, tmp_path / f"shard{i}", shard=(i, 2), progress=False)
    merge(tmp_path / "merged", [tmp_path / "shard0", tmp_path / "shard1"])
    _assert_same_files(tmp_path / "merged", tabletop_dir)
    shard0 = ytvis.load(tmp_path / "shard0/annotations.json")
    assert [v["id"] for v in shard0["videos"]] == [1]


def _stow_generate_with(env: dict, out, *args: str) -> None:
    run = subprocess.run([sys.executable, "-m", "stow.cli", "generate", "--out", str(out), *args],
                         env={**os.environ, **env}, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert "does not run the pinned numeric kernels" not in run.stderr


PINNABLE = cpu_kernels.reference_environment() is not None and any(
    lib["internal_api"] == "openblas" for lib in cpu_kernels.loaded_blas())


FIRST_TEST_SEQUENCE = ("--scene", "tabletop", "--split", "test", "--sequences", "1", "--frames", "15",
                       "--size", "160x120", "--seed", "100", "--workers", "1")
PUBLISHED_SCENE = Path(__file__).parent / "reference" / "tabletop-test-seed100-sequence0-scene.json"


def scene_record(sequence: dict) -> dict:
    """What one sequence record says happened: its objects and each frame's events and poses (not the
    camera, which follows the frame size, nor the visible fractions, which are rendered; the occlusion
    events read them at a fixed size, so these are the same at any frame size)."""
    video = sequence["video"]
    return {"objects": [o["asset_id"] for o in video["objects"]],
            "frames": [{"events": f["events"], "occluder": f["occluder"],
                        "poses": {k: o["pose"] for k, o in f["objects"].items()}} for f in video["frames"]]}


@pytest.fixture(scope="module")
def first_test_sequence(tmp_path_factory):
    """The first tabletop test sequence of seed 100, made by `stow generate` as a user would run it."""
    out = tmp_path_factory.mktemp("reference")
    _stow_generate_with({}, out, *FIRST_TEST_SEQUENCE)
    return out


@pytest.mark.skipif(not PINNABLE, reason="needs an x86-64 CPU with AVX2 and FMA, and a NumPy on OpenBLAS")
def test_same_bytes_whatever_blas_kernels_the_process_loaded(tmp_path, first_test_sequence):
    """OpenBLAS picks its kernels per CPU; its AVX kernels (no FMA) run on any AVX2 CPU and stand in for another
    CPU's. Without the pinned worker environment, 17 of this sequence's 33 files differed."""
    _stow_generate_with({"OPENBLAS_CORETYPE": "Sandybridge"}, tmp_path / "other", *FIRST_TEST_SEQUENCE)
    _assert_same_files(first_test_sequence, tmp_path / "other", sequences=1, frames=15)


@pytest.mark.skipif(not PINNABLE, reason="needs an x86-64 CPU with AVX2 and FMA, and a NumPy on OpenBLAS")
def test_this_cpu_makes_the_published_test_scenes(first_test_sequence):
    """The objects, events and poses of the published tabletop test set's first sequence (an AVX2 AMD EPYC made
    the set; an AVX-512 one, pinned, reproduced its figures to the last digit). A CPU whose physics drift
    from the published data's fails here; before the pin an Intel Xeon's did from frame 8 on."""
    ours = scene_record(json.loads((first_test_sequence / "videos/00000/sequence.json").read_text()))
    published = json.loads(PUBLISHED_SCENE.read_text())
    assert ours["objects"] == published["objects"]
    for k, (mine, theirs) in enumerate(zip(ours["frames"], published["frames"], strict=True)):
        assert mine == theirs, f"frame {k} differs from the published test set's: {mine} against {theirs}"


def test_only_the_reference_kernels_count_as_pinned():
    check = "from stow.sim import cpu_kernels; print(cpu_kernels.runs_reference_kernels())"
    def pinned(env: dict) -> str:
        return subprocess.run([sys.executable, "-c", check], check=True, env={**os.environ, **env},
                              capture_output=True, text=True).stdout.strip()
    reference = cpu_kernels.reference_environment()
    assert pinned(reference) == "True"
    assert pinned({**reference, "OPENBLAS_CORETYPE": "Sandybridge"}) == "False"


def test_opencv_avx512_paths_read_from_its_feature_line():
    line = "SSE SSE2 *SSE4.1 *AVX2 *AVX_VNNI? *AVX512-SKX *AVX512-CLX?"  # CLX unavailable or disabled
    assert cpu_kernels.opencv_avx512(line, in_use=False) == ["AVX512-SKX", "AVX512-CLX"]
    assert cpu_kernels.opencv_avx512(line, in_use=True) == ["AVX512-SKX"]


def test_retries_draw_fresh_streams_and_attempt_zero_keeps_the_old_ones():
    cfg = GenerateConfig(scene="shelf", split="test", seed=3)
    draws = {(s, a): sequence_rng(cfg, 4, s, a).random() for s in (0, 1, 2) for a in (0, 1, 2)}  # stream, attempt
    assert draws[0, 0] == np.random.default_rng([3, 1, 1, 4]).random()  # the seeds of existing datasets
    assert draws[1, 0] == np.random.default_rng([3, 1, 1, 4, 1]).random()
    assert len(set(draws.values())) == len(draws)


def test_tall_narrow_frames(tmp_path):
    generate(GenerateConfig(scene="tabletop", sequences=1, frames=2, width=80, height=240), tmp_path, progress=False)
    video = ytvis.load(tmp_path / "annotations.json")["videos"][0]
    for name in video["file_names"]:
        assert cv2.imread(str(tmp_path / name)).shape == (240, 80, 3)


def test_other_seed_other_data(tmp_path, tabletop_dir):
    cfg = GenerateConfig(scene="tabletop", split="train", sequences=1, frames=6, seed=4, **TINY)
    generate(cfg, tmp_path, progress=False)
    ours = ytvis.load(tmp_path / "annotations.json")["videos"][0]
    theirs = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    assert ours["camera"] != theirs["camera"]


def test_merge_refuses_incomplete_shards(tmp_path):
    cfg = GenerateConfig(scene="shelf", split="train", sequences=2, frames=2, **TINY)
    generate(cfg, tmp_path / "shard0", shard=(0, 2), progress=False)
    try:
        merge(tmp_path / "merged", [tmp_path / "shard0"])
    except ValueError as e:
        assert "lack 1 sequences" in str(e)
    else:
        raise AssertionError("merging half a dataset must fail")


def test_merge_names_the_folder_made_with_other_arguments(tmp_path):
    for i, frames in ((0, 2), (1, 3)):
        cfg = GenerateConfig(scene="shelf", split="train", sequences=2, frames=frames, **TINY)
        generate(cfg, tmp_path / f"shard{i}", shard=(i, 2), progress=False)
    with pytest.raises(ValueError, match="different arguments") as error:
        merge(tmp_path / "merged", [tmp_path / "shard0", tmp_path / "shard1"])
    assert str(error.value).startswith(str(tmp_path / "shard1"))


def test_rerun_with_other_arguments_is_refused(tmp_path):
    cfg = GenerateConfig(scene="shelf", split="train", sequences=1, frames=2, **TINY)
    generate(cfg, tmp_path, progress=False)
    other = GenerateConfig(scene="shelf", split="train", sequences=1, frames=3, **TINY)
    try:
        generate(other, tmp_path, progress=False)
    except ValueError as e:
        assert "other arguments" in str(e)
    else:
        raise AssertionError("resuming with different arguments must fail")
    shutil.rmtree(tmp_path / "videos")
    assert json.loads((tmp_path / "dataset.json").read_text())["config"]["frames"] == 2
