"""Reading out a decoder layer, the same way for every tracker: each query's existence score from its
logits (softmax over object and no-object), and its mask at the frame's own shape from its mask
logits (bilinear resizing, then the sigmoid), in which a pixel belongs to the object where that
probability exceeds the tracker settings' mask_threshold."""

from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor


def object_scores(logits: Tensor) -> Tensor:
    """logits [..., 2] (index 0 = object) -> [...] the probability that each query is an object."""
    return logits.float().softmax(-1)[..., 0]


def mask_probabilities(mask_logits: Tensor, frame_shape: tuple[int, int]) -> Tensor:
    """mask_logits [Q, h, w] -> [Q, H, W] mask probabilities at the frame's shape (H, W)."""
    resized = F.interpolate(mask_logits[None].float(), size=frame_shape, mode="bilinear", align_corners=False)
    return resized[0].sigmoid_()


def object_masks(mask_logits: Tensor, frame_shape: tuple[int, int], threshold: float) -> Tensor:
    """mask_logits [Q, h, w] -> [Q, H, W] bool masks at the frame's shape (H, W): probability above `threshold`."""
    return mask_probabilities(mask_logits, frame_shape) > threshold
