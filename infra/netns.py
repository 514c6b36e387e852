#!/usr/bin/env python3
"""Hosts on one machine: N Linux network namespaces joined by veth pairs and a bridge.

Each namespace is one "host" with its own address, ``<subnet>.<i>/24`` on its ``eth0`` (and
``lo`` up); the bridge lives in the root namespace with ``<subnet>.254``, so this machine reaches
every host and the hosts reach each other, and nothing else (no default route in a host). Every
name starts with a prefix, ``swn`` plus hex digits, so parallel runs never collide:

    namespaces   <prefix>h1 .. <prefix>hN
    bridge       <prefix>br            (root namespace)
    veth         <prefix>v<i>          (root side; the host side is eth0 in its namespace)

The subnet ``10.77.<k>`` is the first one that no address, route or other run on this machine
uses. A run records itself in ``/run/swarm-netns/<prefix>.json`` (owner pid, subnet) before it
creates anything, so ``down`` can remove what a crashed run left (its owner is gone)
without touching a live parallel run. Stdlib only; needs root and ``ip`` (iproute2).

    infra/netns.py up 4                  # swn0h1..swn0h4 at 10.77.0.1..4 (if 10.77.0 is free)
    infra/netns.py exec 2 -- ip -br addr # a command on host 2
    infra/netns.py run 4 -- CMD ...      # up, CMD, down (also on Ctrl-C or SIGTERM)
    infra/netns.py down                  # swn0 and every stale run; --all: every run

From Python (what the tests use)::

    with netns.hosts(4) as net:          # a fresh prefix per call
        subprocess.run(net.exec_argv(1, ["python", "-c", "..."]))
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import ipaddress
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

TAG = "swn"
"""Every prefix starts with this, then 1-8 hex digits."""
DEFAULT_PREFIX = "swn0"
"""Prefix of the command line's ``up``/``down`` when none is given."""
STATE_DIR = Path("/run/swarm-netns")
"""One JSON file per run (owner pid, subnet), and the lock taken while a run is set up."""
MAX_HOSTS = 250
"""Hosts per run (addresses .1 to .250; the bridge is .254)."""
BRIDGE_HOST = 254
"""Last byte of the bridge's address in the root namespace."""

_PREFIX = re.compile(rf"^{TAG}[0-9a-f]{{1,8}}$")
_NAME = re.compile(rf"^({TAG}[0-9a-f]{{1,8}})(h\d+|br|v\d+)$")


class NetnsError(RuntimeError):
    """Setting up or removing namespaces failed; the message names the command."""


@dataclass(frozen=True)
class Net:
    """One run's hosts: namespace names and addresses, 1-based."""

    prefix: str
    """Prefix of every name of this run (``swn`` + hex)."""
    subnet: str
    """First three bytes of the /24, e.g. ``10.77.0``."""
    n: int
    """Number of hosts."""

    @property
    def bridge(self) -> str:
        """The bridge's interface name (root namespace)."""
        return f"{self.prefix}br"

    @property
    def bridge_address(self) -> str:
        """The root namespace's address on the bridge."""
        return f"{self.subnet}.{BRIDGE_HOST}"

    def ns(self, i: int) -> str:
        """Namespace name of host ``i`` (1..n)."""
        self._check(i)
        return f"{self.prefix}h{i}"

    def address(self, i: int) -> str:
        """IPv4 address of host ``i`` (1..n) on its ``eth0``."""
        self._check(i)
        return f"{self.subnet}.{i}"

    def exec_argv(self, i: int, argv: Sequence[str]) -> list[str]:
        """The command line that runs ``argv`` on host ``i``."""
        return ["ip", "netns", "exec", self.ns(i), *argv]

    def _check(self, i: int) -> None:
        if not 1 <= i <= self.n:
            raise ValueError(f"host {i} out of 1..{self.n}")


def _ip(*args: str, check: bool = True) -> str:
    """Run ``ip ARGS``; its stdout. NetnsError with the command and its stderr on failure."""
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or f'exit {r.returncode}'}")
    return r.stdout


