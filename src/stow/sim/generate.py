"""`stow generate`: physically settled, rendered sequences written as a YouTube-VIS dataset.

Layout of a dataset folder:
  dataset.json                 the generation arguments (a rerun must match them to resume)
  annotations.json             YouTube-VIS annotations of all finished sequences
  videos/NNNNN/rgb/TTTTT.png   colour frames
  videos/NNNNN/depth/TTTTT.png metric depth, 16-bit millimetres (0 = no reading)
  videos/NNNNN/sequence.json   this sequence's video record and annotations

Each sequence is built in a hidden folder and renamed into place when complete, so an interrupted
run leaves only whole sequences, and a rerun makes just the missing ones. Sequence k's randomness
depends only on (seed, scene, split, k): any worker, shard or rerun makes the same bytes. Its scene,
depth-noise and look streams are separate, so the look (look.py) changes no object, pose or mask.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import shutil
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from stow.data import ytvis
from stow.folder_lock import folder_lock
from stow.sim import cpu_kernels
from stow.sim.assets import SPLITS, object_pool
from stow.sim.depth_sensor import plain_depth_noise
from stow.sim.lighting import relight
from stow.sim.look import LOOKS, Appearance, sample_appearance
from stow.sim.physics import Physics
from stow.sim.protocols import EventRates, SettleError, ShelfBin, Tabletop
from stow.sim.render import Camera
from stow.sim.world import Room, camera_frame, compile_world, sample_room, set_lights

SCENES = ("tabletop", "shelf")
FORMAT = "stow-ytvis/1"
SHELF_KIND_WEIGHT = {"box": 3.0, "bottle": 1.0, "can": 0.7, "pouch": 0.5, "tube": 0.5}  # warehouse bins hold mostly boxes
OCCLUDED_BELOW = 0.5  # an object with less than half of its silhouette visible is "occluded"
ATTEMPTS = 3  # draws of a sequence whose scene cannot be settled, before giving up
SCENE_STREAM, DEPTH_NOISE_STREAM, LOOK_STREAM, LIGHT_STREAM = 0, 1, 2, 3


@dataclass(frozen=True)
class GenerateConfig:
    scene: str = "tabletop"
    split: str = "train"
    sequences: int = 10
    frames: int = 15
    width: int = 320
    height: int = 240
    seed: int = 0
    sources: tuple[str, ...] = ("procedural",)
    rates: EventRates = field(default_factory=EventRates)
    min_mask_pixels: int = 10  # smaller visible slivers are annotated as hidden (null)
    depth_noise: bool = True
    look: str = "realistic"
    light_change: float = 0.0  # probability that the room's light changes before each frame after the first

    def __post_init__(self):
        if self.scene not in SCENES:
            raise ValueError(f"--scene must be one of {SCENES}, not {self.scene!r}")
        if self.look not in LOOKS:
            raise ValueError(f"--look must be one of {LOOKS}, not {self.look!r}")
        if not 0.0 <= self.light_change <= 1.0:
            raise ValueError(f"--light-change is a probability, between 0 and 1, not {self.light_change}")
        if self.light_change and self.look != "realistic":
            raise ValueError("--light-change needs the realistic look: the plain look's lights are fixed")
        if self.split not in SPLITS:
            raise ValueError(f"--split must be one of {SPLITS}, not {self.split!r}")
        if self.sequences < 1 or self.frames < 1:
            raise ValueError("--sequences and --frames must be at least 1")
        for name, p in dataclasses.asdict(self.rates).items():
            if not 0.0 <= p <= 1.0:  # also refuses NaN, which would write invalid JSON
                raise ValueError(f"--p-{name} is a probability, between 0 and 1, not {p}")
        if not (16 <= self.width <= 1920 and 16 <= self.height <= 1440):
            raise ValueError(f"--size {self.width}x{self.height} is outside 16x16 .. 1920x1440")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["sources"] = list(self.sources)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> GenerateConfig:
        d = _with_defaults(d)
        d["rates"] = EventRates(**d["rates"])
        d["sources"] = tuple(d["sources"])
        return cls(**d)


def _with_defaults(config: dict) -> dict:
    """A recorded config with the arguments added since it was made filled in as they were then:
    the plain look (before there were looks) and a steady light."""
    return {**config, "look": config.get("look", "plain"), "light_change": config.get("light_change", 0.0)}


def sequence_rng(cfg: GenerateConfig, index: int, stream: int = SCENE_STREAM, attempt: int = 0) -> np.random.Generator:
    """Random stream `stream` (scene, plain depth noise, look or light change) of sequence `index`. Retries
    (attempt > 0) get fresh streams; attempt 0 keeps the original seeds, so existing datasets stay
    byte-identical."""
    key = [cfg.seed, SCENES.index(cfg.scene), SPLITS.index(cfg.split), index, stream, attempt]
    return np.random.default_rng(key[: 6 if attempt else 5 if stream else 4])


@functools.lru_cache(maxsize=4)
def _pool(split: str, sources: tuple[str, ...]):
    return object_pool(split, sources)


def _objects(cfg: GenerateConfig) -> tuple[list, int]:
    """The object pool of `cfg` and how many objects a sequence draws from it. generate() asks first, so
    that unknown --assets are refused before a dataset.json records them."""
    pool = _pool(cfg.split, cfg.sources)
    wanted = Tabletop.objects_needed(cfg.frames) if cfg.scene == "tabletop" else cfg.frames + 12
    if len(pool) < wanted and cfg.scene == "tabletop":
        raise ValueError(f"{cfg.frames} tabletop frames need {wanted} objects; the {cfg.split} pool has {len(pool)}")
    return pool, wanted


def _round(values, digits: int = 5) -> list[float]:
    return [round(float(v), digits) for v in np.ravel(values)]


def _light_record(light: dict) -> dict:
    """A light's metadata entry: its arrays and numbers rounded, the rest as they are."""
    return {k: _round(v) if isinstance(v, np.ndarray) else round(v, 5) if isinstance(v, float) else v
            for k, v in light.items()}


