"""The supervisor's escalation SIGINT -> SIGTERM -> SIGKILL, each step proven on a real child."""

from __future__ import annotations

import os
import signal
import sys
import time

from swarm.launch.supervisor import Supervisor

# Each child prints READY once its handlers are installed, then idles. The polite one installs
# Python's SIGINT handler itself: a child started from a shell's background job inherits SIGINT
# ignored, and Python then leaves it ignored.
POLITE = (
    "import signal, time; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "print('READY', flush=True); time.sleep(60)"
)
DEAF_TO_SIGINT = (
    "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "print('READY', flush=True); time.sleep(60)"
)
DEAF_TO_BOTH = (
    "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
    "signal.signal(signal.SIGTERM, signal.SIG_IGN); print('READY', flush=True); time.sleep(60)"
)


def _start_ready(sup: Supervisor, name: str, code: str, log_dir) -> int:
    pid = sup.start(name, [sys.executable, "-c", code])
    log = log_dir / f"{name.replace('/', '_')}.log"
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if log.exists() and b"READY" in log.read_bytes():
            return pid
        time.sleep(0.02)
    raise AssertionError(f"{name} never became ready")


def test_each_escalation_step_fires(tmp_path) -> None:
    sup = Supervisor(tmp_path)
    for name, code in (
        ("t/polite", POLITE),
        ("t/deaf1", DEAF_TO_SIGINT),
        ("t/deaf2", DEAF_TO_BOTH),
    ):
        _start_ready(sup, name, code, tmp_path)
    exits = {e.name: e for e in sup.stop(sigint_timeout=1.0, sigterm_timeout=1.0)}
    assert exits["t/polite"].signal_sent == "SIGINT"
    assert exits["t/polite"].returncode != 0  # KeyboardInterrupt: Python's default handler
    assert exits["t/deaf1"].signal_sent == "SIGTERM"
    assert exits["t/deaf1"].returncode == -15
    assert exits["t/deaf2"].signal_sent == "SIGKILL"
    assert exits["t/deaf2"].returncode == -9
    assert not any(e.unexpected for e in exits.values())


def test_children_run_in_their_own_process_group(tmp_path) -> None:
    sup = Supervisor(tmp_path)
    pid = _start_ready(sup, "t/one", POLITE, tmp_path)
    try:
        assert os.getpgid(pid) == pid != os.getpgid(0)
        assert sup.pids == {"t/one": pid}
    finally:
        sup.stop(sigint_timeout=2.0)


def test_a_child_without_its_own_group_is_signalled_alone_and_appends_its_log(tmp_path) -> None:
    log = tmp_path / "t_one.log"
    log.write_bytes(b"EARLIER\n")
    sup = Supervisor(tmp_path)
    pid = sup.start("t/one", [sys.executable, "-c", POLITE], append=True, own_group=False)
    deadline = time.monotonic() + 10
    while b"READY" not in log.read_bytes() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert os.getpgid(pid) == os.getpgid(0)  # this process's group: it is not signalled
    (exit_,) = sup.stop(sigint_timeout=2.0)
    assert exit_.signal_sent == "SIGINT" and not exit_.unexpected
    assert log.read_bytes().startswith(b"EARLIER\nREADY")


def test_a_child_that_dies_is_reported_as_unexpected(tmp_path) -> None:
    sup = Supervisor(tmp_path)
    sup.start("t/crash", [sys.executable, "-c", "raise SystemExit(3)"])
    deadline = time.monotonic() + 10
    dead: list[tuple[str, int]] = []
    while not dead and time.monotonic() < deadline:
        dead = sup.dead()
        time.sleep(0.02)
    assert dead == [("t/crash", 3)]
    (exit_,) = sup.stop()
    assert exit_.unexpected and exit_.returncode == 3 and exit_.signal_sent == "none"


def test_cpu_seconds_of_a_busy_and_an_idle_child(tmp_path) -> None:
    sup = Supervisor(tmp_path)
    busy = "print('READY', flush=True)\nwhile True: pass"
    _start_ready(sup, "t/busy", busy, tmp_path)
    _start_ready(sup, "t/idle", POLITE, tmp_path)
    try:
        before = sup.cpu_seconds()
        time.sleep(1.0)
        after = sup.cpu_seconds()
        assert after["t/busy"] - before["t/busy"] > 0.3  # most of a core, on a loaded machine
        assert after["t/idle"] - before["t/idle"] < 0.1
    finally:
        sup.stop(sigint_timeout=1.0)


def test_a_killed_child_is_restarted_with_its_command_and_counted(tmp_path) -> None:
    sup = Supervisor(tmp_path)
    pid = _start_ready(sup, "t/one", POLITE, tmp_path)
    sup.signal("t/one", signal.SIGKILL)
    deadline = time.monotonic() + 10
    dead: list[tuple[str, int]] = []
    while not dead and time.monotonic() < deadline:
        dead = sup.dead()
        time.sleep(0.02)
    assert dead == [("t/one", -9)] and sup.running() == set()
    new = sup.restart("t/one")
    assert new != pid and sup.pids == {"t/one": new} and sup.running() == {"t/one"}
    log = tmp_path / "t_one.log"
    deadline = time.monotonic() + 10
    while log.read_bytes().count(b"READY") < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert log.read_bytes().count(b"READY") == 2  # both runs' output, one log
    assert b"restarted by the supervisor (1)" in log.read_bytes()
    try:
        sup.restart("t/one")
        raise AssertionError("restarted a running child")
    except ValueError as exc:
        assert "still running" in str(exc)
    (exit_,) = sup.stop(sigint_timeout=2.0)
    assert exit_.restarts == 1 and not exit_.unexpected and exit_.signal_sent == "SIGINT"
