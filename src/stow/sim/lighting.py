"""The realistic look's lights: ceiling fittings, window daylight and desk lamps of a real room, each
with a colour temperature, plus the soft fill that light bounced off the room gives.

MuJoCo's classic renderer ignores a light's `bulbradius`, so a fitting that casts soft shadows is
written as a few shadow-casting emitters spread over its bulb: the penumbra is where their shadows
overlap. Only ceiling and window fittings cast shadows: their shadow maps, narrowed to the scene,
stay fine enough; a lamp close to the scene would need a cone wider than MuJoCo's shadows allow.
"""

from __future__ import annotations

import numpy as np

SHADOW_MAP_SIZE = 1024  # a quarter of the cost of 2048 in llvmpipe
# the shadow maps cover only the scene (spotlights: this share of their cone; directional lights:
# +-0.5 m around the origin), which keeps 1024 texels fine enough for edges without big steps
SPOT_SHADOW_SCALE, DIRECTIONAL_SHADOW_CLIP = 0.3, 0.5
KEY_EMITTERS, SECOND_EMITTERS = 3, 2  # emitters of the brightest fitting, and of a second shadowed one
SECOND_SHADOW_SHARE = 0.2  # how often a second fitting casts shadows too (each emitter costs a render pass)
BRIGHTNESS_CHANGE = 2.0  # a changed light: each fitting at most this many times brighter or dimmer than drawn,
KELVIN_CHANGE = 800.0  # its colour temperature this many kelvin warmer or cooler (daylight, a lamp's dimmer)
LIGHT_COUNT_WEIGHTS = (0.25, 0.35, 0.25, 0.15)  # 1, 2, 3 or 4 fittings: at most 3 + 2 + 1 + 1 = 7 emitters,
# OpenGL's 8 lights in the classic renderer less the headlight that carries the ambient

# CIE 1931 XYZ to linear sRGB (D65)
_XYZ_TO_SRGB = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]])


def planckian_xy(kelvin: float) -> tuple[float, float]:
    """Chromaticity of a black body at `kelvin` (1667-25000 K), by the cubic fits of Kim et al. (2002)."""
    t = float(np.clip(kelvin, 1667, 25000))
    if t <= 4000:
        x = -0.2661239e9 / t**3 - 0.2343589e6 / t**2 + 0.8776956e3 / t + 0.179910
    else:
        x = -3.0258469e9 / t**3 + 2.1070379e6 / t**2 + 0.2226347e3 / t + 0.240390
    if t <= 2222:
        y = -1.1063814 * x**3 - 1.34811020 * x**2 + 2.18555832 * x - 0.20219683
    elif t <= 4000:
        y = -0.9549476 * x**3 - 1.37418593 * x**2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x**3 - 5.87338670 * x**2 + 3.75112997 * x - 0.37001483
    return x, y


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """Display (gamma-encoded sRGB) colour of a light at `kelvin`, brightest channel 1: MuJoCo
    multiplies it with gamma-encoded textures."""
    x, y = planckian_xy(kelvin)
    linear = np.clip(_XYZ_TO_SRGB @ np.array([x / y, 1.0, (1 - x - y) / y]), 0, None)
    return (linear / linear.max()) ** (1 / 2.2)


def _aim(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    return (target - pos) / np.linalg.norm(target - pos)


def _tabletop_fitting(kind: str, rng: np.random.Generator) -> dict:
    """Position, aim and colour of one fitting over a table whose top is at z = 0, around the origin."""
    if kind == "ceiling":  # panels or downlights 1.8-2.4 m above the table top, in front of the wall (y > 1.2)
        pos = np.array([rng.uniform(-1.8, 1.8), rng.uniform(-1.8, 1.0), rng.uniform(1.8, 2.4)])
        aim = _aim(pos, np.array([rng.normal(0, 0.15), rng.normal(0, 0.15), 0.0]))  # its cone covers the table
        return {"pos": pos, "dir": aim, "kelvin": rng.uniform(3000, 5000), "cutoff": rng.uniform(45, 65),
                "exponent": rng.uniform(0.5, 4), "bulb_radius": rng.uniform(0.1, 0.35), "directional": False}
    if kind == "window":  # daylight through a window: parallel, low, cool, soft; not from behind the wall
        azimuth, elevation = rng.uniform(-1.15 * np.pi, 0.15 * np.pi), rng.uniform(np.radians(20), np.radians(60))
        toward = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        return {"pos": 3.0 * toward, "dir": -toward, "kelvin": rng.uniform(5200, 6800), "directional": True,
                "bulb_radius": rng.uniform(0.15, 0.4)}
    azimuth = rng.uniform(0, 2 * np.pi)  # a desk or floor lamp beside the table, warm, aimed at it
    reach = rng.uniform(0.6, 1.2)
    pos = np.array([reach * np.cos(azimuth), reach * np.sin(azimuth), rng.uniform(0.4, 1.0)])
    aim = _aim(pos, np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), 0.0]))
    return {"pos": pos, "dir": aim, "kelvin": rng.uniform(2700, 3300), "cutoff": rng.uniform(35, 60),
            "exponent": rng.uniform(2, 10), "bulb_radius": rng.uniform(0.03, 0.1), "directional": False}


