"""The emulated device's logic, with time passed in: it decodes frames, answers requests,
stores tables, renders by position (or, in the time-signal mode of extension 1, by time),
streams telemetry, watches the heartbeat and injects faults (drops and corruption, seeded).

Rendering is batched: every :meth:`EmulatorCore.tick` computes, with numpy, all refreshes due
since the last one. The core models a device whose DAC plays each refresh a fixed
``deadline_us`` after its position sample (an output FIFO); a refresh computed later than
that is *late*: it is counted as a missed deadline and reported with its real latency. The
transports (:mod:`experiment.display.emulator.transports`) advance it by real time through
one step loop (:mod:`experiment.display.emulator.steps`).
"""

from __future__ import annotations

import base64
import math
import zlib
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from experiment.display import messages as m
from experiment.display.emulator.config import EmulatorConfig
from experiment.display.emulator.hands import ScriptedHand, StrokeHand, load_trajectory
from experiment.display.emulator.recorder import Recorder
from experiment.display.emulator.tables import PendingUpload, StoredTable
from experiment.display.framing import Frame, FrameDecoder, FrameError, encode_frame

__all__ = ["EmulatorCore", "MAX_BATCH", "TELEMETRY_PER_FRAME"]

#: At most this many refreshes are rendered per tick (a long stall is counted, not rendered).
MAX_BATCH = 30000
#: Records per telemetry frame (13 bytes each, well under the frame limit).
TELEMETRY_PER_FRAME = 64


