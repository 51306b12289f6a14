"""docs/results.md and the precision-recall plots, written only from the RESULTS/SCENE.json files
that `stow benchmark` records, so that no number in the report is typed by hand."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from stow.eval.evaluate import percent
from stow.fileio import atomic_write_text, home_as_tilde
from stow.methods import METHODS, PAPER_SOURCES

SCENES = ("shelf", "tabletop")  # the paper's column order
TABLE_ONE = ("minvis", "mask2former-video", "vita", "sift", "stow")
ABLATION = ("stow-single-frame", "stow", "stow-latest-member")
IMAGE_TABLE = TABLE_ONE + ("stow-single-frame", "stow-latest-member")
TABLE_ONE_HEADING = "## Table 1: video AP per scene"


def paper(name: str, key: str, index: int) -> str:
    figures = METHODS[name].paper.get(key) if name in METHODS else None
    return "-" if figures is None else f"{figures[index]:.1f}"


def _ours(summaries: dict, scene: str, name: str, group: str, metric: str) -> str:
    method = summaries.get(scene, {}).get("methods", {}).get(name)
    return "-" if method is None else percent(method["metrics"][group][metric])


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _title(summaries: dict, name: str) -> str:
    for summary in summaries.values():
        if name in summary["methods"]:
            return summary["methods"][name]["title"]
    return METHODS[name].title


def _present(summaries: dict, names) -> list[str]:
    return [n for n in names if any(n in s["methods"] for s in summaries.values())]


def plot_curves(summary: dict, path: Path) -> Path:
    """Interpolated precision against recall at IoU 0.5 and averaged over 0.50:0.95, one line per method."""
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    for axis, key, label in ((axes[0], "AP50", "IoU 0.5"), (axes[1], "AP", "mean over IoU 0.50:0.95")):
        for method in summary["methods"].values():
            video = method["metrics"]["video"]
            if method["curve"][key]:
                axis.plot(method["curve"]["recall"], method["curve"][key],
                          label=f"{method['title']} (AP50 {percent(video['AP50'])}, AP {percent(video['AP'])})")
        axis.set(title=f"{summary['scene']}: video precision-recall, {label}", xlabel="recall", xlim=(0, 1),
                 ylim=(0, 1.02))
        axis.grid(alpha=0.3)
    axes[0].set_ylabel("interpolated precision")
    axes[1].legend(fontsize=7, loc="upper right")  # the emptier corner: curves fall to the lower left
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def write_report(results_dir: Path, report: Path, images: Path) -> Path:
    """Gather every scene's summary in results_dir into `report`, with one PR plot per scene in `images`."""
    paths = [Path(results_dir) / f"{scene}.json" for scene in SCENES]  # other files there are other commands'
    summaries = {p.stem: json.loads(p.read_text()) for p in paths if p.is_file()}
    if not summaries:
        raise FileNotFoundError(f"no benchmark summaries in {results_dir}; run stow benchmark first")
    scenes = list(summaries)
    lines = ["# Results: STOW and the paper's baselines on stow's synthetic data", "",
             "Every number below was written by `stow benchmark` from its files in "
             f"`{Path(results_dir).as_posix()}/`; rerun the commands at the end to remake it. Ours are on the "
             "synthetic test split (unseen objects) at the stated small CPU budget. The paper's figures (ResNet-50, "
             "2,000 tabletop / 10,000 shelf training sequences, Table 1 on real data) are printed beside them for "
             "reference: they are not like for like. How each baseline is built, and where it is simpler than its "
             "paper (no temporal position encoding; VITA without its similarity loss and with full object-encoder "
             "attention), is in [method.md](method.md#baselines-srcstowbaselines-srcstowmodel).", ""]
    for scene in scenes:
        b = summaries[scene]["budget"]
        sequences = f"{b['batch_size']} sequence{'s' if b['batch_size'] > 1 else ''}"
        lines.append(f"- **Budget, {scene}:** every method trained {b['iterations']} iterations of {sequences} "
                     f"x {b['frames']} frames at {b['size'][0]}x{b['size'][1]} ({b['images']} images), "
                     f"{b['backbone']} backbone, lr {b['lr']:g} (steps at {b['lr_steps']}), seed {b['seed']}.")
    lines.append("")

    lines += ["## Where STOW stands", "",
              "STOW in each scene against every other method trained at the same budget, in points of video AP / "
              "AP50 / HOTA, each list from the highest video AP down (ahead: STOW scores more). AP ranks every "
              "track a method reports, so trackers that report every query slot as a track (MinVIS, the "
              "video-query ones) gain recall at low scores that STOW's thresholded read-out gives up; HOTA counts "
              "only tracks scoring at least 0.5.",
              ""]
    lines += [standing(summaries[scene], scene) for scene in scenes if "stow" in summaries[scene]["methods"]]
    above, below = kept_sections(report)
    lines += [""] + above

    lines += [TABLE_ONE_HEADING, ""]
    header = ["method"] + [f"{s} {m}" for s in scenes for m in ("AP@all", "AP@0.5")] + \
             [f"paper {s} {m}" for s in SCENES for m in ("AP@all", "AP@0.5")]
    rows = [[_title(summaries, n)] + [_ours(summaries, s, n, "video", m) for s in scenes for m in ("AP", "AP50")]
            + [paper(n, f"{s}_real", i) for s in SCENES for i in (0, 1)] for n in _present(summaries, TABLE_ONE)]
    lines += _table(header, rows) + ["", f"Paper columns: {PAPER_SOURCES['shelf_real']}; "
                                         f"{PAPER_SOURCES['tabletop_real']}. Segment-then-track is not in the "
                                         "paper's Table 1 (its appendix gives UCN's image AP only).", ""]

    lines += ["## Ablation: multi-frame attention and the associator's similarity rule", ""]
    rows = [[_title(summaries, n)] + [_ours(summaries, s, n, "video", m) for s in scenes for m in ("AP", "AP50")]
            + [paper(n, f"{s}_real", i) for s in SCENES for i in (0, 1)] for n in _present(summaries, ABLATION)]
    lines += _table(header, rows) + [""]

    lines += ["## Image AP against video AP (the paper's appendix table, synthetic only)", "",
              "Image AP scores every frame on its own (COCO mask AP), so it measures segmentation; video AP "
              "also needs each object's identity kept across frames.", ""]
    header = ["method"] + [f"{s} {g} {m}" for s in scenes for g in ("video", "image") for m in ("AP@all", "AP@0.5")] + \
             ["paper syn. tabletop video AP@all", "AP@0.5", "paper syn. tabletop image AP@all", "AP@0.5"]
    rows = [[_title(summaries, n)] + [_ours(summaries, s, n, g, m) for s in scenes for g in ("video", "image")
                                      for m in ("AP", "AP50")]
            + [paper(n, "tabletop_syn", 0), paper(n, "tabletop_syn", 1), paper(n, "tabletop_syn_image", 0),
               paper(n, "tabletop_syn_image", 1)] for n in _present(summaries, IMAGE_TABLE)]
    lines += _table(header, rows) + ["", f"Paper columns: {PAPER_SOURCES['tabletop_syn']}; "
                                         f"{PAPER_SOURCES['tabletop_syn_image']}.", ""]

    lines += ["## Tracking metrics (beyond the paper)", "",
              "HOTA, DetA and AssA (averaged over trackeval's localisation thresholds), IDF1 and ID switches, via "
              "trackeval, on the tracks scoring at least the evaluator's default threshold; AR10 from the video AP "
              "evaluation; seconds per test video on this machine's CPU, reading the images included.", ""]
    header = ["scene", "method", "HOTA", "DetA", "AssA", "IDF1", "IDSW", "AR10", "s per video"]
    rows = []
    for s in scenes:
        for n, m in summaries[s]["methods"].items():
            t = m["metrics"]["tracking"]
            rows.append([s, m["title"], percent(t["HOTA"]), percent(t["DetA"]), percent(t["AssA"]), percent(t["IDF1"]),
                         str(t["IDSW"]), percent(m["metrics"]["video"]["AR10"]), f"{m['seconds_per_video']:.2f}"])
    lines += _table(header, rows) + [""]

    lines += ["## What the tracks look like", "",
              "The first test video: the ground truth, then each method's tracks that score at least the tracking "
              "metrics' threshold. Numbers and colours are per row; the same number along a row is one track.", ""]
    for s in scenes:
        picture = Path(summaries[s].get("picture", ""))
        if picture.is_file():
            lines += [f"![{s} tracks]({Path(os.path.relpath(picture, report.parent)).as_posix()})", ""]

    lines += ["## Precision-recall curves", ""]
    for s in scenes:
        png = plot_curves(summaries[s], Path(images) / f"pr-{s}.png")
        lines += [f"![{s} precision-recall]({Path(os.path.relpath(png, report.parent)).as_posix()})", ""]

    lines += ["## How each number was made", ""]
    for s in scenes:
        summary = summaries[s]
        lines += [f"### {s}", "", "```", *map(home_as_tilde, summary["commands"])]
        lines += [home_as_tilde(summary[k]["command"]) for k in ("train_data", "test_data") if "command" in summary[k]]
        lines += ["```", "",
                  f"Training data: {summary['train_data']['videos']} videos, {summary['train_data']['frames']} frames; "
                  f"test data: {summary['test_data']['videos']} videos, {summary['test_data']['frames']} frames, "
                  f"{summary['test_data']['tracks']} object tracks. Config `{summary['config']}` with "
                  f"`{home_as_tilde(' '.join(summary['overrides'])) or 'no overrides'}` for every method, then:", ""]
        for n, m in summary["methods"].items():
            options = ", ".join(f"{k}={v}" for k, v in m["tracker_options"].items())
            lines.append(f"- {m['title']}: run `{m['run']}` (`{' '.join(m['overrides']) or 'the config as it is'}`), "
                         f"tracked by `{m['tracker']}`{' with ' + options if options else ''}.")
        lines.append("")
    lines += below
    report.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(report, "\n".join(lines))
    return report


