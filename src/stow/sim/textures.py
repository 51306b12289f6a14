"""Procedural textures: product labels for objects and surfaces for tables, bins and walls.

Everything is drawn with NumPy and OpenCV's built-in Hershey fonts, so the same seed gives the same
pixels on every machine (no system fonts, no downloaded texture packs, no licence questions).
"""

from __future__ import annotations

import cv2
import numpy as np

_FONTS = [
    cv2.FONT_HERSHEY_SIMPLEX,
    cv2.FONT_HERSHEY_DUPLEX,
    cv2.FONT_HERSHEY_COMPLEX,
    cv2.FONT_HERSHEY_TRIPLEX,
    cv2.FONT_HERSHEY_PLAIN,
]
_LETTERS = "ABCDEFGHIJKLMNOPRSTUVWXYZ"


def _colour(rng: np.random.Generator) -> tuple[int, int, int]:
    """A saturated or pastel product colour (RGB, 0-255)."""
    hue = rng.uniform(0, 180)
    sat = rng.choice([rng.uniform(30, 90), rng.uniform(150, 255)])
    val = rng.uniform(90, 255)
    hsv = np.uint8([[[hue, sat, val]]])
    return tuple(int(c) for c in cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0])


def _word(rng: np.random.Generator, low: int = 3, high: int = 8) -> str:
    return "".join(rng.choice(list(_LETTERS), size=int(rng.integers(low, high + 1))))


def product_label(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """An RGB label like a retail package: colour blocks, stripes, a logo and printed text."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = _colour(rng)
    for _ in range(int(rng.integers(1, 4))):  # colour blocks
        x0, y0 = rng.integers(0, size, 2)
        w, h = rng.integers(size // 8, size // 2, 2)
        cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + w), int(y0 + h)), _colour(rng), -1)
    if rng.random() < 0.6:  # stripes, horizontal or diagonal
        period = int(rng.integers(size // 16, size // 4))
        width = max(2, int(period * rng.uniform(0.2, 0.6)))
        colour = _colour(rng)
        slant = int(rng.choice([0, 0, size // 2]))
        for offset in range(-size, 2 * size, period):
            pts = np.array([[0, offset], [size, offset + slant], [size, offset + slant + width], [0, offset + width]])
            cv2.fillPoly(img, [pts.astype(np.int32)], colour)
    if rng.random() < 0.7:  # round logo
        centre = tuple(int(c) for c in rng.integers(size // 5, 4 * size // 5, 2))
        radius = int(rng.integers(size // 12, size // 5))
        cv2.circle(img, centre, radius, _colour(rng), -1)
        cv2.circle(img, centre, max(1, radius // 2), _colour(rng), -1)
    for _ in range(int(rng.integers(1, 4))):  # printed text
        font = int(rng.choice(_FONTS))
        scale = rng.uniform(0.6, 1.8) * size / 256
        thickness = int(rng.integers(1, 4))
        origin = (int(rng.integers(0, size // 3)), int(rng.integers(size // 6, size)))
        cv2.putText(img, _word(rng), origin, font, scale, _colour(rng), thickness, cv2.LINE_AA)
    if rng.random() < 0.4:  # barcode
        x0, y0 = int(rng.integers(0, size // 2)), int(rng.integers(size // 2, size - size // 8))
        cv2.rectangle(img, (x0, y0), (x0 + size // 4, y0 + size // 8), (255, 255, 255), -1)
        x = x0 + 3
        while x < x0 + size // 4 - 3:
            bar = int(rng.integers(1, 4))
            cv2.rectangle(img, (x, y0 + 3), (x + bar - 1, y0 + size // 8 - 3), (0, 0, 0), -1)
            x += bar + int(rng.integers(1, 4))
    return img


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in [0, 1]: random cells, bicubically enlarged."""
    small = rng.random((cells, cells)).astype(np.float32)
    return np.clip(cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC), 0, 1)


def surface(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """An RGB surface texture: wood grain, tiles, marble-like noise, cardboard or plain paint."""
    base = np.array(_colour(rng), np.float32)
    other = np.array(_colour(rng), np.float32)
    style = rng.choice(["wood", "tiles", "marble", "cardboard", "plain"])
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if style == "wood":
        warp = _smooth_noise(rng, size, 6) * rng.uniform(2, 6)
        t = 0.5 + 0.5 * np.sin((yy * rng.uniform(10, 30) + warp) * 2 * np.pi)
        base = np.array([rng.uniform(110, 200), rng.uniform(70, 130), rng.uniform(30, 80)], np.float32)
        other = base * rng.uniform(0.55, 0.8)
    elif style == "tiles":
        n = int(rng.integers(2, 6))
        t = (((xx * n).astype(int) + (yy * n).astype(int)) % 2).astype(np.float32)
        t = t * rng.uniform(0.2, 1.0)
    elif style == "marble":
        t = _smooth_noise(rng, size, 4) * 0.6 + _smooth_noise(rng, size, 16) * 0.4
        t = np.abs(np.sin(t * rng.uniform(4, 10)))
    elif style == "cardboard":
        base = np.array([rng.uniform(150, 200), rng.uniform(110, 150), rng.uniform(60, 100)], np.float32)
        other = base * 0.85
        t = _smooth_noise(rng, size, 32)
    else:
        t = _smooth_noise(rng, size, 8) * 0.15
    img = base * (1 - t[..., None]) + other * t[..., None]
    img += rng.normal(0, 4, img.shape).astype(np.float32)  # fine grain
    return np.clip(img, 0, 255).astype(np.uint8)


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an RGB image (MuJoCo reads texture files as RGB); lightly compressed, since
    they only pass from here to MuJoCo's decoder."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise RuntimeError("OpenCV could not encode a texture as PNG")
    return buf.tobytes()
