"""One robot's worker in the bridge: connect, drive, watch, reconnect; never give up silently.

A :class:`RobotWorker` is a thread that owns one robot's link. It connects (after a staggered
start, with retries and exponential backoff), then drives: the newest velocity command becomes a
roll (through the robot's calibration), LED changes become LED writes, the battery is read now
and then, and a watchdog stops the robot when commands stop for ``cmd_timeout``. A command
faster than ``max_speed`` is driven at that speed (counted: ``cmd_clamped``); one with a
non-finite velocity is refused (``cmd_refused``) and changes nothing, so the watchdog stops the
robot as if it had never come. A link that fails is closed and connected again, in the same
process. What the worker is doing is in :meth:`RobotWorker.snapshot`, which the bridge
publishes on ``status/bridge/<robot>``.

The link itself is a :class:`Robot` made by a ``connect`` callable, so the worker runs the
same against a real Sphero (spherov2 over Bluetooth LE), an emulated one (spherov2's TCP
adapter protocol) or a fake in a unit test.
"""

from __future__ import annotations

import logging
import math
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from swarm.bridge.inventory import Calibration, dither, exact_roll
from swarm.config import MAX_COMMAND_SPEED_M_S

log = logging.getLogger(__name__)

LINK_STATES = ("waiting", "connecting", "connected", "retrying", "failed", "closed")
"""A robot's link state; ``status/bridge/<robot>`` carries its index as counter ``link``."""


class Robot(Protocol):
    """One connected robot (what the worker needs of a link)."""

    def roll(self, speed: int, heading: int) -> None:
        """Drive at ``speed`` units (0: stop) towards the robot's ``heading`` [deg]."""

    def led(self, r: int, g: int, b: int) -> None:
        """Set the main LED colour (0..255 each)."""

    def battery(self) -> tuple[float, str]:
        """Battery voltage [V] and state (``ok``, ``low``, ``critical``, ``charging``...)."""

    def healthy(self) -> str:
        """'' while the link is up, else why it failed (a link may fail between calls)."""

    def last_ack(self) -> float:
        """When the link last acknowledged a roll [s, Unix epoch] (command latency's end)."""

    def close(self) -> None:
        """Stop the robot if the link still works, and close the link (never raises)."""


@dataclass(frozen=True)
class WorkerSettings:
    """How a worker drives its robot (from the bridge's config)."""

    cmd_timeout: float = 0.5
    """Stop a robot whose newest command arrived this long ago [s]."""
    max_speed: float = MAX_COMMAND_SPEED_M_S
    """The robot's maximum commanded speed: faster commands are clamped to it [m/s]."""
    start_delay: float = 0.0
    """Wait this long before the first connection attempt (staggered starts) [s]."""
    retry_initial: float = 0.5
    """First backoff after a failed attempt [s]; it doubles up to ``retry_max``."""
    retry_max: float = 8.0
    """Longest backoff between attempts [s]."""
    max_attempts: int = 0
    """Give up (state ``failed``) after this many failed attempts in a row; 0: never."""
    battery_every: float = 10.0
    """Read the battery this often [s]."""
    keepalive: float = 1.0
    """A stopped robot is sent its stop again this often, so a dead link is found [s]."""
    max_timeouts: int = 10
    """Reconnect after this many consecutive unanswered commands (a lost answer, e.g. a
    corrupt one, is not a lost link: the robot still got the command)."""


JITTER = 0.25
"""Each backoff is lengthened by up to this fraction, drawn per robot."""


def backoff(attempt: int, initial: float, most: float) -> float:
    """Wait before attempt ``attempt + 1`` after ``attempt`` failures in a row [s]."""
    return min(most, initial * 2.0 ** max(0, attempt - 1))


@dataclass
class _Command:
    vx: float
    vy: float
    sent: float
    """The command's send stamp [s, Unix epoch]."""
    arrived: float
    """When it arrived [s, monotonic]."""


