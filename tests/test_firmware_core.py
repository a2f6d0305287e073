"""The firmware core (C, through ctypes) against the Python emulator and against closed forms.

The core and :class:`EmulatorCore` (the reference device) get the same frames at the same
refresh boundaries and the same hand positions (:class:`firmware_tools.Twin`); every frame
they send must agree byte for byte (StatusReport: the fields both define alike) and their
output sample by sample (exactly outside ramps except at half-count ties, within one count in
ramps: :func:`firmware_tools.compare_outputs` states why). Checksums and COBS are checked
against Python's binascii, zlib and :mod:`experiment.display.framing`; ramps against the
protocol's closed form in exact arithmetic.
"""

from __future__ import annotations

import binascii
import zlib
from fractions import Fraction

import numpy as np
import pytest
from firmware_tools import (
    CoreLib,
    GridHand,
    Twin,
    build,
    compare_outputs,
    compare_streams,
    exact_height,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment.display import messages as m
from experiment.display.framing import (
    FrameDecoder,
    FrameError,
    cobs_decode,
    cobs_encode,
    encode_frame,
)

FS = 3000


@pytest.fixture(scope="module")
def core(firmware_build):
    return CoreLib(firmware_build / "libvibrotex_core.so")


def core_variant(tmp_path_factory, defs: str) -> CoreLib:
    """The core built with other compile-time options (its own folder, its own device)."""
    dest = build(tmp_path_factory.mktemp("firmware-variant"), "lib", f"DEFS={defs}")
    return CoreLib(dest / "libvibrotex_core.so")


def table(n=700, seed=1):
    rng = np.random.default_rng(seed)
    x = np.arange(n)
    h = 20000 * np.sin(2 * np.pi * 3 * x / n) + 6000 * rng.standard_normal(n)
    return np.clip(np.rint(h), -32768, 32767).astype(np.int16)


def started(core, tmp_path, heartbeat_ms=0, heights=None, dx_um=5.0):
    twin = Twin(core, tmp_path)
    twin.send(m.Hello(1, heartbeat_ms))
    twin.upload(0, table() if heights is None else heights, dx_um)
    twin.send(m.Select(0))
    return twin


def frames_of(twin, cls):
    return [m.decode_message(f.type, f.body) for _, f in twin.c_frames if f.type == cls.TYPE]


# ------------------------------------------------------------------ checksums and COBS


def test_crc_check_values(core):
    assert core.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE
    assert core.crc32(b"123456789") == 0xCBF43926  # IEEE 802.3


@given(st.binary(max_size=3000))
@settings(max_examples=200, deadline=None)
def test_crcs_match_binascii_and_zlib(core, data):
    assert core.crc16(data) == binascii.crc_hqx(data, 0xFFFF)
    assert core.crc32(data) == zlib.crc32(data)


@given(st.binary(max_size=1200) | st.lists(st.sampled_from([b"\x00", b"\x01" * 254]), max_size=6))
@settings(max_examples=300, deadline=None)
def test_cobs_matches_framing_both_ways(core, data):
    if isinstance(data, list):
        data = b"".join(data)  # full 254-byte blocks, at the end or before a zero
    enc = core.cobs_encode(data)
    assert enc == cobs_encode(data) and b"\x00" not in enc
    assert core.cobs_decode(enc) == data


@given(st.binary(min_size=1, max_size=600).filter(lambda b: b"\x00" not in b))
@settings(max_examples=300, deadline=None)
def test_cobs_decoder_accepts_and_refuses_what_framing_does(core, enc):
    try:
        want = cobs_decode(enc)
    except FrameError:
        want = None
    assert core.cobs_decode(enc) == want


# ------------------------------------------------------------------ requests and replies


def test_handshake_upload_and_readback_are_identical(core, tmp_path):
    heights = table(1500, seed=4)
    twin = started(core, tmp_path, heights=heights)
    caps = frames_of(twin, m.Caps)[0]
    assert (caps.max_table, caps.max_chunk, caps.slots) == (
        core.config["max_table"],
        core.config["max_chunk"],
        core.config["slots"],
    )
    commit = [a for a in frames_of(twin, m.Ack) if a.request_type == m.Commit.TYPE][0]
    assert commit.value == zlib.crc32(heights.astype("<i2").tobytes())
    for off in range(0, 1500, 512):
        twin.send(m.ReadTable(0, off, min(512, 1500 - off)))
    back = b"".join(t.data for t in frames_of(twin, m.TableData))
    assert back == heights.astype("<i2").tobytes()  # bit for bit
    compare_streams(twin)


@pytest.mark.parametrize(
    "msg",
    [
        m.Chunk(0, 0, b"\x00\x00"),
        m.Commit(0),
        m.Select(3),
        m.Select(200),
        m.Play(),
        m.BeginUpload(9, 10, 5.0, 1.0, 0),
        m.BeginUpload(0, 10**6, 5.0, 1.0, 0),
        m.BeginUpload(0, 0, 5.0, 1.0, 0),
        m.BeginUpload(0, 10, float("nan"), 1.0, 0),
        m.BeginUpload(0, 10, 5.0, float("inf"), 0),
        m.BeginUpload(0, 10, -5.0, 1.0, 0),
        m.ReadTable(0, 0, 1),
        m.Hello(2, 100),
        m.Ack(),
        m.Caps(),
        m.StatusReport(),
    ],
)
def test_refusals_are_the_emulators(core, tmp_path, msg):
    twin = Twin(core, tmp_path)
    twin.send(m.Hello(1, 0))
    twin.send(msg)
    compare_streams(twin)


def test_malformed_frames_unknown_types_and_lengths(core, tmp_path):
    twin = Twin(core, tmp_path)
    twin.send(m.Hello(1, 0))
    for seq, typ, body in [
        (7, 0x3E, b""),  # unknown request type
        (8, 0x7F, b"\x01\x02"),
        (9, m.Ping.TYPE, b"\x01"),  # wrong lengths
        (10, m.Chunk.TYPE, b"\x00\x00\x00\x00\x00\x01"),
        (11, m.Hello.TYPE, b"\x01\x00\x00"),
        (12, m.Caps.TYPE, b"\x05"),  # a device message, malformed
    ]:
        twin.raw(encode_frame(seq, typ, body))
    twin.raw(b"\x03\x01\x02\x00", valid=False)  # CRC cannot match
    twin.raw(b"\x05\x01\x00", valid=False)  # COBS block past the end
    twin.raw(b"\x02\x01\x00", valid=False)  # shorter than header + CRC
    twin.raw(b"\x00\x00\x00", valid=False)  # empty frames: nothing
    twin.raw(b"\x01" * 2062 + b"\x00", valid=False)  # at the bound: decoded, bad CRC
    twin.raw(b"\x01" * 3000 + b"\x00", valid=False)  # too long: one NAK
    twin.raw(encode_frame(13, m.Ping.TYPE, b"\x04\x03\x02\x01")[:-1])  # split frame ...
    twin.raw(b"\x00")  # ... completed
    twin.send(m.GetStatus())
    compare_streams(twin)
    naks = [f for _, f in twin.c_frames if f.type == m.Nak.TYPE]
    assert len(naks) == 5
    assert m.StatusReport.decode(twin.c_frames[-1][1].body).bad_frames == 5


def test_retransmissions_are_answered_from_the_cache_not_executed(core, tmp_path):
    twin = started(core, tmp_path)
    twin.send(m.BeginUpload(1, 3, 5.0, 1.0, zlib.crc32(b"\x01\x00\x02\x00\x03\x00")))
    twin.send(m.Chunk(1, 0, b"\x01\x00\x02\x00\x03\x00"))
    commit = twin.send(m.Commit(1))
    twin.raw(commit)  # the same bytes again: the cached Ack(OK, crc)
    twin.send(m.Commit(1))  # a new request: nothing pending any more
    hello = twin.send(m.Hello(1, 0))
    twin.raw(hello)  # Hello is always executed
    compare_streams(twin)
    commits = [a for a in frames_of(twin, m.Ack) if a.request_type == m.Commit.TYPE]
    assert [a.status for a in commits][-3:] == [m.Status.OK, m.Status.OK, m.Status.BAD_STATE]


# ------------------------------------------------------------------ rendering and ramps


def test_playing_output_is_the_emulators_sample_by_sample(core, tmp_path):
    twin = started(core, tmp_path, heights=table(997, seed=2), dx_um=3.7)
    twin.send(m.Play())
    twin.advance(1500)
    twin.send(m.Select(0))
    twin.upload(1, table(64, seed=5), dx_um=0.5)  # a fine short table, switched mid-play
    twin.send(m.Select(1))
    twin.advance(600)
    twin.send(m.Stop(20))
    twin.advance(100)
    rec = twin.close()
    assert compare_outputs(twin, rec) > 2000
    compare_streams(twin)
    out = [twin.c_out[k][1] for k in sorted(twin.c_out)]
    assert out[-1] == 0 and max(map(abs, out)) > 10000


def test_half_count_ties_round_to_even_as_numpy_rint(core, tmp_path):
    # heights 0, 1, 2, ...: at the boundary between two cells (p = m dx) the value is exactly
    # m - 1/2; both devices round it to the even neighbour
    heights = np.arange(400, dtype=np.int16)
    twin = Twin(core, tmp_path, hand=GridHand(lambda t: 5.0 * (1 + np.floor(t * FS + 0.5))))
    twin.send(m.Hello(1, 0))
    twin.upload(0, heights, 5.0)
    twin.send(m.Select(0))
    twin.send(m.Play())
    twin.advance(300)
    for k, (_, out) in twin.c_out.items():
        m_cell = 1 + k  # the hand's cell boundary at refresh k
        assert out == round(Fraction(2 * m_cell - 1, 2)), (k, out)
    assert {o % 2 for _, o in twin.c_out.values()} == {0}
    assert compare_outputs(twin, twin.close()) == 300


def test_heartbeat_expires_only_after_longer_than_heartbeat_ms(core):
    # "silent for longer than heartbeat_ms": a frame exactly 10 ms (30 refreshes) after the
    # last one still counts; one refresh later is too late
    for gap, faulted in [(30, False), (31, True)]:
        core.reset()
        data = b"\x10\x00" * 20
        for msg in [
            m.Hello(1, 10),
            m.BeginUpload(0, 20, 5.0, 1.0, zlib.crc32(data)),
            m.Chunk(0, 0, data),
            m.Commit(0),
            m.Select(0),
            m.Play(),
        ]:
            core.rx(encode_frame(1 + msg.TYPE, msg.TYPE, msg.encode()))
        for _ in range(gap):
            core.refresh(40_000_000, 1_000_000)
        core.rx(encode_frame(99, m.GetStatus.TYPE, b""))
        frames = FrameDecoder().feed(core.take())
        status = m.StatusReport.decode(frames[-1].body)
        assert (status.fault == m.Fault.HEARTBEAT) == faulted, gap
        assert any(f.type == m.FaultReport.TYPE for f in frames) == faulted


def ramp_reference(twin, k, a_half, length_half, g0=Fraction(1)):
    """The protocol's ramp: the gain falls linearly from g0 at a to 0 over length."""
    heights, dx = twin.played[k]
    gain = g0 * (1 - Fraction(2 * k - a_half, length_half)) if 2 * k >= a_half else Fraction(1)
    return exact_height(heights, dx, twin.pos_nm(k)) * max(gain, Fraction(0))


def assert_ramp(twin, ks, a_half, length_half):
    for k in ks:
        exact = ramp_reference(twin, k, a_half, length_half)
        ramped, out = twin.c_out[k]
        assert abs(out - exact) <= Fraction(1, 2) + Fraction(1, 2**15), (k, out, float(exact))


@pytest.mark.parametrize("ramp_ms", [0, 7, 20, 150])
def test_stop_ramps_linearly_to_exactly_zero(core, tmp_path, ramp_ms):
    twin = started(core, tmp_path)
    twin.send(m.Play())
    twin.advance(300)
    k_stop = twin.c.next_k
    twin.send(m.Stop(ramp_ms))
    twin.advance(ramp_ms * 3 + 30)
    length = max(2, ramp_ms * 6)  # half refresh periods
    ramp = [k for k in twin.c_out if k >= k_stop]
    assert ramp and all(twin.c_out[k][0] for k in ramp)
    assert_ramp(twin, ramp, 2 * k_stop - 1, length)
    # the gain reaches 0 at the refresh k_stop + length / 2, which renders 0 and ends the ramp
    assert max(ramp) == k_stop + length // 2 and twin.c_out[max(ramp)][1] == 0
    twin.send(m.GetStatus())
    assert m.StatusReport.decode(twin.c_frames[-1][1].body).state == m.State.IDLE
    compare_outputs(twin, twin.close())
    compare_streams(twin)


def test_heartbeat_ramp_to_zero_on_a_silent_host(core, tmp_path):
    twin = started(core, tmp_path, heartbeat_ms=50)
    twin.send(m.TelemetryControl(10))
    twin.send(m.Play())
    k_last = twin.c.next_k  # the Play frame was the last sign of life
    twin.advance(400)  # 133 ms of silence
    expiry = 2 * k_last - 1 + 50 * 6  # half-ticks: the host fell silent 50 ms after Play
    ks = sorted(twin.c_out)
    assert all(not twin.c_out[k][0] for k in ks if 2 * k <= expiry)  # full gain until then
    ramp = [k for k in ks if 2 * k > expiry]
    # 20 ms at 3 kHz: 60 refreshes on the way down, then the one at gain 0 that ends it
    assert len(ramp) == 61 and twin.c_out[ramp[-1]][1] == 0
    assert_ramp(twin, ramp, expiry, 120)
    (report,) = frames_of(twin, m.FaultReport)
    assert report.fault == m.Fault.HEARTBEAT and report.detail == "heartbeat"
    twin.send(m.Play())
    twin.send(m.GetStatus())
    twin.send(m.ClearFault())
    twin.send(m.Play())
    twin.advance(10)
    acks = [a for a in frames_of(twin, m.Ack) if a.request_type == m.Play.TYPE]
    assert [a.status for a in acks] == [m.Status.OK, m.Status.FAULT_ACTIVE, m.Status.OK]
    status = frames_of(twin, m.StatusReport)[-1]
    assert (status.state, status.fault, status.output) == (m.State.FAULT, m.Fault.HEARTBEAT, 0)
    compare_outputs(twin, twin.close())
    compare_streams(twin)  # telemetry records included


def test_link_lost_and_hello_while_stopping_ramp_from_the_current_gain(core, tmp_path):
    twin = started(core, tmp_path, heartbeat_ms=0)
    twin.send(m.TelemetryControl(1))
    twin.send(m.Play())
    twin.advance(50)
    k_stop = twin.c.next_k
    twin.send(m.Stop(100))
    twin.advance(90)  # half way down
    k_hello = twin.c.next_k
    twin.send(m.Hello(1, 0))  # a new session: 20 ms from the current gain
    twin.advance(100)
    # the second ramp falls from the first one's gain at the Hello to 0 over all of 20 ms
    a1, a2 = 2 * k_stop - 1, 2 * k_hello - 1
    g0 = Fraction(a1 + 600 - a2, 600)
    ramp = range(k_hello, k_hello + 61)
    assert max(k for k in twin.c_out if k < k_hello + 100) == ramp[-1]
    for k in ramp:
        heights, dx = twin.played[k]
        exact = exact_height(heights, dx, twin.pos_nm(k)) * max(
            0, g0 * (1 - Fraction(2 * k - a2, 120))
        )
        assert abs(twin.c_out[k][1] - exact) <= Fraction(1, 2) + Fraction(1, 2**14), k
    twin.send(m.Play())
    twin.advance(30)
    twin.link_lost()
    twin.advance(80)
    twin.send(m.GetStatus())
    assert frames_of(twin, m.StatusReport)[-1].fault == m.Fault.LINK_LOST
    compare_outputs(twin, twin.close())
    compare_streams(twin)


# ------------------------------------------------------------------ extension 1: time signals


def burst(n=450, f_hz=250.0, seed=3):
    """A raised-cosine sine burst of n samples at 3 kHz, as vibrotex sends one (peak 32767
    counts), plus a little noise so that no two samples repeat by chance."""
    t = np.arange(n) / FS
    env = np.sin(np.pi * np.arange(n) / (n - 1)) ** 2
    rng = np.random.default_rng(seed)
    y = 32000 * env * np.sin(2 * np.pi * f_hz * t) + 300 * rng.standard_normal(n) * env
    return np.clip(np.rint(y), -32768, 32767).astype(np.int16)


def signal_started(core, tmp_path, heartbeat_ms=0, heights=None):
    twin = Twin(core, tmp_path)
    caps_frame = twin.send(m.Hello(1, heartbeat_ms, m.FEATURE_TIME_SIGNAL))
    assert caps_frame
    twin.upload(0, burst() if heights is None else heights, 1e6 / FS)
    twin.send(m.Select(0))
    return twin


def status_of(twin):
    twin.send(m.GetStatus())
    return frames_of(twin, m.StatusReport)[-1]


def test_the_core_is_built_with_extension_1_at_one_sample_per_refresh(core):
    assert core.config["features"] == m.FEATURE_TIME_SIGNAL
    assert core.config["signal_rate_hz"] == core.config["refresh_hz"]


def test_hello_with_extensions_gets_the_caps_extension_block(core, tmp_path):
    twin = Twin(core, tmp_path)
    for ext in (None, m.FEATURE_TIME_SIGNAL, 0, 0xFFFFFFFF, 0xFFFFFFFE):
        twin.send(m.Hello(1, 250, ext))
    twin.send(m.Hello(2, 250, m.FEATURE_TIME_SIGNAL))  # a wrong version: BAD_VERSION
    for n in (5, 6, 7, 9):  # neither 4 nor 8 bytes: BAD_LENGTH, not executed
        twin.raw(encode_frame(40 + n, m.Hello.TYPE, b"\x01\x00\x10\x00" + bytes(n - 4)))
    compare_streams(twin)  # byte for byte the emulator's, with extension 1
    caps = frames_of(twin, m.Caps)
    assert [c.features for c in caps] == [None, 1, 0, 1, 0]
    assert all(c.signal_rate_hz == FS for c in caps[1:]) and caps[0].signal_rate_hz == 0
    assert all(c.heartbeat_ms == 250 for c in caps)
    acks = [a for a in frames_of(twin, m.Ack) if a.request_type == m.Hello.TYPE]
    assert [a.status for a in acks] == [m.Status.BAD_VERSION] + [m.Status.BAD_LENGTH] * 4


def test_play_signal_plays_each_sample_once_by_time_then_idles(core, tmp_path):
    sig = burst()
    twin = signal_started(core, tmp_path)
    twin.send(m.TelemetryControl(3))
    twin.advance(20)
    k0 = twin.c.next_k
    twin.send(m.PlaySignal())
    twin.advance(sig.size + 40)
    # the closed form of section 8: out(k) = h[k - k0] for k0 <= k < k0 + N, and no more
    # rendering after the refresh of the last sample; the hand position plays no part
    assert sorted(twin.c_out) == list(range(k0, k0 + sig.size))
    assert [twin.c_out[k] for k in sorted(twin.c_out)] == [(False, int(h)) for h in sig]
    st = status_of(twin)
    assert (st.state, st.output, st.fault) == (m.State.IDLE, 0, m.Fault.NONE)
    assert compare_outputs(twin, twin.close()) == sig.size
    compare_streams(twin)  # replies and telemetry (the position, still reported)


def test_play_signal_refusals_and_play_by_position_after_it(core, tmp_path):
    twin = Twin(core, tmp_path)
    twin.send(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL))
    twin.send(m.PlaySignal())  # no table selected: NO_TABLE
    twin.raw(encode_frame(77, m.PlaySignal.TYPE, b"\x00"))  # a body: BAD_LENGTH
    heights = table(300, seed=9)
    twin.upload(0, heights, 5.0)
    twin.send(m.Select(0))
    twin.send(m.Play())
    twin.advance(30)
    k0 = twin.c.next_k
    twin.send(m.PlaySignal())  # while playing by position: the signal from its start
    twin.advance(100)
    twin.send(m.Play())  # by position again, mid-signal
    twin.advance(400)
    twin.link_lost()  # FAULT LINK_LOST ...
    twin.advance(80)
    twin.send(m.PlaySignal())  # ... refused with FAULT_ACTIVE (value: the fault)
    twin.send(m.ClearFault())
    twin.send(m.PlaySignal())
    twin.advance(heights.size + 10)
    acks = [a for a in frames_of(twin, m.Ack) if a.request_type == m.PlaySignal.TYPE]
    assert [(a.status, a.value) for a in acks] == [
        (m.Status.NO_TABLE, 0),
        (m.Status.BAD_LENGTH, 0),
        (m.Status.OK, 0),
        (m.Status.FAULT_ACTIVE, m.Fault.LINK_LOST),
        (m.Status.OK, 0),
    ]
    assert [twin.c_out[k][1] for k in range(k0, k0 + 100)] == heights[:100].tolist()
    assert status_of(twin).state == m.State.IDLE
    compare_outputs(twin, twin.close())
    compare_streams(twin)


