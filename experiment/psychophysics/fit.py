"""Maximum-likelihood fit of a psychometric function, with a profile-likelihood interval.

The trials of one track (levels x_i in dB re 1 um, k_i correct or yes answers out of n_i) have
the binomial log-likelihood

    ln L(t, beta, g) = sum_i k_i ln psi(x_i) + (n_i - k_i) ln(1 - psi(x_i))

with psi of :mod:`experiment.psychophysics.psychometric` and a fixed lapse rate l (Wichmann &
Hill 2001: a small fixed lapse keeps the slope and threshold unbiased by the odd careless
answer). In 2IFC the guess rate is fixed at 0.5; in yes/no it is fitted too (the catch trials,
x = -inf, pin it down).

The fit runs on a grid first (threshold in 0.5 dB steps, slope on a log grid, guess in steps of
0.025), then polishes the best point with Nelder-Mead. The confidence interval of the threshold
is the profile-likelihood interval: the thresholds whose best log-likelihood over the other
parameters lies within chi2_1(level) / 2 of the maximum (1.92 for 95 %). An interval that
reaches the edge of the threshold range is reported as open (``ci_open``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, stats

from experiment.errors import InputError
from experiment.psychophysics.psychometric import FAMILIES, psi

__all__ = ["ThresholdFit", "fit_threshold", "log_likelihood", "SLOPE_BOUNDS"]

#: Slopes the fit may choose (beta of the Weibull in amplitude).
SLOPE_BOUNDS = (0.5, 20.0)
#: Guess rates a yes/no fit may choose (the false-alarm rate).
GUESS_BOUNDS = (0.0, 0.5)
#: How far beyond the tested levels the threshold may lie (dB).
MARGIN_DB = 20.0
_EPS = 1e-12


@dataclass(frozen=True)
class ThresholdFit:
    """The fitted psychometric function of one track.

    ``threshold_db`` is the parameter t (dB re 1 um); ``ci_low_db``/``ci_high_db`` its
    profile-likelihood interval at ``level``; ``ci_open`` says an end reached the range searched.
    """

    threshold_db: float
    ci_low_db: float
    ci_high_db: float
    slope: float
    guess: float
    lapse: float
    family: str
    n_trials: int
    log_likelihood: float
    level: float
    ci_open: bool

    def as_dict(self) -> dict:
        """JSON-able fields."""
        return asdict(self)


def log_likelihood(
    x_db: NDArray[np.float64],
    k: NDArray[np.float64],
    n: NDArray[np.float64],
    threshold_db: ArrayLike,
    slope: ArrayLike,
    guess: ArrayLike,
    lapse: float,
    family: str,
) -> NDArray[np.float64]:
    """ln L summed over trials; the parameters broadcast (trials run along a new last axis)."""
    t = np.asarray(threshold_db, dtype=np.float64)[..., None]
    b = np.asarray(slope, dtype=np.float64)[..., None]
    g = np.asarray(guess, dtype=np.float64)[..., None]
    p = np.clip(psi(x_db, t, b, g, lapse, family), _EPS, 1.0 - _EPS)
    return np.sum(k * np.log(p) + (n - k) * np.log1p(-p), axis=-1)


def _as_trials(
    x_db: ArrayLike, k: ArrayLike, n: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    x = np.asarray(x_db, dtype=np.float64).ravel()
    kk = np.asarray(k, dtype=np.float64).ravel()
    nn = np.ones_like(kk) if n is None else np.asarray(n, dtype=np.float64).ravel()
    if not (x.size == kk.size == nn.size) or x.size == 0:
        raise InputError("fit: levels, answers and counts must be non-empty and of equal length")
    if np.any(np.isnan(x)) or np.any(np.isposinf(x)):
        raise InputError("fit: levels must be finite dB values (or -inf for no stimulus)")
    if np.any(nn <= 0) or np.any(kk < 0) or np.any(kk > nn):
        raise InputError("fit: need 0 <= k <= n and n > 0 for every level")
    if not np.any(np.isfinite(x)):
        raise InputError("fit: no trial with a stimulus")
    # Trials at the same level are one binomial observation (the likelihood is the same):
    # a staircase's few distinct levels make the grid search cheap.
    levels, inv = np.unique(x, return_inverse=True)
    k_at = np.bincount(inv, weights=kk).astype(np.float64)  # weighted: float sums
    return levels, k_at, np.bincount(inv, weights=nn).astype(np.float64)


def fit_threshold(
    x_db: ArrayLike,
    k: ArrayLike,
    n: ArrayLike | None = None,
    *,
    guess: float | None = 0.5,
    lapse: float = 0.02,
    family: str = "weibull",
    level: float = 0.95,
) -> ThresholdFit:
    """Fit threshold and slope (and, with ``guess=None``, the guess rate) by maximum likelihood.

    Parameters
    ----------
    x_db : array_like
        Levels of the trials (dB re 1 um; ``-inf``: a catch trial).
    k : array_like
        Correct (2IFC) or yes (yes/no) answers at each level: 0/1 per trial, or counts.
    n : array_like, optional
        Trials at each level (default: 1 each).
    guess : float or None
        The fixed guess rate (0.5 for 2IFC), or None to fit it (yes/no).
    lapse : float
        The fixed lapse rate.
    family : {"weibull", "logistic"}
    level : float
        Confidence level of the profile-likelihood interval.

    Returns
    -------
    ThresholdFit
    """
    if family not in FAMILIES:
        raise InputError(f"fit: family must be one of {', '.join(FAMILIES)}")
    if not (0 <= lapse < 0.5 and 0 < level < 1):
        raise InputError("fit: lapse must be in [0, 0.5) and level in (0, 1)")
    x, kk, nn = _as_trials(x_db, k, n)
    finite = x[np.isfinite(x)]
    t_lo, t_hi = float(finite.min()) - MARGIN_DB, float(finite.max()) + MARGIN_DB
    ts = np.arange(t_lo, t_hi + 1e-9, 0.5)
    bs = np.geomspace(*SLOPE_BOUNDS, 40)
    gs = np.array([guess]) if guess is not None else np.linspace(*GUESS_BOUNDS, 21)
    grid = log_likelihood(
        x, kk, nn, ts[:, None, None], bs[None, :, None], gs[None, None, :], lapse, family
    )
    i, j, m = np.unravel_index(int(np.argmax(grid)), grid.shape)
    best = _polish(x, kk, nn, (ts[i], bs[j], gs[m]), guess, lapse, family, (t_lo, t_hi))
    t_hat, b_hat, g_hat, ll_hat = best
    crit = float(stats.chi2.ppf(level, 1)) / 2.0
    # Profile over slope (and guess): the best ln L at each threshold, on a fine grid over the
    # region where the coarse grid's profile is near the top.
    coarse = grid.max(axis=(1, 2))
    near = ts[coarse >= max(ll_hat, float(coarse.max())) - crit - 3.0]
    f_lo, f_hi = max(t_lo, float(near.min()) - 0.5), min(t_hi, float(near.max()) + 0.5)
    t_fine = np.arange(f_lo, f_hi + 1e-9, 0.1)
    gs_fine = gs if guess is not None else np.linspace(*GUESS_BOUNDS, 26)
    prof = np.max(
        log_likelihood(
            x,
            kk,
            nn,
            t_fine[:, None, None],
            bs[None, :, None],
            gs_fine[None, None, :],
            lapse,
            family,
        ),
        axis=(1, 2),
    )
    lo, hi, open_ = _interval(t_fine, prof, max(ll_hat, float(prof.max())) - crit, t_hat)
    open_ = open_ and (lo <= t_lo + 1e-9 or hi >= t_hi - 1e-9)
    return ThresholdFit(
        threshold_db=float(t_hat),
        ci_low_db=lo,
        ci_high_db=hi,
        slope=float(b_hat),
        guess=float(g_hat),
        lapse=float(lapse),
        family=family,
        n_trials=int(round(float(nn.sum()))),
        log_likelihood=float(ll_hat),
        level=float(level),
        ci_open=open_,
    )


def _polish(
    x: NDArray[np.float64],
    k: NDArray[np.float64],
    n: NDArray[np.float64],
    start: tuple[float, float, float],
    guess: float | None,
    lapse: float,
    family: str,
    t_range: tuple[float, float],
) -> tuple[float, float, float, float]:
    """Nelder-Mead from the grid's best point on (t, ln beta[, logit-scaled g]), kept in bounds."""
    b_lo, b_hi = (math.log(v) for v in SLOPE_BOUNDS)

    def unpack(v: NDArray[np.float64]) -> tuple[float, float, float]:
        t = min(max(v[0], t_range[0]), t_range[1])
        b = math.exp(min(max(v[1], b_lo), b_hi))
        g = guess if guess is not None else min(max(v[2], GUESS_BOUNDS[0]), GUESS_BOUNDS[1])
        return t, b, g

    def nll(v: NDArray[np.float64]) -> float:
        t, b, g = unpack(v)
        return -float(log_likelihood(x, k, n, t, b, g, lapse, family))

    v0 = [start[0], math.log(start[1])] + ([] if guess is not None else [start[2]])
    res = optimize.minimize(
        nll, np.asarray(v0), method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-7}
    )
    v = res.x if res.fun <= nll(np.asarray(v0)) else np.asarray(v0)
    t, b, g = unpack(v)
    return t, b, g, -nll(v)


def _interval(
    ts: NDArray[np.float64], prof: NDArray[np.float64], cut: float, t_hat: float
) -> tuple[float, float, bool]:
    """Where the profile crosses ``cut`` on each side of the maximum (linear interpolation)."""
    inside = prof >= cut
    if not inside.any():
        return t_hat, t_hat, False
    idx = np.flatnonzero(inside)
    lo_i, hi_i = int(idx[0]), int(idx[-1])
    open_ = lo_i == 0 or hi_i == ts.size - 1

    def cross(a: int, b: int) -> float:
        pa, pb = prof[a], prof[b]
        if pa == pb:
            return float(ts[a])
        return float(ts[a] + (cut - pa) * (ts[b] - ts[a]) / (pb - pa))

    lo = float(ts[0]) if lo_i == 0 else cross(lo_i - 1, lo_i)
    hi = float(ts[-1]) if hi_i == ts.size - 1 else cross(hi_i, hi_i + 1)
    return min(lo, t_hat), max(hi, t_hat), open_
