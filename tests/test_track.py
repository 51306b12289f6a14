"""`stow track` and the Python API on a real (untrained, tiny) network and generated frames."""

from __future__ import annotations

import json

import cv2
import numpy as np
import torch
from conftest import TINY_NETWORK

from stow.cli import main
from stow.config import load_config
from stow.data import ytvis
from stow.model.stow import STOW
from stow.data.images import read_rgb
from stow.track.tracker import Tracker, TrackingSession
from stow.weights import load_model, save_weights


def _weights(tmp_path, multi_frame=True):
    torch.manual_seed(0)
    cfg = load_config(None, TINY_NETWORK + [f"model.multi_frame={str(multi_frame).lower()}"]).model
    model = STOW.from_config(cfg)
    return save_weights(tmp_path / "w.safetensors", model, cfg, info={"input_size": "64x48"}), model


def test_weights_round_trip(tmp_path):
    path, model = _weights(tmp_path)
    loaded = load_model(path)
    frames = torch.rand(1, 2, 3, 48, 64)
    model.eval()
    with torch.no_grad():
        a, b = model(frames)["layers"][-1], loaded(frames)["layers"][-1]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_track_cli_writes_results_masks_and_overlays(tmp_path, tabletop_dir):
    path, _ = _weights(tmp_path)
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    frames_dir = tmp_path / "frames"
    frames_dir.mkdir()
    for t, name in enumerate(video["file_names"]):
        cv2.imwrite(str(frames_dir / f"shot{t:02d}.png"), cv2.imread(str(tabletop_dir / name)))
    out = tmp_path / "out"
    assert main(["track", "--weights", str(path), "--input", str(frames_dir), "--out", str(out), "--score-threshold", "0"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results and all(len(r["segmentations"]) == video["length"] and r["category_id"] == 1 for r in results)
    ids = cv2.imread(str(out / "masks/000.png"), cv2.IMREAD_UNCHANGED)
    assert ids.dtype == np.uint16 and ids.shape == (video["height"], video["width"])
    present = {r_id for r_id in np.unique(ids) if r_id}
    assert present and present <= set(range(1, len(results) + 1))
    assert len(list((out / "overlays").glob("*.png"))) == video["length"]
    assert main(["track", "--weights", str(path), "--data", str(tabletop_dir), "--out", str(tmp_path / "all"),
                 "--quiet", "--score-threshold", "0"]) == 0
    everything = json.loads((tmp_path / "all/results.json").read_text())
    assert {r["video_id"] for r in everything} == {1, 2}


def test_online_session_matches_offline_without_multi_frame(tmp_path, tabletop_dir):
    """Without multi-frame attention each frame's tokens do not depend on the others, so stepping
    one snapshot at a time must give the same ids as tracking the whole sequence."""
    _, model = _weights(tmp_path, multi_frame=False)
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    images = [read_rgb(tabletop_dir / name) for name in video["file_names"]]
    tracks = Tracker(model, (64, 48), delta_score=0.0).track(images)
    session = TrackingSession(model, (64, 48), delta_score=0.0)
    for t, image in enumerate(images):
        seen = {obj.id: obj.mask for obj in session.step(image)}
        offline = {tr.id: tr.masks[t] for tr in tracks if tr.masks[t] is not None}
        assert seen.keys() == offline.keys()
        for k in seen:  # batched and single-frame convolutions may differ in the last bits
            assert (seen[k] & offline[k]).sum() >= 0.98 * (seen[k] | offline[k]).sum()
