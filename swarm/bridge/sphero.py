"""A Sphero SPRK+ through spherov2: find it, connect, set it up, and drive it (a worker's Robot).

spherov2 builds every packet (its ``Sprk2`` toy, Sphero API v1); the adapter class decides
whether the bytes go over Bluetooth LE or over spherov2's TCP adapter protocol to an emulated
Sphero. Two of spherov2's defaults are changed, in a subclass: the pause after each packet
(``cmd_safe_interval``, 60 ms in spherov2) is the bridge's ``write_interval``, and a response is
awaited ``response_timeout`` rather than 10 s. Needs the ``robot`` extra (spherov2).
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

from swarm.bridge.inventory import RobotEntry
from swarm.bridge.link import Device, LinkError, LinkStats

SETUP_TRIES = 3
"""Each set-up command is sent up to this many times while its answer is lost."""


class RobotNotFound(LinkError):
    """No Sphero of that name answered a scan (spherov2's ``ToyNotFoundError``)."""


_CLASSES: dict[tuple[float, float], type] = {}
_CLASSES_LOCK = threading.Lock()


def toy_class(write_interval: float, response_timeout: float) -> type:
    """spherov2's SPRK+ toy with the bridge's write pacing [s] and response deadline [s]."""
    key = (write_interval, response_timeout)
    with _CLASSES_LOCK:
        if key in _CLASSES:
            return _CLASSES[key]
        try:
            from spherov2.toy.sprk2 import Sprk2
            from spherov2.types import ToyType
        except ImportError:
            raise LinkError(
                "the bridge needs spherov2: pip install -c constraints.txt -e '.[robot]'"
            ) from None

        class BridgeSprk2(Sprk2):
            toy_type = ToyType("Sphero SPRK+", "SK-", "SK", write_interval)

            def _wait_packet(
                self, key: Any, timeout: float = 10.0, check_error: bool = False
            ) -> Any:
                return super()._wait_packet(key, response_timeout, check_error)

        _CLASSES[key] = BridgeSprk2
        return BridgeSprk2


class SpheroRobot:
    """A connected SPRK+ (implements :class:`swarm.bridge.worker.Robot`).

    Connecting: find the Sphero by name (a scan of ``scan_timeout`` s) unless the inventory
    gives its address, open the link, then stabilisation on, back LED off, the firmware's motion
    timeout armed (``motion_timeout`` s; 0: left as it is) and a stop.
    """

    def __init__(
        self,
        entry: RobotEntry,
        adapter: type,
        stats: LinkStats,
        *,
        write_interval: float = 0.02,
        response_timeout: float = 0.25,
        scan_timeout: float = 5.0,
        motion_timeout: float = 0.5,
    ) -> None:
        from spherov2.commands.sphero import ReverseFlags, RollModes
        from spherov2.listeners.sphero import Options

        self._modes = RollModes
        self._reverse = ReverseFlags.OFF
        self.stats = stats
        finder: Any = adapter
        if entry.address:
            device: Any = Device(entry.name or entry.address, entry.address)
        else:
            device = finder.scan_toy(entry.name, scan_timeout)
            if device is None:
                raise RobotNotFound(f"{entry.name} not found by a {scan_timeout:g} s scan")
        with stats.lock:
            stats.error = ""
        toy = toy_class(write_interval, response_timeout)(device, adapter)
        toy.__enter__()
        self._toy = toy
        self._open = True
        try:
            self._check()
            setup: list[tuple[Any, tuple[Any, ...]]] = [
                (toy.set_stabilization, (True,)),
                (toy.set_back_led_brightness, (0,)),
            ]
            if motion_timeout > 0:
                options = Options(False, False, False, False, True, False, False)
                setup += [
                    (toy.set_motion_timeout, (round(motion_timeout * 1000),)),
                    (toy.set_temporary_options, (options,)),
                ]
            setup.append((toy.roll, (0, 0, RollModes.STOP, self._reverse)))
            for call, args in setup:
                self._retry(call, args)
        except BaseException:
            self.close()
            raise

    def _retry(self, call: Any, args: tuple[Any, ...], tries: int = SETUP_TRIES) -> None:
        """A set-up command, sent again if its answer is lost (a noisy link still works)."""
        for i in range(tries):
            self._check()
            try:
                call(*args)
                return
            except TimeoutError:
                if i == tries - 1:
                    raise

    def _check(self) -> None:
        why = self.healthy()
        if why:
            raise LinkError(why)

    def healthy(self) -> str:
        with self.stats.lock:
            return self.stats.error

    def last_ack(self) -> float:
        """When the link last acknowledged a command write [s, Unix epoch]."""
        with self.stats.lock:
            return self.stats.last_ack or time.time()

    def roll(self, speed: int, heading: int) -> None:
        mode = self._modes.GO if speed > 0 else self._modes.STOP
        self._toy.roll(speed, heading % 360, mode, self._reverse)

    def led(self, r: int, g: int, b: int) -> None:
        self._toy.set_main_led(r, g, b)

    def battery(self) -> tuple[float, str]:
        state = self._toy.get_power_state()
        return float(state.voltage), state.state.name.lower()

    def aim(self, heading: int, back_led: int = 255) -> None:
        """Turn in place to ``heading`` [deg] with the back LED lit (how apps aim a robot)."""
        self._toy.set_back_led_brightness(back_led)
        self._toy.roll(0, heading % 360, self._modes.CALIBRATE, self._reverse)

    def set_heading_zero(self) -> None:
        """Make the direction the robot faces now its heading 0 (after :meth:`aim`)."""
        self._toy.set_heading(0)
        self._toy.set_back_led_brightness(0)

    def close(self) -> None:
        if not self._open:
            return
        self._open = False
        if not self.healthy():
            # A link that goes while stopping leaves nothing more to do here.
            with contextlib.suppress(Exception):
                self._toy.roll(0, 0, self._modes.STOP, self._reverse)
        with contextlib.suppress(Exception):
            self._toy.__exit__(None, None, None)
