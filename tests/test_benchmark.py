"""`stow benchmark` end to end on a tiny generated dataset: every method trains, tracks and is scored
by the real evaluator, the report carries exactly the recorded figures, a rerun reuses the trained
runs, and a run trained with another config is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stow.methods import METHODS, parse_methods
from stow.benchmark.run import budget_overrides
from stow.cli import main
from stow.config import load_config
from stow.data import ytvis
from stow.eval.evaluate import evaluate
from stow.eval.inputs import load_inputs
from stow.eval.vis_ap import match_tracks, precision_recall_curve, video_ap
from stow.weights import tracker_settings

TINY = ["model.pretrained=false", "model.hidden_dim=32", "model.num_queries=6", "model.nheads=2",
        "model.dim_feedforward=64", "model.dec_layers=2", "model.mask_dim=16", "model.track_dim=16",
        "model.object_enc_layers=1", "model.object_dec_layers=1", "loss.num_points=256", "train.size=[64,48]",
        "train.frames=2", "train.warmup_iters=1"]


def test_benchmark_trains_tracks_scores_and_reports_every_method(tabletop_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["benchmark", "--scene", "tabletop", "--train-data", str(tabletop_dir), "--test-data", str(tabletop_dir),
            "--iterations", "2", "--quiet", *TINY]
    config = Path(__file__).parents[1] / "configs" / "cpu-tabletop.yaml"
    assert main(args + ["--config", str(config)]) == 0
    summary = json.loads(Path("docs/results/tabletop.json").read_text())
    assert list(summary["methods"]) == list(METHODS)
    assert summary["budget"]["iterations"] == 2 and summary["budget"]["images"] == 4
    gt = ytvis.load(tabletop_dir / "annotations.json")
    report = Path("docs/results.md").read_text()
    for name, method in summary["methods"].items():
        results = ytvis.load(Path("runs/benchmark/tabletop/results") / name / "results.json")
        assert {r["video_id"] for r in results} <= {v["id"] for v in gt["videos"]}
        assert method["metrics"] == json.loads(json.dumps(evaluate(gt, results)))  # the real evaluator's figures
        assert method["title"] in report
    latest = summary["methods"]["stow-latest-member"]["tracker_options"]  # the settings it tracked with, in full
    assert latest == {**vars(tracker_settings("runs/benchmark/tabletop/stow/weights.safetensors")), "similarity": "latest"}
    stow = summary["methods"]["stow"]["metrics"]
    assert f"| STOW | {100 * stow['video']['AP']:.1f} | {100 * stow['video']['AP50']:.1f} | 55.6 | 81.3 | 49.7 | 75.4 |" \
        in report  # Table 1: ours beside the paper's
    ablation = summary["methods"]["stow-single-frame"]["metrics"]["video"]
    assert f"| STOW without multi-frame attention | {100 * ablation['AP']:.1f} | {100 * ablation['AP50']:.1f} | " \
        "51.8 | 78.7 | 44.4 | 68.5 |" in report
    image = summary["methods"]["minvis"]["metrics"]["image"]
    assert f"{100 * image['AP']:.1f} | {100 * image['AP50']:.1f} | 0.3 | 2.6 | 82.4 | 91.8 |" in report
    assert Path("docs/images/pr-tabletop.png").stat().st_size > 10_000
    assert Path("docs/images/tracks-tabletop.png").stat().st_size > 10_000 and "images/tracks-tabletop.png" in report
    assert "stow generate --scene tabletop --split train" in report  # how the data was made
    vita = summary["methods"]["vita"]["metrics"]["video"]
    hota = stow["tracking"]["HOTA"] - summary["methods"]["vita"]["metrics"]["tracking"]["HOTA"]
    vita_gap = (f"VITA ({100 * (stow['video']['AP'] - vita['AP']):+.1f} / "
                f"{100 * (stow['video']['AP50'] - vita['AP50']):+.1f} / {100 * hota:+.1f})")
    assert f"- **tabletop:** STOW scores {100 * stow['video']['AP']:.1f} video AP" in report and vita_gap in report

    # a rerun reuses every trained run, and another budget is refused rather than mixed in
    weights = sorted(Path("runs/benchmark/tabletop").glob("*/weights.safetensors"))
    assert len(weights) == 5  # stow, stow-single-frame, per-frame (MinVIS and SIFT), mask2former-video, vita
    stamps = [w.stat().st_mtime for w in weights]
    shipped = "<!-- begin shipped-weights -->\nshipped figures\n<!-- end shipped-weights -->\n"
    picking = "<!-- begin stow-pick -->\npick figures\n<!-- end stow-pick -->\n"
    head, table_one = report.split("## Table 1", 1)
    Path("docs/results.md").write_text(head + shipped + "## Table 1" + table_one + picking)
    Path("docs/results/study-tabletop.json").write_text('{"arms": {}}')  # another command's file beside the summaries
    assert main(args + ["--config", str(config), "--methods", "stow,vita"]) == 0
    rewritten = Path("docs/results.md").read_text()  # other commands' sections stay where they were
    assert rewritten.index("shipped figures") < rewritten.index("## Table 1") < rewritten.index("pick figures")
    assert rewritten.count("shipped figures") == rewritten.count("pick figures") == 1
    assert [w.stat().st_mtime for w in weights] == stamps
    again = json.loads(Path("docs/results/tabletop.json").read_text())
    assert list(again["methods"]) == list(METHODS)  # a rerun of some methods keeps the others
    assert again["methods"]["vita"]["metrics"] == summary["methods"]["vita"]["metrics"]
    capsys.readouterr()
    assert main(args[:-len(TINY)] + ["--iterations", "3", *TINY, "--config", str(config), "--methods", "vita"]) == 1
    assert "holds a run trained with another config" in capsys.readouterr().err


def test_budget_scales_the_learning_rate_steps_with_the_iterations():
    base = load_config(None, ["train.iterations=4000", "train.lr_steps=[3500]"])
    assert budget_overrides(base, 800) == ["train.iterations=800", "train.lr_steps=[700]"]
    assert budget_overrides(base, None) == []


def test_methods_are_chosen_by_name_and_unknown_ones_named():
    assert [m.name for m in parse_methods("vita,stow")] == ["vita", "stow"]
    with pytest.raises(ValueError, match="unknown method nope"):
        parse_methods("stow,nope")


def test_the_area_under_the_precision_recall_curve_is_the_ap(tabletop_dir):
    gt = ytvis.load(tabletop_dir / "annotations.json")
    rng = np.random.default_rng(0)
    results = []
    for a in gt["annotations"]:  # each track loses a random share of its frames: IoU anywhere in (0, 1]
        present = [t for t, m in enumerate(a["segmentations"]) if m is not None]
        kept = set(rng.choice(present, size=int(rng.integers(1, len(present) + 1)), replace=False).tolist())
        results.append({"video_id": a["video_id"], "category_id": 1, "score": float(rng.random()),
                        "segmentations": [m if t in kept else None for t, m in enumerate(a["segmentations"])]})
    curve = precision_recall_curve(match_tracks(load_inputs(gt, results)))
    figures = video_ap(gt, results)
    assert 0 < figures["AP"] < figures["AP50"] <= 1
    assert np.mean(curve["AP50"]) == pytest.approx(figures["AP50"])
    assert np.mean(curve["AP"]) == pytest.approx(figures["AP"])
