"""A synthetic overhead camera: renders the arena's lit Sphero balls as the real camera sees them.

Each robot's whole shell glows with its LED colour, so a lit robot is a bright disc of the robot's
projected radius with a soft halo; a dark robot is a grey disc barely above the floor. The image
adds what makes tracking hard on real footage: uneven lighting of the floor, static floor
reflections (bright, but smaller and dimmer than a lit robot), transient glints (flicker), LEDs
missing from single frames (dropout), optical blur and sensor noise.

Rendering is cheap enough for the simulator's frame rate: the floor, its lighting and the static
reflections are rendered (and blurred) once; each frame starts from that background plus one of a
few precomputed noise frames at a random offset, and each ball is drawn and blurred only in a small
window around it. Mono frames are uint8 (H, W); colour frames are BGR uint8 (H, W, 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtri

from swarm.camera.model import CameraModel
from swarm.config import RenderConfig
from swarm.robot import RobotSpec

SHELL_LEVEL = 0.3
"""Brightness of a dark shell above the floor, as a fraction of ``floor_level``."""

HALO_LEVEL = 0.35
"""Brightness of the halo at the rim of a lit ball, as a fraction of its LED level."""

NOISE_FRAMES = 4
"""How many noise frames are precomputed; each frame uses one at a random offset."""

NOISE_PAD = 64
"""Extra rows and columns of each noise frame [px], the range of the random offsets."""

LUMA = (0.299, 0.587, 0.114)
"""Weights of R, G, B in the mono camera's response (ITU-R BT.601 luma)."""