def test_stop_ramps_a_signal_and_the_signal_end_cuts_the_ramp(core, tmp_path):
    sig = np.full(600, 20000, np.int16)  # a 0.2 s step: the ramp's closed form is visible
    twin = signal_started(core, tmp_path, heights=sig)
    k0 = twin.c.next_k
    twin.send(m.PlaySignal())
    twin.advance(300)
    k_stop = twin.c.next_k
    twin.send(m.Stop(50))  # 150 refreshes down; the signal has 300 samples left
    twin.advance(200)
    a, length = 2 * k_stop - 1, 300  # half-ticks
    ramp = [k for k in twin.c_out if k >= k_stop]
    assert len(ramp) == 151 and twin.c_out[ramp[-1]][1] == 0
    for k in ramp:
        exact = 20000 * max(Fraction(0), 1 - Fraction(2 * k - a, length))
        assert abs(twin.c_out[k][1] - exact) <= Fraction(1, 2) + Fraction(1, 2**15), k
    assert all(twin.c_out[k] == (False, 20000) for k in range(k0, k_stop))
    # a Stop ramp longer than what is left of the signal: the signal's end ends it, at 0
    twin.send(m.PlaySignal())
    k1 = twin.c.next_k
    twin.advance(500)
    twin.send(m.Stop(1000))
    twin.advance(200)
    last = max(twin.c_out)
    assert last == k1 + sig.size - 1 and 0 < twin.c_out[last][1] < 20000
    st = status_of(twin)
    assert (st.state, st.output) == (m.State.IDLE, 0)
    compare_outputs(twin, twin.close())
    compare_streams(twin)


