"""The threshold task's trial loop: sinusoid bursts, 2IFC or yes/no answers, adaptive levels.

:class:`ThresholdRunner` sees the same narrow seams as the rating runner
(:mod:`experiment.session.runner`): a display with the time-signal mode
(:class:`~experiment.display.base.SignalDisplay`), a
:class:`~experiment.session.responses.Responses` and a
:class:`~experiment.session.storage.SessionWriter` (threshold rows,
:mod:`experiment.session.threshold_records`). Each frequency has its
:class:`~experiment.psychophysics.tracks.Track` (QUEST+ or a staircase).

A trial: the track gives the level x (dB re 1 um at the skin; a practice trial is clearly
above the prior, a catch trial has none), the calibration turns it into the commanded amplitude
10^((x - G(f)) / 20) um, the burst is rendered at the display's signal rate and uploaded; then

* 2IFC: "interval 1", "interval 2" (the burst plays in the target interval only, the other is
  silent, ``isi_s`` between them), and the participant names the interval (keys 1, 2);
* yes/no: one interval (silent on a catch trial), and the participant answers y or n.

The row is written and fsynced, then the track learns the answer. Experimenter keys as in a
rating session: P pause, R replay the trial, S skip (it comes back at the end with a new
attempt), Q abort (the session can be resumed). A device fault records the interrupted attempt
as ``fault`` and, after the reconnect, presents the trial again.

Resume: the rows on disk are replayed through the tracks (they are pure state machines), which
also checks that each level on disk is the one the procedure asks for.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

from experiment.display.signal import make_signal, sine_burst_um
from experiment.errors import VibrotexError
from experiment.protocol.threshold import ThresholdProtocol
from experiment.psychophysics.observer import DetectionObserver
from experiment.psychophysics.tracks import Track, TrackSpec
from experiment.session.faults import DeviceFault, DeviceSteps, SessionAborted
from experiment.session.plan import CONTINUE_KEYS, EXPERIMENTER_KEYS, SessionResult
from experiment.session.responses import Key, Prompt, Responses
from experiment.session.storage import SessionWriter, utc_now
from experiment.session.threshold_plan import ThresholdTrial, practice_level_db
from experiment.session.threshold_records import parse_threshold_row

__all__ = [
    "ThresholdRunner",
    "DetectionResponses",
    "ANSWER_KEYS",
    "INSTRUCTIONS",
    "outcome_of",
    "pending_queue",
]

#: Answer keys per paradigm.
ANSWER_KEYS: dict[str, dict[str, str]] = {
    "2ifc": {"1": "answer:1", "2": "answer:2"},
    "yesno": {"y": "answer:yes", "n": "answer:no"},
}
INSTRUCTIONS: dict[str, str] = {
    "2ifc": (
        "Rest your fingertip on the contactor. Each trial has two intervals, 1 and 2; one of "
        "them holds a short vibration. Press 1 or 2 for the interval that held it; guess when "
        "you are not sure. Press Space to begin."
    ),
    "yesno": (
        "Rest your fingertip on the contactor. In each trial, press y if you felt a vibration "
        "and n if you did not; some trials have none. Press Space to begin."
    ),
}
_Abort = SessionAborted
_Fault = DeviceFault

_QUESTION = {
    "2ifc": "Which interval held the vibration?  1 / 2",
    "yesno": "Did you feel a vibration?  y = yes, n = no",
}


def outcome_of(record: Mapping[str, Any]) -> bool:
    """What a completed row tells its track: correct (2IFC) or yes (yes/no)."""
    if record["paradigm"] == "2ifc":
        return bool(record["correct"])
    return record["response"] == "yes"


def pending_queue(trial_numbers: Sequence[int], rows: Sequence[Mapping[str, Any]]) -> list[int]:
    """Trials still to run: the plan's order; a completed row removes its trial, any other
    outcome (skipped, timeout, fault, aborted) moves it to the end."""
    queue = list(trial_numbers)
    for r in rows:
        n = int(r["trial"])
        if n not in queue:
            raise VibrotexError(
                f"the data file holds trial {n}, which is not pending in this plan (was the "
                "protocol or the participant id changed since the session started?)"
            )
        queue.remove(n)
        if r["status"] != "completed":
            queue.append(n)
    return queue


@dataclass
class DetectionResponses:
    """The simulated participant of a threshold session (:class:`DetectionObserver`): it
    answers the ``answer`` prompt from the trial's level, and presses every other prompt's
    default key."""

    observer: DetectionObserver
    paradigm: str
    on_prompt: Callable[[Prompt], None] | None = None

    def next_key(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        if self.on_prompt is not None:
            self.on_prompt(prompt)
        if prompt.phase == "answer":
            t = prompt.trial
            assert t is not None
            level = -math.inf if t["level_db"] is None else float(t["level_db"])
            f, no, att = float(t["frequency_hz"]), int(t["trial"]), int(t["attempt"])
            if self.paradigm == "2ifc":
                interval, rt = self.observer.answer_2ifc(
                    f, level, target=int(t["target_interval"]), trial=no, attempt=att
                )
                return Key(str(interval), rt_s=rt)
            yes, rt = self.observer.answer_yesno(f, level, trial=no, attempt=att)
            return Key("y" if yes else "n", rt_s=rt)
        if prompt.phase == "present":
            return None
        return Key(prompt.default) if prompt.default else None

    def close(self) -> None:
        pass


class ThresholdRunner(DeviceSteps):
    """Runs one threshold session (see the module docstring).

    Parameters
    ----------
    proto : ThresholdProtocol
    trials : sequence of ThresholdTrial
        The plan (:func:`experiment.session.threshold_plan.plan_trials`).
    specs : mapping of frequency -> TrackSpec
    display : SignalDisplay
        An opened display that announced the time-signal mode.
    connect : callable
        Returns a new, opened display (after a fault).
    responses : Responses
    writer : SessionWriter
        Of threshold rows.
    responder : str
        ``keyboard``, ``simulated`` or ``scripted`` (the rows' ``responder``).
    signal_rate_hz : int
        The display's signal rate.
    """

    def __init__(
        self,
        proto: ThresholdProtocol,
        trials: Sequence[ThresholdTrial],
        specs: Mapping[float, TrackSpec],
        display: Any,
        connect: Callable[[], Any],
        responses: Responses,
        writer: SessionWriter,
        *,
        responder: str,
        signal_rate_hz: int,
        out: TextIO | None = None,
        time_scale: float = 1.0,
        heartbeat_s: float = 0.2,
        max_reconnects: int | None = None,
        verbose: bool = True,
    ) -> None:
        self.proto = proto
        self.trials = list(trials)
        self.specs = dict(specs)
        self.tracks = {f: Track(proto.procedure, s) for f, s in self.specs.items()}
        self.display = display
        self.connect = connect
        self.responses = responses
        self.writer = writer
        self.responder = responder
        self.rate = int(signal_rate_hz)
        self.out = out or sys.stdout
        self.time_scale = float(time_scale)
        self.heartbeat_s = heartbeat_s
        self.max_reconnects = max_reconnects
        self.verbose = verbose
        self.result = SessionResult(status="aborted")
        self._last_hb = 0.0
        self._t0 = time.monotonic()
        self.on_trial: Callable[[int, int], None] | None = None

    # ------------------------------------------------------------------ output & device
    def say(self, text: str, *, important: bool = False) -> None:
        """A message on the experimenter's screen (routine ones only when verbose)."""
        if self.verbose or important:
            self.out.write(text + "\n")
            self.out.flush()

    def _wait(self, seconds: float | None, prompt: Prompt) -> tuple[str, Key] | None:
        """Wait up to ``seconds`` (scaled; None: forever) for a key the prompt knows."""
        deadline = None if seconds is None else time.monotonic() + seconds * self.time_scale
        while True:
            self._heartbeat()
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                return None
            slice_s = (
                self.heartbeat_s if deadline is None else min(self.heartbeat_s, deadline - now)
            )
            start = time.monotonic()
            key = self.responses.next_key(prompt, slice_s)
            if key is not None:
                action = prompt.keys.get(key.key)
                if action is not None:
                    return action, key
                continue
            spent = time.monotonic() - start
            if spent < slice_s:
                time.sleep(slice_s - spent)

    # ------------------------------------------------------------------ resume
    def _replay(self, rows: Sequence[Mapping[str, str]]) -> tuple[list[int], dict[int, int]]:
        """Feed the rows on disk to the tracks; the queue still to run and attempts so far."""
        typed = [parse_threshold_row(r, where=f"row {i + 2}") for i, r in enumerate(rows)]
        attempts: dict[int, int] = {}
        for rec in typed:
            no = int(rec["trial"])
            attempts[no] = max(attempts.get(no, 0), int(rec["attempt"]))
            if rec["status"] != "completed":
                if rec["status"] in ("skipped", "timeout"):  # requeued; not a fault or an abort
                    self.result.skipped += 1
                continue
            self.result.completed += 1
            if rec["is_practice"]:
                continue
            track = self.tracks.get(float(rec["frequency_hz"]))
            if track is None:
                raise VibrotexError(
                    f"trial {no} on disk tests {rec['frequency_hz']} Hz, not planned"
                )
            level = None if rec["is_catch"] else float(rec["level_db"])
            if level is not None and track.method == "questplus":
                want = track.next_level()
                if abs(want - level) > 1e-9:
                    raise VibrotexError(
                        f"trial {no} on disk was presented at {level:g} dB, but the procedure "
                        f"now asks for {want:g} dB: the protocol or vibrotex changed since the "
                        "session started; start a new session"
                    )
            track.update(level, outcome_of(rec))
        return pending_queue([t.trial for t in self.trials], typed), attempts

    # ------------------------------------------------------------------ a trial
    def _level(self, t: ThresholdTrial, track: Track) -> float | None:
        if t.is_catch:
            return None
        if t.is_practice:
            return practice_level_db(self.proto, self.specs[t.frequency_hz])
        return track.next_level()

    def _row(self, t: ThresholdTrial, attempt: int, level: float | None) -> dict[str, Any]:
        amp = 0.0 if level is None else 10.0 ** (level / 20.0)
        cmd = 0.0 if level is None else self.proto.command_um(t.frequency_hz, level)
        return {
            **t.record(),
            "attempt": attempt,
            "level_db": level,
            "amplitude_um": amp,
            "command_um": cmd,
            "response": None,
            "correct": None,
            "rt_s": None,
            "onset_utc": None,
            "status": "aborted",
            "responder": self.responder,
            "estimate_db": None,
            "reversal": None,
            "signal_crc32": None,
        }

    def _signal(self, t: ThresholdTrial, row: Mapping[str, Any]) -> Any:
        if row["level_db"] is None:
            return None
        stim = self.proto.stimulus
        y = sine_burst_um(
            t.frequency_hz, float(row["command_um"]), stim["duration_s"], stim["ramp_s"], self.rate
        )
        meta = {
            "frequency_hz": t.frequency_hz,
            "command_um": row["command_um"],
            "level_db": row["level_db"],
            "duration_s": stim["duration_s"],
            "ramp_s": stim["ramp_s"],
        }
        return make_signal(y, self.rate, name=f"{t.frequency_hz:g}Hz", meta=meta)

    def _interval(self, signal: Any, prompt: Prompt) -> str | None:
        """One interval: the burst (or silence) for its duration; an interrupting action."""
        if signal is not None:
            self._device("play_signal")
        hit = self._wait(float(self.proto.stimulus["duration_s"]), prompt)
        if signal is not None:
            self._device("stop")
        return hit[0] if hit else None

    def _present(self, t: ThresholdTrial, signal: Any, row: Mapping[str, Any]) -> str | None:
        if signal is not None:
            self._device("upload", 0, signal)
            self._device("select", 0)
        prompt = Prompt("present", dict(EXPERIMENTER_KEYS), trial=row)
        if t.paradigm == "yesno":
            self.say("  [ vibration? ]")
            return self._interval(signal, prompt)
        for interval in (1, 2):
            self.say(f"  [ interval {interval} ]")
            action = self._interval(signal if interval == t.target_interval else None, prompt)
            if action:
                return action
            if interval == 1:
                hit = self._wait(float(self.proto.presentation["isi_s"]), prompt)
                if hit:
                    return hit[0]
        return None

    def _answer(self, t: ThresholdTrial, row: Mapping[str, Any]) -> tuple[str, Any]:
        self.say(_QUESTION[t.paradigm])
        keys = {**ANSWER_KEYS[t.paradigm], **EXPERIMENTER_KEYS}
        prompt = Prompt("answer", keys, trial=row)
        t0 = time.monotonic()
        hit = self._wait(self.proto.presentation["response_timeout_s"], prompt)
        if hit is None:
            return "timeout", None
        action, key = hit
        if not action.startswith("answer:"):
            return action, None
        rt = key.rt_s if key.rt_s is not None else time.monotonic() - t0
        return "answered", (action.split(":", 1)[1], rt)

    def _run_trial(self, t: ThresholdTrial, track: Track, attempt: int) -> dict[str, Any]:
        """Present one trial until it is answered, skipped or timed out; the row to write."""
        row = self._row(t, attempt, self._level(t, track))
        signal = self._signal(t, row)
        row["signal_crc32"] = None if signal is None else signal.crc32
        while True:
            row["onset_utc"] = utc_now()
            self.writer.journal("trial_started", trial=t.trial, attempt=attempt)
            try:
                action = self._present(t, signal, row)
                value: Any = None
                if action is None:
                    action, value = self._answer(t, row)
            except _Fault as f:
                raise _Fault(f.exc, row) from f.exc
            if action == "answered":
                response, rt = value
                return self._answered(t, track, row, response, rt)
            if action == "replay":
                self.writer.journal("replay", trial=t.trial)
                continue
            if action == "pause":
                self._pause(t)
                continue
            if action in ("skip", "timeout"):
                row["status"] = "skipped" if action == "skip" else "timeout"
                return row
            raise _Abort()

    def _answered(
        self, t: ThresholdTrial, track: Track, row: dict[str, Any], response: str, rt: float
    ) -> dict[str, Any]:
        if t.paradigm == "2ifc":
            correct = response == str(t.target_interval)
        else:
            correct = (response == "yes") != t.is_catch
        row.update(response=response, correct=correct, rt_s=round(float(rt), 4), status="completed")
        if not t.is_practice:
            est, rev = track.update(row["level_db"], outcome_of(row))
            row.update(estimate_db=est, reversal=rev if track.method == "staircase" else None)
        return row

    # ------------------------------------------------------------------ pauses, faults
    def _pause(self, t: ThresholdTrial | None) -> None:
        self._device("stop")
        self.writer.journal("pause", trial=None if t is None else t.trial)
        self.say("PAUSED (output at zero). Space = continue, Q = abort and save.")
        hit = self._wait(
            None, Prompt("paused", {"space": "continue", "Q": "abort"}, default="space")
        )
        assert hit is not None
        if hit[0] == "abort":
            raise _Abort()
        self.writer.journal("unpause", trial=None if t is None else t.trial)

    def _handle_fault(self, fault: _Fault, t: ThresholdTrial | None) -> None:
        """Make the output safe, record the fault, and reconnect (asking the experimenter)."""
        self.result.faults += 1
        for op in ("stop", "close"):
            try:
                getattr(self.display, op)()
            except Exception:  # noqa: BLE001 - the device watchdog zeroes the output
                pass
        msg = f"{type(fault.exc).__name__}: {fault.exc}"
        self.writer.journal("device_fault", trial=None if t is None else t.trial, error=msg)
        self.say(
            f"DEVICE FAULT: {msg}. Output is at zero; the trial will be presented again. "
            "Press Enter to reconnect (Q = abort and save).",
            important=True,
        )
        failures = 0
        while True:
            prompt = Prompt("fault", {"enter": "reconnect", "Q": "abort"}, default="enter")
            key = self.responses.next_key(prompt, self.heartbeat_s)
            if key is None or key.key not in prompt.keys:
                time.sleep(0.02)
                continue
            if prompt.keys[key.key] == "abort":
                raise _Abort()
            try:
                self.display = self.connect()
            except (VibrotexError, OSError) as exc:
                failures += 1
                self.say(f"reconnect failed ({exc})", important=True)
                if self.max_reconnects is not None and failures >= self.max_reconnects:
                    raise _Abort() from None
                time.sleep(min(1.0, 0.1 * failures))
                continue
            self.writer.journal("reconnected", attempts=failures + 1)
            return

    def _instructions(self) -> None:
        self.say(INSTRUCTIONS[self.proto.paradigm])
        hit = self._wait(
            None, Prompt("instructions", {**CONTINUE_KEYS, "Q": "abort"}, default="space")
        )
        if hit and hit[0] == "abort":
            raise _Abort()

    def _break(self) -> None:
        secs = float(self.proto.design["break_s"])
        self.say(f"Break: rest for up to {secs:g} s. Space = continue now.")
        hit = self._wait(secs, Prompt("break", {**CONTINUE_KEYS, "Q": "abort"}, default="space"))
        if hit and hit[0] == "abort":
            raise _Abort()

    # ------------------------------------------------------------------ session
    def run(self, done_rows: Sequence[Mapping[str, str]] = ()) -> SessionResult:
        """Run the session from where the rows on disk leave it."""
        queue, attempts = self._replay(done_rows)
        self._t0 = time.monotonic()
        try:
            self._guarded(self._instructions)
            self._loop(queue, attempts)
        except (_Abort, KeyboardInterrupt) as exc:
            return self._stopped(exc, remaining=len(queue), saved=str(self.result.completed))
        self._safe_stop()
        self.result.status = "completed"
        self.say(f"Session complete: {self.result.completed} trials. Thank you!")
        return self._finish()

    def _loop(self, queue: list[int], attempts: dict[int, int]) -> None:
        by_no = {t.trial: t for t in self.trials}
        since_break = 0
        every = self.proto.design["break_every"]
        while queue:
            t = by_no[queue[0]]
            track = self.tracks[t.frequency_hz]
            if not (t.is_practice or t.is_catch) and track.finished:
                queue.pop(0)  # the track stopped early (staircase reversals): not presented
                continue
            if every and since_break >= int(every):
                self._guarded(self._break)
                since_break = 0
            attempt = attempts.get(t.trial, 0) + 1
            attempts[t.trial] = attempt
            # nothing on the screen may tell the participant where (or whether) the burst is
            self.say(
                f"[trial {t.trial} of {len(self.trials)} | {t.frequency_hz:g} Hz"
                f"{' practice' if t.is_practice else ''}]"
            )
            try:
                row = self._run_trial(t, track, attempt)
            except _Fault as fault:
                if fault.row is not None:  # counted as a fault (_handle_fault), not a skip
                    fault.row["status"] = "fault"
                    self.writer.append_trial(fault.row)
                self._handle_fault(fault, t)
                continue  # the trial stays at the head of the queue
            self.writer.append_trial(row)
            queue.pop(0)
            since_break += 1
            if row["status"] == "completed":
                self.result.completed += 1
                self.writer.journal("trial_done", trial=t.trial, response=row["response"])
            else:
                queue.append(t.trial)
                self.result.skipped += 1
                self.writer.journal("skipped", trial=t.trial, reason=row["status"])
            if self.on_trial is not None:
                self.on_trial(self.result.completed, len(self.trials))
            if queue and float(self.proto.presentation["iti_s"]) > 0:
                self._guarded(
                    lambda: self._wait(
                        float(self.proto.presentation["iti_s"]), Prompt("present", {})
                    )
                )

    def _finish(self) -> SessionResult:
        self.result.elapsed_s = time.monotonic() - self._t0
        return self.result