@dataclass(frozen=True)
class LedBlob:
    """One robot as the camera sees it: position and LED state."""

    x: float
    """Centre x [m, world frame]."""
    y: float
    """Centre y [m, world frame]."""
    r: int = 255
    """LED red [0..255]."""
    g: int = 255
    """LED green [0..255]."""
    b: int = 255
    """LED blue [0..255]."""
    brightness: float = 1.0
    """LED brightness [0..1]; 0 (or colour 0,0,0) is a dark LED."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise ValueError(f"LedBlob position must be finite, got ({self.x}, {self.y})")
        if not all(0 <= c <= 255 for c in (self.r, self.g, self.b)):
            raise ValueError(f"LedBlob colour must be in 0..255, got {(self.r, self.g, self.b)}")
        if not 0.0 <= self.brightness <= 1.0:
            raise ValueError(f"LedBlob brightness must be in [0, 1], got {self.brightness}")

    @property
    def lit(self) -> bool:
        """Whether the LED emits any light."""
        return self.brightness > 0 and (self.r or self.g or self.b) != 0


class SyntheticCamera:
    """Renders frames of the arena seen by the overhead camera ``model``.

    Everything random (reflections, the lighting gradient's direction, noise, flicker, dropout) is
    drawn from generators seeded with ``cfg.resolved_seed``, so a camera renders the same frame
    sequence for the same blob sequence. The static scene and the per-frame draws use separate
    streams: turning flicker or dropout on does not move the reflections.
    """

    def __init__(
        self, model: CameraModel, cfg: RenderConfig, robot_radius: float = RobotSpec().radius
    ) -> None:
        if not (math.isfinite(robot_radius) and robot_radius > 0):
            raise ValueError(f"robot_radius must be > 0, got {robot_radius}")
        self.model = model
        self.cfg = cfg
        self.robot_radius = robot_radius
        static, noise, frames = np.random.SeedSequence(cfg.resolved_seed).spawn(3)
        self._channels = 3 if cfg.colour else 1
        self._reflections = np.zeros((0, 2))
        self._background = self._render_background(np.random.default_rng(static))
        self._noise = self._make_noise(np.random.default_rng(noise))
        self._rng = np.random.default_rng(frames)
        self._frame_index = -1
        self._last_visible: tuple[bool, ...] = ()
        self._last_flicker = np.zeros((0, 2))

    # ---------------------------------------------------------------------------------------

    @property
    def frame_index(self) -> int:
        """Index of the frame the last :meth:`render` returned (0 for the first; -1 before)."""
        return self._frame_index

    @property
    def last_visible(self) -> tuple[bool, ...]:
        """Per blob of the last frame: whether it was drawn lit (its LED can be detected).

        False for a dark LED, an LED hidden by dropout, and a robot whose centre is off the image.
        """
        return self._last_visible

    @property
    def reflection_pixels(self) -> NDArray[np.float64]:
        """Image positions (K, 2) [px] of the static floor reflections."""
        return self._reflections.copy()

    @property
    def last_flicker(self) -> NDArray[np.float64]:
        """Image positions (M, 2) [px] of the transient false blobs of the last frame."""
        return self._last_flicker.copy()

    def render(self, blobs: Sequence[LedBlob]) -> NDArray[np.uint8]:
        """A new frame showing ``blobs``: uint8 (H, W) in mono, BGR uint8 (H, W, 3) in colour."""
        cfg, model, rng = self.cfg, self.model, self._rng
        frame = self._noisy_background()
        dropped = rng.random(len(blobs)) < cfg.led_dropout
        visible = [False] * len(blobs)
        if blobs:
            xy = np.array([(b.x, b.y) for b in blobs], dtype=np.float64)
            centres = model.project(xy, self.robot_radius)
            rims = model.project(xy + np.array([self.robot_radius, 0.0]), self.robot_radius)
            radii = np.linalg.norm(rims - centres, axis=1)
            shell = SHELL_LEVEL * cfg.floor_level
            for i, blob in enumerate(blobs):
                (u, v), radius = centres[i], radii[i]
                if not (math.isfinite(u) and math.isfinite(v) and math.isfinite(radius)):
                    continue
                lit = blob.lit and not dropped[i]
                levels = self._led_levels(blob) if lit else (0.0,) * self._channels
                self._draw(frame, u, v, radius, cfg.glow_px if lit else 0.0, levels, shell)
                inside = -0.5 <= u < model.width - 0.5 and -0.5 <= v < model.height - 0.5
                visible[i] = bool(lit and inside)
        count = int(rng.poisson(cfg.flicker)) if cfg.flicker > 0 else 0
        flicker = np.zeros((count, 2))
        if count:
            flicker = rng.uniform((0, 0), (model.width - 1, model.height - 1), (count, 2))
            radii = rng.uniform(1.5, 3.0, count)
            gains = rng.uniform(0.7, 1.0, count) * cfg.led_gain
            for (u, v), radius, gain in zip(flicker, radii, gains, strict=True):
                self._draw(frame, u, v, radius, 1.0, (gain,) * self._channels, 0.0)
        self._last_flicker = flicker
        self._last_visible = tuple(visible)
        self._frame_index += 1
        return frame

    # ---------------------------------------------------------------------------------------

    def _led_levels(self, blob: LedBlob) -> tuple[float, ...]:
        """Peak brightness [DN] per channel (B, G, R in colour) of a lit LED."""
        scale = self.cfg.led_gain * blob.brightness / 255.0
        if self._channels == 1:
            return (scale * (LUMA[0] * blob.r + LUMA[1] * blob.g + LUMA[2] * blob.b),)
        return (scale * blob.b, scale * blob.g, scale * blob.r)

    def _sprite(
        self, du: NDArray[np.float32], dv: NDArray[np.float32], radius: float, glow: float
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(coverage, light) profiles of a ball of ``radius`` [px] at offsets ``du``, ``dv``.

        ``coverage`` is the anti-aliased disc (the shell), ``light`` the LED's glow: 1 at the
        centre, a slight fall-off to the rim, then a Gaussian halo of width ``glow`` [px].
        """
        d = np.sqrt(du * du + dv * dv)
        coverage = np.clip(radius + 0.5 - d, 0.0, 1.0)
        dome = np.sqrt(np.clip(1.0 - (d / radius) ** 2, 0.0, 1.0))
        light = coverage * (0.8 + 0.2 * dome)
        if glow > 0:
            out = np.maximum(d - radius, 0.0) / glow
            light += (1.0 - coverage) * (HALO_LEVEL * np.exp(-0.5 * out * out))
        return coverage.astype(np.float32), light.astype(np.float32)

    def _draw(
        self,
        frame: NDArray[np.uint8],
        u: float,
        v: float,
        radius: float,
        glow: float,
        levels: tuple[float, ...],
        shell: float,
    ) -> None:
        """Add one ball (or glint) centred at (u, v) [px] to ``frame`` in a window around it."""
        blur = self.cfg.blur_px
        half = math.ceil(radius + 3.0 * glow + 3.0 * blur + 2.0)
        u0, v0 = round(u) - half, round(v) - half
        size = 2 * half + 1
        height, width = frame.shape[:2]
        cu0, cv0 = max(u0, 0), max(v0, 0)
        cu1, cv1 = min(u0 + size, width), min(v0 + size, height)
        if cu0 >= cu1 or cv0 >= cv1:
            return
        du = np.arange(u0, u0 + size, dtype=np.float32) - np.float32(u)
        dv = np.arange(v0, v0 + size, dtype=np.float32) - np.float32(v)
        coverage, light = self._sprite(du[None, :], dv[:, None], radius, glow)
        # Blur is linear: blur the two profiles once, then mix them into the channels.
        profiles = cv2.merge([coverage, light])
        if blur > 0:
            profiles = cv2.GaussianBlur(profiles, (0, 0), blur, borderType=cv2.BORDER_CONSTANT)
        mix = np.array([[shell, level] for level in levels], dtype=np.float32)
        sprite = cv2.transform(profiles, mix)
        window = frame[cv0:cv1, cu0:cu1]
        part = sprite[cv0 - v0 : cv1 - v0, cu0 - u0 : cu1 - u0]
        window[...] = cv2.add(window, part, dtype=cv2.CV_8U).reshape(window.shape)

    def _render_background(self, rng: np.random.Generator) -> NDArray[np.uint8]:
        """The floor under uneven lighting, with the static reflections, blurred; uint8."""
        cfg, model = self.cfg, self.model
        w, h = model.width, model.height
        u = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / ((w - 1) / 2)
        v = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / ((h - 1) / 2)
        r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0  # 0 at the centre, 1 in the corners
        angle = rng.uniform(0.0, 2.0 * math.pi)
        ramp = math.cos(angle) * u[None, :] + math.sin(angle) * v[:, None]
        ramp = (ramp - ramp.min()) / max(float(ramp.max() - ramp.min()), 1e-9)  # 0..1
        gain = 1.0 - cfg.lighting * (0.6 * r2 + 0.4 * ramp)
        gain /= gain.mean()  # floor_level is the mean
        floor = (cfg.floor_level * gain).astype(np.float32)
        image = np.repeat(floor[..., None], self._channels, axis=2)
        nominal = max(model.metres_to_px(self.robot_radius), 2.0)
        margin = min(nominal, w / 4, h / 4)
        count = cfg.reflections
        spots = rng.uniform((margin, margin), (w - 1 - margin, h - 1 - margin), (count, 2))
        radii = rng.uniform(0.3, 0.6, count) * nominal
        gains = rng.uniform(0.45, 0.75, count) * cfg.led_gain
        self._reflections = spots
        for (su, sv), radius, gain in zip(spots, radii, gains, strict=True):
            half = math.ceil(radius + 3.0)
            u0, v0 = round(su) - half, round(sv) - half
            du = np.arange(u0, u0 + 2 * half + 1, dtype=np.float32) - np.float32(su)
            dv = np.arange(v0, v0 + 2 * half + 1, dtype=np.float32) - np.float32(sv)
            _, light = self._sprite(du[None, :], dv[:, None], radius, 1.0)
            window = image[max(v0, 0) : v0 + 2 * half + 1, max(u0, 0) : u0 + 2 * half + 1]
            part = light[max(-v0, 0) :, max(-u0, 0) :][: window.shape[0], : window.shape[1]]
            window += gain * part[..., None]
        if cfg.blur_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), cfg.blur_px, borderType=cv2.BORDER_REFLECT)
        image = np.clip(np.rint(image), 0, 255).astype(np.uint8)
        return image.reshape(h, w) if self._channels == 1 else image.reshape(h, w, 3)

    def _make_noise(
        self, rng: np.random.Generator
    ) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
        """Precomputed sensor-noise frames, NOISE_PAD larger than the image each way.

        Each frame is a pair (positive part, negative part) of uint8 images: adding one and
        subtracting the other with saturation is exactly the clipped sum with the signed noise,
        and much faster than mixed-type arithmetic. The noise is Gaussian by table look-up of
        uniform 16-bit draws (normal quantiles of 65536 equal-probability bins, tails to 4.2
        sigma), several times faster than drawing normals.
        """
        if self.cfg.noise_std == 0:
            return []
        shape: tuple[int, ...] = (self.model.height + NOISE_PAD, self.model.width + NOISE_PAD)
        if self._channels == 3:
            shape = (*shape, 3)
        quantiles = np.rint(ndtri((np.arange(65536) + 0.5) / 65536) * self.cfg.noise_std)
        positive = np.clip(quantiles, 0, 255).astype(np.uint8)
        negative = np.clip(-quantiles, 0, 255).astype(np.uint8)
        frames: list[tuple[NDArray[np.uint8], NDArray[np.uint8]]] = []
        for _ in range(NOISE_FRAMES):
            index = rng.integers(0, 65536, shape, dtype=np.uint16)
            frames.append((positive[index], negative[index]))
        return frames

    def _noisy_background(self) -> NDArray[np.uint8]:
        """A fresh frame: the background plus noise from a random frame and offset."""
        if not self._noise:
            return self._background.copy()
        k = int(self._rng.integers(len(self._noise)))
        du, dv = (int(o) for o in self._rng.integers(0, NOISE_PAD + 1, 2))
        h, w = self.model.height, self.model.width
        positive, negative = (part[dv : dv + h, du : du + w] for part in self._noise[k])
        out = cv2.add(self._background, positive)
        cv2.subtract(out, negative, dst=out)
        return np.asarray(out, dtype=np.uint8).reshape(self._background.shape)
