"""Helpers of the firmware tests: build the C device, drive its core, compare it with the emulator.

* :func:`build` runs ``make -C firmware`` into a test's own folder (parallel test workers do not
  share a build) and skips the test, with the reason, when there is no C compiler or make.
* :class:`CoreLib` is the firmware core behind ctypes (``firmware/host/testlib.c``): frames in,
  refreshes one by one with a given position, bytes out.
* :class:`Twin` drives that core and the Python emulator (:class:`EmulatorCore`, the reference
  device) with the same frames at the same refresh boundaries and the same hand positions, and
  collects what each sent and rendered, for :func:`compare_streams` and :func:`compare_outputs`.

Timing model shared by both (``firmware/core/vt_device.c``): refresh k happens at k / fs; a
frame handled between refreshes K-1 and K arrives at (K - 1/2) / fs.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from experiment.display import messages as m
from experiment.display.emulator import EmulatorConfig, EmulatorCore, Recorder, read_record
from experiment.display.framing import Frame, FrameDecoder, Garbled, encode_frame
from experiment.display.table import sample_mirrored

REPO = Path(__file__).resolve().parents[1]
FIRMWARE = REPO / "firmware"


def c_compiler() -> str | None:
    """The C compiler ``make`` would use (``$CC``, cc, gcc or clang), or None."""
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def build(dest: Path, *targets: str, cc: str | None = None) -> Path:
    """``make -C firmware BUILD=dest targets``; skip the test when no compiler or make exists."""
    cc = cc or c_compiler()
    if cc is None:
        pytest.skip("no C compiler (cc, gcc or clang) on PATH: the firmware cannot be built")
    if shutil.which("make") is None:
        pytest.skip("no make on PATH: the firmware cannot be built")
    dest.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={dest}", f"CC={cc}", *targets],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return dest


class CoreLib:
    """The firmware core (one static device) through ``libvibrotex_core.so``."""

    def __init__(self, path: Path) -> None:
        lib = ctypes.CDLL(str(path))
        lib.tl_rx.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.tl_refresh.argtypes = [ctypes.c_int32, ctypes.c_uint32, ctypes.POINTER(ctypes.c_int16)]
        lib.tl_skip.argtypes = [ctypes.c_uint64]
        lib.tl_skip.restype = None
        lib.tl_take.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.tl_take.restype = ctypes.c_size_t
        lib.tl_next_k.restype = ctypes.c_uint64
        lib.tl_sizeof_device.restype = ctypes.c_size_t
        lib.tl_config.argtypes = [ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t]
        lib.vt_crc16.argtypes = [ctypes.c_uint16, ctypes.c_char_p, ctypes.c_size_t]
        lib.vt_crc16.restype = ctypes.c_uint16
        lib.vt_crc32.argtypes = [ctypes.c_uint32, ctypes.c_char_p, ctypes.c_size_t]
        lib.vt_crc32.restype = ctypes.c_uint32
        lib.vt_cobs_encode.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t]
        lib.vt_cobs_encode.restype = ctypes.c_size_t
        lib.vt_cobs_decode.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
        lib.vt_cobs_decode.restype = ctypes.c_size_t
        self.lib = lib
        keys = (
            "refresh_hz",
            "dac_bits",
            "travel_um",
            "max_table",
            "max_chunk",
            "slots",
            "deadline_us",
            "telemetry_ring",
            "features",  # the build's extension bits (wire-protocol section 8)
            "signal_rate_hz",
        )
        vals = (ctypes.c_uint32 * len(keys))()
        lib.tl_config(vals, len(keys))
        self.config = dict(zip(keys, list(vals), strict=True))
        self._out = ctypes.create_string_buffer(1 << 22)

    def reset(self) -> None:
        self.lib.tl_init()

    def rx(self, data: bytes) -> None:
        self.lib.tl_rx(data, len(data))

    def link_lost(self) -> None:
        self.lib.tl_link_lost()

    def refresh(self, pos_nm: int, latency_ns: int) -> tuple[bool, bool, int]:
        """One refresh: (rendering, ramped, output)."""
        out = ctypes.c_int16()
        flags = self.lib.tl_refresh(pos_nm, latency_ns, ctypes.byref(out))
        return bool(flags & 1), bool(flags & 2), out.value

    def take(self) -> bytes:
        n = self.lib.tl_take(self._out, len(self._out))
        return self._out.raw[:n]

    @property
    def next_k(self) -> int:
        return int(self.lib.tl_next_k())

    def crc16(self, data: bytes) -> int:
        return self.lib.vt_crc16(0xFFFF, data, len(data))

    def crc32(self, data: bytes) -> int:
        return self.lib.vt_crc32(0, data, len(data))

    def cobs_encode(self, data: bytes) -> bytes:
        buf = ctypes.create_string_buffer(len(data) + len(data) // 254 + 2)
        n = self.lib.vt_cobs_encode(buf, data, len(data))
        return buf.raw[:n]

    def cobs_decode(self, data: bytes) -> bytes | None:
        buf = ctypes.create_string_buffer(data, len(data))
        n = self.lib.vt_cobs_decode(buf, len(data))
        return None if n == ctypes.c_size_t(-1).value else buf.raw[:n]


def emulator_config(core: CoreLib, **kw) -> EmulatorConfig:
    """An emulator whose Caps are the firmware's (so Caps replies compare byte for byte):
    with extension 1 when the core was built with it (``time_signal`` overrides that)."""
    c = core.config
    time_signal = bool(c["features"] & m.FEATURE_TIME_SIGNAL)
    if time_signal and c["signal_rate_hz"] != c["refresh_hz"]:
        raise ValueError("the emulator plays a signal at its refresh rate only (D = 1)")
    kw.setdefault("time_signal", time_signal)
    return EmulatorConfig(
        refresh_hz=float(c["refresh_hz"]),
        dac_bits=c["dac_bits"],
        travel_um=float(c["travel_um"]),
        max_table=c["max_table"],
        max_chunk=c["max_chunk"],
        slots=c["slots"],
        deadline_us=c["deadline_us"],
        name="vibrotex-device",
        **kw,
    )


class GridHand:
    """Positions on a 1 nm grid: ``rint(base(t) * 1000) / 1000`` um.

    Both devices then see the same position (the firmware reads integer nm as from an
    encoder); the emulator's binary64 um differ from it by less than 1e-12 um.
    """

    def __init__(self, base) -> None:
        self.base = base

    def position_um(self, t):
        return np.rint(np.asarray(self.base(np.asarray(t, dtype=np.float64))) * 1000.0) / 1000.0


def wavy_hand(t):
    """A hand that strokes back and forth at up to about 100 mm/s, with a wobble."""
    return 40000.0 + 30000.0 * np.sin(2.1 * t) + 700.0 * np.sin(47.0 * t)


@dataclass
class Sent:
    """What one device sent in reply to one event: replies in order and unsolicited frames."""

    frames: list[Frame] = field(default_factory=list)


class Twin:
    """The firmware core and the emulator driven in lockstep (see the module docstring)."""

    def __init__(self, core: CoreLib, tmp: Path, hand=None) -> None:
        self.c = core
        core.reset()
        self.fs = float(core.config["refresh_hz"])
        self.deadline_ns = core.config["deadline_us"] * 1000
        self.hand = hand or GridHand(wavy_hand)
        self.cfg = emulator_config(core)
        self.rec_path = tmp / "twin-emulator.jsonl"
        if self.rec_path.exists():
            self.rec_path.unlink()
        self.recorder = Recorder(self.rec_path, self.cfg)
        self.e = EmulatorCore(self.cfg, hand=self.hand, recorder=self.recorder)
        self.e.tick(0.0)  # fixes the emulator's time zero and passes refresh 0 (idle) ...
        self.seq = 0
        self.c_dec, self.e_dec = FrameDecoder(), FrameDecoder()
        self.c_frames: list[tuple[int, Frame | Garbled]] = []
        self.e_frames: list[tuple[int, Frame | Garbled]] = []
        self.c_out: dict[int, tuple[bool, int]] = {}  # k -> (ramped, out)
        self.played: dict[int, tuple[np.ndarray, float]] = {}  # k -> (heights, dx_um)
        self.signal_k0: dict[int, int] = {}  # k -> first refresh of the time signal it played
        self._k0: int | None = None  # the running time signal's first refresh (None: position)
        self._pending: dict[int, tuple[np.ndarray, float]] = {}
        self.committed: dict[int, tuple[np.ndarray, float]] = {}
        self.selected: int | None = None
        self.last_rx_k = 0
        self.heartbeat_ms = 0
        self.c.refresh(self.pos_nm(0), self.deadline_ns)  # ... and so does the firmware

    # -- events ---------------------------------------------------------------------
    def _collect(self) -> None:
        k = self.c.next_k
        self.c_frames += [(k, f) for f in self.c_dec.feed(self.c.take())]
        self.e_frames += [(k, f) for f in self.e_dec.feed(self.e.take_output())]

    def pos_nm(self, k: int) -> int:
        x = float(self.hand.position_um(np.array([k * (1.0 / self.fs)]))[0])
        return int(np.clip(np.rint(x * 1000.0), -(2**31), 2**31 - 1))

    def advance(self, n: int) -> None:
        """Run n refreshes on both devices."""
        for _ in range(n):
            k = self.c.next_k
            rendering, ramped, out = self.c.refresh(self.pos_nm(k), self.deadline_ns)
            if rendering:
                self.c_out[k] = (ramped, out)
                if self.selected in self.committed:
                    self.played[k] = self.committed[self.selected]
                if self._k0 is not None:
                    self.signal_k0[k] = self._k0
            self.e.tick((k + 0.25) / self.fs)
        self._collect()

    def _at_heartbeat_boundary(self) -> bool:
        # a frame exactly heartbeat_ms after the last one: "silent for longer than" is
        # decided by the emulator's binary64 times either way; step past that instant
        hb_refreshes = self.heartbeat_ms * self.fs / 1000.0
        return self.heartbeat_ms > 0 and self.c.next_k - self.last_rx_k == hb_refreshes

    def raw(self, data: bytes, *, valid: bool = True) -> None:
        """Hand the same bytes to both devices between two refreshes."""
        if self._at_heartbeat_boundary():
            self.advance(1)
        k = self.c.next_k
        self.c.rx(data)
        self.e.receive(data, (k - 0.5) / self.fs)
        if valid:
            self.last_rx_k = k
        self._collect()

    def send(self, msg: m.Message, *, seq: int | None = None) -> bytes:
        """Send a request (a new seq unless given); return its frame."""
        if seq is None:
            self.seq = (self.seq + 1) & 0xFF
            seq = self.seq
        frame = encode_frame(seq, msg.TYPE, msg.encode())
        if isinstance(msg, m.Hello) and msg.version == m.PROTOCOL_VERSION:
            self.heartbeat_ms = msg.heartbeat_ms
        first = len(self.c_frames)
        self.raw(frame)
        replies = [
            f
            for _, f in self.c_frames[first:]
            if isinstance(f, Frame) and f.seq == seq and f.type == m.Ack.TYPE
        ]
        if replies:
            self._track(msg, m.Ack.decode(replies[0].body))
        return frame

    def _track(self, msg: m.Message, ack: m.Ack) -> None:
        # what is committed and selected, to know which table each refresh played
        if ack.status != m.Status.OK:
            return
        if isinstance(msg, m.BeginUpload):
            self._pending[msg.slot] = (np.zeros(msg.n_samples, np.int16), msg.dx_um)
        elif isinstance(msg, m.Chunk) and msg.slot in self._pending:
            self._pending[msg.slot][0][msg.offset : msg.offset + msg.count] = np.frombuffer(
                msg.data, "<i2"
            )
        elif isinstance(msg, m.Commit):
            self.committed[msg.slot] = self._pending.pop(msg.slot)
        elif isinstance(msg, m.Select):
            self.selected = msg.slot
        elif isinstance(msg, m.Play):
            self._k0 = None
        elif isinstance(msg, m.PlaySignal):
            self._k0 = self.c.next_k  # the next refresh (the reply came before it)
        elif isinstance(msg, m.Hello):
            self._pending.clear()

    def link_lost(self) -> None:
        if self._at_heartbeat_boundary():
            self.advance(1)
        k = self.c.next_k
        self.c.link_lost()
        self.e.link_lost((k - 0.5) / self.fs)
        self._collect()

    def upload(self, slot: int, heights: np.ndarray, dx_um: float = 5.0, **kw) -> list[m.Message]:
        """BeginUpload, chunks and Commit; ``skip`` drops a chunk, ``crc`` overrides the CRC."""
        import zlib

        data = np.asarray(heights, "<i2").tobytes()
        crc = kw.get("crc", zlib.crc32(data) & 0xFFFFFFFF)
        self.send(m.BeginUpload(slot, len(heights), dx_um, kw.get("um_per_count", 1e-3), crc))
        step = kw.get("chunk", self.c.config["max_chunk"])
        for i, off in enumerate(range(0, len(heights), step)):
            if i == kw.get("skip"):
                continue
            self.send(m.Chunk(slot, off, data[2 * off : 2 * (off + step)]))
        self.send(m.Commit(slot))
        return []

    # -- results --------------------------------------------------------------------
    def close(self) -> dict:
        self.recorder.close()
        return read_record(self.rec_path)


def _view(item: Frame | Garbled) -> tuple[tuple, list[int]]:
    """A frame as (what must be equal, outputs that may differ by one count).

    Outputs (telemetry ``out``, StatusReport ``output``) are the rendered value, equal up to
    the rounding of half-count ties (:func:`compare_outputs`). StatusReport is compared on the
    fields both devices define alike (not uptime, refresh count, position at the request).
    """
    if isinstance(item, Garbled):
        return ("garbled",), []
    if item.type == m.StatusReport.TYPE:
        s = m.StatusReport.decode(item.body)
        return (item.seq, item.type, s.state, s.slot, s.fault, s.missed, s.bad_frames), [s.output]
    if item.type == m.Telemetry.TYPE:
        r = m.Telemetry.decode(item.body).records
        keep = tuple(r[["index", "pos_nm", "latency_us", "flags"]].tolist())
        return (item.seq, item.type, keep), r["out"].tolist()
    return (item.seq, item.type, item.body), []


def compare_streams(twin: Twin) -> None:
    """Both devices sent the same frames, byte for byte except the StatusReport fields that
    differ by design and rendered outputs, which may differ by one count at ties."""
    c = [(k, _view(f)) for k, f in twin.c_frames]
    e = [(k, _view(f)) for k, f in twin.e_frames]
    for i, ((ka, (a, oa)), (kb, (b, ob))) in enumerate(zip(c, e, strict=False)):
        assert (ka, a) == (kb, b), f"frame {i} differs: firmware {a} emulator {b}"
        assert len(oa) == len(ob) and all(abs(x - y) <= 1 for x, y in zip(oa, ob, strict=True))
    assert len(c) == len(e), f"firmware sent {len(c)} frames, emulator {len(e)}"


def exact_height(heights: np.ndarray, dx_um: float, pos_nm: int) -> Fraction:
    """The protocol's interpolation (section 5) in exact rational arithmetic."""
    n = len(heights)
    s = Fraction(pos_nm, 1000) / Fraction(dx_um) - Fraction(1, 2)
    fl = s.numerator // s.denominator
    i = fl % (2 * n)

    def e(j: int) -> int:
        j %= 2 * n
        return int(heights[j]) if j < n else int(heights[2 * n - 1 - j])

    return e(i) + (e(i + 1) - e(i)) * (s - fl)


