"""Event scripts: what happens to the scene between two snapshots, for the tabletop and the shelf bin.

A protocol drives a `Physics` pool frame by frame and says, for each frame, which objects were
added, moved, flipped or removed since the previous snapshot and whether an occluder is in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stow.sim.physics import Physics, matrix_from_quat, quat_from_matrix
from stow.sim.world import Room, camera_frame

MAX_PENETRATION = 0.004  # metres; deeper contacts after settling count as interpenetration
ROUND_KINDS = ("can", "bottle", "tube")


class SettleError(RuntimeError):
    """The scene could not be settled without interpenetration; another random draw may succeed."""


@dataclass
class EventRates:
    """Per-frame probabilities of each change; removals and the occluder can be switched off."""

    move: float = 0.3  # each object on the table / in the bin
    flip: float = 0.15  # each object
    insert: float = 0.7  # shelf only: a new object stowed, while there is room
    remove: float = 0.05  # one object picked out
    occlude: float = 0.08  # an arm stand-in in view for this snapshot


@dataclass
class FrameEvents:
    added: list[int] = field(default_factory=list)
    moved: list[int] = field(default_factory=list)
    flipped: list[int] = field(default_factory=list)
    removed: list[int] = field(default_factory=list)
    occluder: bool = False


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def place_occluder(physics: Physics, room: Room, rng: np.random.Generator) -> None:
    """Put the arm stand-in between the camera and a random point of the scene."""
    x0, x1, y0, y1 = room.region
    target = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(0.02, 0.12)])
    view = target - room.eye
    hand = room.eye + view * rng.uniform(0.45, 0.75)
    right, down, forward = camera_frame(room.eye, target).T
    angle = rng.uniform(-0.6 * np.pi, 0.6 * np.pi)  # the arm enters from the top or a side of the image
    arm = -down * math.cos(angle) + right * math.sin(angle)
    z = arm / np.linalg.norm(arm)
    x = np.cross(forward, z)
    x /= np.linalg.norm(x)
    physics.place_occluder(hand, quat_from_matrix(np.stack([x, np.cross(z, x), z], axis=1)))


class Tabletop:
    """The paper's tabletop protocol: the first two thirds of the frames each add one object (10 of
    15), existing objects are shuffled (moved or flipped) between frames, the rest only shuffle."""

    def __init__(self, physics: Physics, room: Room, kinds: list[str], rng: np.random.Generator, rates: EventRates):
        self.physics, self.room, self.kinds, self.rng, self.rates = physics, room, kinds, rng, rates

    @staticmethod
    def objects_needed(frames: int) -> int:
        return math.ceil(2 * frames / 3)

    def _resting_rotation(self, index: int) -> np.ndarray:
        """A random resting orientation: one of the object's faces (or its round side) down, random yaw."""
        rng = self.rng
        round_upright = self.kinds[index] in ROUND_KINDS and rng.random() < 0.6
        up = 2 if round_upright else int(rng.integers(3))  # which local axis points up
        if up == 2:
            upside_down = rng.random() < (0.15 if round_upright else 0.5)
            tilt = _rotation(np.array([1.0, 0, 0]), np.pi) if upside_down else np.eye(3)
        else:
            tilt = _rotation(np.cross(np.eye(3)[up], [0, 0, 1.0]), rng.choice([np.pi / 2, -np.pi / 2]))
        wobble = _rotation(rng.normal(size=3), np.radians(rng.uniform(0, 4)))  # no balancing on an edge
        return wobble @ _rotation(np.array([0, 0, 1.0]), rng.uniform(0, 2 * np.pi)) @ tilt

    def _drop(self, index: int, rot: np.ndarray, xy: np.ndarray | None = None) -> None:
        """Hold the object above whatever lies under it, then let it go."""
        x0, x1, y0, y1 = self.room.region
        if xy is None:
            xy = np.array([self.rng.uniform(x0, x1), self.rng.uniform(y0, y1)])
        quat = quat_from_matrix(rot)
        half = self.physics.world_half_extents(index, quat)
        reach = np.linalg.norm(half[:2]) + 0.15
        z = self.physics.top_z(exclude=index, near_xy=xy, radius=reach) + half[2] + 0.005
        self.physics.set_pose(index, [xy[0], xy[1], z], quat)

    def _on_table(self, index: int) -> bool:
        x0, x1, y0, y1 = self.room.region
        pos, _ = self.physics.pose(index)
        margin = 0.12
        return x0 - margin < pos[0] < x1 + margin and y0 - margin < pos[1] < y1 + margin and pos[2] > 0

    def _settle_and_repair(self, changed: list[int]) -> list[int]:
        """Settle; objects that fell off or interpenetrate are dropped again elsewhere. Returns the
        objects dropped again, so the frame's events can report them as moved."""
        repaired: set[int] = set()
        for _ in range(8):
            self.physics.settle()
            bad = [int(i) for i in np.flatnonzero(self.physics.active) if not self._on_table(i)]
            if not bad and self.physics.max_penetration() > MAX_PENETRATION:
                bad = changed
            if not bad:
                return sorted(repaired)
            for i in bad:
                self._drop(i, self._resting_rotation(i))
            repaired.update(bad)
        raise SettleError("could not settle the tabletop scene without interpenetration")

    def frames(self, count: int, adding: int | None = None):
        """Yield one `FrameEvents` per frame, with the scene settled for that snapshot; the first
        `adding` frames (default objects_needed(count)) each add one object."""
        rng, rates, physics = self.rng, self.rates, self.physics
        n_add = self.objects_needed(count) if adding is None else adding
        for t in range(count):
            events = FrameEvents()
            present = [int(i) for i in np.flatnonzero(physics.active)]
            if present:
                for i in present:
                    if rng.random() < rates.move:
                        events.moved.append(i)
                    elif rng.random() < rates.flip:
                        events.flipped.append(i)
                if len(present) > 2 and rng.random() < rates.remove:
                    events.removed.append(int(rng.choice(present)))
                if t >= n_add and not (events.moved or events.flipped or events.removed):
                    events.moved.append(int(rng.choice(present)))  # a snapshot always follows a change
            for i in events.removed:
                physics.park(i)
            events.moved = [i for i in events.moved if i not in events.removed]
            events.flipped = [i for i in events.flipped if i not in events.removed]
            for i in events.moved:
                self._drop(i, self._resting_rotation(i))
            for i in events.flipped:
                pos, quat = physics.pose(i)
                axis = np.array([math.cos(a := rng.uniform(0, 2 * np.pi)), math.sin(a), 0.0])
                self._drop(i, _rotation(axis, np.pi) @ matrix_from_quat(quat), pos[:2] + rng.normal(0, 0.02, 2))
            if t < n_add:
                events.added.append(t)
                self._drop(t, self._resting_rotation(t))
            changed = events.added + events.moved + events.flipped
            events.moved += [i for i in self._settle_and_repair(changed) if i not in changed]
            if rng.random() < rates.occlude:
                events.occluder = True
                place_occluder(physics, self.room, rng)
            yield events
            physics.park_occluder()


