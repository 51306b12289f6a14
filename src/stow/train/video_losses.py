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


class VideoCriterion(nn.Module):
    def __init__(self, cfg: LossConfig):
        super().__init__()
        self.cfg = cfg
        self.matcher = HungarianMatcher(cfg.class_weight, cfg.mask_weight, cfg.dice_weight, cfg.num_points)

    def forward(self, outputs: dict, targets: list[list[dict]]) -> dict[str, torch.Tensor]:
        """Named terms class, mask, dice (summed over layers; per layer as class_1 ...) and total."""
        layers = outputs["video_layers"][1:]
        device = layers[-1]["logits"].device
        tracks = [clip_targets(seq, device) for seq in targets]
        losses = {}
        for i, layer in enumerate(layers, start=1):
            matches = [self.matcher.match(layer["logits"][b], layer["masks"][b].transpose(0, 1), gt)
                       for b, gt in enumerate(tracks)]
            losses[f"class_{i}"] = self._class_loss(layer["logits"], matches)
            losses[f"mask_{i}"], losses[f"dice_{i}"] = self._mask_losses(layer["masks"], tracks, matches)
        for name in ("class", "mask", "dice"):
            losses[name] = sum(losses[f"{name}_{i}"] for i in range(1, len(layers) + 1))
        cfg = self.cfg
        losses["total"] = (cfg.class_weight * losses["class"] + cfg.mask_weight * losses["mask"]
                           + cfg.dice_weight * losses["dice"])
        return losses

    def _class_loss(self, logits: torch.Tensor, matches) -> torch.Tensor:
        """Weighted mean CE over [B, Q]: matched -> object (weight 1), the rest -> no-object."""
        target = torch.ones(logits.shape[:2], dtype=torch.long, device=logits.device)
        weight = torch.full(logits.shape[:2], self.cfg.no_object_weight, device=logits.device)
        for b, (queries, _) in enumerate(matches):
            target[b, queries] = 0
            weight[b, queries] = 1.0
        ce = F.cross_entropy(logits.flatten(0, 1).float(), target.flatten(), reduction="none")
        return (ce * weight.flatten()).sum() / weight.sum()

    def _mask_losses(self, masks: torch.Tensor, tracks, matches) -> tuple[torch.Tensor, torch.Tensor]:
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
        self.frame = STOWCriterion(cfg)
        self.video = VideoCriterion(cfg)

    def forward(self, outputs: dict, targets: list[list[dict]]) -> dict[str, torch.Tensor]:
        frame, video = self.frame(outputs, targets), self.video(outputs, targets)
        losses = {**video, **{f"frame_{k}": v for k, v in frame.items()}}
        losses["total"] = video["total"] + frame["total"]
        return losses
