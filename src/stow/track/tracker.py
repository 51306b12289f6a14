"""From images to tracks: run the network, turn each frame's object tokens into masks and
associate them frame by frame. `Tracker.track` takes a whole sequence (multi-frame attention over
all of it); `TrackingSession.step` takes one snapshot at a time, for a robot that gets a new image
after each placement, and attends over the frames seen so far.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from stow.data.images import network_depth, network_rgb
from stow.track.associator import Associator, Token, check_thresholds


@dataclass
class Track:
    """One object through a sequence: its id (1, 2, ... in order of first appearance), its score
    (mean existence score over the frames it was seen in) and one mask or None per frame."""

    id: int
    score: float
    masks: list = field(default_factory=list)


@dataclass
class SeenObject:
    """An object in the newest snapshot of a session."""

    id: int
    score: float
    mask: np.ndarray


def prepare(images: list[np.ndarray], size: tuple[int, int], depths: list[np.ndarray] | None = None) -> torch.Tensor:
    """Frames [T, C, h, w] for the network: RGB uint8 images resized to `size` (w, h) in [0, 1],
    with depth in metres as a fourth channel when given."""
    out = []
    for k, image in enumerate(images):
        if image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"frame {k} must be an RGB image of shape (H, W, 3), not {image.shape}")
        channels = [network_rgb(image, size)]
        if depths is not None:
            channels.append(network_depth(depths[k], size)[..., None])
        out.append(torch.from_numpy(np.concatenate(channels, axis=2).transpose(2, 0, 1).copy()))
    return torch.stack(out)


def check_depth(model, has_depth: bool) -> None:
    wants_depth = model.cfg.in_channels == 4
    if wants_depth != has_depth:
        raise ValueError("these weights take RGB-D frames: give depth images too (--depth)" if wants_depth
                         else "these weights take RGB frames only: leave out the depth images (--depth)")


def sequence_input(model, images: list[np.ndarray], size: tuple[int, int],
                   depths: list[np.ndarray] | None = None) -> torch.Tensor:
    """One sequence's frames [T, C, h, w] on the model's device, after the checks every tracker makes."""
    if not images:
        raise ValueError("track() needs at least one frame")
    check_depth(model, depths is not None)
    return prepare(images, size, depths).to(next(model.parameters()).device)


def check_stow_network(model) -> None:
    """The trackers built on per-frame tokens need STOW's network, not a video baseline's."""
    if model.cfg.architecture != "stow":
        raise ValueError(f"these are {model.cfg.architecture} weights, whose tracks are their video queries: use "
                         "stow.baselines.video_queries.VideoQueryTracker (stow track picks it by itself)")


def frame_tokens(layer: dict, t: int, image_size: tuple[int, int], delta_score: float) -> list[Token]:
    """Tokens of frame t above delta_score, each carrying its mask at the original image size.

    Masks are made exclusive as in Mask2Former's instance inference: each pixel goes to the token
    with the highest score x mask probability, if that probability exceeds 0.5; a token that keeps
    less than half of its own mask was a duplicate and is dropped.
    """
    scores = layer["logits"][0, t].softmax(-1)[:, 0]
    keep = torch.nonzero(scores > delta_score).flatten()
    if keep.numel() == 0:
        return []
    height, width = image_size
    probs = F.interpolate(layer["masks"][0, t, keep][None].float(), size=(height, width), mode="bilinear",
                          align_corners=False)[0].sigmoid()
    own = probs > 0.5
    winner = (probs * scores[keep, None, None]).argmax(0)
    tokens = []
    for k, q in enumerate(keep.tolist()):
        exclusive = own[k] & (winner == k)
        if own[k].sum() == 0 or exclusive.sum() < 0.5 * own[k].sum():
            continue
        embedding = layer["track"][0, t, q].float().cpu().numpy()
        tokens.append(Token(frame=t, score=float(scores[q]), embedding=embedding, payload=exclusive.cpu().numpy()))
    return tokens


class Tracker:
    """Segment and track a whole sequence at once."""

    def __init__(self, model, input_size: tuple[int, int], delta_score: float = 0.6, delta_match: float = 0.2,
                 similarity: str = "max"):
        check_stow_network(model)
        check_thresholds(delta_score, delta_match)  # before any frame is read
        self.model, self.input_size = model.eval(), input_size
        self.delta_score, self.delta_match, self.similarity = delta_score, delta_match, similarity

    @torch.no_grad()
    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        final = self.model(sequence_input(self.model, images, self.input_size, depths)[None])["layers"][-1]
        associator = Associator(self.delta_score, self.delta_match, self.similarity)
        for t, image in enumerate(images):
            associator.step(frame_tokens(final, t, image.shape[:2], self.delta_score))
        tracks = []
        for trajectory in associator.trajectories:
            masks = [None] * len(images)
            for member in trajectory.members:
                masks[member.frame] = member.payload
            tracks.append(Track(id=trajectory.id, score=trajectory.score, masks=masks))
        return tracks


class TrackingSession:
    """Online tracking: `step(image)` after each snapshot returns the objects in it with stable ids.

    Each frame's backbone and pixel-decoder features are computed once and cached; the transformer
    decoder reruns over all frames seen so far, so multi-frame attention sees the whole history.
    The trajectory bank keeps each past token as it was when its frame was the newest.
    """

    def __init__(self, model, input_size: tuple[int, int], delta_score: float = 0.6, delta_match: float = 0.2,
                 similarity: str = "max"):
        check_stow_network(model)
        self.model, self.input_size, self.delta_score = model.eval(), input_size, delta_score
        self.associator = Associator(delta_score, delta_match, similarity)
        self.features: list = []
        self.frame_size: tuple[int, int] | None = None  # (h, w) of the first frame: a track's masks share one size

    @torch.no_grad()
    def step(self, image: np.ndarray, depth: np.ndarray | None = None) -> list[SeenObject]:
        self.frame_size = self.frame_size or image.shape[:2]
        for name, array in (("frame", image), ("depth image", depth)):
            if array is not None and array.shape[:2] != self.frame_size:
                raise ValueError(f"this {name} is {array.shape[1]}x{array.shape[0]} but the session's first frame is "
                                 f"{self.frame_size[1]}x{self.frame_size[0]}; every frame of a sequence must have one size")
        frame = sequence_input(self.model, [image], self.input_size, None if depth is None else [depth])
        self.features.append(self.model.encode(frame))
        t = len(self.features) - 1
        final = self.model.decode(self.features, batch=1, frames=len(self.features))["layers"][-1]
        tokens = frame_tokens(final, t, image.shape[:2], self.delta_score)
        ids = self.associator.step(tokens)
        return [SeenObject(id=i, score=tok.score, mask=tok.payload) for i, tok in zip(ids, tokens)]
