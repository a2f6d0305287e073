"""Fault storms, and how a session is stopped: a device that faults again as soon as it is
reconnected.

Reconnecting helps after a pulled cable; it cannot help a device that floods fault reports or
fails every request (v1 cycled through fault and reconnect 383 times in 120 s without a
trial). :class:`FaultStorm` counts the faults since the last completed trial within a sliding
window; more than :data:`FAULT_STORM` of them within :data:`FAULT_STORM_WINDOW_S` seconds is a
storm: the runner pauses for the experimenter, who is told why, and then the session is
aborted (:class:`SessionAborted`: saved and resumable, :mod:`experiment.session.runner`).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import Any

from experiment.session.responses import Prompt

__all__ = ["FAULT_STORM", "FAULT_STORM_WINDOW_S", "FaultStorm", "SessionAborted"]

#: More faults than this within :data:`FAULT_STORM_WINDOW_S`, without a completed trial
#: between them, is a fault storm.
FAULT_STORM = 10
FAULT_STORM_WINDOW_S = 60.0


class SessionAborted(Exception):
    """Ends a session, saved and resumable: the experimenter's ``Q``, failed reconnects, a
    fault storm. ``args[0]``, when given, is the reason the journal records."""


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
