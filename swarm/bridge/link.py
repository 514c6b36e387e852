"""The links between the bridge and a robot: spherov2 adapters that cannot hang.

spherov2 drives a toy through an *adapter* class: ``scan_toys(timeout)``, ``scan_toy(name,
timeout)``, ``Adapter(address)``, ``set_callback(uuid, cb)``, ``write(uuid, data)``,
``close()``. Its own adapters wait without a deadline (a robot that stops answering blocks the
caller for ever) and pass every notification straight to the packet decoder, which a corrupt
byte leaves stuck. The adapters here keep spherov2's interface and its TCP protocol and add:

- a deadline on every operation (``op_timeout``); a lost link fails every waiting call at once;
- daemon threads only, so a process can always exit;
- a checksum gate (:class:`~swarm.bridge.packets.Framer`): notifications are reassembled into
  packets and only valid ones reach spherov2; corrupt ones are dropped and counted;
- counters in a :class:`LinkStats` that the bridge's worker reads.

:func:`tcp_adapter` speaks spherov2's TCP adapter protocol (``spherov2.adapter.tcp_adapter`` /
``tcp_server``): to an emulated Sphero (:mod:`swarm.bridge.emulator`) or to spherov2's own BLE
proxy on another machine. :func:`ble_adapter` talks to robots directly over Bluetooth LE through
bleak (``robot`` extra).
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from swarm.bridge.packets import Framer


class LinkError(ConnectionError):
    """The link to a robot failed: refused, lost, or an operation past its deadline."""


class Device(NamedTuple):
    """A robot found by a scan (spherov2 reads ``name`` and ``address``)."""

    name: str
    address: str


@dataclass
class LinkStats:
    """What one robot's links have seen, across reconnections (read by the bridge's worker)."""

    corrupt_packets: int = 0
    """Notifications packets dropped for a bad checksum or framing."""
    skipped_bytes: int = 0
    """Bytes thrown away while resynchronising on a start of packet."""
    callback_errors: int = 0
    """Exceptions raised by spherov2's decoder on a packet that passed the gate."""
    writes: int = 0
    """Writes acknowledged by the link."""
    last_ack: float = 0.0
    """When the last write to the command characteristic was acknowledged [s, Unix epoch]."""
    error: str = ""
    """Why the current link failed ('' while it is up)."""
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)


Callback = Callable[[Any, bytearray], None]


def _gate(cb: Callback, stats: LinkStats) -> Callable[[Any, bytes | bytearray], None]:
    """Wrap spherov2's notification callback with a checksum gate (see the module's doc)."""
    framer = Framer("robot")

    def on_data(char: Any, data: bytes | bytearray) -> None:
        packets = framer.feed(data)
        with stats.lock:
            stats.corrupt_packets += framer.corrupt
            stats.skipped_bytes += framer.skipped_bytes
        framer.corrupt = framer.skipped_bytes = 0
        for p in packets:
            try:
                cb(char, bytearray(p))
            except Exception:  # spherov2's decoder on a packet it does not expect
                with stats.lock:
                    stats.callback_errors += 1

    return on_data


def _recorded_write(stats: LinkStats, uuid: str, send: Callable[[], object]) -> None:
    """One characteristic write, counted. spherov2 writes from its own packet thread, where an
    exception would only kill that thread: a failure is recorded in ``stats.error`` (which the
    bridge's worker checks after each call) instead of raised."""
    try:
        send()
    except LinkError as exc:
        with stats.lock:
            stats.error = stats.error or str(exc)
        return
    with stats.lock:
        stats.writes += 1
        if uuid == COMMAND_UUID:
            stats.last_ack = time.time()


# --------------------------------------------------------------------------------------------
# spherov2's TCP adapter protocol
# --------------------------------------------------------------------------------------------

OP_SCAN, OP_INIT, OP_SET_CALLBACK, OP_WRITE, OP_FIND, OP_END = 0x00, 0x01, 0x02, 0x03, 0x04, 0xFF
"""Request op codes (client -> server)."""
RE_OK, RE_ON_DATA, RE_ERROR = 0x00, 0x01, 0xFF
"""Response op codes (server -> client)."""

COMMAND_UUID = "22bb746f-2ba1-7554-2d6f-726568705327"
"""The Sphero v1 command characteristic (spherov2's ``Toy._send_uuid``)."""
RESPONSE_UUID = "22bb746f-2ba6-7554-2d6f-726568705327"
"""The Sphero v1 response characteristic (notifications)."""
ANTI_DOS_UUID = "22bb746f-2bbd-7554-2d6f-726568705327"
TX_POWER_UUID = "22bb746f-2bb2-7554-2d6f-726568705327"
WAKE_UUID = "22bb746f-2bbf-7554-2d6f-726568705327"
ANTI_DOS_KEY = b"011i3"
"""What a host writes to the anti-DoS characteristic before a Sphero accepts commands."""


