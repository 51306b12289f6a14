"""Offscreen rendering of RGB, metric depth and instance ids from the sequence's camera."""

from __future__ import annotations

import mujoco
import numpy as np

from stow.sim.physics import Physics
from stow.sim.world import VISIBILITY_WIDTH, park_position, visibility_height


class Camera:
    """Renders the `cam` camera of a world; instance ids are pool indices, -1 for background."""

    def __init__(self, physics: Physics, width: int, height: int):
        self.physics = physics
        self.width, self.height = width, height
        self.renderer = mujoco.Renderer(physics.model, height, width)
        self.small = mujoco.Renderer(physics.model, visibility_height(width, height), VISIBILITY_WIDTH)
        self.small.enable_segmentation_rendering()
        fy = (height / 2) / np.tan(np.radians(physics.model.cam_fovy[0]) / 2)
        self.intrinsics = np.array([[fy, 0, (width - 1) / 2], [0, fy, (height - 1) / 2], [0, 0, 1.0]])

    def rgb(self) -> np.ndarray:
        self.renderer.update_scene(self.physics.data, "cam")
        return self.renderer.render().copy()

    def depth(self) -> np.ndarray:
        """Distance along the optical axis in metres (0 where nothing is hit)."""
        self.renderer.enable_depth_rendering()
        self.renderer.update_scene(self.physics.data, "cam")
        depth = self.renderer.render().copy()
        self.renderer.disable_depth_rendering()
        depth[depth >= self.physics.model.vis.map.zfar * self.physics.model.stat.extent * 0.99] = 0
        return depth

    def _geoms(self, renderer: mujoco.Renderer) -> np.ndarray:
        """Geom id of each pixel, -1 where no geom is seen."""
        renderer.update_scene(self.physics.data, "cam")
        seg = renderer.render()
        is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0)
        return np.where(is_geom, seg[..., 0], -1)

    def _ids(self, renderer: mujoco.Renderer) -> np.ndarray:
        return self.instances(self._geoms(renderer))

    def instances(self, geoms: np.ndarray) -> np.ndarray:
        """Pool index of the object each pixel of a geom-id image shows, -1 for background."""
        ids = np.full(geoms.shape, -1, dtype=int)
        ids[geoms >= 0] = self.physics.geom_object[geoms[geoms >= 0]]
        return ids

    def geom_ids(self) -> np.ndarray:
        """Geom id of each pixel of the full-size frame, -1 where no geom is seen."""
        self.renderer.enable_segmentation_rendering()
        geoms = self._geoms(self.renderer)
        self.renderer.disable_segmentation_rendering()
        return geoms

    def instance_ids(self) -> np.ndarray:
        return self.instances(self.geom_ids())

    def specular(self, geoms: np.ndarray) -> np.ndarray:
        """Specular strength of the material each pixel of a geom-id image shows (MuJoCo's 0.5 for
        geoms without a material, 0 for background)."""
        model = self.physics.model
        per_geom = np.where(model.geom_matid >= 0, model.mat_specular[np.maximum(model.geom_matid, 0)], 0.5)
        return np.where(geoms >= 0, per_geom[np.maximum(geoms, 0)], 0.0)

    def visible_fractions(self) -> dict[int, float]:
        """For each active object, the share of its silhouette that is not hidden by anything.

        Each object is rendered alone (the others moved away for one kinematics pass) at a coarse
        resolution and compared with its visible pixels in the full scene at the same resolution.
        """
        physics = self.physics
        data = physics.data
        scene_ids = self._ids(self.small)
        saved_qpos, saved_pos, saved_quat = data.qpos.copy(), data.mocap_pos.copy(), data.mocap_quat.copy()
        fractions = {}
        active = np.flatnonzero(physics.active)
        physics.park_occluder()
        for i in active:
            for j in active:
                if j != i:
                    adr = physics.qpos_adr[j]
                    data.qpos[adr : adr + 3] = park_position(j)
            mujoco.mj_kinematics(physics.model, data)
            alone = int((self._ids(self.small) == i).sum())
            data.qpos[:] = saved_qpos
            fractions[int(i)] = 0.0 if alone == 0 else min(1.0, int((scene_ids == i).sum()) / alone)
        data.mocap_pos[:], data.mocap_quat[:] = saved_pos, saved_quat
        mujoco.mj_forward(physics.model, data)
        return fractions

    def close(self) -> None:
        self.renderer.close()
        self.small.close()
