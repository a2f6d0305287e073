"""The transformed up-down staircase (Levitt 1971), n-down 1-up with step halving.

Levitt (1971), J. Acoust. Soc. Am. 49:467-477: the level goes down one step after ``n``
correct answers in a row and up one step after every error. The rule is in equilibrium where
going down is as likely as going up, P(n correct in a row) = p^n = 1/2, so it converges to

    p* = 0.5^(1/n):    1-up/2-down 70.7 %, 1-up/3-down 79.4 % correct.

The step starts at ``step_db`` and is halved at each reversal (a change of direction) until it
reaches ``min_step_db``. The staircase's own estimate (:meth:`Staircase.estimate_db`) is the
mean of the last even number of reversal levels at the smallest step (Levitt's recommendation;
at most ``mean_of_last`` of them). vibrotex's curve, however, comes from a maximum-likelihood
fit of the psychometric function to every trial (:func:`experiment.psychophysics.fit.fit_threshold`):
the staircase only chooses where to test.

A :class:`Staircase` is a pure state machine: the same answers give the same levels, so a
session is resumed by replaying the answers on disk through :meth:`Staircase.update`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from experiment.errors import InputError

__all__ = ["StaircaseRule", "Staircase", "levitt_target"]


def levitt_target(down: int) -> float:
    """Proportion correct an n-down 1-up staircase converges to: 0.5^(1/n) (Levitt 1971)."""
    if down < 1:
        raise InputError("a staircase needs down >= 1")
    return 0.5 ** (1.0 / down)


@dataclass(frozen=True)
class StaircaseRule:
    """The settings of an n-down 1-up staircase (levels in dB re 1 um).

    Attributes
    ----------
    start_db : float
        First level.
    down : int
        Correct answers in a row before a step down (3: 79.4 % correct).
    step_db, min_step_db : float
        First step and the smallest step (halved at each reversal until it gets there).
    min_db, max_db : float
        Levels are kept inside [min_db, max_db] (max_db: the display's largest amplitude).
    max_trials : int
        The staircase stops after this many trials ...
    max_reversals : int or None
        ... or after this many reversals (None: trials only).
    mean_of_last : int
        Reversals averaged by :meth:`Staircase.estimate_db` (an even number).
    """

    start_db: float
    down: int = 3
    step_db: float = 4.0
    min_step_db: float = 1.0
    min_db: float = -80.0
    max_db: float = 40.0
    max_trials: int = 60
    max_reversals: int | None = None
    mean_of_last: int = 6

    def __post_init__(self) -> None:
        ok = (
            self.down >= 1
            and 0 < self.min_step_db <= self.step_db
            and self.min_db < self.max_db
            and self.max_trials >= 1
            and (self.max_reversals is None or self.max_reversals >= 1)
            and self.mean_of_last >= 2
            and self.mean_of_last % 2 == 0
            and all(math.isfinite(v) for v in (self.start_db, self.min_db, self.max_db))
        )
        if not ok:
            raise InputError(f"invalid staircase settings: {self}")

    @property
    def target_p(self) -> float:
        """The proportion correct the rule converges to (:func:`levitt_target`)."""
        return levitt_target(self.down)


@dataclass
class Staircase:
    """An n-down 1-up staircase; ask :meth:`level_db`, answer with :meth:`update`."""

    rule: StaircaseRule
    level: float = field(init=False)
    step: float = field(init=False)
    history: list[tuple[float, bool]] = field(init=False, default_factory=list)
    reversals: list[tuple[float, float]] = field(init=False, default_factory=list)
    _run: int = field(init=False, default=0)
    _direction: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.level = self._clamp(self.rule.start_db)
        self.step = self.rule.step_db

    def _clamp(self, x: float) -> float:
        return min(self.rule.max_db, max(self.rule.min_db, float(x)))

    @property
    def finished(self) -> bool:
        """Whether the stopping rule is met (trials, or reversals)."""
        r = self.rule
        if len(self.history) >= r.max_trials:
            return True
        return r.max_reversals is not None and len(self.reversals) >= r.max_reversals

    def level_db(self) -> float:
        """The level of the next trial."""
        return self.level

    def update(self, correct: bool) -> bool:
        """Record the answer at the current level and move; returns whether it reversed.

        A reversal is recorded at the level where the direction changed, with the step that
        was in force there; the step is then halved (down to ``min_step_db``).
        """
        self.history.append((self.level, bool(correct)))
        move = 0
        if correct:
            self._run += 1
            if self._run >= self.rule.down:
                move, self._run = -1, 0
        else:
            move, self._run = 1, 0
        reversed_ = False
        if move:
            if self._direction and move != self._direction:
                reversed_ = True
                self.reversals.append((self.level, self.step))
                self.step = max(self.rule.min_step_db, self.step / 2.0)
            self._direction = move
            self.level = self._clamp(self.level + move * self.step)
        return reversed_

    def estimate_db(self) -> float | None:
        """Mean of the last even number of reversal levels (at most ``mean_of_last``).

        Reversals made while the step was still above its minimum are left out when enough
        remain; None before the second reversal.
        """
        levels = [lv for lv, st in self.reversals if st <= self.rule.min_step_db]
        if len(levels) < 2:
            levels = [lv for lv, _ in self.reversals]
        n = min(len(levels), self.rule.mean_of_last)
        n -= n % 2
        if n < 2:
            return None
        return sum(levels[-n:]) / n
