"""One call that scores a YouTube-VIS results list against its ground truth, and the table the CLI prints."""

from __future__ import annotations

import math

from stow.eval.image_ap import image_ap
from stow.eval.inputs import load_inputs
from stow.eval.tracking import DEFAULT_SCORE_THRESHOLD, tracking_metrics
from stow.eval.vis_ap import ap_figures, match_tracks, precision_recall_curve


def evaluate(gt, results, score_threshold: float = DEFAULT_SCORE_THRESHOLD, with_curve: bool = False) -> dict:
    """{"video": video AP figures, "image": image AP figures, "tracking": HOTA etc.} of `results` (a path or
    the list) against `gt` (a path or the dict). AP uses every prediction, ranked by score; the tracking
    metrics only the predictions scoring at least `score_threshold`. `with_curve` adds "curve", the
    video precision-recall curve (vis_ap.precision_recall_curve) from the same matching."""
    if not math.isfinite(score_threshold):
        raise ValueError(f"the score threshold must be a finite number, not {score_threshold}")
    inputs = load_inputs(gt, results)  # read, checked and every mask converted once, for all three
    matched = match_tracks(inputs)
    metrics = {"video": ap_figures(matched), "image": image_ap(inputs),
               "tracking": tracking_metrics(inputs, score_threshold)}
    if with_curve:
        metrics["curve"] = precision_recall_curve(matched)
    return metrics


def percent(value: float) -> str:
    """A fraction as the paper prints it, a percentage with one decimal; '-' where undefined (< 0)."""
    return "-" if value < 0 else f"{100 * value:.1f}"


def _cell(name: str, value) -> str:
    """Percentages; ID switches, a count, as they are."""
    return str(value) if name == "IDSW" else percent(value)


def format_table(metrics: dict) -> str:
    """Each group as a header row of names over a row of values (percent, ID switches as a count)."""
    lines = []
    for group, title in (("video", "video AP"), ("image", "image AP"), ("tracking", "tracking")):
        names = list(metrics[group])
        lines.append(f"{title:<10}" + "".join(f"{n:>8}" for n in names))
        lines.append(" " * 10 + "".join(f"{_cell(n, metrics[group][n]):>8}" for n in names))
    return "\n".join(lines)
