"""Issue 9, points 1 and 3: one identity per scheduled trial, the experimenter in control.

Every presentation is a row with the trial's schedule number, its attempt and its status;
``(trial, attempt)`` is unique and a trial is completed once, whatever happens (skips,
timeouts, faults, aborts and resumes, drawn at random by hypothesis). The screen names the
trial by that number. ``Q`` asks to confirm, ``?`` shows the keys, an unknown key gets a hint,
``R`` says so, and a resume says where it resumes and shows the instructions again.
"""

from __future__ import annotations

import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_runner_fakes import FakeDisplay, fake_runner, make_stimuli, make_trials

from experiment.errors import VibrotexError
from experiment.session.plan import (
    EXPERIMENTER_HELP,
    SessionPlan,
    attempts_so_far,
    remaining_queue,
)
from experiment.session.records import identity_errors, parse_row
from experiment.session.responses import Key, ScriptedResponses, SimulatedResponses
from experiment.session.storage import Storage, read_journal, read_trials


def _plan(trials, **kw):
    timing = {"stimulus_s": 0.01, "isi_s": 0.005, "iti_s": 0.0, "break_s": 0.01, **kw}
    return SessionPlan(study="unit-study", subject="P01", session=1, trials=tuple(trials), **timing)


def _rater(value=1):
    return lambda trial, stimuli: (value, 0.5)


def _session(root, trials, responses, *, writer=None, display=None, **plan_kw):
    """A runner on a fake display, writing to ``root`` (a new session unless ``writer``)."""
    stim, _ = make_stimuli()
    plan = _plan(trials, **plan_kw)
    if writer is None:
        writer = Storage(root).create_session(plan.study, plan.subject, 1, {"status": "running"})
    runner = fake_runner(plan, stim, responses, writer, display)
    return runner, writer


# --------------------------------------------------------------------------- the queue rule


def test_queue_rule_for_every_status():
    rows = [
        {"trial": 1, "status": "completed"},
        {"trial": 2, "status": "skipped"},  # to the end
        {"trial": 3, "status": "fault"},  # stays first: presented again at once
        {"trial": 3, "status": "timeout"},  # to the end
        {"trial": 4, "status": "aborted"},  # stays first
    ]
    assert remaining_queue([1, 2, 3, 4, 5], rows) == [4, 5, 2, 3]
    assert attempts_so_far(rows) == {1: 1, 2: 1, 3: 2, 4: 1}
    with pytest.raises(VibrotexError, match="not pending"):  # completed twice
        remaining_queue([1, 2], [{"trial": 1, "status": "completed"}] * 2)


def test_identity_errors_name_both_rows():
    rows = [
        {"trial": 1, "attempt": 1, "status": "skipped"},
        {"trial": 1, "attempt": 2, "status": "completed"},
        {"trial": 1, "attempt": 2, "status": "fault"},
        {"trial": 1, "attempt": 3, "status": "completed"},
    ]
    assert identity_errors(rows[:2]) == []
    problems = identity_errors(rows, [f"line {n}" for n in (2, 3, 4, 5)])
    assert problems == [
        "line 4: trial 1 attempt 2 is already on line 3",
        "line 5: trial 1 is completed a second time (first on line 3)",
    ]


# --------------------------------------------------------------------------- sessions


def _check_identity(rows, trials):
    """The invariants of issue 9 point 1 on the rows of a finished session."""
    recs = [parse_row(r) for r in rows]  # schema-valid, rating exactly when completed
    assert identity_errors(recs) == []
    done = sorted(r["trial"] for r in recs if r["status"] == "completed")
    assert done == sorted(t["trial"] for t in trials)  # every trial completed once
    by: dict[int, list[int]] = {}
    for r in recs:
        by.setdefault(r["trial"], []).append(r["attempt"])
    for attempts in by.values():  # attempts are 1, 2, ... in file order
        assert attempts == list(range(1, len(attempts) + 1))
    for r in recs:  # the planned part of a row is the planned trial, whatever the attempt
        t = next(t for t in trials if t["trial"] == r["trial"])
        assert all(r[k] == t[k] for k in t)
    return recs


