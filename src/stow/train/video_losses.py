"""The video-level objective of the Mask2Former-video and VITA baselines: each ground-truth object
is one track through the clip (an empty mask where it is absent), matched to one video query by
the Hungarian algorithm on class + BCE + Dice costs summed over the clip's frames.

Losses on outputs["video_layers"][1:] (deep supervision): class CE with every unmatched query a
no-object at no_object_weight (Mask2Former's rule), and BCE and Dice per (object, frame) on
importance-sampled points, averaged over all matched (object, frame) pairs.
VITACriterion adds the frame-level terms of the frame decoder (STOWCriterion on outputs["layers"]).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from stow.config import LossConfig
from stow.train.losses import STOWCriterion, point_mask_losses
from stow.train.matcher import HungarianMatcher
from stow.train.set_criterion import SetCriterion


def clip_targets(frames: list[dict], device: torch.device) -> torch.Tensor:
    """One sequence's per-frame targets -> bool [K, T, H, W], one track per object id (sorted by id);
    copies of one id in a frame are joined."""
    ids = torch.cat([f["ids"] for f in frames]).unique()
    height, width = frames[0]["masks"].shape[-2:]
    tracks = torch.zeros((len(ids), len(frames), height, width), dtype=torch.bool, device=device)
    for t, frame in enumerate(frames):
        for mask, object_id in zip(frame["masks"].to(device), frame["ids"].tolist()):
            tracks[(ids == object_id).nonzero()[0, 0], t] |= mask
    return tracks


class VideoCriterion(SetCriterion):
    layers_key = "video_layers"

    def prepare(self, targets: list[list[dict]], final: dict) -> list[torch.Tensor]:
        """One float [K, T, H, W] stack of whole tracks per sequence."""
        return [clip_targets(seq, final["logits"].device).float() for seq in targets]

    def match(self, layer: dict, tracks: list[torch.Tensor]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        return self.matcher.match_batch(layer["logits"], layer["masks"].transpose(1, 2), tracks)

    def class_loss(self, logits: torch.Tensor, matches) -> torch.Tensor:
        """Weighted mean CE over [B, Q]: matched -> object (weight 1), the rest -> no-object."""
        target = torch.ones(logits.shape[:2], dtype=torch.long, device=logits.device)
        weight = torch.full(logits.shape[:2], self.cfg.no_object_weight, device=logits.device)
        for b, (queries, _) in enumerate(matches):
            target[b, queries] = 0
            weight[b, queries] = 1.0
        ce = F.cross_entropy(logits.flatten(0, 1).float(), target.flatten(), reduction="none")
        return (ce * weight.flatten()).sum() / weight.sum()

    def mask_losses(self, masks: torch.Tensor, tracks, matches) -> tuple[torch.Tensor, torch.Tensor]:
        """BCE and Dice per matched (object, frame) on importance-sampled points, averaged over those pairs."""
        pred = [masks[b][:, queries].transpose(0, 1).flatten(0, 1) for b, (queries, _) in enumerate(matches)]
        gt = [tracks[b][rows].flatten(0, 1) for b, (_, rows) in enumerate(matches)]
        pred = torch.cat(pred).float()
        if not len(pred):
            zero = masks.sum() * 0.0
            return zero, zero
        return point_mask_losses(pred, gt, self.cfg)


class VITACriterion(nn.Module):
    """The video terms plus the frame decoder's own terms (prefixed frame_), summed."""

    def __init__(self, cfg: LossConfig):
        super().__init__()
        matcher = HungarianMatcher.for_losses(cfg)
        self.frame = STOWCriterion(cfg, matcher)
        self.video = VideoCriterion(cfg, matcher)

    def configure(self, model: nn.Module) -> None:
        self.frame.configure(model)
        self.video.configure(model)

    def forward(self, outputs: dict, targets: list[list[dict]]) -> dict[str, torch.Tensor]:
        frame, video = self.frame(outputs, targets), self.video(outputs, targets)
        losses = {**video, **{f"frame_{k}": v for k, v in frame.items()}}
        losses["total"] = video["total"] + frame["total"]
        return losses
