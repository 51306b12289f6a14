"""The inference speed-ups keep the tracker's output: the weighted-gather sampler computes what
grid_sample does, and the shipped weights give the masks and ids of the plain computation (the
training forward, whole-sequence attention, each token's mask made exclusive and coarsened one at a time)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from stow.data import ytvis
from stow.data.images import read_rgb
from stow.model.msdeform_attn import ms_deform_attn_gather, ms_deform_attn_sample
from stow.pretrained import shipped_weights
from stow.track.associator import Associator, Token
from stow.track.colour import colour_histograms
from stow.methods import load_tracker
from stow.track.tracker import prepare


def test_gather_sampler_matches_grid_sample_inside_and_outside_the_maps():
    torch.manual_seed(0)
    sizes = [(3, 5), (6, 10), (12, 20)]
    shapes = torch.tensor(sizes)
    starts = torch.tensor([0] + [h * w for h, w in sizes[:-1]]).cumsum(0)
    value = torch.randn(2, sum(h * w for h, w in sizes), 4, 8)
    locations = torch.rand(2, 7, 4, 3, 4, 2) * 1.6 - 0.3  # a fifth of the samples fall outside the map
    locations[0, 0, 0, :, 0] = torch.tensor([[0.0, 1.0], [1.0, 0.0], [5.0, -7.0]])  # edges and far away
    weights = torch.rand(2, 7, 4, 3, 4).softmax(-1)
    expected = ms_deform_attn_sample(value, shapes, starts, locations, weights)
    assert torch.allclose(ms_deform_attn_gather(value, shapes, starts, locations, weights), expected, atol=1e-5)


def plain_tokens(layer: dict, t: int, image: np.ndarray, delta_score: float) -> list[Token]:
    """Mask2Former's instance inference token by token: each pixel to the kept token with the highest
    score x mask probability above 0.5; a token keeping less than half of its mask is dropped. Each
    token's colour histogram is counted from its own mask alone."""
    frame_shape = image.shape[:2]
    scores = layer["logits"][0, t].softmax(-1)[:, 0]
    keep = torch.nonzero(scores > delta_score).flatten()
    if keep.numel() == 0:
        return []
    probs = F.interpolate(layer["masks"][0, t, keep][None], size=frame_shape, mode="bilinear",
                          align_corners=False)[0].sigmoid()
    winner = (probs * scores[keep, None, None]).argmax(0)
    tokens = []
    h, w = frame_shape
    for k, q in enumerate(keep.tolist()):
        own = probs[k] > 0.5
        exclusive = own & (winner == k)
        if own.sum() > 0 and exclusive.sum() >= 0.5 * own.sum():
            footprint = exclusive.float().reshape(h // 4, 4, w // 4, 4).mean((1, 3)) > 0.5  # 4x4 squares
            colour = colour_histograms(image, torch.where(exclusive, 0, -1), 1)[0]
            tokens.append(Token(t, float(scores[q]), layer["track"][0, t, q].numpy(), exclusive.numpy(),
                                footprint.numpy(), colour))
    return tokens


def test_shipped_weights_track_as_the_plain_computation_does(tabletop_dir):
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][1]
    images = [read_rgb(tabletop_dir / name) for name in video["file_names"]]
    tracker = load_tracker(shipped_weights("tabletop"), window=len(images))
    with torch.enable_grad():  # the training forward: grid_sample, every layer's full-size masks
        final = tracker.model(prepare(images, tracker.input_size)[None])["layers"][-1]
    final = {k: v.detach() for k, v in final.items()}
    associator = Associator.of(tracker.settings)
    for t, image in enumerate(images):
        associator.step(plain_tokens(final, t, image, tracker.settings.delta_score))
    expected = {(trajectory.id, m.frame): m.payload for trajectory in associator.trajectories for m in trajectory.members}
    got = {(track.id, t): mask for track in tracker.track(images) for t, mask in enumerate(track.masks)
           if mask is not None}
    assert len(expected) >= 2 * len(images) and got.keys() == expected.keys()  # the same ids in the same frames
    for key, mask in expected.items():
        assert (mask & got[key]).sum() >= 0.99 * (mask | got[key]).sum(), key