@pytest.mark.slow
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    skips=st.lists(st.integers(1, 9), max_size=4),
    abort_at=st.one_of(st.none(), st.integers(1, 9)),
    fault_at=st.one_of(st.none(), st.integers(1, 18)),
)
def test_any_mix_of_skips_faults_and_an_abort_keeps_one_identity(
    tmp_path_factory, skips, abort_at, fault_at
):
    root = tmp_path_factory.mktemp("mix")
    _, ids = make_stimuli()
    trials = make_trials(ids)
    script: dict = {}
    for n in skips:  # S at the rating, once per listed occurrence
        script.setdefault((n, "rating"), []).append("S")
    if abort_at is not None:
        script.setdefault((abort_at, "confirm"), []).insert(0, "Q")
    resp = SimulatedResponses(rate=_rater(), script=script)
    display = FakeDisplay([], fail_at=fault_at)
    runner, writer = _session(root, trials, resp, display=display)
    first = runner.run()
    writer.close()
    if first.status != "completed":
        assert abort_at is not None and first.status == "aborted"
        writer, rows, _ = Storage(root).open_for_resume("unit-study", "P01", 1)
        assert rows[-1]["status"] == "aborted"  # the presentation cut short is a row
        rest = SimulatedResponses(rate=_rater(), script=script)  # what the script has left
        runner, writer = _session(root, trials, rest, writer=writer)
        assert runner.run(rows).status == "completed"
        writer.close()
    recs = _check_identity(read_trials(writer.paths.data), trials)
    statuses = [r["status"] for r in recs]
    assert statuses.count("skipped") == len(skips)
    # a fault at the n-th play (there are at least 2 per trial) happens unless an abort came first
    assert statuses.count("fault") <= (fault_at is not None)
    if fault_at is not None and first.status == "completed":
        assert statuses.count("fault") == 1
    assert all(r["responder"] == "simulated" for r in recs)


def test_the_screen_names_each_presentation_by_its_row(tmp_path):
    """What the screen calls "trial 7" is trial 7 in the CSV, with its attempt."""
    _, ids = make_stimuli()
    trials = make_trials(ids)
    script = {(2, "rating"): ["S"], (4, "rating"): ["S"]}
    runner, writer = _session(tmp_path, trials, SimulatedResponses(rate=_rater(), script=script))
    assert runner.run().status == "completed"
    out = runner.out.getvalue()
    shown = [
        (int(n), int(a or 1))
        for n, a in re.findall(r"^\[trial (\d+)(?:, attempt (\d+))? \| done", out, re.M)
    ]
    rows = read_trials(writer.paths.data)
    assert shown == [(int(r["trial"]), int(r["attempt"])) for r in rows]
    assert shown[-2:] == [(2, 2), (4, 2)]
    done = re.findall(r"\| done (\d+) of (\d+) \|", out)
    assert [int(d) for d, _ in done] == [
        sum(1 for r in rows[:i] if r["status"] == "completed") for i in range(len(rows))
    ]
    assert "trial 2 skipped; it will be repeated at the end" in out


# --------------------------------------------------------------------------- the keys


class Typist(SimulatedResponses):
    """Presses ``keys`` first, whatever is asked (like a person), then behaves as simulated."""

    kind = "keyboard"

    def __init__(self, keys, **kw):
        super().__init__(rate=_rater(), **kw)
        self.keys = list(keys)

    def next_key(self, prompt, timeout_s):
        if self.keys:
            return Key(self.keys.pop(0))
        return super().next_key(prompt, timeout_s)


