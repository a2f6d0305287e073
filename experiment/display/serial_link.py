"""The display driver: a vibrotex display reached over a serial line, TCP or in-process.

:class:`SerialDisplay` implements :class:`experiment.display.base.Display` on top of the link
layer (:mod:`experiment.display.link`): handshake, chunked and verified upload, select, play,
stop, heartbeat (from a background thread during silences), status and telemetry. It keeps
every uploaded table so that :meth:`SerialDisplay.reconnect` can re-upload it, and makes the
output safe after any fault: on a :class:`DeviceError` it commands zero output without
waiting (the device's heartbeat watchdog is the backstop) and records the fault in its state.

Errors: :class:`DeviceError` and its subclasses :class:`DeviceDisconnected`,
:class:`FrameError`, :class:`DeviceTimeout` and :class:`DeviceFault` (defined with the link,
importable from here).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.display import messages as m
from experiment.display.framing import MAX_BODY, DeviceError, FrameError
from experiment.display.link import (
    DeviceDisconnected,
    DeviceFault,
    DeviceTimeout,
    Link,
    open_port,
)
from experiment.display.table import DisplayTable
from experiment.errors import InputError

__all__ = [
    "DeviceError",
    "DeviceDisconnected",
    "FrameError",
    "DeviceTimeout",
    "DeviceFault",
    "SerialDisplay",
]


def _expect_ack(reply: m.Message, req: m.Message) -> m.Ack:
    if not isinstance(reply, m.Ack) or reply.request_type != req.TYPE:
        raise FrameError(f"unexpected reply {type(reply).__name__} to {type(req).__name__}")
    if reply.status != m.Status.OK:
        try:
            status = m.Status(reply.status).name
        except ValueError:
            status = f"status {reply.status}"
        raise DeviceFault(f"display refused {type(req).__name__}: {status} (value {reply.value})")
    return reply


#: How a device without telemetry answers TelemetryControl (:meth:`SerialDisplay.try_telemetry`).
_NO_TELEMETRY = frozenset({m.Status.UNKNOWN_TYPE, m.Status.BAD_LENGTH, m.Status.BAD_ARGUMENT})

#: Ranges a device's capabilities must lie in (anything else is a broken or hostile device).
_CAPS_RANGES = {
    "refresh_hz": (1.0, 1e6),
    "dac_bits": (1, 32),
    "travel_um": (1.0, 1e7),
    "max_table": (1, 1 << 24),
    "max_chunk": (1, 1 << 16),
    "slots": (1, 255),
    "deadline_us": (1, 10_000_000),
}


def caps_problem(caps: m.Caps) -> str | None:
    """Why a handshake's capabilities cannot be used (None when they can): every number
    finite and in :data:`_CAPS_RANGES`, the name printable text of at most 64 characters."""
    for name, (lo, hi) in _CAPS_RANGES.items():
        value = getattr(caps, name)
        if not (math.isfinite(value) and lo <= value <= hi):
            return f"implausible {name} {value!r} (expected {lo:g}..{hi:g})"
    if not caps.name.isprintable() or len(caps.name) > 64:
        return f"device name {caps.name[:20]!r} is not printable text"
    return None


def _enum_name(enum: type, value: int) -> str:
    try:
        return enum(value).name.lower()
    except ValueError:
        return f"unknown ({value})"


def _send_table(link: Link, slot: int, table: DisplayTable, per_chunk: int) -> int:
    """BeginUpload, the Chunks, Commit (the device checks count and CRC-32); chunks sent."""
    data, crc = table.to_bytes(), table.crc32
    begin = m.BeginUpload(slot, table.n, table.dx_um, table.um_per_count, crc)
    _expect_ack(link.request(begin), begin)
    chunks = 0
    for off in range(0, table.n, per_chunk):
        cnt = min(per_chunk, table.n - off)
        req = m.Chunk(slot, off, data[2 * off : 2 * (off + cnt)])
        _expect_ack(link.request(req), req)
        chunks += 1
    commit = m.Commit(slot)
    ack = _expect_ack(link.request(commit), commit)
    if ack.value != crc:
        raise FrameError(
            f"upload verification failed: device CRC {ack.value:#010x}, host {crc:#010x}"
        )
    return chunks


def _read_back(link: Link, slot: int, table: DisplayTable, per_chunk: int) -> None:
    """Read the table in ``slot`` back and compare it bit for bit with ``table``."""
    got = bytearray()
    for off in range(0, table.n, per_chunk):
        cnt = min(per_chunk, table.n - off)
        req = m.ReadTable(slot, off, cnt)
        rep = link.request(req)
        if isinstance(rep, m.Ack):
            _expect_ack(rep, req)
        if not isinstance(rep, m.TableData) or rep.offset != off:
            raise FrameError("read-back: unexpected reply")
        got += rep.data
    if bytes(got) != table.to_bytes():
        raise FrameError("read-back differs from the uploaded table")


class SerialDisplay:
    """A display device reached over a serial line, TCP or in-process (``loop://``).

    Parameters
    ----------
    url : str
        ``/dev/ttyACM0``, ``socket://HOST:PORT`` or ``loop://?option=value``.
    timeout : float
        Reply timeout per attempt (s).
    retries : int
        Retransmissions per request.
    heartbeat_ms : int
        The device ramps to zero after this much host silence (0: no heartbeat).
    auto_heartbeat : bool
        Send heartbeats from a background thread every ``heartbeat_ms / 4`` of silence.
    port_timeout : float
        Read timeout of the port (s); bounds every read.
    min_timeout : float
        Shortest retransmission timeout (s).
    port_factory : callable, optional
        Returns an open pyserial-like port instead of opening ``url`` (tests, custom
        transports), as httpx's ``MockTransport`` stands in for the network.
    """

    def __init__(
        self,
        url: str,
        *,
        timeout: float = 0.1,
        retries: int = 8,
        heartbeat_ms: int = 1000,
        auto_heartbeat: bool = True,
        port_timeout: float = 0.02,
        baudrate: int = 115200,
        min_timeout: float = 0.01,
        port_factory: Callable[[], Any] | None = None,
    ) -> None:
        if not (0 < float(timeout) <= 60 and 0 <= int(retries) <= 100):
            raise InputError("display: timeout must be in (0, 60] s and retries in 0..100")
        if not 0 <= int(heartbeat_ms) <= 60000:
            raise InputError("display: heartbeat_ms must be in 0..60000")
        self.url = url
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.heartbeat_ms = int(heartbeat_ms)
        self.auto_heartbeat = bool(auto_heartbeat)
        self.port_timeout = float(port_timeout)
        self.baudrate = int(baudrate)
        self.min_timeout = float(min_timeout)
        self.port_factory = port_factory
        self.link: Link | None = None
        self.caps: m.Caps | None = None
        self._tables: dict[int, DisplayTable] = {}
        self._slot: int | None = None
        self._state = "closed"
        self._hb_thread: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._hb_error: DeviceError | None = None
        self.retries_total = 0

    # -- Display protocol -------------------------------------------------------------
    @property
    def state(self) -> str:
        """``closed``, ``idle``, ``playing`` or ``fault: <reason>``."""
        return self._state

    def open(self) -> dict:
        """Open the port, handshake and return the capabilities."""
        if self.link is not None:
            self._close_port()
        if self.port_factory is not None:
            port = self.port_factory()
        else:
            port = open_port(self.url, timeout=self.port_timeout, baudrate=self.baudrate)
        self.link = Link(
            port, timeout=self.timeout, retries=self.retries, min_timeout=self.min_timeout
        )
        try:
            try:
                port.reset_input_buffer()
            except Exception:  # pragma: no cover - not all ports support it
                pass
            reply = self._hello()
            if not isinstance(reply, m.Caps):
                raise FrameError(f"handshake: unexpected reply {type(reply).__name__}")
            if reply.version != m.PROTOCOL_VERSION:
                raise DeviceFault(
                    f"display speaks protocol {reply.version}, vibrotex {m.PROTOCOL_VERSION}"
                )
            problem = caps_problem(reply)
            if problem:
                raise DeviceFault(f"{self.url}: the display's capabilities are unusable: {problem}")
        except DeviceTimeout as exc:
            self._close_port()
            raise DeviceTimeout(
                f"{self.url}: no answer to the handshake ({exc}); is a vibrotex device or "
                "emulator on this port?"
            ) from None
        except DeviceDisconnected as exc:
            self._close_port()
            raise DeviceDisconnected(
                f"{self.url}: the display closed the connection during the handshake (is "
                f"another host using it?): {exc}"
            ) from None
        except DeviceError:
            self._close_port()
            raise
        self.caps = reply
        self._state = "idle"
        self._start_heartbeat()
        return self.capabilities()

    def _hello(self) -> m.Message:
        """Hello with the extensions this host knows; a version-1 device refuses the longer
        body (BAD_LENGTH), and the plain Hello follows (docs/wire-protocol.md, section 8)."""
        link = self.link
        assert link is not None
        known = 0
        for bit in m.KNOWN_FEATURES:
            known |= bit
        req = m.Hello(m.PROTOCOL_VERSION, self.heartbeat_ms, known)
        reply = self._guard(lambda: link.request(req))
        if (
            isinstance(reply, m.Ack)
            and reply.request_type == m.Hello.TYPE
            and reply.status == m.Status.BAD_LENGTH
        ):
            req = m.Hello(m.PROTOCOL_VERSION, self.heartbeat_ms)
            reply = self._guard(lambda: link.request(req))
        if isinstance(reply, m.Ack):
            _expect_ack(reply, req)
        return reply

    @property
    def features(self) -> int:
        """Feature bits of the extensions the device announced (0 for a version-1 device)."""
        c = self._need_caps()
        return int(c.features or 0)

    def capabilities(self) -> dict:
        """The handshake's capabilities as a JSON-able dict."""
        c = self._need_caps()
        return {
            "url": self.url,
            "protocol": c.version,
            "name": c.name,
            "refresh_hz": c.refresh_hz,
            "dac_bits": c.dac_bits,
            "travel_um": c.travel_um,
            "max_table": c.max_table,
            "max_chunk": c.max_chunk,
            "slots": c.slots,
            "heartbeat_ms": c.heartbeat_ms,
            "deadline_us": c.deadline_us,
            "features": m.feature_names(int(c.features or 0)),
            "signal_rate_hz": c.signal_rate_hz
            if (c.features or 0) & m.FEATURE_TIME_SIGNAL
            else None,
        }

    def upload(self, slot: int, table: DisplayTable, *, readback: bool = False) -> dict:
        """Upload ``table`` into ``slot`` in acknowledged chunks and verify it.

        The device checks the sample count and the CRC-32 of the whole table on Commit;
        with ``readback`` the host also reads the table back and compares it bit for bit.
        """
        c = self._need_caps()
        if not 0 <= slot < c.slots:
            raise InputError(f"display: slot {slot} out of range 0..{c.slots - 1}")
        if table.n > c.max_table:
            raise InputError(
                f"table {table.name!r} has {table.n} samples; the display holds {c.max_table}: "
                "raise the slowest hand velocity or lower the band (the table spacing is "
                "v_min / (8 band))"
            )
        link = self._need_link()
        t0 = time.perf_counter()
        r0, b0 = link.retry_count, link.bytes_sent
        per_chunk = max(1, min(c.max_chunk, (MAX_BODY - 5) // 2))

        def run() -> int:
            chunks = _send_table(link, slot, table, per_chunk)
            if readback:
                _read_back(link, slot, table, per_chunk)
            return chunks

        chunks = self._guard(run)
        self._tables[slot] = table
        seconds = time.perf_counter() - t0
        raw = int(table.meta.get("raw_bytes", table.nbytes))
        retries = link.retry_count - r0
        self.retries_total += retries
        return {
            "slot": slot,
            "samples": table.n,
            "bytes": table.nbytes,
            "raw_bytes": raw,
            "size_ratio": table.nbytes / raw if raw else 1.0,
            "wire_bytes": link.bytes_sent - b0,
            "chunks": chunks,
            "seconds": seconds,
            "retries": retries,
            "crc32": table.crc32,
            "verified": "readback" if readback else "crc32",
        }

    def select(self, slot: int) -> None:
        """Make ``slot`` the table to render."""
        self._simple(m.Select(slot))
        self._slot = slot

    def play(self) -> None:
        """Start rendering the selected table."""
        self._simple(m.Play())
        self._state = "playing"

    def play_signal(self) -> None:
        """Play the selected table by time, once (extension 1); it ends by itself.

        Raises
        ------
        DeviceFault
            The device did not announce the time-signal mode.
        """
        if not self.features & m.FEATURE_TIME_SIGNAL:
            raise DeviceFault(
                f"display {self.url} ({self._need_caps().name}) has no time-signal mode "
                "(wire-protocol extension 1, docs/wire-protocol.md section 8)"
            )
        self._simple(m.PlaySignal())
        self._state = "playing"

    def stop(self, ramp_ms: int = 20) -> None:
        """Ramp the output to zero and go idle."""
        self._simple(m.Stop(int(ramp_ms)))
        if not self._state.startswith("fault"):
            self._state = "idle"

    def heartbeat(self) -> None:
        """Tell the device the host is alive."""
        self._simple(m.Heartbeat())

    def close(self) -> None:
        """Stop the output (best effort) and close the port. Idempotent."""
        self._stop_heartbeat()
        if self.link is not None and not self._state.startswith("fault"):
            try:
                self.link.request(m.Stop(20), timeout=min(self.timeout, 0.1))
            except DeviceError:
                pass
        self._close_port()
        if not self._state.startswith("fault"):
            self._state = "closed"

    # -- extras -------------------------------------------------------------------------
    def ping(self, token: int = 0) -> float:
        """Round trip of one Ping in seconds."""
        link = self._need_link()
        req = m.Ping(token & 0xFFFFFFFF)
        t0 = time.perf_counter()
        ack = self._guard(lambda: _expect_ack(link.request(req), req))
        dt = time.perf_counter() - t0
        if ack.value != req.token:
            raise FrameError(f"ping echoed {ack.value}, expected {req.token}")
        return dt

    def status(self) -> dict:
        """The device's StatusReport as a dict."""
        link = self._need_link()
        rep = self._guard(lambda: link.request(m.GetStatus()))
        if not isinstance(rep, m.StatusReport):
            raise FrameError(f"unexpected reply {type(rep).__name__} to GetStatus")
        return {
            "state": _enum_name(m.State, rep.state),
            "slot": None if rep.slot == 255 else rep.slot,
            "fault": _enum_name(m.Fault, rep.fault),
            "position_um": rep.position_nm / 1000.0,
            "uptime_s": rep.uptime_us / 1e6,
            "refreshes": rep.refreshes,
            "missed_deadlines": rep.missed,
            "bad_frames": rep.bad_frames,
            "output": rep.output,
        }

    def set_telemetry(self, decimation: int) -> None:
        """Stream one record every ``decimation`` refreshes (0: off)."""
        self._simple(m.TelemetryControl(int(decimation)))

    def try_telemetry(self, decimation: int) -> bool:
        """:meth:`set_telemetry`, or False when the device does not stream telemetry: it
        refuses the request as a type, length or argument it does not know (a device of
        the protocol's first version without telemetry). Such a refusal is not a fault;
        any other refusal, a fault or a lost link raises as :meth:`set_telemetry` does."""
        link = self._need_link()
        self._raise_fault_reports()
        req = m.TelemetryControl(int(decimation))
        reply = self._guard(lambda: link.request(req))
        if (
            isinstance(reply, m.Ack)
            and reply.request_type == req.TYPE
            and reply.status in _NO_TELEMETRY
        ):
            return False
        self._guard(lambda: _expect_ack(reply, req))
        self._raise_fault_reports()
        return True

    def drop_telemetry(self) -> None:
        """Forget the telemetry records received so far (never waits, never fails)."""
        link = self.link
        if link is not None:
            link.drop_telemetry()

    def take_telemetry(self) -> NDArray:
        """The telemetry records received so far, and forget them (none when the port is
        closed). Never waits and never fails: records arrive while the link reads replies."""
        link = self.link
        return link.take_telemetry() if link is not None else np.zeros(0, m.TELEMETRY_DTYPE)

    def collect_telemetry(
        self, n: int, *, max_seconds: float = 10.0, idle_seconds: float | None = None
    ) -> NDArray:
        """Gather at least ``n`` telemetry records, or what arrives in ``max_seconds``, or
        until none has arrived for ``idle_seconds`` (None: no such limit)."""
        link = self._need_link()
        parts, got = [], 0
        now = time.monotonic()
        end, last = now + max_seconds, now
        while got < n and now < end:
            self._guard(lambda: link.pump(0.02))
            self._raise_fault_reports()
            rec = link.take_telemetry()
            now = time.monotonic()
            if rec.size:
                parts.append(rec)
                got += rec.size
                last = now
            elif idle_seconds is not None and now - last > idle_seconds:
                break
        return np.concatenate(parts) if parts else np.zeros(0, m.TELEMETRY_DTYPE)

    def clear_fault(self) -> None:
        """Acknowledge a device fault and return to idle."""
        self._simple(m.ClearFault())
        self._state = "idle"

    def reconnect(self) -> dict:
        """Reopen the port, handshake again, re-upload every table and reselect the slot."""
        self._stop_heartbeat()
        self._close_port()
        self._hb_error = None
        caps = self.open()
        for slot, table in sorted(self._tables.items()):
            self.upload(slot, table)
        if self._slot is not None:
            self.select(self._slot)
        return caps

    @property
    def retries_count(self) -> int:
        """Retransmissions on the current connection."""
        return self.link.retry_count if self.link else 0

    # -- internals ----------------------------------------------------------------------
    def _need_link(self) -> Link:
        if self._hb_error is not None:
            err, self._hb_error = self._hb_error, None
            raise err
        if self.link is None:
            raise DeviceError(f"display {self.url} is not open (state: {self._state})")
        return self.link

    def _need_caps(self) -> m.Caps:
        self._need_link()
        assert self.caps is not None
        return self.caps

    def _simple(self, req: m.Message) -> None:
        link = self._need_link()
        self._raise_fault_reports()
        self._guard(lambda: _expect_ack(link.request(req), req))
        self._raise_fault_reports()

    def _raise_fault_reports(self) -> None:
        link = self.link
        if link is not None and link.faults:
            rep = link.faults.popleft()
            try:
                name = m.Fault(rep.fault).name.lower()
            except ValueError:
                name = f"fault {rep.fault}"
            self._state = f"fault: device {name}"
            raise DeviceFault(f"display reported a fault: {name} (output ramped to zero)")

    def _guard(self, fn):
        """Run ``fn``; on a DeviceError make the output safe and record the fault."""
        try:
            return fn()
        except DeviceError as exc:
            self._state = f"fault: {exc}"
            self._make_safe(exc)
            raise

    def _make_safe(self, exc: DeviceError) -> None:
        """Command zero output without waiting (the device's heartbeat is the backstop)."""
        link = self.link
        if link is None:
            return
        if isinstance(exc, DeviceDisconnected):
            self._close_port()
            return
        try:
            link.send_nowait(m.Stop(0))
        except DeviceError:
            self._close_port()

    def _close_port(self) -> None:
        link, self.link = self.link, None
        if link is not None:
            try:
                link.port.close()
            except Exception:  # pragma: no cover - closing a dead port
                pass

    def _start_heartbeat(self) -> None:
        if not (self.auto_heartbeat and self.heartbeat_ms):
            return
        self._hb_stop = threading.Event()
        period = self.heartbeat_ms / 4000.0
        link = self.link

        def run() -> None:
            while not self._hb_stop.wait(period / 2):
                if link is None or self.link is not link:
                    return
                if time.monotonic() - link.last_tx < period:
                    continue
                try:
                    rep = link.request(m.Heartbeat())
                    _expect_ack(rep, m.Heartbeat())
                except DeviceError as exc:
                    self._hb_error = exc
                    self._state = f"fault: {exc}"
                    return

        self._hb_thread = threading.Thread(target=run, name="vibrotex-heartbeat", daemon=True)
        self._hb_thread.start()

    def _stop_heartbeat(self) -> None:
        self._hb_stop.set()
        th, self._hb_thread = self._hb_thread, None
        if th is not None and th is not threading.current_thread():
            th.join(timeout=2.0)

    def __enter__(self) -> SerialDisplay:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
