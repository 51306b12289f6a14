"""Hungarian matching of queries to ground-truth objects (DETR, Mask2Former), for a whole batch of
frames (or clips) at once: one point-sampling pass and one device-to-host copy per call."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

from stow.config import LossConfig
from stow.train.points import point_sample


def pairwise_bce(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Mean sigmoid BCE of every prediction [Q, P] (logits) against every target [n, P]: [Q, n]."""
    return (F.softplus(-pred) @ gt.T + F.softplus(pred) @ (1.0 - gt).T) / pred.shape[1]


def pairwise_dice(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Dice loss (+1 smoothing) of every prediction [Q, P] (logits) against every target [n, P]: [Q, n]."""
    prob = pred.sigmoid()
    return 1.0 - (2.0 * prob @ gt.T + 1.0) / (prob.sum(1)[:, None] + gt.sum(1)[None, :] + 1.0)


class HungarianMatcher:
    """One-to-one assignment minimising class + BCE + Dice costs.

    Tracking is left out of the cost, as in the paper: which tokens are matched decides what the
    softmax loss sees, so letting it steer the matching would be circular.
    """

    def __init__(
        self, cost_class: float = 2.0, cost_mask: float = 5.0, cost_dice: float = 5.0, num_points: int = 12544
    ):
        self.cost_class = cost_class
        self.cost_mask = cost_mask
        self.cost_dice = cost_dice
        self.num_points = num_points

    @classmethod
    def for_losses(cls, cfg: LossConfig) -> HungarianMatcher:
        """The matcher whose costs weigh the terms as the loss does."""
        return cls(cfg.class_weight, cfg.mask_weight, cfg.dice_weight, cfg.num_points)

    def match(
        self,
        logits: torch.Tensor,
        mask_logits: torch.Tensor,
        gt_masks: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(query_idx, gt_idx) for one item: logits [Q, 2] (0 = object), mask_logits [Q, h, w] and
        gt_masks [n, H, W], or a clip: mask_logits [Q, T, h, w] and gt_masks [n, T, H, W]."""
        return self.match_batch(logits[None], mask_logits[None], [gt_masks], generator)[0]

    @torch.no_grad()
    def match_batch(
        self,
        logits: torch.Tensor,
        mask_logits: torch.Tensor,
        gt_masks: list[torch.Tensor],
        generator: torch.Generator | None = None,
    ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """(query_idx, gt_idx) per item for logits [N, Q, 2], mask_logits [N, Q, h, w] (or clips
        [N, Q, T, h, w]) and N ground-truth stacks [n_i, H, W] (or [n_i, T, H, W]), float or bool.

        Each item's predictions and targets are scored on the same random points (the same in every
        frame of a clip), so resolutions may differ. Indices are LongTensors on the logits' device,
        sorted by query; an item without objects gets two empty ones. Items with objects draw their
        points in one call, which on CPU gives the same numbers as matching them one by one.
        """
        device = logits.device
        empty = torch.empty(0, dtype=torch.long, device=device)
        result = [(empty, empty.clone()) for _ in gt_masks]
        items = [i for i, gt in enumerate(gt_masks) if len(gt)] if logits.shape[1] else []
        if not items:
            return result
        queries = mask_logits.shape[1]
        coords = torch.rand(len(items), self.num_points, 2, device=device, generator=generator)
        maps = mask_logits[items].float().flatten(1, -3)  # [k, Q * T, h, w]: queries (and frames) as channels
        pred = point_sample(maps, coords).reshape(len(items), queries, -1)  # [k, Q, T * P]
        gt = torch.cat([gt_masks[i] for i in items]).to(device)
        counts = [len(gt_masks[i]) for i in items]
        gt_coords = coords.repeat_interleave(torch.tensor(counts, device=device), dim=0)
        gt = point_sample(gt.float(), gt_coords).flatten(1).split(counts)
        objectness = logits[items].float().softmax(-1)[..., :1]
        cost = torch.zeros(len(items), queries, max(counts), device=device)
        for k, (p, g) in enumerate(zip(pred, gt)):
            cost[k, :, : len(g)] = (
                -self.cost_class * objectness[k] + self.cost_mask * pairwise_bce(p, g) + self.cost_dice * pairwise_dice(p, g)
            )
        # a diverging network's NaN costs would stop scipy; finite stand-ins let the loss show the
        # divergence, which the training loop then handles (skips under AMP, or stops with advice)
        cost = np.nan_to_num(cost.cpu().numpy(), nan=1e6, posinf=1e6, neginf=-1e6)
        as_long = dict(dtype=torch.long, device=device)
        for k, (i, n) in enumerate(zip(items, counts)):
            rows, cols = linear_sum_assignment(cost[k, :, :n])
            result[i] = (torch.as_tensor(rows, **as_long), torch.as_tensor(cols, **as_long))
        return result
