"""Whole sessions against the emulator in its own process: data, provenance, a pulled cable."""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import subprocess
import threading
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

import experiment
from experiment import schemas
from experiment.demo import start_emulator
from experiment.session.orchestrate import RunOptions, run_protocol
from experiment.session.records import parse_row
from experiment.session.storage import Storage, read_journal, read_trials

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "protocols" / "demo.yaml"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("stimcache")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_full_session_against_emulator_with_provenance(tmp_path, cache):
    from experiment.display.emulator import read_record
    from experiment.protocol.model import load_protocol
    from experiment.session.stimuli import prepare, texture_digest

    record = tmp_path / "emulator.jsonl"
    proc, url = start_emulator(("--record", str(record)))
    try:
        opts = RunOptions(
            protocol=str(DEMO),
            participant="E01",
            device=url,
            responses="simulated",
            data_dir=str(tmp_path / "ds"),
            time_scale=0.1,
            cache_dir=str(cache),
            max_reconnects=5,
        )
        out = io.StringIO()
        result = run_protocol(opts, out=out)
    finally:
        _stop(proc)
    assert result.status == "completed" and result.faults == 0
    text = out.getvalue()
    for check in (
        "[ok] protocol",
        "[ok] stimuli",
        "[ok] device check",
        "[ok] handshake",
        "[ok] upload",
    ):
        assert check in text
    paths = Storage(tmp_path / "ds").paths("demo", "E01", 1)
    rows = [parse_row(r) for r in read_trials(paths.data)]
    proto = load_protocol(DEMO)
    assert sorted(r["trial"] for r in rows) == list(range(1, proto.n_trials() + 1))
    assert all(r["status"] == "completed" and r["rating"] in (0, 1, 2, 3) for r in rows)
    assert sum(r["is_practice"] for r in rows) == proto.design["practice_trials"]

    # What the emulator stored is, bit for bit, the tables of the stimuli the session used.
    used = {s for r in rows for s in (r["stimulus_a"], r["stimulus_b"])}
    prepared = prepare(proto, None, cache)
    got = {t["crc32"]: t["data"] for t in read_record(record)["tables"]}
    for sid in used:
        table = prepared[sid].table
        assert got[table.crc32] == table.to_bytes()
    assert np.any(read_record(record)["out"] != 0)  # something was rendered

    # Provenance: anyone can tell exactly what was run.
    meta = json.loads(paths.meta.read_text())
    assert schemas.errors(meta, "session") == []
    assert meta["protocol"]["sha256"] == hashlib.sha256(DEMO.read_bytes()).hexdigest()
    assert meta["protocol"]["data"]["study"]["name"] == "demo"
    assert meta["codec_version"] == experiment.CODEC_VERSION
    assert meta["versions"]["vibrotex"] == experiment.__version__
    assert meta["versions"]["numpy"] == np.__version__
    for tex in meta["textures"]:
        assert tex["values_sha256"] == texture_digest(proto.load_texture(tex["id"]))
    assert set(meta["stimuli"]) == used
    for sid in used:
        assert meta["stimuli"][sid]["stats"] == json.loads(json.dumps(prepared[sid].stats))
    assert (
        meta["device"]["url"] == url and meta["device"]["handshake"]["name"] == "vibrotex-emulator"
    )
    assert meta["seed"] == proto.seed and meta["analysis"] == proto.analysis
    assert meta["status"] == "completed" and meta["n_trials"] == len(rows)
    start = datetime.fromisoformat(meta["start_utc"])
    end = datetime.fromisoformat(meta["end_utc"])
    assert start <= end
    assert {c["name"] for c in meta["preflight"]} >= {"protocol", "device check", "upload"}
    assert meta["responses"]["kind"] == "simulated" and "observer" in meta["responses"]
    assert [(p["role"], p["responder"]) for p in meta["processes"]] == [("start", "simulated")]
    assert meta["trial_format"] == 3 and {r["responder"] for r in rows} == {"simulated"}
    desc = json.loads((tmp_path / "ds" / "dataset_description.json").read_text())
    assert schemas.errors(desc, "dataset_description") == []
    events = [e["event"] for e in read_journal(paths.journal)]
    assert events[0] == "session_start" and events[-1] == "session_end"
    assert events.count("trial_done") == len(rows)


@pytest.mark.slow
def test_cable_pulled_mid_trial_then_reconnected(tmp_path, cache):
    """The emulator process dies during trial 4 and comes back on the same port."""
    proc, url = start_emulator()
    port = url.rsplit(":", 1)[1]
    state = {"proc": proc, "pulled": False}

    def restart() -> None:
        import time

        time.sleep(0.4)
        state["proc"], _ = start_emulator(("--listen", f"127.0.0.1:{port}"))

    def on_prompt(prompt) -> None:
        if (
            prompt.phase == "present"
            and prompt.trial
            and prompt.trial["trial"] == 4
            and not state["pulled"]
        ):
            state["pulled"] = True
            os.kill(state["proc"].pid, signal.SIGKILL)
            state["proc"].wait()
            threading.Thread(target=restart, daemon=True).start()

    out = io.StringIO()
    try:
        opts = RunOptions(
            protocol=str(DEMO),
            participant="F01",
            device=url,
            responses="simulated",
            data_dir=str(tmp_path),
            time_scale=0.1,
            cache_dir=str(cache),
            device_check=False,
            max_reconnects=40,
            on_prompt=on_prompt,
        )
        result = run_protocol(opts, out=out)
    finally:
        _stop(state["proc"])
    assert state["pulled"]
    assert result.status == "completed" and result.faults >= 1
    paths = Storage(tmp_path).paths("demo", "F01", 1)
    rows = read_trials(paths.data)
    done = [int(r["trial"]) for r in rows if r["status"] == "completed"]
    assert sorted(done) == sorted(set(done))  # trial 4 is completed once, after the reconnect
    four = [(r["attempt"], r["status"]) for r in rows if r["trial"] == "4"]
    assert four[0] == ("1", "fault") and four[-1][1] == "completed"
    assert [a for a, _ in four] == [str(i) for i in range(1, len(four) + 1)]
    journal = read_journal(paths.journal)
    faults = [e for e in journal if e["event"] == "device_fault"]
    assert faults[0]["trial"] == 4
    i_fault = journal.index(faults[0])
    i_done4 = next(
        i for i, e in enumerate(journal) if e["event"] == "trial_done" and e["trial"] == 4
    )
    assert i_fault < i_done4
    assert any(e["event"] == "reconnected" for e in journal[i_fault:i_done4])
    assert "DEVICE FAULT" in out.getvalue() and "Output is at zero" in out.getvalue()
