"""STOW's training objective: Mask2Former's class, BCE and Dice terms with deep supervision, plus the
contrastive and softmax (InfoNCE) tracking terms across the frames of each sequence; not in the
paper, and off by default, each layer's multi-frame attention supervised (frame_attention_loss).

Outputs: {"layers": [{"logits": [B, T, Q, 2], "masks": [B, T, Q, h, w], "track": [B, T, Q, C]}, ...]};
layers[0] (the learnable queries' own prediction) is not supervised, as in the paper.
Targets: B sequences of T frames, each {"masks": bool [n, H, W], "ids": long [n]}.
An id may repeat within a frame (identical objects): the softmax term then follows the paper, each
copy is the target once with the other copies hidden from the softmax.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from stow.config import LossConfig
from stow.model.stow import STOW
from stow.train.matcher import HungarianMatcher
from stow.train.set_criterion import SetCriterion
from stow.train.points import point_sample, uncertain_points


@dataclass
class FrameTarget:
    """One frame's ground truth as the losses read it."""

    masks: torch.Tensor  # float [n, H, W], 0/1
    ids: torch.Tensor  # long [n]
    small: torch.Tensor  # bool [n, h, w]: the masks at the prediction's resolution


@dataclass
class FrameMatch:
    """One frame's assignment: matched queries, their ground-truth rows and ids, and the negative queries."""

    queries: torch.Tensor  # long [m]
    gt: torch.Tensor  # long [m], rows of the frame's target masks
    ids: torch.Tensor  # long [m], object ids
    negatives: torch.Tensor  # bool [Q]: unmatched and below negative_iou with every ground truth