def unavailable() -> str | None:
    """Why namespaces cannot be made here (not root, no ``ip``, ``ip netns`` fails), or None."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"ip netns does not work here: {r.stderr.strip()}"
    return None


def new_prefix() -> str:
    """A fresh random prefix (``swn`` + 6 hex digits)."""
    return TAG + secrets.token_hex(3)


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is ``swn`` followed by 1-8 hex digits; ValueError otherwise."""
    if not _PREFIX.match(prefix):
        raise ValueError(f"prefix must be {TAG} followed by 1-8 hex digits, got {prefix!r}")
    return prefix


@contextlib.contextmanager
def _lock() -> Iterator[None]:
    STATE_DIR.mkdir(parents=True, exist_ok=True)
    with open(STATE_DIR / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _runs() -> dict[str, dict[str, Any]]:
    """Recorded runs: prefix -> state (owner, subnet, n)."""
    out: dict[str, dict[str, Any]] = {}
    if not STATE_DIR.is_dir():
        return out
    for p in STATE_DIR.glob(f"{TAG}*.json"):
        try:
            out[p.stem] = json.loads(p.read_text())
        except (OSError, ValueError):
            out[p.stem] = {}
    return out


def _free_subnet(taken_by_runs: set[str]) -> str:
    """The first ``10.77.<k>`` that no address, route or recorded run uses."""
    used = [
        ipaddress.ip_network(word, strict=False)
        for line in _ip("-4", "-o", "addr").splitlines()
        for word in line.split()
        if "/" in word and word[0].isdigit()
    ]
    for line in _ip("-4", "route").splitlines():
        word = line.split()[0] if line.split() else ""
        if word[:1].isdigit():
            used.append(ipaddress.ip_network(word if "/" in word else f"{word}/32", strict=False))
    for k in range(256):
        net = ipaddress.ip_network(f"10.77.{k}.0/24")
        if f"10.77.{k}" not in taken_by_runs and not any(net.overlaps(u) for u in used):
            return f"10.77.{k}"
    raise NetnsError("no free 10.77.<k>.0/24 subnet on this machine")


def up(n: int, prefix: str | None = None, owner: int | None = None) -> Net:
    """Create ``n`` hosts; on any failure remove what was made and raise NetnsError.

    ``owner``: pid whose death makes the run stale (default: this process; 0: never stale, a
    run made by hand with ``up``).
    """
    if not 1 <= n <= MAX_HOSTS:
        raise ValueError(f"n must be in 1..{MAX_HOSTS}, got {n}")
    prefix = check_prefix(prefix or new_prefix())
    with _lock():
        runs = _runs()
        if prefix in runs or any(_leftovers(prefix)):
            raise NetnsError(f"{prefix} is in use: remove it with 'infra/netns.py down --prefix'")
        subnet = _free_subnet({str(r.get("subnet")) for r in runs.values()})
        net = Net(prefix, subnet, n)
        state = {"owner": os.getpid() if owner is None else owner, "subnet": subnet, "n": n}
        (STATE_DIR / f"{prefix}.json").write_text(json.dumps(state) + "\n")
        try:
            _create(net)
        except BaseException:
            down(prefix)
            raise
    return net


def _create(net: Net) -> None:
    _ip("link", "add", net.bridge, "type", "bridge")
    _ip("addr", "add", f"{net.bridge_address}/24", "dev", net.bridge)
    _ip("link", "set", net.bridge, "up")
    for i in range(1, net.n + 1):
        ns, outer, inner = net.ns(i), f"{net.prefix}v{i}", f"{net.prefix}p{i}"
        _ip("netns", "add", ns)
        _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
        _ip("link", "set", inner, "netns", ns)
        _ip("link", "set", outer, "master", net.bridge)
        _ip("link", "set", outer, "up")
        _ip("-n", ns, "link", "set", inner, "name", "eth0")
        _ip("-n", ns, "addr", "add", f"{net.address(i)}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")
        _ip("-n", ns, "link", "set", "lo", "up")


def _leftovers(prefix: str) -> tuple[list[str], list[str]]:
    """Namespaces and root-namespace links of ``prefix`` that exist now."""
    namespaces = [
        name
        for line in _ip("netns", "list").splitlines()
        if (m := _NAME.match(name := line.split()[0] if line.split() else ""))
        and m.group(1) == prefix
    ]
    links = []
    for line in _ip("-o", "link", "show").splitlines():
        parts = line.split(":")
        if len(parts) > 1:
            name = parts[1].strip().split("@")[0]
            m = _NAME.match(name)
            if m and m.group(1) == prefix:
                links.append(name)
    return namespaces, links


def _all_prefixes() -> set[str]:
    """Every prefix that has a namespace, a link or a state file on this machine."""
    out = set(_runs())
    names = [ln.split()[0] for ln in _ip("netns", "list").splitlines() if ln.split()]
    for line in _ip("-o", "link", "show").splitlines():
        parts = line.split(":")
        if len(parts) > 1:
            names.append(parts[1].strip().split("@")[0])
    for name in names:
        m = _NAME.match(name)
        if m:
            out.add(m.group(1))
    return out


def _kill_inside(ns: str, grace: float = 2.0) -> None:
    """SIGTERM, then SIGKILL after ``grace`` [s], every process still in namespace ``ns``."""
    pids = [int(p) for p in _ip("netns", "pids", ns, check=False).split()]
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + grace
        while pids and time.monotonic() < deadline:
            pids = [p for p in pids if _alive(p)]
            time.sleep(0.05)
        if not pids:
            return


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError):
        if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
            return False
    return True


