"""Where a STOW network's multi-frame attention looks.

For each decoder block, over the first frames of a few test videos: the share of each query's
attention that stays in its own frame, and the share that goes to the queries of other frames
holding the same ground-truth object (a query holds an object when its final mask overlaps it at
IoU > 0.5), each beside what uniform attention would give. A layer that carries identity across
frames looks at the same object well above the uniform share; one that only blends the sequence
looks near it. Gated layers (model.multi_frame_gate) also print their gate, tanh(g).

    python benchmarks/mfa_attention.py --weights src/stow/pretrained/tabletop-rgb.safetensors \
        --data ~/stow-data/tabletop-test-realistic-seed100-50
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from pycocotools import mask as mask_utils

from stow.methods import load_network
from stow.track.run import read_video
from stow.track.tracker import prepare
from stow.weights import input_size


def record_attention(model) -> list[torch.Tensor]:
    """Hooks that keep each block's multi-frame attention weights [T, Q, T, Q] of the last forward."""
    weights: list[torch.Tensor] = []

    def hook(layer, args, kwargs, output):
        x, query_pos, batch, frames = args
        n, q, c = x.shape
        tokens = x.reshape(batch, frames * q, c)
        keys = tokens + query_pos.reshape(batch, frames * q, c)
        attention = layer.attn(keys, keys, tokens, need_weights=True)[1][0]
        weights.append(attention.reshape(frames, q, frames, q))

    for block in model.decoder.blocks:
        if block.multi_frame is None:
            raise SystemExit("this network has no multi-frame attention (model.multi_frame=false)")
        block.multi_frame.register_forward_hook(hook, with_kwargs=True)
    return weights


def query_objects(masks: torch.Tensor, annotations: list[dict], frames: int) -> np.ndarray:
    """[T, Q] the index of the object each query's mask (bool [T, Q, H, W]) covers at IoU > 0.5, or -1."""
    labels = -np.ones(masks.shape[:2], dtype=int)
    for t in range(frames):
        for index, annotation in enumerate(annotations):
            segmentation = annotation["segmentations"][t]
            if segmentation is None:
                continue
            gt = torch.from_numpy(mask_utils.decode(segmentation).astype(bool))
            inter = (masks[t] & gt).flatten(1).sum(1).float()
            iou = inter / (masks[t] | gt).flatten(1).sum(1).float().clamp(min=1)
            best = int(iou.argmax())
            if iou[best] > 0.5:
                labels[t, best] = index
    return labels


def block_shares(attention: torch.Tensor, labels: np.ndarray) -> tuple[float, float, float]:
    """(own-frame share, same-object share in other frames, that share under uniform attention)."""
    frames, queries = labels.shape
    own = float(sum(attention[t, :, t].sum() for t in range(frames)) / (frames * queries))
    same, uniform = [], []
    for t in range(frames):
        for i in np.flatnonzero(labels[t] >= 0):
            others = [(u, j) for u in range(frames) if u != t for j in np.flatnonzero(labels[u] == labels[t, i])]
            if others:
                same.append(float(sum(attention[t, i, u, j] for u, j in others)))
                uniform.append(len(others) / (frames * queries))
    return own, float(np.mean(same)) if same else float("nan"), float(np.mean(uniform)) if uniform else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", required=True, help="a dataset folder with ground truth (annotations.json)")
    parser.add_argument("--videos", type=int, default=8)
    parser.add_argument("--frames", type=int, default=8, help="frames of each video decoded together")
    args = parser.parse_args()

    model = load_network(args.weights).eval()
    weights = record_attention(model)
    root = Path(args.data).expanduser()
    dataset = json.loads((root / "annotations.json").read_text())
    shares: dict[int, list[tuple[float, float, float]]] = {}
    for video in dataset["videos"][: args.videos]:
        images, depths = read_video(root, video, model.cfg.in_channels)
        frames = min(args.frames, len(images))
        clip = prepare(images[:frames], input_size(args.weights), None if depths is None else depths[:frames])
        weights.clear()
        with torch.no_grad():
            final = model(clip[None])["layers"][-1]
        masks = F.interpolate(final["masks"][0], size=images[0].shape[:2], mode="bilinear", align_corners=False) > 0
        labels = query_objects(masks, [a for a in dataset["annotations"] if a["video_id"] == video["id"]], frames)
        for block, attention in enumerate(weights):
            shares.setdefault(block, []).append(block_shares(attention, labels))

    queries = model.cfg.num_queries
    print(f"{args.weights}: {min(args.videos, len(dataset['videos']))} videos of {root}, {args.frames} frames each")
    print("| block | gate | own frame | uniform | same object, other frames | uniform |")
    print("|---|---|---|---|---|---|")
    for block, rows in shares.items():
        own, same, uniform = np.nanmean(np.array(rows), axis=0)
        gate = model.decoder.blocks[block].multi_frame.gate
        gate_text = "-" if gate is None else f"{float(gate.tanh()):.3f}"
        print(f"| {block + 1} | {gate_text} | {own:.3f} | {1 / args.frames:.3f} | {same:.3f} | {uniform:.3f} |")
    print(f"({queries} queries a frame)")


if __name__ == "__main__":
    main()