def _write_png(path: Path, image: np.ndarray) -> None:
    """cv2.imwrite reports a failed write (full disk, lost folder) only by returning False."""
    if not cv2.imwrite(str(path), image):
        raise OSError(f"could not write {path}")


def make_sequence(cfg: GenerateConfig, index: int, out: Path) -> int:
    """Simulate, render and write sequence `index` into out/videos/NNNNN; returns its frame count.

    A scene that cannot be settled is drawn again from derived streams, so one bad draw does not
    block a dataset, and every run still makes the same bytes."""
    error = None
    for attempt in range(ATTEMPTS):
        try:
            return _make_sequence(cfg, index, out, attempt)
        except SettleError as e:
            error = e
    raise RuntimeError(
        f"sequence {index} of --seed {cfg.seed} ({cfg.scene}/{cfg.split}) failed in all {ATTEMPTS} attempts: {error}"
    ) from error


@dataclass
class Scene:
    """One sequence's world before its first frame, and the streams its frames still draw from."""

    room: Room
    appearance: Appearance | None  # None: the plain look
    chosen: list  # the objects in the world, by their index in it
    physics: Physics
    protocol: Tabletop | ShelfBin  # the events between frames
    noise_rng: np.random.Generator
    look_rng: np.random.Generator
    light_rng: np.random.Generator  # drawn only when the light changes between frames


@dataclass
class Recording:
    """What a sequence's frames recorded, besides their PNGs."""

    order: dict[int, int] = field(default_factory=dict)  # object index -> placement order (1 = placed first)
    masks: dict[int, list] = field(default_factory=dict)  # object index -> one RLE or None per frame so far
    frames: list[dict] = field(default_factory=list)  # per frame: its events and every seen object's pose
    relit: list[int] = field(default_factory=list)  # the frames before which the light changed
    intrinsics: np.ndarray | None = None


