"""The session runner: present pairs, collect ratings, never lose data.

The runner sees three narrow things and nothing else:

* a :class:`~experiment.display.base.Display` (serial device, emulator, loopback or WAV sink),
  plus a ``connect`` function that makes a fresh one after a device fault;
* a :class:`~experiment.session.responses.Responses` (keyboard or simulated participant);
* a :class:`~experiment.session.storage.SessionWriter` (append-only CSV, journal, metadata).

Flow of a session: the experimenter's keys, instructions (repeated on a resume, after a line
saying where the session resumes), practice trials (recorded with ``is_practice``), the trials
in the schedule's order with breaks between blocks, then the end. For each trial the pair is
presented (sequentially, A then B, or by free exploration with A/B switching), the rating is
collected through the key map, a confirmation step offers "undo", and only then is the row
written and fsynced. The next trial starts after that.

Identity: a trial keeps its schedule number (``trial``) for the whole session, and that is the
number on the screen (``[trial 7 | done 6 of 23 | ...]``). Each presentation is one row with
its ``attempt`` (1, 2, ...), its ``status`` (``completed``, ``skipped``, ``timeout``,
``fault``, ``aborted``) and its ``responder`` (who answered). A replay (``R``), or the restart
after a pause, presents the pair again within the attempt, and an undone rating asks again:
the row counts them (``plays``, ``undos``), as the journal does (``replay``, ``undo``), and
records the participant's mean hand speed while A and while B played in the attempt's last
presentation (``speed_a_mm_s``, ``speed_b_mm_s``: :mod:`experiment.session.handspeed`).

Experimenter keys (capitals, so a participant does not hit them by accident): ``P`` pause,
``R`` replay the pair, ``S`` skip (rescheduled at the end, like PsychoPy's
``abortCurrentTrial``), ``Q`` abort and save (confirmed; resumable), ``?`` the keys; what the
keys do at each prompt is :class:`~experiment.session.console.Console`'s business.

Order of trials, live and on resume, is one pure rule
(:func:`~experiment.session.plan.remaining_queue`): start from the schedule; a completed trial
leaves the queue; a skipped or timed-out one moves to its end; a faulted or aborted one stays
first. Replaying the rows already on disk through that rule gives exactly the queue at the
moment of the crash.

A device fault (any :class:`~experiment.display.framing.DeviceError`) during a trial: the output
is stopped (zero; the device's heartbeat watchdog ramps to zero by itself if the link is
gone), the presentation is recorded with ``status = fault`` (no rating), the session pauses
with a message, and after reconnecting (and re-uploading) that trial starts again as its next
attempt. A fault storm pauses, then aborts the session (:mod:`experiment.session.faults`).

The runner knows nothing of protocols or files: :mod:`experiment.session.orchestrate` builds
its plan and storage from a protocol (``vibrotex run`` and ``vibrotex demo``).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, TextIO

from experiment.errors import CalibrationError, VibrotexError
from experiment.session.console import Console, status_text
from experiment.session.faults import DeviceFault, DeviceSteps, FaultStorm, SessionAborted
from experiment.session.handspeed import HandSpeed
from experiment.session.plan import (
    CONFIRM_KEYS,
    CONTINUE_KEYS,
    EXPERIMENTER_HELP,
    EXPERIMENTER_KEYS,
    EXPLORE_KEYS,
    Check,
    SessionPlan,
    SessionResult,
    attempts_so_far,
    format_duration,
    remaining_queue,
)
from experiment.session.records import presentation_record
from experiment.session.responses import Prompt, Responses
from experiment.session.slots import Slots, calibration_summary, upload_summary
from experiment.session.storage import SessionWriter, utc_now

__all__ = ["SessionRunner", "Stimulus"]
_Abort = SessionAborted
_Fault = DeviceFault


class Stimulus(Protocol):
    """What the runner needs of a prepared stimulus: its display table and its texture."""

    @property
    def table(self) -> Any: ...

    @property
    def texture(self) -> Any: ...


class SessionRunner(DeviceSteps):
    """Runs one session.

    Parameters
    ----------
    plan : SessionPlan
    stimuli : mapping of stimulus id -> Stimulus
        Every stimulus the plan's trials name (``stimulus_a``, ``stimulus_b``).
    display : Display
        An opened display.
    connect : callable
        Returns a new, opened display (used to reconnect after a fault).
    responses : Responses
    writer : SessionWriter
    out : text stream
        Where the experimenter's messages and status line go.
    time_scale : float
        Multiplies every presentation duration (1.0 for real sessions; the demo and tests use
        a small value so that simulated sessions run fast).
    max_reconnects : int or None
        Failed reconnection attempts in a row before aborting (None: ask forever).
    responder : str or None
        Who answers, for the ``responder`` column (default: ``responses.kind``, else
        ``"scripted"``).
    """

    def __init__(
        self,
        plan: SessionPlan,
        stimuli: Mapping[str, Stimulus],
        display: Any,
        connect: Callable[[], Any],
        responses: Responses,
        writer: SessionWriter,
        *,
        out: TextIO | None = None,
        time_scale: float = 1.0,
        heartbeat_s: float = 0.2,
        max_reconnects: int | None = None,
        capabilities: Mapping[str, Any] | None = None,
        verbose: bool = True,
        responder: str | None = None,
    ) -> None:
        self.plan = plan
        self.stimuli = stimuli
        self.display = display
        self.connect = connect
        self.responses = responses
        self.writer = writer
        self.time_scale = float(time_scale)
        self.heartbeat_s = heartbeat_s
        self.max_reconnects = max_reconnects
        self.console = Console(
            plan,
            responses,
            out=out,
            verbose=verbose,
            time_scale=time_scale,
            heartbeat_s=heartbeat_s,
            heartbeat=self._heartbeat,
        )
        caps = dict(capabilities or {})
        self.slots = Slots(int(caps.get("slots", 2)))
        self._speed = HandSpeed(caps)
        self._t0 = time.monotonic()
        self._last_hb = 0.0
        self._done_real = 0
        self._trial_time_total = 0.0
        self._skips_in_a_row = 0
        self._idle_rounds = 0
        self._status_args: tuple[int, int, int, int] | None = None
        self.responder = responder or str(getattr(responses, "kind", "scripted"))
        self._attempts: dict[int, int] = {}
        self._current: dict[str, Any] | None = None  # the presentation in progress
        self.result = SessionResult(status="aborted")
        self._storm = FaultStorm()
        self.on_trial: Callable[[int, int], None] | None = None
        missing = {
            s for t in plan.trials for s in (t["stimulus_a"], t["stimulus_b"]) if s not in stimuli
        }
        if missing:
            raise VibrotexError(f"{len(missing)} stimuli of the schedule were not prepared")

    # ------------------------------------------------------------------ output
    @property
    def out(self) -> TextIO:
        """Where the experimenter's messages go (the console's stream)."""
        return self.console.out

    def say(self, text: str, *, important: bool = False) -> None:
        """A message for the experimenter/participant (:meth:`Console.say`)."""
        self.console.say(text, important=important)

    def status_line(self, trial_no: int, attempt: int, done: int, total: int) -> str:
        """The status line (:func:`~experiment.session.console.status_text`), with the time
        left estimated from the trials done so far."""
        per = (
            self._trial_time_total / self._done_real
            if self._done_real
            else self.plan.trial_seconds() * self.time_scale
        )
        try:
            state = self.display.state
        except Exception:  # noqa: BLE001 - a status line must never fail
            state = "unknown"
        elapsed = time.monotonic() - self._t0
        return status_text(trial_no, attempt, done, total, elapsed, per * (total - done), state)

    def _show_status(self, trial_no: int, attempt: int, done: int, total: int) -> None:
        """The experimenter's status line, printed as each trial starts."""
        self._status_args = (trial_no, attempt, done, total)
        if self.console.verbose:
            self.say(f"[{self.status_line(*self._status_args)}]")

    def _live(self, what: str) -> None:
        """On a terminal, keep the status line current while a pair plays (rewritten in
        place, ended by the next message); logs get only the line at each trial's start."""
        if not (self.console.tty and self.console.verbose and self._status_args):
            return
        line = self.status_line(*self._status_args)
        self.console.rewrite(f"[{line} | {what}]")

    # ------------------------------------------------------------------ device
    def _slot_for(self, stim_id: str) -> int:
        table = self.stimuli[stim_id].table
        return self.slots.slot_for(stim_id, lambda slot: self._device("upload", slot, table))

    def upload_all(self) -> Check:
        """Upload as many of the session's stimuli as the device holds (preflight)."""
        ids = list(
            OrderedDict.fromkeys(
                s for t in self.plan.trials for s in (t["stimulus_a"], t["stimulus_b"])
            )
        )
        t0 = time.monotonic()
        refused: list[CalibrationError] = []
        try:
            for sid in ids[: self.slots.count]:
                try:
                    self._slot_for(sid)
                except CalibrationError as exc:  # a WAV sink's calibration: check the rest too
                    refused.append(exc)
        except _Fault as exc:
            return Check("upload", False, f"device error during upload: {exc}")
        if refused:
            raise calibration_summary(refused, len(ids[: self.slots.count]))
        n = min(len(ids), self.slots.count)
        return Check("upload", True, upload_summary(n, len(ids), self.slots, time.monotonic() - t0))

    # ------------------------------------------------------------------ trial
    def _trial_prompt(
        self,
        phase: str,
        trial: Mapping[str, Any],
        pair: tuple[Any, Any],
        keys: Mapping[str, str],
        default: str | None = None,
        ends_at: float | None = None,
    ) -> Prompt:
        merged = {**keys, **EXPERIMENTER_KEYS}
        return Prompt(phase, merged, trial=trial, stimuli=pair, default=default, ends_at=ends_at)

    def _present(self, trial: Mapping[str, Any], pair: tuple[Any, Any]) -> str | None:
        """Present the pair; returns an experimenter action that interrupted it, or None."""
        slots = (self._slot_for(trial["stimulus_a"]), self._slot_for(trial["stimulus_b"]))
        plan = self.plan
        if plan.mode == "sequential":
            prompt = self._trial_prompt("present", trial, pair, {})
            for i, slot in enumerate(slots):
                self._play(slot, i)
                if i == 0:
                    self._count("plays")
                self._live(f"presenting {'AB'[i]}")
                hit = self.console.wait(plan.stimulus_s, prompt)
                self._stop()
                if hit:
                    return hit[0]
                if i == 0:
                    hit = self.console.wait(plan.isi_s, prompt)
                    if hit:
                        return hit[0]
            return None
        # Free exploration: A plays first; a/b/Tab switch; Enter answers.
        self._play(slots[0], 0)
        self._count("plays")
        limit_end = (
            None
            if plan.time_limit_s is None
            else time.monotonic() + plan.time_limit_s * self.time_scale
        )
        try:
            action = self._explore(trial, pair, slots, limit_end)
        except BaseException:
            self._safe_stop()
            raise
        self._stop()
        return action

    def _play(self, slot: int, which: int) -> None:
        """Play ``slot``, stimulus ``which`` (0: A, 1: B) of the pair; its hand speed is
        measured from here (:class:`~experiment.session.handspeed.HandSpeed`)."""
        self._device("select", slot)
        self._device("play")
        self._speed.playing(self.display, which)

    def _stop(self) -> None:
        """Stop the stimulus playing; its telemetry records are kept for the row."""
        self._device("stop")
        self._speed.stopped(self.display)

    def _explore(
        self,
        trial: Mapping[str, Any],
        pair: tuple[Any, Any],
        slots: tuple[int, int],
        limit_end: float | None,
    ) -> str | None:
        current = 0
        felt = {0}
        self.say("  feeling A  (a / b / Tab switch, Enter = answer)")
        while True:
            default = "b" if 1 not in felt else "enter"
            prompt = self._trial_prompt("explore", trial, pair, EXPLORE_KEYS, default, limit_end)
            left = None if limit_end is None else max(0.0, (limit_end - time.monotonic()))
            hit = self.console.wait(None if left is None else left / self.time_scale, prompt)
            if hit is None:
                return None  # time limit: go to the rating
            action = hit[0]
            if action == "answer":
                return None
            if action.startswith("show:") or action == "switch":
                target = 1 - current if action == "switch" else (0 if action == "show:A" else 1)
                if target != current:
                    self._stop()
                    self._play(slots[target], target)
                    current = target
                    felt.add(target)
                    self.say(f"  feeling {'AB'[target]}")
                    self._live(f"feeling {'AB'[target]}")
                continue
            return action

    def _rate(self, trial: Mapping[str, Any], pair: tuple[Any, Any]) -> tuple[str, Any]:
        """Collect a confirmed rating. Returns ``("rated", (point, rt))`` or an action.

        ``Q`` here asks to confirm; when not confirmed the rating is asked again.
        """
        plan = self.plan
        points = {p.value: p for p in plan.points}
        while True:
            self.say(f"{plan.prompt}  {plan.scale_text()}")
            prompt = self._trial_prompt("rating", trial, pair, plan.rating_keys)
            t_prompt = time.monotonic()
            hit = self.console.wait(plan.response_timeout_s, prompt)
            rt_measured = time.monotonic() - t_prompt
            if hit is None:
                return "timeout", None
            action, key = hit
            if action == "abort" and not self.console.abort_confirmed(trial):
                continue
            if not action.startswith("rate:"):
                return action, None
            point = points[int(action.split(":", 1)[1])]
            rt = key.rt_s if key.rt_s is not None else rt_measured
            if not plan.confirm:
                return "rated", (point, rt)
            confirmed = self._confirm(trial, pair, point)
            if confirmed == "confirm":
                return "rated", (point, rt)
            if confirmed == "undo":
                self.writer.journal("undo", trial=int(trial["trial"]), rating=point.value)
                self.result.undos += 1
                self._count("undos")
                self.say("  rating undone; please rate again")
                continue
            if confirmed is None:  # an abort not confirmed: ask the rating again
                continue
            return confirmed, None

    def _confirm(self, trial: Mapping[str, Any], pair: tuple[Any, Any], point: Any) -> str | None:
        """Enter confirms the rating, u undoes it; an experimenter action is returned as is
        (None for an abort that was not confirmed)."""
        self.say(f"  -> {point.label} ({point.key}).  Enter = confirm, u = undo")
        cprompt = Prompt(
            "confirm",
            {**CONFIRM_KEYS, **EXPERIMENTER_KEYS},
            trial=trial,
            stimuli=pair,
            default="enter",
            rating=point.value,
        )
        chit = self.console.wait(None, cprompt)
        assert chit is not None
        if chit[0] == "abort" and not self.console.abort_confirmed(trial):
            return None
        return chit[0]

    def _pause(self, trial: Mapping[str, Any] | None) -> None:
        self._device("stop")
        self.writer.journal("pause", trial=None if trial is None else int(trial["trial"]))
        self.say("PAUSED (output at zero). Space = continue, Q = abort and save.")
        prompt = Prompt(
            "paused", {"space": "continue", "Q": "abort", "?": "help"}, trial=trial, default="space"
        )
        if self.console.ask(None, prompt) == "abort":
            raise _Abort()
        self.writer.journal("unpause", trial=None if trial is None else int(trial["trial"]))
        self.say("continuing; the trial starts again" if trial is not None else "continuing")

    def _run_trial(
        self, trial: Mapping[str, Any], attempt: int, pair: tuple[Any, Any]
    ) -> tuple[str, Any]:
        """One presentation of a trial, repeated within the attempt on replay/pause.

        Returns ``("rated", (onset, point, rt))``, ``("skipped", onset)`` or
        ``("timeout", onset)``; raises :class:`_Abort` (confirmed ``Q``) or :class:`_Fault`.
        While it runs, :attr:`_current` holds the presentation, so that an abort or a fault
        can record it.
        """
        no = int(trial["trial"])
        self._current = {"trial": trial, "attempt": attempt, "plays": 0, "undos": 0}
        while True:  # telemetry is turned on before the onset (the first on each display)
            self._current["onset"] = utc_now()  # where a fault of that request is recorded
            self._speed.ensure_on(self.display, self._device, self.writer.journal)
            onset = utc_now()
            self._current["onset"] = onset
            self._speed.new_presentation()
            self.writer.journal("trial_started", trial=no, attempt=attempt, onset_utc=onset)
            action = self._present(trial, pair)
            if action == "abort":
                if self.console.abort_confirmed(trial):
                    raise _Abort()
                self.say("  the pair is presented again")
                continue
            if action is None:
                action, value = self._rate(trial, pair)
                if action == "rated":
                    return "rated", (onset, *value)
            if action == "replay":
                self.writer.journal("replay", trial=no, attempt=attempt)
                self.say("  replaying the pair")
                continue
            if action == "pause":
                self._pause(trial)
                continue
            if action == "skip":
                return "skipped", onset
            if action == "timeout":
                return "timeout", onset
            if action == "abort":  # confirmed in _rate
                raise _Abort()

    def _count(self, what: str) -> None:
        """Count a presentation of the pair (``plays``) or an undone rating (``undos``) in the
        attempt in progress, for its row."""
        if self._current is not None:
            self._current[what] += 1

    def _row_of(self, cur: Mapping[str, Any], status: str) -> dict:
        """The record of the attempt ``cur`` (:attr:`_current`: the trial, the attempt, the
        onset of its last presentation and its counts) ended as ``status``."""
        return presentation_record(
            cur["trial"],
            cur["attempt"],
            status,
            cur["onset"],
            self.responder,
            plays=cur["plays"],
            undos=cur["undos"],
            speeds=self._speed.speeds(),
        )

    def _record(self, outcome: str, value: Any) -> None:
        """Write the row of the presentation that just ended (rated, skipped or timed out)."""
        cur, self._current = self._current, None  # an interrupt never writes a second row
        assert cur is not None, "no presentation in progress"
        if outcome == "rated":
            _, point, rt = value
            rec = self._row_of(cur, "completed")
            rec.update(rating=point.value, rating_label=point.label, rt_s=round(float(rt), 4))
        else:
            rec = self._row_of(cur, outcome)
        self.writer.append_trial(rec)
        self._attempts[int(cur["trial"]["trial"])] = cur["attempt"]

    def _record_unfinished(self, status: str) -> None:
        """Write the row of a presentation cut short (``fault`` or ``aborted``), if any."""
        cur, self._current = self._current, None
        if cur is None:
            return
        self.writer.append_trial(self._row_of(cur, status))
        self._attempts[int(cur["trial"]["trial"])] = cur["attempt"]

    # ------------------------------------------------------------------ faults
    def _handle_fault(self, fault: _Fault, trial: Mapping[str, Any] | None) -> None:
        """Make the output safe, record the fault, pause and reconnect."""
        self.result.faults += 1
        try:
            self.display.stop()
        except Exception:  # noqa: BLE001 - the link may be gone; the device watchdog zeroes it
            pass
        try:
            self.display.close()
        except Exception:  # noqa: BLE001
            pass
        msg = f"{type(fault.exc).__name__}: {fault.exc}"
        self.writer.journal(
            "device_fault", trial=None if trial is None else int(trial["trial"]), error=msg
        )
        self._storm.check(self.console, trial, self.result.completed)
        what = (
            f"trial {trial['trial']} is recorded as interrupted (status fault) and presented "
            "again after the reconnect"
            if trial is not None
            else "no trial was running"
        )
        self.say(
            f"DEVICE FAULT: {msg}. Output is at zero; the session is paused and {what}. "
            "Check the cable, then press Enter to reconnect (Q = abort and save).",
            important=True,
        )
        self._reconnect(trial)

    def _reconnect(self, trial: Mapping[str, Any] | None) -> None:
        """Ask the experimenter until a reconnect succeeds (or ``Q``, or too many failures)."""
        failures = 0
        while True:
            prompt = Prompt(
                "fault",
                {"enter": "reconnect", "Q": "abort", "?": "help"},
                trial=trial,
                default="enter",
            )
            if self.console.ask(None, prompt, device=False) == "abort":
                raise _Abort()
            try:
                self.display = self.connect()
            except (VibrotexError, OSError) as exc:  # a DeviceError is a VibrotexError
                failures += 1
                self.say(
                    f"reconnect failed ({exc}); press Enter to try again, Q to abort",
                    important=True,
                )
                if self.max_reconnects is not None and failures >= self.max_reconnects:
                    self.say(f"giving up after {failures} failed reconnects", important=True)
                    raise _Abort() from None
                time.sleep(min(1.0, 0.1 * failures))
                continue
            self.slots.clear()
            self.writer.journal("reconnected", attempts=failures + 1)
            self.say(
                "reconnected; uploads are redone as needed and the trial starts again",
                important=True,
            )
            return

    # ------------------------------------------------------------------ session
    def _between(self, phase: str, seconds: float | None, text: str | None = None) -> None:
        """The instructions, a break or the inter-trial interval (``phase``): Space continues
        (not in the interval), ``Q`` aborts after confirming, else it ends after ``seconds``."""
        if text is not None:
            self.say(text)
        cont = {} if phase == "iti" else CONTINUE_KEYS
        default = "space" if cont else None
        prompt = Prompt(phase, {**cont, "Q": "abort", "?": "help"}, default=default)
        if self.console.ask(seconds, prompt) == "abort":
            raise _Abort()

    def run(self, done_rows: Sequence[Mapping[str, Any]] = ()) -> SessionResult:
        """Run the session from where ``done_rows`` (the rows on disk) leave it.

        A resumed session (rows on disk) says where it resumes, then shows the instructions
        again and waits for Space, like a new one.
        """
        plan = self.plan
        by_no = {int(t["trial"]): t for t in plan.trials}
        queue = remaining_queue([int(t["trial"]) for t in plan.trials], done_rows)
        completed_nos = {int(r["trial"]) for r in done_rows if r["status"] == "completed"}
        self._attempts = attempts_so_far(done_rows)
        self.result.completed = len(completed_nos)
        self.result.skipped = sum(1 for r in done_rows if r["status"] == "skipped")
        self.result.timeouts = sum(1 for r in done_rows if r["status"] == "timeout")
        self._t0 = time.monotonic()
        self._skips_in_a_row = self._idle_rounds = 0
        last_block = _last_block(done_rows, by_no)
        try:
            self.say(EXPERIMENTER_HELP)
            if done_rows:
                self.say(self.resume_line(queue, len(completed_nos)), important=True)
            if queue:
                text = self.plan.instructions_text()
                self._guarded(lambda: self._between("instructions", None, text))
            self._trial_loop(queue, by_no, completed_nos, last_block)
        except (_Abort, KeyboardInterrupt) as exc:
            self._record_unfinished("aborted")
            saved = f"{self.result.completed} of {len(self.plan.trials)}"
            return self._stopped(exc, remaining=len(queue), saved=saved)
        self._safe_stop()
        self.result.status = "completed"
        self.say(f"Session complete: {self.result.completed} trials. Thank you!")
        return self._finish()

    def resume_line(self, queue: Sequence[int], done: int) -> str:
        """``resuming session 1 of P03 at trial 7; 6 of 23 done``."""
        plan = self.plan
        where = f"at trial {queue[0]}" if queue else "with every trial done"
        return (
            f"resuming session {plan.session} of {plan.subject} {where}; "
            f"{done} of {len(plan.trials)} done"
        )

    def _trial_loop(
        self,
        queue: list[int],
        by_no: Mapping[int, Mapping[str, Any]],
        completed_nos: set[int],
        last_block: int | None,
    ) -> None:
        """Run the trials of ``queue`` in order until it is empty (skipped ones rejoin it)."""
        total = len(self.plan.trials)
        while queue:
            no = queue[0]
            trial = by_no[no]
            last_block = self._enter_block(int(trial["block"]), last_block)
            attempt = self._attempts.get(no, 0) + 1
            self._show_status(no, attempt, len(completed_nos), total)
            pair = (
                self.stimuli[trial["stimulus_a"]].texture,
                self.stimuli[trial["stimulus_b"]].texture,
            )
            t_start = time.monotonic()
            try:
                outcome, value = self._run_trial(trial, attempt, pair)
            except _Fault as fault:
                self._record_unfinished("fault")
                self._handle_fault(fault, trial)
                continue  # the trial starts again, as its next attempt
            self._record(outcome, value)
            queue.pop(0)
            if outcome == "rated":
                completed_nos.add(no)
                self._count_rated(no, value, t_start)
            else:
                self._count_skipped(no, outcome, queue)
            if self.on_trial is not None:
                self.on_trial(len(completed_nos), total)
            if queue and self.plan.iti_s > 0:
                self._guarded(lambda: self._between("iti", self.plan.iti_s))

    def _enter_block(self, block: int, last_block: int | None) -> int:
        """End the practice or hold the break when a new block starts; the new last block."""
        if last_block is not None and block > last_block:
            if last_block == 0:
                self.say("Practice is over; the experiment starts now.")
            else:
                rest = format_duration(self.plan.break_s)
                text = f"Break before block {block}: rest for up to {rest}. Space = continue now."
                self._guarded(lambda: self._between("break", self.plan.break_s, text))
        return block if last_block is None else max(last_block, block)

    def _count_rated(self, no: int, value: Any, t_start: float) -> None:
        self.result.completed += 1
        self.writer.journal("trial_done", trial=no, rating=value[1].value)
        self._done_real += 1
        self._trial_time_total += time.monotonic() - t_start
        self._idle_rounds = 0
        self._skips_in_a_row = 0

    def _count_skipped(self, no: int, reason: str, queue: list[int]) -> None:
        """A skipped trial (experimenter ``S``) or one without an answer in time (``timeout``)
        moves to the queue's end."""
        queue.append(no)
        if reason == "timeout":
            self.result.timeouts += 1
        else:
            self.result.skipped += 1
        self._skips_in_a_row += 1
        self.writer.journal("skipped", trial=no, reason=reason, rescheduled_position=len(queue))
        why = "skipped" if reason == "skipped" else "not answered in time"
        self.say(f"trial {no} {why}; it will be repeated at the end", important=True)
        if reason == "timeout" and self._skips_in_a_row >= len(queue):
            self._nobody_answers()

    def _nobody_answers(self) -> None:
        """A whole round of trials without an answer: pause; after three rounds, abort."""
        self._idle_rounds += 1
        self._skips_in_a_row = 0
        if self._idle_rounds >= 3:
            self.say("no answers for three rounds of trials", important=True)
            raise _Abort()
        self.say("no answer to any remaining trial: pausing", important=True)
        self._guarded(lambda: self._pause(None))

    def _finish(self) -> SessionResult:
        self.result.elapsed_s = time.monotonic() - self._t0
        self.result.uploads = dict(self.slots.totals)
        return self.result


def _last_block(
    done_rows: Sequence[Mapping[str, Any]], by_no: Mapping[int, Mapping[str, Any]]
) -> int | None:
    """The block of the last row on disk (None for a new session)."""
    if not done_rows:
        return None
    last = by_no.get(int(done_rows[-1]["trial"]))
    return None if last is None else int(last["block"])
