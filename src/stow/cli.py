"""The `stow` command. Subcommands only parse arguments and call the library."""

from __future__ import annotations

import argparse
import sys
import traceback
from pathlib import Path

SIZE_HELP = "frame size WIDTHxHEIGHT, e.g. 320x240"
RENAMED_TRACK_OPTIONS = {"--score-threshold": "--delta-score", "--match-threshold": "--delta-match"}


def _renamed_dest(old: str) -> str:
    """Where argparse keeps a renamed option's value: apart from every live option's."""
    return "renamed_" + old[2:].replace("-", "_")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 320x240, not {text!r}") from None
    return w, h


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"shard must look like 0/4, not {text!r}") from None
    return i, n


def _add_generate(sub) -> None:
    p = sub.add_parser("generate", help="make a synthetic dataset (MuJoCo physics and rendering)")
    p.add_argument("--scene", choices=["tabletop", "shelf"], required=True)
    p.add_argument("--split", choices=["train", "test"], default="train", help="object pool to draw from")
    p.add_argument("--sequences", type=int, default=10)
    p.add_argument("--frames", type=int, help="frames per sequence (default: 15 tabletop, 5 shelf)")
    p.add_argument("--size", type=_size, default=(320, 240), help=SIZE_HELP)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    p.add_argument("--shard", type=_shard, default=(0, 1), help="make only slice i of N (i/N), e.g. on a cluster")
    p.add_argument("--assets", default="procedural",
                   help="comma-separated object sources: procedural (default), scanned, hope (non-commercial licence)")
    p.add_argument("--no-removals", action="store_true", help="never pick objects out between frames")
    p.add_argument("--no-occluder", action="store_true", help="never show the arm/hand occluder")
    p.add_argument("--no-depth-noise", action="store_true", help="write exact rendered depth")
    p.add_argument("--look", choices=["realistic", "plain"], default="realistic",
                   help="realistic (default): photo and muted materials, room lights, camera effects and stereo "
                        "depth like a RealSense; plain: the flat look of datasets made before looks existed")
    p.add_argument("--light-change", type=float, default=0.0, metavar="P",
                   help="probability that the room's light changes before each frame after the first (realistic "
                        "look): each fitting up to 2x brighter or dimmer and 800 K warmer or cooler; default 0")
    for name, help_text in [("move", "each object moved"), ("flip", "each object flipped"),
                            ("insert", "shelf: a new object stowed"), ("remove", "an object picked out"),
                            ("occlude", "the occluder in view")]:
        p.add_argument(f"--p-{name}", type=float, help=f"per-frame probability: {help_text}")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _generate_config(args):
    from stow.sim.generate import GenerateConfig
    from stow.sim.protocols import EventRates

    defaults = EventRates()
    rates = EventRates(**{
        name: getattr(args, f"p_{name}") if getattr(args, f"p_{name}") is not None else getattr(defaults, name)
        for name in ("move", "flip", "insert", "remove", "occlude")
    })
    if args.no_removals:
        rates.remove = 0.0
    if args.no_occluder:
        rates.occlude = 0.0
    frames = args.frames if args.frames is not None else (15 if args.scene == "tabletop" else 5)
    return GenerateConfig(
        scene=args.scene, split=args.split, sequences=args.sequences, frames=frames,
        width=args.size[0], height=args.size[1], seed=args.seed,
        sources=tuple(s.strip() for s in args.assets.split(",") if s.strip()),
        rates=rates, depth_noise=not args.no_depth_noise, look=args.look, light_change=args.light_change,
    )


def cmd_generate(args) -> int:
    from stow.sim.generate import dataset_complete, generate

    cfg = _generate_config(args)
    complete = dataset_complete(cfg, args.out, args.shard)
    path = generate(cfg, args.out, workers=args.workers, shard=args.shard, progress=not args.quiet)
    whole = "this dataset" if args.shard == (0, 1) else f"shard {args.shard[0]}/{args.shard[1]} of this dataset"
    print(f"{path.parent} already holds {whole} whole: nothing written" if complete else f"wrote {path}")
    return 0


def cmd_check(args) -> int:
    from stow.data.check import check_dataset

    summary = check_dataset(args.dir, args.annotations, read_images=not args.no_images, progress=not args.quiet)
    print(f"{args.dir}: valid")
    for line in summary.lines():
        print("  " + line)
    return 0


