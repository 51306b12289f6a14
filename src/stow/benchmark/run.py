"""Train (or reuse) every method of the comparison on one scene, track its test split, score it and
record the figures in RESULTS/SCENE.json, from which report.py writes docs/results.md.

Runs live in RUNS/SCENE/RUN: a finished run (weights.safetensors beside the same config.yaml) is
reused, an interrupted one resumes from its checkpoint, and a folder trained with another config
is refused rather than mixed in. Tracking results are reused only while the weights, the tracker
and the test data they were made from are unchanged. A rerun for some methods (--methods) adds to
the scene's summary when the config, overrides and data are the same, and replaces it otherwise.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import yaml

from stow.benchmark.pictures import comparison_sheet
from stow.config import Config, load_config
from stow.data import ytvis
from stow.eval.evaluate import evaluate
from stow.fileio import atomic_write_text
from stow.methods import METHODS, Method, load_tracker, method_settings, train
from stow.track.run import track_dataset
from stow.viz import save_png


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
    """A config's training sections as YAML reads them back (tuples as lists), less the run folder,
    which may have moved; tracker settings do not change what is trained."""
    config = yaml.safe_load(yaml.safe_dump({k: config.get(k) for k in ("model", "loss", "train")}))
    config["train"].pop("out", None)
    return config


def check_run(cfg: Config) -> None:
    """A run folder may be reused or resumed only by the config it was started with."""
    recorded = Path(cfg.train.out) / "config.yaml"
    if recorded.exists() and _comparable(yaml.safe_load(recorded.read_text())) != _comparable(cfg.to_dict()):
        raise ValueError(f"{cfg.train.out} holds a run trained with another config; delete it or choose another --runs")


def describe_data(root: Path) -> dict:
    """Counts, plus the `stow generate` command that remakes the dataset when its record allows."""
    data = ytvis.load(root / "annotations.json")
    info = {"path": str(root), "videos": len(data["videos"]), "frames": sum(v["length"] for v in data["videos"]),
            "tracks": len(data["annotations"])}
    record = root / "dataset.json"
    if record.exists():
        c = json.loads(record.read_text())["config"]
        info["command"] = (f"stow generate --scene {c['scene']} --split {c['split']} --sequences {c['sequences']} "
                           f"--frames {c['frames']} --size {c['width']}x{c['height']} --seed {c['seed']} "
                           f"--look {c.get('look', 'plain')}"  # records from before looks are plain
                           + (f" --light-change {c['light_change']}" if c.get("light_change") else "")
                           + f" --out {root}")
    return info


def _file_hash(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def score_method(method: Method, weights: Path, test_data: Path, out: Path, progress: bool) -> dict:
    """Track the test split, unless results made by the same weights, tracker and test data exist,
    and score them."""
    results, record = out / "results.json", out / "record.json"
    gt_path = test_data / "annotations.json"
    gt = ytvis.load(gt_path)
    settings = dataclasses.asdict(method_settings(weights, method))  # the file's, then the method's, as tracked
    made_by = {"weights": _file_hash(weights), "tracker": method.tracker.name, "options": settings,
               "test_data": _file_hash(gt_path)}
    if not (results.exists() and record.exists() and json.loads(record.read_text())["made_by"] == made_by):
        tracker = load_tracker(weights, method=method.name)
        start = time.perf_counter()
        track_dataset(tracker, test_data, out, progress=progress)
        atomic_write_text(record, json.dumps({"made_by": made_by,
                                              "seconds_per_video": (time.perf_counter() - start) / len(gt["videos"])}))
    metrics = evaluate(gt, results, with_curve=True)
    return {"title": method.title, "run": method.run, "weights": str(weights), "overrides": list(method.overrides),
            "tracker": method.tracker.name, "tracker_options": settings, "paper": method.paper,
            "curve": metrics.pop("curve"), "metrics": metrics,
            "seconds_per_video": json.loads(record.read_text())["seconds_per_video"]}


def previous_summary(path: Path, summary: dict) -> dict:
    """The methods already recorded at `path` with the same config, overrides and data (a rerun with
    --methods adds to them); a summary made otherwise is replaced, never mixed in."""
    if not path.exists():
        return {}
    old = json.loads(path.read_text())
    same = all(old.get(k) == summary[k] for k in ("config", "overrides", "train_data", "test_data"))
    return old if same else {}


def run_benchmark(scene: str, methods: list[Method], config: Path, train_data: Path, test_data: Path, runs: Path,
                  results_dir: Path, images: Path, overrides: list[str] = (), iterations: int | None = None,
                  command: str = "", progress: bool = True) -> Path:
    """Every method on one scene; returns the written RESULTS/SCENE.json. IMAGES/tracks-SCENE.png
    shows the first test video as each method tracked it."""
    for root in (train_data, test_data):
        if not (Path(root) / "annotations.json").is_file():
            raise FileNotFoundError(f"{root} is not a dataset folder (no annotations.json); make it with stow generate")
    base = load_config(config, list(overrides))
    overrides = list(overrides) + budget_overrides(base, iterations)
    scene_dir = Path(runs) / scene
    configs = [run_config(config, method, scene_dir, train_data, overrides) for method in methods]
    for cfg in configs:  # refuse before any training, not after hours of it
        check_run(cfg)
    path = Path(results_dir) / f"{scene}.json"
    summary = {"scene": scene, "config": str(config), "overrides": overrides,
               "train_data": describe_data(Path(train_data)), "test_data": describe_data(Path(test_data))}
    previous = previous_summary(path, summary)
    summary["commands"] = [c for c in previous.get("commands", []) if c != command] + [command]
    scored = dict(previous.get("methods", {}))
    for k, (method, cfg) in enumerate(zip(methods, configs), start=1):
        if progress:
            print(f"[{k}/{len(methods)}] {method.name}: run {cfg.train.out} ({cfg.train.iterations} iterations)", flush=True)
        weights = Path(cfg.train.out) / "weights.safetensors"
        if not weights.exists():
            weights = train(cfg, resume=True, progress=progress)  # resumes an interrupted run
        scored[method.name] = score_method(method, weights, Path(test_data), scene_dir / "results" / method.name,
                                           progress)
    summary["methods"] = {name: scored[name] for name in METHODS if name in scored}
    picture = comparison_sheet(test_data, {m["title"]: scene_dir / "results" / name / "results.json"
                                           for name, m in summary["methods"].items()})
    summary["picture"] = str(save_png(Path(images) / f"tracks-{scene}.png", picture))
    cfg = configs[0]
    summary["budget"] = {"iterations": cfg.train.iterations, "frames": cfg.train.frames,
                         "batch_size": cfg.train.batch_size, "size": list(cfg.train.size), "seed": cfg.train.seed,
                         "images": cfg.train.iterations * cfg.train.frames * cfg.train.batch_size,
                         "backbone": cfg.model.backbone, "lr": cfg.train.lr, "lr_steps": list(cfg.train.lr_steps)}
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(summary, indent=1))
    return path
