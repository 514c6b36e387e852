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

    Both signals are also unblocked in this thread: a process inherits its parent's blocked
    signals across exec, and a Ray worker, which starts the processes of ``swarm train
    --cluster ray``, blocks SIGINT.
    """
    flag = stop if stop is not None else threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        flag.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return flag