def down(prefix: str) -> list[str]:
    """Remove run ``prefix``: end the processes left in its namespaces, delete the namespaces,
    the bridge and the veths, and its state file. Returns what it removed."""
    check_prefix(prefix)
    namespaces, links = _leftovers(prefix)
    for ns in namespaces:
        _kill_inside(ns)
        _ip("netns", "delete", ns, check=False)
    _, links = _leftovers(prefix)  # a veth goes with its peer's namespace
    for link in links:
        _ip("link", "delete", link, check=False)
    with contextlib.suppress(FileNotFoundError):
        (STATE_DIR / f"{prefix}.json").unlink()
    namespaces_left, links_left = _leftovers(prefix)
    if namespaces_left or links_left:
        raise NetnsError(f"{prefix}: could not remove {namespaces_left + links_left}")
    return namespaces + links


def stale() -> list[str]:
    """Prefixes of runs whose owner process is gone, or that have no state file (a crash)."""
    runs = _runs()
    out = []
    for prefix in sorted(_all_prefixes()):
        owner = runs.get(prefix, {}).get("owner")
        if owner == 0:
            continue  # made by hand: removed by name only
        if not isinstance(owner, int) or not _alive(owner):
            out.append(prefix)
    return out


def down_stale() -> list[str]:
    """Remove every stale run (see :func:`stale`); returns what was removed."""
    removed: list[str] = []
    with _lock():
        for prefix in stale():
            removed += down(prefix)
    return removed


def down_all() -> list[str]:
    """Remove every run of this tool on this machine, live or not."""
    removed: list[str] = []
    with _lock():
        for prefix in sorted(_all_prefixes()):
            removed += down(prefix)
    return removed


class Interrupted(BaseException):
    """SIGTERM arrived while a :func:`hosts` block ran (the block is left, hosts removed)."""


@contextlib.contextmanager
def hosts(n: int, prefix: str | None = None) -> Iterator[Net]:
    """``n`` fresh hosts for the block, removed when it is left, however it is left.

    Ctrl-C (KeyboardInterrupt) and, in the main thread, SIGTERM (raised as
    :class:`Interrupted`) leave the block too, so the hosts are removed on both.
    """
    previous: Any = None
    main = threading.current_thread() is threading.main_thread()
    if main and signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):

        def on_term(signum: int, frame: FrameType | None) -> None:
            raise Interrupted("SIGTERM")

        previous = signal.signal(signal.SIGTERM, on_term)
    net = up(n, prefix)
    try:
        yield net
    finally:
        try:
            with _lock():
                down(net.prefix)
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)


