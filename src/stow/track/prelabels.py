"""labelme/ of `stow track --labelme`: each frame beside its tracks as labelme polygons, for a person to
correct, and a record of what stow wrote there (SHA256SUMS), so that a rerun into the same --out
refuses to replace files a person has changed since, instead of deleting their corrections."""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path

import numpy as np

from stow.data.images import frame_stems
from stow.data.labelme import frame_shapes, label_file_json, write_label_file
from stow.fileio import atomic_write_text
from stow.track.tracks import Track
from stow.viz import frame_masks

RECORD = "SHA256SUMS"  # in sha256sum's format: `sha256sum -c SHA256SUMS` inside labelme/ lists what changed


def write_prelabels(folder: Path, paths: list[Path], images: list[np.ndarray], tracks: list[Track]) -> None:
    """FOLDER/NNN.json: frame NNN's tracked masks as labelme polygons (identity = track id, as the group
    id), beside a copy of the frame, so that `labelme FOLDER` opens them for correcting and
    `stow data import labelme FOLDER` reads the corrections back."""
    folder.mkdir(parents=True, exist_ok=True)
    scores = {track.id: track.score for track in tracks}
    for t, (stem, path, image) in enumerate(zip(frame_stems(len(paths)), paths, images)):
        name = f"{stem}{path.suffix.lower()}"
        shutil.copyfile(path, folder / name)
        shapes = frame_shapes(frame_masks(tracks, t), scores)
        write_label_file(folder / f"{stem}.json", label_file_json(shapes, name, *image.shape[:2]))


def folder_names(names: list[str]) -> list[str]:
    """A folder name for each video name, inside the folder it goes in: path separators and other
    characters a file name should not hold become '_', leading and trailing dots go (no '..'), and
    names that would clash, on case-insensitive disks too, get -2, -3, ..."""
    taken, folders = set(), []
    for name in names:
        safe = re.sub(r"[^\w.\-]+", "_", name).strip(".") or "video"
        folder, k = safe, 1
        while folder.lower() in taken:
            k += 1
            folder = f"{safe}-{k}"
        taken.add(folder.lower())
        folders.append(folder)
    return folders


def _digest(path: Path) -> str:
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _files(folder: Path) -> dict[str, Path]:
    return {p.relative_to(folder).as_posix(): p for p in sorted(folder.rglob("*"))
            if p.is_file() and p != folder / RECORD}


def record_written(folder: Path) -> None:
    """FOLDER/SHA256SUMS: the digest of every file stow wrote under FOLDER."""
    atomic_write_text(folder / RECORD, "".join(f"{_digest(p)}  {name}\n" for name, p in _files(folder).items()))


def changed_files(folder: Path) -> list[str]:
    """The files under FOLDER changed, added or removed since stow wrote it (all of them without a record)."""
    files = _files(folder)
    record = folder / RECORD
    if not record.is_file():
        return list(files)
    written = {name: digest for digest, name in (line.split("  ", 1) for line in record.read_text().splitlines()
                                                  if "  " in line)}
    return sorted(name for name in set(files) | set(written)
                  if name not in files or name not in written or _digest(files[name]) != written[name])


def check_unchanged(folder: Path) -> None:
    """Refuse to replace a labelme/ folder holding anything stow did not write there: a person's corrections."""
    changed = changed_files(folder) if folder.is_dir() else []
    if changed:
        others = f" and {len(changed) - 1} other files have" if len(changed) > 1 else " has"
        raise ValueError(f"{folder}: {changed[0]}{others} changed since stow track wrote it, and this run would "
                         f"replace {folder.name}/ whole; copy the corrections elsewhere first (cp -r {folder} "
                         "corrected/), or pass another --out")
