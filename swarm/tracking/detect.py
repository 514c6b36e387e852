"""LED blob detection in an overhead camera frame (pixel frame: u right, v down [px]).

The pipeline of the source paper: a brightness threshold, erosion then dilation (an opening that
removes specks smaller than the kernel), the external contours of what is left, filtered by area
and circularity, the largest ``max_detections`` kept. The morphology runs on the full frame (cheap
in OpenCV); each kept contour's centroid is computed on its own small region of interest: the
grey-level moments of the ROI masked by the filled contour, which gives a sub-pixel,
intensity-weighted centre.

Two robots passing close merge into one blob (a figure 8, or an oblong when the balls touch),
which the paper's pipeline would report as one LED between them, or drop as not round. With
``split`` (default on) every blob is first tested for several cores of its distance transform:
each core is one disc, the blob's pixels are shared out to the nearest core, and each part gives
its own detection (at 0.5 px of the true centres for touching balls, where the unsplit centroid
is 16 px off).

A colour frame is reduced to grey by the maximum over its channels, not by a luminance
conversion: a white LED saturates every channel, and the maximum keeps a slightly tinted LED
(or one whose blue channel dominates on a cheap sensor) as bright as a white one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from swarm.camera.frames import check_image
from swarm.config import DetectorConfig


@dataclass(frozen=True)
class Detections:
    """The LED blobs found in one frame, largest first."""

    centers: np.ndarray
    """(N, 2) float64 intensity-weighted centroids (u, v) [px, pixel frame]."""
    areas: np.ndarray
    """(N,) float64 contour areas [px^2]."""
    brightness: np.ndarray
    """(N,) float64 mean grey level inside each contour [DN]."""
    mask: np.ndarray
    """(H, W) uint8 cleaned binary mask (0/255) after threshold and morphology, for debug views."""

    def __len__(self) -> int:
        return int(self.centers.shape[0])


def to_grey(frame: np.ndarray) -> np.ndarray:
    """Validate ``frame`` and return it as one contiguous uint8 grey channel.

    Accepts mono (H, W) or BGR (H, W, 3) uint8; colour is reduced by the per-pixel maximum over
    the channels. Raises :class:`~swarm.camera.frames.FrameError` otherwise (the checks of
    :func:`~swarm.camera.frames.check_image`).
    """
    frame = check_image(frame)
    if frame.ndim == 2:
        return np.ascontiguousarray(frame)
    bgr = np.ascontiguousarray(frame)
    # three extractChannel calls are several times faster than one cv2.split here
    channel = cv2.extractChannel
    return cv2.max(cv2.max(channel(bgr, 0), channel(bgr, 1)), channel(bgr, 2))


def detect(frame: np.ndarray, cfg: DetectorConfig) -> Detections:
    """Find the LED blobs in ``frame`` (mono or BGR uint8); see the module docstring."""
    grey = to_grey(frame)
    _, mask = cv2.threshold(grey, cfg.threshold, 255, cv2.THRESH_BINARY)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    if cfg.erode:
        mask = cv2.erode(mask, kernel, iterations=cfg.erode)
    if cfg.dilate:
        mask = cv2.dilate(mask, kernel, iterations=cfg.dilate)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)

    found: list[tuple[float, tuple[float, float], float]] = []  # (area, centre, brightness)
    for contour in contours:
        area = float(cv2.contourArea(contour))
        if not cfg.min_area <= area <= (2 * cfg.max_area if cfg.split else cfg.max_area):
            continue
        parts = _split(grey, contour, cfg) if cfg.split else []
        if parts:
            found.extend(parts)
            continue
        perimeter = float(cv2.arcLength(contour, True))
        round_enough = perimeter > 0 and 4 * math.pi * area / perimeter**2 >= cfg.min_circularity
        if round_enough and area <= cfg.max_area:
            found.append(_blob(grey, contour, area))
    found.sort(key=lambda item: -item[0])
    if cfg.max_detections is not None:
        found = found[: cfg.max_detections]
    n = len(found)
    return Detections(
        centers=np.array([c for _, c, _ in found], dtype=np.float64).reshape(n, 2),
        areas=np.array([a for a, _, _ in found], dtype=np.float64),
        brightness=np.array([b for _, _, b in found], dtype=np.float64),
        mask=mask,
    )


def _roi(contour: np.ndarray) -> tuple[int, int, np.ndarray]:
    """The contour's bounding box origin and its filled mask inside the box."""
    x, y, w, h = cv2.boundingRect(contour)
    roi_mask = np.zeros((h, w), dtype=np.uint8)
    cv2.drawContours(roi_mask, [contour], 0, 255, thickness=cv2.FILLED, offset=(-x, -y))
    return x, y, roi_mask


def _centroid(grey_roi: np.ndarray, roi_mask: np.ndarray, x: int, y: int) -> tuple[float, float]:
    """Intensity-weighted centroid [px, frame coordinates] of the masked ROI."""
    m = cv2.moments(cv2.bitwise_and(grey_roi, roi_mask))
    if m["m00"] > 0:
        return (x + m["m10"] / m["m00"], y + m["m01"] / m["m00"])
    h, w = roi_mask.shape  # unreachable for thresholded pixels; keep the geometric centre
    return (x + (w - 1) / 2, y + (h - 1) / 2)


def _blob(
    grey: np.ndarray, contour: np.ndarray, area: float
) -> tuple[float, tuple[float, float], float]:
    x, y, roi_mask = _roi(contour)
    h, w = roi_mask.shape
    grey_roi = grey[y : y + h, x : x + w]
    return area, _centroid(grey_roi, roi_mask, x, y), cv2.mean(grey_roi, mask=roi_mask)[0]


def _split(
    grey: np.ndarray, contour: np.ndarray, cfg: DetectorConfig
) -> list[tuple[float, tuple[float, float], float]]:
    """Two or more touching LEDs: split the blob at the cores of its distance transform.

    The cores are the connected parts of the blob farther than ``split_core`` times the
    largest distance from its edge (one per disc of a figure 8); each pixel goes to the
    nearest core's centre and each part gives one detection. A blob with a single core (one
    LED, an elongated reflection, a smear) gives nothing: it is judged whole.
    """
    x, y, roi_mask = _roi(contour)
    h, w = roi_mask.shape
    dist = cv2.distanceTransform(roi_mask, cv2.DIST_L2, 3)
    cores = (dist >= cfg.split_core * float(dist.max())).astype(np.uint8)
    count, _, stats, core_centres = cv2.connectedComponentsWithStats(cores, connectivity=8)
    keep = [k for k in range(1, count) if stats[k, cv2.CC_STAT_AREA] >= 2]
    if len(keep) < 2:
        return []
    vv, uu = np.mgrid[0:h, 0:w]
    centres = core_centres[keep]  # (k, 2) as (u, v) inside the ROI
    d2 = (uu[None] - centres[:, 0, None, None]) ** 2 + (vv[None] - centres[:, 1, None, None]) ** 2
    owner = np.argmin(d2, axis=0)
    grey_roi = grey[y : y + h, x : x + w]
    out = []
    for k in range(len(keep)):
        part = np.where((owner == k) & (roi_mask > 0), 255, 0).astype(np.uint8)
        area = float(cv2.countNonZero(part))
        if not cfg.min_area <= area <= cfg.max_area:
            continue
        out.append((area, _centroid(grey_roi, part, x, y), cv2.mean(grey_roi, mask=part)[0]))
    return out if len(out) >= 2 else []
