"""Issue 9, points 2, 4, 5 and 6: answers attributed, a preflight that means it, input that
cannot collide, one voice in the command line; and files of trial format 1.

Sessions run through ``run_protocol`` and the command line on ``loop://`` (or the emulator in
its own process for the preflight); datasets for the analysis are planted
(:mod:`analysis.synthetic`), as people's (``keyboard``) or simulated.
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_runner_fakes import folder_digest, rewrite_columns, run_options

from analysis.load import load_dataset
from analysis.summary import summarize
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from analysis.tables import provenance, render
from experiment.cli import build_parser, main
from experiment.demo import start_emulator
from experiment.display.device_check import MISSED_DEADLINE_HELP, missed_verdict, verdict
from experiment.errors import InputError, StorageError, VibrotexError
from experiment.session import orchestrate
from experiment.session.orchestrate import run_protocol
from experiment.session.records import V1_COLUMNS
from experiment.session.responses import ScriptedResponses
from experiment.session.storage import Storage, read_journal, read_trials

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "protocols" / "demo.yaml"
CLI = [sys.executable, "-m", "experiment.cli"]
DESIGN = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 1.2)))]


_opts = run_options  # a quick simulated demo session of R01 (tests/test_runner_fakes.py)


class _KeysAtATerminal(ScriptedResponses):
    """Stands in for a person at a terminal (the tmux tests use a real one)."""

    kind = "keyboard"


@pytest.fixture
def keyboard_session(tmp_path, monkeypatch):
    """A keyboard session of R01 aborted after two trials: its dataset directory."""
    keys = ["space"] + ["1", "enter"] * 2 + ["Q", "y"]
    monkeypatch.setattr(orchestrate, "_stdin_is_terminal", lambda: True)
    monkeypatch.setattr(orchestrate, "_make_responses", lambda o, p: _KeysAtATerminal(keys))
    result = run_protocol(_opts(tmp_path, responses="keyboard"), out=io.StringIO())
    assert result.status == "aborted" and result.completed == 2
    monkeypatch.undo()
    return tmp_path / "ds"


# --------------------------------------------------------------------------- point 2


def test_resume_by_another_responder_is_refused_before_anything_is_written(
    tmp_path, keyboard_session, capsys
):
    before = folder_digest(keyboard_session)
    args = ["run", str(DEMO), "--participant", "R01", "--device", "loop://"]
    args += ["--data", str(keyboard_session), "--cache-dir", str(tmp_path / "cache")]
    args += ["--resume", "--responses", "simulated", "--no-device-check", "-q"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is answered by keyboard" in err[0]
    assert "--allow-mixed-responders" in err[0] and "--responses keyboard" in err[0]
    assert folder_digest(keyboard_session) == before  # nothing written, nothing repaired
    # allowed: journalled, recorded in the metadata, and every row says who answered
    assert main([*args, "--time-scale", "0.02", "--allow-mixed-responders"]) == 0
    paths = Storage(keyboard_session).paths("demo", "R01", 1)
    meta = json.loads(paths.meta.read_text())
    procs = [(p["role"], p["responder"]) for p in meta["processes"]]
    assert procs == [("start", "keyboard"), ("resume", "simulated")]
    assert meta["responses"]["mixed"] is True
    assert meta["responses"]["responders"] == ["keyboard", "simulated"]
    assert [r["responder"] for r in meta["resumes"]] == ["simulated"]
    events = read_journal(paths.journal)
    assert any(e["event"] == "mixed_responders" for e in events)
    rows = read_trials(paths.data)
    who = [(r["status"], r["responder"]) for r in rows]
    assert who[:2] == [("completed", "keyboard")] * 2  # Q was pressed between trials
    assert {r for s, r in who[2:]} == {"simulated"}
    # the analysis never takes this session for a person's
    with pytest.raises(InputError, match=r"R01 session 1 \(mixed: keyboard\+simulated\)"):
        load_dataset(keyboard_session)
    ds = load_dataset(keyboard_session, include_simulated=True)
    assert ds.origin == "mixed" and ds.sessions[0].origin == "mixed"


def test_a_session_records_every_process_and_its_responder(tmp_path):
    opts = _opts(tmp_path, script={(3, "rating"): ["Q"]})
    assert run_protocol(opts, out=io.StringIO()).status == "aborted"
    assert run_protocol(_opts(tmp_path, resume=True), out=io.StringIO()).status == "completed"
    meta = json.loads(Storage(tmp_path / "ds").paths("demo", "R01", 1).meta.read_text())
    assert [p["role"] for p in meta["processes"]] == ["start", "resume"]
    assert {p["responder"] for p in meta["processes"]} == {"simulated"}
    assert all({"t", "pid", "host", "vibrotex"} <= set(p) for p in meta["processes"])
    assert meta["trial_format"] == 3 and "mixed" not in meta["responses"]


def _people_and_simulated(root: Path) -> None:
    people = planted_records(DESIGN, participants=4, repetitions=2, seed=3)
    write_dataset(root, people, responder="keyboard")
    sims = planted_records(DESIGN, participants=2, repetitions=2, seed=4)
    renamed = {f"S{k[1:]}": [{**r, "subject": f"S{k[1:]}"} for r in v] for k, v in sims.items()}
    write_dataset(root, renamed)


@pytest.mark.slow
def test_analyze_refuses_simulated_beside_people_unless_asked(tmp_path, capsys):
    root = tmp_path / "ds"
    _people_and_simulated(root)
    assert main(["analyze", str(root), "-q"]) == 2
    err = capsys.readouterr().err
    assert "2 simulated or mixed session(s)" in err and "S01 session 1 (simulated" in err
    assert "--include-simulated" in err and len(err.strip().splitlines()) == 1
    for fmt in ("markdown", "json", "csv", "latex"):
        out = tmp_path / f"t.{ {'markdown': 'md', 'latex': 'tex'}.get(fmt, fmt) }"
        assert main(["analyze", str(root), "--include-simulated", "-q", "--out", str(out)]) == 0
        text = out.read_text()
        assert "INCLUDES SIMULATED DATA" in text and "S02 session 1" in text, fmt


@pytest.mark.slow
def test_a_simulated_dataset_is_analysed_and_every_output_says_so(tmp_path):
    root = tmp_path / "sim"
    write_dataset(root, planted_records(DESIGN, participants=4, repetitions=2, seed=3))
    ds = load_dataset(root)
    assert ds.origin == "simulated"
    res = summarize(ds)
    for fmt in ("markdown", "latex", "csv", "json"):
        assert "SIMULATED DATA" in render(fmt, res, provenance(ds), ds.problems), fmt
    doc = json.loads(render("json", res, provenance(ds), ds.problems))
    assert doc["data"]["origin"] == "simulated" and doc["data"]["simulated"] is True
    import matplotlib

    from analysis.plots import plot_study

    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text as text, to read it back
        plot_study(res, tmp_path / "p.svg")
    assert "SIMULATED DATA" in (tmp_path / "p.svg").read_text()
    # and people's data say nothing of the kind
    people = tmp_path / "people"
    write_dataset(people, planted_records(DESIGN, participants=4, seed=3), responder="keyboard")
    ds = load_dataset(people)
    res = summarize(ds)
    assert ds.origin == "people"
    for fmt in ("markdown", "latex", "csv"):
        assert "SIMULATED" not in render(fmt, res, provenance(ds), ds.problems)
    assert (
        json.loads(render("json", res, provenance(ds), ds.problems))["data"]["simulated"] is False
    )


# --------------------------------------------------------------------------- point 1: loader


def test_the_analysis_takes_each_trials_completed_row_and_counts_the_rest(tmp_path):
    recs = planted_records(DESIGN, participants=3, repetitions=2, seed=3)
    for rows in recs.values():  # trial 3 skipped, then timed out, then completed
        third = next(r for r in rows if r["trial"] == 3)
        i = rows.index(third)
        lost = {**third, "rating": None, "rating_label": None, "rt_s": None}
        rows[i:i] = [{**lost, "status": "skipped"}, {**lost, "attempt": 2, "status": "timeout"}]
        third["attempt"] = 3
    root = tmp_path / "ds"
    write_dataset(root, recs, responder="keyboard")
    ds = load_dataset(root)
    assert not [p for p in ds.problems if p.severity == "error"]
    plain = load_dataset(_plain(tmp_path))
    assert len(ds.trials) == len(plain.trials)  # the same trials analysed, once each
    assert ds.excluded_skipped == plain.excluded_skipped
    note = "P01: 3 presentation(s) not completed (skipped 2, timeout 1)"
    assert any(n.startswith(note) for n in ds.notes)
    assert any(n.startswith(note) for n in summarize(ds).notes)


def _plain(tmp_path):
    root = tmp_path / "plain"
    recs = planted_records(DESIGN, participants=3, repetitions=2, seed=3)
    write_dataset(root, recs, responder="keyboard")
    return root


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"attempt": 1}, "trial 3 attempt 1 is already on line"),
        ({"attempt": 2}, "trial 3 is completed a second time"),
    ],
)
def test_a_second_row_with_the_same_identity_leaves_the_file_out(tmp_path, change, reason):
    recs = planted_records(DESIGN, participants=3, repetitions=2, seed=3)
    rows = recs["P02"]
    third = next(r for r in rows if r["trial"] == 3)
    rows.append({**third, **change})
    root = tmp_path / "ds"
    write_dataset(root, recs, responder="keyboard")
    errors = [p for p in load_dataset(root).problems if p.severity == "error"]
    assert len(errors) == 1 and "P02" in errors[0].path and reason in errors[0].reason


def _to_v1(data: Path) -> None:
    """Rewrite a trial CSV as format 1 wrote it: no attempt or responder column."""
    rewrite_columns(data, V1_COLUMNS)


def test_format_1_files_are_analysed_as_before_with_a_note(tmp_path):
    recs = planted_records(DESIGN, participants=3, repetitions=2, seed=3)
    for rows in recs.values():  # format 1 repeated a skipped trial under its number
        first = next(r for r in rows if r["trial"] == 4)
        skipped = {**first, "rating": None, "rating_label": None, "rt_s": None}
        rows.insert(rows.index(first), {**skipped, "status": "skipped"})
        first["attempt"] = 2
    v2 = tmp_path / "v2"
    write_dataset(v2, recs, responder="keyboard")
    v1 = tmp_path / "v1"
    write_dataset(v1, recs, responder="keyboard")
    for data in (v1 / "data").glob("*_data.csv"):
        _to_v1(data)
        meta = data.with_name(data.name.replace("_data.csv", "_session.json"))
        doc = json.loads(meta.read_text())
        doc.pop("trial_format")
        meta.write_text(json.dumps(doc))
    a, b = load_dataset(v2), load_dataset(v1)
    assert a.trials.equals(b.trials) and b.origin == "people"
    assert [s.format_version for s in b.sessions] == [1, 1, 1]
    warn = [p.reason for p in b.problems if p.severity == "warning"]
    assert (
        warn.count(
            "trial format 1: attempts taken from the file order, responder 'keyboard' from the "
            "session metadata"
        )
        == 3
    )
    assert [r["t"] for r in summarize(a).rows()] == [r["t"] for r in summarize(b).rows()]
    # without metadata, who answered a format-1 file is unknown: it is left out, by name
    next((v1 / "data").glob("*P01_session-1_session.json")).unlink()
    errors = [p for p in load_dataset(v1).problems if p.severity == "error"]
    assert len(errors) == 1 and "trial format 1 without session metadata" in errors[0].reason


def test_a_format_1_session_is_not_resumed_and_not_touched(tmp_path):
    opts = _opts(tmp_path, script={(3, "rating"): ["Q"]})
    assert run_protocol(opts, out=io.StringIO()).status == "aborted"
    data = Storage(tmp_path / "ds").paths("demo", "R01", 1).data
    _to_v1(data)
    with open(data, "a", encoding="utf-8") as fh:
        fh.write("demo,R01,1,4,1,wood")  # a torn tail, which a resume would cut off
    before = folder_digest(tmp_path / "ds")
    with pytest.raises(StorageError, match=r"trial format 1.*start a new session with --session 2"):
        run_protocol(_opts(tmp_path, resume=True), out=io.StringIO())
    assert folder_digest(tmp_path / "ds") == before


# --------------------------------------------------------------------------- point 3


def test_keyboard_mode_without_a_terminal_is_refused_before_any_file(tmp_path):
    data = tmp_path / "ds"
    proc = subprocess.run(
        [*CLI, "run", str(DEMO), "--participant", "K01", "--data", str(data)],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    (line,) = proc.stderr.strip().splitlines()
    assert "needs a terminal" in line and "--responses simulated" in line
    assert not data.exists()


# --------------------------------------------------------------------------- point 4


def test_missed_deadline_verdict():
    assert missed_verdict(10, 1000, 0.01)[0]  # exactly 1 %: within
    ok, why = missed_verdict(11, 1000, 0.01)
    assert not ok and "11 of 1000 refreshes missed their deadline (1.1 %" in why
    assert "display.max_missed_fraction 1 %" in why and MISSED_DEADLINE_HELP in why
    assert not missed_verdict(0, 0, 1.0)[0]  # nothing measured is no pass
    report = {
        "position_to_output_ms": {"p99": 2.0, "n": 1000},
        "command_rtt_ms": {"p99": 0.5, "n": 1000},
        "samples": 1000,
        "missed_deadlines": 290,
        "refreshes": 1029,
    }
    assert verdict(report, 0.5) == (True, [])
    passed, reasons = verdict(report)  # the default, 1 %
    assert not passed and len(reasons) == 1 and "290 of 1029" in reasons[0]
    late = {**report, "position_to_output_ms": {"p99": 41.0, "n": 1000}}
    passed, reasons = verdict(late, 1)
    assert not passed and reasons == [
        "p99 position-to-output latency 41.0 ms is not under display.max_latency_ms 40 ms"
    ]
    assert verdict(late, 1, max_latency_ms=41.5) == (True, [])
    assert not verdict(late, 1, max_latency_ms=41.0)[0]  # "under": the limit itself fails


@pytest.mark.slow
def test_the_latency_limit_is_the_protocols_and_the_checks(tmp_path):
    """An emulator whose DAC buffer delays the output by 60 ms: the default limit (40 ms, what
    people notice) fails the preflight and the check, naming display.max_latency_ms; the
    demo's relaxed limit (1 s) and --max-latency-ms 1000 pass it."""
    strict = tmp_path / "strict.yaml"
    strict.write_text(DEMO.read_text().replace("  max_latency_ms: 1000\n", ""))
    assert strict.read_text() != DEMO.read_text()
    proc, url = start_emulator(("--deadline-us", "60000"))

    def run(proto: Path, who: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*CLI, "run", str(proto), "--participant", who, "--device", url]
            + ["--responses", "simulated", "--data", str(tmp_path / who)]
            + ["--cache-dir", str(tmp_path / "cache"), "--time-scale", "0.02", "-q"],
            capture_output=True,
            text=True,
            timeout=300,
        )

    def check(*extra: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*CLI, "device", "check", "--device", url, "--quiet", "--json", *extra],
            capture_output=True,
            text=True,
            timeout=180,
        )

    try:
        refused, strict_check = run(strict, "L01"), check("--max-missed-fraction", "1")
        relaxed = check("--max-missed-fraction", "1", "--max-latency-ms", "1000")
        ran = run(DEMO, "L02")
    finally:
        proc.terminate()
        proc.wait(10)
    assert refused.returncode == 2, refused.stderr
    (err,) = refused.stderr.strip().splitlines()
    assert err.startswith("vibrotex: error: preflight failed: device check")
    assert "is not under display.max_latency_ms 40 ms" in err
    assert not list((tmp_path / "L01").rglob("*_data.csv"))  # no session file
    rep = json.loads(strict_check.stdout)
    assert strict_check.returncode == 1 and rep["position_to_output_ms"]["p99"] >= 40.0
    assert rep["max_latency_ms"] == 40.0 and rep["requirement_p99_ms"] == 40.0
    assert any("display.max_latency_ms 40 ms" in why for why in rep["failed_because"])
    rep = json.loads(relaxed.stdout)
    assert relaxed.returncode == 0 and rep["passed"] and rep["max_latency_ms"] == 1000.0
    assert ran.returncode == 0, ran.stderr
    (meta,) = (tmp_path / "L02").rglob("*_session.json")
    assert '"max_latency_ms": 1000' in meta.read_text()


