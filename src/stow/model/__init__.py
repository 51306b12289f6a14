"""The STOW network (backbone, pixel decoder, query decoder with multi-frame attention, heads) and,
on the same backbone and pixel decoder, the video baselines Mask2Former-video and VITA. Which
model.architecture builds which is the method registry's (stow.methods.ARCHITECTURES)."""

from stow.model.backbone import build_backbone
from stow.model.mask2former_video import Mask2FormerVideo
from stow.model.msdeform_attn import MSDeformAttn
from stow.model.stow import STOW, FrameFeatures, SegmentationNetwork
from stow.model.vita import VITA

__all__ = ["STOW", "VITA", "FrameFeatures", "MSDeformAttn", "Mask2FormerVideo", "SegmentationNetwork",
           "build_backbone"]
