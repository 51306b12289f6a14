"""Colour histograms of a frame's tokens on a real rendered frame: one object's pixels in two frames
agree, two objects of different colours do not, and a little shading moves the histogram little."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stow.data import ytvis
from stow.track.colour import BINS, colour_histograms
from stow.track.run import read_video


def owners(masks: list[np.ndarray]) -> torch.Tensor:
    """The label map of disjoint masks: each pixel's mask, -1 where none."""
    labels = np.full(masks[0].shape, -1)
    for k, mask in enumerate(masks):
        labels[mask] = k
    return torch.from_numpy(labels)


def test_an_object_s_colour_is_its_own_across_frames_and_unlike_its_neighbours(tabletop_dir):
    gt = ytvis.load(tabletop_dir / "annotations.json")
    video = gt["videos"][0]
    images, _ = read_video(tabletop_dir, video)
    objects = [a for a in gt["annotations"] if a["video_id"] == video["id"]]
    pairs = [(t1, t2) for t1 in range(video["length"]) for t2 in range(t1 + 1, video["length"])]
    t1, t2 = max(pairs, key=lambda p: sum(bool(a["segmentations"][p[0]] and a["segmentations"][p[1]]) for a in objects))
    both = [a for a in objects if a["segmentations"][t1] and a["segmentations"][t2]]
    assert len(both) >= 2
    masks = [[ytvis.decode_mask(a["segmentations"][t]).astype(bool) for a in both] for t in (t1, t2)]
    before, after = (colour_histograms(images[t], owners(m), len(both)) for t, m in zip((t1, t2), masks))
    assert before.shape == (len(both), BINS * BINS)
    assert np.allclose(np.linalg.norm(before, axis=1), 1, atol=1e-5)
    same = (before * after).sum(1)  # each object with itself, frames later
    assert same.min() > 0.8
    assert (before @ after.T).argmax(1).tolist() == list(range(len(both)))  # most like itself of all


def test_shading_moves_the_histogram_little_and_a_token_without_pixels_gets_zeros():
    rng = np.random.default_rng(0)
    image = np.zeros((24, 32, 3), np.uint8)
    image[:, :16] = (200, 40, 40)  # red
    image[:, 16:] = (40, 60, 200)  # blue
    darker = (image * 0.85).astype(np.uint8)  # 15% less light
    noisy = np.clip(image + rng.integers(-3, 4, image.shape), 0, 255).astype(np.uint8)
    left, right = np.zeros((24, 32), bool), np.zeros((24, 32), bool)
    left[:, :16], right[:, 16:] = True, True
    labels = owners([left, right])  # a third token, 2, has no pixels
    bright, dark, noise = (colour_histograms(im, labels, 3) for im in (image, darker, noisy))
    assert bright[0] @ bright[1] < 0.05  # red and blue share no chroma
    assert bright[0] @ dark[0] > 0.9 and bright[1] @ dark[1] > 0.9 and bright[0] @ noise[0] > 0.9
    assert not bright[2].any()
    with pytest.raises(ValueError, match="image"):
        colour_histograms(image[:12], labels, 3)