def _shelf_fitting(kind: str, bin_size: tuple[float, float, float], rng: np.random.Generator) -> dict:
    """One fitting in the aisle in front of a shelf bin (the bin's opening faces -y); light reaches
    the bin only through its front."""
    width, depth, height = bin_size
    centre = np.array([0.0, depth / 2, height / 2])
    if kind == "ceiling":  # aisle lighting, above and in front of the shelf
        pos = np.array([rng.uniform(-1.5, 1.5), -rng.uniform(0.8, 2.5), rng.uniform(1.0, 2.2)])
        aim = _aim(pos, centre + rng.normal(0, 0.1, 3))
        return {"pos": pos, "dir": aim, "kelvin": rng.uniform(3500, 5500), "cutoff": rng.uniform(45, 75),
                "exponent": rng.uniform(0.5, 4), "bulb_radius": rng.uniform(0.1, 0.3), "directional": False}
    if kind == "window":  # daylight or a skylight falling into the aisle
        toward = np.array([rng.uniform(-0.6, 0.6), -rng.uniform(0.6, 1.0), rng.uniform(0.1, 0.7)])
        toward /= np.linalg.norm(toward)
        return {"pos": 3.0 * toward, "dir": -toward, "kelvin": rng.uniform(5200, 6800), "directional": True,
                "bulb_radius": rng.uniform(0.15, 0.4)}
    pos = np.array([rng.uniform(-0.6, 0.6), -rng.uniform(0.4, 0.9), rng.uniform(-0.2, 0.6)])  # a work light
    aim = _aim(pos, centre + rng.normal(0, 0.05, 3))
    return {"pos": pos, "dir": aim, "kelvin": rng.uniform(2800, 4500), "cutoff": rng.uniform(35, 60),
            "exponent": rng.uniform(1, 6), "bulb_radius": rng.uniform(0.02, 0.08), "directional": False}


def sample_lights(scene: str, bin_size, rng: np.random.Generator) -> tuple[list[dict], np.ndarray]:
    """1-4 fittings and the ambient colour of the room's bounced light. The first, the brightest, is
    a ceiling or window fitting and casts soft shadows; a second ceiling or window fitting sometimes
    does too. Brightness is relative: the camera's auto exposure sets the image's level."""
    count = 1 + int(rng.choice(len(LIGHT_COUNT_WEIGHTS), p=LIGHT_COUNT_WEIGHTS))
    kinds = [str(rng.choice(["ceiling", "window"], p=[0.75, 0.25]))]
    kinds += [str(k) for k in rng.choice(["ceiling", "window", "lamp"], size=count - 1, p=[0.5, 0.2, 0.3])]
    shares = np.concatenate([[1.0], rng.uniform(0.15, 0.7, count - 1)])
    shares *= rng.uniform(0.45, 0.75) / shares.sum()  # total direct light, leaving headroom before clipping
    lights = []
    for i, (kind, share) in enumerate(zip(kinds, shares)):
        fitting = _tabletop_fitting(kind, rng) if scene == "tabletop" else _shelf_fitting(kind, bin_size, rng)
        colour = kelvin_to_rgb(fitting["kelvin"])
        second_shadow = i == 1 and kind != "lamp" and rng.random() < SECOND_SHADOW_SHARE
        count_emitters = KEY_EMITTERS if i == 0 else SECOND_EMITTERS if second_shadow else 1
        fitting.update(kind=kind, diffuse=colour * share, specular=colour * share * rng.uniform(0.2, 0.6),
                       shadow=count_emitters > 1, emitters=count_emitters)
        lights.append(fitting)
    mean_colour = np.mean([kelvin_to_rgb(li["kelvin"]) for li in lights], axis=0)
    ambient = mean_colour * rng.uniform(0.2, 0.4)
    return lights, ambient


def relight(lights: list[dict], ambient: np.ndarray, rng: np.random.Generator) -> tuple[list[dict], np.ndarray]:
    """The sequence's fittings at a later snapshot: each one's brightness and colour temperature
    redrawn around what `sample_lights` drew for it (so changes do not drift over a long sequence),
    where it is and how it casts shadows kept; the room's bounced light follows their mean."""
    changed, scales = [], []
    for light in lights:
        kelvin = float(np.clip(light["kelvin"] + rng.uniform(-KELVIN_CHANGE, KELVIN_CHANGE), 2500, 7500))
        scale = BRIGHTNESS_CHANGE ** rng.uniform(-1, 1)
        colour = kelvin_to_rgb(kelvin)  # brightest channel 1, so a colour's maximum is its share
        changed.append(dict(light, kelvin=kelvin, diffuse=colour * light["diffuse"].max() * scale,
                            specular=colour * light["specular"].max() * scale))
        scales.append(scale)
    before = np.mean([kelvin_to_rgb(li["kelvin"]) for li in lights], axis=0)
    after = np.mean([kelvin_to_rgb(li["kelvin"]) for li in changed], axis=0)
    return changed, ambient * after / before * np.mean(scales)


def _perpendiculars(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0, 0]) if abs(direction[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(direction, u)


def emitters(light: dict) -> list[dict]:
    """The MuJoCo lights that render one fitting: its `emitters` spread on a circle of its bulb
    radius (directional fittings: directions spread by the same angle as seen from 3 m), each with
    its share of the light."""
    count = light["emitters"]
    if count == 1:
        return [light]
    u, v = _perpendiculars(light["dir"])
    emitted = []
    for k in range(count):
        angle = 2 * np.pi * k / count
        offset = light["bulb_radius"] * (np.cos(angle) * u + np.sin(angle) * v)
        part = dict(light, diffuse=light["diffuse"] / count, specular=light["specular"] / count)
        if light["directional"]:
            part["dir"] = (light["dir"] - offset / 3.0) / np.linalg.norm(light["dir"] - offset / 3.0)
        else:
            part["pos"] = light["pos"] + offset
        emitted.append(part)
    return emitted
