"""The request/reply layer against scripted ports: retransmission, typed errors, bounds."""

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.display import messages as m
from experiment.display.framing import FrameDecoder, encode_frame
from experiment.display.link import DeviceDisconnected, DeviceTimeout, FrameError, Link


class ScriptedPort:
    """A port whose device answers each transmission through ``respond(n, frame) -> bytes``."""

    def __init__(self, respond, timeout=0.005):
        self.respond, self.timeout = respond, timeout
        self.sent, self._buf, self._dec = [], bytearray(), FrameDecoder()

    def write(self, data):
        for fr in self._dec.feed(data):
            self.sent.append(fr)
            self._buf += self.respond(len(self.sent), fr)
        return len(data)

    @property
    def in_waiting(self):
        return len(self._buf)

    def read(self, size=1):
        if not self._buf:
            time.sleep(self.timeout)
            return b""
        out = bytes(self._buf[:size])
        del self._buf[:size]
        return out


def ack(fr, value=0):
    return encode_frame(fr.seq, m.Ack.TYPE, m.Ack(fr.type, 0, value).encode())


GARBAGE = b"\x05\x01\x02\x03\x04\x00"  # COBS-valid bytes with a wrong CRC


def test_silence_gives_a_timeout_after_retries_plus_one_transmissions():
    port = ScriptedPort(lambda n, fr: b"")
    link = Link(port, timeout=0.02, retries=3, min_timeout=0.01)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="4 transmissions"):
        link.request(m.Ping(1))
    assert len(port.sent) == 4 and len({f.seq for f in port.sent}) == 1  # same seq: retries
    assert time.monotonic() - t0 < 4 * 0.02 + 0.1


def test_garbage_only_gives_a_frame_error_within_bounds():
    port = ScriptedPort(lambda n, fr: GARBAGE)
    link = Link(port, timeout=0.02, retries=3)
    t0 = time.monotonic()
    with pytest.raises(FrameError, match="CRC"):
        link.request(m.Ping(1))
    assert len(port.sent) == 1 + 3 + 3  # 3 immediate resends, then 3 more after silence
    assert time.monotonic() - t0 < (2 * 3 + 1) * 0.02 + 0.1


def test_a_lost_reply_is_retried_and_stale_replies_are_ignored():
    def respond(n, fr):
        if n == 1:
            return b""  # the reply to the first transmission is lost
        stale = encode_frame((fr.seq - 1) & 0xFF, m.Ack.TYPE, m.Ack(fr.type, 0, 99).encode())
        return stale + ack(fr, 7)

    link = Link(ScriptedPort(respond), timeout=0.02, retries=3)
    reply = link.request(m.Ping(7))
    assert reply == m.Ack(m.Ping.TYPE, 0, 7) and link.retry_count == 1


def test_nak_triggers_an_immediate_retransmission():
    def respond(n, fr):
        return encode_frame(0, m.Nak.TYPE, m.Nak(1).encode()) if n == 1 else ack(fr)

    link = Link(ScriptedPort(respond), timeout=1.0, retries=3)
    t0 = time.monotonic()
    link.request(m.Heartbeat())
    assert time.monotonic() - t0 < 0.5 and link.naks == 1 and link.retry_count == 1


def test_garbled_telemetry_cannot_exhaust_the_attempts():
    # every transmission draws 5 garbled frames before the good reply: immediate resends run
    # out, but the request still succeeds
    link = Link(ScriptedPort(lambda n, fr: GARBAGE * 5 + ack(fr)), timeout=0.05, retries=2)
    assert link.request(m.Ping(0)).status == 0


def test_telemetry_and_fault_reports_are_collected_while_waiting():
    rec = m.Telemetry(np.zeros(3, m.TELEMETRY_DTYPE))

    def respond(n, fr):
        return (
            encode_frame(0, m.Telemetry.TYPE, rec.encode())
            + encode_frame(0, m.FaultReport.TYPE, m.FaultReport(1, "heartbeat").encode())
            + ack(fr)
        )

    link = Link(ScriptedPort(respond))
    link.request(m.Ping())
    assert link.take_telemetry().size == 3 and link.faults[0].fault == m.Fault.HEARTBEAT


def test_port_failure_is_a_disconnect():
    class Dead(ScriptedPort):
        def write(self, data):
            raise OSError("device unplugged")

    with pytest.raises(DeviceDisconnected, match="unplugged"):
        Link(Dead(lambda n, f: b"")).request(m.Ping())


