"""Extension 1 of the wire protocol, the time-signal mode: messages, negotiation with old and
new devices, playback by time in the emulator (sample for sample), the ramp and heartbeat
rules while a signal plays, the driver over loop:// and the WAV sink."""

from __future__ import annotations

import json
import math
import zlib

import numpy as np
import pytest
from scipy.io import wavfile

from experiment.display import messages as m
from experiment.display.audio_sink import WavDisplay
from experiment.display.base import SignalDisplay, open_display, signal_rate_hz
from experiment.display.emulator import EmulatorConfig, EmulatorCore, Recorder, read_record
from experiment.display.framing import Frame, FrameDecoder, FrameError, encode_frame
from experiment.display.serial_link import DeviceFault, SerialDisplay
from experiment.display.signal import INT16_PEAK, make_signal, sine_burst_um
from experiment.errors import InputError

FS = 3000


class Host:
    """Drive an emulator core by frames at explicit times."""

    def __init__(self, core: EmulatorCore) -> None:
        self.core, self.dec, self.seq = core, FrameDecoder(), 0

    def ask(self, msg: m.Message, t: float) -> m.Message:
        self.seq = (self.seq + 1) & 0xFF
        self.core.receive(encode_frame(self.seq, msg.TYPE, msg.encode()), t)
        reps = [
            m.decode_message(f.type, f.body)
            for f in self.dec.feed(self.core.take_output())
            if isinstance(f, Frame) and f.seq == self.seq
        ]
        assert len(reps) == 1, reps
        return reps[0]

    def upload(self, data: np.ndarray, t: float, slot: int = 0) -> None:
        raw = data.astype("<i2").tobytes()
        begin = m.BeginUpload(slot, data.size, 1e6 / FS, 1e-3, zlib.crc32(raw))
        assert self.ask(begin, t).status == m.Status.OK
        for off in range(0, data.size, 512):
            assert self.ask(m.Chunk(slot, off, raw[2 * off : 2 * off + 1024]), t).status == 0
        assert self.ask(m.Commit(slot), t).status == m.Status.OK
        assert self.ask(m.Select(slot), t).status == m.Status.OK


# --------------------------------------------------------------------------- messages


def test_hello_and_caps_with_and_without_the_extension() -> None:
    assert len(m.Hello(1, 500).encode()) == 4
    assert len(m.Hello(1, 500, m.FEATURE_TIME_SIGNAL).encode()) == 8
    for msg in (m.Hello(1, 500), m.Hello(1, 500, 1)):
        assert m.Hello.decode(msg.encode()) == msg
    with pytest.raises(FrameError):
        m.Hello.decode(b"\x01\x00\x00")
    plain = m.Caps(name="dev")
    assert m.Caps.decode(plain.encode()) == plain and plain.features is None
    ext = m.Caps(name="dev", features=1, signal_rate_hz=3000)
    body = ext.encode()
    assert len(body) == len(plain.encode()) + 8
    assert m.Caps.decode(body) == ext
    # bytes of a later extension after the block are ignored; a torn block is not
    assert m.Caps.decode(body + b"\x07\x07") == ext
    with pytest.raises(FrameError):
        m.Caps.decode(body[:-3])
    assert m.PlaySignal().encode() == b"" and m.MESSAGE_TYPES[0x0E] is m.PlaySignal
    assert m.feature_names(1 | 8) == ["time_signal"]


# --------------------------------------------------------------------------- emulator


def test_negotiation_with_new_and_version_1_devices() -> None:
    new = Host(EmulatorCore(EmulatorConfig()))
    caps = new.ask(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL), 0.0)
    assert isinstance(caps, m.Caps) and caps.features == 1 and caps.signal_rate_hz == FS
    plain = new.ask(m.Hello(1, 0), 0.01)
    assert isinstance(plain, m.Caps) and plain.features is None  # an old host sees no block
    old = Host(EmulatorCore(EmulatorConfig(time_signal=False)))
    ack = old.ask(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL), 0.0)
    assert isinstance(ack, m.Ack) and ack.status == m.Status.BAD_LENGTH
    assert isinstance(old.ask(m.Hello(1, 0), 0.01), m.Caps)
    old.upload(np.ones(10, np.int16), 0.02)
    assert old.ask(m.PlaySignal(), 0.03).status == m.Status.UNKNOWN_TYPE
    with pytest.raises(InputError):
        EmulatorConfig(refresh_hz=2999.5)


