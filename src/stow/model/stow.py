"""The STOW network: per-frame encoding (backbone + pixel decoder), then a decoder over all frames.

The two halves are separate so that STOW's online tracker can encode each new frame once, cache its
features and rerun only the decoder over every frame seen so far. The per-frame half,
SegmentationNetwork, is shared by the video baselines (Mask2Former-video, VITA), so every method
of the comparison runs on the same backbone and pixel decoder. Output masks are logits at
stride 4: ceil(H / 4) x ceil(W / 4), exactly H/4 x W/4 when 4 divides the size; no padding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from stow.config import ModelConfig, check_model
from stow.model.backbone import build_backbone, normalise_images
from stow.model.decoder import QueryDecoder
from stow.model.pixel_decoder import PixelDecoder


@dataclass(frozen=True)
class FrameFeatures:
    """What the decoder needs from N frames: the stride-4 pixel embeddings and the encoded maps at
    strides 32, 16, 8 (all with N first)."""

    mask_features: Tensor
    multi_scale: tuple[Tensor, ...]

    @staticmethod
    def cat(items: Sequence[FrameFeatures]) -> FrameFeatures:
        return FrameFeatures(
            torch.cat([f.mask_features for f in items]),
            tuple(torch.cat(level) for level in zip(*(f.multi_scale for f in items))),
        )


class SegmentationNetwork(nn.Module):
    """Backbone and pixel decoder, run on each frame alone; subclasses decode the frames of a sequence."""

    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or ModelConfig()
        check_model(cfg)  # also for a ModelConfig built in Python, which no config file checked
        self.backbone = build_backbone(cfg)
        self.pixel_decoder = PixelDecoder(self.backbone.channels, cfg)

    @classmethod
    def from_config(cls, cfg: ModelConfig):
        return cls(cfg)

    def encode(self, images: Tensor) -> FrameFeatures:
        """images [N, C, H, W]: RGB in [0, 1], then depth in metres when in_channels is 4."""
        if images.dim() != 4 or images.shape[1] != self.cfg.in_channels:
            raise ValueError(f"expected images [N, {self.cfg.in_channels}, H, W], got {list(images.shape)}")
        # channels-last: the convolutions' fast layout, and the pixel decoder's flattening to tokens becomes free
        images = normalise_images(images, self.cfg.depth_unit, self.cfg.depth_range)
        images = images.contiguous(memory_format=torch.channels_last)
        mask_features, multi_scale = self.pixel_decoder(self.backbone(images))
        return FrameFeatures(mask_features, tuple(multi_scale))

    def decode(self, features: FrameFeatures, batch: int, frames: int) -> dict:
        raise NotImplementedError

    def forward(self, frames: Tensor) -> dict:
        """frames [B, T, C, H, W] -> the subclass's decode output."""
        if frames.dim() != 5:
            raise ValueError(f"expected frames [B, T, C, H, W], got {list(frames.shape)}")
        b, t = frames.shape[:2]
        return self.decode(self.encode(frames.flatten(0, 1)), batch=b, frames=t)


class STOW(SegmentationNetwork):
    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__(cfg)
        self.decoder = QueryDecoder(self.cfg)
        # full decodes also return each block's multi-frame attention weights: set by a criterion
        # that supervises them (supervise_frame_attention), off otherwise, as they cost time
        self.frame_attention = False

    def supervise_frame_attention(self, detached: bool = False) -> None:
        """Full decodes return each block's multi-frame attention weights, for a loss on them; with
        `detached`, weights whose gradient stops at the layer's query and key projections."""
        self.frame_attention = True
        for block in self.decoder.blocks:
            if block.multi_frame is not None:
                block.multi_frame.detached_supervision = detached

    def decode(self, features: FrameFeatures | Sequence[FrameFeatures], batch: int = 1,
               frames: int | None = None, final_only: bool = False) -> dict[str, list[dict[str, Tensor]]]:
        """Features of B*T frames, sequence-major (a list is concatenated in order, e.g. one
        FrameFeatures per frame of one sequence) -> the same dict as forward; with `final_only`
        (what the trackers read), "layers" holds the final prediction alone, computed with less work."""
        if not isinstance(features, FrameFeatures):
            features = FrameFeatures.cat(list(features))
        n = features.mask_features.shape[0]
        frames = n // batch if frames is None else frames
        if batch * frames != n:
            raise ValueError(f"{n} frames of features do not split into batch={batch} x frames={frames}")
        layers = self.decoder(list(features.multi_scale), features.mask_features, batch, frames, final_only,
                              self.frame_attention)
        return {"layers": [{k: v.unflatten(0, (batch, frames)) for k, v in p.items()} for p in layers]}

    def forward(self, frames: Tensor) -> dict[str, list[dict[str, Tensor]]]:
        """frames [B, T, C, H, W] -> {"layers": dec_layers + 1 dicts of "logits" [B, T, Q, 2],
        "masks" [B, T, Q, ceil(H/4), ceil(W/4)] (logits), "track" [B, T, Q, track_dim] (unit norm),
        "queries" [B, T, Q, hidden_dim] (the normalised query features the heads read; MinVIS tracks them),
        and "frame_attention" [B, T, Q, T*Q] (layers[1:], when self.frame_attention and the network has
        multi-frame attention; not with final_only)};
        layers[0] comes from the learnable queries alone, layers[-1] is the final prediction."""
        return super().forward(frames)

