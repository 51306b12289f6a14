"""Pictures people look at: coloured, numbered instance masks and contact sheets of sequences."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from stow.data import ytvis
from stow.data.images import read_rgb


def colour_of(track_id: int) -> tuple[int, int, int]:
    """A distinct, stable RGB colour per id (golden-ratio hue steps), the same in every frame."""
    hue = int((track_id * 0.618034 % 1.0) * 180)
    hsv = np.uint8([[[hue, 200 + (track_id * 37) % 56, 255]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def overlay(rgb: np.ndarray, masks: dict[int, np.ndarray], labels: dict[int, str] | None = None, alpha: float = 0.55) -> np.ndarray:
    """Blend each mask's colour into the image, outline it, and print its label at its centre."""
    out = rgb.astype(np.float32)
    for track_id, mask in masks.items():
        out[mask] = (1 - alpha) * out[mask] + alpha * np.array(colour_of(track_id), np.float32)
    out = out.astype(np.uint8)
    scale = max(0.35, rgb.shape[0] / 600)
    for track_id, mask in masks.items():
        contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, colour_of(track_id), 1)
        ys, xs = np.nonzero(mask)
        if len(xs) == 0:
            continue
        text = (labels or {}).get(track_id, str(track_id))
        org = (int(np.median(xs)) - 6, int(np.median(ys)) + 5)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def caption(tile: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((max(14, tile.shape[0] // 12), tile.shape[1], 3), 30, np.uint8)
    cv2.putText(bar, text, (3, bar.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, bar.shape[0] / 42, (235, 235, 235), 1, cv2.LINE_AA)
    return np.concatenate([bar, tile], axis=0)


def _event_text(frame: dict, local_id) -> str:
    events = frame.get("events", {})
    parts = [f"{key[0]}{','.join(str(local_id(i)) for i in ids)}" for key, ids in events.items() if ids and key != "occluded"]
    return (" ".join(parts) + (" hand" if frame.get("occluder") else "")).strip()


def contact_sheet(dataset_dir: Path, annotations: dict, video_index: int = 0, columns: int = 5, with_rgb: bool = True) -> np.ndarray:
    """RGB contact sheet of one video: each frame with its masks; ids are placement orders.

    With `with_rgb`, each frame is shown plain above its annotated copy. Captions give the frame
    index and what happened since the last frame (a = added, m = moved, f = flipped, r = removed).
    """
    videos = annotations["videos"]
    if not 0 <= video_index < len(videos):
        raise ValueError(f"--video {video_index} is out of range: the dataset has {len(videos)} videos")
    video = videos[video_index]
    tracks = [a for a in annotations["annotations"] if a["video_id"] == video["id"]]
    local = {a["id"]: k + 1 for k, a in enumerate(sorted(tracks, key=lambda a: a["id"]))}
    tiles = []
    for t, name in enumerate(video["file_names"]):
        rgb = read_rgb(Path(dataset_dir) / name)
        masks = {local[a["id"]]: ytvis.decode_mask(a["segmentations"][t]) for a in tracks if a["segmentations"][t]}
        tile = overlay(rgb, masks)
        if with_rgb:
            tile = np.concatenate([rgb, tile], axis=0)
        frames = video.get("frames")
        text = f"{t}: " + (_event_text(frames[t], lambda i: local.get(i, "?")) if frames else "")
        tiles.append(caption(tile, text))
    return grid(tiles, columns)


def frame_masks(tracks, t: int) -> dict[int, np.ndarray]:
    """{track id: mask} of the tracks seen in frame t."""
    return {tr.id: tr.masks[t] for tr in tracks if tr.masks[t] is not None}


def tracks_sheet(images: list[np.ndarray], tracks, columns: int = 5) -> np.ndarray:
    """Contact sheet of tracker output: each frame with its tracks' masks, numbered by track id."""
    tiles = []
    for t, rgb in enumerate(images):
        masks = frame_masks(tracks, t)
        tiles.append(caption(overlay(rgb, masks), f"{t}: {len(masks)} objects"))
    return grid(tiles, columns)


def grid(tiles: list[np.ndarray], columns: int) -> np.ndarray:
    """Equal-sized tiles in rows of `columns`, with thin white borders."""
    tiles = tiles + [np.zeros_like(tiles[0])] * (-len(tiles) % columns)
    pad = lambda im: cv2.copyMakeBorder(im, 2, 2, 2, 2, cv2.BORDER_CONSTANT, value=(255, 255, 255))  # noqa: E731
    rows = [np.concatenate([pad(t) for t in tiles[r : r + columns]], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


def save_png(path: Path, rgb: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise ValueError(f"cannot write {path}")
    return path