def _host_index(net: Net, host: str) -> int:
    if host.isdigit():
        return int(host)
    m = _NAME.match(host)
    if m and m.group(1) == net.prefix and m.group(2).startswith("h"):
        return int(m.group(2)[1:])
    raise ValueError(f"host must be 1..{net.n} or {net.prefix}h<i>, got {host!r}")


def _recorded(prefix: str) -> Net:
    state = _runs().get(prefix)
    if not state:
        raise NetnsError(f"no run {prefix}: make it with 'infra/netns.py up N --prefix {prefix}'")
    return Net(prefix, str(state["subnet"]), int(state["n"]))


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module's docstring)."""
    parser = argparse.ArgumentParser(prog="infra/netns.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_up = sub.add_parser("up", help="create N hosts (kept until down)")
    p_up.add_argument("n", type=int)
    p_up.add_argument("--prefix", default=DEFAULT_PREFIX)
    p_down = sub.add_parser("down", help="remove a run (default: swn0) and every stale one")
    p_down.add_argument("--prefix", default=None, help="only this run")
    p_down.add_argument("--all", action="store_true", help="every run, live or not")
    p_exec = sub.add_parser("exec", help="run a command on one host: exec HOST -- CMD ...")
    p_exec.add_argument("host", help="1..N or the namespace name")
    p_exec.add_argument("--prefix", default=DEFAULT_PREFIX)
    p_run = sub.add_parser("run", help="up N, run CMD (env NETNS_PREFIX, NETNS_SUBNET), down")
    p_run.add_argument("n", type=int)
    p_run.add_argument("--prefix", default=None, help="default: a fresh one")
    p_list = sub.add_parser("list", help="runs on this machine: prefix, subnet, hosts, owner")
    del p_list
    args = list(sys.argv[1:] if argv is None else argv)
    cut = args.index("--") if "--" in args else len(args)
    ns = parser.parse_args(args[:cut])
    ns.argv = args[cut + 1 :]
    try:
        return _command(ns)
    except (NetnsError, ValueError) as exc:
        print(f"infra/netns.py: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 128 + signal.SIGINT
    except Interrupted:
        return 128 + signal.SIGTERM


def _command(ns: argparse.Namespace) -> int:
    reason = unavailable()
    if reason:
        raise NetnsError(reason)
    if ns.cmd == "up":
        net = up(ns.n, ns.prefix, owner=0)
        for i in range(1, net.n + 1):
            print(f"{net.ns(i)} {net.address(i)}")
        print(f"{net.bridge} {net.bridge_address} (this machine)")
        return 0
    if ns.cmd == "down":
        if ns.all:
            removed = down_all()
        elif ns.prefix:
            with _lock():
                removed = down(ns.prefix)
        else:
            with _lock():
                removed = down(DEFAULT_PREFIX)
            removed += down_stale()
        print("removed: " + (" ".join(removed) or "nothing"))
        return 0
    if ns.cmd == "list":
        runs = _runs()
        for prefix in sorted(_all_prefixes()):
            s = runs.get(prefix, {})
            print(
                f"{prefix} {s.get('subnet', '?')}.0/24 hosts {s.get('n', '?')} owner "
                f"{s.get('owner', '?')}{' (stale)' if prefix in stale() else ''}"
            )
        return 0
    cmd = ns.argv
    if not cmd:
        raise ValueError("give a command after --")
    if ns.cmd == "exec":
        net = _recorded(ns.prefix)
        argv = net.exec_argv(_host_index(net, ns.host), cmd)
        os.execvp(argv[0], argv)
    with hosts(ns.n, ns.prefix) as net:
        env = dict(os.environ, NETNS_PREFIX=net.prefix, NETNS_SUBNET=net.subnet)
        for i in range(1, net.n + 1):
            print(f"{net.ns(i)} {net.address(i)}", file=sys.stderr)
        proc = subprocess.Popen(cmd, env=env)
        try:
            return proc.wait()
        except BaseException:
            proc.send_signal(signal.SIGINT)
            proc.wait()
            raise


if __name__ == "__main__":
    sys.exit(main())
