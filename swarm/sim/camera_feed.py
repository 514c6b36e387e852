"""The simulator's overhead camera as a stream: render the world and publish ``camera/<cam>``.

It runs on its own thread at the camera's frame rate, reading the newest robot positions that
the physics loop hands it (:meth:`CameraFeed.update`) and the robots' LEDs from ``led/*``
(newest per robot). Every robot's LED starts lit white, as a Sphero's does when it wakes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping

from swarm.bus import Bus
from swarm.camera.frames import frame_fields
from swarm.camera.model import CameraModel
from swarm.camera.synthetic import LedBlob, RenderConfig, SyntheticCamera
from swarm.config import SimConfig
from swarm.keys import last_part
from swarm.messages import Frame, Led
from swarm.runtime.loop import RateLoop

log = logging.getLogger(__name__)


class CameraFeed:
    """Renders and publishes the overhead camera on a thread; stop it with the stop flag."""

    def __init__(
        self,
        bus: Bus,
        sim: SimConfig,
        model: CameraModel,
        render: RenderConfig,
        robot_radius: float,
        stop: threading.Event,
    ) -> None:
        self._bus = bus
        self._sim = sim
        self._camera = SyntheticCamera(model, render, robot_radius)
        self._stop = stop
        self._lock = threading.Lock()
        self._positions: dict[str, tuple[float, float]] = {}
        self._stamp = 0.0
        self._leds: dict[str, Led] = {}  # newest LED message per robot (absent: lit white)
        self._leds_sub = bus.subscribe(
            bus.keys.hw_led() if sim.hardware else bus.keys.led(),
            Led,
            capacity=16 * len(sim.robots) + 64,
        )
        self._pub = bus.publisher(bus.keys.camera(sim.camera), Frame, express=False)
        self._robots = set(sim.robots)
        self.frames = 0
        self.unknown_robot_led = 0
        self.render_ms = 0.0
        """Mean time to render and encode one frame [ms]."""
        self._thread = threading.Thread(target=self._run, name="camera-feed", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float = 5.0) -> None:
        """Wait for the thread after the stop flag is set."""
        if self._thread.is_alive():
            self._thread.join(timeout)

    def update(self, positions: Mapping[str, tuple[float, float]], stamp: float) -> None:
        """Hand over the newest robot positions [m, world frame] and their time [s, epoch]."""
        with self._lock:
            self._positions = dict(positions)
            self._stamp = stamp

    def counters(self) -> dict[str, float]:
        return {
            "camera_frames": self.frames,
            "camera_render_ms": round(self.render_ms, 3),
            "unknown_robot_led": self.unknown_robot_led,
        }

    def _run(self) -> None:
        loop = RateLoop(self._sim.camera_fps, self._stop)
        total_ms = 0.0
        while loop.wait():
            for key, msg in self._leds_sub.drain():
                robot = last_part(key)
                if robot not in self._robots:
                    self.unknown_robot_led += 1
                    self._bus.stats.count_dropped("led", f"{key}: no such robot in this world")
                    continue
                self._leds[robot] = msg
            with self._lock:
                positions, stamp = self._positions, self._stamp
            if not positions:
                continue
            started = time.perf_counter()
            blobs = []
            for robot, (x, y) in positions.items():
                led = self._leds.get(robot)
                lit = (255, 255, 255, 1.0) if led is None else (led.r, led.g, led.b, led.brightness)
                blobs.append(LedBlob(x, y, *lit))
            image = self._camera.render(blobs)
            fields = frame_fields(image, self._sim.camera_encoding, self._sim.jpeg_quality)
            self._pub.send(cam=self._sim.camera, index=self.frames, stamp=stamp, **fields)
            self.frames += 1
            total_ms += (time.perf_counter() - started) * 1e3
            self.render_ms = total_ms / self.frames