def test_signal_plays_by_time_sample_for_sample_then_idles(tmp_path) -> None:
    rec = tmp_path / "rec.jsonl"
    cfg = EmulatorConfig()
    core = EmulatorCore(cfg, recorder=Recorder(rec, cfg))
    host = Host(core)
    host.ask(m.Hello(1, 0, 1), 0.0)
    sig = np.arange(1, 301, dtype=np.int16) * 7  # 0.1 s at 3 kHz
    host.upload(sig, 0.001)
    assert host.ask(m.PlaySignal(), 0.01).status == m.Status.OK
    core.tick(0.05)
    assert core.state == m.State.PLAYING
    core.tick(0.2)  # the 300 samples end at 0.11 s
    assert core.state == m.State.IDLE and core.last_output == 0
    st = host.ask(m.GetStatus(), 0.21)
    assert st.state == m.State.IDLE
    core.recorder.close()
    out = read_record(rec)["out"]
    first = int(np.flatnonzero(out)[0])
    assert np.array_equal(out[first : first + 300], sig)  # each sample once, in order
    assert not np.any(out[first + 300 :])


def test_stop_ramps_a_signal_and_the_heartbeat_still_guards_it() -> None:
    core = EmulatorCore(EmulatorConfig())
    host = Host(core)
    host.ask(m.Hello(1, 100, 1), 0.0)
    host.upload(np.full(3000, 10000, np.int16), 0.001)  # a 1 s step
    host.ask(m.PlaySignal(), 0.01)
    core.tick(0.1)
    assert core.last_output == 10000
    host.ask(m.Stop(30), 0.1)
    core.tick(0.115)
    assert 0 < core.last_output < 10000  # half-way down the 30 ms ramp
    core.tick(0.2)
    assert core.state == m.State.IDLE and core.last_output == 0
    host.ask(m.PlaySignal(), 0.3)
    core.tick(0.35)
    core.tick(0.6)  # 100 ms heartbeat, host silent since 0.3 s
    assert core.state == m.State.FAULT and core.fault == m.Fault.HEARTBEAT
    assert host.ask(m.PlaySignal(), 0.7).status == m.Status.FAULT_ACTIVE
    host.ask(m.ClearFault(), 0.71)
    host.ask(m.Play(), 0.72)  # Play renders by position again
    assert core.signal_k0 is None and core.state == m.State.PLAYING


# --------------------------------------------------------------------------- signals


def test_sine_burst_amplitude_frequency_and_ramps() -> None:
    y = sine_burst_um(250.0, 0.3, 0.4, 0.05, FS)
    assert y.size == 1200 and y[0] == 0.0
    mid = y[300:900]
    assert np.max(np.abs(mid)) == pytest.approx(0.3, rel=1e-3)
    spec = np.abs(np.fft.rfft(mid))
    assert np.fft.rfftfreq(mid.size, 1 / FS)[int(np.argmax(spec))] == pytest.approx(250.0)
    ramp = np.abs(y[:150])
    assert ramp.max() < 0.3 and np.all(np.abs(y[-5:]) < 0.3 * 0.01)
    with pytest.raises(InputError):
        sine_burst_um(1600.0, 0.3, 0.4, 0.05, FS)  # above Nyquist
    with pytest.raises(InputError):
        sine_burst_um(250.0, 0.3, 0.4, 0.3, FS)  # ramps longer than the burst
    s = make_signal(y, FS, name="b")
    assert int(np.max(np.abs(s.heights))) == INT16_PEAK
    assert np.allclose(s.samples_um(), y, atol=s.um_per_count / 2 + 1e-15)
    assert s.dx_um == pytest.approx(1e6 / FS) and s.duration_s == pytest.approx(0.4)


# --------------------------------------------------------------------------- driver