def test_heartbeat_guards_a_signal_and_its_fault_ramp_outlives_the_signal(core, tmp_path):
    sig = burst(330)
    twin = signal_started(core, tmp_path, heartbeat_ms=100, heights=sig)
    twin.send(m.TelemetryControl(1))
    k0 = twin.c.next_k
    twin.send(m.PlaySignal())  # the last sign of life: the watchdog expires 300 refreshes
    twin.advance(400)  # later, 30 before the signal's end; the 60-refresh ramp outlives it
    expiry = 2 * k0 - 1 + 100 * 6
    for k in range(k0, k0 + sig.size):
        ramped, out = twin.c_out[k]
        g = max(Fraction(0), 1 - Fraction(2 * k - expiry, 120)) if 2 * k > expiry else 1
        assert abs(out - sig[k - k0] * g) <= Fraction(1, 2) + Fraction(1, 2**15), k
        assert ramped == (2 * k > expiry)
    after = [k for k in twin.c_out if k >= k0 + sig.size]  # zeros until the ramp ends
    assert after and all(twin.c_out[k][1] == 0 for k in after)
    assert max(after) == -(-(expiry + 120) // 2)  # the refresh at gain 0 ends the ramp
    st = status_of(twin)
    assert (st.state, st.fault) == (m.State.FAULT, m.Fault.HEARTBEAT)
    (report,) = frames_of(twin, m.FaultReport)
    assert report.fault == m.Fault.HEARTBEAT
    # a new Hello while a signal plays ramps it down over 20 ms, as by position
    twin.send(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL))
    twin.send(m.PlaySignal())
    twin.advance(50)
    twin.send(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL))
    twin.advance(100)
    assert status_of(twin).state == m.State.IDLE
    compare_outputs(twin, twin.close())
    compare_streams(twin)


