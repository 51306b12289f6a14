"""The picking section of docs/results.md, written only from the OUT/SCENE.json files of `stow pick`,
between markers that `stow benchmark`'s report keeps when it rewrites the rest of the page."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from stow.fileio import atomic_write_text, home_as_tilde
from stow.methods import METHODS
from stow.robot.outcome import OUTCOMES

BEGIN, END = "<!-- begin stow-pick -->", "<!-- end stow-pick -->"
RULE_TITLES = {"centre": "mask centre (paper)", "flat-interior": "flat interior (ours)"}


def _percent(value: float) -> str:
    return f"{100 * value:.1f}"


def pick_section(summaries: dict[str, dict], report: Path, results_dir: Path) -> list[str]:
    lines = [BEGIN, "## Simulated pick-by-order (the paper's robot experiment)", "",
             f"Written by `stow pick` from its files in `{Path(results_dir).as_posix()}/`; rerun the commands below "
             "to remake it. How trials, grasp points and the cup are built is in "
             "[method.md](method.md#picking-srcstowrobot). A trial "
             "stows unseen test objects one at a time with the generator's physics, photographs the scene (RGB-D, "
             "realistic look) after each placement, and asks for the object placed k-th (k drawn uniformly). The "
             "method names that object's mask in the last snapshot, or says it is not in view; a grasp point is "
             "chosen on the mask from the depth image, and a simulated suction cup approaches along the surface "
             "normal, seals and carries the object away (tabletop: 15 cm up; shelf: 15 cm out of the bin). A trial "
             "succeeds when the requested object, and only it, moved at least 9 cm, or when the method rightly "
             "says the object is not in view. Every method picks from the same simulated state at each grasp "
             "point. Levels: `few` (3 objects), `packed` (10 on the table; the bin filled to up to 5), "
             "`rearranged` (packed, with the generator's moves, flips, removals and arm in view between "
             "snapshots; on the table the generator's own protocol, 10 objects in 15 snapshots). Intervals are "
             "95% Wilson score intervals. The paper's real-robot figures (shelf, 82 trials, mask centre) are "
             "74.4% for STOW, 46.3% for VITA and 40.2% for UCN + SIFT.", ""]
    for scene, summary in summaries.items():  # files in name order: shelf, then tabletop
        lines += [f"### {scene}", "",
                  "| method | grasp point | level | success (95% interval) | trials | " + " | ".join(OUTCOMES[1:])
                  + " | why grasps failed |", "|---|---|---|---|---|" + "---|" * len(OUTCOMES)]
        for name, method in summary["methods"].items():
            for rule, by_level in method["results"].items():
                for level, r in by_level.items():
                    low, high = r["interval"]
                    causes = ", ".join(f"{k.split(': ', 1)[1]} {n}" for k, n in r["details"].items()
                                       if k.startswith("failed grasp"))
                    lines.append(f"| {name} | {RULE_TITLES.get(rule, rule)} | {level} | {_percent(r['rate'])}% "
                                 f"({_percent(low)}-{_percent(high)}) | {r['trials']} | "
                                 + " | ".join(str(r["outcomes"][o]) for o in OUTCOMES[1:]) + f" | {causes or '-'} |")
        weights = [f"{n}: `{home_as_tilde(m['weights'])}`" for n, m in summary["methods"].items() if m["weights"]]
        missing = [n for n in METHODS if n not in summary["methods"]]
        picture = Path(summary["picture"])
        lines += ["", f"Weights: {'; '.join(weights) or 'none (ground truth only)'}. "
                  f"{summary['seconds_per_trial']:.1f} s per trial on this machine's CPU, all methods together. "
                  + (f"Not run for this scene: {', '.join(missing)} (`stow pick` names the weights file each one "
                     "needs: STOW's own run ships per scene in stow.pretrained, the others come from `stow "
                     "benchmark`)." if missing else ""), "",
                  f"![{scene} pick trial]({Path(os.path.relpath(picture, report.parent)).as_posix()})", "",
                  "Trial 0 of the last level: the requested object when placed and in the last snapshot, the last "
                  "depth image; then per method its mask with the mask centre (red x) and the flat-interior point "
                  "(green +), and the scene after each pick.", "", "```", home_as_tilde(summary["command"]), "```", ""]
    return lines + [END]


def write_pick_report(results_dir: Path, report: Path) -> Path:
    """Put the section for every OUT/SCENE.json of `results_dir` into `report`, replacing the old one."""
    summaries = {p.stem: json.loads(p.read_text()) for p in sorted(Path(results_dir).glob("*.json"))}
    if not summaries:
        raise FileNotFoundError(f"no stow pick results in {results_dir}; run stow pick --out {results_dir} first")
    report = Path(report)
    section = "\n".join(pick_section(summaries, report, results_dir))
    old = report.read_text() if report.is_file() else ""
    pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
    text = pattern.sub(lambda _: section, old) if pattern.search(old) else old.rstrip("\n") + ("\n\n" if old else "") + section
    atomic_write_text(report, text + ("" if text.endswith("\n") else "\n"))
    return report
