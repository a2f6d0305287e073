"""Session runner against an in-memory display: order, skip/undo/replay/pause, faults, resume."""

from __future__ import annotations

import io

import pytest
from test_runner_fakes import FakeDisplay, fake_runner, make_stimuli, make_trials, run_options

from experiment.errors import VibrotexError
from experiment.session.plan import SessionPlan, remaining_queue
from experiment.session.records import parse_row
from experiment.session.responses import ScriptedResponses, SimulatedResponses
from experiment.session.runner import SessionRunner
from experiment.session.storage import Storage, read_journal, read_trials


def _plan(trials, **kw):
    timing = {"stimulus_s": 0.01, "isi_s": 0.005, "iti_s": 0.0, "break_s": 0.01, **kw}
    return SessionPlan(study="unit-study", subject="P01", session=1, trials=tuple(trials), **timing)


def _fixed_rater(rating_of):
    def rate(trial, stimuli):
        return rating_of(trial), 0.5

    return rate


def _runner(tmp_path, trials, responses, *, display=None, connect=None, **plan_kw):
    stim, _ = make_stimuli()
    plan = _plan(trials, **plan_kw)
    storage = Storage(tmp_path)
    writer = storage.create_session(plan.study, plan.subject, plan.session, {"status": "running"})
    log: list = []
    runner = fake_runner(plan, stim, responses, writer, display or FakeDisplay(log), connect, log)
    return runner, writer, log


def test_remaining_queue_rule():
    rows = [
        {"trial": "1", "status": "completed"},
        {"trial": "2", "status": "skipped"},
        {"trial": "3", "status": "completed"},
    ]
    assert remaining_queue([1, 2, 3, 4, 5], rows) == [4, 5, 2]
    rows.append({"trial": "2", "status": "completed"})
    assert remaining_queue([1, 2, 3, 4, 5], rows) == [4, 5]
    with pytest.raises(VibrotexError, match="not pending"):
        remaining_queue([1, 2], [{"trial": "7", "status": "completed"}])


def test_full_session_records_every_trial_once_in_order(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: (t["levels"] or 16) % 4))
    runner, writer, log = _runner(tmp_path, trials, resp)
    result = runner.run()
    writer.close()
    assert result.status == "completed"
    rows = read_trials(writer.paths.data)
    assert [int(r["trial"]) for r in rows] == [t["trial"] for t in trials]
    for r, t in zip(rows, trials, strict=True):
        rec = parse_row(r)  # schema-valid
        assert rec["rating"] == (t["levels"] or 16) % 4
        assert rec["status"] == "completed" and rec["stimulus_a"] == t["stimulus_a"]
        assert (
            rec["rating_label"]
            == ["same", "probably same", "probably different", "different"][rec["rating"]]
        )
    # each trial presented A then B through the display interface
    plays = [e[1] for e in log if e[0] == "play"]
    stim, _ = make_stimuli()
    expect = [stim[s].table for t in trials for s in (t["stimulus_a"], t["stimulus_b"])]
    assert plays == expect
    events = [e["event"] for e in read_journal(writer.paths.journal)]
    assert events.count("trial_done") == len(trials)


def test_skip_reschedules_at_end_and_undo_rerates(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    script = {(3, "rating"): ["S"], (4, "confirm"): ["u"], (5, "present"): ["R"]}
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 2), script=script)
    runner, writer, _ = _runner(tmp_path, trials, resp)
    result = runner.run()
    rows = read_trials(writer.paths.data)
    order = [(int(r["trial"]), r["status"]) for r in rows]
    n = len(trials)
    assert order[2] == (3, "skipped") and order[-1] == (3, "completed")
    assert sorted(t for t, s in order if s == "completed") == list(range(1, n + 1))
    assert result.skipped == 1 and result.undos == 1
    events = [e["event"] for e in read_journal(writer.paths.journal)]
    assert {"skipped", "undo", "replay"} <= set(events)
    skipped = parse_row(rows[2])
    assert skipped["rating"] is None and skipped["rt_s"] is None