def test_a_stall_skips_signal_samples_by_time(core):
    """vt_refresh_skip (a stall) moves time on: the samples of the skipped refreshes are
    never played, and a stall past the end ends the signal at the next refresh."""
    core.reset()
    sig = burst(200)
    data = sig.astype("<i2").tobytes()
    for msg in [
        m.Hello(1, 0, 1),
        m.BeginUpload(0, sig.size, 1e6 / FS, 1e-3, zlib.crc32(data)),
        m.Chunk(0, 0, data),
        m.Commit(0),
        m.Select(0),
        m.PlaySignal(),
    ]:
        core.rx(encode_frame(1 + msg.TYPE, msg.TYPE, msg.encode()))
    outs = [core.refresh(0, 0)[2] for _ in range(10)]
    core.lib.tl_skip(50)
    outs += [core.refresh(0, 0)[2] for _ in range(10)]
    assert outs == sig[:10].tolist() + sig[60:70].tolist()
    core.lib.tl_skip(1000)
    assert core.refresh(0, 0) == (True, False, 0)  # past the end: 0, and idle after it
    assert core.refresh(0, 0) == (False, False, 0)


def test_a_build_without_the_extension_is_the_version_1_emulator(tmp_path_factory, tmp_path):
    v1 = core_variant(tmp_path_factory, "-DVT_NO_TIME_SIGNAL")
    assert v1.config["features"] == 0
    twin = Twin(v1, tmp_path)  # against the emulator with time_signal=False
    twin.send(m.Hello(1, 0, m.FEATURE_TIME_SIGNAL))  # BAD_LENGTH, not executed
    twin.send(m.Hello(1, 0))
    twin.upload(0, burst(), 1e6 / FS)
    twin.send(m.Select(0))
    twin.send(m.PlaySignal())  # UNKNOWN_TYPE
    twin.advance(20)
    compare_streams(twin)
    acks = [a.status for a in frames_of(twin, m.Ack) if a.request_type in (1, 0x0E)]
    assert acks == [m.Status.BAD_LENGTH, m.Status.UNKNOWN_TYPE]
    assert frames_of(twin, m.Caps)[0].features is None and not twin.c_out


