"""A simulated suction cup: approach along the surface normal, switch on at contact, check the seal,
carry the object away, and see what came with it.

The cup is a free body of 0.5 kg, gravity-compensated and welded to a mocap target that the pick
moves (a mocap body cannot push back, so it would crush what it touches). Only its lip collides:
eight 3 mm spheres on a 12 mm ring, each on a sprung slide along the cup's axis (LIP_TRAVEL either
way), as a bellows lip gives, so the rim can close onto a curved surface; an `adhesion` actuator per
lip point pulls on its contacts while suction is on. Lip points collide with objects, not with one
another (contype 2, conaffinity 1), or the adhesion would be spent on their mutual contacts. Under
MuJoCo 4 a contact beyond a geom's margin but within its gap is reported but inactive
(contact.exclude), so margin 0 and gap 4 mm let adhesion reach, and the seal check see, a lip point
up to 4 mm from a surface without that point holding anything off. The seal is a rule on top of the
physics, as a vacuum gauge would be: adhesion alone lifts objects that a real, leaking cup would drop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from stow.sim.physics import Physics, quat_from_matrix

PARK = (0.0, 30.0, -20.0)  # where the cup waits out of view (objects park along x, the occluder at y = -30)
RIM_POINTS = 8
RIM_RADIUS = 0.012  # metres, ring of the lip spheres' centres
RIM_SPHERE = 0.003
RIM_GAP = 0.004  # contacts are reported (and pulled on) this far out, inactive
RIM_FRICTION = 1.2
LIP_MASS, LIP_TRAVEL, LIP_STIFFNESS, LIP_DAMPING = 0.005, 0.004, 500.0, 2.0  # kg, m either way, N/m, N s/m
MASS = 0.5  # kg, lip included
ADHESION_GAIN = 30.0  # newtons at full suction, over the whole lip
WELD_SOLREF = 0.004

STANDOFF = 0.06  # the approach starts this far out along the normal
FAST, SLOW, SLOW_FOR = 0.10, 0.02, 0.01  # m/s, m/s, and the last metres at the slow speed
OVERSHOOT = 0.02  # the approach gives up this far past the expected surface
SEAL_WAIT, SEAL_DISTANCE, SEAL_POINTS = 0.1, 0.002, 7  # s; rim points within this of one object make a seal
LIFT, LIFT_TIME, HOLD_TIME = 0.15, 1.0, 0.5  # m along the lift direction in s, then held
LIFTED = 0.09  # m: an object carried this far counts as lifted


def add_cup(spec: mujoco.MjSpec) -> None:
    """Add the cup, its mocap target, the weld and the suction actuators to a world spec. The cup's
    +z axis points out of the lip, the way it approaches; the lip at rest lies in its z = 0 plane."""
    spec.worldbody.add_body(name="cup_target", mocap=True, pos=PARK)
    cup = spec.worldbody.add_body(name="cup", pos=PARK, gravcomp=1)
    cup.add_freejoint(name="cup")
    look = dict(contype=0, conaffinity=0, rgba=[0.25, 0.3, 0.35, 1])
    cup.add_geom(name="cup_bellows", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[RIM_RADIUS + RIM_SPHERE, 0.012, 0],
                 pos=[0, 0, -0.014], mass=MASS - RIM_POINTS * LIP_MASS - 0.02, **look)
    cup.add_geom(name="cup_shaft", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, 0.1, 0], pos=[0, 0, -0.126],
                 mass=0.02, **look)
    for k in range(RIM_POINTS):
        angle = 2 * np.pi * k / RIM_POINTS
        lip = cup.add_body(name=f"cup_lip{k}", pos=[RIM_RADIUS * np.cos(angle), RIM_RADIUS * np.sin(angle), 0], gravcomp=1)
        lip.add_joint(name=f"cup_lip{k}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], range=[-LIP_TRAVEL, LIP_TRAVEL],
                      limited=mujoco.mjtLimited.mjLIMITED_TRUE, stiffness=LIP_STIFFNESS, damping=LIP_DAMPING)
        lip.add_geom(name=f"cup_rim{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[RIM_SPHERE, 0, 0], mass=LIP_MASS,
                     friction=[RIM_FRICTION, 0.02, 0.002], margin=0.0, gap=RIM_GAP, contype=2, conaffinity=1,
                     rgba=[0.1, 0.1, 0.1, 1])
        suction = spec.add_actuator(name=f"suction{k}", target=f"cup_lip{k}", trntype=mujoco.mjtTrn.mjTRN_BODY)
        suction.set_to_adhesion(gain=ADHESION_GAIN / RIM_POINTS)
        suction.ctrlrange = [0, 1]
    # data: anchor, relative position, relative quaternion (identity: the cup sits at its target), torque
    # scale, and 0 for "relpose given". A spec's default data is not the XML's (it would offset the weld).
    spec.add_equality(name="cup_weld", type=mujoco.mjtEq.mjEQ_WELD, name1="cup", name2="cup_target",
                      objtype=mujoco.mjtObj.mjOBJ_BODY, solref=[WELD_SOLREF, 1], active=False,  # on for picks only
                      data=[0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0])


@dataclass
class PickResult:
    """What a pick did: where the approach stopped, the rim points sealed on the best object (its pool
    index, or -1), and the objects carried at least LIFTED along the lift direction."""

    contact: bool = False
    sealed_points: int = 0
    sealed_object: int = -1
    lifted: list[int] = field(default_factory=list)

    @property
    def failure(self) -> str | None:
        """Why the pick failed the cup's own checks, or None when it lifted something."""
        if not self.contact:
            return "no contact"
        if self.sealed_points < SEAL_POINTS:
            return "no seal"
        return None if self.lifted else "dropped"


