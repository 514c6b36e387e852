"""The overhead camera: a pinhole model with radial distortion, looking down at the arena.

Frames: the world has x to the right, y up and z up from the floor (metres); the image has u to
the right and v down (pixels), with OpenCV's convention that integer coordinates are pixel
centres, so the image centre is ((width - 1) / 2, (height - 1) / 2). The camera frame is OpenCV's:
x along u, y along v, z along the optical axis.

The camera is placed so that its optical axis passes through ``center`` on the LED plane (the
plane of the robots' LED centres, ``plane_z`` above the floor; a centre that is not set is the
arena's centre, placed by :meth:`CameraModel.over_arena`) and its centre of projection is
``mount_height`` above the floor. With ``yaw = 0`` and no tilt it looks straight down: world +x
is image +u and world +y is image -v. Distortion follows OpenCV's radial model with ``k1, k2``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.config import ArenaConfig, ConfigError, opt

MAX_TILT_RAD = 0.5
"""Largest accepted pitch or roll [rad]: the model is an overhead camera."""


def rotation_world_to_camera(yaw: float, pitch: float, roll: float) -> NDArray[np.float64]:
    """Rotation R (3x3) with X_camera = R @ X_world for an overhead camera.

    ``yaw`` turns the image u axis from world +x toward world +y; ``pitch`` then turns the camera
    about its own x axis (u) and ``roll`` about its own y axis (v) [rad].
    """
    c, s = math.cos(yaw), math.sin(yaw)
    # Rows: the camera axes in world coordinates. z looks down, x = u axis, y = z cross x.
    base = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    ry = np.array([[cr, 0.0, sr], [0.0, 1.0, 0.0], [-sr, 0.0, cr]])
    return rx @ ry @ base


@dataclass(frozen=True)
class CameraModel:
    """A pinhole overhead camera looking down at the arena."""

    width: int = opt(1280, "image width [px]")
    height: int = opt(960, "image height [px]")
    px_per_m: float = opt(440.0, "image scale at the LED plane [px/m]")
    center: tuple[float, ...] | None = opt(
        None,
        "world point on the optical axis x,y [m]; not set: the arena's centre (swarm up), else "
        "the default arena's centre (1.25, 1.0)",
    )
    mount_height: float = opt(2.5, "camera height above the floor [m]")
    yaw: float = opt(0.0, "rotation of the image u axis from world x [rad]")
    tilt: tuple[float, ...] = opt((0.0, 0.0), "small pitch, roll of the camera [rad]")
    k1: float = opt(0.0, "radial distortion k1 (OpenCV model)")
    k2: float = opt(0.0, "radial distortion k2")
    plane_z: float = opt(0.0365, "height of the LED plane above the floor [m]")

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 16:
                raise ConfigError(f"--{name} must be an integer >= 16, got {value!r}")
        if not (math.isfinite(self.px_per_m) and self.px_per_m > 0):
            raise ConfigError(f"--px-per-m must be > 0, got {self.px_per_m}")
        if self.center is not None and (
            len(self.center) != 2 or not all(math.isfinite(v) for v in self.center)
        ):
            raise ConfigError(f"--center must be two finite numbers x,y, got {self.center}")
        if not (math.isfinite(self.plane_z) and self.plane_z >= 0):
            raise ConfigError(f"--plane-z must be >= 0, got {self.plane_z}")
        if not (math.isfinite(self.mount_height) and self.mount_height > self.plane_z):
            raise ConfigError(
                f"--mount-height must be above --plane-z ({self.plane_z}), got {self.mount_height}"
            )
        if not math.isfinite(self.yaw):
            raise ConfigError(f"--yaw must be finite, got {self.yaw}")
        if len(self.tilt) != 2 or not all(
            math.isfinite(v) and abs(v) <= MAX_TILT_RAD for v in self.tilt
        ):
            raise ConfigError(
                f"--tilt must be pitch,roll with |angle| <= {MAX_TILT_RAD} rad, got {self.tilt}"
            )
        for name in ("k1", "k2"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"--{name} must be finite, got {getattr(self, name)}")
        # Undistortion (an iteration) only converges where r (1 + k1 r^2 + k2 r^4) grows with r:
        # demand that out to 1.5x the normalised radius of the image corners.
        r = np.linspace(0.0, 1.5 * math.hypot(self.width, self.height) / 2 / self.focal, 64)
        if np.any(1 + 3 * self.k1 * r**2 + 5 * self.k2 * r**4 <= 0.1):
            raise ConfigError(
                f"--k1 {self.k1}, --k2 {self.k2}: the distortion folds the image "
                "(the radius is not monotonic out to the image corners)"
            )

    @property
    def resolved_center(self) -> tuple[float, float]:
        """The world point x, y [m] on the optical axis: ``center``, or if not set the centre of
        the default arena (:class:`~swarm.config.ArenaConfig`, 2.5 x 2.0 m: (1.25, 1.0))."""
        return _center_or(self.center, ArenaConfig())

    def over_arena(self, arena: ArenaConfig) -> CameraModel:
        """This camera, aimed at the centre of ``arena`` if its centre is not set."""
        if self.center is not None:
            return self
        return dataclasses.replace(self, center=_center_or(None, arena))

    # ---------------------------------------------------------------------------------------
    # Intrinsics and extrinsics

    @property
    def focal(self) -> float:
        """Focal length [px]: ``px_per_m`` times the distance from the camera to the LED plane."""
        return self.px_per_m * (self.mount_height - self.plane_z)

    @property
    def principal_point(self) -> tuple[float, float]:
        """The image centre (u, v) [px] (pixel-centre convention)."""
        return (self.width - 1) / 2, (self.height - 1) / 2

    def camera_matrix(self) -> NDArray[np.float64]:
        """The 3x3 intrinsic matrix K (square pixels, no skew, principal point at the centre)."""
        f = self.focal
        cu, cv = self.principal_point
        return np.array([[f, 0.0, cu], [0.0, f, cv], [0.0, 0.0, 1.0]])

    def dist_coeffs(self) -> NDArray[np.float64]:
        """OpenCV distortion coefficients (k1, k2, p1, p2, k3) = (k1, k2, 0, 0, 0)."""
        return np.array([self.k1, self.k2, 0.0, 0.0, 0.0])

    def rotation(self) -> NDArray[np.float64]:
        """Rotation R (3x3) with X_camera = R @ (X_world - camera_position())."""
        return rotation_world_to_camera(self.yaw, self.tilt[0], self.tilt[1])

    def camera_position(self) -> NDArray[np.float64]:
        """Centre of projection (x, y, z) [m, world frame]: ``mount_height`` above the floor.

        It lies on the optical axis through ``center`` on the LED plane.
        """
        axis = self.rotation()[2]  # optical axis in world coordinates, pointing down
        depth = (self.mount_height - self.plane_z) / -axis[2]
        cx, cy = self.resolved_center
        on_plane = np.array([cx, cy, self.plane_z])
        return on_plane - depth * axis

    # ---------------------------------------------------------------------------------------
    # Mappings

    def project(self, xy: ArrayLike, z: float | None = None) -> NDArray[np.float64]:
        """Distorted image points (..., 2) [px] of world points ``xy`` (..., 2) [m] at height ``z``.

        ``z`` [m] defaults to the LED plane. Points at or above the camera give NaN.
        """
        pts = np.asarray(xy, dtype=np.float64)
        if pts.ndim == 0 or pts.shape[-1] != 2:
            raise ValueError(f"xy: expected shape (..., 2), got {pts.shape}")
        height = self.plane_z if z is None else float(z)
        rot = self.rotation()
        cam_pos = self.camera_position()
        rel = np.stack(
            [pts[..., 0] - cam_pos[0], pts[..., 1] - cam_pos[1], np.full(pts.shape[:-1], 0.0)],
            axis=-1,
        )
        rel[..., 2] = height - cam_pos[2]
        cam = rel @ rot.T
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.where(cam[..., 2] > 0, cam[..., 2], np.nan)
            xn = cam[..., 0] / depth
            yn = cam[..., 1] / depth
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (self.k1 + self.k2 * r2)
        f = self.focal
        cu, cv = self.principal_point
        return np.stack([f * xn * radial + cu, f * yn * radial + cv], axis=-1)

    def homography(self) -> NDArray[np.float64]:
        """3x3 H mapping world (x, y, 1) [m] on the LED plane to undistorted pixels (H[2,2] = 1)."""
        rot = self.rotation()
        t = rot @ (np.array([0.0, 0.0, self.plane_z]) - self.camera_position())
        h = self.camera_matrix() @ np.column_stack([rot[:, 0], rot[:, 1], t])
        return h / h[2, 2]

    def metres_to_px(self, r: float) -> float:
        """Approximate image length [px] of a length ``r`` [m] on the LED plane.

        Exact on the optical axis without tilt or distortion.
        """
        return r * self.px_per_m


def _center_or(center: tuple[float, ...] | None, arena: ArenaConfig) -> tuple[float, float]:
    """``center`` as x, y [m], or the centre of ``arena`` if it is None."""
    if center is not None:
        return (center[0], center[1])
    return (arena.arena_width / 2, arena.arena_height / 2)
