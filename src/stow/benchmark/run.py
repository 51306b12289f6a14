"""Train (or reuse) every method of the comparison on one scene, track its test split, score it and
record the figures in RESULTS/SCENE.json, from which report.py writes docs/results.md.

Runs live in RUNS/SCENE/RUN: a finished run (weights.safetensors beside the same config.yaml) is
reused, an interrupted one resumes from its checkpoint, and a folder trained with another config
is refused rather than mixed in. Results are re-made whenever their weights are newer.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import yaml

from stow.baselines.minvis import MinVIS
from stow.baselines.sift import SiftTracker
from stow.baselines.video_queries import VideoQueryTracker
from stow.benchmark.methods import Method
from stow.config import Config, load_config
from stow.data import ytvis
from stow.eval.evaluate import evaluate
from stow.eval.vis_ap import precision_recall_curve
from stow.fileio import atomic_write_text
from stow.track.run import track_dataset
from stow.track.tracker import Tracker
from stow.train.loop import train
from stow.weights import input_size, load_model

TRACKERS = {"stow": Tracker, "minvis": MinVIS, "sift": SiftTracker, "video_queries": VideoQueryTracker}


def budget_overrides(base: Config, iterations: int | None) -> list[str]:
    """train.iterations, with the learning-rate steps moved in proportion, as overrides."""
    if iterations is None:
        return []
    steps = [round(s * iterations / base.train.iterations) for s in base.train.lr_steps]
    return [f"train.iterations={iterations}", f"train.lr_steps={steps}"]


def run_config(config: Path, method: Method, scene_dir: Path, train_data: Path, overrides: list[str]) -> Config:
    """The scene's config with the method's overrides, then the user's (the same for every method)."""
    return load_config(config, list(method.overrides) + list(overrides) + [
        f"train.data={train_data}", "train.val_data=null", f"train.out={scene_dir / method.run}"])


def _comparable(config: dict) -> dict:
    """A config as YAML reads it back (tuples as lists), less the run folder, which may have moved."""
    config = yaml.safe_load(yaml.safe_dump(config))
    config["train"].pop("out", None)
    return config


def trained_weights(cfg: Config, progress: bool) -> Path:
    """The run's final weights, training (or resuming) it first if needed."""
    run = Path(cfg.train.out)
    recorded = run / "config.yaml"
    if recorded.exists() and _comparable(yaml.safe_load(recorded.read_text())) != _comparable(cfg.to_dict()):
        raise ValueError(f"{run} holds a run trained with another config; delete it or choose another --runs")
    weights = run / "weights.safetensors"
    return weights if weights.exists() else train(cfg, resume=True, progress=progress)


def make_tracker(method: Method, weights: Path):
    return TRACKERS[method.tracker](load_model(weights), input_size(weights), **method.options)


def describe_data(root: Path) -> dict:
    """Counts, plus the `stow generate` command that remakes the dataset when its record allows."""
    data = ytvis.load(root / "annotations.json")
    info = {"path": str(root), "videos": len(data["videos"]), "frames": sum(v["length"] for v in data["videos"]),
            "tracks": len(data["annotations"])}
    record = root / "dataset.json"
    if record.exists():
        c = json.loads(record.read_text())["config"]
        info["command"] = (f"stow generate --scene {c['scene']} --split {c['split']} --sequences {c['sequences']} "
                           f"--frames {c['frames']} --size {c['width']}x{c['height']} --seed {c['seed']} --out {root}")
    return info


def score_method(method: Method, weights: Path, test_data: Path, out: Path, progress: bool) -> dict:
    """Track the test split (unless results newer than the weights exist) and score it."""
    results, timing = out / "results.json", out / "timing.json"
    if not (results.exists() and timing.exists() and results.stat().st_mtime > weights.stat().st_mtime):
        tracker = make_tracker(method, weights)
        start = time.perf_counter()
        track_dataset(tracker, test_data, out, progress=progress)
        videos = len(ytvis.load(test_data / "annotations.json")["videos"])
        atomic_write_text(timing, json.dumps({"seconds_per_video": (time.perf_counter() - start) / videos}))
    gt = test_data / "annotations.json"
    return {"title": method.title, "run": method.run, "weights": str(weights), "overrides": list(method.overrides),
            "tracker": method.tracker, "tracker_options": method.options, "paper": method.paper,
            "metrics": evaluate(gt, results), "curve": precision_recall_curve(ytvis.load(gt), ytvis.load(results)),
            "seconds_per_video": json.loads(timing.read_text())["seconds_per_video"]}


def run_benchmark(scene: str, methods: list[Method], config: Path, train_data: Path, test_data: Path, runs: Path,
                  results_dir: Path, overrides: list[str] = (), iterations: int | None = None, command: str = "",
                  progress: bool = True) -> Path:
    """Every method on one scene; returns the written RESULTS/SCENE.json."""
    for root in (train_data, test_data):
        if not (Path(root) / "annotations.json").is_file():
            raise FileNotFoundError(f"{root} is not a dataset folder (no annotations.json); make it with stow generate")
    base = load_config(config, list(overrides))
    overrides = list(overrides) + budget_overrides(base, iterations)
    scene_dir = Path(runs) / scene
    summary = {"scene": scene, "command": command, "config": str(config), "overrides": overrides,
               "train_data": describe_data(Path(train_data)), "test_data": describe_data(Path(test_data)),
               "methods": {}}
    for k, method in enumerate(methods, start=1):
        cfg = run_config(config, method, scene_dir, train_data, overrides)
        if progress:
            print(f"[{k}/{len(methods)}] {method.name}: run {cfg.train.out} ({cfg.train.iterations} iterations)", flush=True)
        weights = trained_weights(cfg, progress)
        summary["methods"][method.name] = score_method(method, weights, Path(test_data), scene_dir / "results" / method.name,
                                                       progress)
        summary["budget"] = {"iterations": cfg.train.iterations, "frames": cfg.train.frames,
                             "batch_size": cfg.train.batch_size, "size": list(cfg.train.size), "seed": cfg.train.seed,
                             "images": cfg.train.iterations * cfg.train.frames * cfg.train.batch_size,
                             "backbone": cfg.model.backbone, "lr": cfg.train.lr, "lr_steps": list(cfg.train.lr_steps)}
    path = Path(results_dir) / f"{scene}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(summary, indent=1))
    return path
