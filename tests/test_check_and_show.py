"""`stow data check` accepts good datasets and names what is wrong with broken ones; `data show` draws."""

from __future__ import annotations

import json
import shutil

import cv2
import pytest

from stow.cli import main


def _broken_copy(src, dst):
    shutil.copytree(src, dst)
    return dst, json.loads((dst / "annotations.json").read_text())


def _write(root, data):
    (root / "annotations.json").write_text(json.dumps(data))


def _check(root, capsys):
    code = main(["data", "check", str(root), "--quiet"])
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip()


def test_check_accepts_and_summarises(shelf_dir, capsys):
    code, out, _ = _check(shelf_dir, capsys)
    assert code == 0
    assert "videos: 2" in out and "frames: 8" in out and "occlusion rate" in out


@pytest.mark.parametrize("fault", ["missing file", "wrong mask size", "truncated segmentations", "bad json", "unreadable frame"])
def test_check_rejects_broken_inputs(tabletop_dir, tmp_path, capsys, fault):
    root, data = _broken_copy(tabletop_dir, tmp_path / "broken")
    if fault == "missing file":
        (root / data["videos"][1]["file_names"][3]).unlink()
        expected = "is missing"
    elif fault == "wrong mask size":
        ann = next(a for a in data["annotations"] if a["segmentations"][2])
        ann["segmentations"][2]["size"] = [10, 10]
        _write(root, data)
        expected = "mask size [10, 10]"
    elif fault == "truncated segmentations":
        data["annotations"][0]["segmentations"].pop()
        _write(root, data)
        expected = "5 segmentations for the 6 frames"
    elif fault == "bad json":
        text = (root / "annotations.json").read_text()
        (root / "annotations.json").write_text(text[: len(text) // 2])
        expected = "not valid JSON"
    else:
        (root / data["videos"][0]["file_names"][0]).write_bytes(b"not a png")
        expected = "cannot be read"
    code, _, err = _check(root, capsys)
    assert code == 1
    assert expected in err and len(err.splitlines()) == 1


def test_show_draws_a_contact_sheet(tabletop_dir, tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert main(["data", "show", str(tabletop_dir), "--video", "1", "--out", str(out), "--columns", "3"]) == 0
    sheet = cv2.imread(str(out))
    assert sheet.shape[1] == 3 * (96 + 4) and sheet.shape[0] > 2 * 2 * 72
    assert main(["data", "show", str(tabletop_dir), "--video", "7", "--out", str(out)]) == 1
    assert "out of range" in capsys.readouterr().err


def test_demo_makes_checks_and_draws_both_scenes(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for scene in ("tabletop", "shelf"):
        assert f"{scene}: " in out and (tmp_path / f"{scene}.png").stat().st_size > 10_000
        assert (tmp_path / scene / "annotations.json").is_file()
    report = tmp_path / "report.html"
    assert f"report of the tracking, with its scores: {report}" in out  # tests/test_report.py opens such pages
    assert 'id="metrics"' in report.read_text() and 'class="animation"' in report.read_text()


def test_generate_flags_reach_the_protocol(tmp_path, capsys):
    args = ["generate", "--scene", "tabletop", "--sequences", "1", "--frames", "6", "--size", "48x36",
            "--p-remove", "1", "--no-occluder", "--quiet", "--out", str(tmp_path)]
    assert main(args) == 0
    frames = json.loads((tmp_path / "annotations.json").read_text())["videos"][0]["frames"]
    assert any(f["events"]["removed"] for f in frames) and not any(f["occluder"] for f in frames)
    with pytest.raises(SystemExit) as exit_info:
        main(["generate", "--scene", "shelf", "--size", "big", "--out", str(tmp_path)])
    assert exit_info.value.code == 2 and "size must look like 320x240" in capsys.readouterr().err
