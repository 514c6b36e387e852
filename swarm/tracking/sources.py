"""Where the tracker's frames come from: the bus (the simulator's camera), a video file, a device.

Every source has the same small interface (:class:`FrameSource`): :meth:`read` returns the
newest frame not yet returned, with its capture time, or None when none is ready within the
timeout. A frame that cannot be used (undecodable, empty, wrong size) is dropped and counted in
``bad_frames``, never returned.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from swarm.bus import Bus
from swarm.camera.frames import FrameError, check_image, frame_image
from swarm.messages import Frame

log = logging.getLogger(__name__)

POLL_S = 0.002
"""Sleep between polls of a bus subscription while waiting for a frame [s]."""


@dataclass(frozen=True)
class Captured:
    """One frame from a source."""

    image: NDArray[np.uint8]
    stamp: float
    """Capture time [s, Unix epoch]."""
    index: int
    """Frame number at the source."""


class FrameSource(Protocol):
    """A camera, as the tracker sees it."""

    bad_frames: int
    finished: bool
    """True once the source can give no more frames (the end of a video file)."""
    live: bool
    """True for a live scene (the robots' LEDs, switched now, show in the next frames); False
    for a recording."""

    def read(self, timeout: float) -> Captured | None:
        """The newest unread frame, waiting at most ``timeout`` [s]; None if none came."""
        ...

    def close(self) -> None:
        """Release the source."""
        ...


def _count_bad(source: FrameSource, what: str, exc: Exception) -> None:
    source.bad_frames += 1
    if source.bad_frames <= 3 or source.bad_frames % 100 == 0:
        log.warning("dropped a bad frame from %s (%d so far): %s", what, source.bad_frames, exc)


class BusSource:
    """Frames published on ``camera/<cam>`` (latest value: a slow tracker skips old frames)."""

    def __init__(self, bus: Bus, cam: str, size: tuple[int, int] | None = None) -> None:
        """``size``: the expected ``(width, height)`` [px]; other sizes are bad frames."""
        self.bad_frames = 0
        self.finished = False
        self.live = True
        self._size = size
        self._cam = cam
        self._sub = bus.latest(bus.keys.camera(cam), Frame)

    def read(self, timeout: float) -> Captured | None:
        deadline = time.monotonic() + timeout
        while True:
            msg = self._sub.poll()
            if msg is not None:
                try:
                    image = check_image(frame_image(msg), self._size)
                except FrameError as exc:
                    _count_bad(self, f"camera/{self._cam}", exc)
                else:
                    return Captured(image, msg.stamp, msg.index)
            if time.monotonic() >= deadline:
                return None
            time.sleep(POLL_S)

    def close(self) -> None:
        self._sub.undeclare()


class CaptureSource:
    """A video file or a camera device read through OpenCV's ``VideoCapture``.

    A file is played at its own frame rate (``pace``), as a live camera would deliver it, and
    stamped with the wall-clock time at which each frame is delivered; a device's frames are
    stamped when they are grabbed.
    """

    def __init__(self, spec: str, size: tuple[int, int] | None = None, pace: bool = True) -> None:
        """``spec``: a file path, or a device index such as ``0``."""
        self.bad_frames = 0
        self.finished = False
        self._spec = spec
        self._size = size
        self.live = spec.isdigit()
        self._cap = cv2.VideoCapture(int(spec) if self.live else spec)
        if not self._cap.isOpened():
            raise FrameError(f"cannot open camera {spec!r} (no such file or device)")
        if self.live and size is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self._period = 1.0 / fps if pace and not self.live and fps and fps > 0 else 0.0
        self._next = time.monotonic()
        self._index = 0

    def read(self, timeout: float) -> Captured | None:
        if self.finished:
            return None
        wait = self._next - time.monotonic()
        if wait > timeout:
            time.sleep(timeout)
            return None
        if wait > 0:
            time.sleep(wait)
        self._next = max(self._next + self._period, time.monotonic() - self._period)
        ok, image = self._cap.read()
        if not ok:
            self.finished = not self.live
            if self.live:
                _count_bad(self, self._spec, FrameError("the device gave no frame"))
            return None
        self._index += 1
        try:
            image = check_image(image, self._size)
        except FrameError as exc:
            _count_bad(self, self._spec, exc)
            return None
        return Captured(image, time.time(), self._index - 1)

    def close(self) -> None:
        self._cap.release()
