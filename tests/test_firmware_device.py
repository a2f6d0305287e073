"""The host build of the firmware (``vibrotex-device``) against vibrotex's driver, over TCP and a pty.

The device runs in its own process, as a board would on the other end of a cable; the driver is
the project's own (:mod:`experiment.display.serial_link`). Everything the host build received
is replayed through the Python emulator at the same refreshes (:func:`firmware_tools.replay`):
both must have sent the same replies and rendered the same output, sample by sample within
one count (``compare_outputs`` in firmware_tools gives the reasons for that count; the
in-process tests in test_firmware_core.py show it happens only at half-count ties). Uploads are
verified bit for bit; a silent host gets the heartbeat ramp to zero. The faults both devices
share (drops, corruption, a pulled link, a stall, the device check) are tested against both in
test_device_contract.py.
"""

from __future__ import annotations

import base64
import json
import os
import socket
import subprocess
import sys
import time
from fractions import Fraction

import numpy as np
import pytest
from firmware_tools import (
    FIRMWARE,
    compare_replay,
    device_caps,
    exact_height,
    grid_trajectory,
    read_events,
    replay,
    start_device,
    stop_processes,
)

from experiment.codec.textures import Texture
from experiment.display import messages as m
from experiment.display.base import open_display
from experiment.display.emulator import read_record
from experiment.display.serial_link import DeviceFault
from experiment.display.signal import make_signal, sine_burst_um
from experiment.display.table import make_table

CLI = [sys.executable, "-m", "experiment.cli"]
FS = 3000


@pytest.fixture(scope="module")
def binary(firmware_build):
    return firmware_build / "vibrotex-device"


@pytest.fixture
def device(binary):
    procs: list = []
    yield lambda *args: start_device(binary, *args, procs=procs)
    stop_processes(procs)


def transport_args(transport: str) -> list[str]:
    if transport == "pty" and not hasattr(os, "openpty"):
        pytest.skip("no pty on this platform")
    return ["--pty"] if transport == "pty" else ["--listen", "127.0.0.1:0"]


def stop(p):
    p.terminate()
    p.wait(5)


