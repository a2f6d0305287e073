"""The experimenter's console: messages on the screen, and what the keys do.

:class:`Console` is the runner's view of the person at the terminal. It writes messages
(:meth:`Console.say`) and waits for keys (:meth:`Console.wait`): a :class:`Prompt` maps decoded
key names (``"Q"``, ``"enter"``, ``"?"``) to actions, so whoever decodes a terminal's bytes
(:class:`~experiment.session.responses.KeyboardResponses`) only produces key names. On top of
that mapping the console gives every prompt the same behaviour:

* ``?`` (action ``help``) shows the experimenter's keys and what the prompt takes, and the wait
  goes on;
* a key the prompt does not know gets a one-line hint (once per key and prompt);
* ``Q`` (action ``abort``) is confirmed through :meth:`Console.abort_confirmed` (``Q`` again
  or ``y``; any other key continues) wherever :meth:`Console.ask` is used.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

from experiment.session.plan import (
    ABORT_CONFIRM_KEYS,
    EXPERIMENTER_HELP,
    SessionPlan,
    format_duration,
)
from experiment.session.responses import Key, Prompt, Responses

__all__ = ["Console", "prompt_keys_text", "status_text"]


def status_text(
    trial_no: int, attempt: int, done: int, total: int, elapsed_s: float, left_s: float, state: str
) -> str:
    """``trial 12 | done 11 of 60 | elapsed 03:10 | remaining ~09:40 | device idle``.

    ``trial`` is the schedule number (the CSV's ``trial``), with the attempt when the trial is
    presented again (``trial 2, attempt 2``); progress is counted apart (``done``: completed
    trials of ``total``).
    """
    which = f"trial {trial_no}" + (f", attempt {attempt}" if attempt > 1 else "")
    return (
        f"{which} | done {done} of {total} | elapsed {format_duration(elapsed_s)} | "
        f"remaining ~{format_duration(max(0.0, left_s))} | device {state}"
    )


def prompt_keys_text(plan: SessionPlan, prompt: Prompt) -> str:
    """What the keys of a prompt do, for hints and ``?`` (empty when nothing is asked)."""
    phase = prompt.phase
    if phase == "rating":
        return plan.scale_text()
    if phase == "confirm":
        return "Enter = confirm, u = undo"
    if phase == "present":
        return "the pair is playing; the question comes after B" if prompt.trial else ""
    if phase == "explore":
        return "a / b / Tab switch, Enter = answer"
    if phase in ("instructions", "break"):
        return "Space = continue"
    if phase == "paused":
        return "Space = continue, Q = abort and save"
    if phase == "fault":
        return "Enter = reconnect, Q = abort and save"
    return ""


def key_name(key: str) -> str:
    """A key as the screen names it: ``'x'`` for a character, ``Escape`` for a named key."""
    return repr(key) if len(key) == 1 else key.capitalize()


class Console:
    """Messages to, and keys from, the experimenter's terminal (see the module docstring).

    Parameters
    ----------
    plan : SessionPlan
        For the rating keys named in hints.
    responses : Responses
        Who presses the keys.
    out : text stream
        Where messages go (a terminal gets its status line rewritten in place).
    verbose : bool
        Routine messages are left out when False; important ones never are.
    time_scale : float
        Multiplies every waiting time.
    heartbeat_s : float
        Longest single wait for a key, and the heartbeat period.
    heartbeat : callable
        Called while waiting with the device connected (keeps the device's watchdog fed).
    """

    def __init__(
        self,
        plan: SessionPlan,
        responses: Responses,
        *,
        out: TextIO | None = None,
        verbose: bool = True,
        time_scale: float = 1.0,
        heartbeat_s: float = 0.2,
        heartbeat: Callable[[], None] = lambda: None,
    ) -> None:
        self.plan = plan
        self.responses = responses
        self.out = out or sys.stdout
        self.tty = bool(getattr(self.out, "isatty", lambda: False)())
        self.verbose = verbose
        self.time_scale = float(time_scale)
        self.heartbeat_s = heartbeat_s
        self.heartbeat = heartbeat
        self._hinted: tuple[int, set[str]] = (0, set())
        self._gone = False  # the screen failed (a hang-up): nothing more is written to it

    def say(self, text: str, *, important: bool = False) -> None:
        """A message for the experimenter/participant (ends any status line).

        Routine messages are left out when ``verbose`` is off; faults and aborts never are.
        """
        if not (self.verbose or important):
            return
        self._write(("\r\x1b[K" if self.tty else "") + text + "\n")

    def rewrite(self, text: str) -> None:
        """Rewrite the current line in place (a terminal's live status line)."""
        self._write(f"\r\x1b[K{text}")

    def _write(self, text: str) -> None:
        """Write to the screen; once the screen is gone (a closed terminal gives EIO on every
        write, a closed pipe EPIPE) the session goes on without it, so that an interruption
        is still recorded in its files (nothing on the screen is data)."""
        if self._gone:
            return
        try:
            self.out.write(text)
            self.out.flush()
        except OSError:
            self._gone = True

    def wait(
        self, seconds: float | None, prompt: Prompt, *, device: bool = True
    ) -> tuple[str, Key] | None:
        """Wait up to ``seconds`` (scaled; None: forever) for a key the prompt knows.

        Returns ``(action, key)`` or None when the time passed. Heartbeats keep flowing
        (unless ``device`` is False: the link is gone). ``?`` (``help``) shows the keys and
        goes on waiting; a key the prompt does not know gets a one-line hint.
        """
        deadline = None if seconds is None else time.monotonic() + seconds * self.time_scale
        while True:
            if device:
                self.heartbeat()
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                return None
            slice_s = (
                self.heartbeat_s if deadline is None else min(self.heartbeat_s, deadline - now)
            )
            start = time.monotonic()
            key = self.responses.next_key(prompt, slice_s)
            if key is not None:
                action = prompt.keys.get(key.key, prompt.otherwise)
                if action == "help":
                    self.show_keys(prompt)
                elif action is not None:
                    return action, key
                else:
                    self.hint(prompt, key.key)
                continue
            spent = time.monotonic() - start
            if spent < slice_s:  # a non-blocking responder: let the time pass here
                time.sleep(slice_s - spent)

    def ask(self, seconds: float | None, prompt: Prompt, *, device: bool = True) -> str | None:
        """:meth:`_wait` for an action outside a trial's presentation; ``Q`` asks to confirm
        and, when not confirmed, the wait goes on (within the same time)."""
        deadline = None if seconds is None else time.monotonic() + seconds * self.time_scale
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            hit = self.wait(None if left is None else left / self.time_scale, prompt, device=device)
            if hit is None:
                return None
            if hit[0] == "abort" and not self.abort_confirmed(prompt.trial, device=device):
                continue
            return hit[0]

    def abort_confirmed(self, trial: Mapping[str, Any] | None, *, device: bool = True) -> bool:
        """``Q`` was pressed: abort only on ``Q`` again or ``y``; any other key continues."""
        self.say(
            "Abort the session? Q or y = abort and save; any other key = continue",
            important=True,
        )
        prompt = Prompt(
            "confirm_abort", ABORT_CONFIRM_KEYS, trial=trial, default="y", otherwise="continue"
        )
        hit = self.wait(None, prompt, device=device)
        assert hit is not None
        if hit[0] == "abort":
            return True
        self.say("  not aborted; the session goes on")
        return False

    def show_keys(self, prompt: Prompt) -> None:
        """``?``: the experimenter's keys, and what the current prompt takes."""
        self.say(EXPERIMENTER_HELP)
        what = prompt_keys_text(self.plan, prompt)
        if what:
            self.say(f"  now: {what}")

    def hint(self, prompt: Prompt, key: str) -> None:
        """One line for a key that does nothing here (once per key and prompt)."""
        if self._hinted[0] != id(prompt):
            self._hinted = (id(prompt), set())
        if key in self._hinted[1]:
            return
        self._hinted[1].add(key)
        name = key_name(key)
        what = prompt_keys_text(self.plan, prompt)
        self.say(
            f"  key {name} does nothing now; {what + '; ' if what else ''}? = experimenter keys"
        )
