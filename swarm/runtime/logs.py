"""A process's log lines on the bus (``log/<role>/<id>``), for the recorder and the live view.

:class:`LogForwarder` puts a :class:`logging.Handler` on the root logger that only appends each
record to a bounded queue: a record may be logged on any thread, Zenoh's callback threads
included, where nothing may block or call Zenoh. The process's own loop sends what waits with
:meth:`LogForwarder.flush` (the status reporter does, at each status), at most ``per_flush``
lines at a time; lines beyond the queue's ``capacity`` are counted (``log_dropped``) and lost.
What is forwarded is what the process logs at its ``--log-level`` (WARNING unless set).
"""

from __future__ import annotations

import collections
import logging
import threading

from swarm.bus import Bus
from swarm.messages import LOG_LEVELS, MAX_LOG_CHARS, Log

CAPACITY = 200
"""Log lines waiting to be sent; a line beyond is counted and lost."""

PER_FLUSH = 50
"""Most lines sent by one :meth:`LogForwarder.flush`."""


def _clean(text: str) -> str:
    """``text`` as a log message may carry it: printable characters, newlines and tabs, at most
    :data:`~swarm.messages.MAX_LOG_CHARS` characters."""
    if not text.replace("\n", "").replace("\t", "").isprintable():
        text = "".join(c if c.isprintable() or c in "\n\t" else "?" for c in text)
    if len(text) > MAX_LOG_CHARS:
        text = text[: MAX_LOG_CHARS - 3] + "..."
    return text


def _level(record: logging.LogRecord) -> str:
    name = logging.getLevelName(record.levelno)
    if name in LOG_LEVELS:
        return str(name)
    return "DEBUG" if record.levelno < logging.INFO else "CRITICAL"


class _QueueHandler(logging.Handler):
    """Appends (level, logger, text, created) to a bounded deque; never blocks, never raises."""

    def __init__(self, capacity: int) -> None:
        super().__init__()
        self.setFormatter(logging.Formatter("%(message)s"))
        self.lines: collections.deque[tuple[str, str, str, float]] = collections.deque()
        self.capacity = capacity
        self.dropped = 0
        self.sending = threading.local()

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(self.sending, "active", False):
            return  # a line logged while lines are being sent: never forwarded (no loop)
        if len(self.lines) >= self.capacity:
            self.dropped += 1
            return
        try:
            text = self.format(record)
        except Exception:  # a bad format string in the caller's log call
            text = str(record.msg)
        self.lines.append((_level(record), record.name[:256], _clean(text), record.created))


class LogForwarder:
    """Forwards the process's log lines on ``log/<role>/<id>`` of ``bus`` (see module doc)."""

    def __init__(self, bus: Bus, capacity: int = CAPACITY, per_flush: int = PER_FLUSH) -> None:
        self._bus = bus
        self._pub = bus.publisher(bus.keys.log(bus.role, bus.ident), Log, express=False)
        self._handler = _QueueHandler(capacity)
        self._per_flush = per_flush
        self.sent = 0
        """Lines sent."""
        logging.getLogger().addHandler(self._handler)

    @property
    def dropped(self) -> int:
        """Lines lost because the queue was full."""
        return self._handler.dropped

    def flush(self) -> int:
        """Send up to ``per_flush`` waiting lines; the number sent."""
        lines = self._handler.lines
        n = 0
        self._handler.sending.active = True
        try:
            while lines and n < self._per_flush:
                level, logger, text, created = lines.popleft()
                self._pub.send(
                    role=self._bus.role,
                    id=self._bus.ident,
                    level=level,
                    logger=logger,
                    text=text,
                    stamp=created,
                )
                n += 1
        finally:
            self._handler.sending.active = False
        self.sent += n
        return n

    def close(self) -> None:
        """Take the handler off the root logger (lines still waiting are not sent)."""
        logging.getLogger().removeHandler(self._handler)
