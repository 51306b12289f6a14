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


def _children(pid: int) -> list[int]:
    return [int(c) for c in open(f"/proc/{pid}/task/{pid}/children").read().split()]


def _running(pid: int) -> bool:
    """Alive and not a zombie waiting to be reaped."""
    try:
        return open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_killed_multi_worker_run_leaves_no_worker_behind(tmp_path):
    out = tmp_path / "data"
    proc = _stow(*ARGS, "--workers", "2", "--out", str(out), stderr=subprocess.DEVNULL)
    deadline, workers = time.time() + 120, []
    while proc.poll() is None and time.time() < deadline and len(workers) < 2:
        time.sleep(0.05)
        workers = [c for c in _children(proc.pid) if "spawn_main" in open(f"/proc/{c}/cmdline").read()]
    assert len(workers) == 2, "the run ended before its workers were seen"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while any(_running(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_running(w) for w in workers)
