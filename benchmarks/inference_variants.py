"""Faster inference variants that `stow track` does not use, measured against it: each would have
to give the default tracker's ids and masks (the same ids in the same frames, IoU >= 0.99 per mask;
issue 11) to be worth its speed.

- bf16-encoder: the backbone and pixel decoder under CPU bfloat16 autocast (AMX where the CPU has it);
- bf16-output-conv: only the pixel decoder's stride-4 3x3 convolution, its costliest layer, in bfloat16;
- bf16-network: the whole network (encoder and decoder) under bfloat16 autocast, the precision
  stow's CPU configs train in where the CPU computes it natively (train.cpu_bfloat16);
- compiled-encoder: the encoder through torch.compile (inductor, frozen weights), still float32.

Each video of the test set is tracked by the default tracker and by each variant, alternated, in
one process; seconds are wall clock per sequence (median over videos; the first, warm-up call of
each is left out, and the compiled variant's compile time is reported apart).

A variant that changes masks or ids is still worth it if it is shown to raise accuracy: `--score`
tracks every video of DATA with the default tracker and with each bfloat16 variant and scores each
as `stow eval` does (results files in --out).

    python benchmarks/inference_variants.py --data DATA [--videos 5] [--threads 2] [--weights W]
    python benchmarks/inference_variants.py --data DATA --score [--out /tmp/stow-variants] [--weights W]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from stow.data import ytvis
from stow.data.images import read_rgb
from stow.eval.evaluate import evaluate
from stow.methods import load_tracker
from stow.model.stow import FrameFeatures
from stow.pretrained import shipped_weights
from stow.track.run import track_dataset


@contextlib.contextmanager
def bf16_encoder(model):
    plain = model.encode

    def encode(images):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            features = plain(images)
        return FrameFeatures(features.mask_features.float(), tuple(m.float() for m in features.multi_scale))

    model.encode = encode
    try:
        yield
    finally:
        del model.encode


@contextlib.contextmanager
def bf16_output_conv(model):
    conv = model.pixel_decoder.output[0]
    weight = conv.weight.detach().bfloat16()
    conv.forward = lambda x: F.conv2d(x.bfloat16(), weight, None, conv.stride, conv.padding).float()
    try:
        yield
    finally:
        del conv.forward


def as_float(value):
    """`value` (a tensor, or dicts and lists of them) with its bfloat16 tensors as float32, for the read-out."""
    if isinstance(value, torch.Tensor):
        return value.float() if value.is_floating_point() else value
    if isinstance(value, dict):
        return {k: as_float(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(as_float(v) for v in value)
    return value


@contextlib.contextmanager
def bf16_network(model):
    plain_encode, plain_decode = model.encode, model.decode

    def encode(images):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return plain_encode(images)

    def decode(*args, **kwargs):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return as_float(plain_decode(*args, **kwargs))

    model.encode, model.decode = encode, decode
    try:
        yield
    finally:
        del model.encode, model.decode


@contextlib.contextmanager
def compiled_encoder(model):
    import torch._inductor.config as inductor

    inductor.freezing = True  # weights as constants: inductor folds and fuses them into the kernels
    model.encode = torch.compile(model.encode, dynamic=False)
    try:
        yield
    finally:
        del model.encode


VARIANTS = {"bf16-encoder": bf16_encoder, "bf16-output-conv": bf16_output_conv, "bf16-network": bf16_network,
            "compiled-encoder": compiled_encoder}
CHANGES_MASKS = ("bf16-encoder", "bf16-output-conv", "bf16-network")  # float32 gives today's masks: nothing to score


def tracked(tracker, images) -> tuple[dict, float]:
    start = time.perf_counter()
    tracks = tracker.track(images)
    seconds = time.perf_counter() - start
    return {(t.id, f): mask for t in tracks for f, mask in enumerate(t.masks) if mask is not None}, seconds


def agreement(expected: dict, got: dict) -> tuple[bool, list[float]]:
    """Whether the same ids appear in the same frames, and the IoU of each mask both have."""
    ious = [float((expected[k] & got[k]).sum() / max(1, (expected[k] | got[k]).sum())) for k in expected if k in got]
    return expected.keys() == got.keys(), ious


def print_scores(tracker, data: Path, out: Path) -> None:
    print(f"# {len(ytvis.load(data / 'annotations.json')['videos'])} videos of {data}\n")
    print("| variant | video AP50 | video AP | AP75 | image AP | HOTA | IDF1 | ID switches |")
    print("|---|---|---|---|---|---|---|---|")
    for name in ("default", *CHANGES_MASKS):
        with VARIANTS[name](tracker.model) if name != "default" else contextlib.nullcontext():
            m = evaluate(data / "annotations.json", track_dataset(tracker, data, out / name, progress=False))
        print(f"| {name} | {100 * m['video']['AP50']:.1f} | {100 * m['video']['AP']:.1f} | {100 * m['video']['AP75']:.1f} | "
              f"{100 * m['image']['AP']:.1f} | {100 * m['tracking']['HOTA']:.1f} | {100 * m['tracking']['IDF1']:.1f} | "
              f"{m['tracking']['IDSW']} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a generated test set (stow generate)")
    parser.add_argument("--videos", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--weights", type=Path, default=None, help="default: the shipped tabletop RGB file")
    parser.add_argument("--score", action="store_true", help="score each bfloat16 variant on every video instead of timing")
    parser.add_argument("--out", type=Path, default=Path("/tmp/stow-variants"), help="--score's results files")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    weights = args.weights or shipped_weights("tabletop")
    tracker = load_tracker(weights)
    if args.score:
        print(f"# {weights}, {args.threads} threads")
        return print_scores(tracker, args.data, args.out)
    videos = ytvis.load(args.data / "annotations.json")["videos"][:args.videos + 1]  # the first warms up
    sequences = [[read_rgb(args.data / name) for name in v["file_names"]] for v in videos]
    tracked(tracker, sequences[0])  # the default tracker's warm-up, as each variant's below
    print(f"# {weights}, {args.threads} threads, {len(sequences) - 1} videos of {args.data}\n")
    print("| variant | seconds per sequence (default) | seconds (variant) | videos with the same ids | "
          "min mask IoU | median mask IoU | masks below 0.99 |")
    print("|---|---|---|---|---|---|---|")
    for name, variant in VARIANTS.items():
        plain_s, variant_s, same, ious = [], [], 0, []
        with variant(tracker.model):
            start = time.perf_counter()
            tracked(tracker, sequences[0])
            warm_up = time.perf_counter() - start
        for images in sequences[1:]:
            expected, seconds = tracked(tracker, images)
            plain_s.append(seconds)
            with variant(tracker.model):
                got, seconds = tracked(tracker, images)
            variant_s.append(seconds)
            ids_agree, video_ious = agreement(expected, got)
            same += ids_agree
            ious += video_ious
        note = f" (first call {warm_up:.1f} s)" if name == "compiled-encoder" else ""
        print(f"| {name}{note} | {statistics.median(plain_s):.3f} | {statistics.median(variant_s):.3f} | "
              f"{same} of {len(sequences) - 1} | {min(ious):.3f} | {np.median(ious):.4f} | "
              f"{sum(i < 0.99 for i in ious)} of {len(ious)} |", flush=True)


if __name__ == "__main__":
    main()