def cmd_show(args) -> int:
    from stow.data import ytvis
    from stow.viz import contact_sheet, save_png

    annotations = args.annotations or args.dir / "annotations.json"
    sheet = contact_sheet(args.dir, ytvis.load(annotations), args.video, columns=args.columns, with_rgb=not args.masks_only)
    print(f"wrote {save_png(args.out, sheet)}")
    return 0


def cmd_import(args) -> int:
    from stow.data.check import check_dataset
    from stow.data.import_labelme import import_labelme

    path = import_labelme(args.dir, args.out)
    summary = check_dataset(args.out, progress=False)
    print(f"wrote {path} ({args.format} files of {args.dir}): valid")
    for line in summary.lines():
        print("  " + line)
    return 0


def cmd_merge(args) -> int:
    from stow.sim.generate import merge

    print(f"wrote {merge(args.out, args.parts)}")
    return 0


def cmd_demo(args) -> int:
    """Make a small dataset of each scene (unseen test objects), check it and draw it; then track
    the first tabletop sequence with the shipped weights, draw the tracks and write report.html."""
    from stow.data import ytvis
    from stow.data.check import check_dataset
    from stow.pretrained import weights_for_data
    from stow.sim.generate import GenerateConfig, generate
    from stow.eval.evaluate import evaluate
    from stow.methods import load_tracker
    from stow.track.run import TrackedSequence, read_video, results_entries
    from stow.track_report import write_report
    from stow.viz import contact_sheet, save_png, tracks_sheet

    annotations = {}
    for scene, frames in (("tabletop", 15), ("shelf", 5)):
        out = args.out / scene
        cfg = GenerateConfig(scene=scene, split="test", sequences=2, frames=frames, seed=args.seed)
        generate(cfg, out)
        summary = check_dataset(out, progress=False)
        annotations[scene] = ytvis.load(out / "annotations.json")
        sheet = save_png(args.out / f"{scene}.png", contact_sheet(out, annotations[scene], 0))
        print(f"{scene}: {out} ({summary.videos} videos, {summary.frames} frames, "
              f"{summary.objects} objects, {100 * summary.hidden_rate:.0f}% hidden) -> {sheet}")
    weights = weights_for_data("tabletop", has_depth=True)  # generated data always has depth
    tracker = load_tracker(weights)
    images, depths = read_video(args.out / "tabletop", annotations["tabletop"]["videos"][0], tracker.model.cfg.in_channels)
    tracks = tracker.track(images, depths)
    sheet = save_png(args.out / "tabletop-tracked.png", tracks_sheet(images, tracks))
    print(f"tracked the tabletop sequence with the shipped weights {weights.name}: {len(tracks)} tracks -> {sheet}")
    video = annotations["tabletop"]["videos"][0]
    gt = ytvis.videos_subset(annotations["tabletop"], [video])
    report = write_report(args.out / "report.html", [TrackedSequence("tabletop video 1", images, tracks)],
                          [("weights", str(weights)), ("data", str(args.out / "tabletop"))], len(images),
                          evaluate(gt, results_entries(tracks, video["id"])), "its generated ground truth")
    print(f"report of the tracking, with its scores: {report}")
    return 0


def cmd_train(args) -> int:
    from stow.config import load_config
    from stow.methods import train

    cfg = load_config(args.config, args.overrides)
    if args.data:  # paths are taken as given, not parsed as YAML
        if any("," in folder for folder in args.data):
            raise ValueError(f"a --data folder's path holds a comma, which separates folders in train.data: {args.data}")
        cfg.train.data = ",".join(args.data)
    if args.out:
        cfg.train.out = args.out
    weights = train(cfg, resume=args.resume, progress=not args.quiet)
    print(f"wrote {weights}")
    return 0


def _shipped_weights_for_track(args) -> Path:
    """The shipped weights of --scene: RGB-D for --depth images, or for a --data folder with depth
    when RGB-D weights are shipped for the scene; RGB otherwise."""
    from stow.pretrained import shipped_weights, weights_for_data

    if args.data is None:
        return shipped_weights(args.scene, depth=args.depth is not None)
    from stow.data import ytvis

    return weights_for_data(args.scene, ytvis.has_depth(ytvis.load(args.data / "annotations.json")["videos"]))


