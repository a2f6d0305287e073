"""The link layer of the display driver: requests and replies over a pyserial port.

:class:`Link` sends one request at a time and waits for its reply: sequence numbers,
per-attempt timeouts that adapt to the round trip, retries (immediately on a NAK or garbled
reply, otherwise after the timeout), and collection of unsolicited telemetry and fault
reports. :func:`open_port` opens the port named by a URL: ``serial.serial_for_url``
(``/dev/ttyACM0``, ``socket://HOST:PORT``), or
:class:`experiment.display.emulator.LoopPort` for ``loop://?option=value``. Bytes on the wire:
:mod:`experiment.display.framing` and :mod:`experiment.display.messages`. The device API on
top is :class:`experiment.display.serial_link.SerialDisplay`.

Errors: :class:`DeviceDisconnected` (the port failed), :class:`DeviceTimeout` (no reply after
every retry), :class:`FrameError` (only garbled replies or NAKs) and :class:`DeviceFault` (the
device refused a request or reported a fault), all :class:`DeviceError`. No request blocks for
longer than ``(2 retries + 1) * timeout`` plus one port timeout (1.7 s with the driver's
defaults; 0.65 s for a device that has gone silent).
"""

from __future__ import annotations

import select
import threading
import time
import urllib.parse
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.display import messages as m
from experiment.display.framing import (
    DeviceError,
    Frame,
    FrameDecoder,
    FrameError,
    Garbled,
    encode_frame,
)
from experiment.errors import InputError

__all__ = [
    "DeviceError",
    "DeviceDisconnected",
    "FrameError",
    "DeviceTimeout",
    "DeviceFault",
    "Link",
    "open_port",
]


class DeviceDisconnected(DeviceError):
    """The port went away (cable pulled, socket closed, device reset) or cannot be opened."""


class DeviceTimeout(DeviceError):
    """The device did not answer within the timeout, after every retry."""


class DeviceFault(DeviceError):
    """The device refused a request or reported a fault (heartbeat, travel ...)."""


_REPLY_TYPES = {m.Ack.TYPE, m.Caps.TYPE, m.StatusReport.TYPE, m.TableData.TYPE}
#: Unsolicited frames kept until taken: telemetry records and frames (each frame's array
#: costs about 100 bytes beside its records' 13 each), and fault reports (the newest; the
#: host raises one at its next request, and a flood needs no more to end the session).
_MAX_TELEMETRY = 1_000_000
_MAX_TELEMETRY_FRAMES = 10_000
_MAX_FAULTS = 64

_EMULATOR_OPTIONS: dict[str, Callable[[str], Any]] = {
    "refresh_hz": float,
    "deadline_us": int,
    "max_table": int,
    "max_chunk": int,
    "slots": int,
    "drop_rate": float,
    "corrupt_rate": float,
    "stall_ms": float,
    "stall_after_s": float,
    "disconnect_after_s": float,
    "seed": int,
    "speed_mm_s": float,
    "speed_sd": float,
    "stroke_mm": float,
    "tick_ms": float,
    "time_signal": lambda v: bool(int(v)),
    "trajectory": str,  # a t_s,x_mm CSV (emulator.hands.load_trajectory): e.g. a constant speed
}


def _loop_config(url: str):
    """EmulatorConfig from the query of a ``loop://?key=value`` URL."""
    from experiment.display.emulator import EmulatorConfig

    query = urllib.parse.urlsplit(url).query
    kwargs: dict[str, Any] = {}
    for key, values in urllib.parse.parse_qs(query, keep_blank_values=True).items():
        if key not in _EMULATOR_OPTIONS:
            known = ", ".join(sorted(_EMULATOR_OPTIONS))
            raise InputError(f"{url}: unknown loop:// option {key!r} (known: {known})")
        try:
            kwargs[key] = _EMULATOR_OPTIONS[key](values[-1])
        except ValueError:
            raise InputError(f"{url}: option {key}={values[-1]!r} is not a number") from None
    return EmulatorConfig(**kwargs)


