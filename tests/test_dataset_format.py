"""The generated files follow YouTube-VIS plus stow's metadata, and the same arguments give the same bytes."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as np

from stow.data import ytvis
from stow.data.check import check_dataset
from stow.sim.generate import GenerateConfig, generate, merge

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


def test_same_arguments_same_bytes_any_workers_or_shards(tmp_path, tabletop_dir):
    cfg = GenerateConfig(scene="tabletop", split="train", sequences=2, frames=6, seed=3, **TINY)
    generate(cfg, tmp_path / "again", workers=2, progress=False)
    assert (tmp_path / "again/annotations.json").read_bytes() == (tabletop_dir / "annotations.json").read_bytes()
    for name in ("videos/00001/rgb/00005.png", "videos/00001/depth/00005.png"):
        assert (tmp_path / "again" / name).read_bytes() == (tabletop_dir / name).read_bytes()
    for i in range(2):
        generate(cfg, tmp_path / f"shard{i}", shard=(i, 2), progress=False)
    merge(tmp_path / "merged", [tmp_path / "shard0", tmp_path / "shard1"])
    assert (tmp_path / "merged/annotations.json").read_bytes() == (tabletop_dir / "annotations.json").read_bytes()
    shard0 = ytvis.load(tmp_path / "shard0/annotations.json")
    assert [v["id"] for v in shard0["videos"]] == [1]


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
