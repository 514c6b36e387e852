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
