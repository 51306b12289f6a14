"""The video-query baselines (Mask2Former-video, VITA): clip-level outputs whose frames see each
other, the clip matcher and losses on hand-made tracks, the read-out into tracks, real training
steps on tiny generated data, and weights files that rebuild the right network."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import TINY_NETWORK

from stow.baselines.minvis import MinVIS
from stow.baselines.video_queries import VideoQueryTracker, query_tracks
from stow.config import LossConfig, load_config
from stow.data import ytvis
from stow.data.images import read_rgb
from stow.model import VITA, Mask2FormerVideo
from stow.methods import build_network, load_network, load_tracker, train
from stow.model.decoder import attention_mask
from stow.track.tracker import STOWTracker
from stow.train.video_losses import VideoCriterion, clip_targets

CLASSES = {"mask2former_video": Mask2FormerVideo, "vita": VITA}

TINY = TINY_NETWORK + ["model.multi_frame=false", "model.object_enc_layers=1", "model.object_dec_layers=3"]


def tiny(architecture: str):
    torch.manual_seed(0)
    return build_network(load_config(None, TINY + [f"model.architecture={architecture}"]).model).eval()


@pytest.mark.parametrize("architecture", sorted(CLASSES))
def test_video_queries_span_the_clip_and_its_frames_see_each_other(architecture):
    model = tiny(architecture)
    assert isinstance(model, CLASSES[architecture])
    frames = torch.rand(2, 3, 3, 64, 48)
    with torch.no_grad():
        out = model(frames)
        final = out["video_layers"][-1]
        assert final["logits"].shape == (2, 8, 2)  # one score per video query, not per frame
        assert final["masks"].shape == (2, 3, 8, 16, 12)
        assert len(out["video_layers"]) == (3 if architecture == "mask2former_video" else 4)  # + the queries' own
        changed = frames.clone()
        changed[0, 2] = torch.rand(3, 64, 48)  # only the last frame of the first clip
        again = model(changed)["video_layers"][-1]
    assert not torch.allclose(again["masks"][0, 0], final["masks"][0, 0])  # frame 0 depends on frame 2
    assert torch.allclose(again["masks"][1], final["masks"][1], atol=1e-5)  # clips stay apart
    if architecture == "vita":
        assert out["layers"][-1]["logits"].shape == (2, 3, 8, 2)  # the frame decoder's own predictions


def test_clip_attention_keys_run_frame_by_frame_then_row_by_row():
    logits = torch.full((1, 2, 2, 2, 3), -10.0)  # B, T, Q, h, w
    logits[0, 1, 0, 0, 2] = 10.0  # query 0 sees frame 1, row 0, column 2 only
    blocked = attention_mask(logits, (2, 3), nheads=2)
    assert blocked.shape == (2, 2, 12)  # B * heads, Q, T * h * w
    assert (~blocked[:, 0]).nonzero()[:, 1].tolist() == [1 * 6 + 0 * 3 + 2] * 2
    assert not blocked[:, 1].any()  # query 1's mask is empty everywhere: it sees the whole clip


def target(masks, ids):
    return {"masks": torch.as_tensor(np.array(masks), dtype=torch.bool), "ids": torch.tensor(ids)}


def test_clip_targets_join_an_object_through_the_clip_with_empty_frames_where_absent():
    a, b = np.zeros((2, 4, 4), bool), np.zeros((1, 4, 4), bool)
    a[0, 0, 0] = a[1, 3, 3] = b[0, 1, 1] = True
    tracks = clip_targets([target(a, [7, 3]), target(b, [7])], torch.device("cpu"))
    assert tracks.shape == (2, 2, 4, 4)  # ids 3 and 7, sorted
    assert tracks[0, 0, 3, 3] and not tracks[0, 1].any()  # id 3 is absent from frame 1
    assert tracks[1, 0, 0, 0] and tracks[1, 1, 1, 1] and tracks[1].sum() == 2


def test_clip_matcher_pairs_queries_with_whole_tracks_and_perfect_predictions_cost_little():
    # two objects over two frames; query 2 predicts object 1's track, query 0 object 0's, query 1 nothing
    gt = np.zeros((2, 2, 32, 32), bool)
    gt[0, :, :16, :16] = True
    gt[1, 0, 16:, 16:] = True
    gt[1, 1, :16, 16:] = True  # object 1 moves between the frames
    targets = [[target(gt[:, t], [10, 11]) for t in range(2)]]
    masks = torch.full((1, 2, 3, 32, 32), -20.0)
    masks[0, :, 0][torch.as_tensor(gt[0])] = 20.0
    masks[0, :, 2][torch.as_tensor(gt[1])] = 20.0
    logits = torch.tensor([[[9.0, -9.0], [-9.0, 9.0], [9.0, -9.0]]])
    criterion = VideoCriterion(LossConfig(num_points=1024, importance_sample_ratio=0.0))  # uniform points
    perfect = criterion({"video_layers": [None, {"logits": logits, "masks": masks}]}, targets)
    queries, rows = criterion.matcher.match(logits[0], masks[0].transpose(0, 1), clip_targets(targets[0], torch.device("cpu")))
    assert queries.tolist() == [0, 2] and rows.tolist() == [0, 1]
    assert perfect["class"] < 1e-3 and perfect["dice"] < 0.02 and perfect["mask"] < 0.5  # BCE of blurred edges
    # the same query for object 1 in frame 0 but another in frame 1 is no track: the best one-query match is worse
    swapped = masks.clone()
    swapped[0, 1, 2], swapped[0, 1, 1] = masks[0, 1, 1], masks[0, 1, 2]
    worse = criterion({"video_layers": [None, {"logits": logits, "masks": swapped}]}, targets)
    assert worse["dice"] > 0.2 and worse["mask"] > 2 * perfect["mask"]


def test_class_loss_weighs_unmatched_queries_as_no_object():
    gt = np.zeros((1, 8, 8), bool)
    gt[0, :4] = True
    targets = [[target(gt, [1])]]
    masks = torch.full((1, 1, 2, 8, 8), -20.0)
    masks[0, 0, 0, :4] = 20.0
    logits = torch.tensor([[[1.0, 0.0], [0.5, 0.0]]])  # query 0 matched; query 1 should say no-object
    losses = VideoCriterion(LossConfig(num_points=256))({"video_layers": [None, {"logits": logits, "masks": masks}]},
                                                        targets)
    ce_object = -torch.log_softmax(torch.tensor([1.0, 0.0]), 0)[0]
    ce_none = -torch.log_softmax(torch.tensor([0.5, 0.0]), 0)[1]
    assert torch.isclose(losses["class"], (ce_object + 0.1 * ce_none) / 1.1)


def test_query_tracks_keep_each_query_as_one_track_numbered_by_first_appearance():
    masks = np.zeros((3, 3, 4, 4), bool)  # frames x queries x H x W
    masks[1, 0, 0, 0] = masks[2, 0, 1, 1] = True  # query 0 appears in frame 1
    masks[0, 2, 2, 2] = True  # query 2 in frame 0 only; query 1 never
    tracks = query_tracks(np.array([0.9, 0.8, 0.3]), list(masks))
    assert [(t.id, t.score) for t in tracks] == [(1, pytest.approx(0.3)), (2, pytest.approx(0.9))]
    assert tracks[0].masks[1] is None and tracks[0].masks[0][2, 2]
    assert tracks[1].masks[0] is None and tracks[1].masks[2][1, 1] and not tracks[1].masks[2][0, 0]


@pytest.mark.parametrize("architecture", ["mask2former_video", "vita"])
def test_training_lowers_the_video_loss_and_the_weights_rebuild_the_network(architecture, tabletop_dir, tmp_path):
    cfg = load_config(None, TINY + [
        f"model.architecture={architecture}", "loss.num_points=256", "loss.contrastive_weight=0",
        "loss.softmax_weight=0", "train.size=[64,48]", "train.frames=3", "train.log_every=1", "train.iterations=40",
        "train.warmup_iters=1", "train.lr=1e-3", "train.colour_jitter=0", "train.rotation_degrees=0",
        f"train.data={tabletop_dir}", f"train.out={tmp_path / 'run'}"])
    weights = train(cfg, progress=False)
    rows = (tmp_path / "run" / "log.csv").read_text().splitlines()
    header = rows[0].split(",")
    values = [dict(zip(header, map(float, r.split(",")))) for r in rows[1:]]
    for term in ("mask", "dice", "total"):
        assert np.mean([v[term] for v in values[-5:]]) < np.mean([v[term] for v in values[:5]]), term
    model = load_network(weights)
    assert model.cfg.architecture == architecture and isinstance(model, CLASSES[architecture])
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    images = [read_rgb(tabletop_dir / name) for name in video["file_names"]]  # longer than the clips trained on
    tracker = load_tracker(weights)  # picks the video-query read-out from the weights
    assert isinstance(tracker, VideoQueryTracker)
    tracks = tracker.track(images)
    assert tracks and all(len(t.masks) == len(images) for t in tracks)
    for frame_tracker in (STOWTracker, MinVIS):  # these read per-frame tokens of STOW's network
        with pytest.raises(ValueError, match=f"{architecture} weights"):
            frame_tracker(model, (64, 48))


def test_video_query_tracker_refuses_frame_level_weights():
    with pytest.raises(ValueError, match="video queries"):
        VideoQueryTracker(tiny("stow"), (64, 48))
