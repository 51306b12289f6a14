"""Trackers of the paper's baselines. Two run the STOW network one frame at a time: MinVIS
(minvis.py) and segment-then-track with SIFT (sift.py, standing in for UCN + SIFT). The video-query
networks Mask2Former-video and VITA (stow.model) are read out by video_queries.py. All return
stow.track.tracks.Track lists: each is a stow.track.tracks.Tracker, run as STOWTracker is.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from stow.track.tracker import sequence_input


@torch.no_grad()
def segment_frames(model, images: list[np.ndarray], input_size: tuple[int, int],
                   depths: list[np.ndarray] | None = None) -> dict[str, Tensor]:
    """The network's final layer with every frame decoded alone (a batch of one-frame sequences),
    so no frame sees another whatever the weights; laid out [1, T, ...] like STOWTracker's."""
    frames = sequence_input(model, images, input_size, depths)
    final = model.eval().decode(model.encode(frames), batch=len(images), frames=1)["layers"][-1]
    return {k: v.transpose(0, 1) for k, v in final.items()}
