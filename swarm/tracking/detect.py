"""LED blob detection in an overhead camera frame (pixel frame: u right, v down [px]).

The pipeline of the source paper: a brightness threshold, erosion then dilation (an opening that
removes specks smaller than the kernel), the external contours of what is left, filtered by area
and circularity, the largest ``max_detections`` kept. The morphology runs on the full frame (cheap
in OpenCV); each kept contour's centroid is computed on its own small region of interest: the
grey-level moments of the ROI masked by the filled contour, which gives a sub-pixel,
intensity-weighted centre.

A colour frame is reduced to grey by the maximum over its channels, not by a luminance
conversion: a white LED saturates every channel, and the maximum keeps a slightly tinted LED
(or one whose blue channel dominates on a cheap sensor) as bright as a white one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from swarm.config import DetectorConfig
from swarm.tracking.frames import FrameError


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
    the channels. Raises :class:`FrameError` otherwise.
    """
    if not isinstance(frame, np.ndarray):
        raise FrameError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.ndim not in (2, 3):
        raise FrameError(
            f"frame must be mono (H, W) or BGR (H, W, 3), got {frame.ndim} dimensions {frame.shape}"
        )
    if frame.ndim == 3 and frame.shape[2] != 3:
        raise FrameError(
            f"a colour frame must have 3 channels (BGR), got {frame.shape[2]} {frame.shape}"
        )
    if frame.size == 0:
        raise FrameError(f"frame is empty: shape {frame.shape}")
    if frame.dtype != np.uint8:
        raise FrameError(f"frame must be uint8, got {frame.dtype}")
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

    kept: list[tuple[float, np.ndarray]] = []
    for contour in contours:
        area = float(cv2.contourArea(contour))
        if not cfg.min_area <= area <= cfg.max_area:
            continue
        perimeter = float(cv2.arcLength(contour, True))
        if perimeter <= 0 or 4 * math.pi * area / perimeter**2 < cfg.min_circularity:
            continue
        kept.append((area, contour))
    kept.sort(key=lambda item: -item[0])
    kept = kept[: cfg.max_detections]

    n = len(kept)
    centers = np.empty((n, 2), dtype=np.float64)
    areas = np.empty(n, dtype=np.float64)
    brightness = np.empty(n, dtype=np.float64)
    for i, (area, contour) in enumerate(kept):
        x, y, w, h = cv2.boundingRect(contour)
        roi_mask = np.zeros((h, w), dtype=np.uint8)
        cv2.drawContours(roi_mask, [contour], 0, 255, thickness=cv2.FILLED, offset=(-x, -y))
        roi = cv2.bitwise_and(grey[y : y + h, x : x + w], roi_mask)
        m = cv2.moments(roi)
        if m["m00"] > 0:
            centers[i] = (x + m["m10"] / m["m00"], y + m["m01"] / m["m00"])
        else:  # unreachable for a contour of thresholded pixels; keep the geometric centre
            centers[i] = (x + (w - 1) / 2, y + (h - 1) / 2)
        areas[i] = area
        brightness[i] = cv2.mean(grey[y : y + h, x : x + w], mask=roi_mask)[0]
    return Detections(centers=centers, areas=areas, brightness=brightness, mask=mask)
