"""Point sampling, Hungarian matching and STOW's loss terms against small cases computed by hand."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from stow.config import LossConfig
from stow.train.losses import STOWCriterion, contrastive_loss
from stow.train.matcher import HungarianMatcher
from stow.train.points import point_sample, uncertain_points
from conftest import tiny_network

STRENGTH = 10.0  # mask logit magnitude of a confident prediction


def _logits(masks: torch.Tensor) -> torch.Tensor:
    """Confident mask logits of binary masks."""
    return STRENGTH * (2.0 * masks.float() - 1.0)


def _region(rows, cols, size=(4, 4)) -> torch.Tensor:
    mask = torch.zeros(size, dtype=torch.bool)
    mask[rows, cols] = True
    return mask


def _upsample(masks: torch.Tensor, factor: int = 2) -> torch.Tensor:
    """Ground truth at `factor` times the prediction's resolution."""
    return masks.repeat_interleave(factor, -2).repeat_interleave(factor, -1)


def _unit(*degrees: float) -> torch.Tensor:
    rad = torch.tensor(degrees, dtype=torch.float64).deg2rad()
    return torch.stack([rad.cos(), rad.sin()], -1).float()


def _outputs(logits, masks, track, supervised: int = 1) -> dict:
    """layers[0] is garbage on purpose: it must not be supervised; the others share one prediction."""
    layer = {"logits": logits, "masks": masks, "track": track}
    junk = {k: torch.randn_like(v) for k, v in layer.items()}
    return {"layers": [junk] + [layer] * supervised}


def test_point_sample_reads_pixel_centres_and_interpolates():
    maps = torch.tensor([[[1.0, 3.0], [5.0, 7.0]]])  # [1, 2, 2]
    coords = torch.tensor([[[0.25, 0.25], [0.75, 0.25], [0.25, 0.75], [0.5, 0.25], [0.0, 0.0]]])
    assert torch.allclose(point_sample(maps, coords), torch.tensor([[1.0, 3.0, 5.0, 2.0, 1.0]]))
    channels = point_sample(torch.stack([maps, 2 * maps], 1), coords)
    assert channels.shape == (1, 2, 5) and torch.allclose(channels[:, 1], 2 * channels[:, 0])
    assert torch.allclose(point_sample(maps > 4, coords), torch.tensor([[0.0, 0.0, 1.0, 0.0, 0.0]]))


def test_uncertain_points_concentrate_on_the_uncertain_region():
    logits = torch.full((1, 16, 16), STRENGTH)
    logits[:, :, :8] = 0.0  # left half: maximally uncertain
    g = torch.Generator().manual_seed(0)
    coords = uncertain_points(logits, 100, 3.0, 0.75, generator=g)
    assert coords.shape == (1, 100, 2) and coords.min() >= 0 and coords.max() <= 1
    assert (coords[0, :75, 0] <= 7.5 / 16).all()  # every importance point sees a zero logit
    assert (coords[0, 75:, 0] > 0.5).any()  # the uniform rest also covers the confident half
    again = uncertain_points(logits, 100, 3.0, 0.75, generator=torch.Generator().manual_seed(0))
    assert torch.equal(coords, again)


def test_batched_matching_equals_matching_each_item_alone():
    torch.manual_seed(0)
    logits, masks = torch.randn(3, 6, 2), torch.randn(3, 6, 8, 8)
    gt = [torch.rand(4, 16, 16) > 0.5, torch.zeros(0, 16, 16, dtype=torch.bool), torch.rand(2, 16, 16) > 0.5]
    matcher = HungarianMatcher(num_points=64)
    batched = matcher.match_batch(logits, masks, gt, generator=torch.Generator().manual_seed(3))
    g = torch.Generator().manual_seed(3)  # items without objects draw no points, so the streams line up
    alone = [matcher.match(logits[i], masks[i], gt[i], generator=g) for i in range(3)]
    assert [(q.tolist(), r.tolist()) for q, r in batched] == [(q.tolist(), r.tolist()) for q, r in alone]
    assert len(batched[0][0]) == 4 and len(batched[1][0]) == 0 and len(batched[2][0]) == 2


