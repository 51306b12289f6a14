"""One pick trial's scene: unseen objects stowed one at a time into a shelf bin (or onto a table) with
the generator's physics and events, an RGB-D snapshot in the generator's realistic look after each
placement, and the placement the robot is asked for. The trial keeps its simulation, with a suction
cup parked out of view, so picks can start from its last snapshot.

Trial `index` of (seed, scene, level) depends on nothing else: every run, method and machine sees
the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stow.robot.levels import LEVELS, Level
from stow.robot.suction import SuctionCup, add_cup
from stow.sim.assets import object_pool
from stow.sim.generate import ATTEMPTS, SCENES, SHELF_KIND_WEIGHT
from stow.sim.look import Appearance, sample_appearance
from stow.sim.physics import Physics
from stow.sim.protocols import SettleError, ShelfBin, Tabletop
from stow.sim.render import Camera
from stow.sim.world import camera_frame, sample_room, world_spec

VISIBLE_PIXELS = 10  # as in the generator's annotations: fewer visible pixels and an object is hidden
SHELF_SPARE_OBJECTS = 12  # candidates beyond the bin's capacity, for those that do not fit it
LIFT_DIRECTION = {"tabletop": np.array([0.0, 0.0, 1.0]),  # up from the table
                  "shelf": np.array([0.0, -1.0, 0.0])}  # out of the bin, towards the aisle and the camera
SCENE_STREAM, LOOK_STREAM = 0, 1


@dataclass
class Trial:
    scene: str
    level: str
    index: int
    images: list[np.ndarray]  # RGB after each snapshot, as the camera gives them
    depths: list[np.ndarray]  # metres (0 = no reading), as the depth sensor gives them
    placements: list[tuple[int, int]]  # (snapshot, pool index) of each placement, in order
    k: int  # the placement asked for, 1 = placed first
    truths: list[np.ndarray]  # per snapshot, the pool index of the object each pixel shows, -1 for none
    intrinsics: np.ndarray
    cam_to_world: np.ndarray  # 4x4, OpenCV camera convention
    physics: Physics  # at the last snapshot
    cup: SuctionCup
    camera: Camera
    appearance: Appearance

    @property
    def truth(self) -> np.ndarray:
        """The last snapshot's ground truth, which the robot's answer is scored on."""
        return self.truths[-1]

    @property
    def target(self) -> int:
        """Pool index of the object placed k-th."""
        return self.placements[self.k - 1][1]

    @property
    def target_frame(self) -> int:
        """The snapshot taken right after the k-th placement."""
        return self.placements[self.k - 1][0]

    @property
    def target_visible(self) -> bool:
        return bool(self.physics.active[self.target]) and int((self.truth == self.target).sum()) >= VISIBLE_PIXELS

    @property
    def lift(self) -> np.ndarray:
        return LIFT_DIRECTION[self.scene]

    def photograph(self) -> np.ndarray:
        """An RGB picture of the scene as it is now, through the trial's camera effects (for people:
        the effects' noise is drawn from a stream of its own, so the trial's frames do not change)."""
        return self.appearance.camera.apply(self.camera.rgb(), np.random.default_rng(0))

    def save_state(self) -> np.ndarray:
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.physics.model, spec))
        mujoco.mj_getState(self.physics.model, self.physics.data, state, spec)
        return state

    def restore_state(self, state: np.ndarray) -> None:
        mujoco.mj_setState(self.physics.model, self.physics.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.physics.model, self.physics.data)

    def close(self) -> None:
        self.camera.close()


def trial_rng(seed: int, scene: str, level: Level, index: int, stream: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([seed, SCENES.index(scene), list(LEVELS).index(level.name), index, stream, attempt])


def make_trial(scene: str, level: Level, seed: int, index: int, width: int = 320, height: int = 240) -> Trial:
    """Stow, photograph and draw k; a scene that cannot be settled is drawn again, as the generator does."""
    if scene not in SCENES:
        raise ValueError(f"--scene must be one of {SCENES}, not {scene!r}")
    error = None
    for attempt in range(ATTEMPTS):
        try:
            return _make_trial(scene, level, seed, index, width, height, attempt)
        except SettleError as e:
            error = e
    raise RuntimeError(f"trial {index} of --seed {seed} ({scene}, {level.name}) could not be settled in "
                       f"{ATTEMPTS} attempts: {error}") from error


def _make_trial(scene: str, level: Level, seed: int, index: int, width: int, height: int, attempt: int) -> Trial:
    rng = trial_rng(seed, scene, level, index, SCENE_STREAM, attempt)
    look_rng = trial_rng(seed, scene, level, index, LOOK_STREAM, attempt)
    room = sample_room(scene, rng)
    appearance = sample_appearance(scene, room.bin_size, width, look_rng)
    pool = object_pool("test", ("procedural",))  # objects no network was trained on
    objects = level.objects[scene]
    wanted = objects if scene == "tabletop" else objects + SHELF_SPARE_OBJECTS
    weights = np.array([SHELF_KIND_WEIGHT.get(a.kind, 1.0) if scene == "shelf" else 1.0 for a in pool])
    chosen = [pool[i] for i in rng.choice(len(pool), size=wanted, replace=False, p=weights / weights.sum())]
    spec = world_spec(room, chosen, rng, width, height, appearance)
    add_cup(spec)
    physics = Physics(spec.compile())
    if scene == "tabletop":
        frames = Tabletop(physics, room, [a.kind for a in chosen], rng, level.rates).frames(level.frames(scene), objects)
    else:
        frames = ShelfBin(physics, room, rng, level.rates, capacity=objects).frames(level.frames(scene), fill_first=False)
    camera = Camera(physics, width, height)
    images, depths, truths, placements = [], [], [], []
    try:
        for t, events in enumerate(frames):
            placements += [(t, i) for i in events.added]
            if t == level.frames(scene) - 1:
                physics.park_occluder()  # the robot takes its last look with no arm in the way
            rgb, depth, geoms = camera.rgb(), camera.depth(), camera.geom_ids()
            depth = appearance.depth.measure(depth, rgb, camera.specular(geoms), camera.intrinsics[0, 0], look_rng)
            images.append(appearance.camera.apply(rgb, look_rng))
            depths.append(np.round(depth * 1000).astype(np.float32) / 1000)  # millimetres, as the datasets hold it
            truths.append(camera.instances(geoms).astype(np.int16))
    except BaseException:
        camera.close()
        raise
    cam_to_world = np.eye(4)
    cam_to_world[:3, :3], cam_to_world[:3, 3] = camera_frame(room.eye, room.target), room.eye
    k = int(rng.integers(1, len(placements) + 1))
    return Trial(scene, level.name, index, images, depths, placements, k, truths, camera.intrinsics.copy(),
                 cam_to_world, physics, SuctionCup(physics), camera, appearance)
