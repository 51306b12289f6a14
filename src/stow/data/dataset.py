"""Training samples: T frames of one sequence, resized and augmented, with per-frame instance targets.

A sample is a dict with "frames" (float tensor [T, C, H, W]: RGB in [0, 1], then depth in metres
when asked for), "targets" (per frame {"masks": bool [n, H, W], "ids": long [n]}), "video_id" and
"frame_indices". Works on any YouTube-VIS folder, ours or a user's real one.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from stow.data import ytvis
from stow.data.images import network_depth, network_rgb, read_depth, read_rgb

MIN_MASK_PIXELS = 4  # masks shrunk below this by resizing or rotation are dropped


def jitter_colour(rgb: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """Random brightness, contrast, saturation and hue on a float RGB image in [0, 1]."""
    if strength <= 0:
        return rgb
    out = rgb * rng.uniform(1 - strength, 1 + strength)
    mean = out.mean()
    out = (out - mean) * rng.uniform(1 - strength, 1 + strength) + mean
    grey = out.mean(axis=2, keepdims=True)
    out = (out - grey) * rng.uniform(1 - strength, 1 + strength) + grey
    hsv = cv2.cvtColor(np.clip(out, 0, 1).astype(np.float32), cv2.COLOR_RGB2HSV)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-18, 18) * strength) % 360
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def _rotate(image: np.ndarray, angle: float, interpolation: int) -> np.ndarray:
    h, w = image.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), angle, 1.0)
    return cv2.warpAffine(image, matrix, (w, h), flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


class SequenceDataset(torch.utils.data.Dataset):
    """One item per video; an access samples `frames` frames of it (sorted, without repeats when it
    has enough). With `augment`, every access draws anew and each frame gets its own colour jitter
    and rotation, since the frames of a discrete sequence are separate snapshots; without it, a
    video always gives the same frames."""

    def __init__(self, root: str | Path, frames: int, size: tuple[int, int], augment: bool = False,
                 colour_jitter: float = 0.3, rotation_degrees: float = 10.0, depth: bool = False, seed: int = 0,
                 max_videos: int = 0):
        """max_videos > 0 keeps the first max_videos videos only."""
        self.root = Path(root)
        path = self.root / "annotations.json"
        if not path.is_file():
            raise FileNotFoundError(f"{path} not found: is {self.root} a dataset folder?")
        data = ytvis.load(path)
        if max_videos > len(data["videos"]):
            raise ValueError(f"{path} holds {len(data['videos'])} videos, fewer than the {max_videos} asked for")
        self.videos = data["videos"][:max_videos] if max_videos > 0 else data["videos"]
        if not self.videos:
            raise ValueError(f"{path} holds no videos")
        self.tracks = {v["id"]: [] for v in self.videos}
        listed = {v.get("id") for v in data["videos"]}
        for a in data["annotations"]:
            if a.get("video_id") not in self.tracks:
                if a.get("video_id") in listed:
                    continue  # a video left out by max_videos
                raise ValueError(f"{path}: annotation {a.get('id')} refers to video {a.get('video_id')!r}, which is not listed")
            self.tracks[a["video_id"]].append(a)
        if depth and not ytvis.has_depth(self.videos):
            raise ValueError(f"{path}: depth was asked for, but some videos have no depth_file_names")
        self.frames, self.size, self.augment = frames, size, augment
        self.colour_jitter, self.rotation_degrees, self.depth = colour_jitter, rotation_degrees, depth
        self.seed = seed
        self.draws = 0  # makes each access of the same video differ, reproducibly

    def __len__(self) -> int:
        return len(self.videos)

    def frame_indices(self, length: int, rng: np.random.Generator) -> list[int]:
        return sorted(rng.choice(length, size=self.frames, replace=length < self.frames).tolist())

    def load_frame(self, video: dict, t: int, rng: np.random.Generator | None):
        """(image [C, H, W] float32, masks [n, H, W] bool, ids [n]) of frame t, resized and augmented."""
        width, height = self.size
        channels = [network_rgb(read_rgb(self.root / video["file_names"][t]), self.size)]
        if self.depth:
            depth = read_depth(self.root / video["depth_file_names"][t], video.get("depth_scale", 0.001))
            channels.append(network_depth(depth, self.size)[..., None])
        masks, ids = [], []
        for track in self.tracks[video["id"]]:
            seg = track["segmentations"][t]
            if seg is not None:
                mask = cv2.resize(ytvis.decode_mask(seg).astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
                masks.append(mask)
                ids.append(track["id"])
        if rng is not None:
            channels[0] = jitter_colour(channels[0], self.colour_jitter, rng)
            if self.rotation_degrees > 0:
                angle = rng.uniform(-self.rotation_degrees, self.rotation_degrees)
                channels = [_rotate(c, angle, cv2.INTER_LINEAR if k == 0 else cv2.INTER_NEAREST).reshape(c.shape)
                            for k, c in enumerate(channels)]
                masks = [_rotate(m, angle, cv2.INTER_NEAREST) for m in masks]
        image = np.concatenate([c.reshape(height, width, -1) for c in channels], axis=2).transpose(2, 0, 1)
        keep = [k for k, m in enumerate(masks) if m.sum() >= MIN_MASK_PIXELS]
        mask_array = np.stack([masks[k] for k in keep]).astype(bool) if keep else np.zeros((0, height, width), bool)
        return np.ascontiguousarray(image, dtype=np.float32), mask_array, np.array([ids[k] for k in keep], dtype=np.int64)

    def __getitem__(self, index: int) -> dict:
        if self.augment:  # a fresh draw each time
            self.draws += 1
            rng = np.random.default_rng([self.seed, index, self.draws, torch.initial_seed() % 2**32])
        else:  # evaluation: the same frames of a video every time
            rng = np.random.default_rng([self.seed, index])
        video = self.videos[index]
        indices = self.frame_indices(video["length"], rng)
        images, targets = [], []
        for t in indices:
            image, masks, ids = self.load_frame(video, t, rng if self.augment else None)
            images.append(torch.from_numpy(image))
            targets.append({"masks": torch.from_numpy(masks), "ids": torch.from_numpy(ids)})
        return {"frames": torch.stack(images), "targets": targets, "video_id": video["id"], "frame_indices": indices}


def collate(samples: list[dict]) -> dict:
    """Stack frames to [B, T, C, H, W]; keep targets as a list of B lists of T dicts."""
    return {
        "frames": torch.stack([s["frames"] for s in samples]),
        "targets": [s["targets"] for s in samples],
        "video_ids": [s["video_id"] for s in samples],
        "frame_indices": [s["frame_indices"] for s in samples],
    }
