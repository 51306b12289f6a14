"""`stow track`: frames on disk in, YouTube-VIS results, instance-id images and overlays out.

The report (report.html, which scores the results) sits above this module and stow.eval: the
caller hands it in as `report`, a callable such as stow.track_report.RunReport, and it is called
with the tracked sequences before the outputs are swapped in."""

from __future__ import annotations

import glob
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from stow.data import ytvis
from stow.data.images import IMAGE_SUFFIXES, frame_stems, name_order, read_depth, read_rgb
from stow.fileio import atomic_write_text, replace_folder
from stow.track.prelabels import check_unchanged, folder_names, record_written, write_prelabels
from stow.track.tracks import Track, Tracker
from stow.viz import frame_masks, overlay, save_png


@dataclass
class TrackedSequence:
    """One tracked sequence, as a report pictures it: its name, RGB frames and tracks."""

    name: str
    images: list[np.ndarray]
    tracks: list[Track]


# report(path, sequences, results, about, note): writes report.html (see stow.track_report.RunReport)
Report = Callable[[Path, list[TrackedSequence], list[dict], list[tuple[str, str]], str], Path]


def frame_paths(source: str) -> list[Path]:
    """The frames of a folder or of a glob pattern, in name order (numbers by value: img2 before img10)."""
    path = Path(source)
    paths = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES] if path.is_dir() \
        else [Path(p) for p in glob.glob(source)]
    paths.sort(key=name_order)
    if not paths:
        raise ValueError(f"no frames found at {source} (a folder of images or a glob like 'shots/*.png')")
    return paths


def results_entries(tracks: list[Track], video_id: int) -> list[dict]:
    """YouTube-VIS results: one entry per track, exactly one RLE or null per frame."""
    return [
        {"video_id": video_id, "score": round(t.score, 6), "category_id": 1,
         "segmentations": [ytvis.encode_mask(m) if m is not None else None for m in t.masks]}
        for t in tracks
    ]


def write_sequence(out: Path, images: list[np.ndarray], tracks: list[Track]) -> None:
    """OUT/masks/NNN.png (16-bit, pixel = track id, 0 = background) and OUT/overlays/NNN.png."""
    (out / "masks").mkdir(parents=True, exist_ok=True)
    for t, (stem, image) in enumerate(zip(frame_stems(len(images)), images)):
        ids = np.zeros(image.shape[:2], np.uint16)
        masks = frame_masks(tracks, t)
        for track_id, mask in masks.items():
            ids[mask] = track_id
        if not cv2.imwrite(str(out / "masks" / f"{stem}.png"), ids):
            raise ValueError(f"cannot write {out / 'masks' / f'{stem}.png'}")
        save_png(out / "overlays" / f"{stem}.png", overlay(image, masks))


def check_sizes(paths: list[Path], images: list[np.ndarray], depth_paths: list[Path] = (),
                depths: list[np.ndarray] | None = None) -> None:
    """One sequence, one frame size: a track's masks all have its size, and each depth image is its frame's."""
    for path, image in zip(paths, images):
        if image.shape[:2] != images[0].shape[:2]:
            raise ValueError(f"frame {path} is {image.shape[1]}x{image.shape[0]} but the first frame {paths[0]} is "
                             f"{images[0].shape[1]}x{images[0].shape[0]}; every frame of a sequence must have one size")
    for path, depth, frame in zip(depth_paths, depths or [], paths):
        if depth.shape != images[0].shape[:2]:
            raise ValueError(f"depth image {path} is {depth.shape[1]}x{depth.shape[0]} but its frame {frame} is "
                             f"{images[0].shape[1]}x{images[0].shape[0]}; give depth aligned to the colour frames")


def ground_truth_video(gt: Path, frames: int) -> dict:
    """The one video of a ground-truth file for a single tracked sequence, of as many frames."""
    videos = ytvis.load(gt).get("videos") if gt.is_file() else None
    if not isinstance(videos, list) or len(videos) != 1 or not isinstance(videos[0], dict):
        raise ValueError(f"--gt {gt}: with --input, give the annotations file of that one sequence (a YouTube-VIS "
                         "file with one video), e.g. one made by stow data import")
    if videos[0].get("length") != frames:
        raise ValueError(f"--gt {gt}: its video has {videos[0].get('length')} frames, but --input has {frames}")
    return videos[0]


TRACK_OUTPUT = {"results.json", "frames.json", "masks", "overlays", "labelme", "report.html"}


def check_output_folder(out: Path) -> None:
    """`stow track --input` replaces its output folder whole, so it must hold nothing but an earlier
    output, and no labelme/ files that a person has corrected since."""
    existing = next(p for p in (out, *out.absolute().parents) if p.exists())
    if not existing.is_dir():
        raise ValueError(f"--out {out}: {existing} is a file; give a folder for results.json, masks/ and overlays/")
    foreign = sorted(p.name for p in out.iterdir() if p.name not in TRACK_OUTPUT) if out.is_dir() else []
    if foreign:
        raise ValueError(f"--out {out} holds {foreign[0]}, which stow track did not write, and would be replaced whole; "
                         "give a new folder or one of an earlier stow track")
    check_unchanged(out / "labelme")


