"""Power of the paired t-test: participants needed, achieved power, detectable effect.

For ``n`` participants and a true standardised mean difference ``d_z`` (mean over SD of
the paired differences), ``T = mean(d) / (sd(d) / sqrt(n))`` is noncentral t with
``df = n - 1`` and noncentrality ``delta = d_z sqrt(n)`` (Cohen 1988, ch. 2). The paired
t-test at level ``alpha`` has power

- ``greater`` (H1: mean > 0, the study's default): ``P(T > t_{1-alpha, df})``;
- ``two-sided``: ``P(T > t_c) + P(T < -t_c)``, ``t_c = t_{1-alpha/2, df}``;
- ``less``: ``P(T < -t_{1-alpha, df})``.

Each tail comes from :func:`scipy.stats.nct`; where that returns NaN (it does far in a
tail, e.g. the lower tail at ``d_z = 5, n = 8``), the tail is computed from its definition
instead, ``T = (Z + delta) / sqrt(V / df)`` with ``Z`` standard normal and ``V`` chi-square
on ``df``, so ``P(T > c) = E_V[1 - Phi(c sqrt(V / df) - delta)]``, integrated numerically
over the chi-square density. So a very large effect gives power 1 to within 1e-9,
never "n/a", and power grows with ``d_z`` and ``n`` everywhere.

References
----------
.. [1] J. Cohen, Statistical Power Analysis for the Behavioral Sciences, 2nd ed., 1988.
.. [2] F. Faul et al., "G*Power 3," Behav. Res. Methods 39:175-191, 2007.
"""

from __future__ import annotations

import math
from types import TracebackType

from experiment.errors import InputError

__all__ = ["participants_needed", "achieved_power", "detectable_dz", "t_tail"]

#: Largest sample size we solve for (a bound on the search, not a study limit).
MAX_N = 1_000_000
_ALTERNATIVES = ("greater", "two-sided", "less")


def _check(alpha: float, power: float | None = None, alternative: str = "greater") -> None:
    if not 0 < alpha < 1:
        raise InputError(f"alpha must be between 0 and 1, got {alpha}")
    if power is not None and not alpha < power < 1:
        raise InputError(f"power must be between alpha ({alpha}) and 1, got {power}")
    if alternative not in _ALTERNATIVES:
        raise InputError(f"alternative must be one of {', '.join(_ALTERNATIVES)}")


def _upper_by_integral(c: float, df: int, delta: float) -> float:
    """``P(T > c)`` for noncentral t by integrating over the chi-square variable."""
    import numpy as np
    from scipy import integrate, stats

    def f(v: float) -> float:
        return float(stats.chi2.pdf(v, df) * stats.norm.sf(c * math.sqrt(v / df) - delta))

    # Most of the chi-square mass lies within df +/- 10 sqrt(2 df); split there.
    hi = df + 10.0 * math.sqrt(2.0 * df) + 10.0
    a = integrate.quad(f, 0.0, hi, limit=200)[0]
    b = integrate.quad(f, hi, np.inf, limit=50)[0]
    return float(min(1.0, max(0.0, a + b)))


def t_tail(c: float, df: int, delta: float, upper: bool = True) -> float:
    """``P(T > c)`` (``upper``) or ``P(T < c)`` for ``T`` noncentral t(``df``, ``delta``).

    Examples
    --------
    >>> round(t_tail(1.8946, 7, 10.97 * 8 ** 0.5), 9)  # where scipy's nct can fail
    1.0
    """
    from scipy import stats

    with _quiet_numpy():
        p = float(stats.nct.sf(c, df, delta) if upper else stats.nct.cdf(c, df, delta))
    if not (math.isfinite(p) and 0.0 <= p <= 1.0):
        # P(T < c | delta) = P(-T > -c | delta) = P(T' > -c | -delta)
        p = _upper_by_integral(c, df, delta) if upper else _upper_by_integral(-c, df, -delta)
    return p


