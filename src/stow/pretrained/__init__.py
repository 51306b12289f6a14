"""Weights shipped with stow, trained only on stow's own procedural (MIT) data; see docs/weights.md.

A registry maps each (scene, RGB or RGB-D) to the file in this folder that serves it, so one file
may serve several keys. `shipped()` says which listed files this installation holds.
"""

from __future__ import annotations

from pathlib import Path

FOLDER = Path(__file__).parent

FILES = {  # (scene, depth) -> file name in FOLDER
    ("tabletop", False): "tabletop-rgb.safetensors",
    ("tabletop", True): "tabletop-rgbd.safetensors",
    ("shelf", False): "shelf-rgb.safetensors",
    ("shelf", True): "shelf-rgbd.safetensors",
}

# The lowest video AP50 each shipped file may score in tests/test_pretrained.py (two fresh
# 6-frame sequences of its scene), set well under its measured figure; a new file needs a line.
MIN_VIDEO_AP50 = {  # measured on the 200 realistic test sequences of docs/results.md (15 frames tabletop, 5 shelf)
    "tabletop-rgb.safetensors": 0.25,  # measured 0.850
    "tabletop-rgbd.safetensors": 0.25,  # measured 0.873
    "shelf-rgb.safetensors": 0.3,  # measured 0.892
    "shelf-rgbd.safetensors": 0.3,  # measured 0.892
}


def describe(scene: str, depth: bool) -> str:
    return f"{scene} {'RGB-D' if depth else 'RGB'}"


def shipped() -> dict[tuple[str, bool], Path]:
    """The registry's keys whose file is present in this installation, with its path."""
    return {key: FOLDER / name for key, name in FILES.items() if (FOLDER / name).is_file()}


def shipped_weights(scene: str = "tabletop", depth: bool = False) -> Path:
    """The shipped weights file for a scene, RGB or RGB-D."""
    if (scene, depth) not in FILES:
        raise ValueError(f"no scene {scene!r} in the shipped-weights registry; use one of "
                         f"{sorted({s for s, _ in FILES})}")
    path = FOLDER / FILES[scene, depth]
    if not path.is_file():
        present = ", ".join(describe(*key) for key in shipped()) or "none"
        raise FileNotFoundError(f"no shipped {describe(scene, depth)} weights in this installation "
                                f"(shipped: {present}); pass --weights")
    return path


def weights_for_data(scene: str, has_depth: bool) -> Path:
    """RGB-D weights when the data has depth and they are shipped for the scene, RGB otherwise."""
    return shipped_weights(scene, depth=has_depth and (scene, True) in shipped())
