"""QUEST+ (Watson 2017) on a numpy grid: a Bayesian adaptive threshold procedure.

Watson, A. B. (2017). "QUEST+: A general multidimensional Bayesian adaptive psychometric
method." Journal of Vision 17(3):10; its one-dimensional-outcome ancestor is the psi method of
Kontsevich & Tyler (1999), Vision Research 39:2729-2737.

The parameters theta = (threshold t, slope beta, guess g, lapse l) live on a grid
(:class:`QuestPlusGrid`); the stimulus x on a grid of candidate levels. With the likelihood
P(r = 1 | x, theta) = psi(x; theta) (:func:`experiment.psychophysics.psychometric.psi`) and the
posterior pi(theta) after the trials so far, QUEST+ presents the x that minimises the expected
entropy of the next posterior:

    p_r(x)   = sum_theta P(r | x, theta) pi(theta)
    EH(x)    = sum_r p_r(x) H(pi_r),   pi_r(theta) = P(r | x, theta) pi(theta) / p_r(x)
    H(pi)    = -sum_theta pi(theta) ln pi(theta)

computed for every candidate x at once (:meth:`QuestPlus.expected_entropy`). After the answer, pi <- P(r | x, theta) pi / p_r (Bayes). The
threshold estimate is the posterior mean of t, with an equal-tailed credible interval of its
marginal (:meth:`QuestPlus.interval`).

For two-interval forced choice the guess rate is the single value 0.5; for yes/no it is a grid
dimension of its own, informed by the catch trials (x = -inf, where P(yes) = g exactly).

The procedure is a pure state machine: replaying the answers on disk through
:meth:`QuestPlus.update` rebuilds its state exactly, which is how a session is resumed and how
:mod:`analysis.thresholds` recomputes the posterior from the records.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import xlogy

from experiment.errors import InputError
from experiment.psychophysics.psychometric import FAMILIES, psi

__all__ = ["QuestPlusGrid", "QuestPlus", "grid_range", "PARAMETERS"]

#: Names of the parameter dimensions, in the order of the posterior's axes.
PARAMETERS = ("threshold_db", "slope", "guess", "lapse")
#: The grid is bounded (parameters x candidate stimuli) so that one trial stays cheap.
MAX_GRID = 2_000_000


def grid_range(lo: float, hi: float, step: float) -> tuple[float, ...]:
    """``lo, lo + step, ... <= hi`` (inclusive, rounded to 1e-9 to avoid float drift)."""
    if not (math.isfinite(lo) and math.isfinite(hi) and step > 0 and lo <= hi):
        raise InputError(f"grid range needs lo <= hi and step > 0, got {lo}, {hi}, {step}")
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    if n > 100_000:
        raise InputError(f"grid range of {n} points is too fine")
    return tuple(round(lo + i * step, 9) for i in range(n))


@dataclass(frozen=True)
class QuestPlusGrid:
    """The parameter and stimulus grids of a QUEST+ procedure (levels in dB re 1 um)."""

    threshold_db: tuple[float, ...]
    slope: tuple[float, ...]
    guess: tuple[float, ...]
    lapse: tuple[float, ...]
    stimulus_db: tuple[float, ...]
    family: str = "weibull"

    def __post_init__(self) -> None:
        for name in (*PARAMETERS, "stimulus_db"):
            values = getattr(self, name)
            if len(values) < 1 or not all(math.isfinite(v) for v in values):
                raise InputError(f"QUEST+ grid: {name} needs finite values")
            if list(values) != sorted(set(values)):
                raise InputError(f"QUEST+ grid: {name} must increase strictly")
        if self.family not in FAMILIES:
            raise InputError(f"QUEST+ grid: family must be one of {', '.join(FAMILIES)}")
        if min(self.slope) <= 0:
            raise InputError("QUEST+ grid: slopes must be positive")
        if min(self.guess) < 0 or min(self.lapse) < 0 or max(self.guess) + max(self.lapse) >= 1:
            raise InputError("QUEST+ grid: need guess, lapse >= 0 and guess + lapse < 1")
        if self.size * len(self.stimulus_db) > MAX_GRID:
            raise InputError(
                f"QUEST+ grid of {self.size} parameter points x {len(self.stimulus_db)} "
                f"stimuli is larger than {MAX_GRID}; use coarser steps"
            )

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """Posterior shape: (thresholds, slopes, guesses, lapses)."""
        return (len(self.threshold_db), len(self.slope), len(self.guess), len(self.lapse))

    @property
    def size(self) -> int:
        """Number of parameter points."""
        return int(np.prod(self.shape))

    def axes(self) -> tuple[NDArray[np.float64], ...]:
        """The four parameter axes, broadcastable against the posterior's shape."""
        t = np.asarray(self.threshold_db)[:, None, None, None]
        b = np.asarray(self.slope)[None, :, None, None]
        g = np.asarray(self.guess)[None, None, :, None]
        lam = np.asarray(self.lapse)[None, None, None, :]
        return t, b, g, lam

    def p_yes(self, x_db: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """P(correct or yes | x, theta) for every parameter point: shape (..., size)."""
        t, b, g, lam = self.axes()
        x = np.asarray(x_db, dtype=np.float64)
        p = psi(x.reshape(x.shape + (1, 1, 1, 1)), t, b, g, lam, self.family)
        return p.reshape(x.shape + (self.size,))

    def gaussian_prior(self, mean_db: float, sd_db: float) -> NDArray[np.float64]:
        """A prior: normal on the threshold (mean, sd in dB), uniform on the rest."""
        if not (math.isfinite(mean_db) and sd_db > 0):
            raise InputError("QUEST+ prior needs a finite mean and a positive sd")
        t = np.asarray(self.threshold_db)
        w = np.exp(-0.5 * ((t - mean_db) / sd_db) ** 2)
        if not w.sum() > 0:
            w = np.ones_like(t)
        prior = np.broadcast_to(w[:, None, None, None], self.shape).astype(np.float64)
        return prior / prior.sum()


def _binary_entropy(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """h(p) = -p ln p - (1 - p) ln(1 - p), with 0 ln 0 = 0."""
    return -xlogy(p, p) - xlogy(1.0 - p, 1.0 - p)


class QuestPlus:
    """A QUEST+ procedure: :meth:`next_stimulus`, then :meth:`update` with the answer.

    Parameters
    ----------
    grid : QuestPlusGrid
    prior : ndarray, optional
        Prior over the parameter grid (shape ``grid.shape``); uniform when omitted.

    Examples
    --------
    >>> from experiment.psychophysics.questplus import QuestPlus, QuestPlusGrid, grid_range
    >>> g = QuestPlusGrid(grid_range(-40, 0, 1), (2.0, 4.0), (0.5,), (0.02,), grid_range(-40, 10, 1))
    >>> q = QuestPlus(g, g.gaussian_prior(-20.0, 8.0))
    >>> x = q.next_stimulus()
    >>> q.update(x, True)
    >>> -40 <= q.mean("threshold_db") <= 0
    True
    """

    def __init__(self, grid: QuestPlusGrid, prior: NDArray[np.float64] | None = None) -> None:
        self.grid = grid
        if prior is None:
            prior = np.ones(grid.shape)
        prior = np.asarray(prior, dtype=np.float64)
        if prior.shape != grid.shape or not np.all(np.isfinite(prior)) or np.any(prior < 0):
            raise InputError(f"QUEST+ prior must be non-negative and of shape {grid.shape}")
        total = prior.sum()
        if not total > 0:
            raise InputError("QUEST+ prior sums to zero")
        self.posterior = (prior / total).ravel()
        self._stimuli = np.asarray(grid.stimulus_db, dtype=np.float64)
        self._p_yes = grid.p_yes(self._stimuli)  # (S, P)
        self._h_yes = _binary_entropy(self._p_yes)  # (S, P)
        self.history: list[tuple[float, bool]] = []

    # -- choosing -----------------------------------------------------------------------
    def expected_entropy(self) -> NDArray[np.float64]:
        """EH(x) for every candidate stimulus (module docstring).

        Notes
        -----
        Expanding ln q_r = ln P(r | x, theta) + ln pi(theta) in the sum gives
        EH(x) = H(pi) + sum_theta pi(theta) h(P(1 | x, theta)) - h(p_1(x)), with the binary
        entropy h(p) = -p ln p - (1 - p) ln(1 - p): the posterior entropy minus the mutual
        information of the answer and the parameters. h(P) is computed once, so a trial
        costs two matrix-vector products.
        """
        post = self.posterior
        p1 = np.clip(self._p_yes @ post, 0.0, 1.0)
        return self.entropy() + self._h_yes @ post - _binary_entropy(p1)

    def next_stimulus(self) -> float:
        """The candidate level of least expected entropy (the first one on ties)."""
        return float(self._stimuli[int(np.argmin(self.expected_entropy()))])

    # -- learning -----------------------------------------------------------------------
    def update(self, x_db: float, outcome: bool) -> None:
        """Bayes' rule with the answer ``outcome`` (correct/yes) at level ``x_db``.

        ``x_db`` need not be a candidate (``-inf``: a catch trial, no stimulus).
        """
        x = float(x_db)
        hit = np.flatnonzero(self._stimuli == x)
        p1 = self._p_yes[hit[0]] if hit.size else self.grid.p_yes(x)
        like = p1 if outcome else 1.0 - p1
        post = self.posterior * like
        total = post.sum()
        if not total > 0:  # an answer the grid calls impossible: keep the prior shape
            post = self.posterior * np.maximum(like, 1e-300)
            total = post.sum()
        self.posterior = post / total
        self.history.append((x, bool(outcome)))

    def replay(self, trials: Sequence[tuple[float, bool]]) -> None:
        """:meth:`update` with each ``(x_db, outcome)`` in order."""
        for x, r in trials:
            self.update(x, r)

    # -- estimates ----------------------------------------------------------------------
    def marginal(self, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(values, probabilities)`` of the posterior marginal of one parameter."""
        if name not in PARAMETERS:
            raise InputError(f"unknown QUEST+ parameter {name!r} (known: {', '.join(PARAMETERS)})")
        axis = PARAMETERS.index(name)
        post = self.posterior.reshape(self.grid.shape)
        others = tuple(i for i in range(4) if i != axis)
        return np.asarray(getattr(self.grid, name), dtype=np.float64), post.sum(axis=others)

    def mean(self, name: str = "threshold_db") -> float:
        """Posterior mean of one parameter."""
        values, probs = self.marginal(name)
        return float(np.dot(values, probs))

    def mode(self) -> dict[str, float]:
        """The parameter point of highest posterior probability."""
        idx = np.unravel_index(int(np.argmax(self.posterior)), self.grid.shape)
        return {n: float(getattr(self.grid, n)[i]) for n, i in zip(PARAMETERS, idx, strict=True)}

    def interval(self, name: str = "threshold_db", level: float = 0.95) -> tuple[float, float]:
        """Equal-tailed credible interval of one parameter's marginal.

        Each grid point's mass is spread evenly over its cell (half-way to the neighbours), so
        the CDF is piecewise linear and the quantiles are interpolated rather than snapped to
        the grid.
        """
        if not 0 < level < 1:
            raise InputError("credible level must be in (0, 1)")
        values, probs = self.marginal(name)
        if values.size == 1:
            return float(values[0]), float(values[0])
        mid = (values[1:] + values[:-1]) / 2.0
        edges = np.concatenate(
            [[values[0] - (mid[0] - values[0])], mid, [values[-1] + (values[-1] - mid[-1])]]
        )
        cdf = np.concatenate([[0.0], np.cumsum(probs)])
        cdf /= cdf[-1]
        a = (1.0 - level) / 2.0
        lo, hi = np.interp([a, 1.0 - a], cdf, edges)
        return float(lo), float(hi)

    def entropy(self) -> float:
        """Entropy of the posterior (nats)."""
        return float(-xlogy(self.posterior, self.posterior).sum())