def test_abort_then_resume_continues_exactly(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 1), script={(4, "rating"): ["Q"]})
    runner, writer, _ = _runner(tmp_path, trials, resp)
    assert runner.run().status == "aborted"
    writer.close()
    writer2, rows, notes = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    # the presentation cut short by the abort is recorded as such, without a rating
    assert [(int(r["trial"]), r["status"]) for r in rows][-1] == (4, "aborted") and notes == []
    assert [int(r["trial"]) for r in rows] == [1, 2, 3, 4] and rows[-1]["rating"] == ""
    stim, _ = make_stimuli()
    resp2 = SimulatedResponses(rate=_fixed_rater(lambda t: 1))
    log: list = []
    r2 = SessionRunner(
        _plan(trials),
        stim,
        FakeDisplay(log),
        lambda: FakeDisplay(log),
        resp2,
        writer2,
        out=io.StringIO(),
        heartbeat_s=0.01,
    )
    assert r2.run(rows).status == "completed"
    back = read_trials(writer2.paths.data)
    nos = [int(r["trial"]) for r in back if r["status"] == "completed"]
    assert nos == [t["trial"] for t in trials]
    # trial 4 came back first, as its second attempt, under the same number
    assert [(r["trial"], r["attempt"], r["status"]) for r in back[3:5]] == [
        ("4", "1", "aborted"),
        ("4", "2", "completed"),
    ]


def test_device_fault_mid_trial_pauses_and_trial_is_redone(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    log: list = []
    bad = FakeDisplay(log, fail_at=6)  # the 6th play: stimulus A of trial 3
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 0))
    runner, writer, _ = _runner(
        tmp_path, trials, resp, display=bad, connect=lambda: FakeDisplay(log)
    )
    out = runner.out
    result = runner.run()
    assert result.status == "completed" and result.faults == 1
    rows = read_trials(writer.paths.data)
    done = [int(r["trial"]) for r in rows if r["status"] == "completed"]
    assert done == [t["trial"] for t in trials]  # completed once each, in order
    # the faulted presentation is a row of its own; the trial came back at once as attempt 2
    assert [(r["trial"], r["attempt"], r["status"]) for r in rows[2:4]] == [
        ("3", "1", "fault"),
        ("3", "2", "completed"),
    ]
    assert rows[2]["rating"] == "" and len(rows) == len(trials) + 1
    journal = read_journal(writer.paths.journal)
    fault = [e for e in journal if e["event"] == "device_fault"]
    assert fault and fault[0]["trial"] == 3
    assert any(e["event"] == "reconnected" for e in journal)
    assert "DEVICE FAULT" in out.getvalue() and "Output is at zero" in out.getvalue()


def test_reconnect_gives_up_and_aborts_with_saving(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    log: list = []

    def never():
        raise OSError("no device")

    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 0))
    runner, writer, _ = _runner(
        tmp_path, trials, resp, display=FakeDisplay(log, fail_at=3), connect=never
    )
    result = runner.run()
    assert result.status == "aborted"
    rows = read_trials(writer.paths.data)
    assert [(r["trial"], r["status"]) for r in rows] == [("1", "completed"), ("2", "fault")]


def test_free_exploration_switches_and_answers(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids, reps=1, practice=0)
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 3))
    runner, writer, log = _runner(tmp_path, trials, resp, mode="free", time_limit_s=5.0)
    assert runner.run().status == "completed"
    plays = [e for e in log if e[0] == "play"]
    assert len(plays) == 2 * len(trials)  # A, then the participant switched to B


def test_keys_must_not_clash():
    with pytest.raises(VibrotexError, match="is a session key"):
        from experiment.session.plan import RatingPoint

        _plan([], points=(RatingPoint(0, "same", "S"), RatingPoint(1, "x", "2")))


def test_scripted_keyboard_like_session(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids, reps=1, practice=0)
    keys = ["space"]  # instructions
    for _ in trials:
        keys += ["2", "enter"]
    resp = ScriptedResponses(keys)
    runner, writer, _ = _runner(tmp_path, trials, resp)
    assert runner.run().status == "completed"
    ratings = [parse_row(r)["rating"] for r in read_trials(writer.paths.data)]
    assert ratings == [1] * len(trials)