class RobotWorker(threading.Thread):
    """Drives one robot; see the module's doc. ``clock`` is monotonic [s]."""

    def __init__(
        self,
        robot: str,
        calibration: Calibration,
        connect: Callable[[], Robot],
        settings: WorkerSettings,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(name=f"bridge-{robot}", daemon=True)
        self.robot = robot
        self.calibration = calibration
        self._connect = connect
        self._cfg = settings
        self._clock = clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._quit = threading.Event()
        self._cmd: _Command | None = None
        self._cmd_new = False
        self._led: tuple[int, int, int] | None = None
        self._led_new = False
        self._estop = False
        self.state = "waiting"
        self.detail = ""
        """Why the last attempt or link failed ('' while all is well)."""
        self.ever_connected = False
        self.attempts = 0
        self.connects = 0
        self.drops = 0
        self.rolls = 0
        self.stops = 0
        self.watchdog_stops = 0
        self.timeouts = 0
        self.led_writes = 0
        self.cmd_clamped = 0
        """Commands faster than ``max_speed`` (driven at ``max_speed``)."""
        self.cmd_refused = 0
        """Commands with a non-finite velocity (refused: nothing is sent for them)."""
        self.battery_v = math.nan
        self.battery_state = ""
        self._latency: list[float] = []
        self._heading = 0
        self._moving = False
        self._timeouts_in_row = 0
        self._residual = 0.0
        self._rng = random.Random(robot)

    # ---- called from the bridge's main thread (or Zenoh's callback thread): never block ----

    def command(self, vx: float, vy: float, sent: float) -> None:
        """A new velocity command [m/s, world frame] sent at ``sent`` [s, Unix epoch].

        A non-finite velocity is refused (counted; the previous command and its age stand).
        """
        if not (math.isfinite(vx) and math.isfinite(vy)):
            with self._lock:
                self.cmd_refused += 1
            return
        with self._lock:
            if math.hypot(vx, vy) > self._cfg.max_speed:
                self.cmd_clamped += 1
            self._cmd = _Command(vx, vy, sent, self._clock())
            self._cmd_new = True
        self._wake.set()

    def set_led(self, r: int, g: int, b: int) -> None:
        """A new main LED colour (0..255 each)."""
        with self._lock:
            self._led = (r, g, b)
            self._led_new = True
        self._wake.set()

    def emergency_stop(self, engaged: bool) -> None:
        """Latch (or release) a stop: while engaged, commands are ignored and the robot stops."""
        with self._lock:
            self._estop = engaged
            self._cmd_new = True
        self._wake.set()

    def stop(self) -> None:
        """Ask the worker to stop its robot, close the link and end."""
        self._quit.set()
        self._wake.set()

    def take_latencies(self) -> list[float]:
        """Command-to-link latencies [ms] since the last call (command stamp to the link's ack)."""
        with self._lock:
            out, self._latency = self._latency, []
        return out

    def command_age(self) -> float:
        """Seconds since the newest command arrived (inf: none yet)."""
        with self._lock:
            cmd = self._cmd
        return math.inf if cmd is None else self._clock() - cmd.arrived

    def snapshot(self) -> dict[str, float]:
        """Counters for ``status/bridge/<robot>`` (``link``: index in :data:`LINK_STATES`)."""
        age = self.command_age()
        out = {
            "link": float(LINK_STATES.index(self.state)),
            "connected": float(self.state == "connected"),
            "attempts": float(self.attempts),
            "connects": float(self.connects),
            "drops": float(self.drops),
            "rolls": float(self.rolls),
            "stops": float(self.stops),
            "watchdog_stops": float(self.watchdog_stops),
            "timeouts": float(self.timeouts),
            "led_writes": float(self.led_writes),
            "cmd_clamped": float(self.cmd_clamped),
            "cmd_refused": float(self.cmd_refused),
        }
        if math.isfinite(self.battery_v):
            out["battery_v"] = self.battery_v
        if math.isfinite(age):
            out["cmd_age_s"] = age
        return out

    # ---- the worker thread ----

    def run(self) -> None:
        if self._quit.wait(self._cfg.start_delay):
            self.state = "closed"
            return
        failures = 0
        while not self._quit.is_set():
            self.state = "connecting"
            self.attempts += 1
            try:
                robot = self._connect()
            except Exception as exc:
                failures += 1
                self.detail = _describe(exc)
                if self._cfg.max_attempts and failures >= self._cfg.max_attempts:
                    self.state = "failed"
                    log.error("%s: giving up after %d attempts: %s", self.robot, failures, exc)
                    return
                # Jitter spreads robots that lost one adapter together over the backoff window,
                # so they do not all reconnect at once (as the staggered start does at first).
                wait = backoff(failures, self._cfg.retry_initial, self._cfg.retry_max)
                wait *= 1.0 + JITTER * self._rng.random()
                self.state = "retrying"
                log.warning("%s: connect failed (%s); retrying in %.1f s", self.robot, exc, wait)
                self._quit.wait(wait)
                continue
            failures = 0
            self.connects += 1
            self.ever_connected = True
            self.state, self.detail = "connected", ""
            log.info("%s: connected", self.robot)
            try:
                self._drive(robot)
            except Exception as exc:
                self.drops += 1
                self.detail = _describe(exc)
                log.warning("%s: link lost (%s); reconnecting", self.robot, exc)
            finally:
                robot.close()
                self._moving = False
        self.state = "closed"

    def _drive(self, robot: Robot) -> None:
        cfg = self._cfg
        next_battery = self._clock()
        last_write = -math.inf
        stopped_sent = False
        with self._lock:  # the new link must get the current LED and command
            self._led_new = self._led is not None
            self._cmd_new = True
        while not self._quit.is_set():
            self._wake.wait(0.01)
            self._wake.clear()
            why = robot.healthy()
            if why:
                raise ConnectionError(why)
            now = self._clock()
            with self._lock:
                cmd, new, estop = self._cmd, self._cmd_new, self._estop
                led, led_new = self._led, self._led_new
                self._cmd_new = self._led_new = False
            fresh = cmd is not None and not estop and now - cmd.arrived <= cfg.cmd_timeout
            if fresh and new and cmd is not None:
                exact, heading = exact_roll(cmd.vx, cmd.vy, self.calibration, cfg.max_speed)
                speed, self._residual = dither(exact, self._residual)
                heading = heading if speed else self._heading
                self._send(robot, speed, heading)
                self._note_latency(robot, cmd.sent)
                last_write, stopped_sent = now, speed == 0
            elif not fresh and (not stopped_sent or now - last_write >= cfg.keepalive):
                if self._moving and cmd is not None and not estop:
                    self.watchdog_stops += 1
                    log.warning(
                        "%s: no command for %.2f s: stopping", self.robot, now - cmd.arrived
                    )
                self._send(robot, 0, self._heading)
                last_write, stopped_sent = now, True
            if led_new and led is not None:
                self._call(robot.led, *led)
                self.led_writes += 1
            if now >= next_battery:
                next_battery = now + cfg.battery_every
                level = self._call(robot.battery)
                if isinstance(level, tuple):
                    self.battery_v, self.battery_state = level
        self._send(robot, 0, self._heading)

    def _send(self, robot: Robot, speed: int, heading: int) -> None:
        self._call(robot.roll, speed, heading)
        self._heading = heading
        self._moving = speed > 0
        if speed:
            self.rolls += 1
        else:
            self.stops += 1

    def _call(self, fn: Callable[..., object], *args: int) -> object:
        """One robot call; an unanswered one is counted, several in a row fail the link."""
        try:
            out = fn(*args)
        except TimeoutError:
            self.timeouts += 1
            self._timeouts_in_row += 1
            if self._timeouts_in_row >= self._cfg.max_timeouts:
                self._timeouts_in_row = 0
                raise ConnectionError(f"{self._cfg.max_timeouts} commands unanswered") from None
            return None
        self._timeouts_in_row = 0
        return out

    def _note_latency(self, robot: Robot, sent: float) -> None:
        at = robot.last_ack()
        with self._lock:
            if len(self._latency) < 4096:
                self._latency.append(max(0.0, (at - sent) * 1000.0))


def _describe(exc: BaseException) -> str:
    text = str(exc) or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if type(exc).__name__ not in text else text
