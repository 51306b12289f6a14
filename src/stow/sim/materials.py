"""The realistic look's materials: material photographs shipped in `photos/` (from robosuite's
wheel, MIT licence, see photos/README.md) mixed with procedural surfaces in the muted colours of
real tables, floors, walls and shelf bins, for rooms and for some objects.

Each use of a photo is tinted, desaturated, turned, mirrored, shifted and scaled at random, so that
a photo is not recognisable from one sequence to the next.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from stow.sim.assets import ObjectAsset, stable_seed

PHOTO_DIR = Path(__file__).parent / "photos"
SIZE = 256  # pixels of a procedural texture
PHOTO_SHARE = 0.55  # share of room surfaces that wear a photo rather than a procedural texture
OBJECT_PHOTO_SHARE = 0.25  # share of procedural objects made of a photographed material instead of printed card


@dataclass(frozen=True)
class Photo:
    """A packaged photograph: how many metres of the material it shows, and what it can be."""

    tile: float
    roles: tuple[str, ...]  # table, floor, wall, bin (shelf boards), object-train, object-test
    specular: float
    seamed: bool = False  # its opposite edges do not meet, so it is tiled as mirror images


# Object photos are split like the objects, so train and test objects never share a material photo.
PHOTOS = {
    "blue-wood": Photo(0.5, ("table", "bin"), 0.2, seamed=True),
    "brass-ambra": Photo(0.4, ("object-test",), 0.5),
    "clay": Photo(0.6, ("floor", "object-train"), 0.05, seamed=True),
    "cream-plaster": Photo(1.2, ("wall",), 0.03),
    "dark-wood": Photo(0.8, ("table", "floor", "bin", "object-train"), 0.25, seamed=True),
    "glass": Photo(0.3, ("object-test",), 0.7, seamed=True),
    "gray-felt": Photo(0.35, ("floor", "bin", "object-train"), 0.0),
    "gray-plaster": Photo(1.0, ("wall", "floor"), 0.05),
    "gray-woodgrain": Photo(0.6, ("table", "bin", "wall", "object-test"), 0.15),
    "green-wood": Photo(0.4, ("table", "object-train"), 0.2, seamed=True),
    "light-gray-floor-tile": Photo(1.0, ("floor",), 0.2),
    "light-gray-plaster": Photo(1.2, ("wall", "table"), 0.05),
    "light-wood": Photo(0.7, ("table", "bin", "floor", "object-train"), 0.2),
    "pink-plaster": Photo(1.2, ("wall",), 0.03),
    "red-wood": Photo(0.5, ("table", "object-test"), 0.25),
    "steel-brushed": Photo(0.4, ("table", "bin", "object-train"), 0.6),
    "steel-scratched": Photo(0.5, ("bin", "object-test"), 0.5),
    "white-bricks": Photo(0.9, ("wall",), 0.03),
    "white-plaster": Photo(1.2, ("wall", "table", "bin"), 0.05),
    "wood-tiles": Photo(0.6, ("floor",), 0.2),
    "wood-varnished-panels": Photo(1.0, ("floor", "table", "bin"), 0.3),
    "yellow-plaster": Photo(1.2, ("wall", "floor"), 0.03),
}

# sRGB colours of real surfaces and the procedural pattern each is drawn with
PALETTES = {
    "table": [((196, 160, 118), "grain"), ((214, 180, 142), "grain"), ((222, 196, 160), "grain"),
              ((112, 80, 58), "grain"), ((150, 92, 64), "grain"), ((226, 224, 218), "speckle"),
              ((186, 186, 182), "speckle"), ((92, 94, 96), "speckle"), ((52, 52, 54), "speckle"),
              ((160, 162, 165), "brushed")],
    "floor": [((105, 108, 112), "carpet"), ((70, 82, 104), "carpet"), ((112, 98, 84), "carpet"),
              ((150, 148, 142), "speckle"), ((196, 184, 164), "tiles"), ((170, 130, 90), "grain"),
              ((84, 82, 80), "tiles")],
    "wall": [((232, 230, 222), "paint"), ((236, 228, 212), "paint"), ((204, 204, 200), "paint"),
             ((214, 202, 180), "paint"), ((190, 198, 204), "paint"), ((200, 208, 192), "paint")],
    "bin": [((206, 176, 130), "grain"), ((228, 226, 220), "speckle"), ((150, 154, 158), "brushed"),
            ((72, 74, 78), "speckle"), ((46, 46, 50), "speckle"), ((196, 160, 58), "weave"),
            ((62, 92, 140), "weave"), ((176, 140, 98), "speckle")],
}
# metres shown by one procedural texture, and the specular range of its finish
PATTERNS = {
    "grain": ((0.6, 1.0), (0.15, 0.4)),
    "speckle": ((0.3, 0.6), (0.1, 0.3)),
    "carpet": ((0.25, 0.5), (0.0, 0.03)),
    "tiles": ((0.6, 1.2), (0.1, 0.4)),
    "paint": ((1.0, 2.0), (0.02, 0.08)),
    "weave": ((0.08, 0.16), (0.0, 0.05)),
    "brushed": ((0.3, 0.5), (0.4, 0.8)),
}


@dataclass
class Material:
    """A texture and its finish; `tile` is the metres one copy of the texture covers."""

    texture: np.ndarray  # RGB, uint8
    tile: float
    specular: float
    shininess: float
    source: str  # photo name or procedural pattern, for the metadata

    def record(self) -> dict:
        return {"source": self.source, "tile_m": round(self.tile, 3), "specular": round(self.specular, 3)}


@functools.lru_cache(maxsize=None)
def photo(name: str) -> np.ndarray:
    """A packaged photo as float RGB in [0, 1]; seamed photos come as a 2x2 mirror tiling."""
    path = PHOTO_DIR / f"{name}.jpg"
    image = cv2.imread(str(path))
    if image is None:
        raise FileNotFoundError(f"material photo {path} is missing from the installed package")
    rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB).astype(np.float32) / 255
    if PHOTOS[name].seamed:
        top = np.concatenate([rgb, rgb[:, ::-1]], axis=1)
        rgb = np.concatenate([top, top[::-1]], axis=0)
    rgb.flags.writeable = False
    return rgb


def _turned(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A quarter turn, a mirror and a shift: all keep a tileable image tileable."""
    image = np.rot90(image, int(rng.integers(4)))
    if rng.random() < 0.5:
        image = image[:, ::-1]
    return np.roll(image, (int(rng.integers(image.shape[0])), int(rng.integers(image.shape[1]))), axis=(0, 1))