class EmulatorCore:
    """Device logic of the emulator, driven by explicit calls and explicit times.

    Call :meth:`receive` with bytes from the host and :meth:`tick` with the current time;
    take bytes for the host from :meth:`take_output`. Times are seconds on any monotonic
    clock (the first call fixes the device's time zero).
    """

    def __init__(
        self,
        config: EmulatorConfig | None = None,
        *,
        hand: StrokeHand | ScriptedHand | None = None,
        recorder: Recorder | None = None,
    ) -> None:
        self.cfg = config or EmulatorConfig()
        c = self.cfg
        if hand is None:
            if c.trajectory:
                hand = load_trajectory(c.trajectory)
            else:
                hand = StrokeHand(c.speed_mm_s, c.speed_sd, c.stroke_mm, c.travel_um, c.seed)
        self.hand = hand
        self.recorder = recorder
        self._fault_rng = np.random.default_rng([c.seed, 2])
        self._decoder = FrameDecoder()
        self._out = bytearray()
        self._t0: float | None = None
        self.tables: dict[int, StoredTable] = {}
        self._pending: dict[int, PendingUpload] = {}
        self.state = m.State.IDLE
        self.fault = m.Fault.NONE
        self.slot: int | None = None
        self.signal_k0: int | None = None  # first refresh of a time signal; None: by position
        self.heartbeat_ms = 0
        self.decimation = 0
        self._last_rx = 0.0
        self._next_k = 0
        self._ramp_start: float | None = None
        self._ramp_s = 0.02
        self._ramp_from = 1.0
        self._ramp_to_fault = m.Fault.NONE
        self._last_reply: tuple[bytes, bytes] | None = None
        self._dev_seq = 0
        self.refreshes = 0
        self.missed = 0
        self.bad_frames = 0
        self.dropped_rx = 0
        self.dropped_tx = 0
        self.corrupted_rx = 0
        self.corrupted_tx = 0
        self.last_output = 0
        self.rendered_total = 0

    # -- clock ------------------------------------------------------------------------
    def _t(self, now: float) -> float:
        if self._t0 is None:
            self._t0 = now
            self._last_rx = 0.0
        return now - self._t0

    @property
    def active(self) -> bool:
        """Whether the device renders or streams (the transport then ticks fast)."""
        return self.state in (m.State.PLAYING, m.State.STOPPING) or self.decimation > 0

    # -- fault injection ----------------------------------------------------------------
    def _inject(self, data: bytes, direction: str) -> bytes | None:
        """Apply seeded drop/corrupt to one encoded frame; None when dropped."""
        c = self.cfg
        if c.drop_rate and self._fault_rng.random() < c.drop_rate:
            if direction == "rx":
                self.dropped_rx += 1
            else:
                self.dropped_tx += 1
            return None
        if c.corrupt_rate and self._fault_rng.random() < c.corrupt_rate and len(data) > 1:
            buf = bytearray(data)
            i = int(self._fault_rng.integers(0, len(buf) - 1))  # never the delimiter
            buf[i] ^= 1 << int(self._fault_rng.integers(0, 8))
            if buf[i] == 0:
                buf[i] = 0x55
            if direction == "rx":
                self.corrupted_rx += 1
            else:
                self.corrupted_tx += 1
            return bytes(buf)
        return data

    def _send(self, seq: int, msg: m.Message) -> bytes:
        frame = encode_frame(seq, msg.TYPE, msg.encode())
        self._emit(frame)
        return frame

    def _emit(self, frame: bytes) -> None:
        out = self._inject(frame, "tx")
        if out is not None:
            self._out += out

    def _send_async(self, msg: m.Message) -> None:
        self._dev_seq = (self._dev_seq + 1) & 0xFF
        self._send(self._dev_seq, msg)

    def take_output(self) -> bytes:
        """Bytes for the host produced since the last call."""
        data = bytes(self._out)
        self._out.clear()
        return data

    # -- input --------------------------------------------------------------------------
    def receive(self, data: bytes, now: float) -> None:
        """Feed bytes from the host (fault injection applies per frame)."""
        t = self._t(now)
        self.tick(now)
        # split into frames first so that faults hit whole frames, as on a noisy line
        parts = data.split(b"\x00")
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            chunk: bytes | None = part if last else part + b"\x00"
            if not chunk:
                continue
            if not last and part:
                chunk = self._inject(chunk, "rx")
                if chunk is None:
                    continue
            for item in self._decoder.feed(chunk):
                if isinstance(item, Frame):
                    self._last_rx = t
                    self._handle(item, t)
                else:
                    self.bad_frames += 1
                    self._send_async(m.Nak(m.NakReason.BAD_FRAME))

    def link_lost(self, now: float) -> None:
        """The host went away: ramp the output to zero (fault LINK_LOST if playing)."""
        t = self._t(now)
        self.tick(now)
        self._decoder.reset()
        if self.state == m.State.PLAYING:
            self._start_ramp(t, 0.02, m.Fault.LINK_LOST)
        self.decimation = 0

    def _reply(self, seq: int, msg: m.Message, key: bytes) -> None:
        frame = self._send(seq, msg)
        self._last_reply = (key, frame)

    def _handle(self, fr: Frame, t: float) -> None:
        key = bytes((fr.seq, fr.type)) + fr.body
        if fr.type != m.Hello.TYPE and self._last_reply is not None and self._last_reply[0] == key:
            self._emit(self._last_reply[1])  # a retry: answer again, do not act twice
            return
        if fr.type >= 0x80:  # a device message is not a request, whatever its body
            self._reply(fr.seq, m.Ack(fr.type, m.Status.UNKNOWN_TYPE, 0), key)
            return
        try:
            req = m.decode_message(fr.type, fr.body)
        except FrameError:
            status = (
                m.Status.UNKNOWN_TYPE if fr.type not in m.MESSAGE_TYPES else m.Status.BAD_LENGTH
            )
            self._reply(fr.seq, m.Ack(fr.type, status, 0), key)
            return
        self._reply(fr.seq, self._execute(req, t), key)

    def _ack(self, req: m.Message, status: int = m.Status.OK, value: int = 0) -> m.Ack:
        return m.Ack(req.TYPE, int(status), int(value) & 0xFFFFFFFF)

    def _execute(self, req: m.Message, t: float) -> m.Message:
        """Act on one decoded request at device time ``t``; return the reply."""
        handler = self._HANDLERS.get(type(req))
        if handler is None:  # pragma: no cover - every request type has a handler
            return self._ack(req, m.Status.UNKNOWN_TYPE)
        return handler(self, req, t)

    # -- requests: session ----------------------------------------------------------------
    def _on_hello(self, req: m.Hello, t: float) -> m.Message:
        """Handshake: a new session; the output ramps down and pending uploads are dropped."""
        c = self.cfg
        if req.extensions is not None and not c.time_signal:  # a version-1 device
            return self._ack(req, m.Status.BAD_LENGTH)
        if req.version != m.PROTOCOL_VERSION:
            return self._ack(req, m.Status.BAD_VERSION, m.PROTOCOL_VERSION)
        self.heartbeat_ms = int(req.heartbeat_ms)
        if self.state in (m.State.PLAYING, m.State.STOPPING):
            self._start_ramp(t, 0.02, m.Fault.NONE)
        elif self.state == m.State.FAULT:
            self.state = m.State.IDLE
        self.fault = m.Fault.NONE
        self.decimation = 0
        self._pending.clear()
        return m.Caps(
            m.PROTOCOL_VERSION,
            c.refresh_hz,
            c.dac_bits,
            c.travel_um,
            c.max_table,
            c.max_chunk,
            c.slots,
            self.heartbeat_ms,
            c.deadline_us,
            c.name,
            None if req.extensions is None else req.extensions & m.FEATURE_TIME_SIGNAL,
            int(c.refresh_hz) if req.extensions is not None else 0,
        )

    def _on_ping(self, req: m.Ping, t: float) -> m.Message:
        return self._ack(req, m.Status.OK, req.token)

    def _on_heartbeat(self, req: m.Heartbeat, t: float) -> m.Message:
        return self._ack(req)

    def _on_get_status(self, req: m.GetStatus, t: float) -> m.Message:
        return self.status(t)

    # -- requests: tables -----------------------------------------------------------------
    def _on_begin_upload(self, req: m.BeginUpload, t: float) -> m.Message:
        c = self.cfg
        if req.slot >= c.slots:
            return self._ack(req, m.Status.BAD_SLOT)
        if not 1 <= req.n_samples <= c.max_table:
            return self._ack(req, m.Status.TOO_LARGE, c.max_table)
        ok = all(math.isfinite(v) and v > 0 for v in (req.dx_um, req.um_per_count))
        if not ok:
            return self._ack(req, m.Status.BAD_ARGUMENT)
        self._pending[req.slot] = PendingUpload(
            req.n_samples,
            req.dx_um,
            req.um_per_count,
            req.crc32,
            np.zeros(req.n_samples, np.int16),
            np.zeros(req.n_samples, bool),
        )
        return self._ack(req)

    def _on_chunk(self, req: m.Chunk, t: float) -> m.Message:
        p = self._pending.get(req.slot)
        if p is None:
            return self._ack(req, m.Status.BAD_STATE)
        if req.count > self.cfg.max_chunk or req.offset + req.count > p.n:
            return self._ack(req, m.Status.BAD_LENGTH)
        p.data[req.offset : req.offset + req.count] = np.frombuffer(req.data, "<i2")
        p.filled[req.offset : req.offset + req.count] = True
        return self._ack(req, m.Status.OK, req.offset + req.count)

    def _on_commit(self, req: m.Commit, t: float) -> m.Message:
        """Store a complete upload whose CRC-32 matches the one announced."""
        p = self._pending.pop(req.slot, None)
        if p is None:
            return self._ack(req, m.Status.BAD_STATE)
        if not p.filled.all():
            return self._ack(req, m.Status.BAD_LENGTH, int(p.filled.sum()))
        data = p.data.astype("<i2").tobytes()
        crc = zlib.crc32(data) & 0xFFFFFFFF
        if crc != p.crc32:
            return self._ack(req, m.Status.CRC_MISMATCH, crc)
        self.tables[req.slot] = StoredTable(p.data, p.dx_um, p.um_per_count, crc)
        if self.recorder:
            self.recorder.event(
                "table",
                slot=req.slot,
                n=p.n,
                dx_um=p.dx_um,
                um_per_count=p.um_per_count,
                crc32=crc,
                data_b64=base64.b64encode(data).decode(),
            )
        return self._ack(req, m.Status.OK, crc)

    def _on_read_table(self, req: m.ReadTable, t: float) -> m.Message:
        tab = self.tables.get(req.slot)
        if tab is None:
            return self._ack(req, m.Status.NO_TABLE)
        if req.count > self.cfg.max_chunk or req.offset + req.count > tab.data.size:
            return self._ack(req, m.Status.BAD_LENGTH)
        seg = tab.data[req.offset : req.offset + req.count].astype("<i2").tobytes()
        return m.TableData(req.slot, req.offset, seg)

    # -- requests: output -----------------------------------------------------------------
    def _on_select(self, req: m.Select, t: float) -> m.Message:
        if req.slot not in self.tables:
            return self._ack(req, m.Status.NO_TABLE)
        self.slot = req.slot
        return self._ack(req)

    def _on_play(self, req: m.Play, t: float) -> m.Message:
        if self.state == m.State.FAULT:
            return self._ack(req, m.Status.FAULT_ACTIVE, self.fault)
        if self.slot is None or self.slot not in self.tables:
            return self._ack(req, m.Status.NO_TABLE)
        self.state = m.State.PLAYING
        self._ramp_start = None
        self.signal_k0 = None
        return self._ack(req)

    def _on_play_signal(self, req: m.PlaySignal, t: float) -> m.Message:
        """Extension 1: play the selected table by time from the next refresh, once."""
        if not self.cfg.time_signal:
            return self._ack(req, m.Status.UNKNOWN_TYPE)
        if self.state == m.State.FAULT:
            return self._ack(req, m.Status.FAULT_ACTIVE, self.fault)
        if self.slot is None or self.slot not in self.tables:
            return self._ack(req, m.Status.NO_TABLE)
        self.state = m.State.PLAYING
        self._ramp_start = None
        self.signal_k0 = self._next_k
        return self._ack(req)

    def _on_stop(self, req: m.Stop, t: float) -> m.Message:
        if self.state == m.State.PLAYING:
            self._start_ramp(t, req.ramp_ms / 1000.0, m.Fault.NONE)
        return self._ack(req)

    def _on_telemetry_control(self, req: m.TelemetryControl, t: float) -> m.Message:
        self.decimation = int(req.decimation)
        return self._ack(req)

    def _on_clear_fault(self, req: m.ClearFault, t: float) -> m.Message:
        if self.state == m.State.FAULT:
            self.state = m.State.IDLE
        self.fault = m.Fault.NONE
        return self._ack(req)

    _HANDLERS: dict[type, Callable[..., m.Message]] = {
        m.Hello: _on_hello,
        m.Ping: _on_ping,
        m.Heartbeat: _on_heartbeat,
        m.GetStatus: _on_get_status,
        m.BeginUpload: _on_begin_upload,
        m.Chunk: _on_chunk,
        m.Commit: _on_commit,
        m.ReadTable: _on_read_table,
        m.Select: _on_select,
        m.Play: _on_play,
        m.PlaySignal: _on_play_signal,
        m.Stop: _on_stop,
        m.TelemetryControl: _on_telemetry_control,
        m.ClearFault: _on_clear_fault,
    }

    def status(self, t: float) -> m.StatusReport:
        """The device's status at device time ``t``."""
        pos = float(self.hand.position_um(np.array([t]))[0])
        return m.StatusReport(
            int(self.state),
            255 if self.slot is None else self.slot,
            int(self.fault),
            int(round(pos * 1000.0)),
            int(t * 1e6),
            self.refreshes,
            self.missed,
            self.bad_frames,
            int(self.last_output),
        )

    def _start_ramp(self, t: float, ramp_s: float, fault: m.Fault) -> None:
        if self.state not in (m.State.PLAYING, m.State.STOPPING):
            if fault != m.Fault.NONE:
                self.state, self.fault = m.State.FAULT, fault
            return
        if self.state == m.State.STOPPING and self._ramp_start is not None:
            current = self._gain(np.array([t]))[0]
        else:
            current = 1.0
        self.state = m.State.STOPPING
        self._ramp_start, self._ramp_from = t, float(current)
        self._ramp_s = max(ramp_s, 1.0 / self.cfg.refresh_hz)
        self._ramp_to_fault = fault
        if fault != m.Fault.NONE:
            self.fault = fault
            self._send_async(m.FaultReport(int(fault), fault.name.lower()))
            if self.recorder:
                self.recorder.event("fault", fault=fault.name.lower(), t=t)

    def _gain(self, tk: NDArray[np.float64]) -> NDArray[np.float64]:
        if self._ramp_start is None:
            return np.ones_like(tk)
        g = self._ramp_from * (1.0 - (tk - self._ramp_start) / self._ramp_s)
        return np.where(tk < self._ramp_start, 1.0, np.clip(g, 0.0, 1.0))

    # -- rendering ----------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """Render every refresh due up to ``now``, stream telemetry, watch the heartbeat."""
        t = self._t(now)
        self._watch_heartbeat(t)
        ks = self._due_refreshes(t)
        if ks is None:
            return
        tk = np.multiply(ks, 1.0 / self.cfg.refresh_hz, dtype=np.float64)
        x = self.hand.position_um(tk)
        rendering = self.state in (m.State.PLAYING, m.State.STOPPING)
        out = self._render(tk, x, rendering, ks)
        late = (t - tk) > self.cfg.deadline_us / 1e6
        self._account(ks, x, out, late, rendering)
        if self.decimation:
            self._stream_telemetry(t, ks, tk, x, out, late & rendering)
        self._finish_ramp(tk)
        self._finish_signal(ks)

    def _watch_heartbeat(self, t: float) -> None:
        """Ramp down (fault HEARTBEAT) when the host has been silent for ``heartbeat_ms``."""
        if (
            self.heartbeat_ms
            and self.state == m.State.PLAYING
            and t - self._last_rx > self.heartbeat_ms / 1000.0
        ):
            self._start_ramp(self._last_rx + self.heartbeat_ms / 1000.0, 0.02, m.Fault.HEARTBEAT)

    def _due_refreshes(self, t: float) -> NDArray[np.int64] | None:
        """Indices k of the refreshes due by device time ``t`` (k / refresh_hz <= t), if any.

        An inactive device only moves its clock on; after a stall of more than
        :data:`MAX_BATCH` refreshes the older ones are counted (as missed) but not rendered.
        """
        k_end = int(math.floor(t * self.cfg.refresh_hz))
        if k_end < self._next_k:
            return None
        if not self.active:
            self._next_k = k_end + 1
            return None
        first = self._next_k
        if k_end - first + 1 > MAX_BATCH:  # a long stall: count it, render the tail only
            skipped = k_end - first + 1 - MAX_BATCH
            self.missed += skipped
            self.refreshes += skipped
            first = k_end + 1 - MAX_BATCH
        self._next_k = k_end + 1
        return np.arange(first, k_end + 1, dtype=np.int64)

    def _render(
        self,
        tk: NDArray[np.float64],
        x: NDArray[np.float64],
        rendering: bool,
        ks: NDArray[np.int64] | None = None,
    ) -> NDArray[np.int16]:
        """Output h(x) of the selected table at positions ``x`` (times ``tk``), ramp applied;
        in the time-signal mode, sample ``k - k0`` of the table at refresh ``k`` (0 after it)."""
        if rendering and self.slot in self.tables:
            table = self.tables[self.slot]
            if self.signal_k0 is not None and ks is not None:
                n = ks - self.signal_k0
                inside = (n >= 0) & (n < table.data.size)
                h = np.where(inside, table.data[np.clip(n, 0, table.data.size - 1)], 0)
                h = h.astype(np.float64)
            else:
                h = table.sample(x)
            if self._ramp_start is not None:
                h = h * self._gain(tk)
            return np.rint(h).astype(np.int16)  # |h| <= 32767: interpolation of int16
        return np.zeros(tk.size, np.int16)

    def _account(
        self,
        ks: NDArray[np.int64],
        x: NDArray[np.float64],
        out: NDArray[np.int16],
        late: NDArray[np.bool_],
        rendering: bool,
    ) -> None:
        """Count refreshes and missed deadlines; record what was rendered."""
        self.refreshes += ks.size
        if rendering:
            self.missed += int(np.count_nonzero(late))
            self.rendered_total += ks.size
            if self.recorder:
                self.recorder.render(int(ks[0]), np.rint(x * 1000.0).astype(np.int32), out)
        self.last_output = int(out[-1])

    def _stream_telemetry(
        self,
        t: float,
        ks: NDArray[np.int64],
        tk: NDArray[np.float64],
        x: NDArray[np.float64],
        out: NDArray[np.int16],
        late: NDArray[np.bool_],
    ) -> None:
        """Send one record every ``decimation`` refreshes, with its latency (at least the
        deadline: the DAC plays a refresh ``deadline_us`` after its sample)."""
        sel = (ks % self.decimation) == 0
        if not sel.any():
            return
        latency_us = np.maximum(self.cfg.deadline_us / 1e6, t - tk[sel]) * 1e6
        rec = np.zeros(int(sel.sum()), m.TELEMETRY_DTYPE)
        rec["index"] = (ks[sel] & 0xFFFFFFFF).astype(np.uint32)
        rec["pos_nm"] = np.clip(np.rint(x[sel] * 1000.0), -(2**31), 2**31 - 1)
        rec["out"] = out[sel]
        rec["latency_us"] = np.clip(np.rint(latency_us), 0, 65535)
        rec["flags"] = late[sel].astype(np.uint8)
        for i in range(0, rec.size, TELEMETRY_PER_FRAME):
            self._send_async(m.Telemetry(rec[i : i + TELEMETRY_PER_FRAME]))

    def _finish_signal(self, ks: NDArray[np.int64]) -> None:
        """A time signal whose last sample has been output ends by itself: output 0, idle."""
        if self.signal_k0 is None or self.state not in (m.State.PLAYING, m.State.STOPPING):
            return
        if self.state == m.State.STOPPING and self._ramp_to_fault != m.Fault.NONE:
            return  # a fault ramp (of zeros now) ends in FAULT through _finish_ramp
        table = self.tables.get(self.slot) if self.slot is not None else None
        if table is None or ks[-1] >= self.signal_k0 + table.data.size - 1:
            self.state = m.State.IDLE
            self._ramp_start = None
            self.signal_k0 = None
            self.last_output = 0

    def _finish_ramp(self, tk: NDArray[np.float64]) -> None:
        """End a stop ramp once the output has reached zero (idle, or fault if one caused it)."""
        if self.state == m.State.STOPPING and self._ramp_start is not None:
            if tk[-1] >= self._ramp_start + self._ramp_s:  # output now 0 (gain from -> 0)
                self.state = m.State.FAULT if self._ramp_to_fault != m.Fault.NONE else m.State.IDLE
                self._ramp_start = None
                self.last_output = 0
