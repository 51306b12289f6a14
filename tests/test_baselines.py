"""The MinVIS and SIFT baselines: their association rules on hand-made inputs, SIFT matching on drawn
textures, and both trackers end to end on a tiny untrained network."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK

from stow.baselines.minvis import MinVIS, match_queries, track_scores
from stow.baselines.sift import SiftTracker, assign, count_matches, descriptors, link
from stow.config import TrackerConfig, load_config
from stow.model.stow import STOW
from stow.track.run import results_entries


def textured(height: int, width: int, seed: int) -> np.ndarray:
    """An RGB image of random filled shapes and text: plenty of distinct SIFT keypoints."""
    rng = np.random.default_rng(seed)
    image = np.full((height, width, 3), 128, np.uint8)
    for _ in range(height * width // 200):
        colour = tuple(int(v) for v in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        if rng.random() < 0.5:
            cv2.circle(image, (x, y), int(rng.integers(3, 15)), colour, -1)
        else:
            cv2.rectangle(image, (x, y), (x + int(rng.integers(4, 25)), y + int(rng.integers(4, 25))), colour, -1)
    for k in range(max(1, height * width // 2000)):
        cv2.putText(image, f"STOW{k}", (int(rng.integers(0, max(1, width - 60))), int(rng.integers(15, height))),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    return image


def box(shape: tuple[int, int], top: int, left: int, height: int, width: int) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[top:top + height, left:left + width] = True
    return mask


def tiny_model() -> STOW:
    """A per-frame network, as MinVIS and segment-then-track are trained (FRAME_LOSSES_ONLY)."""
    torch.manual_seed(0)
    cfg = load_config(None, TINY_NETWORK + ["model.multi_frame=false"]).model
    return STOW.from_config(cfg).eval()


def test_minvis_recovers_a_permutation_of_scaled_embeddings():
    rng = np.random.default_rng(0)
    first = rng.normal(size=(8, 16))
    perms = [rng.permutation(8), rng.permutation(8)]
    frames = [first]
    for perm in perms:  # each frame lists the same objects in other slots, at other lengths, slightly moved
        frames.append(frames[-1][perm] * rng.uniform(0.5, 3.0, size=(8, 1)) + rng.normal(scale=0.05, size=(8, 16)))
    order = match_queries(np.stack(frames))
    assert order[0].tolist() == list(range(8))
    assert order[1].tolist() == np.argsort(perms[0]).tolist()
    assert order[2].tolist() == np.argsort(perms[0][perms[1]]).tolist()  # slot of frame-0 object j in frame 2


def test_minvis_matches_to_the_previous_frame_not_the_first():
    # two objects turning 60 degrees a frame: against frame 0, frame 2's slots would look swapped
    angles = np.radians([[0, 180], [60, 240], [120, 300]])
    order = match_queries(np.stack([np.cos(angles), np.sin(angles)], axis=-1))
    assert order.tolist() == [[0, 1], [0, 1], [0, 1]]


def test_minvis_scores_each_query_track_by_its_mean_probability():
    probabilities = np.array([[0.9, 0.1], [0.2, 0.7], [0.8, 0.3]])
    order = np.array([[0, 1], [1, 0], [0, 1]])
    np.testing.assert_allclose(track_scores(probabilities, order), [(0.9 + 0.7 + 0.8) / 3, (0.1 + 0.2 + 0.3) / 3])


def test_sift_hungarian_and_greedy_differ_where_the_best_pair_blocks_two_good_ones():
    counts = np.array([[10, 9],   # tracks x masks
                       [8, 0]])
    assert assign(counts, min_matches=5, rule="greedy").tolist() == [0, -1]
    assert assign(counts, min_matches=5, rule="hungarian").tolist() == [1, 0]


@pytest.mark.parametrize("rule", ["hungarian", "greedy"])
def test_sift_too_few_matches_open_a_new_track(rule):
    counts = np.array([[4, 30, 0],
                       [0, 2, 5]])
    assert assign(counts, min_matches=5, rule=rule).tolist() == [-1, 0, 1]
    assert assign(counts, min_matches=6, rule=rule).tolist() == [-1, 0, -1]
    assert assign(np.zeros((0, 2)), rule=rule).tolist() == [-1, -1]  # the first frame: every mask is new


def test_sift_matches_a_region_to_its_shifted_copy_and_not_to_another_region():
    canvas = textured(180, 220, seed=1)
    a, b = canvas[:120, :160], np.ascontiguousarray(canvas[10:130, 15:175])  # b = a moved 10 up, 15 left
    sift = cv2.SIFT_create()
    gray_a, gray_b = (cv2.cvtColor(np.ascontiguousarray(x), cv2.COLOR_RGB2GRAY) for x in (a, b))
    region = descriptors(sift, gray_a, box((120, 160), 20, 20, 50, 60))
    same = descriptors(sift, gray_b, box((120, 160), 10, 5, 50, 60))
    other = descriptors(sift, gray_b, box((120, 160), 60, 90, 60, 70))  # 25 px clear of the region
    assert len(region) >= 30 and len(other) >= 30
    assert count_matches(region, same) >= 0.8 * len(region)
    assert count_matches(region, other) < 5  # under the tracker's default minimum


def test_sift_link_follows_objects_that_swap_places_and_opens_a_track_for_a_new_one():
    shape = (120, 200)
    patches = [textured(50, 60, seed=s) for s in (2, 3, 4)]
    left, right, middle = box(shape, 10, 10, 50, 60), box(shape, 10, 130, 50, 60), box(shape, 65, 70, 50, 60)

    def frame(placed):
        image = np.full(shape + (3,), 90, np.uint8)
        for patch, where in placed:
            image[where] = patch.reshape(-1, 3)
        return image

    images = [frame([(patches[0], left), (patches[1], right)]),
              frame([(patches[0], right), (patches[1], left)]),
              frame([(patches[0], left), (patches[1], right), (patches[2], middle)])]
    detections = [[(0.9, left), (0.7, right)], [(0.9, left), (0.7, right)],
                  [(0.8, middle), (0.9, left), (0.7, right)]]
    tracks = link(images, detections)
    assert [t.id for t in tracks] == [1, 2, 3]
    first, second, third = tracks
    assert [m is left for m in first.masks] == [True, False, True] and first.masks[1] is right
    assert [m is right for m in second.masks] == [True, False, True] and second.masks[1] is left
    assert third.masks[:2] == [None, None] and third.masks[2] is middle
    assert third.score == pytest.approx(0.8) and first.score == pytest.approx((0.9 + 0.7 + 0.9) / 3)


def test_layers_carry_the_normalised_queries_the_heads_read():
    model = tiny_model()
    with torch.no_grad():
        final = model(torch.rand(1, 2, 3, 48, 64))["layers"][-1]
        assert final["queries"].shape == (1, 2, 8, 32)
        torch.testing.assert_close(model.decoder.heads.existence(final["queries"]), final["logits"])


@pytest.mark.parametrize("make", [lambda m: MinVIS(m, (64, 48), TrackerConfig(delta_score=0.0)),
                                  lambda m: SiftTracker(m, (64, 48), TrackerConfig(delta_score=0.0))],
                         ids=["minvis", "sift"])
def test_baseline_tracks_end_to_end_on_a_tiny_network(make):
    images = [textured(48, 64, seed=s) for s in (5, 6, 7)]
    tracks = make(tiny_model()).track(images)
    assert tracks and [t.id for t in tracks] == list(range(1, len(tracks) + 1))
    for track in tracks:
        assert len(track.masks) == 3 and 0.0 <= track.score <= 1.0
        assert any(m is not None for m in track.masks)
        assert all(m is None or (m.dtype == bool and m.shape == (48, 64) and m.any()) for m in track.masks)
    firsts = [next(t for t, m in enumerate(track.masks) if m is not None) for track in tracks]
    assert firsts == sorted(firsts)  # ids in order of first appearance
    entries = results_entries(tracks, video_id=1)
    assert len(entries) == len(tracks) and all(len(e["segmentations"]) == 3 for e in entries)