def _tinted(image: np.ndarray, saturation: float, tint: np.ndarray) -> np.ndarray:
    """A float RGB image (0-1) desaturated and multiplied by channel gains, as uint8."""
    grey = image.mean(axis=-1, keepdims=True)
    return np.clip((grey + saturation * (image - grey)) * tint * 255, 0, 255).astype(np.uint8)


def photo_material(name: str, rng: np.random.Generator) -> Material:
    """A photo with a small random tint, brightness and desaturation, turned and scaled."""
    info = PHOTOS[name]
    tint = np.exp(rng.normal(0, 0.06, 3)) * np.exp(rng.normal(0, 0.12))
    image = _tinted(_turned(photo(name), rng), rng.uniform(0.45, 0.9), tint.astype(np.float32))
    copies = 2 if info.seamed else 1
    return Material(image, info.tile * copies * rng.uniform(0.7, 1.4), info.specular * rng.uniform(0.6, 1.4),
                    rng.uniform(0.1, 0.6), name)


def _periodic_noise(rng: np.random.Generator, rows: int, cols: int) -> np.ndarray:
    """Smooth noise that wraps around the texture's edges, so that its copies meet without a seam:
    rows x cols random values (each dividing SIZE), bicubically enlarged to SIZE x SIZE."""
    values = np.pad(rng.standard_normal((rows, cols)).astype(np.float32), 2, mode="wrap")
    sy, sx = SIZE // rows, SIZE // cols
    big = cv2.resize(values, ((cols + 4) * sx, (rows + 4) * sy), interpolation=cv2.INTER_CUBIC)
    return big[2 * sy : 2 * sy + SIZE, 2 * sx : 2 * sx + SIZE]


def _pattern(style: str, rng: np.random.Generator) -> np.ndarray:
    """Brightness variation around 0 (roughly -1 .. 1) of a procedural surface; every pattern wraps
    around the texture's edges."""
    n = SIZE
    fine = rng.standard_normal((n, n)).astype(np.float32)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32) / n
    if style == "grain":  # wood: warped growth rings and fine streaks along the grain
        rings = np.sin((yy * int(rng.integers(6, 17)) + 0.4 * _periodic_noise(rng, 4, 4)) * 2 * np.pi)
        return 0.5 * rings + 0.5 * _periodic_noise(rng, 256, 8) + 0.15 * fine
    if style == "speckle":  # laminate, melamine, concrete: fine flecks and faint clouds
        return 0.5 * fine + 0.6 * _periodic_noise(rng, 8, 8)
    if style == "carpet":  # loops of fibre, mottled
        return 1.0 * fine + 0.5 * _periodic_noise(rng, 32, 32) + 0.4 * _periodic_noise(rng, 4, 4)
    if style == "tiles":  # square tiles with darker grout lines
        count = int(rng.choice([2, 4]))  # divides the texture, so tiles meet across copies
        row, col = (yy * count).astype(int), (xx * count).astype(int)
        grout = ((yy * count) % 1 < 0.012 * count) | ((xx * count) % 1 < 0.012 * count)
        shade = rng.normal(0, 0.3, (count, count)).astype(np.float32)[row, col]
        return np.where(grout, -2.5, shade + 0.3 * fine).astype(np.float32)
    if style == "paint":  # a roller's faint mottling
        return 0.5 * _periodic_noise(rng, 4, 4) + 0.15 * fine
    if style == "weave":  # fabric of a bin liner
        threads = 2 * np.pi * int(rng.integers(45, 85))
        return 0.8 * np.sin(xx * threads) * np.sin(yy * threads) + 0.4 * fine
    return _periodic_noise(rng, 256, 4) + 0.3 * fine  # brushed metal


