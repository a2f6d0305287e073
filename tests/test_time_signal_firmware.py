"""Extension 1 (the time-signal mode) against the firmware's host build, a version-1 device.

The C firmware (``firmware/``, issue 15) implements the wire protocol's base version only. The
driver offers extension 1 in a longer ``Hello``; the firmware refuses that body with
``Ack(BAD_LENGTH)``, the driver repeats the plain ``Hello`` and gets the plain ``Caps``: the
handshake succeeds, tables play by position as before, and only ``PlaySignal`` is refused, by
the driver before it is sent and by the firmware (``UNKNOWN_TYPE``) if it were. A threshold
session on such a device stops in its preflight with one line and writes no session file.
The device runs in its own process, as a board would at the other end of a cable.
"""

from __future__ import annotations

import base64
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from firmware_tools import read_events, start_device, stop_processes

from experiment.codec.textures import Texture
from experiment.display import messages as m
from experiment.display.base import open_display, signal_rate_hz
from experiment.display.framing import Frame, FrameDecoder
from experiment.display.serial_link import DeviceFault, SerialDisplay
from experiment.display.signal import make_signal, sine_burst_um
from experiment.display.table import make_table

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "experiment.cli"]


@pytest.fixture(scope="module")
def binary(firmware_build):
    return firmware_build / "vibrotex-device"


@pytest.fixture
def device(binary):
    procs: list = []
    yield lambda *args: start_device(binary, *args, procs=procs)
    stop_processes(procs)


def _frames(events: list[dict], kind: str) -> list[Frame]:
    dec, out = FrameDecoder(), []
    for ev in events:
        if ev["event"] == kind:
            out += [f for f in dec.feed(base64.b64decode(ev["data"])) if isinstance(f, Frame)]
    return out


@pytest.mark.slow
def test_the_driver_falls_back_to_version_1_on_the_firmware(device, tmp_path) -> None:
    rec = tmp_path / "device.jsonl"
    url, p = device("--listen", "127.0.0.1:0", "--record", str(rec))
    d = open_display(url)
    caps = d.open()
    try:
        assert caps["name"] == "vibrotex-device" and caps["protocol"] == 1
        assert caps["features"] == [] and caps["signal_rate_hz"] is None
        assert signal_rate_hz(caps) is None
        # the base protocol works as before: a texture table uploads and plays by position
        tex = Texture(np.sin(np.arange(4000) * 0.07) * 3.0, dx_um=0.5, name="sine")
        assert (
            d.upload(0, make_table(tex, v_min_mm_s=20, v_max_mm_s=200), readback=True)["verified"]
            == "readback"
        )
        d.select(0)
        d.play()
        assert d.status()["state"] == "playing"
        d.stop(20)
        # a signal uploads like any table, but the driver refuses to play it by time
        assert isinstance(d, SerialDisplay)
        d.upload(1, make_signal(sine_burst_um(250.0, 1.0, 0.1, 0.02, 3000), 3000))
        d.select(1)
        with pytest.raises(DeviceFault, match="no time-signal mode"):
            d.play_signal()
    finally:
        d.close()
    time.sleep(0.1)
    p.terminate()
    p.wait(5)
    events = read_events(rec)
    rx = [f for f in _frames(events, "rx") if f.type == m.Hello.TYPE]
    tx = _frames(events, "tx")
    assert [len(f.body) for f in rx[:2]] == [8, 4]  # offered extension 1, then the plain Hello
    (first,) = [f for f in tx if f.seq == rx[0].seq]
    ack = m.decode_message(first.type, first.body)
    assert isinstance(ack, m.Ack) and ack.status == m.Status.BAD_LENGTH
    (second,) = [f for f in tx if f.seq == rx[1].seq]
    plain = m.decode_message(second.type, second.body)
    assert isinstance(plain, m.Caps) and plain.features is None
    assert not any(f.type == m.PlaySignal.TYPE for f in _frames(events, "rx"))


@pytest.mark.slow
def test_the_firmware_refuses_play_signal_as_an_unknown_type(device, tmp_path) -> None:
    """What a host that sent PlaySignal anyway would get: UNKNOWN_TYPE, the output untouched."""
    url, _ = device("--listen", "127.0.0.1:0")
    d = SerialDisplay(url)
    d.open()
    try:
        reply = d.link.request(m.PlaySignal())  # type: ignore[union-attr]
        assert isinstance(reply, m.Ack) and reply.status == m.Status.UNKNOWN_TYPE
        assert d.status()["state"] == "idle"
    finally:
        d.close()


@pytest.mark.slow
def test_a_threshold_session_on_the_firmware_stops_in_its_preflight(device, tmp_path) -> None:
    url, _ = device("--listen", "127.0.0.1:0")
    data = tmp_path / "ds"
    proc = subprocess.run(
        [
            *CLI,
            "run",
            str(ROOT / "protocols" / "thresholds.yaml"),
            "--participant",
            "F01",
            "--device",
            url,
            "--responses",
            "simulated",
            "--no-device-check",
            "--data",
            str(data),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "no time-signal mode" in lines[0] and "extension 1" in lines[0]
    assert not list(data.rglob("*_data.csv")) and not list(data.rglob("*.json"))
