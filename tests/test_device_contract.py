"""What every device does at the other end of the driver, run against both devices: the
Python emulator (``vibrotex emulator``) and the firmware's host build (``vibrotex-device``),
each in its own process, over TCP and a pty.

The device check passes through 5 % dropped and 5 % corrupted frames; a pulled TCP link is a
typed error, and the reconnect uploads the tables again (bit for bit, as recorded); a stalled
device is a timeout and the output ends at zero; a pty that goes away is a typed error.
Device-specific behaviour stays in test_driver_process.py and test_firmware_device.py.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import pytest
from firmware_tools import check_record, start_process, stop_processes

from experiment.display.base import open_display
from experiment.display.emulator import read_record
from experiment.display.serial_link import DeviceDisconnected, DeviceTimeout

CLI = [sys.executable, "-m", "experiment.cli"]
#: What each device calls itself in the handshake.
NAMES = {"emulator": "vibrotex-emulator", "firmware": "vibrotex-device"}


@dataclass
class Device:
    kind: str
    start: Callable[..., tuple[str, subprocess.Popen]]


@pytest.fixture(params=sorted(NAMES))
def device(request):
    """Starts the device of the parameter's kind (the firmware build skips without a C
    compiler); every process is stopped afterwards."""
    if request.param == "firmware":
        cmd = [str(request.getfixturevalue("firmware_build") / "vibrotex-device")]
    else:
        cmd = [*CLI, "emulator"]
    procs: list = []
    yield Device(request.param, lambda *a: start_process([*cmd, *a], procs, NAMES[request.param]))
    stop_processes(procs)


def stop(p):
    p.terminate()
    p.wait(5)


def _check(url: str) -> dict:
    proc = subprocess.run(
        # about the link: a time-shared device misses deadlines and lags as the machine's
        # load says (test_session_checks.py tests both limits)
        [*CLI, "device", "check", "--device", url, "--json", "--quiet"]
        + ["--max-missed-fraction", "1", "--max-latency-ms", "1000"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_device_check_passes_at_5_percent_drops_and_corruption(device):
    url, _ = device.start("--drop-rate", "0.05", "--corrupt-rate", "0.05", "--seed", "11")
    r = _check(url)
    assert r["passed"] and r["retries"] > 0 and r["bad_frames_received"] > 0
    assert r["capabilities"]["name"] == NAMES[device.kind]
    assert r["command_rtt_ms"]["n"] >= 1000 and r["position_to_output_ms"]["n"] >= 1000
    assert r["position_to_output_ms"]["p99"] < r["max_latency_ms"] == 1000.0
    assert r["upload"]["verified"] == "readback"


@pytest.mark.slow
def test_device_check_over_a_pty(device):
    url, _ = device.start("--pty")
    r = _check(url)
    assert r["passed"] and r["telemetry_records"] >= 1000
    assert r["capabilities"]["name"] == NAMES[device.kind]


def test_tcp_disconnect_is_typed_error_then_reconnect_reuploads(device, tmp_path, table):
    rec = tmp_path / "rec.jsonl"
    url, p = device.start("--disconnect-after", "0.6", "--record", str(rec))
    d = open_display(url)
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected):
        while time.monotonic() - t0 < 5:
            d.ping()
            time.sleep(0.005)
    assert time.monotonic() - t0 < 0.6 + 2.0
    assert d.state.startswith("fault")
    d.reconnect()  # a new connection: tables uploaded again, slot reselected
    assert d.status()["slot"] == 0
    d.close()
    stop(p)
    r = check_record(rec, table, n_tables=2)
    assert [f["fault"] for f in r["faults"]][:1] == ["link_lost"]
    assert r["out"][-1] == 0


@pytest.mark.slow
def test_stall_times_out_and_the_output_ends_at_zero(device, tmp_path, table):
    rec = tmp_path / "rec.jsonl"
    url, p = device.start("--stall-ms", "1500", "--stall-after", "0.4", "--record", str(rec))
    d = open_display(url, heartbeat_ms=0, timeout=0.05, retries=3)
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout):
        while time.monotonic() - t0 < 5:
            d.ping()
    assert time.monotonic() - t0 < 0.4 + 1.5
    time.sleep(1.6)  # the stall ends; the device reads the driver's Stop
    st = d.status()
    assert st["state"] == "idle" and st["output"] == 0
    assert st["missed_deadlines"] > 0  # the frozen refreshes were counted
    d.close()
    stop(p)
    assert read_record(rec)["out"][-1] == 0


def test_pty_disconnect_is_a_typed_error(device):
    url, _ = device.start("--pty", "--disconnect-after", "0.4")
    d = open_display(url, heartbeat_ms=0)
    d.open()
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected):  # EIO on the pty
        while time.monotonic() - t0 < 5:
            d.ping()
            time.sleep(0.005)
    assert time.monotonic() - t0 < 0.4 + 2.0
    d.close()