def test_a_signal_rate_below_the_refresh_rate_holds_each_sample_d_refreshes(tmp_path_factory):
    """-DVT_SIGNAL_RATE_HZ=1000 at 3 kHz: D = 3, out(k) = h[(k - k0) / 3] (section 8)."""
    slow = core_variant(tmp_path_factory, "-DVT_SIGNAL_RATE_HZ=1000")
    slow.reset()
    sig = burst(150)
    data = sig.astype("<i2").tobytes()
    for msg in [
        m.Hello(1, 0, 1),
        m.BeginUpload(0, sig.size, 1000.0, 1e-3, zlib.crc32(data)),
        m.Chunk(0, 0, data),
        m.Commit(0),
        m.Select(0),
        m.PlaySignal(),
    ]:
        slow.rx(encode_frame(1 + msg.TYPE, msg.TYPE, msg.encode()))
    caps = next(f for f in FrameDecoder().feed(slow.take()) if f.type == m.Caps.TYPE)
    assert m.Caps.decode(caps.body).signal_rate_hz == 1000
    outs = [slow.refresh(40_000_000, 0) for _ in range(3 * sig.size + 5)]
    assert [o[2] for o in outs[: 3 * sig.size]] == np.repeat(sig, 3).tolist()
    assert all(o[0] for o in outs[: 3 * sig.size]) and not any(o[0] for o in outs[3 * sig.size :])