def _rotation_to(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is `axis` (unit)."""
    helper = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, axis)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(axis, x), axis], axis=1)


class SuctionCup:
    """The cup of a world built with add_cup, driven through its mocap target."""

    def __init__(self, physics: Physics):
        self.physics = physics
        model = physics.model
        self.body = model.body("cup").id
        self.mocap = model.body_mocapid[model.body("cup_target").id]
        self.qpos = model.jnt_qposadr[model.body_jntadr[self.body]]
        self.dof = model.jnt_dofadr[model.body_jntadr[self.body]]
        self.rim_point = np.full(model.ngeom, -1)  # geom id -> its rim point, or -1
        self.rim_point[[model.geom(f"cup_rim{k}").id for k in range(RIM_POINTS)]] = np.arange(RIM_POINTS)
        self.suction = np.array([model.actuator(f"suction{k}").id for k in range(RIM_POINTS)])
        lips = [model.joint(f"cup_lip{k}").id for k in range(RIM_POINTS)]
        self.lip_qpos, self.lip_dof = model.jnt_qposadr[lips], model.jnt_dofadr[lips]
        self.weld = model.equality("cup_weld").id

    def place(self, pos, quat) -> None:
        data = self.physics.data
        data.mocap_pos[self.mocap], data.mocap_quat[self.mocap] = pos, quat
        data.qpos[self.qpos: self.qpos + 3], data.qpos[self.qpos + 3: self.qpos + 7] = pos, quat
        data.qvel[self.dof: self.dof + 6] = 0
        data.qpos[self.lip_qpos], data.qvel[self.lip_dof] = 0, 0
        data.eq_active[self.weld] = 1
        mujoco.mj_forward(self.physics.model, data)

    def _rim_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """Per rim point, its nearest contact distance to each object ([RIM_POINTS, objects], inf
        where none) and to anything at all ([RIM_POINTS])."""
        data, physics = self.physics.data, self.physics
        per_object = np.full((RIM_POINTS, physics.count), np.inf)
        anything = np.full(RIM_POINTS, np.inf)
        geoms, dists = data.contact.geom[: data.ncon], data.contact.dist[: data.ncon]
        for rim_side in (0, 1):
            point = self.rim_point[geoms[:, rim_side]]
            other = physics.geom_object[geoms[:, 1 - rim_side]]
            on_rim = point >= 0
            np.minimum.at(anything, point[on_rim], dists[on_rim])
            on_object = on_rim & (other >= 0)
            np.minimum.at(per_object, (point[on_object], other[on_object]), dists[on_object])
        return per_object, anything

    def _step(self, seconds: float, move: np.ndarray | None = None, stop=None) -> bool:
        """Step for `seconds`, moving the target by `move` (metres, spread evenly); True if `stop()`
        became true, which ends the motion there."""
        model, data = self.physics.model, self.physics.data
        steps = max(1, int(round(seconds / model.opt.timestep)))
        for _ in range(steps):
            if move is not None:
                data.mocap_pos[self.mocap] += move / steps
            mujoco.mj_step(model, data)
            if stop is not None and stop():
                return True
        return False

    def pick(self, point: np.ndarray, normal: np.ndarray, lift: np.ndarray) -> PickResult:
        """Approach `point` (world) against its outward unit `normal`, seal, carry LIFT along `lift`."""
        physics, data = self.physics, self.physics.data
        physics.model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST  # the cup's contacts are stiff
        physics.model.opt.impratio = 10.0  # elliptic cones already; high impratio keeps the rim from slipping
        normal = np.asarray(normal, float) / np.linalg.norm(normal)
        start = np.asarray(point, float) + STANDOFF * normal
        self.place(start, quat_from_matrix(_rotation_to(-normal)))
        before = {i: physics.pose(i)[0] for i in np.flatnonzero(physics.active)}
        result = PickResult()
        touching = lambda: bool((self._rim_distances()[1] <= 0).any())  # noqa: E731
        fast = STANDOFF - SLOW_FOR
        result.contact = (self._step(fast / FAST, -fast * normal, touching)
                          or self._step((SLOW_FOR + OVERSHOOT) / SLOW, -(SLOW_FOR + OVERSHOOT) * normal, touching))
        if not result.contact:
            return result
        data.ctrl[self.suction] = 1.0
        self._step(SEAL_WAIT)
        sealed = (self._rim_distances()[0] <= SEAL_DISTANCE).sum(axis=0)
        result.sealed_object, result.sealed_points = int(np.argmax(sealed)), int(sealed.max())
        if result.sealed_points < SEAL_POINTS:
            data.ctrl[self.suction] = 0.0
            result.sealed_object = -1
            return result
        self._step(LIFT_TIME, LIFT * np.asarray(lift, float))
        self._step(HOLD_TIME)
        result.lifted = sorted(int(i) for i, pos in before.items()
                               if np.dot(physics.pose(i)[0] - pos, lift) >= LIFTED)
        return result