class ShelfBin:
    """The paper's shelf-bin protocol: objects stand "akin to books", shortest side along the row,
    in slots from the left wall. A slot may hold a shorter object in front of a taller one, so every
    object keeps a visible face while neighbours hide much of it. Frames start once the bin is nearly
    full; between frames an object may be stowed, flipped, relocated or picked out."""

    FRONT_SHARE = 0.4  # chance that a new or relocated object goes in front of a taller one

    def __init__(self, physics: Physics, room: Room, rng: np.random.Generator, rates: EventRates,
                 capacity: int | None = None):
        self.physics, self.room, self.rng, self.rates = physics, room, rng, rates
        self.capacity = int(rng.integers(3, 6)) if capacity is None else capacity  # the paper's 3 to 5 objects per bin
        self.slots: list[list[int]] = []  # left to right; each slot back to front
        self.rotation: dict[int, np.ndarray] = {}
        self.gap: dict[int, float] = {}  # space left of a slot's back object
        self.depth_share: dict[int, float] = {}  # where a lone object stands in the free depth (0 = back)
        self.unused = [  # objects that stand in the bin and are not lost in it
            i for i in range(physics.count)
            if self.fits(physics.half_extents[i], room.bin_size) and 2 * physics.half_extents[i].max() > 0.6 * room.bin_size[2]
        ]
        # stow first the objects whose thickness lets `capacity` of them fill the bin's width
        target = room.bin_size[0] / (self.capacity + 0.5)
        closeness = {i: abs(2 * physics.half_extents[i].min() - target) * rng.uniform(0.7, 1.3) for i in self.unused}
        self.unused.sort(key=closeness.get)

    @staticmethod
    def book_rotation(half: np.ndarray, bin_size: tuple[float, float, float]) -> np.ndarray | None:
        """Rotation that turns the object's shortest side along the row (x), its longest side up if
        it fits the bin's height, else into the bin's depth; None if the object does not fit."""
        width, depth, height = bin_size
        short, mid, long_ = np.argsort(half)
        for up, into in ((long_, mid), (mid, long_)):
            if 2 * half[up] < height - 0.02 and 2 * half[into] < depth and 2 * half[short] < width / 2.5:
                rot = np.zeros((3, 3))
                rot[0, short], rot[1, into], rot[2, up] = 1, 1, 1
                if np.linalg.det(rot) < 0:
                    rot[0, short] = -1
                return rot
        return None

    @classmethod
    def fits(cls, half: np.ndarray, bin_size) -> bool:
        return cls.book_rotation(half, bin_size) is not None

    @property
    def stowed(self) -> list[int]:
        return [i for slot in self.slots for i in slot]

    def _half(self, index: int) -> np.ndarray:
        return self.physics.world_half_extents(index, quat_from_matrix(self.rotation[index]))

    def _width(self, slots: list[list[int]]) -> float:
        return sum(self.gap[slot[0]] + max(2 * self._half(i)[0] for i in slot) for slot in slots)

    def _lay_out(self) -> None:
        """Pose every object from the left wall, back to front within a slot, then let the bin settle."""
        width, depth, _ = self.room.bin_size
        x = -width / 2
        for slot in self.slots:
            slot_half = max(self._half(i)[0] for i in slot)
            x += self.gap[slot[0]] + slot_half
            halves = [self._half(i) for i in slot]
            free = depth - sum(2 * h[1] for h in halves) - 0.004 * len(slot)
            y = depth - (self.depth_share[slot[0]] * max(0.0, free) if len(slot) == 1 else 0.002)
            for i, half in zip(slot, halves):
                y -= half[1]
                self.physics.set_pose(i, [x, y, half[2] + 0.003], quat_from_matrix(self.rotation[i]))
                y -= half[1] + 0.004
            x += slot_half
        for _ in range(3):
            self.physics.settle()
            if self.physics.max_penetration() <= MAX_PENETRATION:
                return
            for slot in self.slots:  # widen the gaps and try again
                self.gap[slot[0]] += 0.004
        raise SettleError("could not settle the shelf bin without interpenetration")

    def _front_slot(self, index: int, slots: list[list[int]]) -> list[int] | None:
        """A slot this object can stand in front of: taller objects behind, room in the depth."""
        half, depth = self._half(index), self.room.bin_size[1]
        options = [
            slot for slot in slots
            if all(self._half(j)[2] > half[2] + 0.02 for j in slot)
            and sum(2 * self._half(j)[1] + 0.004 for j in slot) + 2 * half[1] < depth - 0.004
        ]
        return options[int(self.rng.integers(len(options)))] if options else None

    def _put(self, index: int) -> bool:
        """Stand an object in the bin: in front of a taller one, or in a new slot at a random place."""
        slots = [list(s) for s in self.slots]
        front = self._front_slot(index, slots) if self.rng.random() < self.FRONT_SHARE else None
        if front is not None:
            front.append(index)
        else:
            slots.insert(int(self.rng.integers(len(slots) + 1)), [index])
        if self._width(slots) > self.room.bin_size[0] - 0.005:
            return False
        self.slots = slots
        self.depth_share[index] = float(self.rng.uniform(0.0, 0.35))  # near the back, like books: none hides another whole
        return True

    def _take(self, index: int) -> None:
        slot = next(s for s in self.slots if index in s)
        slot.remove(index)
        if slot:
            self.gap[slot[0]] = max(self.gap[slot[0]], self.gap.get(index, 0.0))
        self.slots = [s for s in self.slots if s]

    def _relocate(self, index: int) -> bool:
        """Take an object out and stand it somewhere else in the bin; False if no other place fits."""
        before = [list(slot) for slot in self.slots]
        gaps, shares = dict(self.gap), dict(self.depth_share)
        for _ in range(4):
            self._take(index)
            if self._put(index) and self.slots != before:
                return True
            self.slots, self.gap, self.depth_share = [list(slot) for slot in before], dict(gaps), dict(shares)
        return False

    def _stow(self, index: int) -> bool:
        """Insert a new object if the bin has room for it."""
        if len(self.stowed) >= self.capacity:
            return False
        self.rotation[index] = self.book_rotation(self.physics.half_extents[index], self.room.bin_size)
        if self.rng.random() < 0.5:
            self.rotation[index] = _rotation(np.array([0, 0, 1.0]), np.pi) @ self.rotation[index]
        self.gap[index] = float(self.rng.uniform(0.002, 0.02))
        if not self._put(index):
            return False
        self.unused.remove(index)
        return True

    def _stow_next(self) -> int | None:
        """Stow the first unused object that fits, in the order of `unused`; None if none fits."""
        return next((i for i in list(self.unused) if self._stow(i)), None)

    def frames(self, count: int, fill_first: bool = True):
        """Yield one `FrameEvents` per frame. The first frame shows the bin filled until nearly full,
        or with `fill_first=False` holding one object, as when each stow is photographed."""
        rng, rates = self.rng, self.rates
        first = FrameEvents()
        while (len(self.stowed) < (max(3, self.capacity - 1) if fill_first else 1)
               and (added := self._stow_next()) is not None):
            first.added.append(added)  # fill until nearly full
        if not first.added:
            raise ValueError(
                "none of this sequence's objects fits its shelf bin (too big, or too small to see), "
                "so shelf scenes need bin-sized objects such as the procedural ones"
            )
        self._lay_out()
        yield first
        for _ in range(count - 1):
            self.physics.park_occluder()
            events = FrameEvents()
            if len(self.stowed) > 2 and rng.random() < rates.remove:
                picked = int(rng.choice(self.stowed))
                self._take(picked)
                self.physics.park(picked)
                events.removed.append(picked)
            for i in self.stowed:
                if rng.random() < rates.flip:
                    axis = np.eye(3)[int(rng.choice([1, 2]))]  # upside down, or back to front
                    self.rotation[i] = _rotation(axis, np.pi) @ self.rotation[i]
                    events.flipped.append(i)
                if rng.random() < rates.move and len(self.stowed) > 1 and self._relocate(i):
                    events.moved.append(i)
            if self.unused and rng.random() < rates.insert and (added := self._stow_next()) is not None:
                events.added.append(added)
            if not (events.added or events.moved or events.flipped or events.removed):
                i = int(rng.choice(self.stowed))
                self.rotation[i] = _rotation(np.array([0, 0, 1.0]), np.pi) @ self.rotation[i]
                events.flipped.append(i)
            self._lay_out()
            if rng.random() < rates.occlude:
                events.occluder = True
                place_occluder(self.physics, self.room, rng)
            yield events
