"""How fast `stow track` runs and how much memory it takes, for this source tree and optionally others.

Three measurements, each in fresh subprocesses (one per tree and round, interleaved: tree A, tree
B, tree A, ...), so a comparison sees the same machine load:

- stages: seconds per 15-frame sequence (a generated tabletop sequence) with the shipped weights,
  split into backbone, pixel decoder, transformer decoder, read-out (masks and tokens), associator
  and the rest (input preparation), beside the reference of ten 2048^3 float32 matmuls timed in
  the same process just before; wall clock, and this process's CPU seconds, which other processes
  on the same cores disturb less (with one thread, a quiet machine's wall clock);
- memory: peak resident memory and seconds of `Tracker.track` over N frames of WxH (the sequence's
  frames resized and repeated), e.g. 200 and 1000 frames of 160x120;
- online: seconds of each `TrackingSession.step` over a long session, reported at chosen steps;
- onnx (this tree only): the network alone over the sequence's clips in PyTorch and, exported by
  `stow export`, in ONNX Runtime (needs the onnx extra).

    python benchmarks/track_speed.py [--rounds 3] [--compare /path/to/old/checkout/src]
        [--memory 200x160x120 1000x160x120] [--online 100] [--onnx 5] [--weights W] [--threads N]

`--compare` trees get the stage and online measurements, and memory only for runs of at most
`--compare-memory-frames` frames (a tree whose memory grows with the sequence could exhaust the machine).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE_SRC = Path(__file__).resolve().parents[1] / "src"
STAGES = ("backbone", "pixel decoder", "transformer decoder", "read-out", "associator", "rest")


def matmul_reference() -> tuple[float, float]:
    """Wall and CPU seconds of ten 2048^3 float32 matmuls (172 GFLOP), after one warm-up."""
    import torch

    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    a @ b
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(10):
        a @ b
    return time.perf_counter() - wall, time.process_time() - cpu


def sequence(data: Path) -> list:
    from stow.data import ytvis
    from stow.data.images import read_rgb

    video = ytvis.load(data / "annotations.json")["videos"][0]
    return [read_rgb(data / name) for name in video["file_names"]]


def timed_stages(tracker) -> dict[str, float]:
    """Hooks that add each stage's wall seconds into a dict, for a tracker of any stow version."""
    import stow.track.tracker as tracker_module
    from stow.track.associator import Associator

    seconds = dict.fromkeys(STAGES, 0.0)
    model = tracker.model
    for name, module in (("backbone", model.backbone), ("pixel decoder", model.pixel_decoder),
                         ("transformer decoder", model.decoder)):
        starts = []
        module.register_forward_pre_hook(lambda *_, s=starts: s.append(time.perf_counter()))
        module.register_forward_hook(lambda *_, s=starts, n=name: seconds.__setitem__(
            n, seconds[n] + time.perf_counter() - s.pop()))

    def timing(name, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                seconds[name] += time.perf_counter() - start
        return timed

    tracker_module.frame_tokens = timing("read-out", tracker_module.frame_tokens)
    Associator.step = timing("associator", Associator.step)
    return seconds


def load_tracker(weights: Path):
    """The weights' tracker, in the tree under test: stow.methods has it since the method registry."""
    try:
        from stow.methods import load_tracker as load
    except ImportError:
        from stow.track.run import load_tracker as load
    return load(weights)


def tracker_window(tracker) -> int:
    settings = getattr(tracker, "settings", tracker)  # trees from before TrackerConfig kept the window on the tracker
    return settings.window


def worker_stages(args) -> dict:
    images = sequence(Path(args.data))
    tracker = load_tracker(args.weights)
    seconds = timed_stages(tracker)
    tracker.track(images)  # warm-up
    reference, reference_cpu = matmul_reference()
    for name in seconds:
        seconds[name] = 0.0
    wall, cpu = time.perf_counter(), time.process_time()
    tracker.track(images)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    seconds["rest"] = wall - sum(seconds.values())
    return {"stages": seconds, "total": wall, "cpu": cpu, "matmul": reference, "matmul_cpu": reference_cpu,
            "frames": len(images)}


def worker_memory(args) -> dict:
    import resource

    import cv2

    count, width, height = (int(v) for v in args.run.split("x"))
    frames = [cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA) for image in sequence(Path(args.data))]
    images = [frames[t % len(frames)] for t in range(count)]
    tracker = load_tracker(args.weights)
    start = time.perf_counter()
    tracks = tracker.track(images)
    return {"seconds": time.perf_counter() - start, "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "tracks": len(tracks)}


def worker_online(args) -> dict:
    from stow.track.tracker import TrackingSession

    frames = sequence(Path(args.data))
    tracker = load_tracker(args.weights)
    if hasattr(tracker, "settings"):
        session = TrackingSession(tracker.model, tracker.input_size, tracker.settings)
    else:  # trees from before TrackerConfig, and before the window
        options = {"window": tracker.window} if hasattr(tracker, "window") else {}
        session = TrackingSession(tracker.model, tracker.input_size, **options)
    seconds = []
    for t in range(args.steps):
        start = time.perf_counter()
        session.step(frames[t % len(frames)])
        seconds.append(time.perf_counter() - start)
    return {"seconds": seconds}


def worker_onnx(args) -> dict:
    """The network alone over the sequence's clips, PyTorch against ONNX Runtime on the exported file, alternated."""
    import onnxruntime
    import torch

    try:
        from stow.onnx_export import OUTPUTS, export_onnx
    except ImportError:  # trees from before the method registry
        from stow.model.onnx_export import OUTPUTS, export_onnx
    from stow.track.tracker import clips, encode, prepare

    images = sequence(Path(args.data))
    tracker = load_tracker(args.weights)
    path = export_onnx(args.weights, Path(args.data) / "model.onnx")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    runtime = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    frames = prepare(images, tracker.input_size)
    layout = clips(len(images), tracker_window(tracker))

    def pytorch():
        with torch.no_grad():
            for start, stop, _ in layout:
                tracker.model.decode(encode(tracker.model, frames[start:stop]))

    def ort():
        for start, stop, _ in layout:
            runtime.run(list(OUTPUTS), {"frames": frames[start:stop].numpy()})

    seconds = {"pytorch": [], "onnxruntime": []}
    for _ in range(args.steps + 1):  # the first of each is a warm-up
        for name, run in (("pytorch", pytorch), ("onnxruntime", ort)):
            start = time.process_time()
            run()
            seconds[name].append(time.process_time() - start)
    return {name: median(values[1:]) for name, values in seconds.items()}


def run_worker(src: Path, args, kind: str, *extra: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(src)}
    command = [sys.executable, __file__, "--worker", kind, "--data", str(args.data), "--weights", str(args.weights),
               "--threads", str(args.threads), *extra]
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"the {kind} run of {src} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def median(values: list[float]) -> float:
    return statistics.median(values)


def report_stages(trees: dict[str, list[dict]]) -> None:
    print("\n## Seconds per sequence by stage (median over rounds; wall clock)\n")
    names = list(trees)
    print("| stage | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for stage in STAGES:
        print(f"| {stage} | " + " | ".join(f"{median([r['stages'][stage] for r in runs]):.3f}"
                                          for runs in trees.values()) + " |")
    for label, key in (("total", "total"), ("ten 2048^3 matmuls", "matmul"), ("total, CPU seconds", "cpu"),
                       ("matmuls, CPU seconds", "matmul_cpu")):
        print(f"| **{label}** | " + " | ".join(f"{median([r[key] for r in runs]):.3f}" for runs in trees.values()) + " |")
    for label, total, reference in (("total / matmuls", "total", "matmul"), ("the same in CPU seconds", "cpu", "matmul_cpu")):
        print(f"| **{label}** | " + " | ".join(f"{median([r[total] / r[reference] for r in runs]):.2f}"
                                             for runs in trees.values()) + " |")
    for name, runs in trees.items():
        totals = ", ".join(f"{r['total']:.3f}" for r in runs)
        matmuls = ", ".join(f"{r['matmul']:.3f}" for r in runs)
        ratios = ", ".join(f"{r['total'] / r['matmul']:.2f}" for r in runs)
        print(f"\n{name}: totals {totals}; matmuls {matmuls}; ratios {ratios}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", choices=["stages", "memory", "online", "onnx"], help=argparse.SUPPRESS)
    parser.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--run", help=argparse.SUPPRESS)
    parser.add_argument("--steps", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--weights", type=Path, default=HERE_SRC / "stow/pretrained/tabletop-cpu.safetensors")
    parser.add_argument("--rounds", type=int, default=3, help="stage measurements per tree, interleaved (0 = skip)")
    parser.add_argument("--compare", type=Path, action="append", default=[], metavar="SRC",
                        help="another checkout's src folder to measure alike (repeatable)")
    parser.add_argument("--memory", nargs="*", default=["200x160x120", "1000x160x120"], metavar="NxWxH")
    parser.add_argument("--compare-memory-frames", type=int, default=200)
    parser.add_argument("--online", type=int, default=100, help="steps of the online session (0 = skip)")
    parser.add_argument("--online-report", type=int, nargs="+", default=[1, 5, 10, 15, 20, 50, 100])
    parser.add_argument("--onnx", type=int, default=0, metavar="N",
                        help="also time the network in PyTorch and in ONNX Runtime (stow export), N alternations")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch's default)")
    args = parser.parse_args()
    if args.worker:
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        torch.manual_seed(0)
        workers = {"stages": worker_stages, "memory": worker_memory, "online": worker_online, "onnx": worker_onnx}
        result = workers[args.worker](args)
        print(json.dumps(result))
        return

    import torch

    from stow.sim.generate import GenerateConfig, generate

    trees = {"this tree": HERE_SRC, **{str(src): src for src in args.compare}}
    threads = args.threads or torch.get_num_threads()
    print(f"# torch {torch.__version__}, {threads} threads, {os.cpu_count()} cores; weights {args.weights}")
    with tempfile.TemporaryDirectory() as tmp:
        args.data = Path(tmp) / "tabletop"
        generate(GenerateConfig(scene="tabletop", split="test", sequences=1, frames=15, seed=1), args.data,
                 progress=False)
        if args.rounds:
            stages = {name: [] for name in trees}
            for _ in range(args.rounds):
                for name, src in trees.items():
                    stages[name].append(run_worker(src, args, "stages"))
            report_stages(stages)

        if args.memory:
            print("\n## Tracker.track over long sequences\n")
            print("| tree | frames | size | peak memory (MB) | seconds | tracks |")
            print("|---|---|---|---|---|---|")
            for run in args.memory:
                count, width, height = run.split("x")
                for name, src in trees.items():
                    if src != HERE_SRC and int(count) > args.compare_memory_frames:
                        continue
                    r = run_worker(src, args, "memory", "--run", run)
                    print(f"| {name} | {count} | {width}x{height} | {r['peak_mb']:.0f} | {r['seconds']:.1f} | {r['tracks']} |",
                          flush=True)

        if args.onnx:
            r = run_worker(HERE_SRC, args, "onnx", "--steps", str(args.onnx))
            print("\n## The network alone over the sequence's clips, CPU seconds (median of alternated runs)\n")
            print(f"| PyTorch | ONNX Runtime |\n|---|---|\n| {r['pytorch']:.3f} | {r['onnxruntime']:.3f} |")

        if args.online:
            print("\n## Online session: seconds of step t (median of steps t-2..t+2 where there are such)\n")
            reported = [t for t in args.online_report if t <= args.online]
            print("| tree | " + " | ".join(f"t={t}" for t in reported) + " |")
            print("|---|" + "---|" * len(reported))
            for name, src in trees.items():
                seconds = run_worker(src, args, "online", "--steps", str(args.online))["seconds"]
                cells = [median(seconds[max(0, t - 3):min(len(seconds), t + 2)]) for t in reported]
                print(f"| {name} | " + " | ".join(f"{c:.3f}" for c in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
