"""The STOW network (backbone, pixel decoder, query decoder with multi-frame attention, heads)."""

from stow.model.backbone import build_backbone
from stow.model.msdeform_attn import MSDeformAttn
from stow.model.stow import STOW, FrameFeatures

__all__ = ["STOW", "FrameFeatures", "MSDeformAttn", "build_backbone"]
