"""The stop flag: SIGINT and SIGTERM set it, also in a process whose parent blocked them."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

# Waits for the flag, then exits 0; its parent blocked SIGINT and SIGTERM before exec (as a Ray
# worker blocks SIGINT), so without the unblock the signal stays pending and it never leaves.
CHILD = (
    "from swarm.runtime.shutdown import install_stop_flag; flag = install_stop_flag(); "
    "print('READY', flush=True); raise SystemExit(0 if flag.wait(20) else 3)"
)
BLOCKED_PARENT = (
    "import os, signal, sys; "
    "signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM}); "
    f"os.execv(sys.executable, [sys.executable, '-c', {CHILD!r}])"
)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_sets_the_flag_even_when_the_parent_blocked_it(sig: signal.Signals) -> None:
    proc = subprocess.Popen([sys.executable, "-c", BLOCKED_PARENT], stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"READY"
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0
    finally:
        proc.kill()
        proc.wait()


# The main thread mostly holds the lock of the loop's wake event (as it does for a moment in
# every ``Event.wait``; here for long, so that the signal lands there): a handler that set that
# event itself deadlocked (seen in a follower on a 30 Hz input).
WAITER = (
    "import threading; from swarm.runtime.shutdown import install_stop_flag; "
    "wake = threading.Event(); flag = install_stop_flag(wake=wake); "
    "print('READY', flush=True)\n"
    "while not flag.is_set():\n"
    "    with wake._cond:\n"
    "        sum(range(20000))\n"
    "raise SystemExit(0)"
)


def test_a_signal_while_the_main_thread_holds_the_wake_lock_stops_the_loop() -> None:
    for _ in range(3):
        proc = subprocess.Popen([sys.executable, "-c", WAITER], stdout=subprocess.PIPE)
        try:
            assert proc.stdout is not None and proc.stdout.readline().strip() == b"READY"
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=10) == 0
        finally:
            proc.kill()
            proc.wait()
