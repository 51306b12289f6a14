"""The one read-out: scores from existence logits, masks at image size cut at the tracker settings'
mask_threshold, which travels in the weights file and which every tracker obeys."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK

from stow.config import TrackerConfig, load_config
from stow.methods import METHODS, build_network, load_tracker
from stow.track.readout import mask_probabilities, object_masks, object_scores
from stow.weights import save_weights


def test_scores_are_object_probabilities_and_masks_are_cut_in_probability_at_the_frame_shape():
    logits = torch.tensor([[2.0, 0.0], [0.0, 0.0], [-1.0, 3.0]])
    expected = torch.tensor([float(1 / (1 + np.exp(-2.0))), 0.5, float(1 / (1 + np.exp(4.0)))])
    assert torch.allclose(object_scores(logits), expected)
    mask_logits = torch.randn(3, 12, 16, generator=torch.Generator().manual_seed(0))
    probabilities = mask_probabilities(mask_logits, (48, 64))
    assert probabilities.shape == (3, 48, 64) and 0 <= probabilities.min() and probabilities.max() <= 1
    assert torch.equal(object_masks(mask_logits, (48, 64), 0.5), probabilities > 0.5)
    assert object_masks(mask_logits, (48, 64), 0.9).sum() < object_masks(mask_logits, (48, 64), 0.5).sum()


@pytest.mark.parametrize("name", ["stow", "minvis", "sift", "vita"])
def test_every_tracker_cuts_its_masks_at_the_weights_mask_threshold(name, tmp_path):
    method = METHODS[name]
    cfg = load_config(None, TINY_NETWORK + list(method.overrides)).model
    torch.manual_seed(0)
    network = build_network(cfg)
    images = [np.random.default_rng(s).integers(0, 255, (48, 64, 3), dtype=np.uint8) for s in range(3)]
    pixels = {}
    for threshold in (0.3, 0.7):
        settings = {**vars(TrackerConfig(delta_score=0.0)), "mask_threshold": threshold}
        weights = save_weights(tmp_path / f"{threshold}.safetensors", network, cfg,
                               info={"input_size": "64x48", "tracker": json.dumps(settings)})
        tracker = load_tracker(weights, method=name)
        assert tracker.settings.mask_threshold == threshold
        pixels[threshold] = sum(int(m.sum()) for t in tracker.track(images) for m in t.masks if m is not None)
    assert pixels[0.3] > pixels[0.7]


def test_a_mask_threshold_outside_zero_to_one_is_refused(tmp_path):
    cfg = load_config(None, TINY_NETWORK).model
    weights = save_weights(tmp_path / "w.safetensors", build_network(cfg), cfg, info={"input_size": "64x48"})
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="tracker.mask_threshold must be a probability from 0 up to 1"):
            load_tracker(weights, mask_threshold=bad)
