"""The driver against ``vibrotex emulator`` in a separate process, over TCP and over a pty.

Uploads are verified bit for bit against what the emulator recorded and rendered by position,
also along a scripted trajectory; bad arguments exit 2 with one line. Emulators are always
terminated (fixture), and every wait has a timeout. What the emulator shares with the
firmware's host build (faults, the device check) is in test_device_contract.py.
"""

import os
import subprocess
import sys
import time

import numpy as np
import pytest
from firmware_tools import check_record, start_process, stop_processes

from experiment.display.base import open_display

CLI = [sys.executable, "-m", "experiment.cli"]


@pytest.fixture
def emulator():
    procs: list = []
    yield lambda *args: start_process([*CLI, "emulator", *args], procs, "emulator")
    stop_processes(procs)


def stop(p):
    p.terminate()
    p.wait(5)


@pytest.mark.parametrize("transport", ["tcp", "pty"])
def test_upload_is_recorded_bit_for_bit_and_rendered_by_position(
    emulator, tmp_path, table, transport
):
    if transport == "pty" and not hasattr(os, "openpty"):
        pytest.skip("no pty on this platform")
    rec = tmp_path / "rec.jsonl"
    url, p = emulator(
        "--pty" if transport == "pty" else "--listen=127.0.0.1:0",
        "--record",
        str(rec),
        "--seed",
        "3",
    )
    assert url.startswith("socket://127.0.0.1:") if transport == "tcp" else url.startswith("/dev/")
    d = open_display(url)
    caps = d.open()
    assert caps["protocol"] == 1 and caps["refresh_hz"] == 3000.0
    rep = d.upload(1, table)
    # Under load a reply can come after the timeout and the driver retransmits: retries are
    # how the link survives that, not a failure of the upload. What this test is about is that
    # the device stores the table exactly once, bit for bit (check_record), and renders it.
    assert rep["verified"] == "crc32"
    d.select(1)
    d.play()
    time.sleep(0.3)
    d.stop()
    time.sleep(0.1)
    d.close()
    stop(p)
    r = check_record(rec, table)
    assert r["out"][-1] == 0  # ramped to zero at stop
    pos = r["pos_nm"] / 1e6
    assert 20.0 - 1e-6 <= pos.min() and pos.max() <= 60.0 + 1e-6  # 40 mm strokes, 80 mm guide


@pytest.mark.parametrize(
    "args",
    [
        ["--listen", "nonsense"],
        ["--drop-rate", "1.5"],
        ["--listen", "127.0.0.1:99999"],
        ["--trajectory", "/nonexistent.csv"],
    ],
)
def test_emulator_bad_arguments_exit_2_with_one_line(args):
    proc = subprocess.run([*CLI, "emulator", *args], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_scripted_trajectory_is_rendered_at_its_positions(emulator, tmp_path, table):
    traj = tmp_path / "traj.csv"
    traj.write_text("t_s,x_mm\n0,10\n100,3010\n")  # 30 mm/s from 10 mm
    rec = tmp_path / "rec.jsonl"
    url, p = emulator("--trajectory", str(traj), "--record", str(rec))
    d = open_display(url)
    d.open()
    d.upload(0, table)
    d.select(0)
    d.play()
    time.sleep(0.2)
    d.close()
    stop(p)
    r = check_record(rec, table)
    t = r["index"] / 3000.0
    assert np.allclose(r["pos_nm"], np.rint((10.0 + 30.0 * t) * 1e6), atol=1)
