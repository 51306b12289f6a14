"""benchmarks/gpu_train.sh end to end on CPU at a tiny size: it generates both sets, trains, leaves
weights, the training log and a video AP figure, and a rerun skips every finished stage."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import TINY_NETWORK

from stow.data import ytvis
from stow.weights import read_metadata

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "gpu_train.sh"


def _run(out: Path) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",  # this venv's stow
        "OMP_NUM_THREADS": "1",  # a tiny network gains nothing from threads, which thrash on a busy machine
        "STOW_OUT": str(out), "STOW_TRAIN_SEQUENCES": "4", "STOW_TEST_SEQUENCES": "2", "STOW_FRAMES": "4",
        "STOW_SIZE": "96x72", "STOW_GENERATE_WORKERS": "1", "STOW_ITERATIONS": "3", "STOW_BATCH": "2",
        "STOW_LOADER_WORKERS": "0", "STOW_OVERRIDES": " ".join(TINY_NETWORK + ["loss.num_points=256"]),
    }
    return subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True, timeout=300)


def test_recipe_trains_evaluates_and_resumes_at_a_tiny_size(tmp_path):
    out = tmp_path / "recipe"
    first = _run(out)
    assert first.returncode == 0, first.stdout + first.stderr
    assert [len(ytvis.load(out / f"data/{s}/annotations.json")["videos"]) for s in ("train", "test")] == [4, 2]
    test_set = ytvis.load(out / "data/test/dataset.json")["config"]
    assert (test_set["split"], test_set["seed"]) == ("test", 1)  # held out: unseen objects, another seed

    weights = out / "weights.safetensors"
    assert weights.stat().st_size < 16 * 1024 * 1024 and read_metadata(weights)["iteration"] == "3"
    assert (out / "train/log.csv").read_text().splitlines()[-1].startswith("3,")
    assert (out / "logs/train.log").is_file() and (out / "train/val.csv").is_file()
    ap50 = json.loads((out / "eval.json").read_text())["video"]["AP50"]
    assert 0 <= ap50 <= 1 and f"video AP50 {100 * ap50:.1f} on the held-out set" in first.stdout

    stamp = weights.stat().st_mtime_ns
    again = _run(out)
    assert again.returncode == 0, again.stdout + again.stderr
    for name in ("train", "track", "eval"):
        assert f"== {name}: done before" in again.stdout
    assert weights.stat().st_mtime_ns == stamp