def test_driver_negotiates_uploads_and_plays_a_signal() -> None:
    d = open_display("loop://")
    caps = d.open()
    try:
        assert caps["features"] == ["time_signal"] and caps["signal_rate_hz"] == FS
        assert signal_rate_hz(caps) == FS and isinstance(d, SignalDisplay)
        sig = make_signal(sine_burst_um(160.0, 0.05, 0.1, 0.02, FS), FS)
        rep = d.upload(1, sig, readback=True)
        assert rep["samples"] == 300 and rep["verified"] == "readback"
        d.select(1)
        d.play_signal()
        assert d.status()["state"] == "playing"
    finally:
        d.close()


def test_driver_on_a_version_1_device_falls_back_and_refuses_signals() -> None:
    d = SerialDisplay("loop://?time_signal=0")
    caps = d.open()
    try:
        assert caps["features"] == [] and caps["signal_rate_hz"] is None
        assert signal_rate_hz(caps) is None
        d.upload(0, make_signal(np.ones(30), FS))
        d.select(0)
        with pytest.raises(DeviceFault, match="no time-signal mode"):
            d.play_signal()
    finally:
        d.close()


def test_wav_sink_writes_the_signal_with_its_calibration(tmp_path) -> None:
    path = tmp_path / "burst-{n}.wav"
    d = WavDisplay(path, rate=48000, counts_per_um=20000.0)
    caps = d.open()
    assert signal_rate_hz(caps) == 48000
    y = sine_burst_um(80.0, 0.5, 0.25, 0.05, 48000)
    d.upload(0, make_signal(y, 48000, meta={"frequency_hz": 80.0}))
    d.select(0)
    d.play_signal()
    rate, data = wavfile.read(tmp_path / "burst-1.wav")
    assert rate == 48000 and data.dtype == np.int16 and data.size == y.size
    assert np.max(np.abs(data.astype(float) / 20000.0 - y)) <= 1.0 / 20000.0
    side = json.loads((tmp_path / "burst-1.wav.json").read_text())
    assert side["signal"]["meta"]["frequency_hz"] == 80.0
    assert math.isclose(side["calibration"]["counts_per_um"], 20000.0)
    with pytest.raises(Exception, match="play_signal"):
        d.play()


@pytest.mark.slow
def test_the_emulator_process_plays_a_signal_over_tcp_and_can_be_version_1(tmp_path) -> None:
    """``vibrotex emulator`` in its own process: the driver negotiates extension 1 over TCP
    and the recorded output is the burst, one sample per refresh at consecutive refreshes
    (by time, whatever the host's load); with --no-time-signal it is a version-1 device."""
    import time

    from experiment.demo import start_emulator
    from experiment.display.emulator import read_record

    rec = tmp_path / "rec.jsonl"
    proc, url = start_emulator(("--record", str(rec)))
    try:
        d = open_display(url)
        caps = d.open()
        assert caps["features"] == ["time_signal"] and signal_rate_hz(caps) == FS
        sig = make_signal(sine_burst_um(250.0, 0.2, 0.1, 0.02, FS), FS)
        d.upload(2, sig)
        d.select(2)
        d.play_signal()
        deadline = time.monotonic() + 20.0
        while d.status()["state"] != "idle":  # it ends by itself
            assert time.monotonic() < deadline, "the signal did not end"
            time.sleep(0.05)
        d.close()
    finally:
        proc.terminate()
        proc.wait(10)
    r = read_record(rec)
    nz = np.flatnonzero(r["out"])
    first, last = int(nz[0]), int(nz[-1])
    want = sig.heights[np.flatnonzero(sig.heights)[0] :]
    got = r["out"][first : first + want.size]
    assert np.array_equal(got, want) and last < first + want.size
    assert np.all(np.diff(r["index"][first : first + want.size]) == 1)

    proc, url = start_emulator(("--no-time-signal",))
    try:
        d = SerialDisplay(url)
        caps = d.open()
        assert caps["features"] == [] and signal_rate_hz(caps) is None
        d.close()
    finally:
        proc.terminate()
        proc.wait(10)
