"""Multi-scale deformable attention (Deformable DETR) in plain PyTorch: bilinear sampling via
grid_sample, or a weighted gather, instead of a compiled kernel, so it runs on any device."""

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
    # points before queries: the samples come out [N*heads, Dh, points, Lq], so grid_sample and the
    # weighting run along the long query axis, not along 4 points (about a sixth less time, forward
    # and backward, than the other way round)
    grids = (2 * locations - 1).permute(0, 2, 3, 4, 1, 5).reshape(n * heads, levels, points, lq, 2)  # [-1, 1] grid
    weights = weights.permute(0, 2, 3, 4, 1).reshape(n * heads, levels, 1, points, lq)
    out = 0
    # weighing and summing each level's samples as they come avoids stacking all levels' samples,
    # a copy as large as the samples themselves (about a third less time, forward and backward)
    for level, ((h, w), start) in enumerate(zip(spatial_shapes.tolist(), level_start_index.tolist())):
        value_l = value[:, start:start + h * w].permute(0, 2, 3, 1).reshape(n * heads, dh, h, w)
        samples = F.grid_sample(value_l, grids[:, level], mode="bilinear", padding_mode="zeros", align_corners=False)
        out = out + (samples * weights[:, level]).sum(-2)  # [N*heads, Dh, Lq]
    return out.view(n, heads * dh, lq).transpose(1, 2).contiguous()


def ms_deform_attn_gather(
    value: Tensor, spatial_shapes: Tensor, level_start_index: Tensor, locations: Tensor, weights: Tensor
) -> Tensor:
    """ms_deform_attn_sample as one weighted gather: every sample is four corner rows of a value
    table, weighted by bilinear x attention weight and summed by embedding_bag.

    Without autograd it is about three times faster than grid_sample, whose per-channel strided
    reads dominate the pixel decoder's inference; with autograd grid_sample's fused backward wins,
    and ONNX export takes grid_sample too (ONNX's GridSample; embedding_bag becomes a slow loop).
    Each level's map is zero-padded by 1 before and 2 after each side, and sample positions are
    clamped to [-1, size], so every corner falls inside the table and samples outside the map read
    zeros, as grid_sample's zero padding does, with no bounds test.
    """
    n, _, heads, dh = value.shape
    lq, levels, points = locations.shape[1], locations.shape[3], locations.shape[4]
    maps, padded_starts, rows_per_batch = [], [], 0
    for (h, w), start in zip(spatial_shapes.tolist(), level_start_index.tolist()):
        level = value[:, start:start + h * w].reshape(n, h, w, heads * dh)
        maps.append(F.pad(level, (0, 0, 1, 2, 1, 2)).flatten(1, 2))
        padded_starts.append(rows_per_batch)
        rows_per_batch += (h + 3) * (w + 3)
    table = torch.cat(maps, 1).reshape(-1, dh)  # row = (batch * tokens + token) * heads + head
    size_xy = spatial_shapes.flip(-1).to(locations.dtype)[:, None, :]  # [levels, 1, 2] as (W, H)
    pixels = torch.minimum(locations * size_xy - 0.5, size_xy).clamp_(min=-1.0)  # pixel centres at integers
    corner = pixels.floor()
    frac = pixels - corner
    corner = corner.to(torch.int32) + 1  # top-left corner in padded coordinates
    index = dict(dtype=torch.int32, device=locations.device)
    width = (spatial_shapes[:, 1] + 3).to(**index)[:, None]  # padded row length per level
    token = corner[..., 1] * width + corner[..., 0] + torch.tensor(padded_starts, **index)[:, None]
    batch = torch.arange(n, **index).view(n, 1, 1, 1, 1) * rows_per_batch
    head = torch.arange(heads, **index).view(1, 1, heads, 1, 1)
    top_left = (batch + token) * heads + head  # [N, Lq, heads, levels, points]
    steps = torch.cat([torch.zeros_like(width), torch.ones_like(width), width, width + 1], -1) * heads
    rows = top_left[..., None] + steps[:, None, :]  # the four corners: right, below, below right
    fx, fy = frac[..., 0], frac[..., 1]
    weight_x = torch.stack([1 - fx, fx], -1)
    weight_y = torch.stack([1 - fy, fy], -1) * weights[..., None]
    corner_weights = weight_y[..., :, None] * weight_x[..., None, :]  # same corner order as rows
    bag = levels * points * 4
    out = F.embedding_bag(rows.view(-1, bag), table, mode="sum",
                          per_sample_weights=corner_weights.reshape(-1, bag))
    return out.view(n, lq, heads * dh)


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
        exported = torch.onnx.is_in_onnx_export()  # ONNX has GridSample, but no weighted gather
        sample = ms_deform_attn_sample if torch.is_grad_enabled() or exported else ms_deform_attn_gather
        return self.output_proj(sample(value, spatial_shapes, level_start_index, locations, weights))
