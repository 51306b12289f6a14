"""Point sampling for the mask losses: score a few thousand points instead of every pixel (PointRend, Mask2Former)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def point_sample(maps: torch.Tensor, coords: torch.Tensor) -> torch.Tensor:
    """Bilinear values of `maps` [N, C, h, w] or [N, h, w] at `coords` [N, P, 2] ((x, y) in [0, 1]).

    Returns [N, C, P] or [N, P]. Boolean maps are read as 0/1. Border padding: a point within half a
    pixel of the edge takes the edge value rather than blending with zero padding, which would read
    as probability 0.5 for logits and half an object for ground-truth masks.
    """
    single = maps.dim() == 3
    if single:
        maps = maps.unsqueeze(1)
    if not maps.is_floating_point():
        maps = maps.to(coords.dtype)
    grid = (2.0 * coords - 1.0).unsqueeze(2).to(maps.dtype)  # [N, P, 1, 2] in grid_sample's [-1, 1]
    values = F.grid_sample(maps, grid, mode="bilinear", padding_mode="border", align_corners=False).squeeze(3)
    return values.squeeze(1) if single else values


@torch.no_grad()
def uncertain_points(
    mask_logits: torch.Tensor,
    num_points: int,
    oversample_ratio: float,
    importance_sample_ratio: float,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Coords [N, num_points, 2] focused where each mask [N, h, w] is least certain (|logit| near 0).

    Mask2Former's scheme: of num_points * oversample_ratio random candidates keep the
    importance_sample_ratio * num_points most uncertain, and fill up with uniform points so that
    confident regions are still supervised.
    """
    n = mask_logits.shape[0]
    rand = dict(device=mask_logits.device, generator=generator)
    candidates = torch.rand(n, int(num_points * oversample_ratio), 2, **rand)
    uncertainty = -point_sample(mask_logits, candidates).abs()
    num_important = int(importance_sample_ratio * num_points)
    top = uncertainty.topk(num_important, dim=1).indices
    important = candidates.gather(1, top.unsqueeze(-1).expand(-1, -1, 2))
    uniform = torch.rand(n, num_points - num_important, 2, **rand)
    return torch.cat([important, uniform], dim=1)
