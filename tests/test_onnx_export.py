"""`stow export`: the shipped network as ONNX, run by ONNX Runtime clip by clip as the tracker runs
PyTorch, gives the same masks and ids."""

from __future__ import annotations

import json

import onnxruntime
import torch

from stow.cli import main
from stow.data import ytvis
from stow.data.images import read_rgb
from stow.onnx_export import OUTPUTS
from stow.pretrained import shipped_weights
from stow.track.associator import Associator
from stow.methods import load_network, load_tracker
from stow.track.tracker import clips, frame_tokens, prepare
from stow.weights import input_size, save_weights


def test_onnx_runtime_gives_the_masks_and_ids_of_pytorch(tmp_path, tabletop_dir):
    shipped = shipped_weights("tabletop")  # with a window of 3 frames, so that 5 frames make two clips
    model = load_network(shipped)
    weights = save_weights(tmp_path / "w.safetensors", model, model.cfg, info={
        "input_size": "x".join(map(str, input_size(shipped))), "tracker": json.dumps({"window": 3})})
    model_file = tmp_path / "model.onnx"
    assert main(["export", "--weights", str(weights), "--out", str(model_file)]) == 0
    runtime = onnxruntime.InferenceSession(str(model_file), providers=["CPUExecutionProvider"])
    metadata = runtime.get_modelmeta().custom_metadata_map
    size = tuple(int(v) for v in metadata["input_size"].split("x"))
    window = json.loads(metadata["tracker"])["window"]
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    images = [read_rgb(tabletop_dir / name) for name in video["file_names"][:5]]
    tracker = load_tracker(weights)
    assert (size, window) == (tracker.input_size, tracker.settings.window) and len(images) > window

    frames, associator = prepare(images, size).numpy(), Associator()
    for start, stop, first_new in clips(len(images), window):
        layer = {name: torch.from_numpy(v)[None] for name, v in
                 zip(OUTPUTS, runtime.run(list(OUTPUTS), {"frames": frames[start:stop]}))}
        for t in range(first_new, stop):
            associator.step(frame_tokens(layer, t - start, images[t].shape[:2], tracker.settings.delta_score, frame=t))
    from_onnx = {(trajectory.id, m.frame): m.payload for trajectory in associator.trajectories
                 for m in trajectory.members}
    from_torch = {(track.id, t): mask for track in tracker.track(images) for t, mask in enumerate(track.masks)
                  if mask is not None}
    assert from_torch and from_onnx.keys() == from_torch.keys()
    for key, mask in from_torch.items():
        assert (mask & from_onnx[key]).sum() >= 0.99 * (mask | from_onnx[key]).sum(), key


def test_export_names_a_weights_file_that_is_not_there(tmp_path, capsys):
    assert main(["export", "--weights", str(tmp_path / "none.safetensors"), "--out", str(tmp_path / "m.onnx")]) == 1
    assert "none.safetensors not found" in capsys.readouterr().err
    assert not (tmp_path / "m.onnx").exists()
