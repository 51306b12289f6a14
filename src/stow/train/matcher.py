"""Hungarian matching of one frame's queries to its ground-truth objects (DETR, Mask2Former)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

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

    @torch.no_grad()
    def match(
        self,
        logits: torch.Tensor,
        mask_logits: torch.Tensor,
        gt_masks: torch.Tensor,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(query_idx, gt_idx) for logits [Q, 2] (0 = object), mask_logits [Q, h, w] and gt_masks [n, H, W],
        or clips: mask_logits [Q, T, h, w] and gt_masks [n, T, H, W] (the same points in every frame).

        Both mask sets are scored on the same random points, so resolutions may differ. Indices are
        LongTensors on the logits' device, sorted by query; n = 0 gives two empty ones.
        """
        device = logits.device
        if gt_masks.shape[0] == 0 or logits.shape[0] == 0:
            empty = torch.empty(0, dtype=torch.long, device=device)
            return empty, empty.clone()
        coords = torch.rand(1, self.num_points, 2, device=device, generator=generator)
        pred = point_sample(mask_logits.float(), coords.expand(mask_logits.shape[0], -1, -1)).flatten(1)
        gt = point_sample(gt_masks.to(device).float(), coords.expand(gt_masks.shape[0], -1, -1)).flatten(1)
        cost = (
            -self.cost_class * logits.float().softmax(-1)[:, :1]
            + self.cost_mask * pairwise_bce(pred, gt)
            + self.cost_dice * pairwise_dice(pred, gt)
        )
        rows, cols = linear_sum_assignment(cost.cpu().numpy())
        as_long = dict(dtype=torch.long, device=device)
        return torch.as_tensor(rows, **as_long), torch.as_tensor(cols, **as_long)
