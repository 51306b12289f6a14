"""The STOW network (backbone, pixel decoder, query decoder with multi-frame attention, heads) and,
on the same backbone and pixel decoder, the video baselines Mask2Former-video and VITA."""

from stow.config import ModelConfig
from stow.model.backbone import build_backbone
from stow.model.mask2former_video import Mask2FormerVideo
from stow.model.msdeform_attn import MSDeformAttn
from stow.model.stow import STOW, FrameFeatures, SegmentationNetwork
from stow.model.vita import VITA

ARCHITECTURES = {"stow": STOW, "mask2former_video": Mask2FormerVideo, "vita": VITA}


def build_model(cfg: ModelConfig) -> SegmentationNetwork:
    """The network `cfg.architecture` names."""
    if cfg.architecture not in ARCHITECTURES:
        raise ValueError(f"model.architecture must be one of {sorted(ARCHITECTURES)}, not {cfg.architecture!r}")
    return ARCHITECTURES[cfg.architecture](cfg)


__all__ = ["ARCHITECTURES", "STOW", "VITA", "FrameFeatures", "MSDeformAttn", "Mask2FormerVideo",
           "SegmentationNetwork", "build_backbone", "build_model"]