def test_matcher_recovers_a_permutation_and_rejects_distractors():
    gt = torch.stack([
        _region(slice(0, 4), slice(0, 4), (8, 8)),
        _region(slice(0, 4), slice(4, 8), (8, 8)),
        _region(slice(4, 8), slice(0, 8), (8, 8)),
    ])
    half_of_2 = _region(slice(4, 8), slice(0, 4), (8, 8))
    empty = torch.zeros(8, 8, dtype=torch.bool)
    # q4 = gt0, q1 = gt1, q3 = gt2; q0 copies gt0's mask with low objectness, q2 covers half of gt2
    masks = torch.stack([gt[0], gt[1], half_of_2, gt[2], gt[0], empty])
    logits = torch.tensor([[-3.0, 3.0], [3.0, -3.0], [3.0, -3.0], [3.0, -3.0], [3.0, -3.0], [-3.0, 3.0]])
    matcher = HungarianMatcher(2.0, 5.0, 5.0, num_points=2000)
    queries, rows = matcher.match(logits, _logits(masks)[:, ::2, ::2], gt, generator=torch.Generator().manual_seed(1))
    assert queries.dtype == rows.dtype == torch.long
    assert dict(zip(queries.tolist(), rows.tolist())) == {1: 1, 3: 2, 4: 0}
    queries, rows = matcher.match(logits, _logits(masks), gt[:0])
    assert queries.numel() == rows.numel() == 0


def test_class_loss_ignores_unmatched_queries_that_overlap_an_object():
    gt = _upsample(_region(slice(0, 2), slice(0, 2)))[None]  # 8x8 image, 4x4 prediction
    masks = torch.stack([
        _region(slice(0, 2), slice(0, 2)),  # the object: matched
        _region(slice(0, 2), slice(0, 3)),  # IoU 4/6 >= 0.6: ignored
        _region(slice(2, 4), slice(2, 4)),  # IoU 0: negative
    ])
    logits = torch.tensor([[2.0, -1.0], [0.5, 0.3], [-0.2, 0.4]])
    targets = [[{"masks": gt, "ids": torch.tensor([5])}]]
    criterion = STOWCriterion(LossConfig())
    out = criterion(_outputs(logits[None, None], _logits(masks)[None, None], _unit(0, 0, 0)[None, None], 2), targets)
    matched = F.cross_entropy(logits[:1], torch.tensor([0]))
    negative = F.cross_entropy(logits[2:], torch.tensor([1]))
    expected = (matched + 0.1 * negative) / 1.1
    assert torch.allclose(out["class_1"], expected, atol=1e-6)
    assert torch.allclose(out["class"], 2 * expected, atol=1e-6)  # summed over the two supervised layers


def test_bce_and_dice_on_a_constant_prediction_of_a_full_frame_object():
    # a constant logit and an all-ones target give the same value at every sampled point
    c = torch.tensor([0.7, -1.3])
    masks = c[None, :, None, None, None].expand(1, 2, 1, 4, 4).clone()
    targets = [[{"masks": torch.ones(1, 8, 8, dtype=torch.bool), "ids": torch.tensor([1])} for _ in range(2)]]
    cfg = LossConfig(num_points=200)
    out = STOWCriterion(cfg)(_outputs(torch.zeros(1, 2, 1, 2), masks, _unit(0).expand(1, 2, 1, 2)), targets)
    p, s = cfg.num_points, torch.sigmoid(c)
    assert torch.allclose(out["mask"], F.softplus(-c).mean(), atol=1e-5)  # normalised by the 2 matches
    assert torch.allclose(out["dice"], (1 - (2 * p * s + 1) / (p * s + p + 1)).mean(), atol=1e-5)


def _two_frame_case():
    """Objects 7 (region A) and 9 (region B) in two frames; frame 0 has one background query, frame 1
    one query that overlaps A with IoU 0.8 (ignored). Embeddings are unit vectors at chosen angles."""
    a, b = _region(slice(0, 2), slice(0, 2)), _region(slice(0, 2), slice(2, 4))
    background = _region(3, slice(0, 4))
    a_plus = a.clone()
    a_plus[2, 0] = True
    masks = torch.stack([torch.stack([a, b, background]), torch.stack([b, a, a_plus])])[None]
    frame = {"masks": _upsample(torch.stack([a, b])), "ids": torch.tensor([7, 9])}
    angles = [[0.0, 90.0, 180.0], [120.0, 60.0, 75.0]]  # f0: obj7, obj9, bg; f1: obj9, obj7, ignored
    track = torch.stack([_unit(*row) for row in angles])[None]
    return torch.zeros(1, 2, 3, 2), _logits(masks), track, [[frame, dict(frame)]], angles


def _d(degrees: float) -> float:
    return (1 - math.cos(math.radians(degrees))) / 2


@pytest.mark.parametrize("positive_margin, squared", [(0.0, False), (0.1, False), (0.0, True), (0.1, True)])
def test_contrastive_loss_by_hand(positive_margin, squared):
    logits, masks, track, targets, _ = _two_frame_case()
    cfg = LossConfig(positive_margin=positive_margin, squared_negatives=squared)
    out = STOWCriterion(cfg)(_outputs(logits, masks, track), targets)
    # positives: 7-7 at 60 deg, 9-9 at 30 deg (below a 0.1 margin); negatives: 7-9 at 120 (not hard),
    # 9-7 at 30, bg-9 at 60, bg-7 at 120 (not hard); the ignored query takes no part
    positives = [_d(d) ** 2 for d in (60, 30) if _d(d) > positive_margin]
    negatives = [(0.5 - _d(d)) ** (2 if squared else 1) for d in (30, 60)]
    expected = sum(positives) / len(positives) + sum(negatives) / len(negatives)
    assert out["contrastive"].item() == pytest.approx(expected, rel=1e-5)


