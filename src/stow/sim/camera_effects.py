"""What a real colour camera does to the light a renderer computes: defocus, vignetting, auto
exposure and white balance that get it a little wrong, shot and read noise that grow with the gain,
a camera's tone curve and colour, and now and then JPEG compression. Applied to the RGB frames
only; masks and depth never see it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

GAMMA = 2.2  # display encoding of MuJoCo's output and of the written frames
LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)  # Rec. 709 weights, on linear light
GAIN_RANGE = (0.25, 8.0)  # what the auto exposure can do


@dataclass(frozen=True)
class CameraResponse:
    """One sequence's colour camera; each frame adds its own exposure jitter, noise and JPEG."""

    exposure: float  # mean linear brightness the auto exposure aims for
    exposure_jitter: float  # standard deviation, in stops, of the exposure from frame to frame
    white_balance_strength: float  # share of the scene's colour cast the auto white balance removes
    white_balance_error: tuple[float, float, float]  # channel gains it gets wrong
    saturation: float
    black_level: float  # lifted blacks of a cheap tone curve, display units
    blur: float  # defocus, Gaussian sigma in pixels
    vignetting: float  # share of the light lost in the corners
    shot_noise: float  # noise variance per unit of linear signal, at unit gain
    read_noise: float  # noise standard deviation, linear units at unit gain
    jpeg_share: float  # share of frames that went through JPEG
    jpeg_quality: tuple[int, int]

    @classmethod
    def sample(cls, rng: np.random.Generator, width: int) -> CameraResponse:
        """A camera like the RealSense and Kinect colour sensors the data should pass for; the blur
        is in pixels of a 320-pixel-wide frame, scaled to `width`."""
        return cls(
            exposure=float(rng.uniform(0.13, 0.24)),
            exposure_jitter=float(rng.uniform(0.02, 0.1)),
            white_balance_strength=float(rng.uniform(0.5, 0.95)),
            white_balance_error=tuple(float(g) for g in np.exp(rng.normal(0, 0.04, 3))),
            saturation=float(rng.uniform(0.7, 0.95)),
            black_level=float(rng.uniform(0.0, 0.05)),
            blur=float(rng.uniform(0.25, 0.8) * width / 320),
            vignetting=float(rng.uniform(0.0, 0.35)),
            shot_noise=float(rng.uniform(0.0003, 0.0015)),
            read_noise=float(rng.uniform(0.0005, 0.002)),
            jpeg_share=float(rng.uniform(0.0, 0.5)),
            jpeg_quality=(int(rng.integers(45, 70)), 92),
        )

    def record(self) -> dict:
        return {k: (round(v, 5) if isinstance(v, float) else [round(x, 5) for x in v] if isinstance(v, tuple) else v)
                for k, v in asdict(self).items()}

    def _vignette(self, height: int, width: int) -> np.ndarray:
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        half_w, half_h = (width - 1) / 2, (height - 1) / 2
        r2 = ((xx - half_w) ** 2 + (yy - half_h) ** 2) / (half_w**2 + half_h**2)  # 1 in the corners
        return (1 - self.vignetting * r2)[..., None]

    def apply(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The frame this camera takes of a rendered `rgb` (uint8), drawing this frame's randomness
        from `rng`."""
        light = (rgb.astype(np.float32) / 255) ** GAMMA
        if self.blur > 0:
            light = cv2.GaussianBlur(light, (0, 0), self.blur)
        light *= self._vignette(*light.shape[:2])
        means = light.reshape(-1, 3).mean(axis=0) + 1e-6
        balance = (means.mean() / means) ** self.white_balance_strength * np.float32(self.white_balance_error)
        light *= balance.astype(np.float32)
        stops = rng.normal(0, self.exposure_jitter)
        brightness = float((light @ LUMA).mean()) + 1e-6
        gain = float(np.clip(self.exposure / brightness, *GAIN_RANGE)) * 2.0**stops
        light *= np.float32(gain)
        sigma = np.sqrt(self.shot_noise * gain * np.clip(light, 0, None) + (self.read_noise * gain) ** 2)
        light += sigma * rng.standard_normal(light.shape, dtype=np.float32)
        display = np.clip(light, 0, 1) ** (1 / GAMMA)
        grey = display.mean(axis=-1, keepdims=True)
        display = self.black_level + (1 - self.black_level) * (grey + self.saturation * (display - grey))
        frame = np.clip(np.round(display * 255), 0, 255).astype(np.uint8)
        if rng.random() < self.jpeg_share:
            quality = int(rng.integers(*self.jpeg_quality))
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise RuntimeError("OpenCV could not encode a frame as JPEG")
            frame = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        return frame
