"""Fault storms, and how a session is stopped: a device that faults again as soon as it is
reconnected.

Reconnecting helps after a pulled cable; it cannot help a device that floods fault reports or
fails every request (v1 cycled through fault and reconnect 383 times in 120 s without a
trial). :class:`FaultStorm` counts the faults since the last completed trial within a sliding
window; more than :data:`FAULT_STORM` of them within :data:`FAULT_STORM_WINDOW_S` seconds is a
storm: the runner pauses for the experimenter, who is told why, and then the session is
aborted (:class:`SessionAborted`: saved and resumable, :mod:`experiment.session.runner`).

:class:`DeviceSteps` is what both session runners (ratings, :mod:`experiment.session.runner`;
thresholds, :mod:`experiment.session.threshold_task`) do with the display: every device call
turns a :class:`~experiment.display.framing.DeviceError` into a :class:`DeviceFault` that the
runner handles (output safe, journal, reconnect), heartbeats, a stop that never fails, and the
journalled end of an aborted or interrupted session.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from experiment.display.framing import DeviceError
from experiment.session.responses import Prompt

__all__ = [
    "FAULT_STORM",
    "FAULT_STORM_WINDOW_S",
    "DeviceFault",
    "DeviceSteps",
    "FaultStorm",
    "SessionAborted",
]

#: More faults than this within :data:`FAULT_STORM_WINDOW_S`, without a completed trial
#: between them, is a fault storm.
FAULT_STORM = 10
FAULT_STORM_WINDOW_S = 60.0


class SessionAborted(Exception):
    """Ends a session, saved and resumable: the experimenter's ``Q``, failed reconnects, a
    fault storm. ``args[0]``, when given, is the reason the journal records."""


class DeviceFault(Exception):
    """A device error during a session step, with the row of the trial in progress (if any)."""

    def __init__(self, exc: BaseException, row: dict[str, Any] | None = None) -> None:
        self.exc, self.row = exc, row
        super().__init__(str(exc))


class DeviceSteps:
    """Display calls of a session runner (a mixin; see the module docstring).

    The runner provides ``display``, ``heartbeat_s``, ``writer``, ``result`` (with
    ``completed``, ``faults`` and ``status``), ``_last_hb``, ``say`` and ``_handle_fault``.
    """

    display: Any
    heartbeat_s: float
    writer: Any
    result: Any
    _last_hb: float

    def say(self, text: str, *, important: bool = False) -> None:  # pragma: no cover
        raise NotImplementedError

    def _handle_fault(self, fault: DeviceFault, trial: Any) -> None:  # pragma: no cover
        raise NotImplementedError

    def _finish(self) -> Any:  # pragma: no cover
        raise NotImplementedError

    def _device(self, op: str, *args: Any) -> Any:
        """``display.op(*args)``; a device error becomes a :class:`DeviceFault`."""
        try:
            return getattr(self.display, op)(*args)
        except DeviceError as exc:
            raise DeviceFault(exc) from exc

    def _heartbeat(self) -> None:
        """A heartbeat when ``heartbeat_s`` has passed since the last (the device's watchdog
        zeroes the output without one)."""
        now = time.monotonic()
        if now - self._last_hb >= self.heartbeat_s:
            self._device("heartbeat")
            self._last_hb = now

    def _safe_stop(self) -> None:
        """Stop the output; never fails (the device watchdog zeroes it if the link is gone)."""
        try:
            self.display.stop()
        except Exception:  # noqa: BLE001 - output is made safe by the device watchdog
            pass

    def _guarded(self, step: Callable[[], Any]) -> None:
        """Run a step between trials; a device fault there pauses and reconnects, then moves on."""
        try:
            step()
        except DeviceFault as fault:
            self._handle_fault(fault, None)

    def _stopped(self, exc: BaseException, *, remaining: int, saved: str) -> Any:
        """Aborted (``Q``, failed reconnects, a fault storm: :class:`SessionAborted`) or
        interrupted (Ctrl-C): output stopped, the abort journalled with its reason, and the
        experimenter told that ``saved`` trials are saved and the session resumable."""
        self._safe_stop()
        interrupted = isinstance(exc, KeyboardInterrupt)
        self.result.status = "interrupted" if interrupted else "aborted"
        self.writer.journal(
            "abort",
            completed=self.result.completed,
            remaining=remaining,
            reason="interrupt" if interrupted else (exc.args[0] if exc.args else "experimenter"),
        )
        self.say(
            f"{'INTERRUPTED' if interrupted else 'ABORTED'}: {saved} trials are saved; resume "
            "this session later with --resume",
            important=True,
        )
        return self._finish()


class FaultStorm:
    """Faults since the last completed trial, in a sliding window of ``window_s`` seconds."""

    def __init__(
        self,
        limit: int = FAULT_STORM,
        window_s: float = FAULT_STORM_WINDOW_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.limit = limit
        self.window_s = window_s
        self.clock = clock
        self._times: deque[float] = deque()
        self._completed = 0

    def fault(self, completed: int = 0) -> bool:
        """Record a fault now, ``completed`` trials into the session; True when it makes a
        storm. A trial completed since the last fault starts the count again."""
        now = self.clock()
        if completed != self._completed:
            self._times.clear()
            self._completed = completed
        self._times.append(now)
        while self._times and now - self._times[0] > self.window_s:
            self._times.popleft()
        return len(self._times) > self.limit

    def message(self) -> str:
        """What the experimenter is told when a storm stops the session."""
        return (
            f"FAULT STORM: {len(self._times)} device faults within {self.window_s:.0f} s "
            "without a completed trial. Output is at zero. The session will be aborted and "
            "saved; check the device, then resume with --resume. Press Enter."
        )

    def check(self, console: Any, trial: Mapping[str, Any] | None, completed: int) -> None:
        """After a fault: in a storm, tell the experimenter through ``console`` (the runner's
        :class:`~experiment.session.console.Console`), wait for a key, and abort."""
        if not self.fault(completed):
            return
        console.say(self.message(), important=True)
        prompt = Prompt("fault", {"enter": "abort", "Q": "abort"}, trial=trial, default="enter")
        console.wait(None, prompt, device=False)
        raise SessionAborted("fault storm")
