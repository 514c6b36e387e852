"""A process's log lines on log/<role>/<id>: queued on any thread, sent with its status."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import pytest

from swarm.bus import Bus
from swarm.config import BusConfig
from swarm.messages import MAX_LOG_CHARS, Log, Status
from swarm.runtime.logs import LogForwarder, _clean
from swarm.runtime.status import StatusReporter

LOG = logging.getLogger("swarm.test.logs")


@pytest.fixture(autouse=True)
def _warnings_pass_the_root_logger() -> Iterator[None]:
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.WARNING)
    yield
    root.setLevel(level)


def test_log_lines_go_out_with_the_status(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "obs") as obs, Bus(client_cfg, "follower", "f7") as bus:
        logs = obs.subscribe(obs.keys.log(), Log)
        statuses = obs.subscribe(obs.keys.status(), Status)
        status = StatusReporter(bus)
        time.sleep(0.3)
        LOG.info("below the level: not forwarded")
        LOG.warning("sense stale for %.1f s", 0.6)
        try:
            raise RuntimeError("boom")
        except RuntimeError:
            LOG.exception("decision failed")
        # from another thread, as from a Zenoh callback: only queued there
        worker = threading.Thread(target=LOG.error, args=("from a callback",))
        worker.start()
        worker.join()
        status.final()
        got: list[Log] = []
        deadline = time.monotonic() + 5.0
        while len(got) < 3 and time.monotonic() < deadline:
            got += [m for _, m in logs.drain()]
            time.sleep(0.02)
        st = [m for _, m in statuses.drain()]
    ours = [m for m in got if m.logger == LOG.name]
    assert [m.level for m in ours] == ["WARNING", "ERROR", "ERROR"]
    assert ours[0].text == "sense stale for 0.6 s"
    assert ours[1].text.startswith("decision failed\nTraceback") and "RuntimeError: boom" in (
        ours[1].text
    )
    assert ours[2].text == "from a callback"
    assert all((m.role, m.id) == ("follower", "f7") for m in ours)
    assert all(0 < time.time() - m.stamp < 30 for m in ours)
    assert st and st[-1].counters["log_lines"] >= 3 and st[-1].counters["log_dropped"] == 0
    assert not any(isinstance(h, type(status._logs._handler)) for h in logging.getLogger().handlers)


def test_a_flood_of_lines_is_bounded_and_counted(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "follower", "f8") as bus:
        fwd = LogForwarder(bus, capacity=10, per_flush=4)
        try:
            for k in range(25):
                LOG.warning("line %d", k)
            assert fwd.dropped == 15
            assert [fwd.flush() for _ in range(4)] == [4, 4, 2, 0]
            assert fwd.sent == 10
        finally:
            fwd.close()


def test_a_line_logged_while_sending_is_not_forwarded(client_cfg: BusConfig) -> None:
    """No loop: a line the sending itself logs (a Zenoh or bus warning) stays local."""
    with Bus(client_cfg, "follower", "f9") as bus:
        fwd = LogForwarder(bus)
        try:
            LOG.warning("one")
            send = fwd._pub.send

            def send_and_log(**fields: object) -> Log:
                LOG.warning("logged while sending")
                return send(**fields)

            fwd._pub.send = send_and_log  # type: ignore[method-assign]
            assert fwd.flush() == 1 and fwd.flush() == 0
        finally:
            fwd.close()


def test_text_is_made_sendable() -> None:
    assert _clean("a\x1b[0mb\nc\td") == "a?[0mb\nc\td"
    long = _clean("x" * (MAX_LOG_CHARS + 10))
    assert len(long) == MAX_LOG_CHARS and long.endswith("...")
