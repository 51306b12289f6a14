"""`stow track` and the Python API on a real (untrained, tiny) network and generated frames."""

from __future__ import annotations

import json

import shutil

import cv2
import numpy as np
import pytest
import torch
from conftest import tiny_network, tiny_weights

from stow.cli import main
from stow.config import TrackerConfig
from stow.data import ytvis
from stow.data.images import read_rgb
from stow.methods import load_network
from stow.track.tracker import STOWTracker, TrackingSession


def test_weights_round_trip(tmp_path):
    path, model = tiny_weights(tmp_path / "w.safetensors"), tiny_network()
    loaded = load_network(path)
    frames = torch.rand(1, 2, 3, 48, 64)
    model.eval()
    with torch.no_grad():
        a, b = model(frames)["layers"][-1], loaded(frames)["layers"][-1]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_track_cli_writes_results_masks_and_overlays(tmp_path, tabletop_dir):
    path = tiny_weights(tmp_path / "w.safetensors")
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    frames_dir = tmp_path / "frames"
    frames_dir.mkdir()
    for t, name in enumerate(video["file_names"]):
        cv2.imwrite(str(frames_dir / f"shot{t:02d}.png"), cv2.imread(str(tabletop_dir / name)))
    out = tmp_path / "out"
    assert main(["track", "--weights", str(path), "--input", str(frames_dir), "--out", str(out),
                 "--delta-score", "0"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results and all(len(r["segmentations"]) == video["length"] and r["category_id"] == 1 for r in results)
    ids = cv2.imread(str(out / "masks/000.png"), cv2.IMREAD_UNCHANGED)
    assert ids.dtype == np.uint16 and ids.shape == (video["height"], video["width"])
    present = {r_id for r_id in np.unique(ids) if r_id}
    assert present and present <= set(range(1, len(results) + 1))
    assert len(list((out / "overlays").glob("*.png"))) == video["length"]
    assert main(["track", "--weights", str(path), "--data", str(tabletop_dir), "--out", str(tmp_path / "all"),
                 "--quiet", "--delta-score", "0"]) == 0
    everything = json.loads((tmp_path / "all/results.json").read_text())
    assert {r["video_id"] for r in everything} == {1, 2}


def test_rgbd_weights_track_a_dataset_with_its_depth(tmp_path, tabletop_dir):
    path = tiny_weights(tmp_path / "rgbd.safetensors", in_channels=4)
    assert main(["track", "--weights", str(path), "--data", str(tabletop_dir), "--out", str(tmp_path / "out"),
                 "--quiet", "--delta-score", "0"]) == 0
    results = ytvis.load(tmp_path / "out/results.json")
    assert {r["video_id"] for r in results} == {1, 2}


def test_rgbd_weights_refuse_a_dataset_without_depth(tmp_path, tabletop_dir, capsys):
    rgb_only = tmp_path / "rgb-only"
    shutil.copytree(tabletop_dir, rgb_only)
    data = ytvis.load(rgb_only / "annotations.json")
    for video in data["videos"]:
        del video["depth_file_names"]
    ytvis.write_json_atomic(rgb_only / "annotations.json", data)
    path = tiny_weights(tmp_path / "rgbd.safetensors", in_channels=4)
    assert main(["track", "--weights", str(path), "--data", str(rgb_only), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    assert f"these weights take RGB-D frames, but videos of {rgb_only} list no depth images" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_online_session_matches_offline_without_multi_frame(tmp_path, tabletop_dir):
    """Without multi-frame attention each frame's tokens do not depend on the others, so stepping
    one snapshot at a time must give the same ids as tracking the whole sequence."""
    model = tiny_network(multi_frame=False)
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    images = [read_rgb(tabletop_dir / name) for name in video["file_names"]]
    tracks = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0)).track(images)
    session = TrackingSession(model, (64, 48), TrackerConfig(delta_score=0.0))
    for t, image in enumerate(images):
        seen = {obj.id: obj.mask for obj in session.step(image)}
        offline = {tr.id: tr.masks[t] for tr in tracks if tr.masks[t] is not None}
        assert seen.keys() == offline.keys()
        for k in seen:  # batched and single-frame convolutions may differ in the last bits
            assert (seen[k] & offline[k]).sum() >= 0.98 * (seen[k] | offline[k]).sum()


def test_online_session_refuses_a_frame_of_another_size(tabletop_dir):
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    image = read_rgb(tabletop_dir / video["file_names"][0])
    session = TrackingSession(tiny_network(), (64, 48), TrackerConfig(delta_score=0.0))
    session.step(image)
    with pytest.raises(ValueError, match="is 48x36 but the session's first frame is 96x72"):
        session.step(image[::2, ::2])
    assert len(session.features) == 1  # the refused frame left the session as it was
    session.step(image)
