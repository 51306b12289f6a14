"""What limits accuracy: video AP50 on one fixed held-out set against the number of training
sequences, the number of steps, RGB against RGB-D, and the realistic look against the plain one.

Every arm is the CPU default config (`configs/cpu-SCENE.yaml`) trained from ImageNet for the same
number of steps at a constant learning rate, differing only in its data or input. The 1,000-sequence
arms are the shipped recipe's own long runs (benchmarks/shipped_recipe.sh), read at that step from
the weights they keep every 2,000 iterations (their learning rate drops only at 90% of the run);
those kept weights also give accuracy against steps, RGB and RGB-D. The 1,000-sequence training set
and the test set are the recipe's (run it first); the plain-look set is generated here when missing. Runs resume
where they stopped, and each weights file is scored once. Its figures go into
docs/results/study-SCENE.json, in the repository, so that they outlive the machine that made them and
the study runs a few arms at a time, across sessions and machines. Steps count every iteration the
weights have had (their `trained_iterations`), also across a recipe run carried on elsewhere
(STOW_CONTINUE in shipped_recipe.sh):

    python benchmarks/data_study.py --scene tabletop --arms size-60 size-250 plain-250
    python benchmarks/data_study.py --scene tabletop --report docs/study-tabletop.md   # recorded figures only

Depth is also measured where it ships: `--pair RGB-RUN RGBD-RUN` scores two carried-on recipe runs
that differ only in the network's input (shipped_recipe.sh's STOW_CONTINUE, the same file and
iterations for `rgb` and `rgbd`), as the shipped RGB-D files are made.

Tracking and scoring use `stow track`'s tracker and `stow eval`'s metrics.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

FRAMES = {"tabletop": 15, "shelf": 5}
REPOSITORY = Path(__file__).resolve().parents[1]
CONFIGS = REPOSITORY / "configs"
STUDY_ITERATIONS = 4000
RECIPE_ITERATIONS = {"tabletop": 20000, "shelf": 12000}  # benchmarks/shipped_recipe.sh's defaults
STEPS = {"RGB": ("rgb", "steps"), "RGB-D": ("rgbd", "steps-rgbd")}  # label: (recipe modality, record section)


@dataclass(frozen=True)
class Dataset:
    split: str
    sequences: int
    seed: int  # the test seed (100) is never used for training data
    look: str = "realistic"


DATASETS = {
    "train": Dataset("train", 1000, 0),
    "train-plain": Dataset("train", 250, 0, look="plain"),
    "test": Dataset("test", 50, 100),
}
MADE_BY_RECIPE = ("train", "test")  # benchmarks/shipped_recipe.sh writes these; two writers would race


@dataclass(frozen=True)
class Arm:
    name: str
    what: str
    data: str = "train"  # key of DATASETS
    overrides: tuple[str, ...] = ()
    shipped_run: str = ""  # read from this long run of the shipped recipe instead of training


ARMS = [
    Arm("size-60", "60 sequences", overrides=("train.sequences=60",)),
    Arm("size-250", "250 sequences", overrides=("train.sequences=250",)),
    Arm("plain-250", "250 sequences, plain look", data="train-plain"),
    Arm("size-1000", "1,000 sequences", shipped_run="rgb"),
    Arm("rgbd-1000", "1,000 sequences, RGB-D", shipped_run="rgbd"),
]


def dataset_folder(root: Path, scene: str, key: str) -> Path:
    d = DATASETS[key]
    return root / f"{scene}-{d.split}-{d.look}-seed{d.seed}-{d.sequences}"


def ensure_dataset(root: Path, scene: str, key: str, workers: int) -> Path:
    from stow.sim.generate import GenerateConfig, generate

    d, out = DATASETS[key], dataset_folder(root, scene, key)
    if (out / "annotations.json").is_file():
        return out
    if key in MADE_BY_RECIPE:
        raise SystemExit(f"{out} is not complete: run benchmarks/shipped_recipe.sh {scene} rgb first (it makes it)")
    generate(GenerateConfig(scene=scene, split=d.split, sequences=d.sequences, frames=FRAMES[scene], seed=d.seed,
                            look=d.look), out, workers=workers)
    return out


def score(weights: Path, test: Path) -> dict:
    """Video AP figures and image AP of `weights` on the test set (stored beside the weights, so a
    rerun does not track again)."""
    from stow.data import ytvis
    from stow.eval.evaluate import evaluate
    from stow.methods import load_tracker
    from stow.track.run import track_dataset

    stored = weights.with_suffix(".scores.json")
    if stored.is_file() and stored.stat().st_mtime >= weights.stat().st_mtime:
        return json.loads(stored.read_text())
    results = track_dataset(load_tracker(weights), test, weights.with_suffix(".tracked"), progress=False)
    metrics = evaluate(test / "annotations.json", results)
    figures = {"AP50": metrics["video"]["AP50"], "AP": metrics["video"]["AP"], "image AP": metrics["image"]["AP"]}
    ytvis.write_json_atomic(stored, figures)
    return figures


def record_path(scene: str) -> Path:
    return REPOSITORY / "docs" / "results" / f"study-{scene}.json"


def read_record(scene: str) -> dict:
    path = record_path(scene)
    record = json.loads(path.read_text()) if path.is_file() else {}
    sections = ("arms", *(section for _, section in STEPS.values()), "depth")
    return {section: record.get(section, {}) for section in sections}


def write_record(scene: str, section: str, key: str, figures: dict) -> None:
    """Add one arm's, one step's or one depth pair's figures to the study's record in the repository."""
    from stow.data import ytvis

    record = read_record(scene)
    record[section][key] = figures
    for _, steps in STEPS.values():
        record[steps] = dict(sorted(record[steps].items(), key=lambda item: int(item[0])))
    ytvis.write_json_atomic(record_path(scene), record)


def run_end(folder: Path) -> int | None:
    """The iteration a recipe run folder trains to, counting a carried-on part (SCENE-MODALITY-from-K)
    from K; None without its config."""
    import yaml

    config = folder / "config.yaml"
    if not config.is_file():
        return None
    start = int(folder.name.rsplit("-from-", 1)[1]) if "-from-" in folder.name else 0
    return start + yaml.safe_load(config.read_text())["train"]["iterations"]


def kept_weights(args: argparse.Namespace, modality: str) -> dict[int, Path]:
    """The weights a shipped-recipe run keeps, by the iterations they have had, over the run
    (folder SCENE-MODALITY) and the parts that carried it on to its end (SCENE-MODALITY-from-K). A
    part carried on past that end (STOW_ITERATIONS) warmed its learning rate up again at K, so it is
    another schedule, not more steps of this one. A part that ends where the run does is taken to
    continue it."""
    from stow.weights import read_metadata

    shipped = args.runs / "shipped"
    run = shipped / f"{args.scene}-{modality}"
    end = run_end(run) or RECIPE_ITERATIONS[args.scene]  # a machine that lost the run keeps only its parts
    folders = [run, *(part for part in shipped.glob(f"{args.scene}-{modality}-from-*") if run_end(part) == end)]
    kept = {}
    for weights in sorted(w for folder in folders for w in (folder / "weights").glob("*.safetensors")):
        metadata = read_metadata(weights)
        kept[int(metadata.get("trained_iterations", metadata["iteration"]))] = weights
    return kept


def arm_weights(arm: Arm, args: argparse.Namespace) -> Path | None:
    """The arm's weights after STUDY_ITERATIONS steps: trained here, or kept by a shipped-recipe run
    (None while that run has not got so far)."""
    import yaml

    from stow.config import load_config
    from stow.methods import train
    from stow.train.loop import checkpoint_iteration

    if arm.shipped_run:
        weights = kept_weights(args, arm.shipped_run).get(STUDY_ITERATIONS)
        recorded = weights.parents[1] / "config.yaml" if weights else None
        if recorded and min(yaml.safe_load(recorded.read_text())["train"]["lr_steps"]) < STUDY_ITERATIONS:
            raise SystemExit(f"{recorded}: its learning rate drops before {STUDY_ITERATIONS} iterations, unlike the "
                             "other arms'; give the recipe more iterations")
        return weights
    run = args.runs / "study" / args.scene / arm.name
    weights = run / "weights.safetensors"
    if not weights.is_file():
        data = ensure_dataset(args.data_root, args.scene, arm.data, args.workers)
        overrides = [f"train.data={data}", "train.val_data=null", f"train.out={run}",
                     f"train.iterations={STUDY_ITERATIONS}", f"train.lr_steps=[{10 * STUDY_ITERATIONS}]", *arm.overrides]
        train(load_config(CONFIGS / f"cpu-{args.scene}.yaml", overrides), resume=checkpoint_iteration(run) is not None)
    return weights


def depth_pair(rgb_run: Path, rgbd_run: Path) -> tuple[str, str]:
    """The key and description of two run folders that differ in the network's input alone."""
    import yaml

    rgb, rgbd = (yaml.safe_load((run / "config.yaml").read_text()) for run in (rgb_run, rgbd_run))
    if (rgb["model"]["in_channels"], rgbd["model"]["in_channels"]) != (3, 4):
        raise SystemExit(f"--pair takes an RGB run, then an RGB-D one: {rgb_run} and {rgbd_run} are not")
    for config in (rgb, rgbd):
        del config["model"]["in_channels"]
        del config["train"]["out"]
    if rgb != rgbd:
        differ = sorted(f"{part}.{key}" for part in rgb for key in rgb[part] if rgb[part][key] != rgbd[part].get(key))
        raise SystemExit(f"{rgb_run} and {rgbd_run} differ in more than depth: {differ}")
    start, t = Path(rgb["train"].get("init_weights") or "ImageNet").stem, rgb["train"]
    drops = [step for step in t["lr_steps"] if step < t["iterations"]]
    rates, lr = [], t["lr"]
    for begin, end in zip([0, *drops], [*drops, t["iterations"]]):
        if end > begin:
            rates.append(f"{end - begin:,} at {lr:.0e}".replace("e-0", "e-"))
        lr *= t["lr_gamma"]
    return f"{start}+{t['iterations']}", f"{start}, then {', then '.join(rates)}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=["tabletop", "shelf"], default="tabletop")
    parser.add_argument("--arms", nargs="*", default=[], help=f"of {[a.name for a in ARMS]}")
    parser.add_argument("--runs", type=Path, default=Path.home() / "stow-runs")
    parser.add_argument("--data-root", type=Path, default=Path.home() / "stow-data")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--steps", action="store_true", help="also score the weights the RGB and RGB-D recipe runs keep")
    parser.add_argument("--pair", nargs=2, type=Path, metavar=("RGB_RUN", "RGBD_RUN"),
                        help="score two recipe run folders that differ only in depth")
    parser.add_argument("--report", type=Path, help="write the recorded figures as a markdown table and a plot beside it")
    args = parser.parse_args()
    args.runs, args.data_root = args.runs.expanduser(), args.data_root.expanduser()
    args.pair = [run.expanduser() for run in args.pair or ()]
    by_name = {a.name: a for a in ARMS}
    unknown = [a for a in args.arms if a not in by_name]
    if unknown:
        raise SystemExit(f"unknown arms {unknown}; choose from {list(by_name)}")
    if args.arms or args.steps or args.pair:
        test = ensure_dataset(args.data_root, args.scene, "test", args.workers)
    for name in args.arms:
        weights = arm_weights(by_name[name], args)
        if weights is None:
            print(name, f"not yet: its shipped-recipe run has not reached {STUDY_ITERATIONS} iterations", flush=True)
            continue
        figures = score(weights, test)
        write_record(args.scene, "arms", name, figures)
        print(name, figures, flush=True)
    if args.steps:
        for modality, section in STEPS.values():
            for iterations, weights in kept_weights(args, modality).items():
                figures = score(weights, test)
                write_record(args.scene, section, str(iterations), figures)
                print(section, iterations, figures, flush=True)
    if args.pair:
        key, what = depth_pair(*args.pair)
        figures = {"what": what, **{mod: score(run / "weights.safetensors", test)
                                    for mod, run in zip(("rgb", "rgbd"), args.pair)}}
        write_record(args.scene, "depth", key, figures)
        print("depth", key, figures, flush=True)
    if args.report:
        record = read_record(args.scene)
        write_report(args.report, args.scene, {a.name: record["arms"].get(a.name) for a in ARMS},
                     {label: {int(k): v for k, v in record[section].items()} for label, (_, section) in STEPS.items()},
                     record["depth"])