def cmd_track(args) -> int:
    import shlex

    from stow.methods import load_tracker
    from stow.track.run import track_dataset, track_frames
    from stow.track_report import RunReport

    for old, new in RENAMED_TRACK_OPTIONS.items():
        if getattr(args, _renamed_dest(old)) is not None:
            raise ValueError(f"{old} is now {new} (stow eval keeps its own --score-threshold)")
    if (args.input is None) == (args.data is None):
        raise ValueError("give either --input (frames of one sequence) or --data (a dataset folder)")
    import torch

    if args.device == "auto":
        args.device = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        torch.device(args.device)
    except RuntimeError:
        raise ValueError(f"--device {args.device} is not a device; use cpu, cuda, cuda:1, ... or auto") from None
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {args.device}: no CUDA GPU is available to this torch; use --device cpu")
    if args.data is not None and args.depth is not None:
        raise ValueError("--depth goes with --input; with --data the dataset's own depth images are used")
    shipped = args.weights is None
    if shipped:
        args.weights = _shipped_weights_for_track(args)
    given = {"window": args.window, "delta_score": args.delta_score, "delta_match": args.delta_match,
             "similarity": args.similarity, "overlap_weight": args.overlap_weight, "colour_weight": args.colour_weight,
             "mask_threshold": args.mask_threshold}
    tracker = load_tracker(args.weights, args.device, method=args.method, **{k: v for k, v in given.items() if v is not None})
    if shipped:
        from stow.pretrained import describe

        print(f"tracking with the shipped {describe(args.scene, tracker.model.cfg.in_channels == 4)} weights "
              f"{args.weights.name}")
    report = RunReport(args.report_frames, args.gt,
                       [("command", shlex.join(["stow", *args.argv])), ("weights", str(args.weights))])
    if args.data is not None:
        results = track_dataset(tracker, args.data, args.out, progress=not args.quiet, labelme=args.labelme,
                                report=report, report_videos=args.report_videos)
        print(f"wrote {results}{', labelme/' if args.labelme else ''} and {args.out / 'report.html'}")
    else:
        tracks = track_frames(tracker, args.input, args.out, args.depth, labelme=args.labelme, gt=args.gt,
                              report=report)
        print(f"wrote {args.out / 'results.json'}, masks/, overlays/{', labelme/' if args.labelme else ''} and "
              f"{args.out / 'report.html'}: {len(tracks)} tracks")
    return 0


def cmd_eval(args) -> int:
    import json

    from stow.eval.evaluate import evaluate, format_table

    options = {} if args.score_threshold is None else {"score_threshold": args.score_threshold}
    metrics = evaluate(args.gt, args.results, **options)  # the evaluator owns the default threshold
    print(json.dumps(metrics, indent=2) if args.json else format_table(metrics))
    return 0


def cmd_export(args) -> int:
    from stow.onnx_export import export_onnx

    print(f"wrote {export_onnx(args.weights, args.out)}")
    return 0


def cmd_benchmark(args) -> int:
    import shlex

    from stow.benchmark.report import write_report
    from stow.benchmark.run import run_benchmark
    from stow.methods import parse_methods

    scene = args.scene
    summary = run_benchmark(
        scene, parse_methods(args.methods), args.config or Path(f"configs/cpu-{scene}.yaml"),
        args.train_data or Path(f"data/{scene}-train"), args.test_data or Path(f"data/{scene}-test"), args.runs,
        args.results, args.images, args.overrides, args.iterations, command=shlex.join(["stow", *(a for a in args.argv if a != "--quiet")]),
        progress=not args.quiet)
    print(f"wrote {summary} and {write_report(args.results, args.report, args.images)}")
    return 0


def _add_pick(sub) -> None:
    p = sub.add_parser("pick", help="simulated pick-by-order trials (the paper's robot experiment) for tracking methods")
    p.add_argument("--scene", choices=["tabletop", "shelf"], required=True)
    p.add_argument("--method", default="oracle",
                   help="comma-separated methods, all picking in the same trials: oracle (ground-truth masks), stow, "
                        "stow-no-mfa (= stow-single-frame), stow-latest-member, minvis, mask2former-video, vita, sift")
    p.add_argument("--trials", type=int, default=20, help="trials per level")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--level", help="few, packed, rearranged, comma-separated, or all (default)")
    p.add_argument("--weights", action="append", default=[],
                   help="METHOD=FILE (repeatable), or FILE for a single learned method; default: the shipped weights "
                        "of the scene, which exist for stow's own training run only")
    p.add_argument("--size", type=_size, default=(320, 240), help=SIZE_HELP)
    p.add_argument("--out", type=Path, help="write OUT/SCENE.json (figures, every attempt) and OUT/SCENE.png (one trial)")
    p.add_argument("--report", type=Path, help="also put the results of every OUT/*.json into this page's picking "
                                               "section, e.g. docs/results.md")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_pick)