def test_contrastive_loss_is_zero_without_hard_pairs_and_ignores_background_pairs():
    # frame 0: background at 0 deg, object 3 at 240; frame 1: background at 60, object 4 at 100.
    # Every cross-frame pair is over 90 deg apart (D > 0.5) except background/background (D = 0.25).
    emb = _unit(0, 240, 60, 100).requires_grad_(True)
    labels, frame = torch.tensor([-1, 3, -1, 4]), torch.tensor([0, 0, 1, 1])
    sequence = torch.zeros(4, dtype=torch.long)
    loss = contrastive_loss(emb, labels, sequence, frame, margin=0.5)
    loss.backward()
    assert loss.item() == 0.0 and emb.grad is not None


def _expected_softmax(angles, scale):
    """Each matched token of one frame against all three queries of the other, as in the figure."""
    frames = [_unit(*row) for row in angles]
    query = [{7: 0, 9: 1}, {7: 1, 9: 0}]  # the query matched to each object, per frame
    terms = []
    for t1, t2 in ((0, 1), (1, 0)):
        for obj in (7, 9):
            logits = scale * frames[t2] @ frames[t1][query[t1][obj]]
            terms.append(F.cross_entropy(logits[None], torch.tensor([query[t2][obj]])))
    return torch.stack(terms).mean()


def test_softmax_loss_by_hand():
    logits, masks, track, targets, angles = _two_frame_case()
    out = STOWCriterion(LossConfig())(_outputs(logits, masks, track), targets)
    expected = _expected_softmax(angles, 1 / 0.07)
    assert torch.allclose(out["softmax"], expected, rtol=1e-5)


def test_softmax_loss_treats_each_copy_of_a_repeated_object_separately():
    a, b, background = _region(slice(0, 2), slice(0, 2)), _region(slice(0, 2), slice(2, 4)), _region(3, slice(0, 4))
    masks = _logits(torch.stack([torch.stack([a, background, background]), torch.stack([a, b, background])]))[None]
    targets = [[
        {"masks": _upsample(a[None]), "ids": torch.tensor([7])},
        {"masks": _upsample(torch.stack([a, b])), "ids": torch.tensor([7, 7])},  # two identical objects
    ]]
    f0, f1 = _unit(0, 150, 200), _unit(30, 80, 250)
    out = STOWCriterion(LossConfig())(_outputs(torch.zeros(1, 2, 3, 2), masks, torch.stack([f0, f1])[None]), targets)
    s, hide = 1 / 0.07, float("-inf")
    to_f1 = s * f1 @ f0[0]  # frame 0's token against frame 1, once per copy, the other copy hidden
    to_f0 = s * f1[:2] @ f0.T  # each copy against frame 0, where the object is query 0
    logits = torch.stack([
        torch.stack([to_f1[0], torch.tensor(hide), to_f1[2]]),
        torch.stack([torch.tensor(hide), to_f1[1], to_f1[2]]),
        to_f0[0],
        to_f0[1],
    ])
    expected = F.cross_entropy(logits, torch.tensor([0, 1, 0, 0]))
    assert torch.allclose(out["softmax"], expected, rtol=1e-5)


def test_logit_scale_is_clamped_at_its_maximum():
    logits, masks, track, targets, angles = _two_frame_case()
    criterion = STOWCriterion(LossConfig())
    with torch.no_grad():
        criterion.logit_scale.fill_(math.log(1000.0))
    out = criterion(_outputs(logits, masks, track), targets)
    assert torch.allclose(out["softmax"], _expected_softmax(angles, 100.0), rtol=1e-5)
    out["total"].backward()
    assert criterion.logit_scale.grad.item() == 0.0  # past the clamp the temperature stops learning


def test_gradients_reach_the_embeddings_the_masks_and_the_temperature():
    logits, masks, track, targets, _ = _two_frame_case()
    logits, masks = logits.requires_grad_(True), masks.requires_grad_(True)
    track = track.requires_grad_(True)
    criterion = STOWCriterion(LossConfig())
    assert [p is criterion.logit_scale for p in criterion.parameters()] == [True]
    assert criterion.logit_scale.item() == pytest.approx(math.log(1 / 0.07))
    criterion(_outputs(logits, masks, track), targets)["total"].backward()
    for grad in (logits.grad, masks.grad, track.grad, criterion.logit_scale.grad):
        assert grad is not None and grad.abs().sum() > 0


