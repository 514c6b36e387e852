"""Camera calibration: the homography from image pixels to world positions on the LED plane.

A calibration maps *distorted* image pixels (what the camera delivers; u right, v down, OpenCV
pixel-centre convention) to world positions [m] (x right, y up) on the LED plane, the plane of the
robots' LED centres. When the lens is modelled (a camera matrix and OpenCV distortion
coefficients), pixels are first undistorted with :func:`cv2.undistortPoints` (``P`` = the camera
matrix, so they stay in pixels) and the homography acts on undistorted pixels.

A calibration is fitted from pixel/world correspondences (:func:`fit_homography`), for instance
read from a CSV file of clicked markers (:func:`read_pairs`), or from the synthetic camera's model
(:func:`from_camera_model`), which goes through the same fit. It is stored as JSON.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarm.camera.model import CameraModel
from swarm.config import ConfigError

FORMAT_VERSION = 1
"""Version of the JSON calibration file."""

RANSAC_MIN_POINTS = 9
"""With at least this many correspondences, :func:`fit_homography` uses RANSAC."""

MAX_CONDITION = 1e12
"""Homographies (and camera matrices) with a larger condition number count as singular."""

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
"""Iterate the undistortion to convergence (OpenCV's default stops after 5 iterations)."""

_DIST_SIZES = (4, 5, 8, 12, 14)


class CalibrationError(ValueError):
    """A calibration cannot be fitted, read or used; the message says why."""


def _points(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as finite float64 points of shape (..., 2); CalibrationError naming ``name``."""
    try:
        pts = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{name}: not an array of numbers") from None
    if pts.ndim == 0 or pts.shape[-1] != 2:
        raise CalibrationError(f"{name}: expected shape (..., 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise CalibrationError(f"{name}: contains non-finite values")
    return pts


def _matrix(value: Any, name: str, shape: tuple[int, ...] | None = None) -> NDArray[np.float64]:
    """A finite, read-only float64 copy of ``value``; CalibrationError unless of ``shape``."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{name}: not an array of numbers") from None
    if shape is not None and arr.shape != shape:
        raise CalibrationError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{name}: contains non-finite values")
    arr.flags.writeable = False
    return arr


def _check_invertible(mat: NDArray[np.float64], name: str) -> None:
    cond = np.linalg.cond(mat)
    if not math.isfinite(cond) or cond > MAX_CONDITION:
        raise CalibrationError(f"{name} is singular (condition number {cond:.3g})")


def _apply(h: ArrayLike, pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Apply the 3x3 homography ``h`` to points (N, 2)."""
    mat = np.asarray(h, dtype=np.float64)
    hom = pts @ mat[:, :2].T + mat[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return hom[:, :2] / hom[:, 2:3]


@dataclass(frozen=True, eq=False)
class Calibration:
    """The mapping between image pixels and world positions [m] on the LED plane."""

    homography: NDArray[np.float64]
    """3x3: undistorted pixel (u, v, 1) -> world (x, y, 1) [m, LED plane], up to scale."""
    image_size: tuple[int, int]
    """(width, height) of the calibrated image [px]."""
    camera_matrix: NDArray[np.float64] | None = None
    """3x3 intrinsics K; None: the image is taken as undistorted."""
    dist_coeffs: NDArray[np.float64] | None = None
    """OpenCV distortion coefficients (4, 5, 8, 12 or 14); None: zero. Needs ``camera_matrix``."""
    rms_error_m: float = 0.0
    """RMS world residual of the fit on the points it used [m]."""
    points: int = 0
    """How many correspondences the fit used (RANSAC inliers when RANSAC ran)."""

    def __post_init__(self) -> None:
        h = _matrix(self.homography, "homography", (3, 3))
        _check_invertible(h, "homography")
        object.__setattr__(self, "homography", h)
        size = tuple(self.image_size) if isinstance(self.image_size, tuple | list) else ()
        if len(size) != 2 or not all(
            isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0 for v in size
        ):
            raise CalibrationError(f"image_size must be two positive integers, got {size!r}")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        if self.camera_matrix is not None:
            k = _matrix(self.camera_matrix, "camera_matrix", (3, 3))
            _check_invertible(k, "camera_matrix")
            object.__setattr__(self, "camera_matrix", k)
        if self.dist_coeffs is not None:
            if self.camera_matrix is None:
                raise CalibrationError("dist_coeffs need a camera_matrix")
            d = _matrix(self.dist_coeffs, "dist_coeffs").reshape(-1)
            if d.size not in _DIST_SIZES:
                raise CalibrationError(
                    f"dist_coeffs: expected 4, 5, 8, 12 or 14 values, got {d.size}"
                )
            object.__setattr__(self, "dist_coeffs", d)
        if not (math.isfinite(self.rms_error_m) and self.rms_error_m >= 0):
            raise CalibrationError(f"rms_error_m must be >= 0, got {self.rms_error_m}")
        if isinstance(self.points, bool) or not isinstance(self.points, int) or self.points < 0:
            raise CalibrationError(f"points must be an integer >= 0, got {self.points!r}")

    # ---------------------------------------------------------------------------------------

    def undistort(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Undistorted pixels (..., 2) of distorted pixels ``uv`` (..., 2) (identity without K)."""
        pts = _points(uv, "uv")
        if self.camera_matrix is None or pts.size == 0:
            return pts.copy()
        flat = pts.reshape(-1, 1, 2)
        out = cv2.undistortPoints(
            flat,
            self.camera_matrix,
            self._dist(),
            P=self.camera_matrix,
            criteria=_UNDISTORT_CRITERIA,
        )
        return np.asarray(out, dtype=np.float64).reshape(pts.shape)

    def distort(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Distorted pixels (..., 2) of undistorted pixels ``uv`` (..., 2) (identity without K)."""
        pts = _points(uv, "uv")
        if self.camera_matrix is None or pts.size == 0:
            return pts.copy()
        flat = pts.reshape(-1, 2)
        rays = np.column_stack([flat, np.ones(len(flat))]) @ np.linalg.inv(self.camera_matrix).T
        rays /= rays[:, 2:3]
        zero = np.zeros(3)
        out, _ = cv2.projectPoints(rays, zero, zero, self.camera_matrix, self._dist())
        return np.asarray(out, dtype=np.float64).reshape(pts.shape)

    def pixel_to_world(self, uv: ArrayLike) -> NDArray[np.float64]:
        """World positions (..., 2) [m, LED plane] of distorted image pixels ``uv`` (..., 2)."""
        und = self.undistort(uv)
        return _apply(self.homography, und.reshape(-1, 2)).reshape(und.shape)

    def world_to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Distorted image pixels (..., 2) of world positions ``xy`` (..., 2) [m, LED plane]."""
        pts = _points(xy, "xy")
        und = _apply(np.linalg.inv(self.homography), pts.reshape(-1, 2)).reshape(pts.shape)
        return self.distort(und)

    def _dist(self) -> NDArray[np.float64]:
        return np.zeros(5) if self.dist_coeffs is None else self.dist_coeffs

    # ---------------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready mapping of this calibration, with ``"version"``."""
        return {
            "version": FORMAT_VERSION,
            "homography": self.homography.tolist(),
            "image_size": list(self.image_size),
            "camera_matrix": None if self.camera_matrix is None else self.camera_matrix.tolist(),
            "dist_coeffs": None if self.dist_coeffs is None else self.dist_coeffs.tolist(),
            "rms_error_m": self.rms_error_m,
            "points": self.points,
        }

    @classmethod
    def from_dict(cls, data: Any, where: str = "calibration") -> Calibration:
        """Inverse of :meth:`to_dict`; CalibrationError prefixed with ``where`` on any defect."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{where}: expected a JSON object at the top level")
        if data.get("version") != FORMAT_VERSION:
            raise CalibrationError(
                f"{where}: unsupported version {data.get('version')!r} (expected {FORMAT_VERSION})"
            )
        known = {"version", "homography", "image_size", "camera_matrix", "dist_coeffs"}
        known |= {"rms_error_m", "points"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CalibrationError(f"{where}: unknown keys {unknown}")
        for key in ("homography", "image_size"):
            if key not in data:
                raise CalibrationError(f"{where}: missing key {key!r}")
        size = data["image_size"]
        if not isinstance(size, list) or len(size) != 2:
            raise CalibrationError(f"{where}: image_size must be [width, height]")
        rms = data.get("rms_error_m", 0.0)
        if isinstance(rms, bool) or not isinstance(rms, int | float):
            raise CalibrationError(f"{where}: rms_error_m must be a number, got {rms!r}")
        try:
            return cls(
                homography=data["homography"],
                image_size=(size[0], size[1]),
                camera_matrix=data.get("camera_matrix"),
                dist_coeffs=data.get("dist_coeffs"),
                rms_error_m=float(rms),
                points=data.get("points", 0),
            )
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write this calibration to ``path`` as JSON (see :meth:`to_dict`)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration saved by :meth:`save`; CalibrationError naming the file on defects."""
        p = Path(path)
        text = _read_text(p, "calibration file")
        try:
            # Python's json accepts NaN and Infinity; the finiteness checks reject them.
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{p}: not valid JSON: {exc}") from None
        return cls.from_dict(data, str(p))


def load_option(path: str, option: str) -> Calibration | None:
    """The calibration a command-line ``option`` names, None for ""; a defect is a ValueError
    (a ConfigError to the command line) naming the option and the file."""
    if not path:
        return None
    try:
        return Calibration.load(path)
    except CalibrationError as exc:
        raise ConfigError(f"{option}: {exc}") from None


# --------------------------------------------------------------------------------------------


def _read_text(p: Path, what: str) -> str:
    """The text of ``p``; CalibrationError naming the file when it cannot be read."""
    try:
        return p.read_text()
    except FileNotFoundError:
        raise CalibrationError(f"{p}: no such {what}") from None
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CalibrationError(f"{p}: not a text file") from None


def _check_spread(pts: NDArray[np.float64], name: str) -> None:
    """CalibrationError if the points (N, 2) are (nearly) collinear or coincident."""
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] == 0 or sv[1] / sv[0] < 1e-6:
        raise CalibrationError(f"{name}: the points are collinear or coincide")


def fit_homography(
    pixels: ArrayLike,
    world: ArrayLike,
    image_size: tuple[int, int],
    camera_matrix: ArrayLike | None = None,
    dist_coeffs: ArrayLike | None = None,
    ransac_threshold_m: float = 0.02,
) -> Calibration:
    """Fit the calibration from correspondences ``pixels`` (N, 2) [px] <-> ``world`` (N, 2) [m].

    ``pixels`` are as the camera delivers them; with ``camera_matrix`` (and ``dist_coeffs``) they
    are undistorted first. :func:`cv2.findHomography` runs with method 0 (least squares on all
    points, refined with Levenberg-Marquardt) for up to 8 correspondences and with RANSAC from 9
    on; RANSAC drops points whose world residual exceeds ``ransac_threshold_m`` [m] and refits on
    the rest. ``rms_error_m`` and ``points`` describe the points the fit used.

    CalibrationError for fewer than 4 correspondences, mismatched or non-finite input, collinear
    points, or a fit that fails.
    """
    px = _points(pixels, "pixels")
    wd = _points(world, "world")
    if px.ndim != 2 or wd.ndim != 2:
        raise CalibrationError("pixels and world must have shape (N, 2)")
    if len(px) != len(wd):
        raise CalibrationError(f"{len(px)} pixels but {len(wd)} world points")
    if len(px) < 4:
        raise CalibrationError(f"need at least 4 correspondences, got {len(px)}")
    if not (math.isfinite(ransac_threshold_m) and ransac_threshold_m > 0):
        raise CalibrationError(f"ransac_threshold_m must be > 0, got {ransac_threshold_m}")
    if camera_matrix is None and dist_coeffs is not None:
        raise CalibrationError("dist_coeffs need a camera_matrix")
    # Validate the lens first: an identity homography stands in until the fit.
    lens = Calibration(np.eye(3), image_size, camera_matrix, dist_coeffs)  # type: ignore[arg-type]
    und = lens.undistort(px)
    _check_spread(und, "pixels")
    _check_spread(wd, "world")
    method = cv2.RANSAC if len(px) >= RANSAC_MIN_POINTS else 0
    found, mask = cv2.findHomography(und, wd, method, ransac_threshold_m)
    if found is None or not np.all(np.isfinite(found)):
        raise CalibrationError("no homography fits these points (degenerate configuration)")
    h = np.asarray(found, dtype=np.float64)
    # Method 0 fits every point (OpenCV still fills the mask by the threshold: ignore it).
    ransac = method == cv2.RANSAC and mask is not None
    used = mask.reshape(-1).astype(bool) if ransac else np.ones(len(px), bool)
    if used.sum() < 4:
        raise CalibrationError("fewer than 4 points agree on a homography")
    residual = _apply(h, und[used]) - wd[used]
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    if not math.isfinite(rms):
        raise CalibrationError("no homography fits these points (degenerate configuration)")
    return Calibration(
        homography=h / h[2, 2] if h[2, 2] != 0 else h,
        image_size=lens.image_size,
        camera_matrix=lens.camera_matrix,
        dist_coeffs=lens.dist_coeffs,
        rms_error_m=rms,
        points=int(used.sum()),
    )


def from_camera_model(model: CameraModel, grid: int = 5) -> Calibration:
    """The calibration of the synthetic camera ``model``, fitted like a real one.

    A ``grid`` x ``grid`` raster over the undistorted image is mapped to the LED plane with the
    model's homography; those world points are projected through :meth:`CameraModel.project`
    (with distortion) and the correspondences go through :func:`fit_homography` with the model's
    camera matrix and distortion.
    """
    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise CalibrationError(f"grid must be an integer >= 2, got {grid!r}")
    u, v = np.meshgrid(
        np.linspace(0, model.width - 1, grid), np.linspace(0, model.height - 1, grid)
    )
    raster = np.column_stack([u.ravel(), v.ravel()])
    world = _apply(np.linalg.inv(model.homography()), raster)
    pixels = model.project(world)
    return fit_homography(
        pixels,
        world,
        (model.width, model.height),
        camera_matrix=model.camera_matrix(),
        dist_coeffs=model.dist_coeffs(),
    )


def read_pairs(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Correspondences from a CSV file with header ``u,v,x,y`` (pixels [px], world [m]).

    Columns may come in any order; blank lines and lines starting with ``#`` are skipped.
    Returns (pixels (N, 2), world (N, 2)). CalibrationError naming the line of a bad row.
    """
    p = Path(path)
    text = _read_text(p, "file")
    header: list[str] | None = None
    rows: list[list[float]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([line]))]
        if header is None:
            header = [c.lower() for c in cells]
            if sorted(header) != ["u", "v", "x", "y"]:
                raise CalibrationError(
                    f"{p}:{number}: expected the header u,v,x,y, got {','.join(cells)}"
                )
            continue
        if len(cells) != 4:
            raise CalibrationError(f"{p}:{number}: expected 4 values, got {len(cells)}")
        try:
            values = dict(zip(header, (float(c) for c in cells), strict=True))
        except ValueError:
            raise CalibrationError(f"{p}:{number}: not a number in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in values.values()):
            raise CalibrationError(f"{p}:{number}: non-finite value in {line.strip()!r}")
        rows.append([values["u"], values["v"], values["x"], values["y"]])
    if header is None:
        raise CalibrationError(f"{p}: empty file (expected the header u,v,x,y)")
    if not rows:
        raise CalibrationError(f"{p}: no correspondences after the header")
    arr = np.array(rows, dtype=np.float64)
    return arr[:, :2].copy(), arr[:, 2:].copy()
