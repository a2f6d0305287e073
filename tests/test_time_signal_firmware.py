"""Extension 1 (the time-signal mode) against the firmware's host build, with and without it.

The C firmware (``firmware/``) implements extension 1 of the wire protocol (section 8): the
driver negotiates it, uploads a burst and plays it by time; the host build's record, replayed
through the Python emulator, has the same replies and the same output sample by sample, and
the burst is every sample once at consecutive refreshes. A whole threshold session (the shipped
``protocols/thresholds.yaml``, simulated answers) runs on it over TCP.

Built with ``-DVT_NO_TIME_SIGNAL`` it is a device of version 1 without extensions. The driver
offers extension 1 in a longer ``Hello``; that firmware refuses the body with
``Ack(BAD_LENGTH)``, the driver repeats the plain ``Hello`` and gets the plain ``Caps``: the
handshake succeeds, tables play by position as before, and only ``PlaySignal`` is refused, by
the driver before it is sent and by the firmware (``UNKNOWN_TYPE``) if it were. A threshold
session on such a device stops in its preflight with one line and writes no session file.
The device runs in its own process, as a board would at the other end of a cable.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from firmware_tools import (
    build,
    compare_replay,
    device_caps,
    grid_trajectory,
    read_events,
    replay,
    start_device,
    stop_processes,
)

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


@pytest.fixture(scope="module")
def v1_binary(tmp_path_factory):
    """The host build without extension 1 (a version-1 device)."""
    dest = tmp_path_factory.mktemp("firmware-v1")
    return build(dest, "all", "DEFS=-DVT_NO_TIME_SIGNAL") / "vibrotex-device"


@pytest.fixture
def device(binary):
    procs: list = []
    yield lambda *args: start_device(binary, *args, procs=procs)
    stop_processes(procs)


@pytest.fixture
def v1_device(v1_binary):
    procs: list = []
    yield lambda *args: start_device(v1_binary, *args, procs=procs)
    stop_processes(procs)


def _frames(events: list[dict], kind: str) -> list[Frame]:
    dec, out = FrameDecoder(), []
    for ev in events:
        if ev["event"] == kind:
            out += [f for f in dec.feed(base64.b64decode(ev["data"])) if isinstance(f, Frame)]
    return out


@pytest.mark.slow
def test_the_driver_falls_back_to_version_1_on_the_firmware(v1_device, v1_binary, tmp_path) -> None:
    caps = device_caps(v1_binary)
    assert caps["features"] == [] and caps["signal_rate_hz"] is None
    rec = tmp_path / "device.jsonl"
    url, p = v1_device("--listen", "127.0.0.1:0", "--record", str(rec))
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
def test_the_firmware_refuses_play_signal_as_an_unknown_type(v1_device, tmp_path) -> None:
    """What a host that sent PlaySignal anyway would get: UNKNOWN_TYPE, the output untouched."""
    url, _ = v1_device("--listen", "127.0.0.1:0")
    d = SerialDisplay(url)
    d.open()
    try:
        reply = d.link.request(m.PlaySignal())  # type: ignore[union-attr]
        assert isinstance(reply, m.Ack) and reply.status == m.Status.UNKNOWN_TYPE
        assert d.status()["state"] == "idle"
    finally:
        d.close()


@pytest.mark.slow
def test_a_threshold_session_on_the_firmware_stops_in_its_preflight(v1_device, tmp_path) -> None:
    url, _ = v1_device("--listen", "127.0.0.1:0")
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


# --------------------------------------------------------------------------- with extension 1


@pytest.mark.slow
def test_the_firmware_plays_a_signal_by_time_as_the_emulator(device, binary, tmp_path) -> None:
    caps = device_caps(binary)
    assert caps["features"] == ["time_signal"] and caps["signal_rate_hz"] == caps["refresh_hz"]
    fs = caps["signal_rate_hz"]
    traj = grid_trajectory(tmp_path / "traj.csv", 30.0)
    rec = tmp_path / "device.jsonl"
    url, p = device("--listen", "127.0.0.1:0", "--trajectory", str(traj), "--record", str(rec))
    d = SerialDisplay(url)
    got = d.open()
    assert got["features"] == ["time_signal"] and signal_rate_hz(got) == fs
    sig = make_signal(sine_burst_um(160.0, 2.0, 0.2, 0.03, fs), fs)
    d.upload(1, sig, readback=True)
    d.select(1)
    d.set_telemetry(4)
    d.play_signal()
    deadline = time.monotonic() + 20.0
    while d.status()["state"] != "idle":  # it ends by itself
        assert time.monotonic() < deadline, "the signal did not end"
        time.sleep(0.02)
    d.set_telemetry(0)
    d.close()
    time.sleep(0.1)
    p.terminate()
    p.wait(5)
    r = replay(rec, traj, caps, tmp_path)
    assert compare_replay(r) == sig.n  # only the burst was rendered, each refresh alike
    fw = r["firmware"]
    assert np.array_equal(fw["out"], sig.heights)  # every sample once, in order ...
    assert np.all(np.diff(fw["index"]) == 1)  # ... at consecutive refreshes
    acks = [
        m.decode_message(f.type, f.body)
        for f in r["firmware_frames"]
        if isinstance(f, Frame) and f.type == m.Ack.TYPE
    ]
    assert [a.status for a in acks if a.request_type == m.PlaySignal.TYPE] == [m.Status.OK]


@pytest.mark.slow
def test_a_threshold_session_runs_on_the_firmware_over_tcp(device, binary, tmp_path) -> None:
    """The shipped threshold protocol, simulated answers, through the command line: every
    trial is stored, the bursts the device stored are the ones the rows name, and the device's
    traffic replays through the emulator with the same replies and output."""
    from experiment.protocol.model import load_protocol
    from experiment.session.storage import Storage, read_trials
    from experiment.session.threshold_records import THRESHOLD_COLUMNS, parse_threshold_row
    from experiment.session.threshold_run import THRESHOLD_ROWS

    protocol = ROOT / "protocols" / "thresholds.yaml"
    traj = grid_trajectory(tmp_path / "traj.csv", 2.0)  # then held at its last position
    rec = tmp_path / "device.jsonl"
    url, p = device("--listen", "127.0.0.1:0", "--trajectory", str(traj), "--record", str(rec))
    data = tmp_path / "ds"
    proc = subprocess.run(
        [
            *CLI,
            "run",
            str(protocol),
            "--participant",
            "F01",
            "--device",
            url,
            "--responses",
            "simulated",
            "--no-device-check",
            "--time-scale",
            "0.01",
            "--data",
            str(data),
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=500,
    )
    assert proc.returncode == 0, proc.stderr
    time.sleep(0.1)
    p.terminate()
    p.wait(5)
    proto = load_protocol(protocol)
    paths = Storage(data, rows=THRESHOLD_ROWS).paths(proto.study, "F01", 1)
    rows = [parse_threshold_row(r) for r in read_trials(paths.data, THRESHOLD_COLUMNS)]
    assert len(rows) == proto.n_trials() and all(r["status"] == "completed" for r in rows)
    meta = json.loads(paths.meta.read_text())
    assert meta["status"] == "completed"
    assert meta["device"]["handshake"]["features"] == ["time_signal"]
    assert meta["device"]["handshake"]["name"] == "vibrotex-device"
    events = read_events(rec)
    stored = {ev["crc32"] for ev in events if ev["event"] == "table"}
    named = {r["signal_crc32"] for r in rows if r["signal_crc32"] is not None}
    assert named and named <= stored
    plays = [f for f in _frames(events, "rx") if f.type == m.PlaySignal.TYPE]
    assert len(plays) >= len(rows)  # one burst per trial at least (retries included)
    # every burst renders for its interval (5 ms at --time-scale 0.01: 15 refreshes) or more
    assert compare_replay(replay(rec, traj, device_caps(binary), tmp_path)) > 5 * len(rows)
