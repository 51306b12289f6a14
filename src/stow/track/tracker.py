"""From images to tracks: run the network, turn each frame's object tokens into masks and
associate them frame by frame. `STOWTracker.track` takes a whole sequence; `TrackingSession.step`
takes one snapshot at a time, for a robot that gets a new image after each placement.

Multi-frame attention spans at most `window` frames (a tracker setting, stow.config.TrackerConfig):
the tracker decodes a sequence in consecutive clips of that many frames, the session the most recent frames.
Identities across clips, and across a session's whole history, come from the trajectory bank. So
memory is bounded and a session's cost per step stops growing, whatever the length.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from stow.config import TrackerConfig, check_tracker
from stow.data.images import network_depth, network_rgb
from stow.model.stow import STOW, FrameFeatures
from stow.track.associator import Associator, Token
from stow.track.colour import colour_histograms
from stow.track.readout import mask_probabilities, object_scores
from stow.track.tracks import Track

ENCODE_CHUNK = 4  # frames encoded at once: larger batches leave the cache and gain nothing (docs/benchmarks.md)
FOOTPRINT_STRIDE = 4  # a token's footprint is its mask coarsened this many times each way: 1/16 of the memory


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
    if not isinstance(model, STOW):
        raise ValueError(f"these are {model.cfg.architecture} weights, whose tracks are their video queries: track them "
                         "with their own method (stow track picks it when --method is left out)")


def frame_tokens(layer: dict, t: int, frame_shape: tuple[int, int], delta_score: float,
                 frame: int | None = None, mask_threshold: float = TrackerConfig.mask_threshold,
                 footprints: bool = False, image: np.ndarray | None = None) -> list[Token]:
    """Tokens of frame t of a decoded clip above delta_score, each carrying its mask at the frame's
    own shape (H, W); `frame` is their frame number in the whole sequence (default t).

    Masks are made exclusive as in Mask2Former's instance inference: each pixel goes to the token
    with the highest score x mask probability, if that probability exceeds mask_threshold; a token that keeps
    less than half of its own mask was a duplicate and is dropped. Only the kept tokens' masks are
    resized, and all of them are made exclusive and counted at once. With `footprints`, each token
    also carries one for the associator's overlap term: its exclusive mask averaged over
    FOOTPRINT_STRIDE-pixel squares, cut at a half. With the frame's RGB `image` (uint8, at the
    frame's shape), each also carries the colour histogram of its exclusive mask, for the colour term.
    """
    scores = object_scores(layer["logits"][0, t])
    keep = torch.nonzero(scores > delta_score).flatten()
    if keep.numel() == 0:
        return []
    probs = mask_probabilities(layer["masks"][0, t, keep], frame_shape)
    own = probs > mask_threshold
    winner = first_argmax(probs.mul_(scores[keep, None, None]))
    exclusive = own & (winner == torch.arange(len(keep), device=winner.device)[:, None, None])
    own_area, exclusive_area = own.count_nonzero((1, 2)).tolist(), exclusive.count_nonzero((1, 2)).tolist()
    coarsened = None
    if footprints:
        coarse = tuple(math.ceil(side / FOOTPRINT_STRIDE) for side in frame_shape)
        coarsened = (F.adaptive_avg_pool2d(exclusive.float(), coarse) > 0.5).cpu().numpy()
    colours = None
    if image is not None:  # each pixel's token, -1 where none: the exclusive masks as one map
        owners = torch.where(own.gather(0, winner[None])[0], winner, -1)
        colours = colour_histograms(image, owners, len(keep))
    exclusive, embeddings = exclusive.cpu().numpy(), layer["track"][0, t, keep].float().cpu().numpy()
    frame = t if frame is None else frame
    return [Token(frame=frame, score=float(scores[q]), embedding=embeddings[k], payload=exclusive[k],
                  footprint=None if coarsened is None else coarsened[k],
                  colour=None if colours is None else colours[k])
            for k, q in enumerate(keep.tolist()) if own_area[k] and exclusive_area[k] >= 0.5 * own_area[k]]


def settings_tokens(layer: dict, t: int, image: np.ndarray, frame: int, settings: TrackerConfig) -> list[Token]:
    """frame_tokens of frame t of a decoded clip (frame `frame` of the sequence, RGB `image`) with
    `settings`' thresholds, carrying what its association terms read: footprints for the overlap
    term, colour histograms for the colour term."""
    return frame_tokens(layer, t, image.shape[:2], settings.delta_score, frame, settings.mask_threshold,
                        footprints=settings.overlap_weight > 0, image=image if settings.colour_weight > 0 else None)


def first_argmax(values: torch.Tensor) -> torch.Tensor:
    """values.argmax(0) (the first index of the largest, as argmax breaks ties) by a running
    maximum over the few rows, several times faster than argmax's reduction over a leading dimension."""
    best, index = values[0].clone(), torch.zeros(values.shape[1:], dtype=torch.long, device=values.device)
    for k in range(1, len(values)):
        larger = values[k] > best
        best = torch.where(larger, values[k], best)
        index.masked_fill_(larger, k)
    return index


