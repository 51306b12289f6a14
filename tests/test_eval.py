"""`stow eval`: the official evaluator's figures on the shared fixture, and small cases computed by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stow.cli import main
from stow.data import ytvis
from stow.eval.evaluate import evaluate
from stow.eval.inputs import mask_of
from stow.eval.vis_ap import sequence_ious, video_ap

FIXTURE = Path(__file__).resolve().parents[2] / "shared" / "fixtures" / "ytvis-eval"
SHAPE = (40, 60)


def _square(x: int, y: int, side: int = 10, shape=SHAPE) -> dict:
    mask = np.zeros(shape, bool)
    mask[y:y + side, x:x + side] = True
    return ytvis.encode_mask(mask)


def _dataset(tracks: list[list], shape=SHAPE) -> dict:
    """One video; each track a list of one RLE or None per frame."""
    return {
        "videos": [{"id": 1, "length": len(tracks[0]), "height": shape[0], "width": shape[1]}],
        "categories": ytvis.CATEGORIES,
        "annotations": [{"id": i + 1, "video_id": 1, "category_id": 1, "iscrowd": 0, "segmentations": segs,
                         "areas": [ytvis.mask_area_and_box(s)[0] if s else None for s in segs]}
                        for i, segs in enumerate(tracks)],
    }


def _masks(*tracks: list) -> list[list]:
    """Tracks of RLEs (or None) as the evaluator holds them, for sequence_ious."""
    return [[mask_of(rle) for rle in track] for track in tracks]


def _results(tracks: list[list], scores=None) -> list[dict]:
    scores = scores or [0.9 - 0.1 * i for i in range(len(tracks))]
    return [{"video_id": 1, "category_id": 1, "score": s, "segmentations": segs} for segs, s in zip(tracks, scores)]


A = [_square(0, 0), _square(5, 2), _square(10, 4), _square(15, 6)]
B = [_square(40, 25), _square(35, 25), _square(30, 25), _square(25, 25)]


@pytest.mark.skipif(not FIXTURE.is_dir(), reason="the shared evaluation fixture is not beside the repository")
@pytest.mark.parametrize("name", ["results_1.json", "results_2.json", "results_3.json"])
def test_fixture_reproduces_the_official_evaluator(name):
    expected = json.loads((FIXTURE / "expected.json").read_text())[name]
    metrics = evaluate(FIXTURE / "gt.json", FIXTURE / name)
    for group in ("video", "image"):
        for key, value in expected[group].items():
            assert metrics[group][key] == pytest.approx(value, abs=1e-6), (group, key)


def test_perfect_tracks_score_one_everywhere():
    metrics = evaluate(_dataset([A, B]), _results([A, B]))
    assert metrics["video"]["AP"] == metrics["video"]["AR100"] == 1.0
    assert metrics["image"]["AP"] == 1.0
    assert metrics["tracking"]["HOTA"] == pytest.approx(1.0)
    assert metrics["tracking"]["IDSW"] == 0


def test_tracking_metrics_drop_predictions_below_the_score_threshold():
    junk = [_square(45, 0)] * 4
    results = _results([A, B, junk], scores=[0.9, 0.8, 0.1])
    assert evaluate(_dataset([A, B]), results)["tracking"]["HOTA"] == pytest.approx(1.0)
    assert evaluate(_dataset([A, B]), results, score_threshold=0.0)["tracking"]["HOTA"] < 0.9


def test_identity_swap_costs_video_ap_and_association_not_image_ap():
    swapped = [A[:2] + B[2:], B[:2] + A[2:]]
    # each predicted track covers half of a ground-truth track: IoU = 2 / (2 + 2 * 2) = 1/3 < 0.5, no match
    assert np.allclose(sequence_ious(_masks(*swapped), _masks(A, B), SHAPE), [[1 / 3, 1 / 3], [1 / 3, 1 / 3]])
    metrics = evaluate(_dataset([A, B]), _results(swapped))
    assert metrics["video"]["AP"] == 0.0
    assert metrics["image"]["AP"] == 1.0
    tracking = metrics["tracking"]
    assert tracking["IDSW"] == 2
    assert tracking["DetA"] == pytest.approx(1.0)
    assert tracking["AssA"] == pytest.approx(1 / 3)  # every match pairs ids that share 2 of 4 + 4 - 2 frames
    assert tracking["HOTA"] == pytest.approx(math.sqrt(1 / 3))
    assert tracking["IDF1"] == pytest.approx(0.5)


def test_a_frame_with_only_the_prediction_counts_in_the_union():
    truth = [_square(0, 0), _square(20, 10), None]
    extra = np.zeros(SHAPE, bool)
    extra[30:36, 40:50] = True  # 60 pixels where the ground truth is absent
    predicted = truth[:2] + [ytvis.encode_mask(extra)]
    assert sequence_ious(_masks(predicted), _masks(truth), SHAPE)[0, 0] == pytest.approx(200 / 260)
    # IoU 0.77 matches at thresholds 0.50..0.75 (6 of 10), and there AP is 1
    assert video_ap(_dataset([truth]), _results([predicted]))["AP"] == pytest.approx(0.6)


def test_area_ranges_split_at_128_and_256_squared_on_the_mean_area_where_present():
    shape = (150, 300)
    small = [_square(0, 0, 110, shape)] * 2  # 12100 px: small here, though "large" by COCO's 96^2
    medium = [_square(150, 0, 140, shape), None]  # 19600 px where present, 9800 if absent frames counted
    metrics = video_ap(_dataset([small, medium], shape), _results([medium]))
    assert (metrics["APs"], metrics["APm"], metrics["APl"]) == (0.0, pytest.approx(1.0), -1.0)


def test_wrong_number_of_segmentations_is_refused_with_both_lengths():
    with pytest.raises(ValueError, match=r"results entry 1 \(video 1\) has 3 segmentations but the video has 4 frames"):
        evaluate(_dataset([A, B]), _results([A, B[:3]]))
    with pytest.raises(ValueError, match="has 5 segmentations but the video has 4 frames"):
        evaluate(_dataset([A, B]), _results([A + [None]]))
    with pytest.raises(ValueError, match="ground-truth annotation 1 .* has 3 segmentations"):
        evaluate({**_dataset([A]), "annotations": _dataset([A, B[:3]])["annotations"]}, _results([A]))
    with pytest.raises(ValueError, match="video id is not in the ground truth"):
        evaluate(_dataset([A]), [{**_results([A])[0], "video_id": 7}])


def test_cli_prints_the_table_or_json_and_reports_a_bad_file(tmp_path, capsys):
    gt, results = tmp_path / "gt.json", tmp_path / "results.json"
    gt.write_text(json.dumps(_dataset([A, B])))
    results.write_text(json.dumps(_results([A, B])))
    assert main(["eval", "--gt", str(gt), "--results", str(results)]) == 0
    table = capsys.readouterr().out
    assert "AP50" in table and "HOTA" in table and "100.0" in table
    assert main(["eval", "--gt", str(gt), "--results", str(results), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["video"]["AP"] == 1.0

    results.write_text(json.dumps(_results([A[:3]])))
    assert main(["eval", "--gt", str(gt), "--results", str(results)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("stow: error: ") and "3 segmentations" in err and len(err.strip().splitlines()) == 1