def _make_sequence(cfg: GenerateConfig, index: int, out: Path, attempt: int) -> int:
    """Simulate, record and write sequence `index`: built in a hidden folder, renamed into place when whole."""
    scene = _build_scene(cfg, index, attempt)
    name, video_id = f"{index:05d}", index + 1
    final, tmp = out / "videos" / name, out / "videos" / f".tmp-{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "rgb").mkdir(parents=True)
    (tmp / "depth").mkdir()
    recording = _record_frames(cfg, scene, video_id, tmp)
    video = _video_record(cfg, index, name, video_id, scene, recording)
    annotations = _annotations(cfg, video_id, recording)
    ytvis.write_json_atomic(tmp / "sequence.json", {"video": video, "annotations": annotations})
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    return cfg.frames


def _build_scene(cfg: GenerateConfig, index: int, attempt: int) -> Scene:
    """The room, look and objects of sequence `index`, compiled into a physics world with its event script."""
    rng = sequence_rng(cfg, index, attempt=attempt)
    noise_rng = sequence_rng(cfg, index, stream=DEPTH_NOISE_STREAM, attempt=attempt)
    look_rng = sequence_rng(cfg, index, stream=LOOK_STREAM, attempt=attempt)
    light_rng = sequence_rng(cfg, index, stream=LIGHT_STREAM, attempt=attempt)
    room = sample_room(cfg.scene, rng)
    appearance = sample_appearance(cfg.scene, room.bin_size, cfg.width, look_rng) if cfg.look == "realistic" else None
    pool, wanted = _objects(cfg)
    weights = np.array([SHELF_KIND_WEIGHT.get(a.kind, 1.0) if cfg.scene == "shelf" else 1.0 for a in pool])
    picks = rng.choice(len(pool), size=min(wanted, len(pool)), replace=False, p=weights / weights.sum())
    chosen = [pool[k] for k in picks]
    physics = Physics(compile_world(room, chosen, rng, cfg.width, cfg.height, appearance))
    if cfg.scene == "tabletop":
        protocol = Tabletop(physics, room, [a.kind for a in chosen], rng, cfg.rates)
    else:
        protocol = ShelfBin(physics, room, rng, cfg.rates)
    return Scene(room, appearance, chosen, physics, protocol, noise_rng, look_rng, light_rng)


