"""An interrupted `stow generate` keeps its finished sequences and a rerun makes only the rest."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

ARGS = ["generate", "--scene", "shelf", "--sequences", "4", "--frames", "3", "--size", "64x48", "--seed", "9", "--quiet"]


def _stow(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "stow.cli", *args], **kwargs)


def test_killed_run_resumes_where_it_stopped(tmp_path):
    first = tmp_path / "interrupted"
    proc = _stow(*ARGS, "--out", str(first), stderr=subprocess.DEVNULL)
    marker = first / "videos/00000/sequence.json"
    deadline = time.time() + 120
    while not marker.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # a crash: no clean-up code runs
    proc.wait()
    assert marker.exists() and not (first / "annotations.json").exists()
    kept = {p: p.stat().st_mtime_ns for p in (first / "videos").glob("0*/sequence.json")}
    assert 1 <= len(kept) < 4

    assert _stow(*ARGS, "--out", str(first)).wait() == 0
    for path, mtime in kept.items():
        assert path.stat().st_mtime_ns == mtime, f"{path} was made again"
    assert not list((first / "videos").glob(".tmp-*"))

    clean = tmp_path / "clean"
    assert _stow(*ARGS, "--out", str(clean)).wait() == 0
    assert (first / "annotations.json").read_bytes() == (clean / "annotations.json").read_bytes()