def test_keys_are_shown_once_and_help_and_hints_answer_at_any_prompt(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)[:2]
    runner, writer = _session(tmp_path, trials, Typist(["x", "x", "?", "F1"]))
    assert runner.run().status == "completed"
    out = runner.out.getvalue()
    assert out.startswith(EXPERIMENTER_HELP)
    assert out.count(EXPERIMENTER_HELP) == 2  # at the start, and for "?"
    assert "  now: Space = continue" in out
    # one hint per key and prompt, naming what the prompt takes
    assert out.count("key 'x' does nothing now; Space = continue; ? = experimenter keys") == 1
    assert "key F1 does nothing now" in out
    rows = read_trials(writer.paths.data)
    assert [r["responder"] for r in rows] == ["keyboard", "keyboard"]


def test_q_asks_to_confirm_and_any_other_key_goes_on(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    # trial 1: Q at the rating, then n (not aborted), then a rating; trial 2: Q then Q.
    keys = ["space", "Q", "n", "2", "enter", "Q", "Q"]
    runner, writer = _session(tmp_path, trials, ScriptedResponses(keys))
    result = runner.run()
    assert result.status == "aborted" and result.completed == 1
    out = runner.out.getvalue()
    assert out.count("Abort the session? Q or y = abort and save; any other key = continue") == 2
    assert out.count("not aborted; the session goes on") == 1
    rows = read_trials(writer.paths.data)
    assert [(r["trial"], r["status"], r["rating"]) for r in rows] == [
        ("1", "completed", "1"),
        ("2", "aborted", ""),
    ]
    assert "ABORTED: 1 of" in out


def test_q_at_a_break_or_the_instructions_is_confirmed_too(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    keys = ["Q", "x", "space"]  # Q, then any other key (x) continues; Space starts
    runner, writer = _session(tmp_path, trials, Typist(keys))
    assert runner.run().status == "completed"
    assert "not aborted; the session goes on" in runner.out.getvalue()


def test_replay_says_so_and_stays_one_attempt(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)[:3]
    resp = SimulatedResponses(rate=_rater(), script={(2, "present"): ["R"]})
    runner, writer = _session(tmp_path, trials, resp)
    assert runner.run().status == "completed"
    assert runner.out.getvalue().count("  replaying the pair") == 1
    rows = read_trials(writer.paths.data)
    assert [(r["trial"], r["attempt"]) for r in rows] == [("1", "1"), ("2", "1"), ("3", "1")]
    starts = [e for e in read_journal(writer.paths.journal) if e["event"] == "trial_started"]
    assert [(e["trial"], e["attempt"]) for e in starts].count((2, 1)) == 2


def test_a_resume_says_where_it_resumes_and_waits_at_the_instructions(tmp_path):
    _, ids = make_stimuli()
    trials = make_trials(ids)
    resp = SimulatedResponses(rate=_rater(), script={(4, "rating"): ["Q"]})
    runner, writer = _session(tmp_path, trials, resp)
    assert runner.run().status == "aborted"
    writer.close()
    writer, rows, _ = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    phases: list[str] = []
    resp2 = SimulatedResponses(rate=_rater(), on_prompt=lambda p: phases.append(p.phase))
    runner, writer = _session(tmp_path, trials, resp2, writer=writer)
    assert runner.run(rows).status == "completed"
    out = runner.out.getvalue()
    line = f"resuming session 1 of P01 at trial 4; 3 of {len(trials)} done"
    assert out.splitlines()[:2] == [EXPERIMENTER_HELP, line]
    assert (
        out.index(line) < out.index("You will feel two textures") < out.index("[trial 4, attempt 2")
    )
    assert phases[0] == "instructions"  # nothing is presented before Space


def test_every_responder_says_who_it_is():
    from experiment.session.records import RESPONDERS
    from experiment.session.responses import KeyboardResponses

    kinds = [KeyboardResponses.kind, SimulatedResponses.kind, ScriptedResponses.kind]
    assert kinds == ["keyboard", "simulated", "scripted"] == list(RESPONDERS)