def _sensed_frame(cfg: GenerateConfig, scene: Scene, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The frame the camera takes now: RGB and depth with the look's (or the plain) sensor effects,
    the object index of each pixel, and each object's visible fraction."""
    rgb = camera.rgb()
    depth = camera.depth()
    geoms = camera.geom_ids()
    ids = camera.instances(geoms)
    if scene.appearance is None:
        if cfg.depth_noise:
            depth = plain_depth_noise(depth, scene.noise_rng)
    else:
        if cfg.depth_noise:
            focal = camera.intrinsics[0, 0]
            depth = scene.appearance.depth.measure(depth, rgb, camera.specular(geoms), focal, scene.look_rng)
        rgb = scene.appearance.camera.apply(rgb, scene.look_rng)
    return rgb, depth, ids, camera.visible_fractions()


def _record_frames(cfg: GenerateConfig, scene: Scene, video_id: int, folder: Path) -> Recording:
    """Run the event script frame by frame, writing each frame's PNGs into `folder` and recording its
    objects' masks, poses and events."""
    recording = Recording()
    order, masks, physics = recording.order, recording.masks, scene.physics
    camera = Camera(physics, cfg.width, cfg.height)
    try:
        for t, events in enumerate(scene.protocol.frames(cfg.frames)):
            for i in events.added:
                order[i] = len(order) + 1
            if t > 0 and cfg.light_change and scene.light_rng.random() < cfg.light_change:
                lights, ambient = relight(scene.appearance.lights, scene.appearance.ambient, scene.light_rng)
                set_lights(physics.model, lights, ambient)
                recording.relit.append(t)
            rgb, depth, ids, visible = _sensed_frame(cfg, scene, camera)
            _write_png(folder / "rgb" / f"{t:05d}.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            _write_png(folder / "depth" / f"{t:05d}.png", np.clip(np.round(depth * 1000), 0, 65535).astype(np.uint16))
            for i in order:
                mask = ids == i
                seen = physics.active[i] and mask.sum() >= cfg.min_mask_pixels
                masks.setdefault(i, [None] * t).append(ytvis.encode_mask(mask) if seen else None)
            recording.frames.append(_frame_record(events, visible, physics, order, video_id))
    finally:
        camera.close()  # two offscreen renderers
    recording.intrinsics = camera.intrinsics
    return recording


def _frame_record(events, visible: dict, physics: Physics, order: dict[int, int], video_id: int) -> dict:
    """A frame's entry in the video record: the events before it and each visible object's pose, by annotation id."""
    oid = lambda i: video_id * 1000 + order[i]  # noqa: E731  annotation id of object index i
    return {
        "events": {
            "added": [oid(i) for i in events.added],
            "moved": [oid(i) for i in events.moved],
            "flipped": [oid(i) for i in events.flipped],
            "removed": [oid(i) for i in events.removed],
            "occluded": sorted(oid(i) for i, f in visible.items() if f < OCCLUDED_BELOW),
        },
        "occluder": events.occluder,
        "objects": {
            str(oid(i)): {"pose": _round(np.concatenate(physics.pose(i))), "visible_fraction": round(visible[i], 4)}
            for i in sorted(visible, key=lambda i: order[i])
        },
    }


def _video_record(cfg: GenerateConfig, index: int, name: str, video_id: int, scene: Scene,
                  recording: Recording) -> dict:
    """The YouTube-VIS video entry of sequence `index` (folder `name`), with the camera, room, objects and
    per-frame events stow adds."""
    room, appearance = scene.room, scene.appearance
    rot = camera_frame(room.eye, room.target)
    cam_to_world = np.eye(4)
    cam_to_world[:3, :3], cam_to_world[:3, 3] = rot, room.eye
    video = {
        "id": video_id,
        "width": cfg.width,
        "height": cfg.height,
        "length": cfg.frames,
        "file_names": [f"videos/{name}/rgb/{t:05d}.png" for t in range(cfg.frames)],
        "depth_file_names": [f"videos/{name}/depth/{t:05d}.png" for t in range(cfg.frames)],
        "depth_scale": 0.001,
        "scene": cfg.scene,
        "split": cfg.split,
        "seed": cfg.seed,
        "sequence_index": index,
        "camera": {
            "intrinsics": [_round(r) for r in recording.intrinsics],
            "cam_to_world": [_round(r) for r in cam_to_world],
            "convention": "OpenCV: x right, y down, z forward; world z up, metres",
            "fovy_degrees": round(room.fovy, 4),
        },
        "room": {
            "bin_size": _round(room.bin_size) if room.bin_size else None,
            "placement_region": _round(room.region),
            "lights": [_light_record(li) for li in (appearance.lights if appearance else room.lights)],
            "ambient": round(float(np.mean(appearance.ambient)) if appearance else room.ambient, 4),
        },
        "objects": [
            {"id": video_id * 1000 + k, "placement_order": k, **scene.chosen[i].metadata()}
            for i, k in sorted(recording.order.items(), key=lambda item: item[1])
        ],
        "frames": recording.frames,
    }
    if appearance is not None:  # plain videos keep the record they had before there were looks
        video["look"] = appearance.record()
    if cfg.light_change:  # and steady-light videos the one they had before the light could change
        video["relit_frames"] = recording.relit
    return video


def _annotations(cfg: GenerateConfig, video_id: int, recording: Recording) -> list[dict]:
    """One YouTube-VIS annotation per placed object, in placement order, with a mask or None in every frame."""
    annotations = []
    for i, k in sorted(recording.order.items(), key=lambda item: item[1]):
        segs = recording.masks[i] + [None] * (cfg.frames - len(recording.masks[i]))
        boxes = [ytvis.mask_area_and_box(s) if s else None for s in segs]
        annotations.append(
            {
                "id": video_id * 1000 + k,
                "video_id": video_id,
                "category_id": 1,
                "iscrowd": 0,
                "height": cfg.height,
                "width": cfg.width,
                "length": cfg.frames,
                "segmentations": segs,
                "areas": [b[0] if b else None for b in boxes],
                "bboxes": [b[1] if b else None for b in boxes],
            }
        )
    return annotations


def shard_indices(sequences: int, shard: tuple[int, int]) -> list[int]:
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard must be i/N with 0 <= i < N, not {i}/{n}")
    return [k for k in range(sequences) if k % n == i]


def _sequence_record(out: Path, k: int) -> Path:
    """Sequence k's record; sequence folders are renamed into place whole, so it exists once k is made."""
    return out / "videos" / f"{k:05d}" / "sequence.json"


def _manifest(cfg: GenerateConfig, shard: tuple[int, int]) -> dict:
    return {"format": FORMAT, "config": cfg.to_dict(), "shard": list(shard)}


def _recorded_manifest(out: Path) -> dict:
    old = ytvis.load(out / "dataset.json")
    old["config"] = _with_defaults(old["config"])
    return old


def dataset_complete(cfg: GenerateConfig, out: Path, shard: tuple[int, int] = (0, 1)) -> bool:
    """Whether `out` already holds this dataset (this shard's part of it) whole. Such a rerun reads it
    without the lock, so two jobs that start together on one finished dataset (two training runs of a
    recipe) do not refuse each other."""
    out = Path(out)
    if not ((out / "dataset.json").is_file() and (out / "annotations.json").is_file()):
        return False
    return _recorded_manifest(out) == _manifest(cfg, shard) and all(
        _sequence_record(out, k).exists() for k in shard_indices(cfg.sequences, shard))


def _check_or_write_manifest(cfg: GenerateConfig, out: Path, shard: tuple[int, int]) -> None:
    manifest = _manifest(cfg, shard)
    path = out / "dataset.json"
    if path.exists():
        if _recorded_manifest(out) != manifest:
            raise ValueError(
                f"{out} already holds a dataset made with other arguments ({path}); "
                "rerun with the same arguments to resume, or choose another --out"
            )
    else:
        for made in ("annotations.json", "videos"):  # without dataset.json, nothing says these match the arguments
            if (out / made).exists():
                raise ValueError(f"{out} holds {made} but no dataset.json, so stow generate cannot tell whether it was "
                                 "made with these arguments and would overwrite or reuse it; choose another --out")
        ytvis.write_json_atomic(path, manifest)


def write_annotations(out: Path, indices: list[int], info: dict) -> Path:
    """Join the finished sequences' records into out/annotations.json."""
    videos, annotations = [], []
    for k in indices:
        record = ytvis.load(_sequence_record(out, k))
        videos.append(record["video"])
        annotations += record["annotations"]
    path = out / "annotations.json"
    ytvis.write_json_atomic(path, ytvis.dataset_file(videos, annotations, info))
    return path


def _die_with_parent(parent: int) -> None:
    """Exit as soon as the parent is gone. A kill -9 of `stow generate` left its workers writing
    into the dataset, racing the rerun that the released folder lock lets in."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _start_worker(parent: int, pinned: bool) -> None:
    """Worker initializer: follow the parent out, and say so when the pinned kernels did not take."""
    _die_with_parent(parent)
    if pinned and not cpu_kernels.runs_reference_kernels():
        warnings.warn("stow generate's worker does not run the pinned numeric kernels (src/stow/sim/cpu_kernels.py; "
                      "e.g. NumPy built on MKL): its sequences may differ from other CPUs'")


def generate(cfg: GenerateConfig, out: Path, workers: int = 1, shard: tuple[int, int] = (0, 1), progress: bool = True) -> Path:
    """Make every missing sequence of `cfg` (this shard's slice), then write annotations.json."""
    out = Path(out)
    indices = shard_indices(cfg.sequences, shard)
    _objects(cfg)
    if dataset_complete(cfg, out, shard):
        return out / "annotations.json"
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):  # a second run into this folder would mix its sequences in
        _check_or_write_manifest(cfg, out, shard)
        for stale in (out / "videos").glob(".tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
        missing = [k for k in indices if not _sequence_record(out, k).exists()]
        bar = tqdm(total=len(indices), initial=len(indices) - len(missing), unit="seq", disable=not progress,
                   desc=f"{cfg.scene}/{cfg.split}")
        start, frames_done = time.perf_counter(), 0

        def done(frames: int) -> None:
            nonlocal frames_done
            frames_done += frames
            bar.update(1)
            bar.set_postfix(frames_per_s=f"{frames_done / (time.perf_counter() - start):.1f}")

        reference = cpu_kernels.reference_environment()
        if reference is None:
            warnings.warn("this CPU has no AVX2 and FMA, so stow generate runs other numeric kernels than the ones "
                          "the published datasets were made with; a seed's sequences may differ from theirs",
                          stacklevel=2)
        try:
            if workers <= 1 and reference is None:
                for k in missing:
                    done(make_sequence(cfg, k, out))
            else:  # even one worker: only a new process loads the pinned kernels
                with cpu_kernels.environment(reference or {}), \
                     ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_start_worker,
                                         initargs=(os.getpid(), reference is not None)) as pool:
                    pending = {pool.submit(make_sequence, cfg, k, out) for k in missing}
                    try:
                        while pending:
                            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                            for f in finished:
                                done(f.result())
                    except BaseException:
                        for f in pending:
                            f.cancel()
                        raise
        finally:
            bar.close()
        info = {"description": f"stow synthetic {cfg.scene} {cfg.split}", "format": FORMAT, "shard": list(shard)}
        return write_annotations(out, indices, info)


def merge(out: Path, parts: list[Path]) -> Path:
    """Join shard folders of one dataset into `out` (copies their sequences)."""
    out = Path(out)
    manifests = [ytvis.load(Path(p) / "dataset.json") for p in parts]
    for part, manifest in zip(parts, manifests):
        if _with_defaults(manifest["config"]) != _with_defaults(manifests[0]["config"]):
            raise ValueError(
                f"{part} was made with different arguments than {parts[0]} (see their dataset.json); "
                "only shards of one dataset merge"
            )
    cfg = GenerateConfig.from_dict(manifests[0]["config"])
    seen: dict[int, Path] = {}
    for part in parts:
        for seq in sorted((Path(part) / "videos").glob("[0-9]*")):
            if (seq / "sequence.json").exists():
                seen.setdefault(int(seq.name), seq)
    missing = sorted(set(range(cfg.sequences)) - set(seen))
    if missing:
        raise ValueError(f"the shards lack {len(missing)} sequences (first: {missing[0]}); finish them before merging")
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        _check_or_write_manifest(cfg, out, (0, 1))
        for k, seq in sorted(seen.items()):
            target = out / "videos" / seq.name
            if not target.exists():
                tmp = out / "videos" / f".tmp-{seq.name}"
                shutil.rmtree(tmp, ignore_errors=True)
                shutil.copytree(seq, tmp)
                tmp.rename(target)
        info = {"description": f"stow synthetic {cfg.scene} {cfg.split}", "format": FORMAT, "shard": [0, 1]}
        return write_annotations(out, list(range(cfg.sequences)), info)
