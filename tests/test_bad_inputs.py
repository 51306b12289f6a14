"""The bad-input corpus: each case runs the real `stow` command on one fault and expects one
`stow: error:` line naming what is wrong, exit status 1, no traceback, and every input file unchanged."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK, tiny_weights
from safetensors.torch import load_file, save_file
from safetensors import safe_open

from stow.cli import main
from stow.data import ytvis

SHORT_RLE = {"size": [72, 96], "counts": "f9:d00000000000000000000000000000000000000bm1"}  # covers 2880 of 6912 pixels


@pytest.fixture(scope="module")
def world(tmp_path_factory, tabletop_dir) -> dict:
    """Good inputs the cases start from: the tiny dataset, one sequence's frames, weights and a results file."""
    root = tmp_path_factory.mktemp("world")
    gt = ytvis.load(tabletop_dir / "annotations.json")
    video = gt["videos"][0]
    frames, depth = root / "frames", root / "depth"
    frames.mkdir()
    depth.mkdir()
    for t, (name, depth_name) in enumerate(zip(video["file_names"], video["depth_file_names"])):
        shutil.copy(tabletop_dir / name, frames / f"{t:02d}.png")
        shutil.copy(tabletop_dir / depth_name, depth / f"{t:02d}.png")
    results = [{"video_id": a["video_id"], "score": 0.9, "category_id": 1, "segmentations": a["segmentations"]}
               for a in gt["annotations"]]
    return {"data": tabletop_dir, "gt": gt, "frames": frames, "depth": depth, "results": results,
            "weights": tiny_weights(root / "w.safetensors"), "rgbd": tiny_weights(root / "rgbd.safetensors", in_channels=4)}


def _json(path: Path, payload) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload))
    return str(path)


def _results(w, d, change) -> list[str]:
    results = json.loads(json.dumps(w["results"]))
    change(results)
    return ["eval", "--gt", str(w["data"] / "annotations.json"), "--results", _json(d / "results.json", results)]


def _gt(w, d, change) -> list[str]:
    gt = json.loads(json.dumps(w["gt"]))
    change(gt)
    return ["eval", "--gt", _json(d / "gt.json", gt), "--results", _json(d / "results.json", w["results"])]


def _check(w, d, change) -> list[str]:
    gt = json.loads(json.dumps(w["gt"]))
    change(gt)
    return ["data", "check", str(w["data"]), "--annotations", _json(d / "annotations.json", gt), "--quiet"]


def _first_mask(data) -> tuple[dict, int]:
    a = next(a for a in data["annotations"] if any(data_rle for data_rle in a["segmentations"]))
    return a, next(t for t, rle in enumerate(a["segmentations"]) if rle)


def _set_seg(value):
    def change(data):
        a, t = _first_mask(data)
        a["segmentations"][t] = value
    return change


def _set_first(key, value):
    """Set one field of the first annotation that has a mask, at its first masked frame when `key` is per frame."""
    def change(data):
        a, t = _first_mask(data)
        if key in ("areas", "bboxes"):
            a[key][t] = value
        else:
            a[key] = value
    return change


def _score(value):
    def change(results):
        results[0]["score"] = value
    return change


def _track(w, d, *extra, weights="weights") -> list[str]:
    return ["track", "--weights", str(w[weights]), "--input", str(w["frames"]), "--out", str(d / "out"), "--quiet",
            *extra]


def _frames_copy(w, d) -> Path:
    frames = d / "frames"
    shutil.copytree(w["frames"], frames)
    return frames


def _resized_frame(w, d) -> list[str]:
    frames = _frames_copy(w, d)
    cv2.imwrite(str(frames / "03.png"), np.zeros((40, 50, 3), np.uint8))
    return ["track", "--weights", str(w["weights"]), "--input", str(frames), "--out", str(d / "out"), "--quiet"]


def _resized_depth(w, d) -> list[str]:
    depth = d / "depth"
    shutil.copytree(w["depth"], depth)
    cv2.imwrite(str(depth / "02.png"), np.zeros((30, 40), np.uint16))
    return _track(w, d, "--depth", str(depth), weights="rgbd")