def encode(model, frames: torch.Tensor) -> FrameFeatures:
    """model.encode over frames [T, C, h, w], ENCODE_CHUNK frames at a time."""
    return FrameFeatures.cat([model.encode(frames[i:i + ENCODE_CHUNK]) for i in range(0, len(frames), ENCODE_CHUNK)])


def clips(length: int, window: int) -> list[tuple[int, int, int]]:
    """(start, stop, first new frame) of each clip that decodes a sequence: consecutive clips of
    `window` frames; a shorter last clip reaches back to `window` frames and reads out only its new ones."""
    return [(max(0, min(start, length - window)), min(start + window, length), start)
            for start in range(0, length, window)]


class STOWTracker:
    """STOW's tracker (a stow.track.tracks.Tracker): segment and track a whole sequence, in clips of at
    most `settings.window` frames, associating each frame's object tokens."""

    name = "stow"  # the tracking rule, as results records name it

    def __init__(self, model, input_size: tuple[int, int], settings: TrackerConfig | None = None):
        settings = settings or TrackerConfig()
        check_stow_network(model)
        check_tracker(settings)
        self.model, self.input_size, self.settings = model.eval(), input_size, settings

    @torch.no_grad()
    def track(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None) -> list[Track]:
        if not images:
            raise ValueError("track() needs at least one frame")
        settings = self.settings
        return associate([settings_tokens(final, index, images[t], t, settings)
                          for t, (final, index) in enumerate(self.decoded_frames(images, depths))], settings)

    @torch.no_grad()
    def decoded_frames(self, images: list[np.ndarray], depths: list[np.ndarray] | None = None):
        """(final decoder layer of its clip, index in that clip) of every frame, in order."""
        for start, stop, first_new in clips(len(images), self.settings.window):
            frames = sequence_input(self.model, images[start:stop], self.input_size,
                                    None if depths is None else depths[start:stop])
            final = self.model.decode(encode(self.model, frames), final_only=True)["layers"][-1]
            yield from ((final, t - start) for t in range(first_new, stop))


def associate(tokens_per_frame: list[list[Token]], settings: TrackerConfig) -> list[Track]:
    """The tracks of one sequence's tokens, associated frame by frame under `settings`."""
    associator = Associator.of(settings)
    for tokens in tokens_per_frame:
        associator.step(tokens)
    return associated_tracks(associator, len(tokens_per_frame))


def associated_tracks(associator: Associator, length: int) -> list[Track]:
    """The associator's trajectories as tracks of a `length`-frame sequence, their tokens' masks in place."""
    tracks = []
    for trajectory in associator.trajectories:
        masks = [None] * length
        for member in trajectory.members:
            masks[member.frame] = member.payload
        tracks.append(Track(id=trajectory.id, score=trajectory.score, masks=masks))
    return tracks


class TrackingSession:
    """Online tracking: `step(image)` after each snapshot returns the objects in it with stable ids.

    Each frame's backbone and pixel-decoder features are computed once and kept for the `window`
    most recent frames; the transformer decoder reruns over those, so the newest frame's queries
    attend to theirs. The trajectory bank keeps every past token's embedding, colour histogram (where
    the colour term is on) and score as it was when its frame was the newest (its mask goes to the
    caller only), for ids over the whole session, and each trajectory's latest footprint.
    """

    def __init__(self, model, input_size: tuple[int, int], settings: TrackerConfig | None = None):
        settings = settings or TrackerConfig()
        check_stow_network(model)
        check_tracker(settings)
        self.model, self.input_size, self.settings = model.eval(), input_size, settings
        self.associator = Associator.of(settings)
        self.features: deque[FrameFeatures] = deque(maxlen=settings.window)
        self.frames_seen = 0
        self.frame_shape: tuple[int, int] | None = None  # (h, w) of the first frame: a track's masks share one shape

    @torch.no_grad()
    def step(self, image: np.ndarray, depth: np.ndarray | None = None) -> list[SeenObject]:
        self.frame_shape = self.frame_shape or image.shape[:2]
        for name, array in (("frame", image), ("depth image", depth)):
            if array is not None and array.shape[:2] != self.frame_shape:
                raise ValueError(f"this {name} is {array.shape[1]}x{array.shape[0]} but the session's first frame is "
                                 f"{self.frame_shape[1]}x{self.frame_shape[0]}; every frame of a sequence must have one size")
        frame = sequence_input(self.model, [image], self.input_size, None if depth is None else [depth])
        self.features.append(self.model.encode(frame))
        final = self.model.decode(list(self.features), final_only=True)["layers"][-1]
        tokens = settings_tokens(final, len(self.features) - 1, image, self.frames_seen, self.settings)
        self.frames_seen += 1
        ids = self.associator.step(tokens)
        seen = [SeenObject(id=i, score=tok.score, mask=tok.payload) for i, tok in zip(ids, tokens)]
        for token in tokens:  # the bank needs no masks, and only each trajectory's latest footprint, which it keeps:
            token.payload = token.footprint = None  # a long session's memory stays bounded
        return seen
