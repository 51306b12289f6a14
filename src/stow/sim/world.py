"""One sequence's MuJoCo world: the room (table or shelf bin), lights, camera, occluder and a pool
of object bodies, compiled once. Objects that are not in the scene are parked far out of view.
An `Appearance` (the realistic look) replaces the plain materials, lights and visual settings; it
changes no geom, so the physics is the same under both looks.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stow.sim.assets import ObjectAsset
from stow.sim.lighting import DIRECTIONAL_SHADOW_CLIP, SHADOW_MAP_SIZE, SPOT_SHADOW_SCALE, emitters
from stow.sim.look import Appearance
from stow.sim.materials import Material, object_material
from stow.sim.textures import encode_png, product_label, surface

PARK_Z = -20.0  # parked bodies wait this far below the room, out of every camera's view
OCCLUDER_PARK = (0.0, -30.0, PARK_Z)  # where the arm stand-in waits when not in view
VISIBILITY_WIDTH = 96  # visible fractions are measured at this coarse width; enough for a fraction


def park_position(index: int) -> list[float]:
    """Where pool slot `index` waits: below the room, apart from the other slots."""
    return [3.0 * index, 0.0, PARK_Z]


def visibility_height(width: int, height: int) -> int:
    """Height of the coarse visibility renders, keeping the frame's aspect ratio."""
    return max(8, round(VISIBILITY_WIDTH * height / width))


@dataclass
class Room:
    """Randomised environment of one sequence; everything the metadata records about the room."""

    scene: str
    fovy: float  # vertical field of view, degrees
    eye: np.ndarray  # camera position, world frame
    target: np.ndarray  # point the camera looks at
    region: tuple[float, float, float, float]  # x0, x1, y0, y1 where objects are placed
    bin_size: tuple[float, float, float] | None  # inner width (x), depth (y), height (z) of a shelf bin
    lights: list[dict]
    ambient: float
    surface_seed: int


def sample_room(scene: str, rng: np.random.Generator) -> Room:
    """Draw the room, camera and lights within ranges of real set-ups (Azure Kinect / D455)."""
    lights = []
    for i in range(int(rng.integers(1, 4))):
        # shelf bins are lit from the aisle (the camera's side, -y); tables from anywhere above
        azimuth = rng.uniform(-0.85 * np.pi, -0.15 * np.pi) if scene == "shelf" else rng.uniform(0, 2 * np.pi)
        elevation = rng.uniform(np.radians(15 if scene == "shelf" else 35), np.radians(85))
        distance = rng.uniform(1.5, 3.0)
        pos = distance * np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        )
        warmth = rng.uniform(-0.15, 0.15)  # colour temperature: + warm, - cool
        colour = np.clip(np.array([1 + warmth, 1.0, 1 - warmth]), 0, 1) * rng.uniform(0.35, 0.8)
        lights.append({"pos": pos, "diffuse": colour, "directional": bool(rng.random() < 0.4), "shadow": i == 0})
    if scene == "tabletop":
        sx, sy = rng.uniform(0.24, 0.32), rng.uniform(0.17, 0.24)
        distance = rng.uniform(1.0, 1.5)
        elevation = np.radians(rng.uniform(45, 75))
        azimuth = np.radians(-90 + rng.uniform(-30, 30))
        target = np.array([rng.normal(0, 0.02), rng.normal(0, 0.02), 0.0])
        eye = target + distance * np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        )
        fovy = rng.uniform(30, 38) * (1.0 - 0.3 * (distance - 1.0))  # a crop of the sensor's view: the region fills it
        return Room(scene, float(fovy), eye, target, (-sx, sx, -sy, sy), None, lights, float(rng.uniform(0.15, 0.35)),
                    int(rng.integers(2**62)))
    if scene == "shelf":
        width, depth, height = rng.uniform(0.3, 0.42), rng.uniform(0.22, 0.3), rng.uniform(0.18, 0.26)
        eye = np.array([rng.normal(0, 0.03), -rng.uniform(0.22, 0.32), height * rng.uniform(0.7, 1.1)])
        target = np.array([rng.normal(0, 0.015), depth * 0.45, height * 0.4 + rng.normal(0, 0.015)])
        return Room(scene, float(rng.uniform(44, 54)), eye, target, (-width / 2, width / 2, 0.0, depth),
                    (width, depth, height), lights, float(rng.uniform(0.2, 0.4)), int(rng.integers(2**62)))
    raise ValueError(f"scene must be 'tabletop' or 'shelf', not {scene!r}")


