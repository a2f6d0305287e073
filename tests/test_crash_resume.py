"""kill -9 at random trials, then --resume: every trial exactly once, CSV valid, same answers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.session.records import TRIAL_COLUMNS, parse_row
from experiment.session.storage import read_journal, read_trials

ROOT = Path(__file__).resolve().parent.parent
DEMO = str(ROOT / "protocols" / "demo.yaml")


def _cmd(data: Path, cache: Path, pid: str, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "experiment.cli",
        "run",
        DEMO,
        "--participant",
        pid,
        "--responses",
        "simulated",
        "--device",
        "loop://",
        "--data",
        str(data),
        "--cache-dir",
        str(cache),
        "--no-device-check",
        "--quiet",
        *extra,
    ]


def _rows_on_disk(path: Path) -> int:
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def _run_and_kill_at(cmd: list[str], csv_path: Path, rows: int, timeout_s: float = 60) -> bool:
    """Start ``cmd``; SIGKILL it once ``rows`` rows are on disk. False if it finished first."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            if _rows_on_disk(csv_path) >= rows:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                return True
            if proc.poll() is not None:
                return False
            time.sleep(0.005)
        pytest.fail("session did not progress")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return False


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("stimcache")


@pytest.mark.slow
def test_sigkill_at_random_trials_then_resume(tmp_path, cache):
    # The uninterrupted session: the reference for what each trial's answer must be.
    ref_dir = tmp_path / "ref"
    subprocess.run(
        _cmd(ref_dir, cache, "K01", "--time-scale", "0.05"),
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    (ref_csv,) = (ref_dir / "data").glob("*_data.csv")
    expected = {int(r["trial"]): r["rating"] for r in read_trials(ref_csv)}
    n_trials = len(expected)

    data = tmp_path / "crash"
    csv_path = data / "data" / "study-demo_subject-K01_session-1_data.csv"
    rng = np.random.default_rng(20130101)
    kills = sorted(rng.choice(np.arange(1, n_trials - 1), size=3, replace=False).tolist())
    first = True
    for k in kills:
        extra = ["--time-scale", "0.05"] + (
            [] if first else ["--resume"]
        )  # one time scale: a resume must keep it
        killed = _run_and_kill_at(_cmd(data, cache, "K01", *extra), csv_path, int(k))
        assert killed, f"the session ended before trial {k}"
        first = False
        # Starting again without --resume is refused, and says how to resume.
        again = subprocess.run(_cmd(data, cache, "K01"), capture_output=True, text=True, cwd=ROOT)
        assert (
            again.returncode == 2 and "--resume" in again.stderr and "Traceback" not in again.stderr
        )
    # A torn write on top of the last kill: repaired on resume.
    with open(csv_path, "ab") as fh:
        fh.write(b"demo,K01,1,99,1,wood,lin")
    done = subprocess.run(
        _cmd(data, cache, "K01", "--resume", "--time-scale", "0.05"),
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    rows = read_trials(csv_path)  # header check included
    assert csv_path.read_text(encoding="utf-8").splitlines()[0] == ",".join(TRIAL_COLUMNS)
    records = [parse_row(r, where=f"{csv_path.name}:{i + 2}") for i, r in enumerate(rows)]
    completed = [r["trial"] for r in records if r["status"] == "completed"]
    assert sorted(completed) == list(range(1, n_trials + 1))  # every trial exactly once
    assert {
        r["trial"]: ("" if r["rating"] is None else str(r["rating"])) for r in records
    } == expected
    journal = read_journal(csv_path.with_name(csv_path.name.replace("_data.csv", "_journal.jsonl")))
    events = [e["event"] for e in journal]
    assert events.count("resume") == len(kills) and "repair" in events
    assert events[-1] == "session_end"
    import json

    meta = json.loads(
        csv_path.with_name(csv_path.name.replace("_data.csv", "_session.json")).read_text()
    )
    assert meta["status"] == "completed" and len(meta["resumes"]) == len(kills)
    assert any("torn last line" in n for n in meta["resumes"][-1]["repairs"])
