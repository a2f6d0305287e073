"""Issue 10: devices that misbehave (fault floods, hostile capabilities, a second host)."""

from __future__ import annotations

import io
import json
import select
import socket
import subprocess
import sys
import time

import pytest
from test_runner_fakes import FakeStimulus, make_stimuli, make_trials, run_options

from experiment.display import messages as m
from experiment.display.emulator import EmulatorConfig, LoopPort
from experiment.display.framing import Frame, FrameDecoder, encode_frame
from experiment.display.serial_link import DeviceFault, SerialDisplay
from experiment.display.table import make_table
from experiment.errors import StorageError
from experiment.session.plan import SessionPlan
from experiment.session.responses import SimulatedResponses
from experiment.session.runner import SessionRunner
from experiment.session.storage import Storage, read_journal


class _FloodingPort(LoopPort):
    """An emulated device that sends a fault report with every request it receives."""

    def __init__(self) -> None:
        super().__init__(EmulatorConfig(), timeout=0.01)
        core = self.core
        receive = core.receive

        def flood(data: bytes, now: float) -> None:
            core._send_async(m.FaultReport(int(m.Fault.TRAVEL), "travel"))
            receive(data, now)

        core.receive = flood  # type: ignore[method-assign]


def test_a_device_that_floods_fault_reports_ends_in_a_saved_abort(tmp_path):
    fakes, ids = make_stimuli()
    stim = {
        k: FakeStimulus(make_table(v.texture, v_min_mm_s=10, v_max_mm_s=200), v.texture)
        for k, v in fakes.items()
    }
    trials = make_trials(ids)
    plan = SessionPlan(
        study="storm",
        subject="P01",
        session=1,
        trials=tuple(trials),
        stimulus_s=0.05,
        isi_s=0.01,
        iti_s=0.0,
        break_s=0.01,
    )
    opened = []

    def connect():
        if len(opened) > 40:  # v1 cycled on (383 times in 120 s)
            raise RuntimeError("still reconnecting: the fault storm was not stopped")
        d = SerialDisplay("loop://", port_factory=_FloodingPort, heartbeat_ms=0, timeout=0.05)
        d.open()
        opened.append(d)
        return d

    writer = Storage(tmp_path).create_session("storm", "P01", 1, {"status": "running"})
    first = connect()
    runner = SessionRunner(
        plan,
        stim,
        first,
        connect,
        SimulatedResponses(rate=lambda t, s: (0, 0.5)),
        writer,
        out=io.StringIO(),
        heartbeat_s=0.01,
        capabilities=first.capabilities(),
    )
    t0 = time.monotonic()
    result = runner.run()
    writer.close()
    for d in opened:
        d.close()
    from experiment.session.faults import FAULT_STORM

    assert result.status == "aborted" and result.completed == 0
    assert result.faults == FAULT_STORM + 1 and time.monotonic() - t0 < 30
    journal = read_journal(writer.paths.journal)
    assert journal[-1]["event"] == "abort" and journal[-1]["reason"] == "fault storm"
    assert "FAULT STORM" in runner.out.getvalue()


class _HelloOnlyPort:
    """A device that answers Hello with the given capabilities (and nothing else)."""

    def __init__(self, caps: m.Caps) -> None:
        self.caps = caps
        self.timeout = 0.01
        self._out = b""
        self._decoder = FrameDecoder()

    def write(self, data: bytes) -> int:
        for fr in self._decoder.feed(bytes(data)):
            if isinstance(fr, Frame) and fr.type == m.Hello.TYPE:
                self._out += encode_frame(fr.seq, m.Caps.TYPE, self.caps.encode())
        return len(data)

    def read(self, size: int = 1) -> bytes:
        data, self._out = self._out[:size], self._out[size:]
        return data

    @property
    def in_waiting(self) -> int:
        return len(self._out)

    def reset_input_buffer(self) -> None:
        self._out = b""

    def close(self) -> None:
        pass


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("refresh_hz", float("nan"), "refresh_hz nan"),
        ("travel_um", float("inf"), "travel_um inf"),
        ("slots", 0, "slots 0"),
        ("name", "evil\x1b[2J", "not printable"),
    ],
)
def test_unusable_capabilities_are_refused_at_the_handshake(field, value, match):
    from dataclasses import replace

    caps = replace(m.Caps(), **{field: value})
    d = SerialDisplay("loop://", port_factory=lambda: _HelloOnlyPort(caps), heartbeat_ms=0)
    with pytest.raises(DeviceFault, match=match):
        d.open()  # v1: accepted, and NaN was written into the session JSON
    d.close()
    ok = SerialDisplay("loop://", port_factory=lambda: _HelloOnlyPort(m.Caps()), heartbeat_ms=0)
    assert ok.open()["refresh_hz"] == 3000.0
    ok.close()


