"""Start a network with another pixel decoder from trained weights (train.init_transplant): the
backbone and the query decoder from the file, and of the pixel decoder every tensor whose name and
shape fit and, where the deformable encoder attends over fewer levels (model.enc_levels), the kept
levels' rows of its level-wise tensors. The rest start fresh: e.g. the FPN steps that replace the
dropped levels, or a narrower stride-4 step (model.stride4_dim). A cheaper shape of a trained
network then needs fine-tuning rather than a run from ImageNet."""

from __future__ import annotations

from pathlib import Path

from safetensors.torch import load_file
from torch import Tensor

from stow.config import ModelConfig
from stow.model.backbone import widen_first_conv
from stow.model.stow import SegmentationNetwork
from stow.weights import saved_model_config

RESHAPED = "pixel_decoder."  # the part whose tensors may start fresh


def transplant(model: SegmentationNetwork, path: str | Path) -> list[str]:
    """Load what fits of the weights file into `model`; returns the names of the tensors left fresh."""
    saved = saved_model_config(path)  # a clear error for a missing or foreign file
    tensors = load_file(str(path))
    widen_first_conv(tensors, "backbone." + model.backbone.first_conv, model.cfg.in_channels)
    state = model.state_dict()
    loaded = {}
    for name, own in state.items():
        theirs = tensors.get(name)
        if theirs is not None and theirs.shape != own.shape:
            theirs = kept_levels(name, theirs, saved, model.cfg)
        if theirs is not None and theirs.shape == own.shape:
            loaded[name] = theirs
    fresh = [name for name in state if name not in loaded]
    misfit = [name for name in fresh if not name.startswith(RESHAPED)]
    if misfit:
        raise ValueError(f"train.init_transplant {path} changes only the pixel decoder, but {len(misfit)} tensors "
                         f"outside it do not fit, e.g. {misfit[0]}: the file holds another backbone or query decoder "
                         "(match model.backbone, hidden_dim, num_queries, dec_layers ...)")
    model.load_state_dict({**state, **loaded})
    return fresh


def kept_levels(name: str, tensor: Tensor, saved: ModelConfig, cfg: ModelConfig) -> Tensor | None:
    """The rows of the coarsest cfg.enc_levels levels of a pixel-decoder tensor laid out level by
    level (levels are coarsest first), when the file's encoder attends over more levels; else None."""
    if not name.startswith(RESHAPED) or cfg.enc_levels >= saved.enc_levels:
        return None
    if name == "pixel_decoder.level_embed":
        return tensor[:cfg.enc_levels]
    per_point = 2 if ".attn.sampling_offsets." in name else 1 if ".attn.attention_weights." in name else 0
    if not per_point or (saved.nheads, saved.enc_points) != (cfg.nheads, cfg.enc_points):
        return None
    rows = tensor.reshape(saved.nheads, saved.enc_levels, saved.enc_points * per_point, *tensor.shape[1:])
    return rows[:, :cfg.enc_levels].reshape(-1, *tensor.shape[1:])
