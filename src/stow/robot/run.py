"""`stow pick`: trials of every level, each method naming the requested object in every trial and
the cup picking at each grasp rule's point from the same simulated state, so methods and rules are
compared on identical scenes. Writes OUT/SCENE.json (figures and every attempt) and OUT/SCENE.png
(one trial as each method saw and picked it).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stow.fileio import atomic_write_text
from stow.robot.grasp import RULES, grasp_point
from stow.robot.levels import Level
from stow.robot.outcome import OUTCOMES, format_rate, score_pick, success_interval
from stow.robot.strip import StripRow, trial_strip
from stow.robot.trial import Trial, make_trial
from stow.viz import save_png


@dataclass
class Tally:
    """Outcomes of one method with one grasp rule at one level."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))
    details: dict[str, int] = field(default_factory=dict)

    def add(self, outcome: str, detail: str) -> None:
        self.counts[outcome] += 1
        key = f"{outcome}: {detail}"
        self.details[key] = self.details.get(key, 0) + 1

    @property
    def trials(self) -> int:
        return sum(self.counts.values())

    def record(self) -> dict:
        successes, n = self.counts["success"], self.trials
        return {"trials": n, "successes": successes, "rate": successes / n if n else None,
                "interval": list(success_interval(successes, n)) if n else None,
                "outcomes": self.counts, "details": dict(sorted(self.details.items()))}


def pick_all(trial: Trial, method, strip: list[StripRow] | None = None) -> list[dict]:
    """The method's answer, then one pick per grasp rule from the trial's last snapshot."""
    state = trial.save_state()
    start = time.perf_counter()
    mask = method.name_target(trial)
    seconds = time.perf_counter() - start
    rotation, origin = trial.cam_to_world[:3, :3], trial.cam_to_world[:3, 3]
    attempts, row = [], StripRow(method.name, mask) if strip is not None else None
    for rule in RULES:
        grasp = None if mask is None else grasp_point(mask, trial.depths[-1], trial.intrinsics, rule)
        result = None
        if grasp is not None:
            trial.restore_state(state)
            result = trial.cup.pick(rotation @ grasp.point + origin, rotation @ grasp.normal, trial.lift)
        outcome = score_pick(trial, mask, result)
        attempts.append({"method": method.name, "rule": rule, "outcome": outcome.outcome, "detail": outcome.detail,
                         "pixel": None if grasp is None else list(grasp.pixel),
                         "lifted": None if result is None else result.lifted, "seconds_to_name": round(seconds, 3)})
        if row is not None:
            row.picks.append((rule, grasp, outcome, trial.photograph() if grasp is not None else None))
    trial.restore_state(state)
    if row is not None:
        strip.append(row)
    return attempts


def check_arguments(trials: int, size: tuple[int, int], out: Path | None = None) -> None:
    """Refuse what would fail later before any network is loaded or trial run."""
    if trials < 1:
        raise ValueError(f"--trials must be at least 1, not {trials}")
    if not (16 <= size[0] <= 1920 and 16 <= size[1] <= 1440):
        raise ValueError(f"--size {size[0]}x{size[1]} is outside 16x16 .. 1920x1440")
    if out is not None:
        existing = next(p for p in (Path(out), *Path(out).absolute().parents) if p.exists())
        if not existing.is_dir():
            raise ValueError(f"--out {out}: {existing} is a file; give a folder for SCENE.json and SCENE.png")


def run_picks(scene: str, methods: list, levels: list[Level], trials: int, seed: int, size: tuple[int, int] = (320, 240),
              progress: bool = True) -> tuple[dict, np.ndarray]:
    """Every level's trials 0..trials-1 for every method; returns the summary and the picture of
    the last (hardest) level's trial 0."""
    check_arguments(trials, size)
    tallies = {m.name: {rule: {lv.name: Tally() for lv in levels} for rule in RULES} for m in methods}
    records, picture, start = [], None, time.perf_counter()
    bar = tqdm(total=trials * len(levels), unit="trial", disable=not progress, desc=f"pick {scene}")
    try:
        for level in levels:
            for index in range(trials):
                trial = make_trial(scene, level, seed, index, *size)
                try:
                    strip = [] if level is levels[-1] and index == 0 else None
                    for method in methods:
                        for attempt in pick_all(trial, method, strip):
                            tallies[method.name][attempt["rule"]][level.name].add(attempt["outcome"], attempt["detail"])
                            records.append({"level": level.name, "trial": index, "k": trial.k,
                                            "placed": len(trial.placements), "target_visible": trial.target_visible,
                                            **attempt})
                    if strip is not None:
                        picture = trial_strip(trial, strip)
                finally:
                    trial.close()
                first = tallies[methods[0].name][RULES[-1]][level.name]
                bar.set_postfix_str(f"{level.name}, {methods[0].name}: {first.counts['success']}/{first.trials}")
                bar.update(1)
    finally:
        bar.close()
    summary = {"scene": scene, "seed": seed, "trials": trials, "size": list(size), "levels": [lv.name for lv in levels],
               "rules": list(RULES),
               "methods": {m.name: {"weights": None if m.weights is None else str(m.weights),
                                    "results": {rule: {lv: t.record() for lv, t in by_level.items()}
                                                for rule, by_level in tallies[m.name].items()}}
                           for m in methods},
               "seconds_per_trial": round((time.perf_counter() - start) / (trials * len(levels)), 3),
               "records": records}
    return summary, picture


def summary_lines(summary: dict) -> list[str]:
    """The printed report: per method, grasp rule and level, the success rate and the failure split."""
    lines = []
    for name, method in summary["methods"].items():
        for rule, by_level in method["results"].items():
            for level, r in by_level.items():
                split = ", ".join(f"{o} {r['outcomes'][o]}" for o in OUTCOMES[1:])
                lines.append(f"{summary['scene']} {level:<10} {name:<18} {rule:<13} "
                             f"{format_rate(r['successes'], r['trials'])}; {split}")
    return lines


def write_summary(out: Path, summary: dict, picture: np.ndarray, command: str) -> tuple[Path, Path]:
    """OUT/SCENE.json and OUT/SCENE.png; the command is recorded beside the figures."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{summary['scene']}.json"
    picture_path = save_png(out / f"{summary['scene']}.png", picture)
    atomic_write_text(path, json.dumps({**summary, "command": command, "picture": str(picture_path)}, indent=1))
    return path, picture_path
