"""The bus over real Zenoh sessions on loopback."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from swarm.bus import Bus, BusError, zenoh_config
from swarm.config import BusConfig
from swarm.messages import Cmd, Sense, Status, encode, entry, wire_encoding


def wait_for(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def test_typed_round_trip_and_header(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        sub = b.subscribe(b.keys.cmd(), Cmd)
        pub = a.publisher(a.keys.cmd("f1"), Cmd)
        time.sleep(0.3)
        sent = [pub.send(robot="f1", vx=0.1 * i, vy=0.0, source_stamp=None) for i in range(3)]
        got: list[Cmd] = []
        assert wait_for(lambda: got.extend(m for _, m in sub.drain()) or len(got) >= 3)
        assert got == sent
        assert [m.seq for m in got] == [0, 1, 2]
        assert b.stats.received["cmd"] == 3 and a.stats.sent["cmd"] == 3


def test_payloads_carry_their_zenoh_encoding(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        seen: list[str] = []
        raw = b.session.declare_subscriber(b.keys.cmd("f1"), lambda s: seen.append(str(s.encoding)))
        pub = a.publisher(a.keys.cmd("f1"), Cmd)
        time.sleep(0.3)
        pub.send(robot="f1", vx=0.0, vy=0.0, source_stamp=None)
        assert wait_for(lambda: bool(seen))
        raw.undeclare()
        assert seen == ["application/msgpack;swarm/cmd/v3"] == [wire_encoding(Cmd)]


def test_latest_keeps_only_the_newest(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        sub = b.latest(b.keys.cmd("f1"), Cmd)
        # A FIFO subscription on the same key records what arrived: express messages sent in a
        # burst may be dropped by a loaded router (congestion control DROP), as on a 2-core CI.
        every = b.subscribe(b.keys.cmd("f1"), Cmd)
        pub = a.publisher(a.keys.cmd("f1"), Cmd)
        time.sleep(0.3)
        for i in range(50):
            pub.send(robot="f1", vx=0.01 * i, vy=0.0, source_stamp=None)
        arrived: list[Cmd] = []

        def settled() -> bool:
            before = len(arrived)
            arrived.extend(m for _, m in every.drain())
            return len(arrived) == 50 or (before == len(arrived) > 1)

        time.sleep(0.2)
        assert wait_for(settled)
        time.sleep(0.2)
        arrived.extend(m for _, m in every.drain())
        newest = sub.poll()
        assert len(arrived) > 1
        assert newest is not None and newest.seq == arrived[-1].seq
        assert sub.poll() is None


def test_malformed_payloads_are_dropped_counted_and_never_displace_valid(
    client_cfg: BusConfig,
) -> None:
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        sub = b.latest(b.keys.sense("f1"), Sense)
        pub = a.publisher(a.keys.sense("f1"), Sense)
        time.sleep(0.3)
        valid = pub.send(robot="f1", stamp=time.time(), entries=(entry("leader", 0.1, 0.5),))
        bad = [
            b"",
            b"\xc1garbage",
            encode(Cmd(seq=0, t=1.0, robot="f1", vx=0.0, vy=0.0, source_stamp=None)),
            # A valid sense message for another robot on f1's key is misaddressed.
            encode(Sense(seq=0, t=1.0, robot="f2", stamp=1.0, entries=())),
        ]
        for payload in bad:
            a.session.put(a.keys.sense("f1"), payload)
        assert wait_for(lambda: b.stats.dropped["sense"] == len(bad))
        assert sub.poll() == valid
        assert b.stats.counters()["dropped"] == len(bad)
        assert b.stats.counters()["dropped_sense"] == len(bad)


def test_status_must_match_its_key(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        sub = b.subscribe(b.keys.status(), Status)
        time.sleep(0.3)
        msg = Status(
            seq=0,
            t=time.time(),
            role="follower",
            id="f9",
            state="running",
            counters={},
            mode=None,
            latency_ms=(),
        )
        a.session.put(a.keys.status("follower", "f1"), encode(msg))
        a.session.put(a.keys.status("follower", "f9"), encode(msg))
        assert wait_for(lambda: b.stats.dropped["status"] == 1 and b.stats.received["status"] == 1)
        assert [k for k, _ in sub.drain()] == [b.keys.status("follower", "f9")]


def test_liveliness_token_appears_and_disappears(client_cfg: BusConfig) -> None:
    with Bus(client_cfg, "test", "watcher") as w:
        watch = w.watch_liveliness(w.keys.alive())
        key = w.keys.alive("follower", "f7")
        a = Bus(client_cfg, "follower", "f7")
        a.open()
        assert wait_for(lambda: (watch.poll(), key in watch.alive)[1])
        assert key in watch.alive
        a.close()
        a.close()  # idempotent
        assert wait_for(lambda: (watch.poll(), key not in watch.alive)[1])
        assert key not in watch.alive and key in watch.ever


def test_unreachable_router_is_a_clear_error(endpoint: str) -> None:
    with pytest.raises(BusError, match="cannot open a Zenoh client session"):
        Bus(BusConfig(connect=(endpoint,)), "test", "x").open()


def test_bad_config_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(BusError, match="--zenoh-config"):
        zenoh_config(BusConfig(zenoh_config=str(tmp_path / "missing.json5")))


def test_config_file_then_options(tmp_path, endpoint: str) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ mode: "peer", connect: { endpoints: ["tcp/127.0.0.1:1"] } }')
    conf = zenoh_config(BusConfig(mode="client", connect=(endpoint,), zenoh_config=str(path)))
    assert '"client"' in conf.get_json("mode")
    assert endpoint in conf.get_json("connect/endpoints")
    assert conf.get_json("scouting/multicast/enabled") == "false"


def test_using_a_closed_bus_raises(client_cfg: BusConfig) -> None:
    bus = Bus(client_cfg, "test", "x")
    with pytest.raises(BusError):
        bus.publisher("swarm/default/cmd/f1", Cmd)


def test_messages_sent_from_the_future_or_long_ago_are_dropped_and_counted(
    client_cfg: BusConfig,
) -> None:
    """A message's send time ``t`` is checked against the receiver's clock: one a day ahead (a
    forged or a badly set clock) or older than --max-message-age never reaches the caller, and
    the good ones after it still do."""
    with Bus(client_cfg, "test", "a") as a, Bus(client_cfg, "test", "b") as b:
        sub = b.subscribe(b.keys.sense("f1"), Sense, capacity=16)
        pub = a.publisher(a.keys.sense("f1"), Sense)
        time.sleep(0.3)
        now = time.time()
        for t in (now + 86400.0, now + 2 * client_cfg.max_clock_skew, now - 3600.0):
            forged = Sense(seq=0, t=t, robot="f1", stamp=now, entries=())
            a.session.put(a.keys.sense("f1"), encode(forged))
        good = pub.send(robot="f1", stamp=time.time(), entries=(entry("leader", 0.1, 0.5),))
        assert wait_for(lambda: b.stats.received["sense"] == 1)
        assert wait_for(lambda: b.stats.clock["sense"] == 3)
        assert [m for _, m in sub.drain()] == [good]
        counters = b.stats.counters()
        assert counters["dropped_clock"] == 3 and counters["dropped_sense"] == 3
        assert "ahead of" in b.stats.last_error or "behind" in b.stats.last_error