@pytest.mark.slow
def test_make_firmware_builds_the_host_build_at_its_documented_path(binary):
    # binary (the fixture) is built elsewhere; this is the one-command build of the README
    proc = subprocess.run(
        ["make", "-s", "firmware"], cwd=FIRMWARE.parent, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    built = FIRMWARE / "build" / "vibrotex-device"
    assert built.is_file() and os.access(built, os.X_OK)
    caps = subprocess.run([str(built), "--caps"], capture_output=True, text=True, timeout=30)
    assert json.loads(caps.stdout) == device_caps(binary)


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_a_driven_session_replays_identically_through_the_emulator(
    device, binary, tmp_path, table, transport
):
    traj = grid_trajectory(tmp_path / "traj.csv", 30.0)
    rec = tmp_path / "device.jsonl"
    url, p = device(*transport_args(transport), "--trajectory", str(traj), "--record", str(rec))
    assert url.startswith("socket://127.0.0.1:") if transport == "tcp" else url.startswith("/dev/")
    other = make_table(
        Texture(np.sin(np.arange(4000) * 0.07) * 3.0, dx_um=0.5, name="sine"),
        v_min_mm_s=20,
        v_max_mm_s=200,
    )
    d = open_display(url)
    caps = d.open()
    assert caps["name"] == "vibrotex-device" and caps["max_table"] == 8192
    assert d.upload(0, table, readback=True)["verified"] == "readback"
    d.upload(3, other)
    d.select(0)
    d.set_telemetry(5)
    d.play()
    time.sleep(0.3)
    d.select(3)  # switch tables while playing
    time.sleep(0.2)
    st = d.status()
    assert st["state"] == "playing" and st["slot"] == 3
    d.stop(30)
    time.sleep(0.1)
    # extension 1: a burst played by time, ending by itself; then by position again
    assert caps["features"] == ["time_signal"] and caps["signal_rate_hz"] == FS
    sig = make_signal(sine_burst_um(250.0, 1.0, 0.1, 0.02, FS), FS)
    d.upload(5, sig)
    d.select(5)
    d.play_signal()
    time.sleep(0.25)
    assert d.status()["state"] == "idle"
    d.play_signal()  # and one cut short by Stop
    time.sleep(0.03)
    d.stop(10)
    d.select(0)
    d.play()
    time.sleep(0.1)
    d.set_telemetry(0)
    d.close()  # Stop(20), then the port closes (TCP: the device loses the link)
    time.sleep(0.1)
    stop(p)

    r = replay(rec, traj, device_caps(binary), tmp_path)
    fw = r["firmware"]
    tables = [table, other, sig]
    assert [t["data"] for t in fw["tables"]] == [t.to_bytes() for t in tables]  # bit for bit
    assert [t["crc32"] for t in fw["tables"]] == [t.crc32 for t in tables]
    assert compare_replay(r) > 1800  # at least the 0.6 s of sleeps above, at 3 kHz
    # the first burst: every sample once, at consecutive refreshes, then idle
    out, index = fw["out"], fw["index"]  # the rendered refreshes, in order
    h = sig.heights
    starts = [i for i in range(out.size - h.size) if np.array_equal(out[i : i + h.size], h)]
    assert len(starts) == 1 and np.all(np.diff(index[starts[0] : starts[0] + h.size]) == 1)
    assert sum(1 for f in r["firmware_frames"] if f.type == m.Telemetry.TYPE) > 10
    assert fw["out"][-1] == 0  # ramped to zero at the end


def test_a_second_connection_is_refused_and_the_host_keeps_the_device(device):
    # the emulator's rule (issue 10): one host at a time; an intruder is closed at once
    url, p = device("--listen", "127.0.0.1:0")
    host, port = url.removeprefix("socket://").rsplit(":", 1)
    d = open_display(url, heartbeat_ms=0)
    d.open()
    try:
        d.ping()
        intruder = socket.create_connection((host, int(port)), timeout=5)
        intruder.settimeout(5)
        assert intruder.recv(16) == b""  # closed by the device, not served
        intruder.close()
        for _ in range(5):
            d.ping()  # a device that replaced its host would have cut this link
        assert d.status()["state"] == "idle"
    finally:
        d.close()
    again = open_display(url, heartbeat_ms=0)  # the place is free once the host left
    again.open()
    again.ping()
    again.close()
    stop(p)
    assert "refused 1 connection(s)" in p.stderr.read()


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_heartbeat_ramps_to_zero_on_a_silent_host(device, tmp_path, table, transport):
    rec = tmp_path / "rec.jsonl"
    url, p = device(*transport_args(transport), "--record", str(rec))
    d = open_display(url, heartbeat_ms=100, auto_heartbeat=False)
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    time.sleep(0.5)  # silence: no heartbeat for 100 ms
    st = d.status()
    assert (st["state"], st["fault"], st["output"]) == ("fault", "heartbeat", 0)
    assert [f.fault for f in d.link.faults] == [m.Fault.HEARTBEAT]  # the FaultReport came
    with pytest.raises(DeviceFault, match="heartbeat"):
        d.play()  # the driver raises the report once
    with pytest.raises(DeviceFault, match="FAULT_ACTIVE"):
        d.play()  # the device refuses to play until the fault is cleared
    d.clear_fault()
    d.play()
    d.close()
    stop(p)
    events = read_events(rec)
    r = read_record(rec)
    assert [f["fault"] for f in r["faults"]][:1] == ["heartbeat"]
    # the ramp: from the last frame before the silence (the Play), 100 ms, then 20 ms to 0
    fault_at = next(i for i, ev in enumerate(events) if ev["event"] == "fault")
    k_last = [ev["k"] for ev in events[:fault_at] if ev["event"] == "rx"][-1]
    expiry = 2 * k_last - 1 + 100 * 6  # half refresh periods
    heights = np.frombuffer(r["tables"][0]["data"], "<i2")
    out = dict(zip(r["index"].tolist(), r["out"].tolist(), strict=True))
    pos = dict(zip(r["index"].tolist(), r["pos_nm"].tolist(), strict=True))
    ramp = [k for k in range(expiry // 2 + 1, expiry // 2 + 62)]
    assert all(k in out for k in ramp) and out[ramp[-1]] == 0
    assert ramp[-1] + 1 not in out or out[ramp[-1] + 1] == 0
    for k in ramp:
        gain = max(Fraction(0), 1 - Fraction(2 * k - expiry, 120))
        exact = exact_height(heights, table.dx_um, pos[k]) * gain
        assert abs(out[k] - exact) <= Fraction(1, 2) + Fraction(1, 2**15), (k, out[k])
    before = [k for k in out if k <= expiry // 2 and k > k_last]
    assert before and all(
        out[k] == round(exact_height(heights, table.dx_um, pos[k])) for k in before
    )


def test_caps_option_tells_what_the_handshake_tells(device, binary):
    caps = device_caps(binary)
    url, _ = device()
    d = open_display(url)
    got = d.open()
    d.close()
    for key in ("name", "refresh_hz", "dac_bits", "travel_um", "max_table", "max_chunk", "slots"):
        assert got[key] == caps[key], key
    assert got["deadline_us"] == caps["deadline_us"] and got["protocol"] == m.PROTOCOL_VERSION
    assert got["features"] == caps["features"] == ["time_signal"]  # extension 1, negotiated
    assert got["signal_rate_hz"] == caps["signal_rate_hz"] == caps["refresh_hz"]
    assert caps["table_bytes"] == (caps["slots"] + 1) * caps["max_table"] * 2


@pytest.mark.parametrize(
    "args",
    [
        ["--listen", "nonsense"],
        ["--drop-rate", "1.5"],
        ["--listen", "127.0.0.1:99999"],
        ["--trajectory", "/nonexistent.csv"],
        ["--slots", "4"],
        ["--pty", "--listen", "127.0.0.1:0"],
        ["--speed", "fast"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(binary, args):
    proc = subprocess.run([str(binary), *args], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and "error" in proc.stderr


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x,y\n0,1\n1,2\n", "header"),
        ("t_s,x_mm\n0,1\n", "two rows"),
        ("t_s,x_mm\n0,1\n0,2\n", "increase"),
        ("t_s,x_mm\n0,1\n1,nan\n", "finite"),
        ("t_s,x_mm\n0,1\n1,abc\n", "two numbers"),
    ],
)
def test_bad_trajectories_exit_2_with_the_emulators_reasons(binary, tmp_path, text, message):
    traj = tmp_path / "t.csv"
    traj.write_text(text)
    proc = subprocess.run(
        [str(binary), "--trajectory", str(traj)], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 2 and message in proc.stderr
    emu = subprocess.run(
        [*CLI, "emulator", "--trajectory", str(traj)], capture_output=True, text=True, timeout=30
    )
    assert emu.returncode == 2 and message in emu.stderr  # the same refusal


def test_record_is_the_emulators_format(device, tmp_path, table):
    rec = tmp_path / "rec.jsonl"
    url, p = device("--record", str(rec))
    d = open_display(url)
    d.open()
    d.upload(2, table)
    d.select(2)
    d.play()
    time.sleep(0.2)
    d.close()
    stop(p)
    r = read_record(rec)
    (t,) = r["tables"]
    assert (t["slot"], t["n"], t["dx_um"], t["um_per_count"]) == (
        2,
        table.n,
        table.dx_um,
        table.um_per_count,
    )
    assert base64.b64decode(
        [e for e in read_events(rec) if e["event"] == "table"][0]["data_b64"]
    ) == (table.to_bytes())
    assert r["out"].size > 300 and np.all(np.diff(r["index"]) >= 1)
    pos = r["pos_nm"] / 1e6
    assert 20.0 - 1e-6 <= pos.min() and pos.max() <= 60.0 + 1e-6  # 40 mm strokes, 80 mm guide
