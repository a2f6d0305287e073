"""Trial format 3: a replayed pair and an undone rating are in the trial's row, not only in the
journal (``plays``, ``undos``); the analysis counts them, still reads formats 1 and 2 (where
they are unknown), and a resume refuses a session written in format 2.

Sessions are driven by scripted keys on the in-memory display (``tests/test_runner_fakes.py``)
or by ``run_protocol`` and the command line on ``loop://``; datasets for the analysis are
planted (:mod:`analysis.synthetic`).
"""

from __future__ import annotations

import csv
import io
import json
from collections import Counter
from pathlib import Path

import pytest
from test_runner_fakes import (
    FakeDisplay,
    fake_runner,
    folder_digest,
    make_stimuli,
    make_trials,
    rewrite_columns,
    run_options,
)

from analysis import trialfiles
from analysis.load import load_dataset
from analysis.provenance import provenance
from analysis.summary import summarize
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from experiment.cli import main
from experiment.errors import StorageError
from experiment.session.orchestrate import run_protocol
from experiment.session.plan import SessionPlan
from experiment.session.records import V2_COLUMNS, parse_row
from experiment.session.responses import SimulatedResponses
from experiment.session.storage import Storage, read_journal, read_trials

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "protocols" / "demo.yaml"
DESIGN = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 1.2)))]


def _session(root: Path, script: dict, **display_kw):
    """A scripted session of the hand-made plan on a fake display: the runner and its writer."""
    stim, ids = make_stimuli()
    plan = SessionPlan(
        study="unit-study",
        subject="P01",
        session=1,
        trials=tuple(make_trials(ids)),
        stimulus_s=0.01,
        isi_s=0.005,
        iti_s=0.0,
        break_s=0.01,
    )
    writer = Storage(root).create_session("unit-study", "P01", 1, {"status": "running"})
    responses = SimulatedResponses(rate=lambda trial, stimuli: (2, 0.5), script=script)
    runner = fake_runner(plan, stim, responses, writer, FakeDisplay([], **display_kw))
    return runner, writer


def _journal_counts(journal: list[dict], event: str) -> Counter:
    return Counter(int(e["trial"]) for e in journal if e["event"] == event)


def test_the_row_counts_the_replays_and_the_undone_ratings_the_journal_has(tmp_path):
    script = {(3, "present"): ["R"], (5, "confirm"): ["u"]}
    runner, writer = _session(tmp_path, script)
    result = runner.run()
    assert result.status == "completed" and result.undos == 1
    rows = [parse_row(r) for r in read_trials(writer.paths.data)]
    journal = read_journal(writer.paths.journal)
    replays, undos = _journal_counts(journal, "replay"), _journal_counts(journal, "undo")
    assert replays == {3: 1} and undos == {5: 1}
    starts = Counter((e["trial"], e["attempt"]) for e in journal if e["event"] == "trial_started")
    for r in rows:
        assert r["status"] == "completed" and r["attempt"] == 1
        assert (r["plays"], r["undos"]) == (1 + replays[r["trial"]], undos[r["trial"]])
        assert r["plays"] == starts[(r["trial"], 1)]  # one trial_started per presentation
    by_trial = {r["trial"]: (r["plays"], r["undos"]) for r in rows}
    assert by_trial[3] == (2, 0) and by_trial[5] == (1, 1)
    assert {v for t, v in by_trial.items() if t not in (3, 5)} == {(1, 0)}
    # the onset is the last presentation's: the second trial_started of trial 3
    onsets = [e["onset_utc"] for e in journal if e["event"] == "trial_started" and e["trial"] == 3]
    assert next(r["onset_utc"] for r in rows if r["trial"] == 3) == onsets[-1]


def test_a_pause_restarts_the_presentation_and_counts_as_a_play(tmp_path):
    runner, writer = _session(tmp_path, {(4, "present"): ["P"]})
    assert runner.run().status == "completed"
    rows = {int(r["trial"]): r for r in read_trials(writer.paths.data)}
    assert (rows[4]["attempt"], rows[4]["plays"], rows[4]["undos"]) == ("1", "2", "0")
    assert not any(e["event"] == "replay" for e in read_journal(writer.paths.journal))


def test_rows_cut_short_say_how_often_the_pair_was_presented(tmp_path):
    # the 5th play is trial 3's A (two plays a trial): it fails, so the pair never played
    runner, writer = _session(tmp_path, {(6, "confirm"): ["u"], (6, "rating"): ["S"]}, fail_at=5)
    assert runner.run().status == "completed"
    rows = [
        (int(r["trial"]), r["status"], r["plays"], r["undos"])
        for r in read_trials(writer.paths.data)
    ]
    assert (3, "fault", "0", "0") in rows and (3, "completed", "1", "0") in rows
    # trial 6: skipped at its first rating prompt (before any rating), then completed
    assert [r for r in rows if r[0] == 6] == [(6, "skipped", "1", "0"), (6, "completed", "1", "1")]


def test_an_aborted_presentation_keeps_its_counts(tmp_path):
    runner, writer = _session(tmp_path, {(4, "confirm"): ["u", "Q", "y"]})
    assert runner.run().status == "aborted"
    last = read_trials(writer.paths.data)[-1]
    assert (last["trial"], last["status"], last["plays"], last["undos"]) == (
        "4",
        "aborted",
        "1",
        "1",
    )