def _u16(n: int) -> bytes:
    return n.to_bytes(2, "big")


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    data = bytearray()
    while len(data) < n:
        piece = sock.recv(n - len(data))
        if not piece:
            raise EOFError("connection closed")
        data += piece
    return bytes(data)


def _text(sock: socket.socket) -> str:
    return _recv_exact(sock, int.from_bytes(_recv_exact(sock, 2), "big")).decode("utf-8", "replace")


def tcp_adapter(
    host: str, port: int, *, stats: LinkStats | None = None, op_timeout: float = 2.0
) -> type:
    """A spherov2 adapter class for the TCP adapter protocol at ``host:port``.

    ``op_timeout`` [s]: deadline of a connect, a scan (beyond its own scanning time) and each
    request. ``stats``: where the links count what they see (one per robot).
    """
    counters = stats if stats is not None else LinkStats()

    def connect(extra: float = 0.0) -> socket.socket:
        try:
            sock = socket.create_connection((host, port), timeout=op_timeout)
        except OSError as exc:
            raise LinkError(f"cannot reach the adapter at {host}:{port}: {exc}") from None
        sock.settimeout(op_timeout + extra)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return sock

    def one_shot(request: bytes, extra: float, read: Callable[[socket.socket], Any]) -> Any:
        sock = connect(extra)
        try:
            sock.sendall(request)
            code = _recv_exact(sock, 1)[0]
            if code == RE_ERROR:
                size = int.from_bytes(_recv_exact(sock, 2), "big")
                if size == 0:
                    return None
                raise LinkError(_recv_exact(sock, size).decode("utf-8", "replace"))
            if code != RE_OK:
                raise LinkError(f"unexpected response op code {code:#x}")
            return read(sock)
        except (OSError, EOFError) as exc:
            raise LinkError(f"adapter at {host}:{port}: {exc}") from None
        finally:
            with contextlib.suppress(OSError):
                sock.sendall(bytes([OP_END]))
            sock.close()

    class TcpAdapter:
        """One link to one robot over spherov2's TCP adapter protocol."""

        stats = counters

        @staticmethod
        def scan_toys(timeout: float = 5.0) -> list[Device]:
            def read(sock: socket.socket) -> list[Device]:
                n = int.from_bytes(_recv_exact(sock, 2), "big")
                return [Device(_text(sock), _text(sock)) for _ in range(n)]

            found: list[Device] = one_shot(
                bytes([OP_SCAN]) + struct.pack("!f", timeout), timeout, read
            )
            return found

        @staticmethod
        def scan_toy(name: str, timeout: float = 5.0) -> Device | None:
            raw = name.encode("utf-8")
            request = bytes([OP_FIND]) + _u16(len(raw)) + raw + struct.pack("!f", timeout)
            found: Device | None = one_shot(request, timeout, lambda s: Device(_text(s), _text(s)))
            return found

        def __init__(self, address: str) -> None:
            self._sock = connect()
            self._sock.settimeout(None)  # the reader blocks; requests have their own deadline
            self._lock = threading.Lock()
            self._seq = 0
            self._waiting: dict[int, Future[None]] = {}
            self._callbacks: dict[str, Callable[[Any, bytes | bytearray], None]] = {}
            self._closed = False
            self._reader = threading.Thread(target=self._read, name="tcp-link", daemon=True)
            self._reader.start()
            raw = address.encode("ascii")
            try:
                self._request(OP_INIT, _u16(len(raw)) + raw)
            except BaseException:
                self.close()
                raise
            with counters.lock:
                counters.error = ""

        def _read(self) -> None:
            why = "connection closed by the adapter"
            try:
                while True:
                    code = _recv_exact(self._sock, 1)[0]
                    if code == RE_OK:
                        self._settle(_recv_exact(self._sock, 1)[0], None)
                    elif code == RE_ERROR:
                        text = _text(self._sock)
                        self._settle(_recv_exact(self._sock, 1)[0], LinkError(text))
                    elif code == RE_ON_DATA:
                        uuid = _text(self._sock).lower()
                        data = _recv_exact(self._sock, _recv_exact(self._sock, 1)[0])
                        cb = self._callbacks.get(uuid)
                        if cb is not None:
                            cb(uuid, bytearray(data))
                    else:
                        why = f"unexpected op code {code:#x} from the adapter"
                        break
            except (OSError, EOFError) as exc:
                why = "connection closed by the adapter" if self._closed else f"link lost: {exc}"
            self._fail(why)

        def _settle(self, seq: int, exc: BaseException | None) -> None:
            with self._lock:
                fut = self._waiting.pop(seq, None)
            if fut is not None and not fut.done():
                if exc is None:
                    fut.set_result(None)
                else:
                    fut.set_exception(exc)

        def _fail(self, why: str) -> None:
            with counters.lock:
                if not self._closed and not counters.error:
                    counters.error = why
            with self._lock:
                pending, self._waiting = list(self._waiting.values()), {}
            for fut in pending:
                if not fut.done():
                    fut.set_exception(LinkError(why))

        def _request(self, op: int, payload: bytes) -> None:
            if not self._reader.is_alive():
                raise LinkError(counters.error or "link is down")
            fut: Future[None] = Future()
            with self._lock:
                seq = self._seq
                self._seq = (self._seq + 1) % 0x100
                self._waiting[seq] = fut
            try:
                self._sock.sendall(bytes([op, seq]) + payload)
                fut.result(op_timeout)
            except FutureTimeout:
                with self._lock:
                    self._waiting.pop(seq, None)
                raise LinkError(f"no answer from the adapter within {op_timeout:g} s") from None
            except OSError as exc:
                raise LinkError(f"link lost: {exc}") from None

        def set_callback(self, uuid: str, cb: Callback) -> None:
            key = uuid.lower()
            self._callbacks[key] = _gate(cb, counters)
            raw = key.encode("ascii")
            self._request(OP_SET_CALLBACK, _u16(len(raw)) + raw)

        def write(self, uuid: str, data: bytes | bytearray) -> None:
            raw = uuid.encode("ascii")
            frame = _u16(len(raw)) + raw + _u16(len(data)) + bytes(data)
            _recorded_write(counters, uuid, lambda: self._request(OP_WRITE, frame))

        def close(self) -> None:
            self._closed = True
            with contextlib.suppress(OSError):
                self._sock.sendall(bytes([OP_END]))
            with contextlib.suppress(OSError):
                self._sock.shutdown(socket.SHUT_RDWR)
            self._sock.close()
            self._reader.join(timeout=op_timeout)

    return TcpAdapter


