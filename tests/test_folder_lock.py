"""`stow generate` locks its output folder: a second live writer is refused with the holder's pid,
the lock of a killed writer is taken over, and a finished dataset is read without the lock."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

from stow.cli import main
from stow.data.check import check_dataset
from stow.folder_lock import LOCK_NAME

HOLD = "import sys, time; from stow.folder_lock import folder_lock\n" \
       "with folder_lock(sys.argv[1]):\n    print('locked', flush=True); time.sleep(600)"


def test_second_writer_refused_and_dead_writers_lock_taken_over(tmp_path, capsys):
    out = tmp_path / "data"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        args = ["generate", "--scene", "tabletop", "--sequences", "1", "--frames", "2", "--size", "48x36", "--quiet",
                "--out", str(out)]
        assert main(args) == 1
        err = capsys.readouterr().err
        assert f"is being written by another stow process (pid {holder.pid}" in err and "Traceback" not in err
        assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # the refused run wrote nothing
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert (out / LOCK_NAME).exists()  # a killed writer leaves its lock file, with its pid
    assert main(args) == 0
    assert not (out / LOCK_NAME).exists()
    assert check_dataset(out, progress=False).videos == 1


def test_merge_takes_the_same_lock(tmp_path, capsys):
    assert main(["generate", "--scene", "tabletop", "--sequences", "1", "--frames", "2", "--size", "48x36", "--quiet",
                 "--out", str(tmp_path / "shard")]) == 0
    out = tmp_path / "merged"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(["data", "merge", "--out", str(out), str(tmp_path / "shard")]) == 1
        assert f"is being written by another stow process (pid {holder.pid}" in capsys.readouterr().err
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()


def test_two_concurrent_generates_give_one_dataset_and_one_refusal(tmp_path):
    out = tmp_path / "data"
    runs = [subprocess.Popen([sys.executable, "-m", "stow.cli", "generate", "--scene", "tabletop", "--sequences", "2",
                              "--frames", "2", "--size", "48x36", "--quiet", "--seed", str(seed), "--out", str(out)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for seed in (3, 4)]
    codes, errors = zip(*((run.wait(timeout=300), run.stderr.read()) for run in runs))
    assert sorted(codes) == [0, 1], errors
    loser = errors[codes.index(1)]
    assert "is being written by another stow process" in loser or "made with other arguments" in loser
    winner_seed = (3, 4)[codes.index(0)]
    assert json.loads((out / "dataset.json").read_text())["config"]["seed"] == winner_seed
    assert check_dataset(out, progress=False).videos == 2


def test_a_finished_dataset_is_read_while_another_job_holds_its_lock(tmp_path, capsys):
    out = tmp_path / "data"
    args = ["generate", "--scene", "tabletop", "--sequences", "2", "--frames", "2", "--size", "48x36", "--quiet",
            "--out", str(out)]
    assert main(args) == 0
    assert capsys.readouterr().out.startswith("wrote ")
    written = (out / "annotations.json").stat().st_mtime_ns
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert main(args) == 0
        said = capsys.readouterr()
        assert said.out.strip() == f"{out} already holds this dataset whole: nothing written", said.err
        assert (out / "annotations.json").stat().st_mtime_ns == written  # read, not made again
        assert main([a if a != "2" else "3" for a in args]) == 1  # other arguments: the lock, then their refusal
        assert f"is being written by another stow process (pid {holder.pid}" in capsys.readouterr().err
        (out / "videos" / "00001" / "sequence.json").unlink()  # a sequence lost: unfinished, so it needs the lock
        assert main(args) == 1
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait()
    assert main(args) == 0 and check_dataset(out, progress=False).videos == 2