def open_port(url: str, *, timeout: float = 0.02, baudrate: int = 115200):
    """Open the port named by ``url`` with a read timeout; raise DeviceDisconnected."""
    if url.lower().startswith("loop://"):
        from experiment.display.emulator import LoopPort

        return LoopPort(_loop_config(url), timeout=timeout)
    import serial

    # pyserial's RFC 2217 client has no write timeout (it raises NotImplementedError)
    write_timeout = None if url.lower().startswith("rfc2217://") else 1.0
    try:
        port = serial.serial_for_url(
            url, timeout=timeout, write_timeout=write_timeout, baudrate=baudrate
        )
    except (serial.SerialException, OSError, ValueError, NotImplementedError) as exc:
        raise DeviceDisconnected(f"cannot open display {url}: {exc}") from exc
    sock = getattr(port, "_socket", None)
    if sock is not None:  # socket://: send small frames at once
        import socket

        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError:  # pragma: no cover
            pass
    return port


class Link:
    """Request/reply over a port, with sequence numbers, timeouts and retries.

    Parameters
    ----------
    port
        An open pyserial-like port (its ``timeout`` should be short, e.g. 20 ms).
    timeout : float
        Longest wait for a reply per attempt (s).
    retries : int
        Retransmissions after the first attempt.
    min_timeout : float
        Shortest retransmission timeout (s).

    Notes
    -----
    The retransmission timeout adapts to the measured round trip as in TCP (RFC 6298):
    ``RTO = SRTT + 4 RTTVAR``, clamped to ``[min_timeout, timeout]`` and doubled after each
    silent attempt (Karn's rule: retried requests do not update the estimate). A NAK or a
    garbled frame triggers a retransmission at once; those have their own budget of
    ``retries``, so garbled telemetry cannot use up the attempts that wait for a reply.
    A request gives up after ``retries + 1`` silent attempts.
    """

    def __init__(
        self, port, *, timeout: float = 0.1, retries: int = 8, min_timeout: float = 0.01
    ) -> None:
        self.port = port
        self.timeout = timeout
        self.retries = retries
        self.min_timeout = min(min_timeout, timeout)
        self.srtt: float | None = None
        self.rttvar = 0.0
        self.decoder = FrameDecoder()
        self.lock = threading.RLock()
        self._seq = 0
        self.retry_count = 0
        self.garbled = 0
        self.naks = 0
        self.bytes_sent = 0
        self.telemetry: deque[NDArray] = deque()
        self.telemetry_records = 0
        self.faults: deque[m.FaultReport] = deque(maxlen=_MAX_FAULTS)
        self.last_tx = 0.0

    # -- raw I/O ---------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except Exception as exc:  # serial.SerialException, OSError, socket errors
            raise DeviceDisconnected(f"display write failed: {exc}") from exc
        self.bytes_sent += len(data)
        self.last_tx = time.monotonic()

    def _read(self) -> bytes:
        """What has arrived (waiting at most the port's timeout for the first byte)."""
        sock = getattr(self.port, "_socket", None)
        try:
            if sock is not None:
                # pyserial's socket:// reports in_waiting as 0 or 1 only, so its read() would
                # go byte by byte; its socket is non-blocking: receive everything at once
                ready, _, _ = select.select([sock], [], [], self.port.timeout)
                if not ready:
                    return b""
                data = sock.recv(65536)
                if not data:
                    raise DeviceDisconnected("display read failed: socket disconnected")
                return data
            waiting = self.port.in_waiting
            return self.port.read(max(1, min(int(waiting), 65536)))
        except DeviceDisconnected:
            raise
        except BlockingIOError:
            return b""
        except Exception as exc:
            raise DeviceDisconnected(f"display read failed: {exc}") from exc

    def _dispatch_async(self, fr: Frame) -> None:
        try:
            msg = m.decode_message(fr.type, fr.body)
        except FrameError:
            self.garbled += 1
            return
        if isinstance(msg, m.Telemetry):
            if not msg.records.size:
                return  # nothing to keep (a flood of empty frames must not fill the memory)
            self.telemetry.append(msg.records)
            self.telemetry_records += msg.records.size
            while self.telemetry and (
                self.telemetry_records > _MAX_TELEMETRY
                or len(self.telemetry) > _MAX_TELEMETRY_FRAMES
            ):
                self.telemetry_records -= self.telemetry.popleft().size
        elif isinstance(msg, m.FaultReport):
            self.faults.append(msg)

    def pump(self, seconds: float = 0.0) -> None:
        """Read and dispatch whatever arrives for ``seconds`` (at least one read)."""
        end = time.monotonic() + seconds
        with self.lock:
            while True:
                for item in self.decoder.feed(self._read()):
                    if isinstance(item, Frame) and item.type not in _REPLY_TYPES:
                        self._dispatch_async(item)
                    elif isinstance(item, Garbled):
                        self.garbled += 1
                if time.monotonic() >= end:
                    return

    def send_nowait(self, msg: m.Message) -> None:
        """Send a request without waiting for its reply (best-effort safety commands)."""
        with self.lock:
            self._seq = (self._seq + 1) & 0xFF
            self._write(encode_frame(self._seq, msg.TYPE, msg.encode()))

    def request(self, msg: m.Message, *, timeout: float | None = None) -> m.Message:
        """Send ``msg`` and return the device's reply (same sequence number).

        Raises
        ------
        DeviceTimeout
            No reply after every retry.
        FrameError
            Only garbled replies or NAKs after every retry.
        DeviceDisconnected
            The port failed.
        """
        cap = self.timeout if timeout is None else timeout
        with self.lock:
            rto = cap if self.srtt is None else self.srtt + 4.0 * self.rttvar
            per_try = min(cap, max(self.min_timeout, rto))
            self._seq = (self._seq + 1) & 0xFF
            seq = self._seq
            frame = encode_frame(seq, msg.TYPE, msg.encode())
            last_problem = "timeout"  # or the last garbled frame / NAK seen
            t_start, r0 = time.monotonic(), self.retry_count
            timeouts = 0  # attempts that ended in silence
            fast_left = self.retries  # immediate retransmissions left (NAK, garbled reply)
            first = True
            while True:
                if not first:
                    self.retry_count += 1
                self._write(frame)
                sent = time.monotonic()
                reply, problem = self._await_reply(seq, sent + per_try, fast_left > 0)
                if reply is not None:
                    if first:  # Karn's rule: only unambiguous round trips count
                        self._update_rtt(time.monotonic() - sent)
                    return reply
                first = False
                if problem is not None:
                    last_problem = problem
                    if fast_left > 0:
                        fast_left -= 1
                        continue
                timeouts += 1
                if timeouts > self.retries:
                    break
                per_try = min(cap, 2.0 * per_try)
            raise self._gave_up(msg, self.retry_count - r0 + 1, t_start, last_problem)

    def _await_reply(
        self, seq: int, deadline: float, resend_on_problem: bool
    ) -> tuple[m.Message | None, str | None]:
        """Read until the reply to ``seq`` arrives or ``deadline`` passes.

        Returns the reply (or None) and the last problem seen in this attempt (a garbled frame,
        a NAK, an undecodable reply). With ``resend_on_problem`` the wait ends after the read
        that brought a problem, so that the caller retransmits at once.
        """
        problem = None
        while time.monotonic() < deadline:
            for item in self.decoder.feed(self._read()):
                bad = None
                if isinstance(item, Garbled):
                    self.garbled += 1
                    bad = f"garbled reply ({item.reason})"
                elif item.type == m.Nak.TYPE:
                    self.naks += 1
                    bad = "device received a garbled frame (NAK)"
                elif item.type in _REPLY_TYPES:
                    if item.seq != seq:
                        continue  # the reply to an earlier attempt or request
                    try:
                        return m.decode_message(item.type, item.body), problem
                    except FrameError as exc:
                        bad = str(exc)
                else:
                    self._dispatch_async(item)
                if bad is not None:
                    problem = bad
            if problem is not None and resend_on_problem:
                break
        return None, problem

    @staticmethod
    def _gave_up(msg: m.Message, sends: int, t_start: float, problem: str) -> DeviceError:
        """The error of a request that got no valid reply after ``sends`` transmissions."""
        name = type(msg).__name__
        took = (time.monotonic() - t_start) * 1000.0
        if problem == "timeout":
            return DeviceTimeout(
                f"display did not answer {name} ({sends} transmissions in {took:.0f} ms)"
            )
        return FrameError(
            f"{name} got no valid reply ({sends} transmissions in {took:.0f} ms): {problem}"
        )

    def _update_rtt(self, r: float) -> None:
        """RFC 6298 smoothed round-trip estimate."""
        if self.srtt is None:
            self.srtt, self.rttvar = r, r / 2.0
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - r)
            self.srtt = 0.875 * self.srtt + 0.125 * r

    def drop_telemetry(self) -> None:
        """Forget the telemetry records received so far (no copy of them is made)."""
        with self.lock:
            self.telemetry.clear()
            self.telemetry_records = 0

    def take_telemetry(self) -> NDArray:
        """All telemetry records received so far (and forget them)."""
        with self.lock:
            parts = list(self.telemetry)
            self.telemetry.clear()
            self.telemetry_records = 0
        return np.concatenate(parts) if parts else np.zeros(0, m.TELEMETRY_DTYPE)
