"""report.html of a `stow track` run: one self-contained page (every picture inline, no network) that
shows each frame with its numbered, coloured tracks (one colour and number per track in every frame),
a strip per track of where it was seen, the scores, an animation of the sequence and, when ground
truth was given, the run's video AP, image AP and tracking figures. It reads tracks and scores them,
so it sits above both stow.track and stow.eval, beside viz.py."""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from stow.eval.evaluate import evaluate, percent
from stow.fileio import atomic_write_text
from stow.track.run import TrackedSequence
from stow.viz import colour_of, frame_masks, overlay

FRAME_WIDTH = 480  # pixels across a frame picture in the page
CELL = 64  # pixels on a side of a track strip's cell
FRAME_MS = 800  # time each frame stays in the animation

STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; background: #fafafa; }
table { border-collapse: collapse; margin: 0.5em 0 1.5em; }
td, th { border: 1px solid #ccc; padding: 3px 7px; text-align: center; }
th { background: #eee; }
.frames { display: flex; flex-wrap: wrap; gap: 8px; }
figure { margin: 0; }
figcaption { font-size: 0.85em; color: #555; }
.swatch { display: inline-block; min-width: 2em; color: #fff; font-weight: bold; text-shadow: 0 0 2px #000;
          border-radius: 3px; }
.unseen { background: #ddd; color: #888; width: 64px; height: 64px; }
td.cell { padding: 1px; }
"""


def data_uri(rgb: np.ndarray, ext: str = ".jpg") -> str:
    params = [cv2.IMWRITE_JPEG_QUALITY, 88] if ext == ".jpg" else []
    ok, encoded = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError(f"OpenCV cannot encode a {rgb.shape[1]}x{rgb.shape[0]} picture as {ext}")
    kind = "jpeg" if ext == ".jpg" else "png"
    return f"data:image/{kind};base64,{base64.b64encode(encoded.tobytes()).decode('ascii')}"


def shrink(rgb: np.ndarray, width: int = FRAME_WIDTH) -> np.ndarray:
    if rgb.shape[1] <= width:
        return rgb
    return cv2.resize(rgb, (width, round(rgb.shape[0] * width / rgb.shape[1])), interpolation=cv2.INTER_AREA)


def animation_uri(pictures: list[np.ndarray]) -> str:
    """An animated PNG of the pictures, looping, for the page (OpenCV's APNG encoder)."""
    animation = cv2.Animation()
    animation.frames = [cv2.cvtColor(p, cv2.COLOR_RGB2BGR) for p in pictures]
    animation.durations = [FRAME_MS] * len(pictures)
    animation.loop_count = 0  # forever
    ok, encoded = cv2.imencodeanimation(".png", animation)
    if not ok:
        raise ValueError("OpenCV cannot encode the sequence as an animated PNG")
    return f"data:image/png;base64,{base64.b64encode(encoded.tobytes()).decode('ascii')}"


def cell_picture(image: np.ndarray, mask: np.ndarray, track_id: int) -> np.ndarray:
    """CELL x CELL: the track's object in one frame, cut out around its mask and tinted with its colour."""
    ys, xs = np.nonzero(mask)
    pad = max(4, int(0.15 * max(np.ptp(xs), np.ptp(ys))))
    y0, y1 = max(ys.min() - pad, 0), min(ys.max() + pad + 1, image.shape[0])
    x0, x1 = max(xs.min() - pad, 0), min(xs.max() + pad + 1, image.shape[1])
    crop = overlay(image[y0:y1, x0:x1], {track_id: mask[y0:y1, x0:x1]}, labels={track_id: ""})
    scale = CELL / max(crop.shape[:2])
    crop = cv2.resize(crop, (max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale))),
                      interpolation=cv2.INTER_AREA)
    cell = np.full((CELL, CELL, 3), 255, np.uint8)
    top, left = (CELL - crop.shape[0]) // 2, (CELL - crop.shape[1]) // 2
    cell[top : top + crop.shape[0], left : left + crop.shape[1]] = crop
    return cell


def swatch(track_id: int) -> str:
    r, g, b = colour_of(track_id)
    return f'<span class="swatch" style="background: rgb({r}, {g}, {b})">{track_id}</span>'


def metrics_html(metrics: dict, source: str) -> str:
    rows = []
    for group, title in (("video", "video AP"), ("image", "image AP"), ("tracking", "tracking")):
        names = list(metrics[group])
        cells = "".join(f"<td>{metrics[group][n] if n == 'IDSW' else percent(metrics[group][n])}</td>" for n in names)
        rows.append(f"<tr><th>{title}</th>{''.join(f'<th>{html.escape(n)}</th>' for n in names)}</tr>"
                    f"<tr><td></td>{cells}</tr>")
    return (f"<h2>Scores against {html.escape(source)}</h2>\n<p>Percent, as <code>stow eval</code> prints them "
            f"(ID switches as a count).</p>\n<table id=\"metrics\">{''.join(rows)}</table>")


def sequence_html(sequence: TrackedSequence, frames: int) -> str:
    """The sequence's section: its first `frames` frames pictured; track scores and counts cover all."""
    images, tracks, length = sequence.images[:frames], sequence.tracks, len(sequence.images)
    pictures = [shrink(overlay(image, frame_masks(tracks, t))) for t, image in enumerate(images)]
    header = "".join(f"<th>{t}</th>" for t in range(len(images)))
    rows = []
    for track in tracks:
        cells = "".join(
            f'<td class="cell"><img alt="track {track.id} in frame {t}" '
            f'src="{data_uri(cell_picture(image, mask, track.id), ".png")}"></td>'
            if mask is not None else '<td class="cell"><div class="unseen">&ndash;</div></td>'
            for t, (image, mask) in enumerate(zip(images, track.masks)))
        seen = sum(m is not None for m in track.masks)
        rows.append(f"<tr><td>{swatch(track.id)}</td><td>{track.score:.2f}</td><td>{seen} of {length}</td>"
                    f"{cells}</tr>")
    figures = "".join(
        f'<figure><img alt="frame {t}" src="{data_uri(p)}"><figcaption>frame {t}: '
        f"{sum(tr.masks[t] is not None for tr in tracks)} objects</figcaption></figure>"
        for t, p in enumerate(pictures))
    cut = (f"<p class=\"cut\">Pictures of the first {len(images)} of the {length} frames (--report-frames sets how "
           "many); the scores and the seen counts cover all of them.</p>\n") if len(images) < length else ""
    return f"""<section>
<h2>{html.escape(sequence.name)}: {length} frames, {len(tracks)} tracks</h2>
{cut}<figure><img class="animation" alt="animation of {html.escape(sequence.name)}" src="{animation_uri(pictures)}">
<figcaption>The sequence, {FRAME_MS} ms a frame.</figcaption></figure>
<h3>Tracks</h3>
<p>Score: the track's mean existence score over the frames it was seen in. Each strip shows the track in every
frame: its object where it was seen, a grey cell where not.</p>
<table class="tracks"><tr><th>track</th><th>score</th><th>seen</th>{header}</tr>{''.join(rows)}</table>
<h3>Frames</h3>
<div class="frames">{figures}</div>
</section>"""


def write_report(path: str | Path, sequences: list[TrackedSequence], details: list[tuple[str, str]], frames: int,
                 metrics: dict | None = None, metrics_source: str = "", note: str = "") -> Path:
    """Write the page. `details` are (name, value) lines about the run; `frames` how many frames of
    each sequence to picture (each costs a frame picture, an animation frame and a cell per track,
    so a long sequence in full would make a page too big to open); `note` a sentence on what else the
    pictures leave out (e.g. videos past the first few of a dataset)."""
    facts = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in details)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>stow track report</title><style>{STYLE}</style></head>
<body>
<h1>stow track report</h1>
<table id="details">{facts}</table>
{metrics_html(metrics, metrics_source) if metrics else ''}
{f'<p>{html.escape(note)}</p>' if note else ''}
{''.join(sequence_html(s, frames) for s in sequences)}
</body></html>
"""
    return atomic_write_text(path, page)


@dataclass
class RunReport:
    """How a `stow track` run writes its report.html: the frames pictured per sequence, the ground
    truth its results are scored against (none: no scores) and the run's details (command,
    weights). stow.track.run calls it with what it tracked, before its outputs are swapped in."""

    frames: int
    gt: Path | None = None
    details: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self):
        if self.frames < 1:
            raise ValueError(f"--report-frames {self.frames}: give 1 or more frames to picture")

    def __call__(self, path: Path, sequences: list[TrackedSequence], results: list[dict],
                 about: list[tuple[str, str]], note: str = "") -> Path:
        metrics = evaluate(self.gt, results) if self.gt is not None else None
        return write_report(path, sequences, [*self.details, *about], self.frames, metrics, str(self.gt), note)
