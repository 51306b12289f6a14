"""`stow track --input` changes its output folder as a unit: a rerun leaves no stale masks of a longer
earlier run, and a kill -9 mid-write leaves one whole output (old or new), never a mix."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
from conftest import tiny_weights

from stow.cli import main
from stow.data import ytvis


def _frames(tabletop_dir, folder, count):
    folder.mkdir()
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    for t, name in enumerate(video["file_names"][:count]):
        shutil.copy(tabletop_dir / name, folder / f"{t:02d}.png")
    return folder


def _assert_whole(out, frames):
    """One run's output: as many masks and overlays as frames.json lists, each mask id a results entry."""
    listed = json.loads((out / "frames.json").read_text())
    results = json.loads((out / "results.json").read_text())
    assert len(listed) == frames and all(len(r["segmentations"]) == frames for r in results)
    assert sorted(p.name for p in (out / "masks").iterdir()) == [f"{t:03d}.png" for t in range(frames)]
    assert sorted(p.name for p in (out / "overlays").iterdir()) == [f"{t:03d}.png" for t in range(frames)]
    ids = {int(i) for t in range(frames) for i in np.unique(cv2.imread(str(out / f"masks/{t:03d}.png"), -1)) if i}
    assert ids <= set(range(1, len(results) + 1))


def test_rerun_leaves_no_stale_masks(tmp_path, tabletop_dir):
    weights = tiny_weights(tmp_path / "w.safetensors")
    out = tmp_path / "out"
    for count in (6, 3):
        frames = _frames(tabletop_dir, tmp_path / f"frames{count}", count)
        assert main(["track", "--weights", str(weights), "--input", str(frames), "--out", str(out), "--quiet",
                     "--delta-score", "0"]) == 0
        _assert_whole(out, count)
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary folder left


def test_kill_mid_write_leaves_one_whole_output(tmp_path, tabletop_dir):
    weights = tiny_weights(tmp_path / "w.safetensors")
    out = tmp_path / "out"
    long_run = _frames(tabletop_dir, tmp_path / "long", 6)
    assert main(["track", "--weights", str(weights), "--input", str(long_run), "--out", str(out), "--quiet",
                 "--delta-score", "0"]) == 0
    short_run = _frames(tabletop_dir, tmp_path / "short", 3)
    command = [sys.executable, "-m", "stow.cli", "track", "--weights", str(weights), "--input", str(short_run),
               "--out", str(out), "--quiet", "--delta-score", "0"]
    process = subprocess.Popen(command, env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.monotonic() + 120
    while process.poll() is None and time.monotonic() < deadline:
        if any(p.name.endswith(".tmp") for p in tmp_path.iterdir()):  # the new output is being written
            os.kill(process.pid, signal.SIGKILL)
            break
    process.wait()
    _assert_whole(out, 3 if process.returncode == 0 else 6)
