"""Multi-scale deformable attention (Deformable DETR) in plain PyTorch: bilinear sampling via
grid_sample instead of a compiled kernel, so it runs on any device."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def ms_deform_attn_sample(
    value: Tensor, spatial_shapes: Tensor, level_start_index: Tensor, locations: Tensor, weights: Tensor
) -> Tensor:
    """Weighted sum of bilinear samples of each head's value maps.

    value [N, S, heads, Dh]; locations [N, Lq, heads, levels, points, 2] as (x, y) in [0, 1], pixel
    centres at (i + 0.5) / size, zero outside the map; weights [N, Lq, heads, levels, points].
    Returns [N, Lq, heads * Dh].
    """
    n, _, heads, dh = value.shape
    lq, levels, points = locations.shape[1], locations.shape[3], locations.shape[4]
    grids = 2 * locations - 1  # grid_sample's [-1, 1] with align_corners=False
    weights = weights.transpose(1, 2).reshape(n * heads, 1, lq, levels, points)
    out = 0
    # weighing and summing each level's samples as they come avoids stacking all levels' samples,
    # a copy as large as the samples themselves (about a third less time, forward and backward)
    for level, ((h, w), start) in enumerate(zip(spatial_shapes.tolist(), level_start_index.tolist())):
        value_l = value[:, start:start + h * w].permute(0, 2, 3, 1).reshape(n * heads, dh, h, w)
        grid_l = grids[:, :, :, level].transpose(1, 2).reshape(n * heads, lq, points, 2)
        samples = F.grid_sample(value_l, grid_l, mode="bilinear", padding_mode="zeros", align_corners=False)
        out = out + (samples * weights[:, :, :, level]).sum(-1)  # [N*heads, Dh, Lq]
    return out.view(n, heads * dh, lq).transpose(1, 2).contiguous()


class MSDeformAttn(nn.Module):
    """Each query looks at `n_points` learned offsets around its reference point on every level."""

    def __init__(self, d_model: int = 256, n_levels: int = 3, n_heads: int = 8, n_points: int = 4):
        super().__init__()
        if d_model % n_heads:
            raise ValueError(f"d_model {d_model} must be divisible by n_heads {n_heads}")
        self.d_model, self.n_levels, self.n_heads, self.n_points = d_model, n_levels, n_heads, n_points
        self.sampling_offsets = nn.Linear(d_model, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(d_model, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(d_model, d_model)
        self.output_proj = nn.Linear(d_model, d_model)
        self._reset_parameters()

    def _reset_parameters(self) -> None:
        """Start with each head's points on a ray of its own direction, 1..n_points pixels out, equally weighted."""
        nn.init.zeros_(self.sampling_offsets.weight)
        angles = torch.arange(self.n_heads, dtype=torch.float32) * (2 * math.pi / self.n_heads)
        directions = torch.stack([angles.cos(), angles.sin()], dim=-1)
        directions = directions / directions.abs().max(-1, keepdim=True).values
        steps = torch.arange(1, self.n_points + 1, dtype=torch.float32)
        offsets = directions[:, None, None, :] * steps[None, None, :, None]
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(offsets.expand(-1, self.n_levels, -1, -1).flatten())
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        for proj in (self.value_proj, self.output_proj):
            nn.init.xavier_uniform_(proj.weight)
            nn.init.zeros_(proj.bias)

    def forward(
        self,
        query: Tensor,
        reference_points: Tensor,
        value_input: Tensor,
        spatial_shapes: Tensor,
        level_start_index: Tensor,
        padding_mask: Tensor | None = None,
    ) -> Tensor:
        """query [N, Lq, C]; reference_points [N, Lq, levels, 2] in [0, 1]; value_input [N, S, C];
        spatial_shapes [levels, 2] as (H, W); padding_mask [N, S], True where a token is padding."""
        n, lq, _ = query.shape
        value = self.value_proj(value_input)
        if padding_mask is not None:
            value = value.masked_fill(padding_mask[..., None], 0.0)
        value = value.view(n, value.shape[1], self.n_heads, self.d_model // self.n_heads)
        offsets = self.sampling_offsets(query).view(n, lq, self.n_heads, self.n_levels, self.n_points, 2)
        weights = self.attention_weights(query).view(n, lq, self.n_heads, self.n_levels * self.n_points)
        weights = weights.softmax(-1).view(n, lq, self.n_heads, self.n_levels, self.n_points)
        size_xy = spatial_shapes.flip(-1).to(query.dtype)  # offsets are in pixels of each level: (W, H)
        locations = reference_points[:, :, None, :, None, :] + offsets / size_xy[None, None, None, :, None, :]
        return self.output_proj(ms_deform_attn_sample(value, spatial_shapes, level_start_index, locations, weights))
