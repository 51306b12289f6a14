"""Mask2Former-video (Cheng et al., 2021), a baseline: one set of clip-level queries shared by all T
frames. Each decoder block's masked cross-attention reads the spatio-temporal features of the whole
clip, and a query's mask embedding meets every frame's pixel embeddings, so a query is one object
through the clip: identity by construction, no association step.

Output: {"video_layers": dec_layers + 1 dicts of "logits" [B, Q, 2], "masks" [B, T, Q, h, w]
(logits) and "queries" [B, Q, C]}; video_layers[0] comes from the learnable queries alone.
Frames carry no temporal position, so a network trained on T-frame clips runs on clips of any length.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from stow.model.decoder import DecoderBlock, level_memories, masked_decoding
from stow.model.heads import mlp
from stow.model.stow import FrameFeatures, SegmentationNetwork


class VideoHeads(nn.Module):
    """Existence logits per video query and its mask logits in every frame."""

    def __init__(self, hidden_dim: int, mask_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(hidden_dim)
        self.existence = nn.Linear(hidden_dim, 2)  # index 0 = object, 1 = no-object
        self.mask_embed = mlp(hidden_dim, mask_dim)

    def forward(self, queries: Tensor, pixel_embeddings: Tensor) -> dict[str, Tensor]:
        """queries [B, Q, C], pixel_embeddings [B, T, mask_dim, h, w] -> logits [B, Q, 2],
        masks [B, T, Q, h, w], queries [B, Q, C] (normalised)."""
        x = self.norm(queries)
        masks = torch.einsum("bqc,btchw->btqhw", self.mask_embed(x), pixel_embeddings)
        return {"logits": self.existence(x), "masks": masks, "queries": x}


class Mask2FormerVideo(SegmentationNetwork):
    def __init__(self, cfg=None, num_levels: int = 3):
        super().__init__(cfg)
        cfg, dim = self.cfg, self.cfg.hidden_dim
        self.query_feat = nn.Embedding(cfg.num_queries, dim)
        self.query_pos = nn.Embedding(cfg.num_queries, dim)
        self.level_embed = nn.Embedding(num_levels, dim)
        self.blocks = nn.ModuleList(DecoderBlock(dim, cfg.nheads, cfg.dim_feedforward, cfg.dropout, multi_frame=False)
                                    for _ in range(cfg.dec_layers))
        self.heads = VideoHeads(dim, cfg.mask_dim)

    def decode(self, features: FrameFeatures, batch: int, frames: int) -> dict[str, list[dict[str, Tensor]]]:
        frame_memories, frame_positions, shapes = level_memories(list(features.multi_scale), self.level_embed)
        memories = [m.reshape(batch, -1, m.shape[-1]) for m in frame_memories]  # the clip's frames one after another
        positions = [p.repeat(1, frames, 1) for p in frame_positions]
        pixels = features.mask_features.unflatten(0, (batch, frames))
        query_pos = self.query_pos.weight[None].expand(batch, -1, -1)
        x = self.query_feat.weight[None].expand(batch, -1, -1)
        predictions = masked_decoding(self.blocks, x, query_pos, memories, positions, shapes, self.cfg.nheads, batch,
                                      frames, lambda x: self.heads(x, pixels),
                                      lambda x, predictions, level: predictions[-1]["masks"])
        return {"video_layers": predictions}