def expected_height(twin: Twin, k: int) -> tuple[Fraction, float]:
    """What refresh k played at full gain, exactly, and the tolerance of that value: by
    position (:func:`exact_height`, :func:`spacing_tolerance`) or, in a time signal (wire
    protocol section 8, D = 1), sample k - k0 of the table or 0 after its end (exact)."""
    heights, dx = twin.played[k]
    if k in twin.signal_k0:
        c = twin.c.config
        n = (k - twin.signal_k0[k]) * c["signal_rate_hz"] // c["refresh_hz"]
        return Fraction(int(heights[n]) if n < len(heights) else 0), 0.0
    pos = twin.pos_nm(k)
    return exact_height(heights, dx, pos), spacing_tolerance(dx, pos)


def near_tie(value: Fraction, eps: float) -> bool:
    """Whether value lies within eps of a half-integer (where two roundings may differ)."""
    frac = value - (value.numerator // value.denominator)
    return abs(float(frac) - 0.5) <= eps


def spacing_tolerance(dx_um: float, pos_nm: int) -> float:
    """Counts by which the firmware's interpolation may differ from the exact one.

    The firmware holds dx to 44 significant bits, or to 2^-31 nm below 16 um
    (``vt_dx_from_f64``): a relative error rel, so s = p / dx moves by at most |p / dx| rel
    and the height by at most 65535 counts per sample times that; plus 1e-9 counts for the
    emulator's binary64 arithmetic.
    """
    dx_nm = dx_um * 1000.0
    rel = max(2.0**-44, 2.0**-31 / dx_nm)
    return 65535.0 * abs(pos_nm / dx_nm) * rel + 1e-9


def compare_outputs(twin: Twin, record: dict) -> int:
    """Compare the output refresh by refresh; return the number of refreshes compared.

    Outside ramps both compute the protocol's interpolation of the same position and round
    it half to even (the firmware's output must be the exact value so rounded, Python's
    ``round`` of a Fraction, up to :func:`spacing_tolerance`); they may differ only where
    the exact value is within that tolerance of a half count. In a ramp the gain is
    Q31 fixed point in the firmware and binary64 in the emulator, each within 2^-15 counts of
    the exact product: they may differ by one count where that product is near a half count.
    The emulator may render one more refresh at the end of a ramp (its end time is a binary64
    comparison); that refresh's output is 0.
    """
    e_out = dict(zip(record["index"].tolist(), record["out"].tolist(), strict=True))
    for k in sorted(set(e_out) - set(twin.c_out)):
        assert e_out[k] == 0, f"refresh {k}: only the emulator rendered it, with {e_out[k]}"
    missing = sorted(set(twin.c_out) - set(e_out))
    assert not missing, f"refreshes {missing[:5]} rendered by the firmware only"
    for k, (ramped, out) in twin.c_out.items():
        if not ramped:  # a second method: exact rational arithmetic, rounded half to even
            value, eps = expected_height(twin, k)
            ok = out == round(value) or (abs(out - value) <= 0.5 + eps and near_tie(value, eps))
            assert ok, f"refresh {k}: firmware {out}, exact {float(value)}"
        diff = out - e_out[k]
        if diff == 0:
            continue
        assert abs(diff) == 1, f"refresh {k}: firmware {out}, emulator {e_out[k]}"
        if not ramped:
            assert near_tie(value, eps), f"refresh {k}: {out} vs {e_out[k]}, {float(value)}"
    return len(twin.c_out)


# ------------------------------------------------------------------ the host build as a process


def start_process(cmd: list[str], procs: list, what: str) -> tuple[str, subprocess.Popen]:
    """Start a device process (``vibrotex emulator`` or ``vibrotex-device``) and return the
    URL it prints first, and the process (appended to ``procs`` for :func:`stop_processes`)."""
    import select

    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(p)
    ready, _, _ = select.select([p.stdout], [], [], 20.0)
    if not ready:
        raise RuntimeError(f"{what} did not announce its URL within 20 s")
    url = p.stdout.readline().strip()
    assert url, p.stderr.read()
    return url, p


def start_device(binary: Path, *args: str, procs: list) -> tuple[str, subprocess.Popen]:
    """Start ``vibrotex-device`` and return the URL it prints first (and the process)."""
    return start_process([str(binary), *args], procs, "vibrotex-device")


def check_record(path, table, n_tables=1):
    """The device's record: every upload bit for bit, and the output rendered by position
    (within one count; the firmware's fixed-point core rounds half-count ties its own way)."""
    r = read_record(path)
    assert len(r["tables"]) == n_tables
    for t in r["tables"]:
        assert t["data"] == table.to_bytes()  # bit for bit
        assert t["n"] == table.n and t["dx_um"] == table.dx_um and t["crc32"] == table.crc32
    assert r["out"].size > 300  # at least 0.1 s rendered at 3 kHz
    want = np.rint(sample_mirrored(table.heights, table.dx_um, r["pos_nm"] / 1000.0))
    playing = r["out"] != 0
    assert np.max(np.abs(r["out"][playing][:-100] - want[playing][:-100])) <= 1
    return r


def stop_processes(procs: list) -> None:
    """Terminate every process started (SIGTERM, then SIGKILL after 5 s) and close pipes."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        for stream in (p.stdout, p.stderr):
            if stream:
                stream.close()


def grid_trajectory(path: Path, seconds: float, fs: float = 3000.0) -> Path:
    """A scripted trajectory with one row per refresh, on a 1 nm grid.

    Row k is at t = k * (1 / fs), the time both devices compute for refresh k, so
    numpy.interp (emulator) and its C port (host build) return the row's position itself.
    """
    k = np.arange(int(seconds * fs) + 1)
    t = k * (1.0 / fs)
    x_mm = np.rint(wavy_hand(t) * 1000.0) / 1e6
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("t_s,x_mm\n")
        fh.writelines(
            f"{ti!r},{xi:.6f}\n" for ti, xi in zip(t.tolist(), x_mm.tolist(), strict=True)
        )
    return path


def read_events(path: Path) -> list[dict]:
    """The JSON lines of a record, in order (a truncated last line is ignored)."""
    import json

    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def device_caps(binary: Path) -> dict:
    """``vibrotex-device --caps``: the compiled-in capabilities."""
    import json

    proc = subprocess.run([str(binary), "--caps"], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def replay(record: Path, trajectory: Path, caps: dict, tmp: Path) -> dict:
    """Replay what a host build received through the emulator, at the same refreshes.

    The host build logs every byte it handed its core with the refresh index k before which
    it did ("rx"), every frame the core sent ("tx") and link losses. The emulator, with the
    same trajectory, receives the same bytes at (k - 1/2) / fs, having rendered, as it does
    in real time, every refresh before k in a batch (of at most 20,000). Returns both
    devices' frames and render records.
    """
    import base64

    from experiment.display.emulator import load_trajectory

    fs = float(caps["refresh_hz"])
    cfg = EmulatorConfig(
        refresh_hz=fs,
        dac_bits=caps["dac_bits"],
        travel_um=float(caps["travel_um"]),
        max_table=caps["max_table"],
        max_chunk=caps["max_chunk"],
        slots=caps["slots"],
        deadline_us=caps["deadline_us"],
        name=caps["name"],
        # wire-protocol extension 1 only if the build announces it (version 1 has none)
        time_signal="time_signal" in caps.get("features", []),
    )
    events = read_events(record)
    rec_path = tmp / "replay-emulator.jsonl"
    recorder = Recorder(rec_path, cfg)
    e = EmulatorCore(cfg, hand=load_trajectory(trajectory), recorder=recorder)
    e.tick(0.0)
    e_dec, c_dec = FrameDecoder(), FrameDecoder()
    e_frames: list = []
    c_frames: list = []
    k = 1
    last_render = max(
        (ev["index0"] + ev["count"] for ev in events if ev["event"] == "render"), default=0
    )
    for ev in events:
        kind = ev["event"]
        if kind == "tx":
            c_frames += c_dec.feed(base64.b64decode(ev["data"]))
        if kind not in ("rx", "link_lost"):
            continue
        while k < ev["k"]:  # refreshes k .. ev["k"] - 1
            k = min(ev["k"], k + 20000)
            e.tick((k - 0.75) / fs)
        if kind == "rx":
            e.receive(base64.b64decode(ev["data"]), (k - 0.5) / fs)
        else:
            e.link_lost((k - 0.5) / fs)
        e_frames += e_dec.feed(e.take_output())
    while k < last_render + 200:
        k = min(last_render + 200, k + 20000)
        e.tick((k - 0.75) / fs)
    e_frames += e_dec.feed(e.take_output())
    recorder.close()
    return {
        "firmware_frames": c_frames,
        "emulator_frames": e_frames,
        "firmware": read_record(record),
        "emulator": read_record(rec_path),
    }


def split_frames(frames: list) -> tuple[list, list, list]:
    """Replies and NAKs/faults (comparable frame by frame), and the telemetry records.

    Telemetry frames group records as each device's loop drained them, and latency and the
    missed flag are the host build's real ones (the replay is not in real time): records are
    (index, position, output); StatusReport is compared without ``missed``. Outputs (the last
    element of records and of StatusReport tuples) may differ by one count at ties.
    """
    replies, unsolicited, records = [], [], []
    for f in frames:
        if isinstance(f, Garbled):
            unsolicited.append(("garbled",))
        elif f.type == m.Telemetry.TYPE:
            rec = m.Telemetry.decode(f.body).records
            records += list(
                zip(rec["index"].tolist(), rec["pos_nm"].tolist(), rec["out"].tolist(), strict=True)
            )
        elif f.type in (m.Nak.TYPE, m.FaultReport.TYPE):
            unsolicited.append((f.type, f.body))
        elif f.type == m.StatusReport.TYPE:
            s = m.StatusReport.decode(f.body)
            replies.append((f.seq, f.type, s.state, s.slot, s.fault, s.bad_frames, s.output))
        else:
            replies.append((f.seq, f.type, f.body, 0))
    return replies, unsolicited, records


def same_but_outputs(a: list[tuple], b: list[tuple]) -> bool:
    """Equal lists of tuples whose last element (an output) may differ by one count."""
    return len(a) == len(b) and all(
        x[:-1] == y[:-1] and abs(x[-1] - y[-1]) <= 1 for x, y in zip(a, b, strict=True)
    )


def compare_replay(r: dict) -> int:
    """Assert that a host build and its replay through the emulator agree; return the number
    of refreshes compared.

    Replies, NAKs and fault reports are equal (StatusReport on the fields both define alike),
    telemetry records equal in index and position where both streamed; outputs, there and refresh by refresh in the
    render records at the same positions, within one count (:func:`compare_outputs` says
    why). The emulator may render one more refresh, at 0, at the end of a ramp.
    """
    c_rep, c_uns, c_tel = split_frames(r["firmware_frames"])
    e_rep, e_uns, e_tel = split_frames(r["emulator_frames"])
    assert same_but_outputs(c_rep, e_rep), "replies differ"
    assert c_uns == e_uns, "unsolicited frames differ"
    # telemetry streams while a device runs (a session turns it on for the hand speed): the
    # host build streamed until it was stopped, the replay ends with the recorded traffic,
    # so one stream may run past the other; where both streamed they agree
    n = min(len(c_tel), len(e_tel))
    assert n or not (c_tel or e_tel), "one side streamed no telemetry"
    assert same_but_outputs(c_tel[:n], e_tel[:n]), "telemetry differs"
    cols = ("index", "pos_nm", "out")
    fw, emu = r["firmware"], r["emulator"]
    c_out = {k: (p, o) for k, p, o in zip(*(fw[c].tolist() for c in cols), strict=True)}
    e_out = {k: (p, o) for k, p, o in zip(*(emu[c].tolist() for c in cols), strict=True)}
    assert set(c_out) <= set(e_out), "refreshes rendered by the firmware only"
    assert all(e_out[k][1] == 0 for k in set(e_out) - set(c_out))
    for k, (pos, out) in c_out.items():
        assert pos == e_out[k][0] and abs(out - e_out[k][1]) <= 1, (k, out, e_out[k])
    return len(c_out)
