"""Threshold protocols, plans, records and sessions on the emulator (issue 12).

- the protocol: the shipped one validates; problems come back as FILE:LINE:COL; the
  calibration gain and the commanded amplitude in closed form;
- the plan: a pure function of seed, participant and session, with the stated counts;
- the records: schema round trip; bad rows refused;
- sessions through the real driver: 2IFC with QUEST+ and yes/no with a staircase and catch
  trials; the levels on disk are the ones the procedures ask for; skip and resume; a
  version-1 display is refused before anything is written; the WAV sink writes the bursts.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

from experiment.cli import main
from experiment.errors import ProtocolError, StorageError
from experiment.protocol.model import check_protocol, load_protocol, loads_protocol
from experiment.protocol.threshold import ThresholdProtocol, contactor_area_cm2
from experiment.psychophysics.tracks import Track
from experiment.session.orchestrate import RunOptions, run_protocol
from experiment.session.storage import Storage, read_journal, read_trials
from experiment.session.threshold_plan import plan_trials, track_specs
from experiment.session.threshold_records import (
    THRESHOLD_COLUMNS,
    format_threshold_row,
    parse_threshold_row,
)
from experiment.session.threshold_run import THRESHOLD_ROWS
from experiment.session.threshold_task import outcome_of

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "protocols" / "thresholds.yaml"

SMALL = """\
format: vibrotex-protocol/1
task: threshold
study: {name: thr-small}
display:
  max_amplitude_um: 20.0
  calibration:
    source: test table
    gain_db: [{frequency_hz: 50, gain_db: -6}, {frequency_hz: 400, gain_db: 6}]
stimulus: {frequencies_hz: [80, 250], duration_s: 0.1, ramp_s: 0.02}
procedure:
  paradigm: PARADIGM
  method: METHOD
  trials_per_frequency: 12
  catch_fraction: CATCH
  practice_trials: 1
  prior: {curve: fingertip-default, shift_db: 0, sd_db: 10}
