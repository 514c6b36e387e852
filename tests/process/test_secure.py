"""The secure profile with real TLS: a router process with mutual TLS and the profile's ACL.

Who may connect (a certificate of the profile's CA only), and what an authenticated identity may
publish (its own keys only), checked by an observer that may read everything; then a formation
run and a training run under the profile.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from swarm.bus import Bus, BusError
from swarm.config import BusConfig
from swarm.keys import Keys
from swarm.messages import Cmd, Log, Pose, Sense, Status, encode
from swarm.security import make
from tests.conftest import free_port

pytestmark = pytest.mark.slow

KEYS = Keys("default")


@pytest.fixture(scope="module")
def profile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("secure") / "profile"
    make.init(root, make.default_identities(followers=2, actors=2))
    return root


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A profile with the same identities under another CA."""
    root = tmp_path_factory.mktemp("other") / "profile"
    make.init(root, make.default_identities(followers=2, actors=2))
    return root


@contextlib.contextmanager
def router_process(profile: Path) -> Iterator[str]:
    """The router role as its own process, on TLS with ``profile``; yields its endpoint."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    argv = [sys.executable, "-m", "agents.router", "--mode", "router", "--listen", endpoint]
    proc = subprocess.Popen(
        [*argv, "--secure", str(profile)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 20
        while True:  # until the operator's session gets in
            try:
                with Bus(client(profile, endpoint), "inspect", "probe"):
                    break
            except BusError:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "the TLS router never accepted a session"
                time.sleep(0.2)
        yield endpoint
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err.decode()[-2000:]


@pytest.fixture(scope="module")
def tls_router(profile: Path) -> Iterator[str]:
    with router_process(profile) as endpoint:
        yield endpoint


def client(profile: Path, endpoint: str) -> BusConfig:
    return BusConfig(connect=(endpoint,), secure=str(profile))


def wait_for(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return cond()


class Observer:
    """An operator session that records the keys of every put it receives."""

    def __init__(self, bus: Bus) -> None:
        self.keys: list[str] = []
        self._sub = bus.session.declare_subscriber(
            KEYS.all(), handler=zenoh.handlers.RingChannel(4096)
        )

    def seen(self) -> set[str]:
        while (s := self._sub.try_recv()) is not None:
            self.keys.append(str(s.key_expr))
        return set(self.keys)


def _burst(session: zenoh.Session, key: str, payload: bytes) -> None:
    for _ in range(20):
        session.put(key, payload)
        time.sleep(0.01)


def test_a_follower_publishes_its_own_command_and_nothing_else(
    profile: Path, tls_router: str
) -> None:
    cmd = encode(Cmd(seq=0, t=time.time(), robot="f1", vx=0.1, vy=0.0, source_stamp=None))
    pose = encode(
        Pose(seq=0, t=time.time(), robot="leader", x=1.0, y=1.0, vx=0.0, vy=0.0, stamp=time.time())
    )
    sense = encode(Sense(seq=0, t=time.time(), robot="f2", stamp=time.time(), entries=()))
    with Bus(client(profile, tls_router), "inspect", "observer") as obs_bus:
        obs = Observer(obs_bus)
        with Bus(client(profile, tls_router), "follower", "f1") as f1:
            assert f1.identity == "follower/f1"
            time.sleep(0.5)  # the router tells f1 of the observer's subscription
            forged = [KEYS.cmd("f2"), KEYS.cmd("leader"), KEYS.pose("leader"), KEYS.sense("f2")]
            forged += [KEYS.truth("f1"), KEYS.led("f2"), KEYS.stop(), KEYS.status("tracker", "t")]
            for key in forged:
                _burst(f1.session, key, cmd if "/cmd/" in key else pose)
            _burst(f1.session, KEYS.sense("f2"), sense)
            _burst(f1.session, KEYS.cmd("f1"), cmd)
            assert wait_for(lambda: KEYS.cmd("f1") in obs.seen(), 5), "f1's own cmd never arrived"
            time.sleep(0.3)
        seen = obs.seen()
    assert seen & set(forged) == set(), f"the ACL let through {sorted(seen & set(forged))}"
    assert KEYS.alive("follower", "f1") not in seen  # tokens are not puts; sanity of the filter


def test_an_actor_cannot_publish_parameters_but_its_experience_arrives(
    profile: Path, tls_router: str
) -> None:
    with Bus(client(profile, tls_router), "inspect", "observer") as obs_bus:
        obs = Observer(obs_bus)
        with Bus(client(profile, tls_router), "actor", "actor0") as actor:
            time.sleep(0.5)
            _burst(actor.session, KEYS.params("run1"), b"\x00" * 64)
            _burst(actor.session, KEYS.experience("run1", "actor1"), b"\x00" * 64)
            _burst(actor.session, KEYS.experience("run1", "actor0"), b"\x00" * 64)
            own = KEYS.experience("run1", "actor0")
            assert wait_for(lambda: own in obs.seen(), 5), "the actor's own experience is lost"
            time.sleep(0.3)
        seen = obs.seen()
    assert KEYS.params("run1") not in seen
    assert KEYS.experience("run1", "actor1") not in seen


def test_a_subscriber_receives_only_what_its_identity_may_read(
    profile: Path, tls_router: str
) -> None:
    """f1's subscription to every robot's sense is refused; its own sense arrives."""
    wide: list[str] = []
    own: list[str] = []
    with (
        Bus(client(profile, tls_router), "tracker", "tracker") as tracker,
        Bus(client(profile, tls_router), "follower", "f1") as f1,
    ):
        subs = [
            f1.session.declare_subscriber(KEYS.sense(), lambda s: wide.append(str(s.key_expr))),
            f1.session.declare_subscriber(KEYS.sense("f1"), lambda s: own.append(str(s.key_expr))),
        ]
        time.sleep(0.5)
        for rid in ("f1", "f2", "leader"):
            msg = Sense(seq=0, t=time.time(), robot=rid, stamp=time.time(), entries=())
            _burst(tracker.session, KEYS.sense(rid), encode(msg))
        assert wait_for(lambda: KEYS.sense("f1") in own, 5), "f1 never got its own sense"
        time.sleep(0.3)
        for sub in subs:
            sub.undeclare()
    assert set(own) == {KEYS.sense("f1")}
    # The wide subscription is refused at the router: it sees only what this session's own
    # subscription to sense/f1 lets in, never another robot's view.
    assert set(wide) <= {KEYS.sense("f1")}


def status_of(role: str, ident: str) -> Status:
    return Status(
        seq=0,
        t=time.time(),
        role=role,
        id=ident,
        state="running",
        counters={},
        mode=None,
        latency_ms=(),
    )


def log_of(role: str, ident: str) -> Log:
    now = time.time()
    return Log(seq=0, t=now, role=role, id=ident, level="WARNING", logger="x", text="y", stamp=now)


def test_status_and_logs_of_another_process_are_refused(profile: Path, tls_router: str) -> None:
    with Bus(client(profile, tls_router), "inspect", "observer") as obs_bus:
        obs = Observer(obs_bus)
        with Bus(client(profile, tls_router), "follower", "f2") as f2:
            time.sleep(0.5)
            fake, own = (status_of("follower", i) for i in ("f1", "f2"))
            _burst(f2.session, KEYS.status("follower", "f1"), encode(fake))
            _burst(f2.session, KEYS.status("follower", "f2"), encode(own))
            _burst(f2.session, KEYS.log("follower", "f1"), encode(log_of("follower", "f1")))
            _burst(f2.session, KEYS.log("follower", "f2"), encode(log_of("follower", "f2")))
            assert wait_for(lambda: KEYS.status("follower", "f2") in obs.seen(), 5)
            assert wait_for(lambda: KEYS.log("follower", "f2") in obs.seen(), 5)
        seen = obs.seen()
    assert KEYS.status("follower", "f1") not in seen
    assert KEYS.log("follower", "f1") not in seen


def test_no_certificate_another_ca_or_plain_tcp_cannot_connect(
    profile: Path, other_ca: Path, tls_router: str
) -> None:
    with pytest.raises(BusError, match="cannot open"):  # a certificate of another CA
        Bus(client(other_ca, tls_router), "follower", "f1").open()
    port = tls_router.rsplit(":", 1)[1]
    for conf in (_no_cert(profile, tls_router), _plain(f"tcp/127.0.0.1:{port}")):
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf).close()


def _no_cert(profile: Path, endpoint: str) -> zenoh.Config:
    """A TLS client that trusts the router's CA but shows no certificate of its own."""
    conf = _plain(endpoint)
    conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(profile / "ca.crt")))
    return conf


