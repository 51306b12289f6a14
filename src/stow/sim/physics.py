"""Placing, parking and settling the object pool of one compiled world."""

from __future__ import annotations

import mujoco
import numpy as np

from stow.sim.world import OCCLUDER_PARK, park_position

SETTLE_LINEAR = 0.01  # m/s: an object slower than this, and
SETTLE_ANGULAR = 0.1  # rad/s: turning slower than this, counts as at rest
STILL_CHECKS = 6  # ... in this many checks in a row, 0.05 s apart
MAX_SETTLE_SECONDS = 4.0


def quat_from_matrix(rot: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot, dtype=np.float64).ravel())
    return quat


def matrix_from_quat(quat: np.ndarray) -> np.ndarray:
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=np.float64))
    return rot.reshape(3, 3)


class Physics:
    """The pool of free bodies named obj0..objN-1 in a compiled world, and what can be done to them."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self.count = sum(1 for b in range(model.nbody) if model.body(b).name.startswith("obj"))
        self.body_ids = np.array([model.body(f"obj{i}").id for i in range(self.count)], dtype=int)
        self.qpos_adr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.body_ids], dtype=int)
        self.dof_adr = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in self.body_ids], dtype=int)
        self.active = np.zeros(self.count, dtype=bool)
        self.occluder_mocap = model.body_mocapid[model.body("occluder").id]
        mujoco.mj_forward(model, self.data)
        self.half_extents = np.array([self._local_half_extents(i) for i in range(self.count)])
        self.geom_object = self._geom_object_index()
        for i in range(self.count):
            self.park(i)
        self.park_occluder()

    def _local_half_extents(self, index: int) -> np.ndarray:
        """Half sizes of the object's bounding box in its own body frame (from MuJoCo's geom AABBs)."""
        body = self.body_ids[index]
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for g in np.flatnonzero(self.model.geom_bodyid == body):
            centre, half = self.model.geom_aabb[g, :3], self.model.geom_aabb[g, 3:]
            rot = matrix_from_quat(self.model.geom_quat[g])
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half + centre
            corners = corners @ rot.T + self.model.geom_pos[g]
            lo, hi = np.minimum(lo, corners.min(0)), np.maximum(hi, corners.max(0))
        # bodies are placed by their frame origin; asymmetric parts keep it near the box centre
        return np.maximum(np.abs(lo), np.abs(hi))

    def _geom_object_index(self) -> np.ndarray:
        """For each geom id, the pool index of the object it belongs to, or -1."""
        lookup = np.full(self.model.ngeom, -1, dtype=int)
        for i, body in enumerate(self.body_ids):
            lookup[self.model.geom_bodyid == body] = i
        return lookup

    def pose(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        adr = self.qpos_adr[index]
        return self.data.qpos[adr : adr + 3].copy(), self.data.qpos[adr + 3 : adr + 7].copy()

    def set_pose(self, index: int, pos, quat) -> None:
        adr, dof = self.qpos_adr[index], self.dof_adr[index]
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = np.asarray(quat) / np.linalg.norm(quat)
        self.data.qvel[dof : dof + 6] = 0
        self.model.body_gravcomp[self.body_ids[index]] = 0.0
        self.active[index] = True

    def park(self, index: int) -> None:
        self.set_pose(index, park_position(index), [1, 0, 0, 0])
        self.model.body_gravcomp[self.body_ids[index]] = 1.0  # parked bodies float, far apart, untouched
        self.active[index] = False

    def place_occluder(self, pos, quat) -> None:
        self.data.mocap_pos[self.occluder_mocap] = pos
        self.data.mocap_quat[self.occluder_mocap] = quat
        mujoco.mj_kinematics(self.model, self.data)  # renders read body poses, not mocap targets

    def park_occluder(self) -> None:
        self.place_occluder(OCCLUDER_PARK, [1, 0, 0, 0])

    def world_half_extents(self, index: int, quat) -> np.ndarray:
        """Half sizes of the object's world-aligned bounding box at orientation `quat`."""
        return np.abs(matrix_from_quat(quat)) @ self.half_extents[index]

    def settle(self) -> float:
        """Step until every active object is at rest (or a time cap); returns simulated seconds."""
        model, data = self.model, self.data
        steps = int(MAX_SETTLE_SECONDS / model.opt.timestep)
        active_dofs = np.concatenate([np.arange(d, d + 6) for d in self.dof_adr[self.active]]) if self.active.any() else []
        still = 0
        for step in range(steps):
            mujoco.mj_step(model, data)
            if step % 25 == 24 and len(active_dofs):
                vel = data.qvel[active_dofs].reshape(-1, 6)
                resting = np.abs(vel[:, :3]).max() < SETTLE_LINEAR and np.abs(vel[:, 3:]).max() < SETTLE_ANGULAR
                still = still + 1 if resting else 0
                if still >= STILL_CHECKS:
                    break
        for i in np.flatnonzero(self.active):
            self.data.qvel[self.dof_adr[i] : self.dof_adr[i] + 6] = 0
        mujoco.mj_forward(model, data)
        return (step + 1) * model.opt.timestep

    def max_penetration(self) -> float:
        """Deepest contact penetration (metres, >= 0) involving an active object."""
        deepest = 0.0
        for c in self.data.contact[: self.data.ncon]:
            objs = self.geom_object[[c.geom1, c.geom2]]
            if (objs >= 0).any() and self.active[objs[objs >= 0]].all():
                deepest = max(deepest, -float(c.dist))
        return deepest

    def top_z(self, exclude: int | None = None, near_xy=None, radius: float = np.inf) -> float:
        """Highest point of active objects (world z) whose centre lies within `radius` of `near_xy`."""
        top = 0.0
        for i in np.flatnonzero(self.active):
            if i == exclude:
                continue
            pos, quat = self.pose(i)
            if near_xy is not None and np.linalg.norm(pos[:2] - near_xy) > radius:
                continue
            top = max(top, pos[2] + self.world_half_extents(i, quat)[2])
        return top