def track_frames(tracker: Tracker, source: str, out: Path, depth_source: str | None = None, labelme: bool = False,
                 gt: Path | None = None, report: Report | None = None) -> list[Track]:
    """Track one sequence of frames into OUT: results.json (for the video of `gt`, the annotations of
    this sequence, when given), masks/, overlays/, frames.json, with `labelme` labelme/, and with
    `report` report.html."""
    paths = frame_paths(source)
    images = [read_rgb(p) for p in paths]
    depth_paths, depths = [], None
    if depth_source is not None:
        depth_paths = frame_paths(depth_source)
        if len(depth_paths) != len(paths):
            raise ValueError(f"{len(paths)} frames but {len(depth_paths)} depth images at {depth_source}")
        depths = [read_depth(p) for p in depth_paths]
    check_sizes(paths, images, depth_paths, depths)
    check_output_folder(out)
    video_id = ground_truth_video(gt, len(paths))["id"] if gt is not None else 1  # before the work
    tracks = tracker.track(images, depths)
    results = results_entries(tracks, video_id)

    def write(folder: Path) -> None:
        ytvis.write_json_atomic(folder / "results.json", results)
        write_sequence(folder, images, tracks)
        atomic_write_text(folder / "frames.json", json.dumps([str(p) for p in paths], indent=1))
        if labelme:
            write_prelabels(folder / "labelme", paths, images, tracks)
            record_written(folder / "labelme")
        if report is not None:
            name = Path(source).name if Path(source).is_dir() else source  # a folder's name, or the glob
            about = [("frames", f"{len(paths)} from {source}"), ("tracks", str(len(tracks)))]
            report(folder / "report.html", [TrackedSequence(name, images, tracks)], results, about, "")

    replace_folder(out, write)  # a kill or an error leaves the old output whole, never a mix with stale masks
    return tracks


def read_video(root: Path, video: dict, in_channels: int = 3) -> tuple[list[np.ndarray], list[np.ndarray] | None]:
    """The RGB frames of one video of a dataset folder, and its depth images when the weights take
    RGB-D (in_channels 4)."""
    paths = [Path(root) / name for name in video["file_names"]]
    images = [read_rgb(p) for p in paths]
    if in_channels != 4:
        check_sizes(paths, images)
        return images, None
    if "depth_file_names" not in video:
        raise ValueError(f"the weights expect RGB-D, but video {video['id']} of {root} lists no depth_file_names")
    scale = video.get("depth_scale", 0.001)
    depth_paths = [Path(root) / name for name in video["depth_file_names"]]
    depths = [read_depth(p, scale) for p in depth_paths]
    check_sizes(paths, images, depth_paths, depths)
    return images, depths


def track_dataset(tracker: Tracker, root: Path, out: Path, progress: bool = True, labelme: bool = False,
                  report: Report | None = None, report_videos: int = 3) -> Path:
    """Track every video of a YouTube-VIS dataset folder into OUT/results.json; with `labelme`, each
    video's frames and labelme files into OUT/labelme/VIDEO/ (replacing an earlier labelme/ whole, if
    nobody has changed it); with `report`, OUT/report.html picturing the first `report_videos` videos."""
    data = ytvis.load(Path(root) / "annotations.json")
    if tracker.model.cfg.in_channels == 4 and not ytvis.has_depth(data["videos"]):  # before any work is done
        raise ValueError(f"these weights take RGB-D frames, but videos of {root} list no depth images "
                         "(depth_file_names); use RGB weights")
    if report_videos < 0:
        raise ValueError(f"--report-videos {report_videos}: give 0 or more videos to show")
    if labelme:
        check_unchanged(out / "labelme")
    videos = data["videos"]
    names = [str(video.get("name", f"video-{video['id']}")) for video in videos]
    results, pictured = [], []

    def track_all(labelme_folder: Path | None) -> None:
        for k, (video, name, folder) in enumerate(tqdm(list(zip(videos, names, folder_names(names))), desc="tracking",
                                                       unit="video", disable=not progress)):
            images, depths = read_video(root, video, tracker.model.cfg.in_channels)
            tracks = tracker.track(images, depths)
            results.extend(results_entries(tracks, video["id"]))
            if labelme_folder is not None:
                write_prelabels(labelme_folder / folder, [Path(root) / n for n in video["file_names"]], images, tracks)
            if report is not None and k < report_videos:
                pictured.append(TrackedSequence(f"{name} (video {video['id']})", images, tracks))
        if labelme_folder is not None:
            record_written(labelme_folder)

    if labelme:
        replace_folder(out / "labelme", track_all)  # no stale files of an earlier run stay beside the new ones
    else:
        track_all(None)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    ytvis.write_json_atomic(path, results)
    if report is not None:
        count = len(videos)
        note = "" if len(pictured) == count else \
            f"Pictures of the first {len(pictured)} of the {count} videos (--report-videos sets how many)."
        about = [("data", f"{count} video{'s' * (count != 1)} of {root}"), ("tracks", str(len(results)))]
        report(out / "report.html", pictured, results, about, note)
    return path
