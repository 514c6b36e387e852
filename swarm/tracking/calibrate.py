"""Calibration procedures: find known world points in camera images and fit the homography.

The fitted mapping itself lives in :mod:`swarm.tracking.calibration`. A calibration point is a
lit robot (its LED is what the tracker sees) placed at a known world position [m]; its image
position comes from the same detector the tracker runs, so the calibration holds at the LED
plane.

- :func:`calibrate_synthetic`: the simulator's camera, with a robot placed at each point of a
  grid over the arena by the program itself;
- :func:`calibrate_source`: a real camera or a video file: a person places a lit robot on each
  listed point in turn and confirms, and the program grabs and detects it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import ArenaConfig
from swarm.tracking.calibration import Calibration, CalibrationError, fit_homography
from swarm.tracking.detect import DetectorConfig, detect
from swarm.tracking.sources import FrameSource

BACKGROUND_PX = 6.0
"""A detection this close to one in the empty scene is a reflection, not the robot [px]."""


def grid_points(arena: ArenaConfig, nx: int = 5, ny: int = 4, margin: float = 0.15) -> NDArray:
    """An ``nx`` x ``ny`` grid of world points [m] over the arena, ``margin`` from the walls."""
    if nx < 2 or ny < 2:
        raise ValueError("a calibration grid needs at least 2 x 2 points")
    xs = np.linspace(margin, arena.arena_width - margin, nx)
    ys = np.linspace(margin, arena.arena_height - margin, ny)
    return np.array([(x, y) for y in ys for x in xs], dtype=np.float64)


def read_points(path: str) -> NDArray:
    """World points [m] from a CSV file with header ``x,y``."""
    from swarm.trajectory import load_csv

    try:
        return np.asarray(load_csv(path).points, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise CalibrationError(f"{path}: {exc}") from None


def led_position(
    image: NDArray[np.uint8], detector: DetectorConfig, background: NDArray | None = None
) -> NDArray | None:
    """The one LED in ``image`` [px], ignoring detections at ``background`` positions; None if
    there is not exactly one."""
    centers = detect(image, detector).centers
    if background is not None and len(background) and len(centers):
        d = np.linalg.norm(centers[:, None, :] - background[None, :, :], axis=2)
        centers = centers[d.min(axis=1) > BACKGROUND_PX]
    return centers[0] if len(centers) == 1 else None


def calibrate_synthetic(
    model: CameraModel,
    render: RenderConfig,
    detector: DetectorConfig,
    arena: ArenaConfig,
    points: NDArray | None = None,
) -> Calibration:
    """Calibrate the synthetic camera by rendering a lit robot at each point (default: a grid).

    Transient effects (flicker, LED dropout) are switched off, as a person calibrating would
    wait for a clean frame; static reflections stay and are told apart by an empty frame.
    The camera's intrinsics are the model's (a real rig gets them from a checkerboard).
    """
    clean = dataclasses.replace(render, flicker=0.0, led_dropout=0.0)
    camera = SyntheticCamera(model, clean)
    background = detect(camera.render([]), detector).centers
    world = grid_points(arena) if points is None else np.asarray(points, dtype=np.float64)
    found_px: list[NDArray] = []
    found_world: list[NDArray] = []
    for xy in world:
        uv = led_position(
            camera.render([LedBlob(float(xy[0]), float(xy[1]))]), detector, background
        )
        if uv is not None:
            found_px.append(uv)
            found_world.append(xy)
    return _fit(model, found_px, found_world, len(world))


def calibrate_source(
    source: FrameSource,
    points: Sequence[tuple[float, float]],
    detector: DetectorConfig,
    model: CameraModel,
    confirm: Callable[[int, tuple[float, float]], bool],
    frames: int = 5,
) -> Calibration:
    """Calibrate a real camera (or a recording): one lit robot on each world point in turn.

    ``confirm(i, point)`` is called before point ``i`` is measured (it asks the person to place
    the robot and returns False to skip the point). The LED position is the median over
    ``frames`` frames in which exactly one LED is seen. ``model`` supplies the image size and,
    when its distortion is not zero, the intrinsics.
    """
    found_px: list[NDArray] = []
    found_world: list[NDArray] = []
    for i, point in enumerate(points):
        if not confirm(i, point):
            continue
        seen: list[NDArray] = []
        tries = 0
        while len(seen) < frames and tries < 10 * frames and not source.finished:
            tries += 1
            cap = source.read(1.0)
            if cap is None:
                continue
            uv = led_position(cap.image, detector)
            if uv is not None:
                seen.append(uv)
        if len(seen) >= max(1, frames // 2):
            found_px.append(np.median(np.asarray(seen), axis=0))
            found_world.append(np.asarray(point, dtype=np.float64))
    return _fit(model, found_px, found_world, len(points))


def _fit(model: CameraModel, px: list[NDArray], world: list[NDArray], asked: int) -> Calibration:
    if len(px) < 4:
        raise CalibrationError(
            f"found the LED at {len(px)} of {asked} calibration points; at least 4 are needed "
            "(check the detector threshold and that exactly one LED is lit)"
        )
    distorted = model.k1 != 0.0 or model.k2 != 0.0
    return fit_homography(
        np.asarray(px),
        np.asarray(world),
        (model.width, model.height),
        camera_matrix=model.camera_matrix() if distorted else None,
        dist_coeffs=model.dist_coeffs() if distorted else None,
    )
