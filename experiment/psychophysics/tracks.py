"""One threshold track per frequency: the procedure a threshold protocol asks for, built once.

A threshold protocol's ``procedure`` section (``data_schema/threshold_protocol.schema.json``)
and a :class:`TrackSpec` (frequency, prior threshold, the levels the display can present) make
a :class:`Track`: QUEST+ (:mod:`experiment.psychophysics.questplus`) or an n-down 1-up
staircase (:mod:`experiment.psychophysics.staircase`), behind one interface. The session
(:mod:`experiment.session.threshold_task`) asks it for levels and tells it the answers; the
analysis (:mod:`analysis.thresholds`) rebuilds the same track from the session's metadata and
its rows, so both sides share this one definition of the grids, priors and rules.

Answers: in 2IFC the outcome is "correct"; in yes/no it is "yes" (a catch trial, no stimulus,
is level ``None``: QUEST+ learns the false-alarm rate from it, a staircase ignores it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from experiment.errors import InputError
from experiment.psychophysics.questplus import QuestPlus, QuestPlusGrid, grid_range
from experiment.psychophysics.staircase import Staircase, StaircaseRule

__all__ = ["TrackSpec", "Track"]


@dataclass(frozen=True)
class TrackSpec:
    """What one track needs besides the procedure section (levels in dB re 1 um).

    Attributes
    ----------
    frequency_hz : float
    prior_db : float
        The prior threshold: the prior curve at this frequency plus its shift.
    min_level_db, max_level_db : float
        The lowest level presented, and the highest the display can present here.
    """

    frequency_hz: float
    prior_db: float
    min_level_db: float
    max_level_db: float

    def __post_init__(self) -> None:
        vals = (self.frequency_hz, self.prior_db, self.min_level_db, self.max_level_db)
        if not all(math.isfinite(v) for v in vals) or not self.min_level_db < self.max_level_db:
            raise InputError(f"invalid threshold track {self}")

    def as_dict(self) -> dict[str, float]:
        """JSON-able fields (recorded in the session metadata)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrackSpec:
        """The inverse of :meth:`as_dict`."""
        try:
            return cls(
                float(d["frequency_hz"]),
                float(d["prior_db"]),
                float(d["min_level_db"]),
                float(d["max_level_db"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"invalid threshold track in the metadata: {exc}") from None


class Track:
    """The adaptive procedure of one frequency.

    Parameters
    ----------
    procedure : mapping
        A threshold protocol's ``procedure`` section, defaults applied.
    spec : TrackSpec
    """

    def __init__(self, procedure: Mapping[str, Any], spec: TrackSpec) -> None:
        self.spec = spec
        self.paradigm = str(procedure["paradigm"])
        self.method = str(procedure["method"])
        self.trials_wanted = int(procedure["trials_per_frequency"])
        self.family = str(procedure["psychometric"]["family"])
        self.lapse = float(procedure["psychometric"]["lapse"])
        self.n_stimulus = 0
        self.n_catch = 0
        self.quest: QuestPlus | None = None
        self.stair: Staircase | None = None
        self.stop_ci_db: float | None = None
        if self.method == "questplus":
            self.quest = QuestPlus(*self._questplus(procedure))
            stop = procedure["questplus"].get("stop_ci_db")
            self.stop_ci_db = None if stop is None else float(stop)
        elif self.method == "staircase":
            self.stair = Staircase(self._staircase_rule(procedure))
        else:
            raise InputError(f"unknown threshold method {self.method!r}")

    def _questplus(self, procedure: Mapping[str, Any]) -> tuple[QuestPlusGrid, Any]:
        q, s = procedure["questplus"], self.spec
        t = q["threshold_db"]
        guesses = (0.5,) if self.paradigm == "2ifc" else tuple(float(g) for g in q["guesses"])
        grid = QuestPlusGrid(
            threshold_db=grid_range(float(t["min"]), float(t["max"]), float(t["step"])),
            slope=tuple(sorted(float(b) for b in q["slopes"])),
            guess=tuple(sorted(guesses)),
            lapse=(self.lapse,),
            stimulus_db=grid_range(s.min_level_db, s.max_level_db, float(q["stimulus_step_db"])),
            family=self.family,
        )
        prior = grid.gaussian_prior(s.prior_db, float(procedure["prior"]["sd_db"]))
        return grid, prior

    def _staircase_rule(self, procedure: Mapping[str, Any]) -> StaircaseRule:
        c, s = procedure["staircase"], self.spec
        start = min(s.prior_db + float(c["start_above_db"]), s.max_level_db)
        return StaircaseRule(
            start_db=max(start, s.min_level_db),
            down=int(c["down"]),
            step_db=float(c["step_db"]),
            min_step_db=float(c["min_step_db"]),
            min_db=s.min_level_db,
            max_db=s.max_level_db,
            max_trials=self.trials_wanted,
            max_reversals=c["max_reversals"],
            mean_of_last=int(c["mean_of_last"]),
        )

    @property
    def finished(self) -> bool:
        """Whether the track needs no more stimulus trials: ``trials_per_frequency`` reached,
        or the procedure's own stopping rule (a staircase's ``max_reversals``; QUEST+'s
        ``stop_ci_db``, the width of the threshold's 95 % credible interval)."""
        if self.n_stimulus >= self.trials_wanted:
            return True
        if self.quest is not None and self.stop_ci_db is not None:
            lo, hi = self.quest.interval("threshold_db", 0.95)
            return hi - lo <= self.stop_ci_db
        return self.stair is not None and self.stair.finished

    def next_level(self) -> float:
        """The level of the next stimulus trial (dB re 1 um)."""
        if self.quest is not None:
            return self.quest.next_stimulus()
        assert self.stair is not None
        return self.stair.level_db()

    def update(self, level_db: float | None, outcome: bool) -> tuple[float | None, bool | None]:
        """Learn from one completed trial (``level_db=None``: a catch trial).

        Returns the running estimate after it and, for a staircase, whether it reversed.
        """
        if level_db is None:
            self.n_catch += 1
            if self.quest is not None:
                self.quest.update(-math.inf, outcome)
            return self.estimate(), None
        self.n_stimulus += 1
        if self.quest is not None:
            self.quest.update(level_db, outcome)
            return self.estimate(), None
        assert self.stair is not None
        if level_db != self.stair.level_db():
            raise InputError(
                f"staircase at {self.spec.frequency_hz:g} Hz: answer at {level_db:g} dB, "
                f"expected {self.stair.level_db():g} dB (the rows do not follow the procedure)"
            )
        reversed_ = self.stair.update(outcome)
        return self.estimate(), reversed_

    def estimate(self) -> float | None:
        """Running estimate: QUEST+ posterior mean of the threshold; staircase reversal mean."""
        if self.quest is not None:
            return self.quest.mean("threshold_db")
        assert self.stair is not None
        return self.stair.estimate_db()