def test_single_frames_and_empty_frames_give_finite_losses_with_gradients():
    logits = torch.zeros(2, 1, 3, 2, requires_grad=True)
    masks = _logits(torch.zeros(2, 1, 3, 4, 4, dtype=torch.bool)).requires_grad_(True)
    track = _unit(0, 90, 180).expand(2, 1, 3, 2).clone().requires_grad_(True)
    obj = _upsample(_region(slice(0, 2), slice(0, 2)))[None]
    empty = {"masks": torch.zeros(0, 8, 8, dtype=torch.bool), "ids": torch.zeros(0, dtype=torch.long)}
    targets = [[{"masks": obj, "ids": torch.tensor([1])}], [empty]]
    out = STOWCriterion(LossConfig())(_outputs(logits, masks, track), targets)
    assert out["contrastive"].item() == 0.0 and out["softmax"].item() == 0.0
    assert all(torch.isfinite(v) for v in out.values())
    out["total"].backward()
    assert track.grad is not None and masks.grad.abs().sum() > 0
    # the empty sequence's queries are all negatives: no-object, weight 0.1 each
    assert logits.grad[1, 0, :, 1].lt(0).all()


def test_a_perfect_prediction_beats_a_shuffled_one():
    torch.manual_seed(0)
    regions = [
        _region(slice(0, 2), slice(0, 2)),
        _region(slice(0, 2), slice(2, 4)),
        _region(slice(2, 4), slice(0, 4)),
    ]
    orders = [[0, 1, 2], [2, 0, 1], [1, 2, 0]]  # object of queries 0..2 in each frame; queries 3, 4 empty
    targets = [[{"masks": _upsample(torch.stack(regions)), "ids": torch.tensor([11, 12, 13])} for _ in orders]]
    empty = torch.zeros(4, 4, dtype=torch.bool)
    masks = torch.stack([torch.stack([regions[o] for o in order] + [empty, empty]) for order in orders])[None]
    logits = torch.tensor([[4.0, -4.0]] * 3 + [[-4.0, 4.0]] * 2).expand(1, 3, 5, 2)
    eye = torch.eye(8)
    track = torch.stack([
        torch.stack([eye[o] for o in order] + [eye[5 + t], eye[7]]) for t, order in enumerate(orders)
    ])[None]  # one direction per object, background elsewhere
    criterion = STOWCriterion(LossConfig())
    perfect = criterion(_outputs(logits, _logits(masks), track), targets)
    # masks and embeddings move to other queries; the masks alone are only permuted, so the mask
    # terms stay about the same and the class and tracking terms must tell the difference
    shuffled = criterion(_outputs(logits, _logits(masks.roll(1, dims=2)), track.roll(2, dims=2)), targets)
    assert perfect["contrastive"].item() == 0.0 and perfect["softmax"].item() < 1e-4
    for name in ("class", "contrastive", "softmax", "total"):
        assert perfect[name] < shuffled[name], name


def test_frame_attention_loss_by_hand():
    logits, masks, track, targets, _ = _two_frame_case()
    attention = torch.softmax(torch.randn(1, 2, 3, 6, generator=torch.Generator().manual_seed(0)), -1)
    outputs = _outputs(logits, masks, track)
    outputs["layers"][1] = {**outputs["layers"][1], "frame_attention": attention}
    torch.manual_seed(0)  # the mask terms' sampled points, the same in both calls
    out = STOWCriterion(LossConfig(frame_attention_weight=0.5))(outputs, targets)
    rows = attention.flatten(1, 2)[0]  # queries in order f0: obj7, obj9, bg; f1: obj9, obj7, ignored
    expected = -torch.stack([rows[0, 4], rows[1, 3], rows[3, 1], rows[4, 0]]).log().mean()
    assert torch.allclose(out["frame_attention"], expected) and torch.allclose(out["frame_attention_1"], expected)
    torch.manual_seed(0)
    without = STOWCriterion(LossConfig())(outputs, targets)
    assert "frame_attention" not in without
    assert torch.allclose(out["total"] - without["total"], 0.5 * expected)


def test_frame_attention_loss_needs_a_multi_frame_layer_and_asks_for_its_weights():
    criterion = STOWCriterion(LossConfig(frame_attention_weight=1.0))
    with pytest.raises(ValueError, match="this network has none"):
        criterion.configure(tiny_network(multi_frame=False))
    logits, masks, track, targets, _ = _two_frame_case()
    with pytest.raises(ValueError, match="call criterion.configure"):
        criterion(_outputs(logits, masks, track), targets)