# --------------------------------------------------------------------------------------------
# Bluetooth LE through bleak
# --------------------------------------------------------------------------------------------


def ble_adapter(*, stats: LinkStats | None = None, op_timeout: float = 5.0) -> type:
    """A spherov2 adapter class that reaches robots over Bluetooth LE with bleak.

    One asyncio loop per link, in a daemon thread; each operation waits at most
    ``op_timeout`` [s]. Needs the ``robot`` extra (bleak) and a Bluetooth adapter; not run on
    the development machines (no Bluetooth there).
    """
    import asyncio

    try:
        import bleak
    except ImportError:
        raise LinkError(
            "Bluetooth needs bleak: pip install -c constraints.txt -e '.[robot]'"
        ) from None
    counters = stats if stats is not None else LinkStats()

    def run(coro: Any, timeout: float) -> Any:
        try:
            return asyncio.run(asyncio.wait_for(coro, timeout))
        except TimeoutError:
            raise LinkError(f"no answer within {timeout:g} s") from None
        except bleak.exc.BleakError as exc:
            raise LinkError(str(exc)) from None

    class BleAdapter:
        """One Bluetooth LE link to one robot."""

        stats = counters

        @staticmethod
        def scan_toys(timeout: float = 5.0) -> list[Any]:
            found: list[Any] = run(bleak.BleakScanner.discover(timeout), timeout + op_timeout)
            return found

        @staticmethod
        def scan_toy(name: str, timeout: float = 5.0) -> Any:
            def match(_: Any, adv: Any) -> bool:
                return bool(adv.local_name == name)

            return run(
                bleak.BleakScanner.find_device_by_filter(match, timeout), timeout + op_timeout
            )

        def __init__(self, address: str) -> None:
            self._loop = asyncio.new_event_loop()
            self._thread = threading.Thread(
                target=self._loop.run_forever, name="ble-link", daemon=True
            )
            self._thread.start()
            self._client = bleak.BleakClient(
                address, timeout=op_timeout, disconnected_callback=self._lost
            )
            try:
                self._do(self._client.connect())
            except BaseException:
                self._stop_loop()
                raise
            with counters.lock:
                counters.error = ""

        def _lost(self, _: Any) -> None:
            with counters.lock:
                counters.error = counters.error or "Bluetooth link lost"

        def _do(self, coro: Any) -> Any:
            fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
            try:
                return fut.result(op_timeout)
            except FutureTimeout:
                fut.cancel()
                raise LinkError(f"no answer within {op_timeout:g} s") from None
            except bleak.exc.BleakError as exc:
                raise LinkError(str(exc)) from None

        def set_callback(self, uuid: str, cb: Callback) -> None:
            gate = _gate(cb, counters)
            self._do(self._client.start_notify(uuid, lambda char, data: gate(char, data)))

        def write(self, uuid: str, data: bytes | bytearray) -> None:
            payload = bytes(data)
            _recorded_write(
                counters, uuid, lambda: self._do(self._client.write_gatt_char(uuid, payload, True))
            )

        def close(self) -> None:
            with contextlib.suppress(LinkError):
                self._do(self._client.disconnect())
            self._stop_loop()

        def _stop_loop(self) -> None:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=op_timeout)

    return BleAdapter
