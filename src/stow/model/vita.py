"""VITA (Heo et al., NeurIPS 2022), a baseline: the per-frame network's final frame queries go
through an object encoder (self-attention over the queries of all T frames) and an object decoder
whose video queries cross-attend to them; each video query then gives a score for the clip and a
mask in every frame from that frame's pixel embeddings.

Output: {"layers": the frame decoder's predictions, as STOW's (no multi-frame attention),
"video_layers": object_dec_layers + 1 dicts as Mask2Former-video's}. Frames carry no temporal
position, so clips of any length run. VITA's windowed object-encoder attention is full attention
here (a few hundred frame queries), and its similarity loss is left out.
"""

from __future__ import annotations

import dataclasses

from torch import Tensor, nn

from stow.model.decoder import DecoderBlock, QueryDecoder
from stow.model.mask2former_video import VideoHeads
from stow.model.stow import FrameFeatures, SegmentationNetwork


class VITA(SegmentationNetwork):
    def __init__(self, cfg=None):
        super().__init__(cfg)
        cfg, dim = self.cfg, self.cfg.hidden_dim
        self.frame_decoder = QueryDecoder(dataclasses.replace(cfg, multi_frame=False))
        self.object_encoder = nn.ModuleList(
            nn.TransformerEncoderLayer(dim, cfg.nheads, cfg.dim_feedforward, cfg.dropout, batch_first=True)
            for _ in range(cfg.object_enc_layers))
        self.query_feat = nn.Embedding(cfg.num_queries, dim)
        self.query_pos = nn.Embedding(cfg.num_queries, dim)
        self.object_decoder = nn.ModuleList(
            DecoderBlock(dim, cfg.nheads, cfg.dim_feedforward, cfg.dropout, multi_frame=False)
            for _ in range(cfg.object_dec_layers))
        self.heads = VideoHeads(dim, cfg.mask_dim)

    def decode(self, features: FrameFeatures, batch: int, frames: int) -> dict[str, list[dict[str, Tensor]]]:
        frame_layers = self.frame_decoder(list(features.multi_scale), features.mask_features, batch, frames)
        tokens = frame_layers[-1]["queries"]  # [B*T, Q, C]
        tokens = tokens.reshape(batch, -1, tokens.shape[-1])  # all frame queries of a sequence
        for layer in self.object_encoder:
            tokens = layer(tokens)
        pixels = features.mask_features.unflatten(0, (batch, frames))
        query_pos = self.query_pos.weight[None].expand(batch, -1, -1)
        x = self.query_feat.weight[None].expand(batch, -1, -1)
        video = [self.heads(x, pixels)]
        for block in self.object_decoder:
            x = block(x, query_pos, tokens, 0.0, None, batch, frames)
            video.append(self.heads(x, pixels))
        return {"layers": [{k: v.unflatten(0, (batch, frames)) for k, v in p.items()} for p in frame_layers],
                "video_layers": video}
