"""Deep supervision of a set prediction (DETR's SetCriterion): every supervised decoder layer is
matched to the ground truth on its own and scored with class, BCE and Dice terms; the per-layer
terms are summed, and the weighted sum of all named terms is the total.

STOW's per-frame objective and the video baselines' clip objective differ only in how targets are
prepared, matched and scored, which subclasses define; the matcher is passed in.
"""

from __future__ import annotations

import torch
from torch import nn

from stow.config import LossConfig
from stow.train.matcher import HungarianMatcher


class SetCriterion(nn.Module):
    layers_key = "layers"  # which list of outputs is supervised; its first entry (the learnable queries) is not

    def __init__(self, cfg: LossConfig, matcher: HungarianMatcher | None = None):
        super().__init__()
        self.cfg = cfg
        self.matcher = matcher or HungarianMatcher.for_losses(cfg)

    def forward(self, outputs: dict, targets: list[list[dict]]) -> dict[str, torch.Tensor]:
        """Named terms class, mask, dice and the subclass's layer terms (summed over the layers; per
        layer as class_1 ... dice_L), the subclass's final-layer terms, and their weighted sum, total."""
        layers = outputs[self.layers_key][1:]
        prepared = self.prepare(targets, layers[-1])
        losses, per_layer = {}, {}
        for i, layer in enumerate(layers, start=1):
            matches = self.match(layer, prepared)
            terms = {"class": self.class_loss(layer["logits"], matches)}
            terms["mask"], terms["dice"] = self.mask_losses(layer["masks"], prepared, matches)
            terms.update(self.layer_terms(layer, matches))
            for name, value in terms.items():
                losses[f"{name}_{i}"] = value
                per_layer.setdefault(name, []).append(value)
        losses.update({name: sum(values) for name, values in per_layer.items()})
        losses.update(self.final_terms(layers[-1], matches))  # `matches` is now the final layer's
        losses["total"] = sum(weight * losses[name] for name, weight in self.term_weights().items())
        return losses

    def configure(self, model: nn.Module) -> None:
        """Ask the network for the outputs this criterion's terms read beyond the default ones, once
        before training; raise if it cannot give them (nothing by default)."""

    def term_weights(self) -> dict[str, float]:
        """The coefficient of each named term in the total."""
        return {"class": self.cfg.class_weight, "mask": self.cfg.mask_weight, "dice": self.cfg.dice_weight}

    def prepare(self, targets: list[list[dict]], final: dict):
        """Targets in the form match and mask_losses read, made once per step."""
        raise NotImplementedError

    def match(self, layer: dict, prepared):
        raise NotImplementedError

    def class_loss(self, logits: torch.Tensor, matches) -> torch.Tensor:
        raise NotImplementedError

    def mask_losses(self, masks: torch.Tensor, prepared, matches) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def layer_terms(self, layer: dict, matches) -> dict[str, torch.Tensor]:
        """The subclass's further terms of every supervised layer, summed over the layers like the
        mask terms (none by default)."""
        return {}

    def final_terms(self, final: dict, matches) -> dict[str, torch.Tensor]:
        """Terms computed on the final layer only (none by default)."""
        return {}