presentation: {isi_s: 0.05, iti_s: 0.0}
randomisation: {seed: 11}
"""


def _small(tmp_path: Path, paradigm: str = "2ifc", method: str = "questplus", catch=0) -> Path:
    p = tmp_path / f"small-{paradigm}-{method}.yaml"
    text = SMALL.replace("PARADIGM", paradigm).replace("METHOD", method)
    p.write_text(text.replace("CATCH", str(catch)))
    return p


def _opts(protocol: Path, data: Path, pid: str = "S01", **kw) -> RunOptions:
    base = dict(
        protocol=str(protocol),
        participant=pid,
        responses="simulated",
        data_dir=str(data),
        time_scale=0.01,
        device_check=False,
        verbose=False,
    )
    base.update(kw)
    return RunOptions(**base)


def _rows(data: Path, proto: ThresholdProtocol, pid: str = "S01") -> list[dict]:
    paths = Storage(data, rows=THRESHOLD_ROWS).paths(proto.study, pid, 1)
    return [parse_threshold_row(r) for r in read_trials(paths.data, THRESHOLD_COLUMNS)]


# --------------------------------------------------------------------------- protocol


def test_shipped_threshold_protocol() -> None:
    proto, problems = check_protocol(SHIPPED)
    assert problems == [] and isinstance(proto, ThresholdProtocol)
    assert proto.frequencies == (20.0, 40.0, 80.0, 160.0, 250.0, 320.0, 500.0, 1000.0)
    assert (proto.paradigm, proto.method) == ("2ifc", "questplus")
    assert proto.n_trials() == 2 + 8 * 40
    assert proto.gain_db(250.0) == 0.0  # no calibration: flat
    assert contactor_area_cm2(11.6) == pytest.approx(1.0568, abs=1e-4)


def test_calibration_gain_and_command_in_closed_form(tmp_path) -> None:
    proto = load_protocol(_small(tmp_path))
    # linear in dB against log10 f between (50 Hz, -6 dB) and (400 Hz, +6 dB): 3 octaves
    assert proto.gain_db(100.0) == pytest.approx(-6 + 12 / 3)
    assert proto.gain_db(10.0) == -6.0 and proto.gain_db(1000.0) == 6.0
    # a level of -20 dB at the skin at 100 Hz needs 10^((-20 - (-2)) / 20) um commanded
    assert proto.command_um(100.0, -20.0) == pytest.approx(10 ** (-18 / 20))
    assert proto.max_level_db(100.0) == pytest.approx(20 * math.log10(20.0) - 2.0)


@pytest.mark.parametrize(
    "edit, expect",
    [
        ("paradigm: PARADIGM", "procedure.paradigm: '2afc' is not one of: 2ifc, yesno"),
        ("ramp_s: 0.02", "stimulus.ramp_s: 0.08 s ramps do not fit a 0.1 s burst"),
        ("catch_fraction: CATCH", "procedure.catch_fraction: catch trials belong to the yesno"),
        ("curve: fingertip-default", "procedure.prior.curve: 'nope' is neither a known curve"),
        ("trials_per_frequency: 12", "unknown key 'trails_per_frequency' in procedure"),
    ],
)
def test_threshold_protocol_problems_are_placed(tmp_path, edit, expect) -> None:
    text = SMALL.replace("PARADIGM", "2ifc").replace("METHOD", "questplus").replace("CATCH", "0")
    repl = {
        "paradigm: PARADIGM": ("paradigm: 2ifc", "paradigm: 2afc"),
        "ramp_s: 0.02": ("ramp_s: 0.02", "ramp_s: 0.08"),
        "catch_fraction: CATCH": ("catch_fraction: 0", "catch_fraction: 0.2"),
        "curve: fingertip-default": ("curve: fingertip-default", "curve: nope"),
        "trials_per_frequency: 12": ("trials_per_frequency", "trails_per_frequency"),
    }[edit]
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(*repl))
    proto, problems = check_protocol(path)
    assert proto is None
    line = next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if repl[1] in ln)
    hits = [p for p in problems if expect in p.message]
    assert hits and hits[0].mark.line == line, problems
    with pytest.raises(ProtocolError, match=rf"^{path}:\d+:\d+: "):
        load_protocol(path)
    assert main(["protocol", "validate", str(path)]) == 2


# --------------------------------------------------------------------------- plan, records


def test_plan_is_pure_and_counts_trials(tmp_path) -> None:
    proto = load_protocol(_small(tmp_path, "yesno", "staircase", 0.25))
    a = plan_trials(proto, "S01")
    assert a == plan_trials(proto, "S01") and a != plan_trials(proto, "S02")
    assert len(a) == proto.n_trials() == 1 + 2 * (12 + 3)
    for f in (80.0, 250.0):
        mine = [t for t in a if t.frequency_hz == f and not t.is_practice]
        assert len(mine) == 15 and sum(t.is_catch for t in mine) == 3
    assert [t.trial for t in a] == list(range(1, len(a) + 1))
    assert a[0].is_practice and all(t.target_interval is None for t in a)
    two = plan_trials(load_protocol(SHIPPED), "P01")
    targets = [t.target_interval for t in two]
    assert set(targets) == {1, 2} and 0.4 < targets.count(1) / len(targets) < 0.6


def test_blocked_frequencies_are_contiguous(tmp_path) -> None:
    path = _small(tmp_path)
    path.write_text(path.read_text().replace("practice_trials: 1", "interleave: blocked"))
    trials = [t for t in plan_trials(load_protocol(path), "S01") if not t.is_practice]
    blocks = [(t.block, t.frequency_hz) for t in trials]
    assert sorted(set(blocks)) == sorted({(1, blocks[0][1]), (2, blocks[-1][1])})
    assert blocks == sorted(blocks)


def test_threshold_record_round_trip_and_refusals(tmp_path) -> None:
    proto = load_protocol(_small(tmp_path))
    t = plan_trials(proto, "S01")[3]
    rec = {
        **t.record(),
        "attempt": 1,
        "level_db": -12.5,
        "amplitude_um": 10 ** (-12.5 / 20),
        "command_um": proto.command_um(t.frequency_hz, -12.5),
        "response": str(t.target_interval),
        "correct": True,
        "rt_s": 0.7,
        "onset_utc": "2026-01-02T03:04:05.678Z",
        "status": "completed",
        "responder": "simulated",
        "estimate_db": -14.25,
        "reversal": None,
        "signal_crc32": 12345,
    }
    assert parse_threshold_row(format_threshold_row(rec)) == rec
    with pytest.raises(StorageError):
        format_threshold_row({**rec, "response": "yes"})  # a yes/no answer in 2IFC
    with pytest.raises(StorageError):
        format_threshold_row({**rec, "status": "skipped"})  # a skipped row has no answer
    assert outcome_of(rec) is True


# --------------------------------------------------------------------------- sessions


def _replay_levels(proto: ThresholdProtocol, rows: list[dict]) -> None:
    """Every completed level on disk is the one a fresh track asks for (the procedure's)."""
    tracks = {f: Track(proto.procedure, s) for f, s in track_specs(proto).items()}
    for r in rows:
        if r["status"] != "completed" or r["is_practice"]:
            continue
        tr = tracks[r["frequency_hz"]]
        if not r["is_catch"]:
            assert r["level_db"] == pytest.approx(tr.next_level(), abs=1e-12)
        est, _ = tr.update(None if r["is_catch"] else r["level_db"], outcome_of(r))
        assert r["estimate_db"] == (None if est is None else pytest.approx(est))


def test_2ifc_questplus_session_on_the_emulator(tmp_path) -> None:
    path = _small(tmp_path)
    proto = load_protocol(path)
    out = io.StringIO()
    result = run_protocol(_opts(path, tmp_path / "ds"), out=out)
    assert result.status == "completed" and result.completed == proto.n_trials()
    rows = _rows(tmp_path / "ds", proto)
    assert len(rows) == proto.n_trials()
    assert {r["responder"] for r in rows} == {"simulated"}
    assert all(r["response"] in ("1", "2") for r in rows)
    for r in rows:  # calibration: command = amplitude / 10^(gain/20)
        assert r["command_um"] == pytest.approx(r["amplitude_um"] / 10 ** (r["gain_db"] / 20))
        assert r["gain_db"] == pytest.approx(proto.gain_db(r["frequency_hz"]))
    _replay_levels(proto, rows)
    paths = Storage(tmp_path / "ds", rows=THRESHOLD_ROWS).paths(proto.study, "S01", 1)
    assert paths.data.name.endswith("_task-threshold_data.csv")
    meta = json.loads(paths.meta.read_text())
    assert meta["task"] == "threshold" and meta["status"] == "completed"
    assert meta["device"]["handshake"]["features"] == ["time_signal"]
    roles = {c["role"]: c for c in meta["curves"]}
    assert set(roles) == {"prior", "observer"} and len(roles["prior"]["sha256"]) == 64
    assert [t["frequency_hz"] for t in meta["threshold"]["tracks"]] == [80.0, 250.0]
    desc = json.loads((tmp_path / "ds" / "dataset_description.json").read_text())
    assert desc["variableMeasured"] == list(THRESHOLD_COLUMNS)


def test_questplus_stops_a_track_at_its_credible_interval_width(tmp_path) -> None:
    """procedure.questplus.stop_ci_db: a track ends once its threshold's 95 % credible
    interval is that narrow; the session presents no more of its trials, and the fit of
    vibrotex thresholds sees the same posterior."""
    from analysis.thresholds import fit_dataset

    path = _small(tmp_path)
    text = path.read_text().replace("trials_per_frequency: 12", "trials_per_frequency: 40")
    path.write_text(text.replace("  prior:", "  questplus: {stop_ci_db: 16}\n  prior:"))
    proto = load_protocol(path)
    assert proto.procedure["questplus"]["stop_ci_db"] == 16
    result = run_protocol(_opts(path, tmp_path / "ds"))
    assert result.status == "completed"
    rows = _rows(tmp_path / "ds", proto)
    stim = [r for r in rows if not r["is_practice"]]
    assert len(stim) < 80  # both tracks stopped before 40 trials
    specs = track_specs(proto)
    for f in (80.0, 250.0):
        mine = [r for r in stim if r["frequency_hz"] == f]
        tr = Track(proto.procedure, specs[f])
        widths = []
        for r in mine:
            assert not tr.finished  # no trial after the rule said stop
            tr.update(r["level_db"], outcome_of(r))
            lo, hi = tr.quest.interval()
            widths.append(hi - lo)
        assert tr.finished and widths[-1] <= 16 < min(widths[:-1])
        fit = next(x for x in fit_dataset(tmp_path / "ds").fits if x.frequency_hz == f)
        assert fit.threshold_db == pytest.approx(tr.quest.mean())
    _replay_levels(proto, rows)


def test_yes_no_staircase_with_catch_trials(tmp_path) -> None:
    path = _small(tmp_path, "yesno", "staircase", 0.25)
    proto = load_protocol(path)
    out = io.StringIO()
    result = run_protocol(_opts(path, tmp_path / "ds", verbose=True), out=out)
    assert result.status == "completed"
    screen = out.getvalue().lower()  # the participant's screen gives nothing away
    assert "catch" not in screen and "target" not in screen and "vibration?" in screen
    rows = _rows(tmp_path / "ds", proto)
    catch = [r for r in rows if r["is_catch"]]
    assert len(catch) == 6 and all(r["level_db"] is None for r in catch)
    assert all(r["amplitude_um"] == 0 and r["signal_crc32"] is None for r in catch)
    assert all(r["response"] in ("yes", "no") for r in rows)
    for r in rows:  # yes to a burst, or no to a catch trial, is correct
        assert r["correct"] == ((r["response"] == "yes") != r["is_catch"])
    stair = [r for r in rows if not r["is_catch"] and not r["is_practice"]]
    assert all(r["reversal"] in (True, False) for r in stair)
    _replay_levels(proto, rows)


def test_skip_then_interrupt_then_resume(tmp_path, monkeypatch) -> None:
    from experiment.session import threshold_task
    from experiment.session.responses import Key

    path = _small(tmp_path)
    proto = load_protocol(path)
    data = tmp_path / "ds"
    state = {"skipped": False, "answers": 0}

    def on_prompt(prompt) -> None:
        if prompt.phase == "answer":
            state["answers"] += 1
            if state["answers"] == 10:
                raise KeyboardInterrupt

    orig = threshold_task.DetectionResponses.next_key

    def next_key(self, prompt, timeout_s):  # the experimenter presses S at trial 3
        if prompt.phase == "answer" and prompt.trial["trial"] == 3 and not state["skipped"]:
            state["skipped"] = True
            return Key("S")
        return orig(self, prompt, timeout_s)

    monkeypatch.setattr(threshold_task.DetectionResponses, "next_key", next_key)
    first = run_protocol(_opts(path, data, on_prompt=on_prompt))
    monkeypatch.undo()
    assert first.status == "interrupted"
    before = _rows(data, proto)
    skipped = [r for r in before if r["status"] == "skipped"]
    assert [(r["trial"], r["attempt"]) for r in skipped] == [(3, 1)]
    second = run_protocol(_opts(path, data, resume=True))
    assert second.status == "completed"
    rows = _rows(data, proto)
    assert rows[: len(before)] == before  # nothing on disk is rewritten
    done = [r for r in rows if r["status"] == "completed"]
    assert sorted(r["trial"] for r in done) == list(range(1, proto.n_trials() + 1))
    assert [r["attempt"] for r in rows if r["trial"] == 3] == [1, 2]
    _replay_levels(proto, [r for r in rows])
    paths = Storage(data, rows=THRESHOLD_ROWS).paths(proto.study, "S01", 1)
    events = [e["event"] for e in read_journal(paths.journal)]
    assert "resume" in events and "abort" in events


def test_a_version_1_display_is_refused_before_any_file(tmp_path, capsys) -> None:
    path = _small(tmp_path)
    rc = main(
        [
            "run",
            str(path),
            "--participant",
            "S01",
            "--responses",
            "simulated",
            "--device",
            "loop://?time_signal=0",
            "--data",
            str(tmp_path / "ds"),
            "--no-device-check",
            "--time-scale",
            "0.01",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "has no time-signal mode (wire-protocol extension 1" in err
    assert not (tmp_path / "ds" / "data").exists()


def test_a_display_too_small_for_a_burst_is_refused_before_any_file(tmp_path, capsys) -> None:
    path = _small(tmp_path)  # 0.1 s bursts: 300 samples at 3 kHz
    args = ["run", str(path), "--participant", "S01", "--responses", "simulated", "-q"]
    args += ["--no-device-check", "--time-scale", "0.01"]
    rc = main(args + ["--device", "loop://?max_table=299", "--data", str(tmp_path / "ds")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert "holds tables of at most 299 samples" in err and "has 300" in err
    assert not (tmp_path / "ds" / "data").exists()
    rc = main(args + ["--device", "loop://?max_table=300", "--data", str(tmp_path / "ok")])
    assert rc == 0, capsys.readouterr().err


def test_wav_sink_writes_the_calibrated_bursts(tmp_path) -> None:
    path = _small(tmp_path)
    path.write_text(path.read_text().replace("trials_per_frequency: 12", "trials_per_frequency: 5"))
    proto = load_protocol(path)
    wav = tmp_path / "wav" / "burst-{n}.wav"
    (tmp_path / "wav").mkdir()
    opts = _opts(path, tmp_path / "ds", device=f"wav://{wav}?rate=8000")
    assert run_protocol(opts).status == "completed"
    rows = [r for r in _rows(tmp_path / "ds", proto) if r["status"] == "completed"]
    assert len(list((tmp_path / "wav").glob("*.wav"))) == len(rows)
    for n, r in enumerate(rows[:4], start=1):  # one burst per trial, in order
        rate, data = wavfile.read(tmp_path / "wav" / f"burst-{n}.wav")
        side = json.loads((tmp_path / "wav" / f"burst-{n}.wav.json").read_text())
        assert rate == 8000 and data.size == 800  # 0.1 s
        assert side["signal"]["meta"]["frequency_hz"] == r["frequency_hz"]
        assert side["signal"]["crc32"] == r["signal_crc32"]
        um = data.astype(float) * side["signal"]["um_per_count"]
        assert np.max(np.abs(um)) == pytest.approx(r["command_um"], rel=1e-3)
        spec = np.abs(np.fft.rfft(um))
        peak = np.fft.rfftfreq(um.size, 1 / rate)[int(np.argmax(spec))]
        assert peak == pytest.approx(r["frequency_hz"], abs=10.0)


def test_protocol_commands_on_a_threshold_protocol(tmp_path, capsys) -> None:
    assert main(["protocol", "validate", "thresholds"]) == 0
    assert "threshold task: 8 frequencies" in capsys.readouterr().out
    assert main(["protocol", "preview", "thresholds", "--participant", "P01", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["task"] == "threshold" and doc["n_trials"] == 322 and len(doc["tracks"]) == 8
    t250 = next(t for t in doc["tracks"] if t["frequency_hz"] == 250.0)
    assert t250["prior_db"] == pytest.approx(-20.0 + 4.0)  # fingertip-default + 4 dB
    assert main(["protocol", "prepare", "thresholds"]) == 2
    assert "threshold task" in capsys.readouterr().err
    out = tmp_path / "mine.yaml"
    assert main(["protocol", "new", "--from", "thresholds", "-o", str(out)]) == 0
    assert loads_protocol(out.read_text(), base_dir=tmp_path).task == "threshold"


def test_observer_curve_needs_simulated_answers(tmp_path, capsys) -> None:
    rc = main(["run", "thresholds", "--participant", "S1", "--observer-curve", "nope.csv"])
    assert rc == 2 and "--observer-curve needs --responses simulated" in capsys.readouterr().err


@pytest.mark.slow
def test_the_device_check_holds_the_protocols_missed_deadline_limit(tmp_path, capsys) -> None:
    """An emulator with a 1 us deadline misses nearly every refresh: the preflight's device
    check fails at the default limit (1 %) before any file is written, and passes when the
    protocol's display.max_missed_fraction allows it."""
    path = _small(tmp_path)
    path.write_text(path.read_text().replace("trials_per_frequency: 12", "trials_per_frequency: 5"))
    url = "loop://?deadline_us=1"
    strict = run_protocol_cli(path, tmp_path / "strict", url)
    err = capsys.readouterr().err
    assert strict == 2 and err.count("\n") == 1
    assert (
        "preflight failed: device check" in err
        and "more than display.max_missed_fraction 1 %" in err
    )
    assert not (tmp_path / "strict" / "data").exists()
    lax = tmp_path / "lax.yaml"
    # about missed deadlines: the latency limit is relaxed too, since it follows the host's load
    relaxed = "display:\n  max_missed_fraction: 1.0\n  max_latency_ms: 1000\n"
    lax.write_text(path.read_text().replace("display:\n", relaxed))
    assert run_protocol_cli(lax, tmp_path / "lax", url) == 0, capsys.readouterr().err
    meta = next((tmp_path / "lax" / "data").glob("*_task-threshold_session.json"))
    check = [c for c in json.loads(meta.read_text())["preflight"] if c["name"] == "device check"]
    assert len(check) == 1 and check[0]["ok"]


def run_protocol_cli(path: Path, data: Path, url: str) -> int:
    args = ["run", str(path), "--participant", "S01", "--responses", "simulated"]
    return main(args + ["--device", url, "--data", str(data), "--time-scale", "0.01", "-q"])


def test_a_pulled_cable_counts_as_a_fault_not_a_skip(tmp_path) -> None:
    """A device that drops its link every 0.15 s: each interrupted presentation is one fault
    row and one fault, presented again after the reconnect; the skipped count is the skipped
    and timed-out rows only, live and after a resume alike."""
    path = _small(tmp_path)
    proto = load_protocol(path)
    data = tmp_path / "ds"
    url = "loop://?disconnect_after_s=0.15"
    result = run_protocol(_opts(path, data, device=url))
    assert result.status == "completed"
    rows = _rows(data, proto)
    by_status = {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}}
    assert by_status.get("fault", 0) >= 1  # the test pulled the cable mid-trial
    assert result.skipped == by_status.get("skipped", 0) + by_status.get("timeout", 0) == 0
    assert result.faults >= by_status["fault"]  # a fault between trials leaves no row
    meta = json.loads(
        Storage(data, rows=THRESHOLD_ROWS).paths(proto.study, "S01", 1).meta.read_text()
    )
    assert meta["result"]["skipped"] == 0 and meta["result"]["faults"] == result.faults


def test_a_threshold_resume_at_another_time_scale_or_from_a_bad_row_is_refused(tmp_path) -> None:
    from experiment.errors import VibrotexError

    path = _small(tmp_path)
    proto = load_protocol(path)
    data = tmp_path / "ds"

    def stop(prompt) -> None:
        if prompt.phase == "answer" and prompt.trial["trial"] == 4:
            raise KeyboardInterrupt

    assert run_protocol(_opts(path, data, on_prompt=stop)).status == "interrupted"
    paths = Storage(data, rows=THRESHOLD_ROWS).paths(proto.study, "S01", 1)
    before = paths.data.read_bytes()
    with pytest.raises(VibrotexError, match=r"ran at --time-scale 0.01; resuming it at 0.1"):
        run_protocol(_opts(path, data, resume=True, time_scale=0.1))
    with pytest.raises(VibrotexError, match=r"resume with the session's --observer-curve"):
        run_protocol(_opts(path, data, resume=True, observer_curve="vcpwq-shape"))
    edited = before.replace(b",completed,", b",Completed,", 1)
    paths.data.write_bytes(edited)
    with pytest.raises(VibrotexError, match=r"_data\.csv:\d+: .*cannot be resumed from it"):
        run_protocol(_opts(path, data, resume=True))
    assert paths.data.read_bytes() == edited
    paths.data.write_bytes(before)
    assert run_protocol(_opts(path, data, resume=True)).status == "completed"
    meta = json.loads(paths.meta.read_text())
    assert [p["time_scale"] for p in meta["processes"]] == [0.01, 0.01]
    assert [p["observer"]["curve"] for p in meta["processes"]] == ["fingertip-default"] * 2
