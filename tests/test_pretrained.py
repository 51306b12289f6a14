"""The shipped-weights registry: which file `stow track` picks for a scene and its data, the error
when a file is not shipped, `--weights` overriding it, and every shipped file still tracking fresh
sequences of its scene above its recorded video AP50 floor."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import tiny_weights

from stow import pretrained
from stow.cli import main
from stow.data import ytvis
from stow.eval.vis_ap import video_ap
from stow.pretrained import FILES, MIN_VIDEO_AP50, shipped, shipped_weights, weights_for_data
from stow.sim.generate import GenerateConfig, generate
from stow.methods import load_tracker
from stow.track.run import read_video, results_entries


@pytest.fixture
def installation(tmp_path, monkeypatch) -> Path:
    """An empty pretrained folder in place of the package's, for files a test chooses to ship."""
    folder = tmp_path / "pretrained"
    folder.mkdir()
    monkeypatch.setattr(pretrained, "FOLDER", folder)
    return folder


def test_selection_prefers_rgbd_only_for_data_with_depth(installation):
    rgb = installation / FILES["tabletop", False]
    rgb.touch()
    assert shipped() == {("tabletop", False): rgb}
    assert shipped_weights() == rgb and weights_for_data("tabletop", has_depth=True) == rgb
    (installation / FILES["tabletop", True]).touch()
    assert weights_for_data("tabletop", has_depth=True) == installation / FILES["tabletop", True]
    assert weights_for_data("tabletop", has_depth=False) == rgb


def test_several_keys_may_share_one_file(installation, monkeypatch):
    monkeypatch.setitem(FILES, ("shelf", False), FILES["tabletop", False])
    (installation / FILES["tabletop", False]).touch()
    assert shipped_weights("shelf") == shipped_weights("tabletop")
    assert set(shipped()) == {("tabletop", False), ("shelf", False)}


def test_a_file_not_shipped_is_named_with_those_that_are(installation):
    with pytest.raises(FileNotFoundError, match=r"^no shipped tabletop RGB weights in this installation "
                                                r"\(shipped: none\); pass --weights$"):
        shipped_weights()
    (installation / FILES["tabletop", False]).touch()
    with pytest.raises(FileNotFoundError, match=r"no shipped shelf RGB-D weights .*\(shipped: tabletop RGB\)"):
        shipped_weights("shelf", depth=True)
    with pytest.raises(ValueError, match="no scene 'kitchen'"):
        shipped_weights("kitchen")


def test_track_cli_picks_shipped_weights_by_scene_and_depth(installation, tabletop_dir, tmp_path, capsys):
    tiny_weights(installation / FILES["tabletop", False])
    frames = str(tabletop_dir / "videos/00000/rgb")
    depth = str(tabletop_dir / "videos/00000/depth")
    common = ["--out", str(tmp_path / "out"), "--quiet"]
    assert main(["track", "--data", str(tabletop_dir), *common]) == 0  # data with depth, but no RGB-D weights shipped
    assert f"the shipped tabletop RGB weights {FILES['tabletop', False]}" in capsys.readouterr().out
    assert main(["track", "--input", frames, "--depth", depth, *common]) == 1
    assert "no shipped tabletop RGB-D weights in this installation (shipped: tabletop RGB)" in capsys.readouterr().err
    assert main(["track", "--scene", "shelf", "--input", frames, *common]) == 1
    assert "no shipped shelf RGB weights" in capsys.readouterr().err

    tiny_weights(installation / FILES["tabletop", True], in_channels=4)
    assert main(["track", "--data", str(tabletop_dir), *common]) == 0
    assert f"the shipped tabletop RGB-D weights {FILES['tabletop', True]}" in capsys.readouterr().out
    assert main(["track", "--input", frames, "--depth", depth, *common]) == 0
    assert "RGB-D weights" in capsys.readouterr().out


def test_weights_argument_overrides_the_registry(installation, tabletop_dir, tmp_path, capsys):
    own = tiny_weights(tmp_path / "own.safetensors")  # nothing shipped at all
    assert main(["track", "--weights", str(own), "--data", str(tabletop_dir), "--out", str(tmp_path / "out"),
                 "--quiet", "--delta-score", "0"]) == 0
    assert "shipped" not in capsys.readouterr().out
    assert ytvis.load(tmp_path / "out/results.json")


@pytest.fixture(scope="module")
def fresh_sequences(tmp_path_factory):
    """Two new 6-frame test sequences (unseen objects) per scene, made once for the module."""
    made = {}

    def sequences(scene: str) -> Path:
        if scene not in made:
            made[scene] = tmp_path_factory.mktemp(f"fresh-{scene}")
            generate(GenerateConfig(scene=scene, split="test", sequences=2, frames=6, seed=0), made[scene], progress=False)
        return made[scene]

    return sequences


def test_every_shipped_file_has_a_floor():
    assert {path.name for path in shipped().values()} <= set(MIN_VIDEO_AP50), \
        "add the new file's minimum video AP50 to stow.pretrained.MIN_VIDEO_AP50"


@pytest.mark.parametrize("scene, depth", list(shipped()), ids=lambda v: v if isinstance(v, str) else "rgbd" if v else "rgb")
def test_shipped_weights_track_fresh_sequences_above_their_floor(scene, depth, fresh_sequences):
    path = shipped()[scene, depth]
    tracker = load_tracker(path)
    assert tracker.model.cfg.in_channels == (4 if depth else 3), f"{path.name} is filed under the wrong modality"
    root = fresh_sequences(scene)
    gt = ytvis.load(root / "annotations.json")
    results = []
    for video in gt["videos"]:
        images, depths = read_video(root, video, tracker.model.cfg.in_channels)
        results += results_entries(tracker.track(images, depths), video["id"])
    assert video_ap(gt, results)["AP50"] >= MIN_VIDEO_AP50[path.name]
