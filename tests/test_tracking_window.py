"""The multi-frame attention window: the tracker decodes clips of `window` frames, the online
session the `window` most recent frames, and the window travels in the weights' tracker settings."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK, tiny_network, tiny_weights

from stow.config import TrackerConfig, load_config
from stow.data import ytvis
from stow.data.images import read_rgb
from stow.methods import load_tracker, train
from stow.pretrained import shipped_weights
from stow.track.colour import colour_histograms
from stow.track.tracker import STOWTracker, TrackingSession, clips, frame_tokens
from stow.weights import save_weights, tracker_settings


@pytest.fixture(scope="module")
def images(tabletop_dir):
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    return [read_rgb(tabletop_dir / name) for name in video["file_names"]]


def same_masks(a: list, b: list) -> bool:
    """Two frames' masks pair up one to one, each pair the same up to the last bits of batched convolutions."""
    if len(a) != len(b):
        return False
    unmatched = list(b)
    for mask in a:
        match = next((m for m in unmatched if (m & mask).sum() >= 0.98 * (m | mask).sum()), None)
        if match is None:
            return False
        unmatched.remove(match)
    return True


def frame_masks(tracks, t: int) -> list:
    return [track.masks[t] for track in tracks if track.masks[t] is not None]


def test_clips_cover_every_frame_once_and_each_spans_the_window():
    assert clips(15, 8) == [(0, 8, 0), (7, 15, 8)]  # the short last clip reaches back to 8 frames
    assert clips(16, 8) == [(0, 8, 0), (8, 16, 8)]
    assert clips(5, 8) == [(0, 5, 0)]  # a sequence within the window: full-sequence attention
    for length in range(1, 20):
        layout = clips(length, 4)
        assert [t for _, stop, new in layout for t in range(new, stop)] == list(range(length))
        assert all(stop - start == min(4, length) for start, stop, _ in layout)


def test_tracker_frames_see_only_their_clip(images):
    """With a window of 3, the first three frames' masks do not depend on the frames after them."""
    model = tiny_network()
    windowed = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0, window=3)).track(images)
    alone = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0, window=3)).track(images[:3])
    whole = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0, window=len(images))).track(images)
    assert all(same_masks(frame_masks(windowed, t), frame_masks(alone, t)) for t in range(3))
    assert not all(same_masks(frame_masks(windowed, t), frame_masks(whole, t)) for t in range(3))


def test_the_colour_term_reads_each_frame_s_image_and_leaves_its_masks(images):
    model = tiny_network()
    plain = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0)).track(images)
    coloured = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0, colour_weight=1.0)).track(images)
    assert all(same_masks(frame_masks(plain, t), frame_masks(coloured, t)) for t in range(len(images)))
    shipped = load_tracker(shipped_weights("tabletop"))  # a trained network: many tokens a frame
    tokens = [frame_tokens(final, index, images[t].shape[:2], shipped.settings.delta_score, image=images[t])
              for t, (final, index) in enumerate(shipped.decoded_frames(images))]
    assert max(len(frame) for frame in tokens) >= 3
    for t, frame in enumerate(tokens):  # each token's colour, from the frame's one label map, is its own mask's alone
        for token in frame:
            alone = colour_histograms(images[t], torch.where(torch.from_numpy(token.payload), 0, -1), 1)[0]
            assert np.allclose(token.colour, alone, atol=1e-6)


def test_session_attends_to_the_most_recent_frames_and_keeps_no_masks(images):
    """Step t of a session with window 3 segments frame t as the tracker does on frames t-2..t alone."""
    model = tiny_network()
    session = TrackingSession(model, (64, 48), TrackerConfig(delta_score=0.0, window=3, overlap_weight=0.5,
                                                            colour_weight=0.5))
    for t, image in enumerate(images):
        seen = [obj.mask for obj in session.step(image)]
        recent = STOWTracker(model, (64, 48), TrackerConfig(delta_score=0.0, window=3))
        recent = recent.track(images[max(0, t - 2):t + 1])
        assert same_masks(seen, frame_masks(recent, min(t, 2))), f"frame {t}"
        assert len(session.features) == min(t + 1, 3)
    members = [m for trajectory in session.associator.trajectories for m in trajectory.members]
    assert members and all(m.payload is None and m.footprint is None for m in members)  # a long session's bank
    coarse = tuple(math.ceil(side / 4) for side in images[0].shape[:2])
    assert all(t.footprint.shape == coarse for t in session.associator.trajectories)  # and one footprint each
    assert all(m.colour.shape == (64,) for m in members)  # colours stay: the colour term compares them all


def test_the_window_travels_in_the_weights(tmp_path, tabletop_dir):
    model = tiny_network()
    path = save_weights(tmp_path / "w.safetensors", model, model.cfg,
                        info={"input_size": "64x48", "tracker": json.dumps({"window": 3})})
    assert load_tracker(path).settings.window == 3
    assert load_tracker(path, window=5).settings.window == 5  # an explicit option wins
    assert tracker_settings(tiny_weights(tmp_path / "old.safetensors")) == TrackerConfig()  # a file from before
    for text, error in (("{", "not valid JSON"), ('{"window": 0}', "at least 1 frame"),
                        ('{"span": 3}', "unknown config key tracker.span")):
        save_weights(tmp_path / "bad.safetensors", model, model.cfg, info={"tracker": text})
        with pytest.raises(ValueError, match=error):
            load_tracker(tmp_path / "bad.safetensors")
    cfg = load_config(None, TINY_NETWORK + ["train.size=[64,48]", "train.frames=2", "loss.num_points=64",
                                            f"train.data={tabletop_dir}", f"train.out={tmp_path / 'run'}",
                                            "train.iterations=1", "tracker.window=6"])
    assert tracker_settings(train(cfg, progress=False)).window == 6