def procedural_material(role: str, rng: np.random.Generator) -> Material:
    """A palette colour of `role`, varied a little, with its pattern at a low contrast."""
    colours = PALETTES[role]
    colour, style = colours[int(rng.integers(len(colours)))]
    return _procedural(colour, style, rng)


def _procedural(colour, style: str, rng: np.random.Generator) -> Material:
    base = np.array(colour, np.float32) * np.exp(rng.normal(0, 0.04, 3)) * np.exp(rng.normal(0, 0.1))
    contrast = rng.uniform(0.04, 0.1) if style != "carpet" else rng.uniform(0.1, 0.2)
    image = base * (1 + contrast * _pattern(style, rng)[..., None])
    (tile_low, tile_high), (spec_low, spec_high) = PATTERNS[style]
    return Material(np.clip(image, 0, 255).astype(np.uint8), rng.uniform(tile_low, tile_high),
                    rng.uniform(spec_low, spec_high), rng.uniform(0.1, 0.6), style)


def surface_material(role: str, rng: np.random.Generator) -> Material:
    """A room surface: a photo that may be `role`, or a procedural one from `role`'s palette."""
    if rng.random() < PHOTO_SHARE:
        names = [name for name, info in PHOTOS.items() if role in info.roles]
        return photo_material(names[int(rng.integers(len(names)))], rng)
    return procedural_material(role, rng)


def object_material(asset: ObjectAsset, label: np.ndarray) -> Material:
    """A procedural object's realistic finish, the same in every sequence: printed card (its label,
    a little faded and grainy) or, for some, a material photo of its split in a random colour."""
    rng = np.random.default_rng(stable_seed(asset.asset_id, "look"))
    if rng.random() < OBJECT_PHOTO_SHARE:
        names = [name for name, info in PHOTOS.items() if f"object-{asset.split}" in info.roles]
        name = names[int(rng.integers(len(names)))]
        source = _turned(photo(name), rng)
        side = max(16, int(source.shape[0] * min(1.0, 0.15 / PHOTOS[name].tile)))  # about 15 cm of the material
        crop = cv2.resize(np.ascontiguousarray(source[:side, :side]), (SIZE, SIZE), interpolation=cv2.INTER_LINEAR)
        tint = _muted_tint(rng) * np.float32(rng.uniform(0.8, 1.2))
        texture = _tinted(crop, rng.uniform(0.3, 0.9), tint)
        return Material(texture, 0.0, PHOTOS[name].specular, rng.uniform(0.2, 0.8), name)
    faded = label.astype(np.float32) / 255
    faded = cv2.GaussianBlur(faded, (0, 0), rng.uniform(0.4, 1.0))
    faded += rng.normal(0, 0.015, faded.shape).astype(np.float32)
    return Material(_tinted(faded, rng.uniform(0.6, 0.95), np.float32(rng.uniform(0.85, 1.0))), 0.0,
                    rng.uniform(0.1, 0.5), rng.uniform(0.2, 0.7), "printed label")


SKIN_TONES = [(236, 200, 170), (224, 172, 140), (198, 140, 104), (160, 104, 72), (112, 72, 50), (80, 52, 38)]


def skin_colour(rng: np.random.Generator) -> np.ndarray:
    """RGB (0-1) of a hand, from light to dark skin."""
    tone = np.array(SKIN_TONES[int(rng.integers(len(SKIN_TONES)))], np.float32) / 255
    return np.clip(tone * np.exp(rng.normal(0, 0.05, 3)), 0, 1)


def _muted_tint(rng: np.random.Generator) -> np.ndarray:
    """Channel gains (mean 1) of a random, not too saturated colour."""
    hue = cv2.cvtColor(np.uint8([[[rng.uniform(0, 180), rng.uniform(30, 140), 255]]]), cv2.COLOR_HSV2RGB)[0, 0]
    return (hue / hue.mean()).astype(np.float32)


def sleeve_material(rng: np.random.Generator) -> Material:
    """The fabric of a sleeve: the felt photo or a procedural weave, in a muted colour."""
    if rng.random() < 0.5:
        felt = photo_material("gray-felt", rng)
        texture = _tinted(felt.texture.astype(np.float32) / 255, 1.0, _muted_tint(rng))
        return dataclasses.replace(felt, texture=texture, tile=felt.tile * 0.3)  # a finer knit than a carpet
    return _procedural(np.float32(150) * _muted_tint(rng), "weave", rng)
