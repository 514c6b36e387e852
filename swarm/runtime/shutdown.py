"""One shutdown path per process: SIGINT/SIGTERM set a stop flag, the loop leaves its blocks."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from types import FrameType


def install_stop_flag(
    stop: threading.Event | None = None, wake: threading.Event | None = None
) -> threading.Event:
    """Return an event set by SIGINT or SIGTERM (call from the main thread); ``wake``, the event
    that a loop blocks on (an :class:`~swarm.runtime.loop.EventLoop`'s), is set with it, so the
    loop looks at the flag at once.

    The flag is set by a watcher thread, not by the handler: a handler runs on the main thread
    between two bytecodes, and if the main thread held an event's lock there (inside
    ``Event.wait``) a ``set()`` of that event from the handler would deadlock. The handler only
    writes a byte to a pipe (async-signal-safe, no lock). The process then leaves its ``with``
    blocks (closing its Zenoh session) and exits with status 0. A second signal does the same;
    the supervisor escalates to SIGKILL if a process does not leave in time.

    Both signals are also unblocked in this thread: a process inherits its parent's blocked
    signals across exec, and a Ray worker, which starts the processes of ``swarm train
    --cluster ray``, blocks SIGINT.
    """
    flag = stop if stop is not None else threading.Event()
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)

    def watch() -> None:
        # Not this thread: the kernel should hand the signals to one that runs Python's handlers
        # (the main thread) or can pass them on to it.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        os.read(read_end, 1)  # blocks until the first signal
        flag.set()
        if wake is not None:
            wake.set()

    def handler(signum: int, frame: FrameType | None) -> None:
        with contextlib.suppress(BlockingIOError):  # the pipe is full: a byte is there already
            os.write(write_end, b"\0")

    threading.Thread(target=watch, name="stop-signal", daemon=True).start()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    return flag
