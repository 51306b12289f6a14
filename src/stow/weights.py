"""Weights files: safetensors with the model configuration in the metadata, so a file alone
rebuilds its network. Never a pickle: a weights file a user hands in cannot run code."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from stow.config import ModelConfig, TrackerConfig, model_config, tracker_config
from stow.fileio import atomic_write


def save_weights(path: str | Path, model: torch.nn.Module, cfg: ModelConfig, extra: dict[str, torch.Tensor] | None = None,
                 info: dict[str, str] | None = None) -> Path:
    """Write the model's state (plus `extra` tensors) atomically, with `cfg` in the metadata."""
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    tensors.update({k: v.detach().to("cpu").contiguous() for k, v in (extra or {}).items()})
    metadata = {"format": "stow-weights/1", "model_config": json.dumps(dataclasses.asdict(cfg)), **(info or {})}
    return atomic_write(path, lambda tmp: save_file(tensors, tmp, metadata=metadata))


def read_metadata(path: str | Path) -> dict[str, str]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file {path} not found")
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
    except Exception as e:  # safetensors raises its own error types on foreign files
        raise ValueError(f"{path} is not a safetensors weights file ({e})") from e
    if "model_config" not in metadata:
        raise ValueError(f"{path} has no stow model configuration in its metadata; was it written by stow?")
    return metadata


def input_size(path: str | Path) -> tuple[int, int]:
    """(width, height) the network of a weights file was trained at."""
    text = read_metadata(path).get("input_size", "320x240")
    try:
        width, height = (int(v) for v in text.split("x"))
    except ValueError:
        raise ValueError(f"weights file {path} has the input size {text!r} in its metadata, not WIDTHxHEIGHT "
                         "like 320x240; rewrite it with stow's save_weights") from None
    if width < 1 or height < 1:
        raise ValueError(f"weights file {path} has the input size {text!r} in its metadata; both sides must be positive")
    return width, height


def tracker_settings(path: str | Path) -> TrackerConfig:
    """The tracker settings a weights file was written with; the defaults for a file from before them."""
    text = read_metadata(path).get("tracker")
    if text is None:
        return TrackerConfig()
    try:
        values = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"weights file {path} has tracker settings that are not valid JSON ({e})") from None
    return tracker_config(values, f"weights file {path} has tracker settings this version of stow cannot use")


def saved_model_config(path: str | Path) -> ModelConfig:
    """The model configuration a weights file was trained with (keys it predates take their defaults)."""
    try:
        values = json.loads(read_metadata(path)["model_config"])
    except json.JSONDecodeError as e:
        raise ValueError(f"weights file {path} has a model configuration that is not valid JSON ({e})") from None
    return model_config(values, f"weights file {path} describes a network this version of stow cannot build")


def load_weights(model: torch.nn.Module, path: str | Path) -> torch.nn.Module:
    """Load a weights file into the network it describes (every one of the network's weights must
    be there; the criterion's, which training checkpoints also hold, are left out)."""
    try:
        state = load_file(str(path))
    except Exception as e:  # safetensors' own error types, e.g. on a truncated file
        raise ValueError(f"weights file {path} cannot be read ({e}); is it truncated? write it again") from e
    model_keys = set(model.state_dict())
    missing = model_keys - set(state)
    if missing:
        raise ValueError(f"{path} lacks {len(missing)} weights of its own network, e.g. {sorted(missing)[0]}")
    model.load_state_dict({k: v for k, v in state.items() if k in model_keys}, strict=True)
    return model
