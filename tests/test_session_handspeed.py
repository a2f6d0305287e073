"""The hand speed in the trial rows (``speed_a_mm_s``, ``speed_b_mm_s``, trial format 3): the
runner measures each stimulus from the display's telemetry, counts nothing from before a
stimulus or between stimuli, sums the stretches of free exploration, turns telemetry on again
after a reconnect, and records nulls where the display has no telemetry.

Sessions run on a fake display that streams (a hand at one speed for A, another for B, and a
very fast one while nothing plays), and, end to end, on the in-process emulator with a hand at
80 mm/s, and on the WAV sink.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from test_runner_fakes import (
    DEMO,
    FakeDisplay,
    QueuedTelemetry,
    make_stimuli,
    make_trials,
    run_options,
)

from experiment.display.messages import TELEMETRY_DTYPE
from experiment.session.orchestrate import run_protocol
from experiment.session.plan import SessionPlan
from experiment.session.records import parse_row
from experiment.session.responses import SimulatedResponses
from experiment.session.runner import SessionRunner
from experiment.session.storage import Storage, read_journal, read_trials

#: The fake hand's speed while the table of stimulus i plays (table-0 is the reference A).
SPEED_OF_TABLE = {"table-0": 40.0, "table-1": 60.0, "table-2": 70.0, "table-3": 90.0}
IDLE_SPEED = 900.0


class StreamingDisplay(QueuedTelemetry, FakeDisplay):
    """A fake display with telemetry: every call queues 10 records (10 ms apart at 3 kHz) of
    the hand since the last call, at the speed of the table playing (:data:`SPEED_OF_TABLE`),
    or at :data:`IDLE_SPEED` while nothing plays; the refresh index starts just before its
    32-bit wrap."""

    def __init__(self, log: list, refuse: bool = False, **kw) -> None:
        super().__init__(log, **kw)
        self.refuse = refuse
        self.k = (1 << 32) - 1000
        self.x_nm = 20e6
        self.direction = 1.0
        self.queued: list[np.ndarray] = []
        self.decimation: int | None = None

    def open(self) -> dict:
        return {**super().open(), "refresh_hz": 3000.0}

    def _advance(self) -> None:
        if self.decimation is None:
            return
        playing = self._state == "playing" and self.selected is not None
        v = SPEED_OF_TABLE[self.tables[self.selected]] if playing else IDLE_SPEED
        rec = np.zeros(10, TELEMETRY_DTYPE)
        for i in range(10):
            self.k += 30
            self.x_nm += self.direction * v * 0.01 * 1e6
            if not 10e6 < self.x_nm < 70e6:  # turn at the ends of the guide
                self.direction = -self.direction
            rec[i] = (self.k % (1 << 32), round(self.x_nm), 0, 0, 0)
        self.queued.append(rec)

    def try_telemetry(self, decimation: int) -> bool:
        self._check()
        self.log.append(("telemetry", decimation))
        if self.refuse:  # a device without telemetry
            return False
        self.decimation = decimation
        return True

    def select(self, slot: int) -> None:
        self._advance()
        super().select(slot)

    def play(self) -> None:
        self._advance()
        super().play()

    def stop(self) -> None:
        self._advance()
        super().stop()

    def heartbeat(self) -> None:
        self._advance()
        super().heartbeat()


def _runner(
    root: Path,
    script: dict,
    *,
    mode: str = "sequential",
    fail_at: int | None = None,
    refuse: bool = False,
):
    stim, ids = make_stimuli()
    timing = {"time_limit_s": 5.0} if mode == "free" else {}
    plan = SessionPlan(
        study="unit-study",
        subject="P01",
        session=1,
        trials=tuple(make_trials(ids, reps=1)),
        stimulus_s=0.01,
        isi_s=0.005,
        iti_s=0.0,
        break_s=0.01,
        mode=mode,
        **timing,
    )
    writer = Storage(root).create_session("unit-study", "P01", 1, {"status": "running"})
    log: list = []
    display = StreamingDisplay(log, refuse=refuse, fail_at=fail_at)
    runner = SessionRunner(
        plan,
        stim,
        display,
        lambda: StreamingDisplay(log, refuse=refuse),
        SimulatedResponses(rate=lambda trial, stimuli: (2, 0.5), script=script),
        writer,
        out=io.StringIO(),
        heartbeat_s=0.01,
        capabilities=display.open(),
        max_reconnects=3,
    )
    return runner, writer, log, stim


def _expected(stim: dict, row: dict) -> tuple[float, float]:
    return tuple(SPEED_OF_TABLE[stim[row[s]].table] for s in ("stimulus_a", "stimulus_b"))


def test_each_row_has_the_speed_of_its_stimuli_and_nothing_from_between_them(tmp_path):
    runner, writer, log, stim = _runner(tmp_path, {(2, "present"): ["R"]})
    assert runner.run().status == "completed"
    assert log.count(("telemetry", 30)) == 1  # about 100 records a second at 3 kHz
    rows = [parse_row(r) for r in read_trials(writer.paths.data)]
    assert rows and all(r["status"] == "completed" for r in rows)
    for r in rows:  # the idle hand (900 mm/s) never counts
        got = (r["speed_a_mm_s"], r["speed_b_mm_s"])
        assert got == pytest.approx(_expected(stim, r), abs=0.01), r["trial"]


def test_free_mode_sums_every_time_a_stimulus_played(tmp_path):
    # trial 1: A, B, A again, then answer: A's speed is over both stretches of A
    script = {(1, "explore"): ["b", "a", "enter"]}
    runner, writer, log, stim = _runner(tmp_path, script, mode="free")
    assert runner.run().status == "completed"
    rows = [parse_row(r) for r in read_trials(writer.paths.data)]
    plays = [e for e in log if e[0] == "play"]
    assert len(plays) == 2 * len(rows) + 1  # trial 1 played A twice
    for r in rows:
        got = (r["speed_a_mm_s"], r["speed_b_mm_s"])
        assert got == pytest.approx(_expected(stim, r), abs=0.01), r["trial"]


def test_a_reconnect_turns_telemetry_on_again_and_a_cut_row_keeps_what_played(tmp_path):
    # the 5th play is trial 3's A (two plays a trial): it fails before anything of it played
    runner, writer, log, stim = _runner(tmp_path, {}, fail_at=5)
    assert runner.run().status == "completed"
    assert log.count(("telemetry", 30)) == 2  # the session's start, and after the reconnect
    # and the journal says so, with the decimation and the refresh rate it was computed from
    turned = [e for e in read_journal(writer.paths.journal) if e["event"] == "telemetry"]
    assert [(e["decimation"], e["refresh_hz"]) for e in turned] == [(30, 3000.0)] * 2
    rows = [parse_row(r) for r in read_trials(writer.paths.data)]
    fault = next(r for r in rows if r["status"] == "fault")
    assert (fault["speed_a_mm_s"], fault["speed_b_mm_s"]) == (None, None)
    for r in rows:
        if r["status"] == "completed":
            got = (r["speed_a_mm_s"], r["speed_b_mm_s"])
            assert got == pytest.approx(_expected(stim, r), abs=0.01)


def test_a_display_without_telemetry_records_nulls(tmp_path):
    from experiment.session.responses import SimulatedResponses as Sim

    stim, ids = make_stimuli()
    trials = tuple(make_trials(ids, reps=1))
    plan = SessionPlan(
        study="unit-study", subject="P01", session=1, trials=trials, stimulus_s=0.01, iti_s=0.0
    )
    writer = Storage(tmp_path).create_session("unit-study", "P01", 1, {"status": "running"})
    display = FakeDisplay([])
    runner = SessionRunner(
        plan,
        stim,
        display,
        lambda: FakeDisplay([]),
        Sim(rate=lambda t, s: (1, 0.1)),
        writer,
        out=io.StringIO(),
        heartbeat_s=0.01,
        capabilities=display.open(),
    )
    assert runner.run().status == "completed"
    rows = read_trials(writer.paths.data)
    assert rows and {(r["speed_a_mm_s"], r["speed_b_mm_s"]) for r in rows} == {("", "")}


# --------------------------------------------------------------------------- end to end


def _small_protocol(root: Path) -> Path:
    """The demo protocol cut to six trials of 0.5-s stimuli (one stroke of the emulator's
    40-mm stroke at 80 mm/s, so that every stimulus holds one whole stroke period)."""
    text = DEMO.read_text()
    for old, new in (
        ("levels: [16, 14, 12, 10, 6]", "levels: [12]"),
        ("shift_db: [-10, 0, 6]", "shift_db: [0]"),
        ("per_texture: 4", "per_texture: 1"),
        ("repetitions: 3", "repetitions: 1"),
        ("stimulus_s: 0.2", "stimulus_s: 0.5"),
    ):
        assert old in text
        text = text.replace(old, new)
    path = root / "speed.yaml"
    path.write_text(text)
    return path


def _rows(root: Path) -> list[dict]:
    paths = Storage(root / "ds").paths("demo", "S01", 1)
    return [parse_row(r) for r in read_trials(paths.data)]


@pytest.mark.slow
@pytest.mark.parametrize("hand", ["stroke", "trajectory"])
def test_a_session_on_the_emulator_records_the_simulated_hand_speed(tmp_path, hand):
    # speed_sd=0: every stroke at 80 mm/s on average, but with a minimum-jerk profile (the
    # speed varies within a stroke, peak 1.875 x), so only windows of whole strokes average
    # to 80; the trajectory is a triangle wave, 80 mm/s throughout but at the two turns
    if hand == "stroke":
        url = "loop://?speed_mm_s=80&speed_sd=0"
    else:
        traj = tmp_path / "triangle.csv"
        traj.write_text("t_s,x_mm\n0,5\n0.875,75\n1.75,5\n")
        url = f"loop://?trajectory={traj}"
    proto = str(_small_protocol(tmp_path))
    opts = run_options(tmp_path, protocol=proto, device=url, time_scale=1.0, participant="S01")
    assert run_protocol(opts, out=io.StringIO()).status == "completed"
    rows = [r for r in _rows(tmp_path) if r["status"] == "completed"]
    assert len(rows) == 6
    for r in rows:
        for col in ("speed_a_mm_s", "speed_b_mm_s"):
            assert r[col] == pytest.approx(80.0, rel=0.03), (r["trial"], col)


@pytest.mark.slow
def test_a_session_on_the_wav_sink_records_null_speeds(tmp_path):
    url = f"wav://{tmp_path}/plays/{{n}}.wav?duration=0.05"
    proto = str(_small_protocol(tmp_path))
    opts = run_options(tmp_path, protocol=proto, device=url, participant="S01")
    assert run_protocol(opts, out=io.StringIO()).status == "completed"
    rows = _rows(tmp_path)
    assert rows and all(r["speed_a_mm_s"] is None and r["speed_b_mm_s"] is None for r in rows)


def test_a_device_that_refuses_telemetry_runs_the_session_with_null_speeds(tmp_path):
    # the review: the refusal (Ack UNKNOWN_TYPE) was a device fault, the reconnect asked
    # again, and the fault storm aborted every session on such a device
    runner, writer, log, stim = _runner(tmp_path, {}, refuse=True)
    assert runner.run().status == "completed"
    assert log.count(("telemetry", 30)) == 1  # asked once, not after every fault
    rows = [parse_row(r) for r in read_trials(writer.paths.data)]
    assert rows and all(r["status"] == "completed" for r in rows)
    assert all(r["speed_a_mm_s"] is None and r["speed_b_mm_s"] is None for r in rows)
    (event,) = [e for e in read_journal(writer.paths.journal) if e["event"] == "telemetry"]
    assert event["streaming"] is False


def test_the_emulator_refusing_telemetry_still_runs_a_session(tmp_path, monkeypatch):
    # the same through the real serial protocol: an emulator that answers TelemetryControl
    # with Ack(UNKNOWN_TYPE), as a device without telemetry does
    from experiment.display import messages as m
    from experiment.display.emulator import core

    def refuse(self, req, t):
        return self._ack(req, m.Status.UNKNOWN_TYPE)

    monkeypatch.setitem(core.EmulatorCore._HANDLERS, m.TelemetryControl, refuse)
    proto = str(_small_protocol(tmp_path))
    opts = run_options(tmp_path, protocol=proto, device="loop://", participant="S01")
    assert run_protocol(opts, out=io.StringIO()).status == "completed"
    rows = _rows(tmp_path)
    assert rows and all(r["status"] == "completed" for r in rows)
    assert all(r["speed_a_mm_s"] is None and r["speed_b_mm_s"] is None for r in rows)