def test_pause_and_fault_between_trials(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)  # practice, block 1, block 2: one break
    log: list = []
    first = FakeDisplay(log)
    state = {"broken": False}

    def on_prompt(prompt):
        # the inter-trial interval after trial 4: the next heartbeat fails
        if prompt.phase == "iti" and not state["broken"]:
            if sum(1 for e in log if e[0] == "play") >= 8:
                state["broken"] = True
                first._state = "fault: cable"

    resp = SimulatedResponses(
        rate=_fixed_rater(lambda t: 1), script={(2, "present"): ["P"]}, on_prompt=on_prompt
    )
    runner, writer, _ = _runner(tmp_path, trials, resp, display=first, iti_s=0.05)
    result = runner.run()
    assert result.status == "completed" and result.faults == 1 and state["broken"]
    journal = read_journal(writer.paths.journal)
    events = [e["event"] for e in journal]
    assert "pause" in events and "device_fault" in events
    # a pause ends in "unpause"; "resume" is kept for a process resuming the session
    assert events.index("pause") < events.index("unpause") and "resume" not in events
    fault = next(e for e in journal if e["event"] == "device_fault")
    assert fault["trial"] is None  # between trials: nothing lost
    nos = [int(r["trial"]) for r in read_trials(writer.paths.data)]
    assert nos == [t["trial"] for t in trials]
    # the paused trial was presented again from the start
    starts = [e["trial"] for e in journal if e["event"] == "trial_started"]
    assert starts.count(2) == 2


def test_response_timeout_skips_and_reschedules(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids, reps=1, practice=0)
    first_prompt: list = []

    class Slow(SimulatedResponses):
        def next_key(self, prompt, timeout_s):
            if prompt.phase == "rating" and prompt.trial["trial"] == 2:
                if not first_prompt:
                    first_prompt.append(prompt)
                if prompt is first_prompt[0]:
                    return None  # no answer to the first prompt: the response timeout runs out
            return super().next_key(prompt, timeout_s)

    runner, writer, _ = _runner(
        tmp_path, trials, Slow(rate=_fixed_rater(lambda t: 1)), response_timeout_s=0.05
    )
    result = runner.run()
    rows = read_trials(writer.paths.data)
    assert result.status == "completed" and result.timeouts == 1 and result.skipped == 0
    assert (rows[1]["trial"], rows[1]["attempt"], rows[1]["status"]) == ("2", "1", "timeout")
    assert (rows[-1]["trial"], rows[-1]["attempt"], rows[-1]["status"]) == ("2", "2", "completed")


def test_nobody_answering_pauses_instead_of_spinning(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids, reps=1, practice=0)

    class Absent(SimulatedResponses):
        def next_key(self, prompt, timeout_s):
            if prompt.phase == "rating":
                return None
            return super().next_key(prompt, timeout_s)

    runner, writer, _ = _runner(
        tmp_path, trials, Absent(rate=_fixed_rater(lambda t: 1)), response_timeout_s=0.01
    )
    result = runner.run()
    assert result.status == "aborted"
    events = [e["event"] for e in read_journal(writer.paths.journal)]
    assert events.count("pause") >= 1


def test_few_device_slots_upload_on_demand(tmp_path):
    """A device with 2 slots: tables are swapped in as needed, and A/B are always right."""
    _, ids = make_stimuli()
    trials = make_trials(ids)
    log: list = []
    small = FakeDisplay(log, slots=2)
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 0))
    runner, writer, _ = _runner(
        tmp_path, trials, resp, display=small, connect=lambda: FakeDisplay(log, slots=2)
    )
    check = runner.upload_all()
    assert check.ok and "2 of 4 stimuli uploaded" in check.found
    assert runner.run().status == "completed"
    stim, _ = make_stimuli()
    plays = [e[1] for e in log if e[0] == "play"]
    assert plays == [stim[s].table for t in trials for s in (t["stimulus_a"], t["stimulus_b"])]
    assert all(slot in (0, 1) for e in log if e[0] == "upload" for slot in [e[1]])