def cmd_pick(args) -> int:
    import shlex

    from stow.robot.levels import parse_levels
    from stow.robot.perception import resolve_methods
    from stow.robot.report import write_pick_report
    from stow.robot.run import check_arguments, run_picks, summary_lines, write_summary

    if args.report is not None and args.out is None:
        raise ValueError("--report is written from the results in --out; give --out too")
    check_arguments(args.trials, args.size, args.out)
    levels = parse_levels(args.level)
    methods = resolve_methods(args.method, args.scene, args.weights)
    summary, picture = run_picks(args.scene, methods, levels, args.trials, args.seed, args.size, progress=not args.quiet)
    print("\n".join(summary_lines(summary)))
    if args.out is not None:
        command = shlex.join(["stow", *(a for a in args.argv if a != "--quiet")])
        print("wrote " + " and ".join(str(p) for p in write_summary(args.out, summary, picture, command)))
    if args.report is not None:
        print(f"wrote {write_pick_report(args.out, args.report)}")
    return 0

def build_parser() -> argparse.ArgumentParser:
    from stow.config import SIMILARITIES  # light: no torch

    parser = argparse.ArgumentParser(prog="stow", description="Segment and track unseen objects across discrete frames.")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error, e.g. for a bug report")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="generate, check and draw a small dataset of each scene, and track one with the shipped weights")
    demo.add_argument("--out", type=Path, default=Path("stow-demo"))
    demo.add_argument("--seed", type=int, default=0)
    demo.set_defaults(func=cmd_demo)

    _add_generate(sub)
    sub.choices["generate"].set_defaults(func=cmd_generate)

    train = sub.add_parser("train", help="train the STOW network (single process, or under torchrun for DDP)")
    train.add_argument("--config", type=Path, help="YAML config (see configs/); defaults otherwise")
    train.add_argument("--data", action="append", help="training dataset folder; repeat it to train on the videos of "
                       "several (sets train.data, comma-separated)")
    train.add_argument("--out", help="run folder (sets train.out)")
    train.add_argument("--resume", action="store_true", help="continue the run's last checkpoint")
    train.add_argument("--quiet", action="store_true")
    train.add_argument("overrides", nargs="*", help="section.key=value, e.g. train.lr=3e-4 model.multi_frame=false")
    train.set_defaults(func=cmd_train)

    track = sub.add_parser("track", help="segment and track the objects of a sequence (or of a whole dataset)")
    track.add_argument("--weights", type=Path, help="weights file (default: the shipped weights of --scene)")
    track.add_argument("--scene", choices=["tabletop", "shelf"], default="tabletop",
                       help="whose shipped weights to use without --weights: RGB-D ones for --depth, or for --data "
                            "with depth where shipped, RGB ones otherwise (docs/weights.md)")
    track.add_argument("--input", help="a folder of frames (sorted by name) or a glob, in capture order")
    track.add_argument("--depth", help="matching depth PNGs (16-bit millimetres), for RGB-D weights")
    track.add_argument("--data", type=Path, help="track every video of this dataset folder instead")
    track.add_argument("--out", type=Path, required=True)
    track.add_argument("--method",  # listed here, not read from stow.methods: building the parser imports no torch
                       help="how to track, one of the registry's methods (stow.methods): stow or stow-latest-member "
                            "with STOW weights; stow-single-frame with its own run's (model.multi_frame=false); "
                            "minvis with the per-frame run's (model.multi_frame=false too); sift with any STOW "
                            "weights (the per-frame run's in the benchmark); mask2former-video or vita with their "
                            "own (default: the method of the weights' network)")
    track.add_argument("--delta-score", type=float, help="keep object tokens whose existence score exceeds it "
                                                         "(default: the weights' tracker settings, 0.6 if none)")
    track.add_argument("--delta-match", type=float, help="false-alarm similarity: tokens matching no trajectory "
                                                         "better start one; compared with the summed similarity, so "
                                                         "change it with --colour-weight and --overlap-weight "
                                                         "(default: the weights' tracker settings, 0.2 if none)")
    track.add_argument("--mask-threshold", type=float, help="a pixel is in an object's mask where its mask probability "
                                                            "exceeds it (default: the weights' tracker settings, 0.5 "
                                                            "if none)")
    track.add_argument("--similarity", choices=SIMILARITIES,
                       help="trajectory similarity: max over members (paper), latest member (public code) or the "
                            "members' mean; default: the weights' tracker settings, max if none")
    track.add_argument("--overlap-weight", type=float,
                       help="W x the IoU of a token's footprint with its trajectory's latest is added to their "
                            "similarity, so objects that stay put keep their ids; 0 for a camera that moves between "
                            "frames, with a --delta-match lower by the weight it had (default: the weights' tracker "
                            "settings, 0 if none)")
    track.add_argument("--colour-weight", type=float,
                       help="W x the similarity of a token's colour histogram with its trajectory's is added to "
                            "their similarity; set --delta-match with it (the shipped files' exceed 1, tuned for "
                            "their colour weight) (default: the weights' tracker settings, 0 if none)")
    track.add_argument("--device", default="auto", help="cpu, cuda, cuda:1, ... (auto: cuda when present)")
    track.add_argument("--window", type=int, help="frames multi-frame attention spans: the sequence is decoded in "
                                                  "clips of this many (default: the weights' tracker settings)")
    track.add_argument("--labelme", action="store_true",
                       help="also write labelme/: each frame and its tracks as labelme polygons (identity = track id "
                            "as the group id), to correct in labelme and read back with stow data import labelme")
    track.add_argument("--gt", type=Path, help="ground-truth annotations (of the --input sequence, or of the --data "
                                               "dataset): report.html then shows the run's AP and HOTA")
    track.add_argument("--report-videos", type=int, default=3,
                       help="with --data: how many videos report.html pictures (default 3; scores cover all)")
    track.add_argument("--report-frames", type=int, default=30,
                       help="how many frames of each sequence report.html pictures (default 30: each frame pictured "
                            "adds to the page, and a long sequence in full would be too big to open; scores cover all)")
    track.add_argument("--quiet", action="store_true")
    for old in RENAMED_TRACK_OPTIONS:  # hidden: named to say what replaced them, in cmd_track's one error line
        track.add_argument(old, dest=_renamed_dest(old), help=argparse.SUPPRESS)
    track.set_defaults(func=cmd_track)

    ev = sub.add_parser("eval", help="score a results file: video AP (YouTube-VIS), image AP, HOTA/IDF1")
    ev.add_argument("--gt", type=Path, required=True, help="YouTube-VIS ground-truth annotations file")
    ev.add_argument("--results", type=Path, required=True, help="YouTube-VIS results file (e.g. from stow track)")
    ev.add_argument("--score-threshold", type=float,
                    help="tracking metrics keep only predictions scoring at least this (default 0.5; AP ranks them all)")
    ev.add_argument("--json", action="store_true", help="print the figures as JSON (fractions) instead of a table")
    ev.set_defaults(func=cmd_eval)

    export = sub.add_parser("export", help="write a weights file's network as ONNX, for ONNX Runtime (docs/benchmarks.md)")
    export.add_argument("--weights", type=Path, required=True, help="a STOW weights file")
    export.add_argument("--out", type=Path, required=True, help="the .onnx file to write")
    export.set_defaults(func=cmd_export)

    bench = sub.add_parser("benchmark", help="train every method of the paper's comparison on one scene, track its "
                                             "test split and write docs/results.md")
    bench.add_argument("--scene", choices=["tabletop", "shelf"], required=True)
    bench.add_argument("--methods", help="comma-separated subset, in this order, of: stow, stow-single-frame, "
                                         "stow-latest-member, minvis, mask2former-video, vita, sift (default all)")
    bench.add_argument("--config", type=Path, help="the scene's config every method starts from "
                                                   "(default configs/cpu-SCENE.yaml)")
    bench.add_argument("--train-data", type=Path, help="default data/SCENE-train")
    bench.add_argument("--test-data", type=Path, help="default data/SCENE-test")
    bench.add_argument("--iterations", type=int, help="training budget of every method (lr steps scale with it)")
    bench.add_argument("--runs", type=Path, default=Path("runs/benchmark"), help="training runs and results, reused")
    bench.add_argument("--results", type=Path, default=Path("docs/results"), help="folder of per-scene summaries")
    bench.add_argument("--report", type=Path, default=Path("docs/results.md"))
    bench.add_argument("--images", type=Path, default=Path("docs/images"), help="where the PR-curve plots and track pictures go")
    bench.add_argument("--quiet", action="store_true")
    bench.add_argument("overrides", nargs="*", help="config overrides for every method, e.g. train.frames=3")
    bench.set_defaults(func=cmd_benchmark)

    _add_pick(sub)

    data = sub.add_parser("data", help="check, draw, merge or import datasets").add_subparsers(dest="data_command", required=True)
    check = data.add_parser("check", help="validate a YouTube-VIS dataset folder and summarise it")
    check.add_argument("dir", type=Path)
    check.add_argument("--annotations", type=Path, help="annotations file (default: DIR/annotations.json)")
    check.add_argument("--no-images", action="store_true", help="skip reading every frame")
    check.add_argument("--quiet", action="store_true")
    check.set_defaults(func=cmd_check)
    show = data.add_parser("show", help="draw a contact sheet of one video with numbered masks")
    show.add_argument("dir", type=Path)
    show.add_argument("--video", type=int, default=0, help="index of the video in the file (0 = first)")
    show.add_argument("--out", type=Path, required=True)
    show.add_argument("--annotations", type=Path)
    show.add_argument("--columns", type=int, default=5)
    show.add_argument("--masks-only", action="store_true", help="only the annotated frames, not the plain ones")
    show.set_defaults(func=cmd_show)
    merge = data.add_parser("merge", help="join the shard folders of one dataset")
    merge.add_argument("parts", type=Path, nargs="+")
    merge.add_argument("--out", type=Path, required=True)
    merge.set_defaults(func=cmd_merge)
    imports = data.add_parser("import", help="make a dataset of frames labelled in another tool (labelme)")
    imports.add_argument("format", choices=["labelme"], help="the labelling tool whose files DIR holds")
    imports.add_argument("dir", type=Path, help="one labelme JSON per frame (a sequence, in name order), or one "
                                                "sub-folder of them per sequence; identity = (label, group_id)")
    imports.add_argument("--out", type=Path, required=True, help="the dataset folder to write (frames are copied)")
    imports.set_defaults(func=cmd_import)
    return parser