def test_session_metadata_is_strict_json(tmp_path):
    w = Storage(tmp_path).create_session("strict", "P01", 1, {"status": "running"})
    with pytest.raises(StorageError, match="NaN"):
        w.write_metadata(device={"handshake": {"refresh_hz": float("nan")}})
    w.close()
    json.loads(w.paths.meta.read_text(), parse_constant=lambda c: pytest.fail(c))


@pytest.fixture
def emulator_url():
    p = subprocess.Popen(
        [sys.executable, "-m", "experiment.cli", "emulator"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready, _, _ = select.select([p.stdout], [], [], 20.0)
        assert ready, "emulator did not announce its URL"
        yield p.stdout.readline().strip()
    finally:
        p.terminate()
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
        p.stdout.close()
        p.stderr.close()


def test_a_second_connection_is_refused_and_the_host_keeps_the_device(emulator_url):
    host, port = emulator_url.removeprefix("socket://").rsplit(":", 1)
    d = SerialDisplay(emulator_url, heartbeat_ms=0)
    d.open()
    try:
        d.ping()
        intruder = socket.create_connection((host, int(port)), timeout=5)
        intruder.settimeout(5)
        assert intruder.recv(16) == b""  # closed by the emulator at once
        intruder.close()
        for _ in range(5):
            d.ping()  # v1: the intruder had replaced the host, whose link was cut
        assert d.status()["state"] == "idle"
        other = SerialDisplay(emulator_url, heartbeat_ms=0, timeout=0.05, retries=1)
        with pytest.raises(Exception, match="another host"):
            other.open()
    finally:
        d.close()
    again = SerialDisplay(emulator_url, heartbeat_ms=0)  # the place is free once it left
    again.open()
    again.ping()
    again.close()


def test_waiting_for_telemetry_stops_when_none_arrives():
    """A device that sends no telemetry holds collect_telemetry for ``idle_seconds``, not
    for the window its claimed refresh rate sets (3,000 s for 1,000 records at 1 Hz)."""
    d = SerialDisplay("loop://", heartbeat_ms=0)
    d.open()
    try:
        d.set_telemetry(0)  # nothing will come
        t0 = time.monotonic()
        rec = d.collect_telemetry(1000, max_seconds=60.0, idle_seconds=0.3)
        waited = time.monotonic() - t0
    finally:
        d.close()
    assert rec.size == 0 and 0.3 <= waited < 30.0


def test_a_display_that_comes_back_otherwise_is_a_failed_reconnect():
    """A reconnect that reaches a display with fewer slots, a smaller table or another rate
    is refused (the runner then asks again, or aborts and saves), not taken on until its next
    upload fails outside the fault handling."""
    from experiment.display.base import open_display
    from experiment.errors import VibrotexError
    from experiment.session.preflight import changed_device, reconnect_checked

    first = open_display("loop://")
    caps = first.open()
    first.close()
    assert changed_device(caps, {**caps, "url": "socket://elsewhere"}) is None
    for url, field in [
        ("loop://?slots=2", "slots: 8 at the start, 2 now"),
        ("loop://?max_table=100", "max_table"),
        ("loop://?refresh_hz=2000", "refresh_hz: 3000.0 at the start, 2000.0 now"),
    ]:
        with pytest.raises(VibrotexError, match=field):
            reconnect_checked(url, caps)
    again = reconnect_checked("loop://?seed=5", caps)  # the same display (another noise seed)
    assert again.state == "idle"
    again.close()


@pytest.mark.parametrize(
    ("url", "match"),
    [
        ("loop://?slots=1", "needs 2 table slots .* the display has 1"),
        (
            "loop://?refresh_hz=2000",
            "refreshes at 2000 Hz, and the protocol's tables are made for 3000",
        ),
    ],
)
def test_a_display_the_protocol_does_not_describe_fails_the_preflight(tmp_path, url, match):
    from experiment.errors import VibrotexError
    from experiment.session.orchestrate import run_protocol

    opts = run_options(tmp_path, device=url)
    with pytest.raises(VibrotexError, match=f"preflight failed: handshake: .*{match}"):
        run_protocol(opts, out=io.StringIO())
    assert not (tmp_path / "ds" / "data").exists() or not any((tmp_path / "ds" / "data").iterdir())
