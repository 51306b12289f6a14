"""Per-token predictions: existence logits, mask logits (mask embedding . pixel embeddings) and the
unit tracking embedding the associator compares across frames. The normalised query features the
heads read are passed on too, for MinVIS, which tracks by those rather than by a learned embedding."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def mlp(dim: int, out: int) -> nn.Sequential:
    """The paper's two-layer MLP."""
    return nn.Sequential(nn.Linear(dim, dim), nn.ReLU(inplace=True), nn.Linear(dim, out))


class PredictionHeads(nn.Module):
    def __init__(self, hidden_dim: int, mask_dim: int, track_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(hidden_dim)
        self.existence = nn.Linear(hidden_dim, 2)  # index 0 = object, 1 = no-object
        self.mask_embed = mlp(hidden_dim, mask_dim)
        self.track_embed = mlp(hidden_dim, track_dim)

    def forward(self, queries: Tensor, pixel_embeddings: Tensor) -> dict[str, Tensor]:
        """queries [N, Q, C], pixel_embeddings [N, mask_dim, h, w] -> logits [N, Q, 2],
        masks [N, Q, h, w] (logits), track [N, Q, track_dim] (unit norm), queries [N, Q, C] (normalised)."""
        x = self.norm(queries)
        return {"logits": self.existence(x), "masks": self.mask_logits(x, pixel_embeddings, normalised=True),
                "track": F.normalize(self.track_embed(x), dim=-1), "queries": x}

    def mask_logits(self, queries: Tensor, pixel_embeddings: Tensor, normalised: bool = False) -> Tensor:
        """The masks alone: queries [N, Q, C] (normalised by self.norm already, or not), pixel
        embeddings [N, mask_dim, h, w] at any size -> mask logits [N, Q, h, w]."""
        x = queries if normalised else self.norm(queries)
        return torch.einsum("nqc,nchw->nqhw", self.mask_embed(x), pixel_embeddings)
