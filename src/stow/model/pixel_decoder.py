"""Mask2Former's pixel decoder: deformable-attention encoder over the stride 32/16/8 maps (or the
coarsest of them, the rest by FPN steps), then one FPN step to the stride-4 per-pixel embedding map
P_t that mask embeddings are dotted with."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from stow.config import ModelConfig, stride4_channels
from stow.model.msdeform_attn import MSDeformAttn


def sine_positions(height: int, width: int, dim: int, device=None, dtype=torch.float32) -> Tensor:
    """DETR's sine/cosine encoding of pixel centres normalised to [0, 2pi]: [dim, H, W], y channels first."""
    half = dim // 2
    index = torch.arange(half, device=device)
    freqs = 10000.0 ** (2 * (index // 2) / half)
    even = (index % 2 == 0)[:, None]

    def encode(size: int) -> Tensor:
        angles = ((torch.arange(size, device=device) + 0.5) / size * 2 * math.pi)[None, :] / freqs[:, None]
        return torch.where(even, angles.sin(), angles.cos())  # [half, size]

    pos_y = encode(height)[:, :, None].expand(half, height, width)
    pos_x = encode(width)[:, None, :].expand(half, height, width)
    return torch.cat([pos_y, pos_x], dim=0).to(dtype)


def group_norm(channels: int) -> nn.GroupNorm:
    """32 groups as in Mask2Former, fewer when the channel count does not divide."""
    return nn.GroupNorm(math.gcd(32, channels), channels)


class FeedForward(nn.Module):
    """Post-norm residual two-layer MLP, shared by the encoder and decoder layers."""

    def __init__(self, dim: int, hidden: int, dropout: float = 0.0):
        super().__init__()
        self.linear1 = nn.Linear(dim, hidden)
        self.linear2 = nn.Linear(hidden, dim)
        self.dropout = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.norm(x + self.dropout(self.linear2(self.dropout(F.relu(self.linear1(x))))))


class EncoderLayer(nn.Module):
    """Deformable self-attention over all multi-scale tokens, then an FFN; post-norm."""

    def __init__(self, dim: int, nheads: int, dim_feedforward: int, n_levels: int, n_points: int, dropout: float):
        super().__init__()
        self.attn = MSDeformAttn(dim, n_levels, nheads, n_points)
        self.dropout = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(dim)
        self.ffn = FeedForward(dim, dim_feedforward, dropout)

    def forward(self, x: Tensor, pos: Tensor, reference: Tensor, shapes: Tensor, starts: Tensor) -> Tensor:
        x = self.norm(x + self.dropout(self.attn(x + pos, reference, x, shapes, starts)))
        return self.ffn(x)


def reference_points(sizes: list[tuple[int, int]], device=None) -> Tensor:
    """Each token's own pixel centre, normalised to [0, 1] as (x, y): [S, 2]. Without padding the
    normalised point is the same on every level."""
    points = []
    for h, w in sizes:
        ys, xs = torch.meshgrid((torch.arange(h, device=device) + 0.5) / h, (torch.arange(w, device=device) + 0.5) / w,
                                indexing="ij")
        points.append(torch.stack([xs.flatten(), ys.flatten()], dim=-1))
    return torch.cat(points)


class PixelDecoder(nn.Module):
    """The deformable encoder attends over the `enc_levels` coarsest of the stride 32, 16, 8 maps (all
    three by default); each finer level down to stride 8 is an FPN step, as Mask2Former builds the
    levels outside its transformer_in_features: the level's projection plus the coarser map
    upsampled, then a 3x3 convolution. The last FPN step makes the stride-4 pixel embeddings, with
    `stride4_dim` channels. Fewer encoder levels and a narrower stride-4 step are the network's
    cheaper shapes: the stride-8 map holds three quarters of the encoder's tokens, and the stride-4
    convolution at hidden_dim channels is its largest single cost."""

    def __init__(self, in_channels: tuple[int, int, int, int], cfg: ModelConfig):
        """in_channels: the backbone's stride 4, 8, 16, 32 channel counts."""
        super().__init__()
        hidden_dim, fine_dim = cfg.hidden_dim, stride4_channels(cfg)
        self.enc_levels = cfg.enc_levels
        self.input_proj = nn.ModuleList(
            nn.Sequential(nn.Conv2d(c, hidden_dim, 1), group_norm(hidden_dim)) for c in reversed(in_channels[1:])
        )
        self.level_embed = nn.Parameter(torch.empty(cfg.enc_levels, hidden_dim).normal_())
        self.layers = nn.ModuleList(
            EncoderLayer(hidden_dim, cfg.nheads, cfg.dim_feedforward, cfg.enc_levels, cfg.enc_points, cfg.dropout)
            for _ in range(cfg.enc_layers)
        )
        self.fpn = nn.ModuleList(conv_norm_relu(hidden_dim, hidden_dim) for _ in range(3 - cfg.enc_levels))
        self.coarse_proj = nn.Conv2d(hidden_dim, fine_dim, 1) if fine_dim != hidden_dim else None
        self.lateral = nn.Sequential(nn.Conv2d(in_channels[0], fine_dim, 1, bias=False), group_norm(fine_dim))
        self.output = conv_norm_relu(fine_dim, fine_dim)
        self.mask_features = nn.Conv2d(fine_dim, cfg.mask_dim, 1)

    def forward(self, features: list[Tensor]) -> tuple[Tensor, list[Tensor]]:
        """features: backbone maps at strides 4, 8, 16, 32. Returns the stride-4 pixel embeddings
        [N, mask_dim, H/4, W/4] and the maps at strides 32, 16, 8 (encoded, or made by FPN steps
        below the encoder's levels)."""
        maps = [proj(f) for proj, f in zip(self.input_proj, reversed(features[1:]))]
        multi_scale = self.deformable_encoder(maps[:self.enc_levels])
        for fpn, level in zip(self.fpn, maps[self.enc_levels:]):
            multi_scale.append(fpn(level + upsample(multi_scale[-1], level)))
        coarse = multi_scale[-1] if self.coarse_proj is None else self.coarse_proj(multi_scale[-1])
        fine = features[0]
        y = self.lateral(fine) + upsample(coarse, fine)
        return self.mask_features(self.output(y)), multi_scale

    def deformable_encoder(self, maps: list[Tensor]) -> list[Tensor]:
        """The deformable encoder over maps [N, C, h, w] (coarsest first), as maps again."""
        n, c = maps[0].shape[:2]
        sizes = [tuple(m.shape[-2:]) for m in maps]
        device = maps[0].device
        shapes = torch.as_tensor(sizes, dtype=torch.long, device=device)
        counts = [h * w for h, w in sizes]
        starts = torch.as_tensor([0] + counts[:-1], device=device).cumsum(0)
        tokens = torch.cat([m.flatten(2).transpose(1, 2) for m in maps], dim=1)
        level_embed = self.level_embed.to(tokens.dtype)
        pos = torch.cat([
            (sine_positions(h, w, c, device, tokens.dtype) + level_embed[i][:, None, None]).flatten(1).T
            for i, (h, w) in enumerate(sizes)
        ])[None]
        reference = reference_points(sizes, device).to(tokens.dtype)[None, :, None, :].expand(n, -1, len(sizes), -1)
        for layer in self.layers:
            tokens = layer(tokens, pos, reference, shapes, starts)
        return [t.transpose(1, 2).reshape(n, c, h, w) for t, (h, w) in zip(tokens.split(counts, dim=1), sizes)]


def conv_norm_relu(inp: int, out: int) -> nn.Sequential:
    """3x3 convolution, group norm, ReLU: an FPN step's output (Mask2Former's)."""
    return nn.Sequential(nn.Conv2d(inp, out, 3, padding=1, bias=False), group_norm(out), nn.ReLU(inplace=True))


def upsample(x: Tensor, like: Tensor) -> Tensor:
    """x bilinearly resized to the spatial size of `like`."""
    return F.interpolate(x, size=like.shape[-2:], mode="bilinear", align_corners=False)
