"""One shutdown path per process: SIGINT/SIGTERM set a stop flag, the loop leaves its blocks."""

from __future__ import annotations

import signal
import threading
from types import FrameType


def install_stop_flag(stop: threading.Event | None = None) -> threading.Event:
    """Return an event set by SIGINT or SIGTERM (call from the main thread).

    The handler only sets the flag: the process then leaves its ``with`` blocks (closing its
    Zenoh session) and exits with status 0. A second signal does the same; the supervisor
    escalates to SIGKILL if a process does not leave in time.
    """
    flag = stop if stop is not None else threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        flag.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return flag