def _weights_with(w, d, **metadata) -> Path:
    with safe_open(str(w["weights"]), framework="pt") as f:
        meta = {**f.metadata(), **metadata}
    path = d / "edited.safetensors"
    save_file(load_file(str(w["weights"])), str(path), metadata=meta)
    return path


def _model_field(w, d, name, value) -> list[str]:
    with safe_open(str(w["weights"]), framework="pt") as f:
        cfg = json.loads(f.metadata()["model_config"])
    cfg[name] = value
    return ["track", "--weights", str(_weights_with(w, d, model_config=json.dumps(cfg))), "--input", str(w["frames"]),
            "--out", str(d / "out"), "--quiet"]


def _truncated_weights(w, d) -> list[str]:
    path = d / "truncated.safetensors"
    data = w["weights"].read_bytes()
    path.write_bytes(data[: len(data) - 1000])
    return ["track", "--weights", str(path), "--input", str(w["frames"]), "--out", str(d / "out"), "--quiet"]


def _huge_png(path: Path) -> Path:
    """A PNG whose header claims 40000 x 40000 pixels, over OpenCV's limit (its data is a few bytes)."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", 40000, 40000, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(bytes(100)))
                     + chunk(b"IEND", b""))
    return path


def _huge_frame(w, d) -> list[str]:
    _huge_png(_frames_copy(w, d) / "03.png")
    return ["track", "--weights", str(w["weights"]), "--input", str(d / "frames"), "--out", str(d / "out"), "--quiet"]


def _huge_frame_in_dataset(w, d) -> list[str]:
    shutil.copytree(w["data"], d / "data")
    _huge_png(d / "data" / w["gt"]["videos"][0]["file_names"][2])
    return ["data", "check", str(d / "data"), "--quiet"]


def _a_file(d, name="file") -> str:
    (d / name).write_text("not a folder")
    return str(d / name)


def _gt_of_length(w, d, length) -> list[str]:
    video = {**w["gt"]["videos"][0], "length": length}
    return _track(w, d, "--gt", _json(d / "gt.json", {**w["gt"], "videos": [video], "annotations": []}))


def _labelme(w, d, shape=None, text=None) -> list[str]:
    """`stow data import labelme` of one frame whose labelme file holds `shape`, or is `text`."""
    folder = d / "labelled"
    folder.mkdir()
    shutil.copy(w["frames"] / "00.png", folder / "00.png")
    payload = {"version": "7.9.1", "flags": {}, "shapes": [shape], "imagePath": "00.png", "imageData": None,
               "imageHeight": 72, "imageWidth": 96}
    (folder / "00.json").write_text(text if text is not None else json.dumps(payload, indent=2))
    return ["data", "import", "labelme", str(folder), "--out", str(d / "dataset")]


LABELME_SHAPE = {"label": "mug", "points": [[1, 1], [20, 1], [20, 20]], "group_id": None, "description": "",
                 "shape_type": "polygon", "flags": {}, "mask": None}


def _generate(d, *extra) -> list[str]:
    return ["generate", "--scene", "tabletop", "--sequences", "1", "--frames", "2", "--size", "48x36", "--quiet",
            "--out", str(d / "gen"), *extra]


def _train(w, d, *overrides) -> list[str]:
    return ["train", "--data", str(w["data"]), "--out", str(d / "run"), "--quiet", *overrides]


def _damaged_checkpoint(w, d, suffix: str) -> list[str]:
    """A real one-iteration run whose checkpoint file `suffix` is cut short, then resumed."""
    from stow.config import load_config
    from stow.methods import train

    tiny = [*TINY_NETWORK, "loss.num_points=64", "train.size=[48,36]", "train.frames=2", "train.iterations=1",
            f"train.data={w['data']}", f"train.out={d / 'run'}"]
    train(load_config(None, tiny), progress=False)
    damaged = next((d / "run" / "checkpoints").glob(f"*{suffix}"))
    damaged.write_bytes(damaged.read_bytes()[:200])
    return ["train", "--resume", "--quiet", *tiny, "train.iterations=2"]


CASES = {
    # stow eval: results
    "results not json": (lambda w, d: ["eval", "--gt", str(w["data"] / "annotations.json"), "--results",
                                       _a_file(d, "r.json")], "is not valid JSON"),
    "results not utf-8": (lambda w, d: ["eval", "--gt", str(w["data"] / "annotations.json"), "--results",
                                        (d / "r.json").write_bytes(b"\xff\xfe\x00") and str(d / "r.json")], "not a UTF-8"),
    "results missing": (lambda w, d: ["eval", "--gt", str(w["data"] / "annotations.json"), "--results",
                                      str(d / "none.json")], "does not exist"),
    "results an object": (lambda w, d: ["eval", "--gt", str(w["data"] / "annotations.json"), "--results",
                                        _json(d / "r.json", {})], "must be a JSON list"),
    "score nan": (lambda w, d: _results(w, d, _score(math.nan)), "results.json: results entry 0 (video 1) has the score nan"),
    "score infinite": (lambda w, d: _results(w, d, _score(math.inf)), "a score is a finite number"),
    "score boolean": (lambda w, d: _results(w, d, _score(True)), "a score is a finite number"),
    "score text": (lambda w, d: _results(w, d, _score("0.9")), "a score is a finite number"),
    "results rle short counts": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(0, SHORT_RLE)),
                                 "covering 2880 pixels, not the 72 x 96 = 6912"),
    "results rle short list": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(
        0, {"size": [72, 96], "counts": [100, 20]})), "covering 120 pixels"),
    "results rle negative run": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(
        0, {"size": [72, 96], "counts": [7000, -88]})), "covering 6912 pixels"),
    "results rle cut mid-run": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(
        0, {"size": [72, 96], "counts": "f9:d0P"})), "end in the middle of a run"),
    "results segmentation text": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(0, "mask")),
                                  "is not an RLE mask"),
    "results rle without counts": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].__setitem__(
        0, {"size": [72, 96]})), "is not an RLE mask"),
    "results entry not an object": (lambda w, d: _results(w, d, lambda r: r.append(3)), "is not a JSON object"),
    "results too few frames": (lambda w, d: _results(w, d, lambda r: r[0]["segmentations"].pop()),
                               "has 5 segmentations but the video has 6 frames"),
    "results unknown video": (lambda w, d: _results(w, d, lambda r: r[0].__setitem__("video_id", 99)),
                              "the video id is not in the ground truth"),
    "eval threshold nan": (lambda w, d: _results(w, d, lambda r: None) + ["--score-threshold", "nan"],
                           "the score threshold must be a finite number"),
    # stow eval: ground truth
    "gt rle short counts": (lambda w, d: _gt(w, d, _set_seg(SHORT_RLE)), "covering 2880 pixels"),
    "gt annotation not an object": (lambda w, d: _gt(w, d, lambda g: g["annotations"].append("x")),
                                    "gt.json: ground-truth annotation 8 is not a JSON object"),
    "gt video not an object": (lambda w, d: _gt(w, d, lambda g: g["videos"].append(7)),
                               "gt.json: video 2 is not a JSON object with integer id"),
    "gt without length": (lambda w, d: _gt(w, d, lambda g: g["videos"][0].pop("length")),
                          "gt.json: video 0 is not a JSON object with integer id, length"),
    "gt a folder": (lambda w, d: ["eval", "--gt", str(w["data"]), "--results", _json(d / "r.json", [])],
                    "is a folder; give the JSON file in it"),
    "gt a list": (lambda w, d: ["eval", "--gt", _json(d / "gt.json", []), "--results", _json(d / "r.json", [])],
                  "must be a JSON object"),
    # stow data check
    "check rle short counts": (lambda w, d: _check(w, d, _set_seg(SHORT_RLE)), "covering 2880 pixels"),
    "check segmentation text": (lambda w, d: _check(w, d, _set_seg("mask")), "is not an RLE mask"),
    "check rle without counts": (lambda w, d: _check(w, d, _set_seg({"size": [72, 96]})), "is not an RLE mask"),
    "check rle counts a number": (lambda w, d: _check(w, d, _set_seg({"size": [72, 96], "counts": 5})),
                                  "neither a compressed string nor a list"),
    "check wrong area": (lambda w, d: _check(w, d, _set_first("areas", 3)), "has the area 3 but its mask covers"),
    "check area text": (lambda w, d: _check(w, d, _set_first("areas", "big")), "has the area 'big'"),
    "check wrong bbox": (lambda w, d: _check(w, d, _set_first("bboxes", [0, 0, 1, 1])), "has the bbox [0, 0, 1, 1]"),
    "check annotation without id": (lambda w, d: _check(w, d, lambda g: g["annotations"][0].pop("id")),
                                    "every annotation needs an integer id"),
    "check annotation not an object": (lambda w, d: _check(w, d, lambda g: g["annotations"].insert(0, [1])),
                                       "annotations entry 0 is not a JSON object"),
    "check video not an object": (lambda w, d: _check(w, d, lambda g: g["videos"].append(None)),
                                  "videos entry 2 is not a JSON object"),
    "check no videos list": (lambda w, d: _check(w, d, lambda g: g.pop("videos")), "has no 'videos' list"),
    "check missing folder": (lambda w, d: ["data", "check", str(d / "none"), "--quiet"], "does not exist"),
    # stow track
    "track frames of two sizes": (_resized_frame, "every frame of a sequence must have one size"),
    "track depth of another size": (_resized_depth, "give depth aligned to the colour frames"),
    "track no frames": (lambda w, d: ["track", "--weights", str(w["weights"]), "--input", str(d), "--out",
                                      str(d / "out"), "--quiet"], "no frames found"),
    "track weights missing": (lambda w, d: _track(w, d)[:2] + [str(d / "none.safetensors")] + _track(w, d)[3:],
                              "not found"),
    "track weights not safetensors": (lambda w, d: ["track", "--weights", _a_file(d, "w.safetensors"), "--input",
                                                    str(w["frames"]), "--out", str(d / "out")],
                                      "is not a safetensors weights file"),
    "track weights truncated": (_truncated_weights, "is not a safetensors weights file"),
    "track weights bad input size": (lambda w, d: ["track", "--weights", str(_weights_with(w, d, input_size="big")),
                                                   "--input", str(w["frames"]), "--out", str(d / "out")],
                                     "has the input size 'big' in its metadata"),
    "track weights zero input size": (lambda w, d: ["track", "--weights", str(_weights_with(w, d, input_size="0x48")),
                                                    "--input", str(w["frames"]), "--out", str(d / "out")],
                                      "both sides must be positive"),
    "track weights wrong-typed field": (lambda w, d: _model_field(w, d, "hidden_dim", "wide"),
                                        "model.hidden_dim needs a number, not 'wide'"),
    "track weights wrong-typed flag": (lambda w, d: _model_field(w, d, "multi_frame", "yes please"),
                                       "model.multi_frame needs true or false"),
    "track weights zero depth unit": (lambda w, d: _model_field(w, d, "depth_unit", 0),
                                      "model.depth_unit must be a positive number, not 0"),
    "track out is a file": (lambda w, d: _track(w, d)[:-3] + ["--out", _a_file(d), "--quiet"], "file is a file; give a folder"),
    "track out under a file": (lambda w, d: _track(w, d)[:-3] + ["--out", _a_file(d) + "/sub", "--quiet"],
                               "file is a file; give a folder"),
    "track out holds other files": (lambda w, d: _track(w, d)[:-3] + ["--out", str(Path(_a_file(d)).parent), "--quiet"],
                                    "which stow track did not write"),
    "track device nonsense": (lambda w, d: _track(w, d, "--device", "gpu"), "--device gpu is not a device"),
    "track threshold nan": (lambda w, d: _track(w, d, "--delta-score", "nan"),
                            "tracker.delta_score must be a finite number"),
    "track colour weight negative": (lambda w, d: _track(w, d, "--colour-weight", "-1"),
                                     "tracker.colour_weight must be a finite number, at least 0"),
    "track colour term off, delta_match kept": (lambda w, d: _track(w, d, "--colour-weight", "0", "--delta-match", "1.5"),
                                                "tracker.delta_match 1.5 can never be met"),
    "track old score threshold": (lambda w, d: _track(w, d, "--score-threshold", "0.5"),
                                  "--score-threshold is now --delta-score (stow eval keeps its own --score-threshold)"),
    "track old match threshold": (lambda w, d: _track(w, d, "--match-threshold", "0.3"),
                                  "--match-threshold is now --delta-match (stow eval keeps its own --score-threshold)"),
    "track depth count": (lambda w, d: _track(w, d, "--depth", str(w["depth"] / "0[0-2].png"), weights="rgbd"),
                          "6 frames but 3 depth images"),
    "track unreadable frame": (lambda w, d: ["track", "--weights", str(w["weights"]), "--input",
                                             _a_file(d, "shot.png"), "--out", str(d / "out")], "as an image"),
    "track over-large frame": (_huge_frame, "frames/03.png (pixels <= CV_IO_MAX_IMAGE_PIXELS)"),
    "check over-large frame": (_huge_frame_in_dataset, "rgb/00002.png (pixels <= CV_IO_MAX_IMAGE_PIXELS)"),
    "track gt of several videos": (lambda w, d: _track(w, d, "--gt", str(w["data"] / "annotations.json")),
                                   "with --input, give the annotations file of that one sequence"),
    "track gt of another length": (lambda w, d: _gt_of_length(w, d, 3), "its video has 3 frames, but --input has 6"),
    "track report videos negative": (lambda w, d: ["track", "--weights", str(w["weights"]), "--data", str(w["data"]),
                                                   "--out", str(d / "out"), "--report-videos", "-1", "--quiet"],
                                     "--report-videos -1: give 0 or more"),
    "track report frames zero": (lambda w, d: _track(w, d, "--report-frames", "0"),
                                 "--report-frames 0: give 1 or more"),
    # stow data import labelme (tests/test_labelme.py has the rest)
    "labelme not json": (lambda w, d: _labelme(w, d, text="{"), "00.json is not valid JSON"),
    "labelme not a labelme file": (lambda w, d: _labelme(w, d, text="[]"), "is not a labelme file"),
    "labelme points not numbers": (lambda w, d: _labelme(w, d, {**LABELME_SHAPE, "points": [[1, "a"], [2, 2], [3, 1]]}),
                                   "has points that are not a list of [x, y] numbers"),
    "labelme two-point polygon": (lambda w, d: _labelme(w, d, {**LABELME_SHAPE, "points": [[1, 1], [5, 5]]}),
                                  "a polygon needs at least 3 points, not 2"),
    "labelme group id true": (lambda w, d: _labelme(w, d, {**LABELME_SHAPE, "group_id": True}),
                              "has the group_id True; give a whole number or null"),
    "labelme label missing": (lambda w, d: _labelme(w, d, {**LABELME_SHAPE, "label": None}),
                              "every shape needs a text label"),
    "labelme mask not png": (lambda w, d: _labelme(w, d, {**LABELME_SHAPE, "shape_type": "mask", "mask": "bm90IGEgcG5n",
                                                          "points": [[1, 1], [5, 5]]}),
                             "has a mask that is not a base64-encoded PNG"),
    "labelme half-stated size": (lambda w, d: _labelme(w, d, text=json.dumps({
        "version": "7.9.1", "shapes": [LABELME_SHAPE], "imagePath": "00.png", "imageData": None, "imageWidth": 96})),
        "gives imageWidth but no imageHeight"),
    # stow generate
    "generate zero frames": (lambda w, d: _generate(d, "--frames", "0"), "must be at least 1"),
    "generate zero sequences": (lambda w, d: _generate(d, "--sequences", "0"), "must be at least 1"),
    "generate probability above 1": (lambda w, d: _generate(d, "--p-move", "1.5"), "--p-move is a probability"),
    "generate negative probability": (lambda w, d: _generate(d, "--p-remove", "-0.1"), "--p-remove is a probability"),
    "generate probability nan": (lambda w, d: _generate(d, "--p-flip", "nan"), "--p-flip is a probability"),
    "generate out is a file": (lambda w, d: _generate(d)[:-1] + [_a_file(d)], "File exists"),
    "generate over foreign annotations": (lambda w, d: _json(d / "gen" / "annotations.json", w["gt"]) and _generate(d),
                                          "holds annotations.json but no dataset.json"),
    "generate without its dataset.json": (lambda w, d: (shutil.copytree(w["data"], d / "gen"),
                                                        (d / "gen" / "dataset.json").unlink()) and _generate(d),
                                          "holds annotations.json but no dataset.json"),
    "generate unknown assets": (lambda w, d: _generate(d, "--assets", "nope"), "unknown asset sources ['nope']"),
    "generate shard out of range": (lambda w, d: _generate(d, "--shard", "2/2"), "--shard must be i/N"),
    "generate size too small": (lambda w, d: _generate(d, "--size", "8x8"), "outside 16x16"),
    "merge a folder that is no shard": (lambda w, d: ["data", "merge", "--out", str(d / "m"), str(d)],
                                        "dataset.json: No such file or directory"),
    # stow train
    "train negative iterations": (lambda w, d: _train(w, d, "train.iterations=-5"), "train.iterations must be at least 1"),
    "train checkpoint every 0": (lambda w, d: _train(w, d, "train.checkpoint_every=0"),
                                 "train.checkpoint_every must be at least 1"),
    "train unknown key": (lambda w, d: _train(w, d, "train.speed=3"), "unknown config key train.speed"),
    "train config missing": (lambda w, d: ["train", "--config", str(d / "none.yaml")], "config file"),
    "train data missing": (lambda w, d: ["train", "--data", str(d / "none"), "--out", str(d / "run"), "--quiet",
                                         *TINY_NETWORK], "annotations.json not found"),
    "train data folder with a comma": (lambda w, d: ["train", "--data", str(d / "a,b"), "--out", str(d / "run"), "--quiet",
                                                     *TINY_NETWORK], "holds a comma"),
    "train weights checkpoint cut short": (lambda w, d: _damaged_checkpoint(w, d, ".safetensors"), "cannot be read"),
    "train state checkpoint cut short": (lambda w, d: _damaged_checkpoint(w, d, ".state.pt"), "cannot be read"),
}
if not torch.cuda.is_available():
    CASES["track cuda without cuda"] = (lambda w, d: _track(w, d, "--device", "cuda"), "no CUDA GPU is available")


def _hashes(*folders: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for folder in folders for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_ends_in_one_clear_error(case, world, tmp_path, capsys):
    make, expected = CASES[case]
    argv = make(world, tmp_path)
    before = _hashes(tmp_path, world["data"], world["frames"].parent)
    code = main(argv)
    out, err = capsys.readouterr()
    assert code == 1, (out, err)
    errors = [line for line in err.splitlines() if line.startswith("stow: error: ")]
    assert len(errors) == 1 and expected in errors[0], err
    assert "Traceback" not in out + err
    assert _hashes(tmp_path, world["data"], world["frames"].parent) == before


def test_a_diverging_run_stops_with_advice_not_a_traceback(world, tmp_path, capsys):
    # a NaN network used to stop scipy's assignment first; now the loop's own check speaks
    argv = ["train", "--data", str(world["data"]), "--out", str(tmp_path / "run"), "--quiet", *TINY_NETWORK,
            "loss.num_points=64", "train.size=[48,36]", "train.frames=2", "train.iterations=40", "train.lr=1e12",
            "train.warmup_iters=0", "train.clip_grad_norm=0", "train.checkpoint_every=1000"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and "lower train.lr" in err.splitlines()[-1]


def test_debug_shows_the_traceback(world, tmp_path, capsys):
    argv = _results(world, tmp_path, _score(math.nan))
    assert main(["--debug", *argv]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "stow: error: " in err.splitlines()[-1]
