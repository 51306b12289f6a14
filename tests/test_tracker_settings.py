"""The association thresholds, similarity rule and overlap weight travel in a weights file's tracker
settings, benchmarks/tune_tracker.py chooses them on a validation set and writes them there, and
benchmarks/association_oracle.py's oracle associates perfect tokens perfectly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK, benchmark_script, tiny_network, tiny_weights
from safetensors.torch import load_file

from stow.baselines.minvis import MinVIS
from stow.baselines.sift import SiftTracker
from stow.baselines.video_queries import VideoQueryTracker
from stow.config import TrackerConfig, load_config
from stow.data import ytvis
from stow.eval.inputs import load_inputs
from stow.eval.vis_ap import ap_figures, match_tracks
from stow.methods import METHODS, build_network, load_tracker
from stow.track.associator import Token
from stow.track.run import results_entries
from stow.track.tracker import STOWTracker, TrackingSession
from stow.weights import save_weights

TINY_VIDEO = TINY_NETWORK + list(METHODS["vita"].overrides) + ["model.object_enc_layers=1", "model.object_dec_layers=1"]


def test_thresholds_and_similarity_travel_in_the_weights(tmp_path):
    model = tiny_network()
    settings = {"window": 4, "delta_score": 0.35, "delta_match": 0.45, "similarity": "mean", "overlap_weight": 0.3,
                "colour_weight": 0.8}
    path = save_weights(tmp_path / "w.safetensors", model, model.cfg,
                        info={"input_size": "64x48", "tracker": json.dumps(settings)})
    tracker = load_tracker(path)
    assert (tracker.settings.window, tracker.settings.delta_score, tracker.settings.delta_match,
            tracker.settings.similarity, tracker.settings.overlap_weight, tracker.settings.colour_weight) == (
        4, 0.35, 0.45, "mean", 0.3, 0.8)
    assert load_tracker(path, delta_score=0.7).settings.delta_score == 0.7  # an explicit option wins
    assert load_tracker(path, delta_score=0.7).settings.delta_match == 0.45  # and leaves the others as saved
    old = load_tracker(tiny_weights(tmp_path / "old.safetensors"))  # a file from before the settings: the paper's
    assert (old.settings.delta_score, old.settings.delta_match, old.settings.similarity,
            old.settings.overlap_weight, old.settings.colour_weight) == (0.6, 0.2, "max", 0.0, 0.0)
    for text, error in (('{"delta_score": NaN}', "finite number"), ('{"similarity": "median"}', "'max' \\(the paper\\)"),
                        ('{"overlap_weight": -1}', "at least 0"), ('{"colour_weight": -0.5}', "colour_weight")):
        save_weights(tmp_path / "bad.safetensors", model, model.cfg, info={"tracker": text})
        with pytest.raises(ValueError, match=error):
            load_tracker(tmp_path / "bad.safetensors")


def test_tune_tracker_scores_every_setting_and_writes_the_chosen_one(tmp_path, tabletop_dir):
    script = benchmark_script("tune_tracker")
    weights = tiny_weights(tmp_path / "w.safetensors")
    figures = script.sweep(weights, tabletop_dir, scores=[0.0, 0.5], matches=[0.2, 0.9, 1.2], similarities=["max", "mean"],
                           overlaps=[0.0, 0.5], colours=[0.0, 1.0])
    # all but delta_match 1.2 without either term, which no token reaches (its similarity is at most 1)
    assert set(figures) == {(s, m, rule, w, c) for s in (0.0, 0.5) for m in (0.2, 0.9, 1.2) for rule in ("max", "mean")
                            for w in (0.0, 0.5) for c in (0.0, 1.0) if m < 1 + w + c}
    assert all(0 <= f["AP50"] <= 1 for f in figures.values())
    out = tmp_path / "tuned.safetensors"
    script.write_settings(weights, out, (0.5, 0.9, "mean", 0.5, 1.0), chosen_on="val-set")
    tracker = load_tracker(out)
    assert (tracker.settings.delta_score, tracker.settings.delta_match, tracker.settings.similarity,
            tracker.settings.overlap_weight, tracker.settings.colour_weight) == (0.5, 0.9, "mean", 0.5, 1.0)
    before, after = load_file(str(weights)), load_file(str(out))
    assert before.keys() == after.keys() and all(torch.equal(before[k], after[k]) for k in before)


@pytest.mark.parametrize("bad, error", [({"mask_threshold": 1.5}, "tracker.mask_threshold must be a probability"),
                                        ({"similarity": "median"}, "tracker.similarity must be 'max'"),
                                        ({"overlap_weight": float("nan")}, "tracker.overlap_weight must be a finite"),
                                        ({"colour_weight": float("inf")}, "tracker.colour_weight must be a finite"),
                                        ({"delta_score": float("nan")}, "tracker.delta_score must be a finite number"),
                                        ({"delta_match": 1.0}, "tracker.delta_match 1 can never be met"),
                                        ({"window": 2.5}, "tracker.window must be a whole number")])
def test_trackers_built_in_code_check_their_settings_as_a_file_s_are(bad, error):
    """The one check (stow.config.check_tracker) of the config loader and the weights reader runs in
    every tracker's constructor too, so no tracker starts on settings no file could hold."""
    settings = TrackerConfig(**bad)
    stow, video = tiny_network(), build_network(load_config(None, TINY_VIDEO).model)
    for tracker, network in ((STOWTracker, stow), (TrackingSession, stow), (MinVIS, stow), (SiftTracker, stow),
                             (VideoQueryTracker, video)):
        with pytest.raises(ValueError, match=error):
            tracker(network, (64, 48), settings)


def test_the_association_oracle_links_each_object_s_tokens_whatever_their_embeddings(tabletop_dir):
    """Tokens cut from the ground truth, each with a random embedding: the oracle puts every object's tokens on
    one trajectory, which scores video AP50 1.0."""
    script = benchmark_script("association_oracle")
    gt = ytvis.load(tabletop_dir / "annotations.json")
    rng = np.random.default_rng(0)
    oracle = []
    for video in gt["videos"]:
        truth = script.truth_masks(gt, video["id"])
        tokens = [[Token(frame=t, score=0.9, embedding=unit_vector(rng), payload=masks[t])
                   for masks in truth.values() if masks[t] is not None] for t in range(video["length"])]
        oracle += results_entries(script.oracle_tracks(tokens, truth), video["id"])
    assert ap_figures(match_tracks(load_inputs(gt, oracle)))["AP50"] == 1.0


def unit_vector(rng) -> np.ndarray:
    v = rng.normal(size=16)
    return v / np.linalg.norm(v)
