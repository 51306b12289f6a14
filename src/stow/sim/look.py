"""How the generated frames look. `plain` is stow's first look (flat saturated procedural surfaces,
one to three lights, exact colours, simple depth noise), kept so that older datasets can be extended and
compared; `realistic` draws photographed and muted materials, room lighting, a colour camera's
effects and a stereo depth sensor from the sequence's own look stream, which nothing else reads, so
objects, physics, events and masks are the same under both looks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stow.sim.camera_effects import CameraResponse
from stow.sim.depth_sensor import DepthSensor
from stow.sim.lighting import sample_lights
from stow.sim.materials import Material, skin_colour, sleeve_material, surface_material

LOOKS = ("realistic", "plain")
# which palette each of the world's three materials draws from: the tabletop's floor, table and
# wall; the shelf's floor, bin boards and the shelf face around the bin
SURFACE_ROLES = {
    "tabletop": {"floor": "floor", "table": "table", "wall": "wall"},
    "shelf": {"floor": "floor", "table": "bin", "wall": "bin"},
}


@dataclass
class Appearance:
    """The realistic look of one sequence."""

    surfaces: dict[str, Material]  # by the world's material names: floor, table, wall
    lights: list[dict]  # fittings, see lighting.sample_lights
    ambient: np.ndarray  # RGB of the light bounced off the room
    headlight: float  # diffuse fill from the camera's side (the room behind it)
    camera: CameraResponse
    depth: DepthSensor
    sleeve: Material  # the occluder's forearm
    skin: np.ndarray  # RGB of its hand

    def record(self) -> dict:
        """The look's draws for the video's metadata."""
        return {
            "name": "realistic",
            "surfaces": {name: m.record() for name, m in self.surfaces.items()},
            "headlight": round(self.headlight, 4),
            "camera": self.camera.record(),
            "depth_sensor": self.depth.record(),
        }


def sample_appearance(scene: str, bin_size, width: int, rng: np.random.Generator) -> Appearance:
    """Draw a sequence's realistic look from its look stream `rng`."""
    surfaces = {}
    for name, role in SURFACE_ROLES[scene].items():
        same_as_bin = scene == "shelf" and name == "wall" and rng.random() < 0.6  # shelf face and bin often match
        surfaces[name] = surfaces["table"] if same_as_bin else surface_material(role, rng)
    lights, ambient = sample_lights(scene, bin_size, rng)
    return Appearance(surfaces, lights, ambient, float(rng.uniform(0.02, 0.1)), CameraResponse.sample(rng, width),
                      DepthSensor.sample(rng), sleeve_material(rng), skin_colour(rng))