# ------------------------------------------------------------------ random sessions

TABLES = [table(n, seed=n) for n in (1, 2, 37, 300, 1025)]
DX = [5.0, 2.5, 0.5, 3.7, 11.0]

ops = st.one_of(
    st.tuples(
        st.just("hello"),
        st.sampled_from([0, 0, 20, 1000]),
        st.sampled_from([1, 1, 1, 2]),
        st.sampled_from([None, None, 1, 0, 3]),
    ),
    st.tuples(st.just("upload"), st.integers(0, 8), st.integers(0, 4), st.integers(0, 4)),
    st.tuples(st.just("bad_upload"), st.integers(0, 7), st.sampled_from(["skip", "crc"])),
    st.tuples(st.just("select"), st.integers(0, 9)),
    st.tuples(st.just("play")),
    st.tuples(st.just("play_signal")),
    st.tuples(st.just("stop"), st.sampled_from([0, 1, 20, 60])),
    st.tuples(st.just("telemetry"), st.sampled_from([0, 1, 7])),
    st.tuples(st.just("status")),
    st.tuples(st.just("clear")),
    st.tuples(st.just("heartbeat")),
    st.tuples(st.just("ping"), st.integers(0, 2**32 - 1)),
    st.tuples(st.just("read"), st.integers(0, 8), st.integers(0, 1100), st.integers(0, 600)),
    st.tuples(st.just("retry")),
    st.tuples(st.just("garbage"), st.binary(max_size=40)),
    st.tuples(st.just("link_lost")),
    st.tuples(st.just("advance"), st.integers(0, 150)),
)