def camera_frame(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world rotation in OpenCV convention: columns are image-right, image-down, forward."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


def _material_xml(name: str, material: Material, assets: dict[str, bytes], uniform: bool) -> str:
    """A realistic material; `uniform` repeats the texture every `tile` metres, otherwise it covers
    each face once."""
    assets[f"{name}.png"] = encode_png(material.texture)
    repeat = f'texrepeat="{1 / material.tile:.4f} {1 / material.tile:.4f}" texuniform="true" ' if uniform else ""
    return (f'<texture name="{name}" type="2d" file="{name}.png"/><material name="{name}" texture="{name}" '
            f'{repeat}specular="{material.specular:.3f}" shininess="{material.shininess:.3f}"/>')


def _light_xml(light: dict) -> str:
    """A plain look's light, aimed at the room's origin."""
    return (f'<light pos="{_fmt(light["pos"])}" dir="{_fmt(-light["pos"] / np.linalg.norm(light["pos"]))}" '
            f'diffuse="{_fmt(light["diffuse"])}" specular="0.2 0.2 0.2" '
            f'directional="{str(light["directional"]).lower()}" castshadow="{str(light["shadow"]).lower()}"/>')


def set_lights(model, lights: list[dict], ambient: np.ndarray) -> None:
    """Give a compiled realistic-look world's emitters the colours of `lights` (the fittings it was
    compiled with, changed by lighting.relight) and its headlight the bounced light `ambient`."""
    parts = [e for light in lights for e in emitters(light)]
    if len(parts) != model.nlight:
        raise ValueError(f"{len(lights)} fittings make {len(parts)} emitters; the world has {model.nlight} lights")
    for k, part in enumerate(parts):
        model.light_diffuse[k], model.light_specular[k] = part["diffuse"], part["specular"]
    model.vis.headlight.ambient[:] = ambient


def _emitter_xml(light: dict) -> str:
    """One emitter of a realistic fitting."""
    spot = "" if light["directional"] else f' cutoff="{light["cutoff"]:.2f}" exponent="{light["exponent"]:.2f}"'
    return (f'<light pos="{_fmt(light["pos"])}" dir="{_fmt(light["dir"])}" diffuse="{_fmt(light["diffuse"])}" '
            f'specular="{_fmt(light["specular"])}" directional="{str(light["directional"]).lower()}" '
            f'castshadow="{str(light["shadow"]).lower()}"{spot}/>')


def _room_xml(room: Room, rng: np.random.Generator, assets: dict[str, bytes],
              appearance: Appearance | None) -> tuple[str, str]:
    """Asset XML and worldbody XML of the room, its lights and camera. The plain surfaces are drawn
    under both looks: the room's sizes are drawn after them from the same stream."""
    plain = [surface(rng) for _ in range(3)]
    specular = [rng.uniform(0, 0.3) for _ in range(3)]
    names = ("floor", "table", "wall")
    if appearance is None:
        for name, texture in zip(names, plain):
            assets[f"{name}.png"] = encode_png(texture)
        textures = "".join(
            f'<texture name="{n}" type="2d" file="{n}.png"/>'
            f'<material name="{n}" texture="{n}" texrepeat="{r} {r}" specular="{spec:.3f}"/>'
            for (n, r), spec in zip((("floor", 6), ("table", 2), ("wall", 3)), specular)
        )
        lights = "".join(_light_xml(li) for li in room.lights)
    else:
        textures = "".join(_material_xml(n, appearance.surfaces[n], assets, uniform=True) for n in names)
        lights = "".join(_emitter_xml(e) for li in appearance.lights for e in emitters(li))
    if room.scene == "tabletop":
        tx, ty = rng.uniform(0.55, 0.8), rng.uniform(0.45, 0.6)
        body = (
            f'<geom name="floor" type="plane" size="6 6 0.1" pos="0 0 -0.74" material="floor"/>'
            f'<geom name="table" type="box" size="{tx:.4f} {ty:.4f} 0.02" pos="0 0 -0.02" material="table"/>'
            f'<geom name="wall" type="box" size="6 0.05 3" pos="0 {rng.uniform(1.2, 2.5):.3f} 0" material="wall"/>'
        )
    else:
        w, d, h = room.bin_size
        t = 0.015
        boards = [  # (name, half size, centre) of the bin's boards and the shelf face around it
            ("bin_floor", (w / 2 + 0.4, d / 2, t), (0, d / 2, -t)),
            ("bin_top", (w / 2 + 0.4, d / 2, t), (0, d / 2, h + t)),
            ("bin_back", (w / 2 + 0.4, t, h / 2 + 0.4), (0, d + t, h / 2)),
            ("bin_left", (t, d / 2, h / 2), (-w / 2 - t, d / 2, h / 2)),
            ("bin_right", (t, d / 2, h / 2), (w / 2 + t, d / 2, h / 2)),
            ("face_below", (w / 2 + 0.4, t, 0.2), (0, -t, -0.2)),
            ("face_above", (w / 2 + 0.4, t, 0.2), (0, -t, h + 0.2 + 2 * t)),
            ("face_left", (0.2, t, h / 2 + 0.4), (-w / 2 - 0.2 - 2 * t, -t, h / 2)),
            ("face_right", (0.2, t, h / 2 + 0.4), (w / 2 + 0.2 + 2 * t, -t, h / 2)),
        ]
        body = "".join(
            f'<geom name="{n}" type="box" size="{_fmt(s)}" pos="{_fmt(p)}" '
            f'material="{"table" if n.startswith("bin") else "wall"}"/>'
            for n, s, p in boards
        )
        body += '<geom name="floor" type="plane" size="6 6 0.1" pos="0 0 -0.8" material="floor"/>'
    rot = camera_frame(room.eye, room.target)
    right, up = rot[:, 0], -rot[:, 1]
    camera = f'<camera name="cam" pos="{_fmt(room.eye)}" xyaxes="{_fmt(right)} {_fmt(up)}" fovy="{room.fovy:.4f}"/>'
    return textures, body + lights + camera


def _object_xml(index: int, asset: ObjectAsset, assets: dict[str, bytes], realistic: bool) -> tuple[str, str]:
    """Asset and body XML of pool slot `index`; `realistic` gives a procedural object its realistic
    finish (materials.object_material) in place of the plain label and gloss."""
    rng = np.random.default_rng(asset.texture_seed)
    name = f"obj{index}"
    label = product_label(rng) if asset.source == "procedural" else None
    cap = _fmt(np.append(rng.uniform(0.05, 0.95, 3), 1.0))
    gloss = f'specular="{rng.uniform(0.05, 0.5):.3f}" shininess="{rng.uniform(0.1, 0.8):.3f}"'
    if label is not None and realistic:
        xml_assets = _material_xml(name, object_material(asset, label), assets, uniform=False)
    else:
        if label is not None:
            assets[f"{name}.png"] = encode_png(label)
        elif asset.texture_file is not None:
            assets[f"{name}.png"] = asset.texture_file.read_bytes()
        has_texture = f"{name}.png" in assets
        xml_assets = (
            (f'<texture name="{name}" type="2d" file="{name}.png"/>' if has_texture else "")
            + f'<material name="{name}" {"texture=" + chr(34) + name + chr(34) if has_texture else ""} {gloss}/>'
        )
    xml_assets += f'<material name="{name}_cap" rgba="{cap}"/>'
    geoms = []
    for k, part in enumerate(asset.parts):
        material = f"{name}_cap" if part.finish == "cap" else name
        if part.type == "mesh":
            assets[f"{name}.obj"] = asset.mesh_file.read_bytes()
            xml_assets += f'<mesh name="{name}" file="{name}.obj" scale="{_fmt([asset.mesh_scale] * 3)}"/>'
            geoms.append(f'<geom name="{name}_{k}" type="mesh" mesh="{name}" material="{material}" density="{asset.density:.1f}"/>')
        else:
            geoms.append(
                f'<geom name="{name}_{k}" type="{part.type}" size="{_fmt(part.size)}" pos="{_fmt(part.pos)}" '
                f'material="{material}" density="{asset.density:.1f}"/>'
            )
    body = (
        f'<body name="{name}" pos="{_fmt(park_position(index))}" gravcomp="1"><joint name="{name}" type="free" damping="0.002"/>'
        + "".join(geoms)
        + "</body>"
    )
    return xml_assets, body


def _occluder_xml(rng: np.random.Generator, assets: dict[str, bytes], appearance: Appearance | None) -> tuple[str, str]:
    """Asset and body XML of a forearm and hand stand-in: a mocap body that casts shadows but
    touches nothing. The realistic look dresses it in a fabric sleeve and a skin tone."""
    skin = _fmt(np.append(np.array([0.85, 0.65, 0.5]) * rng.uniform(0.5, 1.1), 1.0))
    sleeve = _fmt(np.append(rng.uniform(0.05, 0.8, 3), 1.0))
    radius = rng.uniform(0.035, 0.05)
    if appearance is None:
        xml_assets, sleeve_look, skin_look = "", f'rgba="{sleeve}"', f'rgba="{skin}"'
    else:
        skin_rgba = _fmt(np.append(appearance.skin, 1.0))
        xml_assets = (_material_xml("sleeve", appearance.sleeve, assets, uniform=True)
                      + f'<material name="skin" rgba="{skin_rgba}" specular="0.15" shininess="0.3"/>')
        sleeve_look, skin_look = 'material="sleeve"', 'material="skin"'
    return xml_assets, (
        f'<body name="occluder" mocap="true" pos="{_fmt(OCCLUDER_PARK)}">'
        f'<geom type="capsule" size="{radius:.3f} 0.2" pos="0 0 0.22" {sleeve_look} contype="0" conaffinity="0"/>'
        f'<geom type="box" size="0.045 0.02 0.075" pos="0 0 -0.04" {skin_look} contype="0" conaffinity="0"/>'
        "</body>"
    )


def compile_world(room: Room, pool: list[ObjectAsset], rng: np.random.Generator, width: int, height: int,
                  appearance: Appearance | None = None) -> mujoco.MjModel:
    """Compile the sequence's world: room, occluder, and one parked body per object in `pool`;
    its offscreen buffer holds both the `width` x `height` renders and the coarse visibility ones.
    Without an `appearance` it has the plain look."""
    return mujoco.MjModel.from_xml_string(*world_xml(room, pool, rng, width, height, appearance))


def world_spec(room: Room, pool: list[ObjectAsset], rng: np.random.Generator, width: int, height: int,
               appearance: Appearance | None = None) -> mujoco.MjSpec:
    """compile_world's world before compiling, for a caller that adds to it (stow.robot adds a suction cup)."""
    xml, assets = world_xml(room, pool, rng, width, height, appearance)
    return mujoco.MjSpec.from_string(xml, assets=assets)


def world_xml(room: Room, pool: list[ObjectAsset], rng: np.random.Generator, width: int, height: int,
              appearance: Appearance | None = None) -> tuple[str, dict[str, bytes]]:
    """The MJCF text of compile_world's world and the files (textures, meshes) it names."""
    assets: dict[str, bytes] = {}
    buffer = f'offwidth="{max(width, 128)}" offheight="{max(height, visibility_height(width, height), 128)}"'
    room_assets, room_body = _room_xml(room, np.random.default_rng(room.surface_seed), assets, appearance)
    realistic = appearance is not None
    object_assets, object_bodies = (
        zip(*(_object_xml(i, a, assets, realistic) for i, a in enumerate(pool))) if pool else ((), ())
    )
    occluder_assets, occluder_body = _occluder_xml(rng, assets, appearance)
    shadow_extent = ""
    if appearance is None:
        visual = (f'<quality shadowsize="2048"/><headlight ambient="{_fmt([room.ambient] * 3)}" '
                  'diffuse="0.2 0.2 0.2" specular="0 0 0"/>')
    else:
        visual = (f'<quality shadowsize="{SHADOW_MAP_SIZE}"/><headlight ambient="{_fmt(appearance.ambient)}" '
                  f'diffuse="{_fmt([appearance.headlight] * 3)}" specular="0 0 0"/>')
        shadow_extent = f' shadowscale="{SPOT_SHADOW_SCALE}" shadowclip="{DIRECTIONAL_SHADOW_CLIP}"'
    xml = (
        '<mujoco model="stow">'
        '<option timestep="0.002" cone="elliptic" impratio="5"/>'
        '<statistic extent="1" center="0 0 0"/>'  # fixes the clip planes; parked bodies would stretch them
        f'<visual>{visual}'
        f'<map znear="0.03" zfar="30"{shadow_extent}/><global {buffer}/></visual>'
        '<default><geom friction="0.9 0.02 0.002" condim="6" solref="0.004 1" solimp="0.95 0.99 0.001"/></default>'
        f"<asset>{room_assets}{occluder_assets}{''.join(object_assets)}</asset>"
        f"<worldbody>{room_body}{occluder_body}{''.join(object_bodies)}</worldbody>"
        "</mujoco>"
    )
    return xml, assets