def test_the_latency_limit_is_bounded(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(DEMO.read_text().replace("max_latency_ms: 1000", "max_latency_ms: 0"))
    assert main(["protocol", "validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "max_latency_ms" in err and "bad.yaml:" in err
    assert main(["device", "check", "--device", "loop://", "--max-latency-ms", "1e9"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "--max-latency-ms must be in (0, 1000]" in line


@pytest.mark.slow
def test_a_device_that_misses_its_deadlines_fails_the_preflight_and_the_check(tmp_path):
    """An emulator whose deadline is 1 us misses nearly every refresh: both verdicts fail."""
    proto = tmp_path / "strict.yaml"  # the demo with the default max_missed_fraction (1 %)
    proto.write_text(DEMO.read_text().replace("  max_missed_fraction: 1.0\n", ""))
    proc, url = start_emulator(("--deadline-us", "1"))
    try:
        run = subprocess.run(
            [*CLI, "run", str(proto), "--participant", "D01", "--device", url]
            + ["--responses", "simulated", "--data", str(tmp_path / "ds")]
            + ["--cache-dir", str(tmp_path / "cache"), "--time-scale", "0.02"],
            capture_output=True,
            text=True,
            timeout=180,
        )
        check = subprocess.run(
            [*CLI, "device", "check", "--device", url, "--quiet"],
            capture_output=True,
            text=True,
            timeout=180,
        )
    finally:
        proc.terminate()
        proc.wait(10)
    assert run.returncode == 2, run.stderr
    fail = [ln for ln in run.stdout.splitlines() if ln.startswith("  [FAIL] device check")]
    assert len(fail) == 1 and "refreshes missed their deadline" in fail[0]
    assert "a missed deadline is a refresh whose output came later" in fail[0]
    (err,) = run.stderr.strip().splitlines()
    assert err.startswith("vibrotex: error: preflight failed: device check")
    assert err.endswith("for a dry run on the emulator, pass --no-device-check")
    assert not list((tmp_path / "ds").rglob("*_data.csv"))  # no session file
    assert check.returncode == 1
    assert "FAIL: " in check.stdout and "more than display.max_missed_fraction 1 %" in check.stdout


# --------------------------------------------------------------------------- point 5


def test_participant_ids_differing_only_in_case_are_refused(tmp_path, capsys):
    assert run_protocol(_opts(tmp_path, participant="P01"), out=io.StringIO()).status == (
        "completed"
    )
    before = folder_digest(tmp_path / "ds")
    args = ["run", str(DEMO), "--participant", "p01", "--responses", "simulated"]
    args += ["--device", "loop://", "--data", str(tmp_path / "ds"), "--no-device-check"]
    args += ["--cache-dir", str(tmp_path / "cache"), "-q"]
    assert main(args) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert "p01 differs from the existing P01 only in case" in err and "use P01" in err
    assert folder_digest(tmp_path / "ds") == before
    with pytest.raises(StorageError, match="only in case"):
        Storage(tmp_path / "ds").ensure_new("another-study", "p01", 1)  # within the dataset
    with pytest.raises(VibrotexError, match="participant P01 exists"):
        run_protocol(_opts(tmp_path, participant="p01", resume=True), out=io.StringIO())


def test_the_analysis_warns_of_ids_that_differ_only_in_case(tmp_path):
    recs = planted_records(DESIGN, participants=2, repetitions=2, seed=3)
    write_dataset(tmp_path / "a", recs, responder="keyboard")
    lower = {"p01": [{**r, "subject": "p01"} for r in recs["P01"]]}
    write_dataset(tmp_path / "b", lower, responder="keyboard")
    for f in (tmp_path / "b" / "data").iterdir():
        f.rename(tmp_path / "a" / "data" / f.name)
    ds = load_dataset(tmp_path / "a")
    assert any("participant ids P01 and p01 differ only in case" in p.reason for p in ds.problems)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--out", "res.xlsx"], "extension .xlsx names no output format"),
        (["--out", "results"], "no extension names no output format"),
        (["--out", "res.md", "--format", "latex"], "--format latex does not match"),
        (["--out", "res.tex", "--format", "json"], "--format json does not match"),
    ],
)
def test_analyze_out_refuses_an_unknown_or_mismatched_extension(tmp_path, capsys, args, message):
    root = tmp_path / "sim"
    write_dataset(root, planted_records(DESIGN, participants=2, repetitions=1, seed=3))
    args = [a if not a.startswith("res") else str(tmp_path / a) for a in args]
    assert main(["analyze", str(root), "-q", *args]) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert message in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]  # nothing written
    assert main(["analyze", str(root), "-q", "--out", str(tmp_path / "r.JSON")]) == 0
    assert json.loads((tmp_path / "r.JSON").read_text())["data"]["origin"] == "simulated"


# --------------------------------------------------------------------------- point 6


def _commands(parser: argparse.ArgumentParser, name: str = "vibrotex"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, child in action.choices.items():
                yield from _commands(child, f"{name} {sub}")


def _options(parser: argparse.ArgumentParser):
    skip = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)
    return [a for a in parser._actions if not isinstance(a, skip)]


def test_every_command_is_described_and_every_flag_says_its_default():
    problems = []
    for name, parser in _commands(build_parser()):
        if not parser.description:
            problems.append(f"{name}: no description")
        for a in _options(parser):
            flag = a.option_strings[0] if a.option_strings else a.dest
            if a.help == argparse.SUPPRESS:  # an old spelling, kept working
                continue
            if not a.help:
                problems.append(f"{name} {flag}: no help")
            elif a.default not in (None, False) and not a.required and "default" not in a.help:
                problems.append(f"{name} {flag}: default {a.default!r} not in the help")
    assert problems == []


#: The one flag for each thing, and spellings that must not be offered for it.
CANONICAL = {
    "--dx": ("--dx-um",),
    "--refresh-hz": ("--refresh",),
    "--velocity": ("--speed", "--v-min", "--v-max"),
    "--velocity-sd": ("--speed-sd",),
    "--band-hz": ("--band-limit",),
    "--target-power": (),
}


def test_the_same_thing_has_the_same_flag_everywhere():
    shown: dict[str, list[str]] = {}
    for name, parser in _commands(build_parser()):
        for a in _options(parser):
            if a.help != argparse.SUPPRESS:
                for flag in a.option_strings:
                    shown.setdefault(flag, []).append(name)
    offered = {old: shown[old] for olds in CANONICAL.values() for old in olds if old in shown}
    assert offered == {}
    assert set(shown["--refresh-hz"]) >= {"vibrotex compress", "vibrotex device table"}
    assert set(shown["--target-power"]) == {"vibrotex analyze", "vibrotex protocol power"}
    assert "--power" not in [
        f
        for a in _options(_sub("protocol", "power"))
        for f in a.option_strings
        if a.help != argparse.SUPPRESS
    ]


def _sub(*names: str) -> argparse.ArgumentParser:
    parser = build_parser()
    for n in names:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[n]
    return parser


def test_old_spellings_still_work(capsys):
    assert main(["device", "table", "synthetic:wood:1", "--v-min", "20", "--json"]) == 0
    old = json.loads(capsys.readouterr().out)
    args = ["device", "table", "synthetic:wood:1", "--velocity-range", "20:200", "--json"]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out) == old


@pytest.mark.parametrize("argv", [[], ["device"], ["protocol"], ["textures"]])
def test_a_bare_command_prints_its_usage_and_commands(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: vibrotex{''.join(' ' + a for a in argv)}")
    parser = _sub(*argv)
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert all(f"    {name}" in out for name in action.choices)


def test_errors_name_the_method_as_it_was_asked_for(tmp_path, capsys):
    out = str(tmp_path / "x.vtc")
    args = ["compress", "synthetic:wood", "-o", out, "--method", "threshold", "--levels", "14"]
    assert main(args) == 2
    (err,) = capsys.readouterr().err.strip().splitlines()
    assert "--method threshold with --levels 14 (that is threshold+linear) needs" in err
    assert "error: synthetic:wood: method threshold+linear" not in err
