"""Every message of the wire protocol round trips through its frame; bad bodies are rejected."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.display import messages as m
from experiment.display.framing import FrameError, decode_frame, encode_frame

SETTINGS = settings(derandomize=True, max_examples=60, deadline=None)

u8, u16, u32 = st.integers(0, 255), st.integers(0, 0xFFFF), st.integers(0, 0xFFFFFFFF)
i16 = st.integers(-32768, 32767)
i32 = st.integers(-(2**31), 2**31 - 1)
i64, u64 = st.integers(-(2**63), 2**63 - 1), st.integers(0, 2**64 - 1)
f64 = st.floats(allow_nan=False, allow_infinity=False)
samples = st.lists(i16, max_size=500).map(lambda v: np.asarray(v, "<i2").tobytes())
text = st.text(max_size=20)

STRATEGIES = {
    m.Hello: st.builds(m.Hello, u16, u16, st.none() | u32),
    m.Ping: st.builds(m.Ping, u32),
    m.BeginUpload: st.builds(m.BeginUpload, u8, u32, f64, f64, u32),
    m.Chunk: st.builds(m.Chunk, u8, u32, samples),
    m.Commit: st.builds(m.Commit, u8),
    m.Select: st.builds(m.Select, u8),
    m.Play: st.just(m.Play()),
    m.Stop: st.builds(m.Stop, u16),
    m.Heartbeat: st.just(m.Heartbeat()),
    m.GetStatus: st.just(m.GetStatus()),
    m.TelemetryControl: st.builds(m.TelemetryControl, u16),
    m.ClearFault: st.just(m.ClearFault()),
    m.ReadTable: st.builds(m.ReadTable, u8, u32, u16),
    m.PlaySignal: st.just(m.PlaySignal()),
    m.Ack: st.builds(m.Ack, u8, u8, u32),
    m.Nak: st.builds(m.Nak, u8),
    m.Caps: st.builds(
        m.Caps, u16, f64, u8, f64, u32, u16, u8, u16, u32, text, st.none() | u32, u32
    ).filter(lambda c: c.features is not None or c.signal_rate_hz == 0),
    m.StatusReport: st.builds(m.StatusReport, u8, u8, u8, i32, i64, u64, u32, u32, i16),
    m.Telemetry: st.lists(st.tuples(u32, i32, i16, u16, u8), max_size=64).map(
        lambda rows: m.Telemetry(np.array(rows, dtype=m.TELEMETRY_DTYPE))
    ),
    m.FaultReport: st.builds(m.FaultReport, u8, text),
    m.TableData: st.builds(m.TableData, u8, u32, samples),
}


def test_every_message_type_has_a_strategy():
    assert set(STRATEGIES) == set(m.MESSAGE_TYPES.values())
    assert len({cls.TYPE for cls in STRATEGIES}) == len(STRATEGIES)
    assert all(cls.TYPE < 0x40 or cls.TYPE >= 0x80 for cls in STRATEGIES)


@pytest.mark.parametrize("cls", list(STRATEGIES), ids=lambda c: c.__name__)
def test_round_trip_through_a_frame(cls):
    @SETTINGS
    @given(STRATEGIES[cls], u8)
    def check(msg, seq):
        frame = decode_frame(encode_frame(seq, msg.TYPE, msg.encode())[:-1])
        assert frame.seq == seq and frame.type == cls.TYPE
        assert m.decode_message(frame.type, frame.body) == msg

    check()


FIXED = [c for c in STRATEGIES if "FMT" in c.__dict__ and "encode" not in c.__dict__]


@pytest.mark.parametrize("cls", FIXED, ids=lambda c: c.__name__)
def test_wrong_length_bodies_are_rejected(cls):
    body = cls().encode()
    assert len(body) == struct.calcsize(cls.FMT)
    for bad in (body + b"\x00", body[:-1]) if body else (b"\x00",):
        with pytest.raises(FrameError):
            m.decode_message(cls.TYPE, bad)


@pytest.mark.parametrize(
    ("typ", "body"),
    [
        (0x3F, b""),  # unknown type
        (m.Chunk.TYPE, b"\x00\x00\x00\x00\x00\x01"),  # odd number of sample bytes
        (m.Telemetry.TYPE, b"\x02\x00" + bytes(13)),  # says 2 records, carries 1
        (m.Caps.TYPE, m.Caps().encode()[:-3]),  # name truncated
        (m.FaultReport.TYPE, b""),
        (m.TableData.TYPE, b"\x00"),
    ],
)
def test_malformed_bodies_raise_frame_error(typ, body):
    with pytest.raises(FrameError):
        m.decode_message(typ, body)


def test_field_layout_is_little_endian_as_documented():
    # docs/wire-protocol.md: BeginUpload = slot u8, n u32, dx f64, um/count f64, crc32 u32
    body = m.BeginUpload(2, 0x01020304, 5.0, 1e-4, 0xA1B2C3D4).encode()
    assert body[:5] == b"\x02\x04\x03\x02\x01"
    assert struct.unpack("<d", body[5:13])[0] == 5.0
    assert body[-4:] == b"\xd4\xc3\xb2\xa1"
    assert m.TELEMETRY_DTYPE.itemsize == 13
    assert len(m.StatusReport().encode()) == 33