def test_a_wav_sink_session_runs_with_the_device_check_skipped(tmp_path):
    """The WAV sink sits behind the same Display seam: a whole session renders to files, and
    the preflight says why it cannot measure latency instead of failing."""
    from pathlib import Path

    from experiment.session.orchestrate import RunOptions, run_protocol

    demo = Path(__file__).resolve().parent.parent / "protocols" / "demo.yaml"
    wav = tmp_path / "wav"
    wav.mkdir()
    out = io.StringIO()
    opts = RunOptions(
        protocol=str(demo),
        participant="W01",
        responses="simulated",
        device=f"wav://{wav}/play{{n}}.wav?velocity=50&duration=0.01",
        data_dir=str(tmp_path / "ds"),
        time_scale=0.02,
        cache_dir=str(tmp_path / "cache"),
    )
    result = run_protocol(opts, out=out)
    assert result.status == "completed", out.getvalue()
    assert "[ok] device check: wav://" in out.getvalue() and "skipped" in out.getvalue()
    rows = read_trials(Storage(tmp_path / "ds").paths("demo", "W01", 1).data)
    plays = sorted(wav.glob("play*.wav"))
    assert len(rows) == result.completed and len(plays) == 2 * len(rows)  # A and B per trial


def test_resume_refuses_a_changed_protocol_and_names_the_next_session(tmp_path):
    import shutil
    from pathlib import Path

    from experiment.session.orchestrate import run_protocol

    proto = tmp_path / "p.yaml"
    shutil.copy(Path(__file__).resolve().parent.parent / "protocols" / "demo.yaml", proto)
    common = dict(protocol=str(proto), participant="C01")
    opts = run_options(tmp_path, **common, script={(3, "present"): ["Q"]})
    first = run_protocol(opts, out=io.StringIO())
    assert first.status == "aborted" and first.completed == 2
    proto.write_text(proto.read_text() + "# edited after the session started\n")
    with pytest.raises(VibrotexError, match=r"SHA-256 differs.*--session 2"):
        run_protocol(run_options(tmp_path, **common, resume=True), out=io.StringIO())
    # nothing was appended, and the session is still resumable with the original protocol
    rows = read_trials(Storage(tmp_path / "ds").paths("demo", "C01", 1).data)
    assert [(r["trial"], r["status"]) for r in rows] == [
        ("1", "completed"),
        ("2", "completed"),
        ("3", "aborted"),
    ]


@pytest.mark.parametrize(("limit", "dwell"), [(0.06, 1.0), (5.0, 0.02)])
def test_simulated_explorer_feels_both_textures_within_the_time_limit(tmp_path, limit, dwell):
    """The simulated explorer dwells on A, then B, then answers; a time limit shorter than
    its dwell shortens the dwell instead of ending the trial before B was felt."""
    _, ids = make_stimuli()
    trials = make_trials(ids, reps=1, practice=0)
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 3), explore_s=dwell)
    runner, writer, log = _runner(tmp_path, trials, resp, mode="free", time_limit_s=limit)
    assert runner.run().status == "completed"
    plays = [e for e in log if e[0] == "play"]
    assert len(plays) == 2 * len(trials)  # A, then B, in every trial


def test_a_failed_upload_preflight_writes_no_session_file(tmp_path):
    """A display too small for the stimuli fails the preflight before any file is written,
    so the same command works once the display is fixed (no 'session exists')."""
    from experiment.session.orchestrate import run_protocol

    small = run_options(tmp_path, participant="U01", device="loop://?max_table=100")
    with pytest.raises(VibrotexError):
        run_protocol(small, out=io.StringIO())
    assert not (tmp_path / "ds").exists() or not any((tmp_path / "ds").rglob("*_data.csv"))
    done = run_protocol(run_options(tmp_path, participant="U01"), out=io.StringIO())
    assert done.status == "completed"


def test_status_line_shows_the_device_playing_on_a_terminal(tmp_path):
    """On a terminal the status line is rewritten while each stimulus plays."""

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    _, ids = make_stimuli()
    trials = make_trials(ids)[:2]
    resp = SimulatedResponses(rate=_fixed_rater(lambda t: 1))
    runner, writer, log = _runner(tmp_path, trials, resp)
    runner.console.out = Tty()
    runner.console.tty = True
    assert runner.run().status == "completed"
    writer.close()
    text = runner.out.getvalue()
    assert "| device playing | presenting A]" in text
    assert "| device playing | presenting B]" in text
    # the screen's trial number is the schedule's (the CSV's trial); progress apart
    assert "[trial 1 | done 0 of 2 | elapsed" in text and "[trial 2 | done 1 of 2 |" in text