class CorePort:
    """A synchronous port onto an EmulatorCore with a virtual clock (deterministic)."""

    def __init__(self, core, timeout=0.001):
        self.core, self.timeout, self.t, self._buf = core, timeout, 0.0, bytearray()

    def write(self, data):
        self.t += 1e-4
        self.core.receive(data, self.t)
        self._buf += self.core.take_output()
        return len(data)

    @property
    def in_waiting(self):
        return len(self._buf)

    def read(self, size=1):
        if not self._buf:
            time.sleep(self.timeout)
            return b""
        out = bytes(self._buf[:size])
        del self._buf[:size]
        return out

    def reset_input_buffer(self):
        self._buf.clear()

    def close(self):
        pass


@settings(derandomize=True, max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    drop=st.sampled_from([0.0, 0.1, 0.3]),
    corrupt=st.sampled_from([0.0, 0.1, 0.3]),
    values=st.lists(st.integers(-32768, 32767), min_size=1, max_size=1500),
)
def test_upload_is_exact_or_a_typed_error_under_any_faults(seed, drop, corrupt, values):
    from experiment.display.emulator import EmulatorConfig, EmulatorCore
    from experiment.display.serial_link import DeviceError, SerialDisplay
    from experiment.display.table import DisplayTable

    core = EmulatorCore(EmulatorConfig(drop_rate=drop, corrupt_rate=corrupt, seed=seed))
    d = SerialDisplay(
        "test://core",
        port_factory=lambda: CorePort(core),
        timeout=0.004,
        min_timeout=0.002,
        retries=8,
        auto_heartbeat=False,
    )
    table = DisplayTable(np.asarray(values, np.int16), 5.0, 1e-3)
    try:
        d.open()
        rep = d.upload(1, table, readback=True)
    except DeviceError:
        assert 1 not in core.tables or np.array_equal(core.tables[1].data, table.heights)
        return
    assert rep["verified"] == "readback"
    assert np.array_equal(core.tables[1].data, table.heights)  # never a wrong table


@pytest.mark.filterwarnings("ignore:set(Daemon|Name):DeprecationWarning")  # pyserial 3.5
def test_an_rfc2217_port_opens_without_a_write_timeout():
    """pyserial's RFC 2217 client raises NotImplementedError for a write timeout, which
    escaped as a traceback: a server that completes the negotiation (pyserial's own
    PortManager) must give an open port."""
    import socket
    import threading

    import serial
    import serial.rfc2217

    from experiment.display.link import open_port

    srv = socket.create_server(("127.0.0.1", 0))
    url = f"rfc2217://127.0.0.1:{srv.getsockname()[1]}"

    class _Conn:
        def __init__(self, sock: socket.socket) -> None:
            self.sock = sock

        def write(self, data: bytes) -> None:
            self.sock.sendall(data)

    def serve() -> None:
        conn, _ = srv.accept()
        with conn:
            mgr = serial.rfc2217.PortManager(serial.serial_for_url("loop://"), _Conn(conn))
            while data := conn.recv(4096):
                for _ in mgr.filter(data):
                    pass

    threading.Thread(target=serve, daemon=True).start()
    port = open_port(url, timeout=0.05)
    try:
        assert port.is_open and port.timeout == 0.05
    finally:
        port.close()
        srv.close()


def test_a_flood_of_unsolicited_frames_is_kept_within_bounds(monkeypatch):
    """Empty telemetry frames are not kept at all; telemetry is bounded by frames as well as
    records, and fault reports by the newest few (the host raises one at its next request)."""
    from experiment.display import link as linkmod

    monkeypatch.setattr(linkmod, "_MAX_TELEMETRY_FRAMES", 50)
    empty = encode_frame(0, m.Telemetry.TYPE, m.Telemetry().encode())
    one = encode_frame(0, m.Telemetry.TYPE, m.Telemetry(np.zeros(1, m.TELEMETRY_DTYPE)).encode())
    fault = encode_frame(0, m.FaultReport.TYPE, m.FaultReport(1, "heartbeat").encode())

    def respond(n, fr):
        return (empty + one + fault) * 200 + ack(fr)

    link = Link(ScriptedPort(respond))
    link.request(m.Ping())
    assert len(link.telemetry) == 50 and link.telemetry_records == 50
    assert len(link.faults) == linkmod._MAX_FAULTS < 200
    assert link.take_telemetry().size == 50 and link.telemetry_records == 0
