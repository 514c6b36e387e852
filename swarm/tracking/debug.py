"""What the tracker saw: annotated frames as PNG files or a short video.

The annotation shows the cleaned threshold mask (tinted red), every detection (green circle),
every SORT track (yellow: ``t<id>``, dim while tentative or coasting) and the robot each
identified track belongs to (cyan label), with the frame's time and processing time on top.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from swarm.tracking.pipeline import TrackerStep


def annotate(image: NDArray[np.uint8], step: TrackerStep, index: int) -> NDArray[np.uint8]:
    """A BGR picture of ``image`` with the tracker's view of it drawn on top."""
    view = np.array(
        cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image, dtype=np.uint8
    )
    mask = step.detections.mask > 0
    view[mask] = (view[mask] // 2 + np.array([0, 0, 127], dtype=np.uint8)).astype(np.uint8)
    for u, v in step.detections.centers:
        cv2.circle(view, (round(u), round(v)), 14, (0, 255, 0), 1, cv2.LINE_AA)
    robot_of = {tid: robot for robot, tid in step.bindings.items()}
    for tr in step.tracks:
        bright = tr.confirmed and tr.detection is not None
        colour = (0, 255, 255) if bright else (0, 128, 128)
        at = (round(tr.u) + 16, round(tr.v) - 6)
        cv2.putText(view, f"t{tr.id}", at, cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        robot = robot_of.get(tr.id)
        if robot is not None:
            cv2.putText(
                view,
                robot,
                (at[0], at[1] + 16),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.55,
                (255, 255, 0),
                1,
                cv2.LINE_AA,
            )
    header = (
        f"frame {index}  t={step.t:.3f}s  {len(step.detections.centers)} detections  "
        f"{len(step.tracks)} tracks  {len(step.bindings)} identified  {step.process_ms:.1f} ms"
    )
    cv2.putText(
        view, header, (10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA
    )
    return view


class DebugRecorder:
    """Saves every ``every``-th annotated frame as PNG into ``directory``, and optionally every
    annotated frame into an MJPG ``.avi`` video at ``fps``."""

    def __init__(self, directory: str = "", every: int = 30, video: str = "", fps: float = 30.0):
        self.directory = Path(directory) if directory else None
        self.every = max(1, every)
        self.video_path = video
        self.fps = fps
        self._writer: cv2.VideoWriter | None = None
        self.saved = 0
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)

    @property
    def enabled(self) -> bool:
        return self.directory is not None or bool(self.video_path)

    def record(self, image: NDArray[np.uint8], step: TrackerStep, index: int) -> None:
        """Annotate and save one frame as configured."""
        want_png = self.directory is not None and index % self.every == 0
        if not (want_png or self.video_path):
            return
        view = annotate(image, step, index)
        if want_png and self.directory is not None:
            cv2.imwrite(str(self.directory / f"frame-{index:06d}.png"), view)
            self.saved += 1
        if self.video_path:
            if self._writer is None:
                Path(self.video_path).parent.mkdir(parents=True, exist_ok=True)
                fourcc = cv2.VideoWriter.fourcc(*"MJPG")
                size = (view.shape[1], view.shape[0])
                self._writer = cv2.VideoWriter(self.video_path, fourcc, self.fps, size)
            self._writer.write(view)

    def close(self) -> None:
        """Finish the video file, if any."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
