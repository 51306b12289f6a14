"""ONNX export of a STOW network, for ONNX Runtime and other runtimes without PyTorch.

The exported graph is what the trackers run on one clip: frames [T, C, H, W] (RGB in [0, 1],
then depth in metres for RGB-D weights, already resized to the weights' input size) in, the final
layer's predictions for those T frames out, with multi-frame attention over all of them; T is
free. The weights' input size, network configuration and tracker settings travel in the file's
metadata (`input_size`, `model_config`, `tracker`), so a runtime needs nothing else to cut a
sequence into clips of `window` frames, as `STOWTracker` does, and read out masks and tokens.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import torch
from torch import Tensor, nn

from stow.fileio import atomic_write
from stow.methods import load_network
from stow.model.stow import STOW
from stow.weights import input_size, tracker_settings

OUTPUTS = ("logits", "masks", "track")  # [T, Q, 2] existence logits (0 = object); [T, Q, H/4, W/4] mask logits; [T, Q, D] unit embeddings
OPSET = 17


class ClipNetwork(nn.Module):
    """A STOW network over the frames of one clip: [T, C, H, W] -> the final layer's logits, masks, track."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, frames: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        features = self.model.encode(frames)
        final = self.model.decode(features, batch=1, frames=frames.shape[0], final_only=True)["layers"][-1]
        return tuple(final[name][0] for name in OUTPUTS)


def export_onnx(weights: str | Path, out: str | Path, example_frames: int = 2) -> Path:
    """Write the ONNX graph of a weights file's network (a STOW network) to `out`, atomically."""
    import onnx

    model = load_network(weights)
    if not isinstance(model, STOW):
        raise ValueError(f"{weights} holds a {model.cfg.architecture} network; stow export writes STOW networks only")
    width, height = input_size(weights)
    example = torch.rand(example_frames, model.cfg.in_channels, height, width)

    def write(tmp: Path) -> None:
        with torch.no_grad(), warnings.catch_warnings():
            # the tracer warns of values it keeps as constants: sizes fixed by the input size, which the graph is for
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            torch.onnx.export(ClipNetwork(model), (example,), str(tmp), dynamo=False, opset_version=OPSET,
                              input_names=["frames"], output_names=list(OUTPUTS),
                              dynamic_axes={"frames": {0: "frames"}, **{name: {0: "frames"} for name in OUTPUTS}})
        graph = onnx.load(str(tmp))
        metadata = {"format": "stow-onnx/1", "input_size": f"{width}x{height}",
                    "model_config": json.dumps(dataclasses.asdict(model.cfg)),
                    "tracker": json.dumps(dataclasses.asdict(tracker_settings(weights)))}
        onnx.helper.set_model_props(graph, metadata)
        onnx.save(graph, str(tmp))

    return atomic_write(out, write)
