"""STOW's object-query decoder: Mask2Former's masked-attention blocks, each ending with the paper's
multi-frame attention layer, through which the queries of every frame see those of all frames; and
the masked-attention loop it shares with Mask2Former-video's clip queries."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from stow.config import ModelConfig
from stow.model.heads import PredictionHeads
from stow.model.pixel_decoder import FeedForward, sine_positions


def attention_mask(mask_logits: Tensor, shape: tuple[int, int], nheads: int) -> Tensor:
    """Masked attention: each query sees only where its previous mask, resized to the level's shape
    (h, w), has sigmoid >= 0.5 in some frame of its clip; a query whose mask is empty everywhere sees
    everywhere, rather than nothing. mask_logits [N, T, Q, h', w']: N clips of T frames (STOW's
    queries belong to one frame each: T = 1; Mask2Former-video's to a whole clip) -> bool
    [N * nheads, Q, T*h*w], the keys frame by frame, then row by row; True = blocked."""
    resized = F.interpolate(mask_logits.detach().flatten(0, 1), size=shape, mode="bilinear", align_corners=False)
    blocked = (resized.sigmoid() < 0.5).reshape(mask_logits.shape[:3] + resized.shape[-2:]).transpose(1, 2).flatten(2)
    blocked = blocked & ~blocked.all(-1, keepdim=True)  # not an in-place index: ONNX Runtime has no boolean Where
    return blocked.repeat_interleave(nheads, dim=0)


class MultiFrameAttention(nn.Module):
    """Queries of frame t attend to the queries of all T frames of their sequence.

    The paper's layer is a post-norm residual. With `gated`, its output is added through tanh of a
    learnt scalar that starts at zero, with no norm (Flamingo's gated cross-attention): the decoder
    starts as the single-frame one, and other frames' queries enter each frame's only as far as
    training finds them useful, instead of mixing into its masks from the first step.

    With `positions` (the public code), the learnt query positions join the queries and keys. They
    are the same in every frame, so they draw slot i to slot i of the other frames, which holds the
    same object only by chance; the paper's equation has none.

    With `detached_supervision` (set by a criterion, loss.frame_attention_detach), the weights it
    hands out for supervision are computed again from detached inputs, so their loss trains only
    this layer's query and key projections, not the query features the masks are read from.
    """

    def __init__(self, dim: int, nheads: int, dropout: float, gated: bool = False, positions: bool = True):
        super().__init__()
        self.positions = positions
        self.attn = nn.MultiheadAttention(dim, nheads, dropout=dropout, batch_first=True)
        self.dropout = nn.Dropout(dropout)
        self.gate = nn.Parameter(torch.zeros(1)) if gated else None
        self.norm = None if gated else nn.LayerNorm(dim)
        self.detached_supervision = False

    def forward(self, x: Tensor, query_pos: Tensor, batch: int, frames: int,
                attention: list[Tensor] | None = None) -> Tensor:
        """x, query_pos [B*T, Q, C], sequence-major. Appends the attention weights (mean over heads),
        [B*T, Q, T*Q], to `attention` when given (which takes the attention off its fused path)."""
        n, q, c = x.shape
        tokens = x.reshape(batch, frames * q, c)
        keys = tokens + query_pos.reshape(batch, frames * q, c) if self.positions else tokens
        detached = attention is not None and self.detached_supervision
        out, weights = self.attn(keys, keys, tokens, need_weights=attention is not None and not detached)
        if detached:
            weights = self.attn(keys.detach(), keys.detach(), tokens.detach())[1]
        if attention is not None:
            attention.append(weights.reshape(x.shape[0], x.shape[1], -1))
        out = self.dropout(out)
        out = self.norm(tokens + out) if self.gate is None else tokens + self.gate.tanh() * out
        return out.reshape(x.shape)


class DecoderBlock(nn.Module):
    """Masked cross-attention, self-attention, FFN, then (optionally) multi-frame attention."""

    def __init__(self, dim: int, nheads: int, dim_feedforward: int, dropout: float, multi_frame: bool,
                 gated: bool = False, positions: bool = True):
        super().__init__()
        self.cross_attn = nn.MultiheadAttention(dim, nheads, dropout=dropout, batch_first=True)
        self.cross_norm = nn.LayerNorm(dim)
        self.self_attn = nn.MultiheadAttention(dim, nheads, dropout=dropout, batch_first=True)
        self.self_norm = nn.LayerNorm(dim)
        self.dropout = nn.Dropout(dropout)
        self.ffn = FeedForward(dim, dim_feedforward, dropout)
        self.multi_frame = MultiFrameAttention(dim, nheads, dropout, gated, positions) if multi_frame else None

    def forward(self, x: Tensor, query_pos: Tensor, memory: Tensor, memory_pos: Tensor, mask: Tensor,
                batch: int, frames: int, attention: list[Tensor] | None = None) -> Tensor:
        out = self.cross_attn(x + query_pos, memory + memory_pos, memory, attn_mask=mask, need_weights=False)[0]
        x = self.cross_norm(x + self.dropout(out))
        q = x + query_pos
        x = self.self_norm(x + self.dropout(self.self_attn(q, q, x, need_weights=False)[0]))
        x = self.ffn(x)
        if self.multi_frame is not None:
            x = self.multi_frame(x, query_pos, batch, frames, attention)
        return x


def level_memories(multi_scale: list[Tensor], level_embed: nn.Embedding) -> tuple[list, list, list]:
    """Per level: keys [N, h*w, C] (with the level embedding), their sine positions [1, h*w, C] and
    the level's shape (h, w)."""
    memories, positions, shapes = [], [], []
    for i, m in enumerate(multi_scale):
        h, w = m.shape[-2:]
        memories.append(m.flatten(2).transpose(1, 2) + level_embed.weight[i])
        positions.append(sine_positions(h, w, m.shape[1], m.device, m.dtype).flatten(1).T[None])
        shapes.append((h, w))
    return memories, positions, shapes


def masked_decoding(blocks: nn.ModuleList, x: Tensor, query_pos: Tensor, memories: list, positions: list,
                    shapes: list, nheads: int, batch: int, frames: int, read_out: Callable[[Tensor], dict],
                    previous_masks: Callable[[Tensor, list, int], Tensor], every_layer: bool = True,
                    attention: list[Tensor] | None = None) -> list[dict]:
    """The masked-attention loop: block i reads feature level i mod L, each query only where its
    previous mask lies (attention_mask of previous_masks(x, predictions, level), [N, T, Q, h, w]);
    read_out(x) is each block's prediction, and the first one's, from the learnable queries alone.
    Without `every_layer` (inference), only the last block's queries are read out. `attention`,
    when given, collects each block's multi-frame attention weights."""
    predictions = [read_out(x)] if every_layer or not blocks else []
    for i, block in enumerate(blocks):
        level = i % len(memories)
        mask = attention_mask(previous_masks(x, predictions, level), shapes[level], nheads)
        x = block(x, query_pos, memories[level], positions[level], mask, batch, frames, attention)
        if every_layer or i == len(blocks) - 1:
            predictions.append(read_out(x))
    return predictions


class QueryDecoder(nn.Module):
    def __init__(self, cfg: ModelConfig, num_levels: int = 3):
        super().__init__()
        dim = cfg.hidden_dim
        self.nheads = cfg.nheads
        self.query_feat = nn.Embedding(cfg.num_queries, dim)
        self.query_pos = nn.Embedding(cfg.num_queries, dim)
        self.level_embed = nn.Embedding(num_levels, dim)
        self.blocks = nn.ModuleList(
            DecoderBlock(dim, cfg.nheads, cfg.dim_feedforward, cfg.dropout, cfg.multi_frame, cfg.multi_frame_gate,
                         cfg.multi_frame_positions)
            for _ in range(cfg.dec_layers)
        )
        self.heads = PredictionHeads(dim, cfg.mask_dim, cfg.track_dim)

    def forward(self, multi_scale: list[Tensor], mask_features: Tensor, batch: int, frames: int,
                final_only: bool = False, frame_attention: bool = False) -> list[dict[str, Tensor]]:
        """multi_scale: maps at strides 32, 16, 8 ([B*T, C, h, w], sequence-major); mask_features the
        stride-4 pixel embeddings. Returns dec_layers + 1 predictions, the first from the learnable
        queries; with `final_only` (inference), the last one alone. With `frame_attention` (and
        multi-frame attention, not final_only), each block's prediction also holds its multi-frame
        attention, "frame_attention" [B*T, Q, T*Q] (each query's weights over every query of its
        sequence), which loss.frame_attention_weight supervises.

        A block's attention mask is the previous prediction's masks resized to its level. Masks are
        linear in the pixel embeddings and so is bilinear resizing, so `final_only` resizes the
        pixel embeddings to each level once and computes the masks there, instead of at stride 4
        for every query and block (the same logits up to float rounding)."""
        n = mask_features.shape[0]
        memories, positions, shapes = level_memories(multi_scale, self.level_embed)
        query_pos = self.query_pos.weight[None].expand(n, -1, -1)
        x = self.query_feat.weight[None].expand(n, -1, -1)
        if final_only:
            level_pixels = [F.interpolate(mask_features, size=shape, mode="bilinear", align_corners=False)
                            for shape in shapes]

        def previous_masks(x: Tensor, predictions: list, level: int) -> Tensor:  # [N, 1, Q, h, w]: a frame alone
            masks = self.heads.mask_logits(x, level_pixels[level]) if final_only else predictions[-1]["masks"]
            return masks[:, None]

        supervised = frame_attention and not final_only and self.blocks and self.blocks[0].multi_frame is not None
        attention = [] if supervised else None
        predictions = masked_decoding(self.blocks, x, query_pos, memories, positions, shapes, self.nheads, batch,
                                      frames, lambda x: self.heads(x, mask_features), previous_masks,
                                      every_layer=not final_only, attention=attention)
        for prediction, weights in zip(predictions[1:], attention or []):
            prediction["frame_attention"] = weights
        return predictions
