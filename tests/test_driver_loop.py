"""The driver against the in-process emulator (loop://): the Display seam, typed errors,
zero output after faults, retries and reconnects. Every wait is bounded."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from experiment.codec.textures import Texture
from experiment.display import messages as m
from experiment.display.audio_sink import WavDisplay
from experiment.display.base import Display, open_display
from experiment.display.serial_link import (
    DeviceDisconnected,
    DeviceError,
    DeviceFault,
    DeviceTimeout,
    FrameError,
    SerialDisplay,
)
from experiment.display.table import make_table
from experiment.errors import InputError


@pytest.fixture(scope="module")
def table():
    x = (np.arange(20000) + 0.5) * 0.5
    tex = Texture(2.0 * np.cos(2 * np.pi * 4.0 * x / 1000.0), dx_um=0.5, name="cos4")
    return make_table(tex, v_min_mm_s=10, v_max_mm_s=200)


@pytest.fixture
def opened():
    made = []

    def _open(url="loop://", **kw):
        d = open_display(url, **kw)
        made.append(d)
        d.open()
        return d

    yield _open
    for d in made:
        d.close()


def core_of(d):
    return d.link.port.core


def test_both_displays_satisfy_the_protocol(tmp_path):
    assert isinstance(open_display("loop://"), Display)
    assert isinstance(open_display(f"wav://{tmp_path}/x.wav"), Display)
    assert isinstance(open_display("loop://"), SerialDisplay)
    assert isinstance(open_display(f"wav://{tmp_path}/x.wav"), WavDisplay)


def test_session_upload_play_stop(opened, table):
    d = opened()
    assert d.state == "idle" and d.capabilities()["refresh_hz"] == 3000.0
    rep = d.upload(3, table, readback=True)
    assert rep["verified"] == "readback" and rep["bytes"] == table.nbytes == 16000
    assert rep["raw_bytes"] == 40000 and rep["size_ratio"] == pytest.approx(0.4)
    assert np.array_equal(core_of(d).tables[3].data, table.heights)
    d.select(3)
    d.play()
    assert d.state == "playing"
    time.sleep(0.05)
    st = d.status()
    assert st["state"] == "playing" and st["slot"] == 3
    d.stop()
    time.sleep(0.05)
    assert d.state == "idle" and d.status()["output"] == 0
    d.close()
    assert d.state == "closed"
    d.close()  # idempotent


def test_refused_request_is_a_device_fault_with_zero_output(opened):
    d = opened()
    with pytest.raises(DeviceFault, match="NO_TABLE"):
        d.select(5)
    assert d.state.startswith("fault")
    time.sleep(0.03)
    assert core_of(d).last_output == 0


def test_heartbeat_silence_is_reported_and_output_is_zero(opened, table):
    d = opened(heartbeat_ms=100, auto_heartbeat=False)
    d.upload(0, table)
    d.select(0)
    d.play()
    time.sleep(0.35)  # > heartbeat + ramp
    core = core_of(d)
    assert core.state == m.State.FAULT and core.last_output == 0
    with pytest.raises(DeviceFault, match="heartbeat"):
        d.heartbeat()
    assert d.state.startswith("fault")
    d.clear_fault()
    d.play()  # recovers after acknowledging


def test_auto_heartbeat_keeps_the_device_playing(opened, table):
    d = opened(heartbeat_ms=250)  # the thread speaks after 62 ms of silence
    d.upload(0, table)
    d.select(0)
    d.play()
    time.sleep(0.8)
    assert core_of(d).state == m.State.PLAYING
    d.heartbeat()


def test_drops_and_corruption_are_retried(opened, table):
    d = opened("loop://?drop_rate=0.05&corrupt_rate=0.05&seed=4")
    d.upload(0, table, readback=True)
    for i in range(200):
        d.ping(i)
    assert d.retries_count > 0 and d.state == "idle"


def test_disconnect_is_a_typed_error_within_two_seconds(opened, table):
    d = opened("loop://?disconnect_after_s=0.3", heartbeat_ms=0)
    d.upload(0, table)
    d.select(0)
    d.play()
    core = core_of(d)
    t0 = time.monotonic()
    with pytest.raises(DeviceDisconnected):
        while time.monotonic() - t0 < 5:
            d.ping()
            time.sleep(0.01)
    assert time.monotonic() - t0 < 0.3 + 2.0
    assert d.state.startswith("fault")
    time.sleep(0.05)
    assert core.last_output == 0 and core.fault == m.Fault.LINK_LOST


def test_stall_is_a_timeout_and_the_output_is_made_safe(opened, table):
    d = opened("loop://?stall_ms=1200&stall_after_s=0.2", heartbeat_ms=0, timeout=0.05, retries=3)
    d.upload(0, table)
    d.select(0)
    d.play()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout):
        while time.monotonic() - t0 < 5:
            d.ping()
    assert time.monotonic() - t0 < 0.2 + 1.0
    time.sleep(1.3)  # the stall ends; the device then reads the host's Stop
    core = core_of(d)
    assert core.state == m.State.IDLE and core.last_output == 0


def test_reconnect_reuploads_every_table(opened, table):
    d = opened()
    d.upload(0, table)
    d.upload(2, table)
    d.select(2)
    old = core_of(d)
    d.reconnect()
    new = core_of(d)
    assert new is not old and sorted(new.tables) == [0, 2] and new.slot == 2
    assert np.array_equal(new.tables[2].data, table.heights)


def test_limits_and_bad_urls(opened, table):
    d = opened("loop://?max_table=100")
    with pytest.raises(InputError, match="holds 100"):
        d.upload(0, table)
    with pytest.raises(InputError, match="slot"):
        d.upload(99, table)
    with pytest.raises(InputError, match="unknown loop"):
        open_display("loop://?bogus=1").open()
    with pytest.raises(DeviceDisconnected, match="ttyNOPE"):
        open_display("/dev/ttyNOPE").open()
    with pytest.raises(InputError):
        open_display("")
    with pytest.raises(DeviceError, match="not open"):
        open_display("loop://").play()


def test_cli_device_check_on_loop_prints_the_json_keys():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiment.cli",
            "device",
            "check",
            "--device",
            "loop://",
            "--json",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode in (0, 1), proc.stderr
    r = json.loads(proc.stdout)
    for key in ("command_rtt_ms", "position_to_output_ms"):
        assert set(r[key]) >= {"p50", "p99", "max"} and r[key]["n"] >= 1000
        assert r[key]["p50"] <= r[key]["p99"] <= r[key]["max"]
    assert isinstance(r["missed_deadlines"], int) and isinstance(r["retries"], int)
    assert r["upload"]["verified"] == "readback"


@pytest.mark.parametrize("n", ["999", "100", "0"])
def test_cli_check_refuses_fewer_than_1000_samples(n, capsys):
    from experiment.cli import main

    assert main(["device", "check", "--device", "loop://", "--samples", n]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--samples must be in 1000.." in err[0]


def test_cli_bad_device_is_one_line_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "experiment.cli", "device", "check", "--device", "/dev/ttyNOPE"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("vibrotex: error: cannot open")


def test_unknown_display_option_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="unexpected keyword"):
        open_display("loop://", heartbeat=3)
    with pytest.raises(InputError, match="unexpected keyword"):
        open_display(f"wav://{tmp_path}/x.wav", speed=3)


def test_device_check_refuses_a_wav_sink_and_reports_missing_telemetry(monkeypatch):
    from experiment.display import device_check
    from experiment.display.serial_link import SerialDisplay as SD

    with pytest.raises(InputError, match="WAV"):
        device_check.run_check("wav://x.wav")
    monkeypatch.setattr(SD, "set_telemetry", lambda self, n: None)  # a device that never streams
    with pytest.raises(DeviceTimeout, match="telemetry"):
        device_check.run_check("loop://", samples=100)


@pytest.mark.parametrize(
    ("fault", "error"), [("drop_rate", DeviceTimeout), ("corrupt_rate", FrameError)]
)
def test_a_line_gone_bad_ends_in_a_typed_error_and_zero_output(opened, table, fault, error):
    d = opened(heartbeat_ms=200, timeout=0.05)
    d.upload(0, table)
    d.select(0)
    d.play()
    core = core_of(d)
    setattr(core.cfg, fault, 0.98)  # the line turns bad in the middle of a trial
    t0 = time.monotonic()
    with pytest.raises(error):
        for i in range(1000):
            d.ping(i)
    assert time.monotonic() - t0 < 2.0  # 9 attempts, bounded waits
    assert d.state.startswith("fault")
    time.sleep(0.3)  # even if the host's Stop was lost, the heartbeat watchdog ramps down
    assert core.last_output == 0 and core.state in (m.State.IDLE, m.State.FAULT)


def test_a_silent_port_fails_the_handshake_with_a_hint(monkeypatch):
    from experiment.display import emulator

    monkeypatch.setattr(emulator.EmulatorCore, "take_output", lambda self: b"")  # mute device
    d = open_display("loop://", timeout=0.02, retries=2)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="handshake.*vibrotex device"):
        d.open()
    assert time.monotonic() - t0 < 1.0 and d.state.startswith("fault") and d.link is None
