"""Parts of a test set scored on their own with the real evaluator: benchmarks/evaluate_weights.py's blocks
(and two weights files compared block by block from the command line) and window_ap.py's first videos."""

from __future__ import annotations

import subprocess
import sys

from conftest import BENCHMARKS, benchmark_script, tiny_weights

from stow.data import ytvis

SCRIPT = BENCHMARKS / "evaluate_weights.py"
WINDOW_AP = BENCHMARKS / "window_ap.py"


def _as_results(annotations: list) -> list:
    return [{"video_id": a["video_id"], "category_id": a["category_id"], "score": 1.0,
             "segmentations": a["segmentations"]} for a in annotations]


def test_each_block_is_scored_on_its_own_videos(shelf_dir):
    gt = ytvis.load(shelf_dir / "annotations.json")
    second = gt["videos"][1]["id"]
    block_figures = benchmark_script("evaluate_weights").block_figures
    perfect = block_figures(gt, _as_results(gt["annotations"]), 1)
    assert [figures["AP50"] for figures in perfect] == [1.0, 1.0]
    assert [figures["HOTA"] for figures in perfect] == [1.0, 1.0]

    without_second = _as_results([a for a in gt["annotations"] if a["video_id"] != second])
    blocks = block_figures(gt, without_second, 1)
    assert blocks[0] == perfect[0]  # the first video's block does not see the second's misses
    assert blocks[1]["AP50"] == 0.0 and blocks[1]["image AP"] == 0.0
    assert len(block_figures(gt, without_second, 2)) == 1  # one block of both videos


def test_two_files_are_compared_block_by_block(tmp_path, shelf_dir):
    files = [str(tiny_weights(tmp_path / "a.safetensors")), str(tiny_weights(tmp_path / "b.safetensors", False))]
    run = subprocess.run([sys.executable, str(SCRIPT), "--weights", *files, "--data", str(shelf_dir), "--blocks", "1"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.count("block 0:") == 2 and run.stdout.count("block 1:") == 2
    assert "b.safetensors minus the first file" in run.stdout and "a.safetensors minus" not in run.stdout
    lines = run.stdout.splitlines()
    after = lines[next(k for k, line in enumerate(lines) if "minus the first file" in line) + 1:]
    assert [line.split(":")[0] for line in after] == ["video AP", "AP50", "image AP", "HOTA"]
    assert all(line.count(" +") + line.count(" -") >= 2 and "; mean " in line for line in after)  # 2 blocks, a mean

    refused = subprocess.run([sys.executable, str(SCRIPT), "--weights", *files, "--data", str(shelf_dir),
                              "--sheet", str(tmp_path / "x.png")], capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2 and "one --weights file" in refused.stderr


def test_window_ap_scores_the_first_videos_alone(tmp_path, shelf_dir):
    out = tmp_path / "window-ap"
    run = subprocess.run([sys.executable, str(WINDOW_AP), "--data", str(shelf_dir), "--videos", "1", "--windows", "2",
                          "--modes", "offline", "--weights", str(tiny_weights(tmp_path / "a.safetensors")),
                          "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    first = ytvis.load(shelf_dir / "annotations.json")["videos"][0]["id"]
    kept = ytvis.load(out / "annotations.json")
    assert [video["id"] for video in kept["videos"]] == [first]
    assert kept["annotations"] and {a["video_id"] for a in kept["annotations"]} == {first}
    assert {r["video_id"] for r in ytvis.load(out / "offline-2" / "results.json")} <= {first}
    assert "(1 videos" in run.stdout and run.stdout.count("| offline |") == 2  # window 2 and the full length