def _plain(endpoint: str) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return conf


def test_a_process_whose_profile_lacks_its_certificate_says_so(
    profile: Path, tls_router: str
) -> None:
    with pytest.raises(BusError, match="no certificate for follower/f9"):
        Bus(client(profile, tls_router), "follower", "f9").open()
    proc = subprocess.run(
        [sys.executable, "-m", "swarm", "agent", "follower", "--id", "f1", "--secure", "x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0 and "no profile.json" in proc.stderr


@pytest.mark.parametrize("robots", ["sim", "emulated"])
def test_a_formation_run_works_unchanged_under_the_profile(
    tmp_path: Path, profile: Path, robots: str
) -> None:
    """The simulated formation, and the one through the bridge and emulated Spheros (the
    bridge's and the emulator's identities), on mutual TLS and the ACL."""
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm", "up", "--out", str(out), "--quiet", "--secure"]
    argv += [str(profile), "--followers", "2", "--duration", "12", "--robots", robots]
    argv += ["--listen", f"tcp/127.0.0.1:{free_port()}"]
    argv += ["--record", str(tmp_path / "run.mcap")]
    if robots == "emulated":
        argv += ["--emulator-serve", f"127.0.0.1:{free_port()}"]
        # the recorder as a process of its own: a read-only tool on the operator's certificate
        argv += ["--record-in", "process"]
    # (else the recorder runs in the router's process, from the router's own session)
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ok"] and metrics["collisions"] == 0
    assert metrics["formation_error_m"]["mean"] < 0.05
    assert metrics["dropped_messages"] == 0
    with (tmp_path / "run.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    topics = {c.topic for c in summary.channels.values()}
    assert {f"/{KEYS.truth('f1')}", f"/{KEYS.cmd('f2')}", "/scene"} <= topics


def test_a_run_whose_profile_lacks_a_follower_is_refused_before_it_starts(
    tmp_path: Path, profile: Path
) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "up",
            "--out",
            str(tmp_path / "r"),
            "--secure",
            str(profile),
            "--followers",
            "3",
            "--duration",
            "5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "no certificate for follower/f3" in proc.stderr
    assert not (tmp_path / "r").exists()  # nothing written, nothing started


def test_a_training_run_works_under_the_profile(tmp_path: Path, profile: Path) -> None:
    out = tmp_path / "train"
    small = ["--model", "reach", "--actors", "2", "--n-envs", "32", "--learning-starts", "2000"]
    small += ["--eval-every-s", "3", "--eval-episodes", "20", "--replay-capacity", "20000"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm",
            "train",
            *small,
            "--steps",
            "30000",
            "--out",
            str(out),
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--secure",
            str(profile),
        ],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] >= 30000 and summary["updates"] > 0


def test_the_operator_may_inspect_the_router(profile: Path, tls_router: str) -> None:
    with Bus(client(profile, tls_router), "follower", "f1") as f1:
        f1.latest(f1.keys.sense("f1"), Sense)
        time.sleep(0.3)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "swarm",
                "inspect",
                "--json",
                "--connect",
                tls_router,
                "--secure",
                str(profile),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout).get("follower/f1") == [KEYS.sense("f1")]


def test_a_revoked_identity_connects_but_can_do_nothing(tmp_path: Path) -> None:
    root = tmp_path / "profile"
    make.init(root, make.default_identities(followers=2, actors=0))
    make.revoke(root, ["follower/f2"])
    with (
        router_process(root) as endpoint,
        Bus(client(root, endpoint), "inspect", "observer") as obs_bus,
    ):
        obs = Observer(obs_bus)
        # A certificate of the same CA for the revoked identity, as its old host still holds.
        session = zenoh.open(_as_identity(root, endpoint, tmp_path / "old"))
        try:
            time.sleep(0.5)
            _burst(session, KEYS.cmd("f2"), b"\x00")
        finally:
            session.close()
        with Bus(client(root, endpoint), "follower", "f1") as f1:
            time.sleep(0.5)
            _burst(f1.session, KEYS.cmd("f1"), b"\x00")
            assert wait_for(lambda: KEYS.cmd("f1") in obs.seen(), 5)
        assert KEYS.cmd("f2") not in obs.seen()


def _as_identity(root: Path, endpoint: str, work: Path) -> zenoh.Config:
    """A client config with a CA-signed certificate whose identity (follower/f2) the profile
    no longer names, as a revoked robot still has."""
    from swarm.security import pki

    ca, ca_key = pki.read_cert(root / "ca.crt"), pki.read_key(root / "ca.key")
    cert, key = pki.issue(ca, ca_key, "follower/f2", 1)
    work.mkdir()
    pki.write_cert(work / "f2.crt", cert)
    pki.write_key(work / "f2.key", key)
    conf = _plain(endpoint)
    tls = "transport/link/tls"
    for name, value in (
        ("root_ca_certificate", root / "ca.crt"),
        ("connect_certificate", work / "f2.crt"),
        ("connect_private_key", work / "f2.key"),
    ):
        conf.insert_json5(f"{tls}/{name}", json.dumps(str(value)))
    conf.insert_json5(f"{tls}/enable_mtls", "true")
    return conf


def test_the_emergency_stop_under_the_profile(profile: Path, tls_router: str) -> None:
    with Bus(client(profile, tls_router), "bridge", "bridge") as bridge:
        got: list[str] = []
        bridge.session.declare_subscriber(KEYS.stop(), lambda s: got.append(str(s.key_expr)))
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "swarm",
                "stop",
                "--connect",
                tls_router,
                "--secure",
                str(profile),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert wait_for(lambda: bool(got), 5)
    assert proc.returncode == 0, proc.stderr
    assert "bridges listening: bridge" in proc.stdout
