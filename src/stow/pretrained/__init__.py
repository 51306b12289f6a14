"""Weights shipped with stow, trained only on stow's own procedural (MIT) data; see docs/weights.md."""

from __future__ import annotations

from pathlib import Path

TABLETOP_CPU = Path(__file__).with_name("tabletop-cpu.safetensors")


def default_weights() -> Path:
    """The shipped CPU tabletop weights."""
    if not TABLETOP_CPU.is_file():
        raise FileNotFoundError(f"the shipped weights {TABLETOP_CPU} are missing from this installation; pass --weights")
    return TABLETOP_CPU