def describe_error(error: BaseException) -> str | None:
    """One sentence for an expected failure (bad input, a file that cannot be read or written), naming
    the file and what to do; None for anything else, which is a bug in stow and keeps its traceback."""
    import cv2
    from safetensors import SafetensorError

    if isinstance(error, OSError) and error.filename is not None:
        fix = {PermissionError: "check its permissions", IsADirectoryError: "give a file, not a folder",
               NotADirectoryError: "a part of the path is a file; give a folder",
               FileNotFoundError: "check the path", FileExistsError: "remove it or choose another path"}
        return (f"{error.filename}: {error.strerror or error}; "
                f"{fix.get(type(error), 'check the path and the disk (space, permissions)')}")
    if isinstance(error, (OSError, ValueError, RuntimeError)):  # JSON and Unicode decoding errors are ValueErrors
        return str(error)
    if isinstance(error, SafetensorError):
        return f"a weights file is not a valid safetensors file ({error}); give weights written by stow train"
    if isinstance(error, cv2.error):
        return f"OpenCV cannot process an image ({error.err or error}); check the image files and their sizes"
    return None


def main(argv: list[str] | None = None) -> int:
    """Run one command. Every expected failure ends in one `stow: error:` line and exit status 1;
    `stow --debug COMMAND` shows its traceback too."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv  # recorded by commands that write down how their figures were made
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("stow: interrupted; finished work is kept, rerun the same command to continue", file=sys.stderr)
        return 130
    except Exception as e:
        message = describe_error(e)
        if message is None:
            raise  # a bug in stow: its traceback is the report
        if args.debug:
            traceback.print_exc()
        print(f"stow: error: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
