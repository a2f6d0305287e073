"""TOST equivalence test for paired scores (Schuirmann 1987), margin in scale points.

Equivalence of a compressed condition with the reference is claimed when both one-sided
tests reject: ``H01: mean(d) <= -m`` and ``H02: mean(d) >= +m`` with ``d = x - y`` and the
margin ``m`` in points of the 0..3 dissimilarity scale. With ``se = sd(d) / sqrt(n)`` on
``df = n - 1``: ``t_lower = (mean(d) + m) / se``, ``p_lower = P(T >= t_lower)``;
``t_upper = (mean(d) - m) / se``, ``p_upper = P(T <= t_upper)``. The TOST p value is the
larger of the two (what :func:`statsmodels.stats.weightstats.ttost_paired` returns; the tests
check it, but statsmodels is not imported to compute it).

References
----------
.. [1] D. J. Schuirmann, "A comparison of the two one-sided tests procedure...,"
   J. Pharmacokin. Biopharm. 15:657-680, 1987.
.. [2] D. Lakens, "Equivalence tests," Soc. Psychol. Personal. Sci. 8(4):355-362, 2017.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Tost", "tost_paired"]


@dataclass(frozen=True)
class Tost:
    """Result of :func:`tost_paired`: margin, both one-sided tests and the TOST p value."""

    margin: float
    t_lower: float
    p_lower: float
    t_upper: float
    p_upper: float
    df: int
    p: float
    note: str = ""


def tost_paired(x: np.ndarray, y: np.ndarray, margin: float) -> Tost:
    """Paired TOST of ``x - y`` within ``(-margin, +margin)``.

    Parameters
    ----------
    x, y : array_like
        Paired scores.
    margin : float
        Equivalence bound in scale points (> 0).

    Returns
    -------
    Tost
        ``p = max(p_lower, p_upper)``; NaN when ``n < 2``. With zero variance of the
        differences, ``p`` is 0 when ``|mean(d)| < margin`` and 1 otherwise (the limits
        of the one-sided t tests as the SD goes to 0).

    Examples
    --------
    >>> r = tost_paired([1.0, 1.2, 0.9, 1.1], [1.0, 1.1, 1.0, 1.0], 0.5)
    >>> r.p < 0.05
    True
    """
    if not margin > 0:
        raise ValueError("equivalence margin must be > 0")
    xa = np.asarray(x, float)
    ya = np.asarray(y, float)
    n = int(xa.size)
    nan = math.nan
    if n < 2:
        return Tost(margin, nan, nan, nan, nan, max(n - 1, 0), nan, f"n = {n} < 2: no test")
    d = xa - ya
    if float(np.ptp(d)) <= 1e-12 * max(1.0, float(np.max(np.abs(d)))):
        mean = float(d.mean())
        p_lo = 0.0 if mean > -margin else 1.0
        p_up = 0.0 if mean < margin else 1.0
        return Tost(
            margin,
            math.inf if mean > -margin else -math.inf,
            p_lo,
            -math.inf if mean < margin else math.inf,
            p_up,
            n - 1,
            max(p_lo, p_up),
            "zero variance of the differences",
        )
    from scipy import special, stats

    se = float(np.std(d, ddof=1)) / math.sqrt(n)
    mean = float(d.mean())
    t_lower = (mean + margin) / se
    t_upper = (mean - margin) / se
    # scipy.stats.t.sf(t, df) and .cdf evaluate special.stdtr(df, -t) and stdtr(df, t) for
    # a finite t: the same values without the distribution's per-call argument handling
    finite = math.isfinite(t_lower) and math.isfinite(t_upper)
    p_lower = float(special.stdtr(n - 1, -t_lower) if finite else stats.t.sf(t_lower, n - 1))
    p_upper = float(special.stdtr(n - 1, t_upper) if finite else stats.t.cdf(t_upper, n - 1))
    return Tost(margin, t_lower, p_lower, t_upper, p_upper, n - 1, max(p_lower, p_upper))