def standing(summary: dict, scene: str) -> str:
    """One line: STOW's video AP, AP50 and HOTA in a scene, and how far ahead of or behind each other method it is."""
    methods = summary["methods"]
    own, own_hota = methods["stow"]["metrics"]["video"], methods["stow"]["metrics"]["tracking"]["HOTA"]

    def gap(name: str) -> str:
        other, hota = methods[name]["metrics"]["video"], methods[name]["metrics"]["tracking"]["HOTA"]
        return (f"{methods[name]['title']} ({100 * (own['AP'] - other['AP']):+.1f} / "
                f"{100 * (own['AP50'] - other['AP50']):+.1f} / {100 * (own_hota - hota):+.1f})")

    others = sorted((n for n in methods if n != "stow"), key=lambda n: -methods[n]["metrics"]["video"]["AP"])
    ahead = [n for n in others if own["AP"] > methods[n]["metrics"]["video"]["AP"]]
    behind = [n for n in others if n not in ahead]
    return (f"- **{scene}:** STOW scores {percent(own['AP'])} video AP, {percent(own['AP50'])} AP50, "
            f"{percent(own_hota)} HOTA. "
            f"Ahead of {'; '.join(gap(n) for n in ahead) or 'none'}. "
            f"Level with or behind {'; '.join(gap(n) for n in behind) or 'none'}.")


def kept_sections(report: Path) -> tuple[list[str], list[str]]:
    """Sections other commands write into the report (the shipped weights', `stow pick`'s), between
    <!-- begin NAME --> and <!-- end NAME --> lines: kept as they are when the benchmark rewrites the
    rest, those above the old report's Table 1 above the new one, the others at the end."""
    old = report.read_text() if report.is_file() else ""
    table_one = old.find(TABLE_ONE_HEADING)  # -1 without one: every section goes to the end
    above, below = [], []
    for m in re.finditer(r"<!-- begin (\S+) -->.*?<!-- end \1 -->", old, re.S):
        (above if m.start() < table_one else below).append(m.group(0) + "\n")
    return above, below