def write_report(path: Path, scene: str, arms: dict[str, dict | None], steps: dict[str, dict[int, dict]],
                 depth: dict[str, dict]) -> None:
    """Markdown tables of the arms, of the long runs' kept weights (`steps`: by label, RGB and RGB-D,
    side by side) and of the depth pairs (those with figures), and a plot of the first two."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def cells(figures):
        return " | ".join(f"{100 * figures[k]:.1f}" if figures else "not run yet" for k in ("AP50", "AP", "image AP"))

    curves = {label: curve for label, curve in steps.items() if curve}
    plotted = any(arms.values()) or bool(curves)  # a scene studied for depth alone has none
    plot = path.with_suffix(".png").name
    lines = [f"# What limits accuracy: {scene}", "",
             f"Written by `python benchmarks/data_study.py --scene {scene} --report {path.name}` (in docs/) from the "
             f"figures in `docs/results/study-{scene}.json`; the arms and the kept weights are scored there by "
             f"`--arms`, `--steps` and `--pair`. Video AP50, AP and image AP in %, on the 50 held-out sequences (seed 100), "
             f"the paper's tracker thresholds." + (f" Plot: [{plot}]({plot})." if plotted else "")]
    if any(arms.values()):
        lines += ["", f"| arm ({STUDY_ITERATIONS} steps) | data | video AP50 | video AP | image AP |", "|---|---|---|---|---|"]
        lines += [f"| {a.name} | {a.what} | {cells(arms[a.name])} |" for a in ARMS]
    if curves:
        lines += ["", "| steps (1,000 sequences) | " + " | ".join(f"{label}: video AP50 | AP | image AP" for label in curves)
                  + " |", "|---|" + "---|---|---|" * len(curves)]
        lines += [f"| {iteration} | " + " | ".join(cells(curve.get(iteration)) for curve in curves.values()) + " |"
                  for iteration in sorted(set().union(*curves.values()))]
    if depth:
        lines += ["", "Depth where it ships: the same weights carried on with the same data and iterations, once "
                  "RGB and once RGB-D (the depth channel's first-layer weights start at zero).", "",
                  "| start, then iterations at each learning rate | RGB: video AP50 | AP | image AP "
                  "| RGB-D: video AP50 | AP | image AP |", "|---|---|---|---|---|---|---|"]
        lines += [f"| {pair['what']} | {cells(pair['rgb'])} | {cells(pair['rgbd'])} |" for pair in depth.values()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    if not plotted:
        return
    figure, (by_size, by_steps) = plt.subplots(1, 2, figsize=(9, 3.4))
    sizes = [(int(n.split("-")[1]), arms[n]) for n in ("size-60", "size-250", "size-1000") if arms[n]]
    by_size.plot([n for n, _ in sizes], [100 * f["AP50"] for _, f in sizes], "o-", label="RGB, realistic look")
    for name, marker, label in (("plain-250", "s", "plain look"), ("rgbd-1000", "^", "RGB-D")):
        if arms[name]:
            by_size.plot([int(name.split("-")[1])], [100 * arms[name]["AP50"]], marker, label=label)
    by_size.set(xscale="log", xlabel="training sequences", ylabel="video AP50 (%)", title=f"{STUDY_ITERATIONS} steps")
    by_size.legend(fontsize=8)
    for (label, curve), marker in zip(curves.items(), ("o-", "^-")):
        by_steps.plot(sorted(curve), [100 * curve[i]["AP50"] for i in sorted(curve)], marker, label=label)
    by_steps.set(xlabel="training steps (thousands)", ylabel="video AP50 (%)", title="1,000 sequences")
    if curves:
        by_steps.legend(fontsize=8)
    by_steps.xaxis.set_major_formatter(lambda steps, _: f"{steps / 1000:g}")
    figure.suptitle(f"{scene}: video AP50 on 50 held-out sequences")
    figure.tight_layout()
    figure.savefig(path.with_suffix(".png"), dpi=120)


if __name__ == "__main__":
    main()