@pytest.mark.slow
@given(st.lists(ops, min_size=1, max_size=25))
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_random_sessions_match_the_emulator(core, tmp_path, program):
    twin = Twin(core, tmp_path)
    last = None
    for op, *args in program:
        if op == "hello":
            last = twin.send(m.Hello(args[1], args[0], args[2]))
        elif op == "upload":
            twin.upload(args[0], TABLES[args[1]], DX[args[2]])
        elif op == "bad_upload":
            heights = TABLES[4]
            if args[1] == "skip":
                twin.upload(args[0], heights, skip=1)
            else:
                twin.upload(args[0], heights, crc=12345)
        elif op == "select":
            last = twin.send(m.Select(args[0]))
        elif op == "play":
            last = twin.send(m.Play())
        elif op == "play_signal":
            last = twin.send(m.PlaySignal())
        elif op == "stop":
            last = twin.send(m.Stop(args[0]))
        elif op == "telemetry":
            last = twin.send(m.TelemetryControl(args[0]))
        elif op == "status":
            last = twin.send(m.GetStatus())
        elif op == "clear":
            last = twin.send(m.ClearFault())
        elif op == "heartbeat":
            last = twin.send(m.Heartbeat())
        elif op == "ping":
            last = twin.send(m.Ping(args[0]))
        elif op == "read":
            last = twin.send(m.ReadTable(*args))
        elif op == "retry" and last is not None:
            twin.raw(last)
        elif op == "garbage":
            twin.raw(args[0] + b"\x00", valid=False)
        elif op == "link_lost":
            twin.link_lost()
        elif op == "advance":
            twin.advance(args[0])
    twin.advance(200)  # let every ramp end
    compare_outputs(twin, twin.close())
    compare_streams(twin)