def mask_iou(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """IoU [Q, n] of binary masks pred [Q, h, w] and gt [n, h, w]."""
    p, g = pred.flatten(1).float(), gt.flatten(1).float()
    inter = p @ g.T
    union = p.sum(1)[:, None] + g.sum(1)[None, :] - inter
    return inter / union.clamp_min(1.0)


def sigmoid_bce(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-mask mean BCE [M] of point logits pred [M, P] against point targets gt [M, P]."""
    return F.binary_cross_entropy_with_logits(pred, gt, reduction="none").mean(1)


def dice(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-mask Dice loss [M] (+1 smoothing) of point logits pred [M, P] against point targets gt [M, P]."""
    prob = pred.sigmoid()
    return 1.0 - (2.0 * (prob * gt).sum(1) + 1.0) / (prob.sum(1) + gt.sum(1) + 1.0)


def point_mask_losses(pred: torch.Tensor, gt: list[torch.Tensor], cfg: LossConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean BCE and Dice of matched mask logits pred [M, h, w] against gt, bool mask stacks whose rows
    line up with pred's (stacks may differ in size), on importance-sampled points."""
    coords = uncertain_points(pred, cfg.num_points, cfg.oversample_ratio, cfg.importance_sample_ratio)
    pred_points = point_sample(pred, coords)
    with torch.no_grad():
        parts = coords.split([len(g) for g in gt])
        gt_points = torch.cat([point_sample(g, c) for g, c in zip(gt, parts)])
    return sigmoid_bce(pred_points, gt_points).mean(), dice(pred_points, gt_points).mean()


def _mean_or_zero(values: torch.Tensor, anchor: torch.Tensor) -> torch.Tensor:
    """Mean of values, or a zero still attached to anchor's graph when there are none."""
    return values.mean() if values.numel() else anchor.sum() * 0.0


def contrastive_loss(
    embeddings: torch.Tensor,
    labels: torch.Tensor,
    sequence: torch.Tensor,
    frame: torch.Tensor,
    margin: float,
    positive_margin: float = 0.0,
    squared_negatives: bool = False,
) -> torch.Tensor:
    """DCN-style contrastive loss on tokens [K, C] (unit vectors) with labels [K] (-1 = background).

    Only pairs from different frames of the same sequence count. D = (1 - cos) / 2. Positives (same
    object) cost D^2 where D > positive_margin; negatives (different objects, or object and
    background) cost margin - D where D < margin (the paper), or (margin - D)^2 with
    `squared_negatives` (the public code); each part is averaged over its hard pairs.
    """
    dist = (1.0 - embeddings @ embeddings.T) / 2.0
    across = (sequence[:, None] == sequence[None, :]) & (frame[:, None] != frame[None, :])
    same = labels[:, None] == labels[None, :]
    positive = across & same & (labels[:, None] >= 0) & (dist > positive_margin)
    negative = across & ~same & (dist < margin)
    hinge = margin - dist[negative]
    return _mean_or_zero(dist[positive] ** 2, dist) + _mean_or_zero(hinge**2 if squared_negatives else hinge, dist)


def frame_attention_loss(attention: torch.Tensor, matches: list[list[FrameMatch]]) -> torch.Tensor:
    """-log of the share of its multi-frame attention that a matched query puts on the queries matched
    to the same object in the other frames of its sequence, averaged over the matched queries whose
    object is in another frame. attention [B, T, Q, T*Q]: each query's weights over its sequence's queries.

    Without it the layer is taught only through the masks and tracking terms, and in 1,000 steps it
    learns next to nothing: its attention stays almost uniform over the clip (docs/results.md)."""
    queries_per_frame = attention.shape[2]
    shares = []
    for b, seq in enumerate(matches):
        rows = torch.cat([t * queries_per_frame + m.queries for t, m in enumerate(seq)])
        ids = torch.cat([m.ids for m in seq])
        frame = torch.cat([torch.full_like(m.queries, t) for t, m in enumerate(seq)])
        target = (ids[:, None] == ids[None, :]) & (frame[:, None] != frame[None, :])  # [M, M]
        weights = attention[b].flatten(0, 1)[rows[:, None], rows[None, :]]
        shares.append((weights * target).sum(1)[target.any(1)])
    shares = torch.cat(shares)
    return _mean_or_zero(-shares.clamp_min(1e-6).log(), attention)


class STOWCriterion(SetCriterion):
    """The total loss and its named terms. Owns the learnable InfoNCE temperature: optimise its parameters too."""

    def __init__(self, cfg: LossConfig, matcher: HungarianMatcher | None = None):
        super().__init__(cfg, matcher)
        self.logit_scale = nn.Parameter(torch.tensor(float(cfg.logit_scale_init)))

    def configure(self, model: nn.Module) -> None:
        if not self.cfg.frame_attention_weight:
            return
        if not (isinstance(model, STOW) and model.cfg.multi_frame):
            raise ValueError("loss.frame_attention_weight supervises multi-frame attention: this network has none "
                             "(model.multi_frame=false, or not STOW), so set it to 0")
        model.supervise_frame_attention(self.cfg.frame_attention_detach)

    def term_weights(self) -> dict[str, float]:
        weights = {**super().term_weights(), "contrastive": self.cfg.contrastive_weight,
                   "softmax": self.cfg.softmax_weight}
        if self.cfg.frame_attention_weight:
            weights["frame_attention"] = self.cfg.frame_attention_weight
        return weights

    def layer_terms(self, layer: dict, matches) -> dict[str, torch.Tensor]:
        if not self.cfg.frame_attention_weight:
            return {}
        if "frame_attention" not in layer:
            raise ValueError("loss.frame_attention_weight reads the network's multi-frame attention: call "
                             "criterion.configure(model) before training")
        return {"frame_attention": frame_attention_loss(layer["frame_attention"].float(), matches)}

    def prepare(self, targets: list[list[dict]], final: dict) -> list[list[FrameTarget]]:
        """Ground truth on the outputs' device as float masks (cast once for every layer's sampling),
        plus its masks at the prediction's resolution for the negatives' IoU."""
        device, size = final["logits"].device, final["masks"].shape[-2:]
        frames = []
        for seq in targets:
            frames.append([])
            for frame in seq:
                masks = frame["masks"].to(device).float()
                small = (F.adaptive_avg_pool2d(masks, size) >= 0.5 if len(masks)
                         else masks.new_zeros((0, *size), dtype=torch.bool))
                frames[-1].append(FrameTarget(masks, frame["ids"].to(device), small))
        return frames

    def match(self, layer: dict, prepared: list[list[FrameTarget]]) -> list[list[FrameMatch]]:
        """Every frame of the batch matched in one call; negatives are unmatched queries whose mask
        overlaps no object by negative_iou or more."""
        masks = layer["masks"].flatten(0, 1)
        flat = [frame for seq in prepared for frame in seq]
        pairs = self.matcher.match_batch(layer["logits"].flatten(0, 1), masks, [f.masks for f in flat])
        matches = []
        for pred, frame, (queries, gt) in zip(masks, flat, pairs):
            negatives = torch.ones(pred.shape[0], dtype=torch.bool, device=pred.device)
            negatives[queries] = False
            if len(frame.small):
                with torch.no_grad():
                    negatives &= mask_iou(pred > 0, frame.small).max(1).values < self.cfg.negative_iou
            matches.append(FrameMatch(queries, gt, frame.ids[gt], negatives))
        frames = len(prepared[0])
        return [matches[b * frames:(b + 1) * frames] for b in range(len(prepared))]

    def final_terms(self, final: dict, matches) -> dict[str, torch.Tensor]:
        track = final["track"].float()
        return {"contrastive": self._contrastive(track, matches), "softmax": self._softmax(track, matches)}

    def class_loss(self, logits: torch.Tensor, matches: list[list[FrameMatch]]) -> torch.Tensor:
        """Weighted mean cross-entropy: matched -> object (weight 1), negatives -> no-object
        (no_object_weight), other unmatched queries ignored (their objectness is unclear for unseen objects)."""
        target = torch.ones(logits.shape[:3], dtype=torch.long, device=logits.device)
        weight = torch.zeros(logits.shape[:3], device=logits.device)
        for b, seq in enumerate(matches):
            for t, m in enumerate(seq):
                weight[b, t][m.negatives] = self.cfg.no_object_weight
                target[b, t, m.queries] = 0
                weight[b, t, m.queries] = 1.0
        ce = F.cross_entropy(logits.flatten(0, 2).float(), target.flatten(), reduction="none")
        return (ce * weight.flatten()).sum() / weight.sum()

    def mask_losses(self, masks: torch.Tensor, prepared, matches) -> tuple[torch.Tensor, torch.Tensor]:
        """BCE and Dice of matched pairs on importance-sampled points, each summed and divided by the match count."""
        pred, gt = [], []
        for b, seq in enumerate(matches):
            for t, m in enumerate(seq):
                if len(m.queries):
                    pred.append(masks[b, t, m.queries])
                    gt.append(prepared[b][t].masks[m.gt])
        if not pred:
            zero = masks.sum() * 0.0
            return zero, zero
        return point_mask_losses(torch.cat(pred).float(), gt, self.cfg)

    def _contrastive(self, track: torch.Tensor, matches) -> torch.Tensor:
        """Contrastive loss over matched (object id) and negative (background) tokens of the final layer."""
        queries, labels, sequence, frame = [], [], [], []
        for b, seq in enumerate(matches):
            for t, m in enumerate(seq):
                background = m.negatives.nonzero().squeeze(1)
                queries += [m.queries, background]
                labels += [m.ids, torch.full_like(background, -1)]
                sequence.append(torch.full((len(m.queries) + len(background),), b, device=track.device))
                frame.append(torch.full_like(sequence[-1], t))
        sequence, frame = torch.cat(sequence), torch.cat(frame)
        embeddings = track[sequence, frame, torch.cat(queries)]
        return contrastive_loss(
            embeddings, torch.cat(labels), sequence, frame, self.cfg.contrastive_margin, self.cfg.positive_margin,
            self.cfg.squared_negatives,
        )

    def _softmax(self, track: torch.Tensor, matches) -> torch.Tensor:
        """InfoNCE: a matched token of frame t1 must pick, among all queries of frame t2, the one
        matched to its object; averaged over every ordered frame pair and shared object."""
        scale = self.logit_scale.exp().clamp(max=self.cfg.logit_scale_max)
        logits, targets = [], []
        for b, seq in enumerate(matches):
            for t1, m1 in enumerate(seq):
                for t2, m2 in enumerate(seq):
                    if t1 == t2:
                        continue
                    anchor, target = (m1.ids[:, None] == m2.ids[None, :]).nonzero(as_tuple=True)
                    if not len(anchor):
                        continue
                    sim = scale * track[b, t1, m1.queries[anchor]] @ track[b, t2].T  # [pairs, Q]
                    # other copies of the same id in t2 are hidden, so each copy is a target on its own
                    rows = torch.arange(len(m2.ids), device=target.device)
                    copies = (m2.ids[target][:, None] == m2.ids[None, :]) & (target[:, None] != rows[None, :])
                    hidden = torch.zeros_like(sim, dtype=torch.bool)
                    hidden[:, m2.queries] = copies
                    logits.append(sim.masked_fill(hidden, float("-inf")))
                    targets.append(m2.queries[target])
        if not logits:
            return (track.sum() + scale) * 0.0
        return F.cross_entropy(torch.cat(logits), torch.cat(targets))