class _quiet_numpy:
    """Silence numpy/scipy floating-point warnings inside a block (NaN is handled)."""

    def __enter__(self) -> None:
        import warnings

        import numpy as np

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)
        self._e = np.seterr(all="ignore")

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        import numpy as np

        np.seterr(**self._e)
        self._w.__exit__(exc_type, exc, tb)


def _power(dz: float, n: int, alpha: float, alternative: str) -> float:
    from scipy import stats

    df = n - 1
    delta = dz * math.sqrt(n)
    if alternative == "two-sided":
        c = float(stats.t.ppf(1.0 - alpha / 2.0, df))
        return min(1.0, t_tail(c, df, delta) + t_tail(-c, df, delta, upper=False))
    c = float(stats.t.ppf(1.0 - alpha, df))
    if alternative == "greater":
        return t_tail(c, df, delta)
    return t_tail(-c, df, delta, upper=False)


def achieved_power(dz: float, n: int, alpha: float = 0.05, alternative: str = "two-sided") -> float:
    """Power of the paired t-test with ``n`` pairs to detect ``d_z``.

    NaN for ``n < 2`` or an undefined (NaN) ``d_z``; for ``d_z = +/-inf`` (every
    difference equal) the limit, 1 or 0 by direction.

    Examples
    --------
    >>> round(achieved_power(0.5, 34, 0.05), 3)
    0.808
    >>> round(achieved_power(0.5, 27, 0.05, "greater"), 4)  # statsmodels TTestPower too
    0.8118
    """
    _check(alpha, alternative=alternative)
    if n < 2 or math.isnan(dz):
        return math.nan
    if math.isinf(dz):
        agree = {"greater": dz > 0, "less": dz < 0, "two-sided": True}[alternative]
        return 1.0 if agree else 0.0
    return _power(float(dz), int(n), alpha, alternative)


def participants_needed(
    dz: float, power: float = 0.8, alpha: float = 0.05, alternative: str = "two-sided"
) -> int:
    """Smallest number of participants for which the paired t-test reaches ``power``.

    Examples
    --------
    >>> participants_needed(0.5, 0.8, 0.05)
    34
    >>> participants_needed(0.5, 0.8, 0.05, "greater")
    27
    """
    _check(alpha, power, alternative)
    if not (math.isfinite(dz) and dz != 0):
        raise InputError(f"d_z must be a non-zero finite number, got {dz}")
    if (alternative == "greater" and dz < 0) or (alternative == "less" and dz > 0):
        raise InputError(f"a one-sided '{alternative}' test cannot detect d_z = {dz}")
    lo, hi = 1, 2  # power(lo) < power <= power(hi), searching by doubling then bisection
    while achieved_power(dz, hi, alpha, alternative) < power:
        lo, hi = hi, 2 * hi
        if lo > MAX_N:
            raise InputError(f"d_z = {dz} needs more than {MAX_N} participants")
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if achieved_power(dz, mid, alpha, alternative) >= power:
            hi = mid
        else:
            lo = mid
    if hi > MAX_N:
        raise InputError(f"d_z = {dz} needs more than {MAX_N} participants")
    return hi


def detectable_dz(
    n: int, power: float = 0.8, alpha: float = 0.05, alternative: str = "two-sided"
) -> float:
    """Smallest ``d_z > 0`` that ``n`` participants detect with ``power`` (sensitivity).

    NaN for ``n < 2``. For ``alternative="less"`` the magnitude is returned.

    Examples
    --------
    >>> round(detectable_dz(8, 0.8, 0.05, "greater"), 4)
    0.9782
    """
    _check(alpha, power, alternative)
    if n < 2:
        return math.nan
    from scipy import optimize

    alt = "greater" if alternative == "less" else alternative
    hi = 1.0
    while achieved_power(hi, n, alpha, alt) < power:
        hi *= 2.0
    return float(
        optimize.brentq(lambda d: achieved_power(d, n, alpha, alt) - power, 0.0, hi, xtol=1e-12)
    )
