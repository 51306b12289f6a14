"""Where a STOW network's multi-frame attention looks.

For each decoder block, over the first frames of a few test videos: the share of each query's
attention (averaged over heads) that stays in its own frame, and the share that goes to the queries
of other frames holding the same ground-truth object, each beside what uniform attention would give.
An object is held by the one query whose final mask overlaps it best, if at IoU > 0.5 (a query
holds at most one object, the one it overlaps best). A layer that carries identity across frames
looks at the same object well above the uniform share; one that only blends the sequence looks near
it. Gated layers (model.multi_frame_gate) also print their gate, tanh(g).

    python benchmarks/mfa_attention.py --weights src/stow/pretrained/tabletop-rgb.safetensors \
        --data ~/stow-data/tabletop-test-realistic-seed100-50
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from stow.data import ytvis
from stow.methods import load_network
from stow.model import STOW
from stow.track.run import read_video
from stow.track.tracker import prepare
from stow.weights import input_size


def query_objects(masks: torch.Tensor, annotations: list[dict]) -> np.ndarray:
    """[T, Q] the object index each query holds (masks bool [T, Q, H, W]), or -1: each object goes
    to the query overlapping it best if at IoU > 0.5, and a query wanted by two objects to the one it
    overlaps more."""
    labels = -np.ones(masks.shape[:2], dtype=int)
    for t in range(masks.shape[0]):
        best_iou = np.zeros(masks.shape[1])
        for index, annotation in enumerate(annotations):
            segmentation = annotation["segmentations"][t]
            if segmentation is None:
                continue
            gt = torch.from_numpy(ytvis.decode_mask(segmentation).astype(bool))
            inter = (masks[t] & gt).flatten(1).sum(1).float()
            iou = inter / (masks[t] | gt).flatten(1).sum(1).float().clamp(min=1)
            query = int(iou.argmax())
            if iou[query] > max(0.5, best_iou[query]):
                labels[t, query], best_iou[query] = index, float(iou[query])
    return labels


def block_shares(attention: torch.Tensor, labels: np.ndarray) -> tuple[float, float, float, float]:
    """(own-frame share, that share under uniform attention, same-object share in other frames, that
    share under uniform attention)."""
    frames, queries = labels.shape
    own = float(sum(attention[t, :, t].sum() for t in range(frames)) / (frames * queries))
    same, uniform = [], []
    for t in range(frames):
        for i in np.flatnonzero(labels[t] >= 0):
            others = [(u, j) for u in range(frames) if u != t for j in np.flatnonzero(labels[u] == labels[t, i])]
            if others:
                same.append(float(sum(attention[t, i, u, j] for u, j in others)))
                uniform.append(len(others) / (frames * queries))
    mean = (lambda values: float(np.mean(values)) if values else float("nan"))
    return own, 1 / frames, mean(same), mean(uniform)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", required=True, help="a dataset folder with ground truth (annotations.json)")
    parser.add_argument("--videos", type=int, default=8)
    parser.add_argument("--frames", type=int, default=8, help="frames of each video decoded together")
    args = parser.parse_args()

    model = load_network(args.weights).eval()
    if not isinstance(model, STOW):
        raise SystemExit(f"{args.weights} holds {model.cfg.architecture} weights; only STOW has multi-frame attention")
    if not model.cfg.multi_frame:
        raise SystemExit("this network has no multi-frame attention (model.multi_frame=false)")
    model.frame_attention = True  # every full decode returns each block's attention weights
    root = Path(args.data).expanduser()
    dataset = ytvis.load(root / "annotations.json")
    videos = dataset["videos"][: args.videos]
    shares: dict[int, list[tuple[float, float, float, float]]] = {}
    lengths = set()
    for video in videos:
        images, depths = read_video(root, video, model.cfg.in_channels)
        frames = min(args.frames, len(images))
        lengths.add(frames)
        clip = prepare(images[:frames], input_size(args.weights), None if depths is None else depths[:frames])
        with torch.no_grad():
            layers = model(clip[None])["layers"]
        masks = F.interpolate(layers[-1]["masks"][0], size=images[0].shape[:2], mode="bilinear",
                              align_corners=False) > 0
        labels = query_objects(masks, [a for a in dataset["annotations"] if a["video_id"] == video["id"]])
        for block, layer in enumerate(layers[1:]):
            attention = layer["frame_attention"][0].unflatten(-1, (frames, -1))  # [T, Q, T, Q]
            shares.setdefault(block, []).append(block_shares(attention, labels))

    lengths_text = ", ".join(map(str, sorted(lengths)))
    print(f"{args.weights}: {len(videos)} videos of {root}, the first {lengths_text} frames of each decoded together, "
          f"{model.cfg.num_queries} queries a frame")
    print("| block | gate | own frame | uniform | same object, other frames | uniform |")
    print("|---|---|---|---|---|---|")
    for block, rows in shares.items():
        own, own_uniform, same, uniform = np.nanmean(np.array(rows), axis=0)
        gate = model.decoder.blocks[block].multi_frame.gate
        gate_text = "-" if gate is None else f"{float(gate.detach().tanh()):.3f}"
        print(f"| {block + 1} | {gate_text} | {own:.3f} | {own_uniform:.3f} | {same:.3f} | {uniform:.3f} |")


if __name__ == "__main__":
    main()
