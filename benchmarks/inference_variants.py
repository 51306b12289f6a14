"""Faster inference variants that `stow track` does not use, measured against it: each would have
to give the default tracker's ids and masks (the same ids in the same frames, IoU >= 0.99 per mask;
issue 11) to be worth its speed.

- bf16-encoder: the backbone and pixel decoder under CPU bfloat16 autocast (AMX where the CPU has it);
- bf16-output-conv: only the pixel decoder's stride-4 3x3 convolution, its costliest layer, in bfloat16;
- compiled-encoder: the encoder through torch.compile (inductor, frozen weights), still float32.

Each video of the test set is tracked by the default tracker and by each variant, alternated, in
one process; seconds are wall clock per sequence (median over videos; the first, warm-up call of
each is left out, and the compiled variant's compile time is reported apart).

    python benchmarks/inference_variants.py --data DATA [--videos 5] [--threads 2] [--weights W]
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
from stow.methods import load_tracker
from stow.model.stow import FrameFeatures
from stow.pretrained import shipped_weights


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


@contextlib.contextmanager
def compiled_encoder(model):
    import torch._inductor.config as inductor

    inductor.freezing = True  # weights as constants: inductor folds and fuses them into the kernels
    model.encode = torch.compile(model.encode, dynamic=False)
    try:
        yield
    finally:
        del model.encode


VARIANTS = {"bf16-encoder": bf16_encoder, "bf16-output-conv": bf16_output_conv, "compiled-encoder": compiled_encoder}


def tracked(tracker, images) -> tuple[dict, float]:
    start = time.perf_counter()
    tracks = tracker.track(images)
    seconds = time.perf_counter() - start
    return {(t.id, f): mask for t in tracks for f, mask in enumerate(t.masks) if mask is not None}, seconds


def agreement(expected: dict, got: dict) -> tuple[bool, list[float]]:
    """Whether the same ids appear in the same frames, and the IoU of each mask both have."""
    ious = [float((expected[k] & got[k]).sum() / max(1, (expected[k] | got[k]).sum())) for k in expected if k in got]
    return expected.keys() == got.keys(), ious


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="a generated test set (stow generate)")
    parser.add_argument("--videos", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--weights", type=Path, default=None, help="default: the shipped tabletop RGB file")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    weights = args.weights or shipped_weights("tabletop")
    tracker = load_tracker(weights)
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