# --------------------------------------------------------------------------- the analysis


def _to_v2(data: Path) -> None:
    """Rewrite a trial CSV as format 2 wrote it: no plays or undos column, and its metadata."""
    rewrite_columns(data, V2_COLUMNS)
    meta = data.with_name(data.name.replace("_data.csv", "_session.json"))
    if meta.exists():
        doc = json.loads(meta.read_text())
        doc["trial_format"] = 2
        meta.write_text(json.dumps(doc))


def _planted(tmp_path: Path) -> tuple[Path, Path]:
    """The same planted dataset in format 3 (some trials replayed or re-rated) and format 2."""
    recs = planted_records(DESIGN, participants=4, repetitions=2, seed=5)
    for k, r in enumerate(r for r in recs["P02"] if not r["is_practice"]):
        if k in (0, 1):
            r["plays"] = 3 if k == 0 else 2
        if k in (1, 2):
            r["undos"] = 2 if k == 2 else 1
    v3, v2 = tmp_path / "v3", tmp_path / "v2"
    write_dataset(v3, recs, responder="keyboard")
    write_dataset(v2, recs, responder="keyboard")
    for data in (v2 / "data").glob("*_data.csv"):
        _to_v2(data)
    return v3, v2


@pytest.mark.parametrize("by_columns", [True, False])
def test_a_format_2_dataset_is_analysed_as_its_format_3_equivalent(
    tmp_path, monkeypatch, by_columns
):
    monkeypatch.setattr(trialfiles, "_BATCH", by_columns)
    v3, v2 = _planted(tmp_path)
    a, b = load_dataset(v3), load_dataset(v2)
    assert [s.format_version for s in a.sessions] == [3] * 4
    assert [s.format_version for s in b.sessions] == [2] * 4
    assert not [p for p in a.problems + b.problems if p.severity == "error"]
    assert a.trials.equals(b.trials)
    assert summarize(a).rows() == summarize(b).rows()
    # format 3 counts them; format 2 did not record them: unknown, not 0
    assert [s.events for s in b.sessions] == [None] * 4
    assert [tuple(s.events) for s in a.sessions] == [(0, 0, 0), (2, 2, 3), (0, 0, 0), (0, 0, 0)]
    assert (
        "P02: 2 analysed trial(s) presented more than once before the rating (plays > 1: "
        "replayed, or restarted after a pause), 2 re-rated (3 rating(s) undone before the "
        "confirmed one); analysed like the others"
    ) in a.notes
    assert not any("does not record" in n for n in a.notes)
    assert (
        "P01 session 1, P02 session 1, P03 session 1, P04 session 1: trial format 2 does not "
        "record replays or undone ratings in its rows (plays and undos unknown)"
    ) in b.notes
    events_a, events_b = provenance(a)["trial_events"], provenance(b)["trial_events"]
    assert events_a == {
        "replayed_trials": 2,
        "rerated_trials": 2,
        "undone_ratings": 3,
        "not_recorded": [],
    }
    assert events_b["not_recorded"] == [f"P0{i} session 1" for i in range(1, 5)]
    assert provenance(a)["excluded"] == provenance(b)["excluded"]  # the existing keys stay


def test_a_format_2_row_the_checks_flag_is_explained_by_its_own_problem(tmp_path):
    _, v2 = _planted(tmp_path)
    data = next((v2 / "data").glob("*P03_session-1_data.csv"))
    with open(data, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    rows[2]["repetition"] = "0"  # below the schema's minimum, on line 4
    with open(data, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=V2_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    errors = [p for p in load_dataset(v2).problems if p.severity == "error"]
    assert len(errors) == 1 and "P03" in errors[0].path
    assert errors[0].reason == "line 4: repetition: 0 is less than the minimum of 1"


def test_a_format_2_session_is_not_resumed_and_not_touched(tmp_path, capsys):
    opts = run_options(tmp_path, script={(3, "rating"): ["Q"]})
    assert run_protocol(opts, out=io.StringIO()).status == "aborted"
    data = Storage(tmp_path / "ds").paths("demo", "R01", 1).data
    _to_v2(data)
    with open(data, "a", encoding="utf-8") as fh:
        fh.write("demo,R01,1,4,1,wood")  # a torn tail, which a resume would cut off
    before = folder_digest(tmp_path / "ds")
    with pytest.raises(StorageError) as exc:
        run_protocol(run_options(tmp_path, resume=True), out=io.StringIO())
    message = exc.value.message
    assert "\n" not in message
    assert message.startswith(
        "session 1 of participant R01 was recorded in trial format 2 (an earlier vibrotex); this "
        "version writes format 3 and cannot continue it. The analysis still reads it; start a "
        "new session with --session 2"
    )
    assert folder_digest(tmp_path / "ds") == before
    # the command line: exit 2, one line on stderr, nothing written
    args = ["run", str(DEMO), "--participant", "R01", "--device", "loop://", "--resume"]
    args += ["--data", str(tmp_path / "ds"), "--cache-dir", str(tmp_path / "cache")]
    args += ["--responses", "simulated", "--no-device-check", "-q"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trial format 2" in err[0] and "--session 2" in err[0]
    assert folder_digest(tmp_path / "ds") == before
