"""What a session is to run and how it ended: the plan, the rating scale and the queue rule.

Pure values, built before any device or file is touched: :class:`SessionPlan` (the trials in
schedule order, timing, rating scale, instructions), :class:`RatingPoint`, the preflight's
:class:`Check` and the :class:`SessionResult`. The order of trials, live and on resume, is one
pure rule (:func:`remaining_queue`): start from the schedule; a completed trial leaves the
queue; a skipped or timed-out one moves to its end; a faulted or aborted one stays where it
is (it is presented again at once). Replaying the rows already on disk through that rule
gives exactly the queue at the moment of a crash, and :func:`attempts_so_far` the number of
the next presentation of each trial.

The keys are mappings from decoded key names (``"Q"``, ``"enter"``, ``"?"``) to actions;
whoever decodes a terminal's bytes (:mod:`experiment.session.responses`) only has to produce
those names.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from experiment.errors import VibrotexError
from experiment.protocol.keys import (  # the session's keys, shared with the validation
    ABORT_CONFIRM_KEYS,
    CONFIRM_KEYS,
    CONTINUE_KEYS,
    EXPERIMENTER_HELP,
    EXPERIMENTER_KEYS,
    EXPLORE_KEYS,
    RESERVED_KEYS,
    rating_key_problem,
)

__all__ = [
    "RatingPoint",
    "SessionPlan",
    "SessionResult",
    "Check",
    "remaining_queue",
    "attempts_so_far",
    "EXPERIMENTER_KEYS",
    "EXPERIMENTER_HELP",
    "ABORT_CONFIRM_KEYS",
    "CONFIRM_KEYS",
    "CONTINUE_KEYS",
    "EXPLORE_KEYS",
    "RESERVED_KEYS",
    "rating_key_problem",
    "format_duration",
]


@dataclass(frozen=True)
class RatingPoint:
    """One point of the rating scale: value, label and the key that gives it."""

    value: int
    label: str
    key: str


DEFAULT_POINTS = (
    RatingPoint(0, "same", "1"),
    RatingPoint(1, "probably same", "2"),
    RatingPoint(2, "probably different", "3"),
    RatingPoint(3, "different", "4"),
)

#: The instructions shown before the first trial, unless the protocol gives its own
#: (``rating.instructions``): ``{scale}`` becomes the keys and labels, ``{speed}`` the
#: scene's hand speed in mm/s (the spectra are computed for it: Okamoto & Yamada 2013,
#: Sec. 4), and they say that some pairs are identical (the controls).
DEFAULT_INSTRUCTIONS = (
    "You will feel two textures, A and B, one after the other. Stroke the contactor at a "
    "steady speed of about {speed} mm/s, as you were shown. Some pairs are identical. Rate "
    "how different they were: {scale}. Then press Enter to confirm or u to undo. Press Space "
    "to begin."
)
FREE_INSTRUCTIONS = (
    "Explore two textures, A and B, as long as you like, stroking the contactor at a steady "
    "speed of about {speed} mm/s: press a or b (or Tab) to switch between them, and Enter "
    "when you are ready to answer. Some pairs are identical. Rate how different they were: "
    "{scale}. Then press Enter to confirm or u to undo. Press Space to begin."
)


@dataclass(frozen=True)
class SessionPlan:
    """Everything the runner needs to run one session (built from a protocol and a schedule).

    ``trials`` are planned trial records (``data_schema/trial.schema.json`` without the
    response fields), in schedule order, practice trials first.
    """

    study: str
    subject: str
    session: int
    trials: tuple[Mapping[str, Any], ...]
    mode: str = "sequential"
    stimulus_s: float = 2.0
    isi_s: float = 0.5
    iti_s: float = 1.0
    time_limit_s: float | None = None
    response_timeout_s: float | None = None
    expected_response_s: float = 2.0
    break_s: float = 30.0
    points: tuple[RatingPoint, ...] = DEFAULT_POINTS
    prompt: str = "How different were the two textures?"
    instructions: str = DEFAULT_INSTRUCTIONS
    confirm: bool = True
    speed_mm_s: float = 50.0  # the scene's hand speed, for ``{speed}``

    def __post_init__(self) -> None:
        if self.mode not in ("sequential", "free"):
            raise VibrotexError(f"presentation mode must be sequential or free, got {self.mode!r}")
        keys = [p.key for p in self.points]
        if len(set(keys)) != len(keys):
            raise VibrotexError(f"rating keys must differ, got {keys}")
        for key in keys:
            why = rating_key_problem(key)
            if why:
                raise VibrotexError(f"rating key {why}")
        numbers = [int(t["trial"]) for t in self.trials]
        if len(set(numbers)) != len(numbers):
            raise VibrotexError("schedule has duplicate trial numbers")

    @property
    def rating_keys(self) -> dict[str, str]:
        """Key -> ``rate:<value>``."""
        return {p.key: f"rate:{p.value}" for p in self.points}

    def scale_text(self) -> str:
        """``1 = same, 2 = probably same, ...``."""
        return ", ".join(f"{p.key} = {p.label}" for p in self.points)

    def instructions_text(self) -> str:
        """The instructions with ``{scale}`` and ``{speed}`` filled in."""
        return self.instructions.format(scale=self.scale_text(), speed=f"{self.speed_mm_s:g}")

    def trial_seconds(self) -> float:
        """Estimated duration of one trial (for the time-remaining display)."""
        if self.mode == "sequential":
            present = 2 * self.stimulus_s + self.isi_s
        else:
            present = self.expected_response_s
        return present + self.expected_response_s + self.iti_s


@dataclass(frozen=True)
class Check:
    """One preflight check: what was checked, whether it passed, what was found."""

    name: str
    ok: bool
    found: str

    def line(self) -> str:
        return f"  [{'ok' if self.ok else 'FAIL'}] {self.name}: {self.found}"


@dataclass
class SessionResult:
    """Outcome of :meth:`SessionRunner.run`."""

    status: str  # "completed" | "aborted" | "interrupted"
    completed: int = 0
    skipped: int = 0
    timeouts: int = 0
    faults: int = 0
    undos: int = 0
    elapsed_s: float = 0.0
    uploads: dict[str, Any] = field(default_factory=dict)


#: Statuses after which a trial is presented again at the end of the queue.
REQUEUE_STATUSES = frozenset({"skipped", "timeout"})
#: Statuses after which a trial is presented again at once, where it was in the queue.
RETRY_STATUSES = frozenset({"fault", "aborted"})


def remaining_queue(trial_numbers: Sequence[int], rows: Iterable[Mapping[str, Any]]) -> list[int]:
    """The queue of trials still to run, given the rows already recorded (the one rule).

    Start from the schedule order; a ``completed`` row removes its trial; a ``skipped`` or
    ``timeout`` row moves its trial to the end; a ``fault`` or ``aborted`` row leaves it where
    it is. Rows of trials not pending (not in the schedule, or completed already) are an error.
    """
    queue = list(trial_numbers)
    for row in rows:
        n = int(row["trial"])
        if n not in queue:
            raise VibrotexError(
                f"the data file holds trial {n}, which is not pending in this schedule "
                "(was the protocol or participant id changed since the session started?)"
            )
        status = row["status"]
        if status in RETRY_STATUSES:
            continue
        queue.remove(n)
        if status in REQUEUE_STATUSES:
            queue.append(n)
    return queue


def attempts_so_far(rows: Iterable[Mapping[str, Any]]) -> dict[int, int]:
    """Trial number -> how many presentations of it are recorded (the last ``attempt``)."""
    out: dict[int, int] = {}
    for row in rows:
        n = int(row["trial"])
        given = row.get("attempt")
        attempt = int(given) if given not in (None, "") else out.get(n, 0) + 1
        out[n] = max(out.get(n, 0), attempt)
    return out


def format_duration(seconds: float) -> str:
    """``mm:ss`` (or ``h:mm:ss``)."""
    s = max(0, int(round(seconds)))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"
