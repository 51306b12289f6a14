"""The method registry: every method runs from `stow track --method` on a folder of frames, with the
weights of its own training run's network; tracker settings come from the file, then the method,
then the command line."""

from __future__ import annotations

import json
import re

import cv2
import pytest
from conftest import TINY_NETWORK, tiny_weights

from stow.cli import main
from stow.config import load_config
from stow.data import ytvis
from stow.methods import METHODS, build_network, load_tracker
from stow.weights import save_weights


def method_weights(path, method) -> str:
    """Untrained weights of the network the method's training run would make (its config overrides)."""
    cfg = load_config(None, TINY_NETWORK + list(method.overrides)).model
    return str(save_weights(path, build_network(cfg), cfg, info={"input_size": "64x48"}))


@pytest.fixture()
def frames(tmp_path, tabletop_dir):
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    folder = tmp_path / "frames"
    folder.mkdir()
    for t, name in enumerate(video["file_names"]):
        cv2.imwrite(str(folder / f"shot{t:02d}.png"), cv2.imread(str(tabletop_dir / name)))
    return folder, video["length"]


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_tracks_a_folder_of_frames_from_stow_track(name, tmp_path, frames):
    folder, length = frames
    weights = method_weights(tmp_path / "w.safetensors", METHODS[name])
    out = tmp_path / "out"
    assert main(["track", "--method", name, "--weights", weights, "--input", str(folder), "--out", str(out),
                 "--delta-score", "0", "--quiet"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results and all(len(r["segmentations"]) == length for r in results)
    assert sum(s is not None for r in results for s in r["segmentations"]) > 0


def test_a_method_refuses_the_weights_of_another_network_and_unknown_names_list_the_choices(tmp_path, frames, capsys):
    folder, _ = frames
    stow_weights = method_weights(tmp_path / "stow.safetensors", METHODS["stow"])
    args = ["--weights", stow_weights, "--input", str(folder), "--out", str(tmp_path / "out"), "--quiet"]
    assert main(["track", "--method", "vita", *args]) == 1
    assert "--method vita tracks with vita weights" in capsys.readouterr().err
    assert main(["track", "--method", "nope", *args]) == 1
    assert "unknown method 'nope'; choose from stow, stow-single-frame" in capsys.readouterr().err


def test_methods_refuse_weights_trained_without_the_network_settings_they_require(tmp_path):
    multi_frame = tiny_weights(tmp_path / "multi.safetensors")
    for name in ("stow-single-frame", "minvis"):
        with pytest.raises(ValueError, match=f"--method {name} tracks with weights trained with model.multi_frame=false, "
                                             "but .* holds a network with model.multi_frame=true"):
            load_tracker(multi_frame, method=name)
    assert type(load_tracker(multi_frame, method="sift")) is METHODS["sift"].tracker  # sift runs on any STOW weights
    single_frame = tiny_weights(tmp_path / "single.safetensors", multi_frame=False)
    for name in ("stow-single-frame", "minvis", "sift", "stow"):
        assert type(load_tracker(single_frame, method=name)) is METHODS[name].tracker


def test_stow_track_help_lists_every_method(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "10000")  # no wrapping, which would break names at their hyphens
    with pytest.raises(SystemExit):
        main(["track", "--help"])
    method_help = next(line for line in capsys.readouterr().out.splitlines() if "one of the registry's methods" in line)
    assert all(re.search(rf"(?<![\w-]){name}(?![\w-])", method_help) for name in METHODS)


def test_tracker_settings_come_from_the_file_then_the_method_then_the_caller(tmp_path):
    method = METHODS["stow"]
    cfg = load_config(None, TINY_NETWORK).model
    saved = {"window": 3, "delta_score": 0.3, "delta_match": 1.4, "similarity": "max", "colour_weight": 1.0}
    weights = save_weights(tmp_path / "w.safetensors", build_network(cfg), cfg,
                           info={"input_size": "64x48", "tracker": json.dumps(saved)})
    assert load_tracker(weights).settings.similarity == "max" and method.settings == {}
    latest = load_tracker(weights, "cpu", method="stow-latest-member").settings  # (weights, device) as before the registry
    assert (latest.similarity, latest.window, latest.delta_score) == ("latest", 3, 0.3)
    # the public code's associator: no colour term, and so the paper's delta_match, not one tuned for the colour term
    assert (latest.colour_weight, latest.overlap_weight, latest.delta_match) == (0.0, 0.0, 0.2)
    assert load_tracker(weights, method="stow-latest-member", similarity="max").settings.similarity == "max"
    video = method_weights(tmp_path / "vita.safetensors", METHODS["vita"])
    assert type(load_tracker(video)) is METHODS["vita"].tracker  # without --method: the method of the weights' network
