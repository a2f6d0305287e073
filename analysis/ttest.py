"""Paired t-test of a compressed condition against the reference, with effect size.

For participant means ``x`` (compressed condition) and ``y`` (reference, the mean over the
uncompressed control pairs), with differences ``d = x - y``:

- ``t = mean(d) / (sd(d) / sqrt(n))`` on ``df = n - 1`` (Student's paired t-test,
  :func:`scipy.stats.ttest_rel`);
- the CI of ``mean(d)`` is ``mean(d) +/- t_{1-(1-c)/2, df} * sd(d) / sqrt(n)``;
- Cohen's ``d_z = mean(d) / sd(d)``: the standardiser is the **SD of the differences**
  (Cohen 1988; Lakens 2013; :data:`analysis.DZ_STANDARDISER` names it in every output). Its CI inverts the noncentral t distribution:
  ``t_obs = d_z sqrt(n)`` is noncentral-t with ``df = n - 1`` and noncentrality
  ``delta = d_z,pop sqrt(n)``; the bounds are the ``delta`` whose upper / lower tail
  probabilities at ``t_obs`` equal ``(1-c)/2``, divided by ``sqrt(n)`` (Steiger & Fouladi
  1997; Cumming & Finch 2001).
- the Wilcoxon signed-rank test suits the ordinal 0..3 scale; its p is exact, ties included,
  up to 60 non-zero differences (:func:`signed_rank_exact_p`), else the tie-corrected
  normal approximation (:func:`scipy.stats.wilcoxon`).

**Direction.** The study's question is one-sided: is the compressed texture felt as *more*
different from the reference than the reference is from itself? ``alternative="greater"``
tests ``H0: mean(d) <= 0`` against ``H1: mean(d) > 0`` (t: ``p = P(T >= t)``; Wilcoxon:
``p = P(W+ >= w+)``), ``"less"`` the mirror image and ``"two-sided"`` the paper's
two-sided tests. Both p values are kept (``p`` for the chosen alternative and
``p_two_sided``), so that a level rated significantly *less* different than the reference
can be named. The CIs stay two-sided at ``confidence`` whatever the alternative.

Degenerate inputs (``n < 2``, zero variance of the differences) give a result whose
``note`` says why, with NaN where a figure is undefined; nothing raises.

References
----------
.. [1] J. Cohen, Statistical Power Analysis for the Behavioral Sciences, 2nd ed., 1988.
.. [2] D. Lakens, "Calculating and reporting effect sizes...", Front. Psychol. 4:863, 2013.
.. [3] J. H. Steiger and R. T. Fouladi, "Noncentrality interval estimation...", in
   What If There Were No Significance Tests?, 1997.
.. [4] Student, "The probable error of a mean," Biometrika 6(1), 1908 (the sleep data).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import special, stats

__all__ = [
    "ALTERNATIVES",
    "PairedTest",
    "paired_ttest",
    "dz_confidence_interval",
    "dz_confidence_intervals",
    "dz_confidence_interval_brentq",
    "with_dz_cis",
    "signed_rank_exact_p",
    "wilcoxon_paired",
    "check_alternative",
]


#: Accepted alternatives (scipy's names); ``analyze --alternative`` offers the first two.
ALTERNATIVES = ("greater", "two-sided", "less")


def check_alternative(alternative: str) -> str:
    """Return ``alternative`` if it is one of :data:`ALTERNATIVES`, else raise ValueError."""
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {', '.join(ALTERNATIVES)}")
    return alternative


@dataclass(frozen=True)
class PairedTest:
    """Result of :func:`paired_ttest`; every figure at full precision.

    ``note`` is empty for a regular test, else it names the degenerate case. ``p`` and
    ``wilcoxon_p`` are for ``alternative``; ``p_two_sided`` and ``wilcoxon_p_two_sided``
    are the two-sided p values of the same tests.
    """

    n: int
    mean_x: float
    sd_x: float
    mean_y: float
    sd_y: float
    mean_diff: float
    sd_diff: float
    t: float
    df: int
    p: float
    ci_low: float
    ci_high: float
    dz: float
    dz_ci_low: float
    dz_ci_high: float
    wilcoxon_w: float
    wilcoxon_p: float
    confidence: float
    note: str = ""
    alternative: str = "two-sided"
    p_two_sided: float = math.nan
    wilcoxon_p_two_sided: float = math.nan

    @property
    def zero_variance(self) -> bool:
        """True when every paired difference is the same."""
        return self.n >= 2 and self.sd_diff == 0.0


def _sd(a: np.ndarray) -> float:
    return float(np.std(a, ddof=1)) if a.size >= 2 else math.nan


def _nct_cdf(t: np.ndarray, df: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``P(T' <= t)`` of the noncentral t on ``df`` with noncentrality ``delta``, elementwise
    (:func:`scipy.special.nctdtr`; where it fails far in a tail, 1 minus scipy's sf)."""
    c = special.nctdtr(df, delta, t)
    bad = np.isnan(c)
    if bad.any():
        c = np.where(bad, 1.0 - stats.nct.sf(t, df, delta), c)
    return c


def dz_confidence_intervals(
    dz: np.ndarray | Sequence[float], n: np.ndarray | Sequence[int], confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray]:
    """Confidence intervals of Cohen's d_z for many tests at once (vectorised).

    Parameters
    ----------
    dz : array_like
        Observed ``mean(d) / sd(d)`` of each test.
    n : array_like of int
        Number of pairs of each test (``df = n - 1``).
    confidence : float
        Coverage, e.g. 0.95.

    Returns
    -------
    (low, high) : tuple of ndarray
        NaN where ``n < 2`` or ``dz`` is not finite.

    Notes
    -----
    With ``t = dz sqrt(n)``, ``low = delta_L / sqrt(n)`` where ``P(T' >= t | delta_L) =
    (1-c)/2`` and ``high = delta_U / sqrt(n)`` where ``P(T' <= t | delta_U) = (1-c)/2``,
    ``T'`` noncentral t on ``n - 1`` df (Steiger & Fouladi 1997). The cdf decreases in
    ``delta``. Every bound starts from the inverse of cdflib (:func:`scipy.special.nctdtrinc`,
    fast but good to only about 1e-5) inside a narrow bracket, widened eightfold while it
    holds no root (where that guess is unusable, from the large-sample bracket
    ``t -/+ (1 + 8 sqrt(1 + t^2 / (2 df)))``), and is then solved on
    :func:`scipy.special.nctdtr` by Chandrupatla's method
    (:func:`scipy.optimize.elementwise.find_root`) to ``1e-12`` in ``delta``: all bounds of
    all tests in one array. The tests check it against the scalar Brent solution
    (:func:`dz_confidence_interval_brentq`).
    """
    from scipy.optimize import elementwise

    dz_a, n_a = np.broadcast_arrays(np.asarray(dz, float), np.asarray(n, float))
    low = np.full(dz_a.shape, math.nan)
    high = np.full(dz_a.shape, math.nan)
    ok = (n_a >= 2) & np.isfinite(dz_a)
    if not ok.any():
        return low, high
    sign = np.where(dz_a[ok] < 0, -1.0, 1.0)  # symmetry (t, delta) -> (-t, -delta)
    root_n = np.sqrt(n_a[ok])
    df = n_a[ok] - 1.0
    t_obs = np.abs(dz_a[ok]) * root_n
    tail = (1.0 - confidence) / 2.0
    # both bounds of every test in one array: first the lower (cdf = 1 - tail), then the upper
    t2 = np.concatenate([t_obs, t_obs])
    df2 = np.concatenate([df, df])
    target = np.concatenate([np.full(t_obs.size, 1.0 - tail), np.full(t_obs.size, tail)])
    # start from cdflib's inverse (scipy.special.nctdtrinc: fast, good to ~1e-5 relative)
    # with a narrow bracket; widen it geometrically, and where the guess fails start from
    # the large-sample bracket around t: t -/+ (1 + 8 sqrt(1 + t^2 / (2 df))).
    span = 1.0 + 8.0 * np.sqrt(1.0 + t2**2 / (2.0 * df2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        guess = special.nctdtrinc(df2, target, t2)
    usable = np.isfinite(guess) & (np.abs(guess - t2) < span)
    centre = np.where(usable, guess, t2)
    half = np.where(usable, 1e-4 * (1.0 + np.abs(centre)), span)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)

        def f(delta: np.ndarray, t: np.ndarray, d: np.ndarray, q: np.ndarray) -> np.ndarray:
            return _nct_cdf(t, d, delta) - q

        a, b = centre - half, centre + half
        fa, fb = f(a, t2, df2, target), f(b, t2, df2, target)
        open_ = ~((fa > 0) & (fb < 0))
        for _ in range(24):  # widen until every root is bracketed (bounded number of steps)
            if not open_.any():
                break
            half = np.where(open_, np.maximum(8.0 * half, np.where(usable, 0.0, span)), half)
            a = np.where(open_ & (fa <= 0), centre - half, a)
            b = np.where(open_ & (fb >= 0), centre + half, b)
            idx = np.flatnonzero(open_)
            fa[idx] = f(a[idx], t2[idx], df2[idx], target[idx])
            fb[idx] = f(b[idx], t2[idx], df2[idx], target[idx])
            open_ = ~((fa > 0) & (fb < 0))
        res = elementwise.find_root(
            f, (a, b), args=(t2, df2, target), tolerances={"xatol": 1e-12, "xrtol": 0.0}
        )
    roots = np.where(res.success & ~open_, res.x, math.nan)
    lo_d, hi_d = roots[: t_obs.size], roots[t_obs.size :]
    lo_signed = np.where(sign > 0, lo_d, -hi_d) / root_n
    hi_signed = np.where(sign > 0, hi_d, -lo_d) / root_n
    low[ok], high[ok] = lo_signed, hi_signed
    return low, high


def dz_confidence_interval(dz: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Confidence interval of Cohen's d_z by inverting the noncentral t distribution.

    One test of :func:`dz_confidence_intervals` (see there for the method).

    Parameters
    ----------
    dz : float
        Observed ``mean(d) / sd(d)``.
    n : int
        Number of pairs (``df = n - 1``).
    confidence : float
        Coverage, e.g. 0.95.

    Returns
    -------
    (low, high) : tuple of float
        NaN when ``n < 2`` or ``dz`` is not finite.
    """
    lo, hi = dz_confidence_intervals(np.array([dz], float), np.array([n], float), confidence)
    return (float(lo[0]), float(hi[0]))


def dz_confidence_interval_brentq(
    dz: float, n: int, confidence: float = 0.95
) -> tuple[float, float]:
    """The same interval as :func:`dz_confidence_interval`, one bound at a time by Brent's
    method (:func:`scipy.optimize.brentq`, ``xtol=1e-12``) on :func:`scipy.stats.nct.cdf`:
    the reference the vectorised solution is tested against (and the one vibrotex used
    before it).

    Notes
    -----
    With ``t = dz sqrt(n)``, ``low = delta_L / sqrt(n)`` where
    ``P(T' >= t | delta_L) = (1-c)/2`` and ``high = delta_U / sqrt(n)`` where
    ``P(T' <= t | delta_U) = (1-c)/2``, ``T'`` noncentral t on ``n - 1`` df.
    """
    from scipy import optimize

    if n < 2 or not math.isfinite(dz):
        return (math.nan, math.nan)
    if dz < 0:  # the noncentral t is symmetric under (t, delta) -> (-t, -delta)
        lo, hi = dz_confidence_interval_brentq(-dz, n, confidence)
        return (-hi, -lo)
    df = n - 1
    t_obs = dz * math.sqrt(n)
    tail = (1.0 - confidence) / 2.0

    def cdf_minus(delta: float, target: float) -> float:
        c = float(stats.nct.cdf(t_obs, df, delta))
        if math.isnan(c):  # scipy's nct.cdf can fail far in a tail; its sf may not
            c = 1.0 - float(stats.nct.sf(t_obs, df, delta))
        return c - target

    span = 1.0 + 8.0 * math.sqrt(1.0 + t_obs**2 / (2.0 * df))
    lo_b, hi_b = t_obs - span, t_obs + span
    bounds = []
    for target in (1.0 - tail, tail):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            a, b = lo_b, hi_b
            for _ in range(20):
                if cdf_minus(a, target) > 0 > cdf_minus(b, target):
                    break
                a, b = a - span, b + span
            else:  # pragma: no cover - numerically extreme input
                bounds.append(math.nan)
                continue
            bounds.append(optimize.brentq(cdf_minus, a, b, args=(target,), xtol=1e-12))
    return (bounds[0] / math.sqrt(n), bounds[1] / math.sqrt(n))


def with_dz_cis(tests: Sequence[PairedTest]) -> list[PairedTest]:
    """The tests with the CIs of their d_z, computed in one vectorised call
    (:func:`dz_confidence_intervals`, each at its own ``confidence``)."""
    out = list(tests)
    for conf in {t.confidence for t in out}:
        idx = [i for i, t in enumerate(out) if t.confidence == conf]
        lo, hi = dz_confidence_intervals(
            np.array([out[i].dz for i in idx], float),
            np.array([out[i].n for i in idx], float),
            conf,
        )
        for i, low, high in zip(idx, lo, hi, strict=True):
            out[i] = replace(out[i], dz_ci_low=float(low), dz_ci_high=float(high))
    return out


#: Most non-zero differences for which the signed-rank p is computed exactly.
WILCOXON_EXACT_MAX_N = 60


def signed_rank_exact_p(nz: np.ndarray, alternative: str = "two-sided") -> float:
    """Exact p of Wilcoxon's signed-rank test given the observed (mid)ranks.

    Parameters
    ----------
    nz : array_like
        The non-zero paired differences.
    alternative : {"two-sided", "greater", "less"}
        ``"greater"``: ``p = P(W+ >= w+)`` (differences tend to be positive);
        ``"less"``: ``p = P(W+ <= w+)``.

    Notes
    -----
    Under H0 each ``|d_i|`` is equally likely to carry either sign, independently, so
    ``W+ = sum_i r_i [d_i > 0]`` is a sum of independent terms ``0`` or ``r_i`` with
    probability 1/2 each, ``r_i`` the midranks of ``|d_i|`` (ties keep their midranks: the
    permutation distribution conditional on the ties, Lehmann 1975, ch. 3). Its distribution
    is built by convolution over the doubled midranks, which are integers:
    ``O(n * sum(r))``. Two-sided, ``p = min(1, 2 P(W <= min(W+, W-)))``; the distribution
    is symmetric about ``sum(r) / 2``. Without ties this is Wilcoxon's exact test.

    References
    ----------
    .. [1] E. L. Lehmann, Nonparametrics: Statistical Methods Based on Ranks, 1975.
    """
    check_alternative(alternative)
    a = np.asarray(nz, float)
    r2, dist = _signed_rank_distribution(midranks(np.abs(a)))
    return _signed_rank_p(r2, dist, int(r2[a > 0].sum()), alternative)


def _signed_rank_distribution(ranks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The doubled midranks (integers) and the null distribution of ``2 W+`` over them
    (:func:`signed_rank_exact_p`'s convolution), index = ``2 W+``."""
    r2 = np.rint(2.0 * ranks).astype(np.int64)
    total = int(r2.sum())
    dist = np.zeros(total + 1)
    dist[0] = 1.0
    top = 0
    for r in r2:
        r = int(r)
        nxt = 0.5 * dist
        nxt[r : top + r + 1] += 0.5 * dist[: top + 1]
        dist, top = nxt, top + r
    return r2, dist


def _signed_rank_p(r2: np.ndarray, dist: np.ndarray, w_plus: int, alternative: str) -> float:
    """The exact p of doubled statistic ``w_plus`` under ``dist``
    (:func:`_signed_rank_distribution`)."""
    if alternative == "greater":
        return float(min(1.0, dist[w_plus:].sum()))
    if alternative == "less":
        return float(min(1.0, dist[: w_plus + 1].sum()))
    w = min(w_plus, int(r2.sum()) - w_plus)
    return float(min(1.0, 2.0 * dist[: w + 1].sum()))


def wilcoxon_paired(
    x: np.ndarray, y: np.ndarray, alternative: str = "two-sided"
) -> tuple[float, float]:
    """Wilcoxon signed-rank test of ``x - y``; NaN when undefined.

    Zero differences are dropped (Wilcoxon's method, scipy's default); with no non-zero
    difference the test is undefined and ``(nan, nan)`` is returned. The statistic is
    ``min(W+, W-)`` over the midranks for the two-sided test and ``W+`` for a one-sided one
    (scipy's convention). The p value is exact for up to
    :data:`WILCOXON_EXACT_MAX_N` non-zero differences, ties included
    (:func:`signed_rank_exact_p`; participant means on a 4-point scale often tie, and the
    normal approximation at n = 6 gives p values below the smallest attainable one), else
    from the normal approximation with the tie correction (:func:`scipy.stats.wilcoxon`).
    Deterministic: never a random permutation.
    """
    check_alternative(alternative)
    return _wilcoxon(x, y, alternative, two_sided_too=False)[:2]


def _wilcoxon(
    x: np.ndarray, y: np.ndarray, alternative: str, two_sided_too: bool = True
) -> tuple[float, float, float]:
    """:func:`wilcoxon_paired` as ``(w, p, p_two_sided)``: the exact two-sided p from the
    same null distribution as the one-sided one (built once); NaN when not asked for."""
    d = np.asarray(x, float) - np.asarray(y, float)
    if np.count_nonzero(d) == 0:
        return (math.nan, math.nan, math.nan)
    nz = d[d != 0]
    if nz.size <= WILCOXON_EXACT_MAX_N:
        ranks = midranks(np.abs(nz))
        w_plus = float(ranks[nz > 0].sum())
        w = w_plus if alternative != "two-sided" else min(w_plus, float(ranks.sum()) - w_plus)
        r2, dist = _signed_rank_distribution(ranks)
        w2 = int(r2[nz > 0].sum())
        p = _signed_rank_p(r2, dist, w2, alternative)
        if alternative == "two-sided" or not two_sided_too:
            return (w, p, p if two_sided_too else math.nan)
        return (w, p, _signed_rank_p(r2, dist, w2, "two-sided"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = stats.wilcoxon(nz, method="approx", alternative=alternative)
        p2 = math.nan
        if two_sided_too:
            p2 = (
                float(res.pvalue)
                if alternative == "two-sided"
                else float(stats.wilcoxon(nz, method="approx").pvalue)
            )
    return (float(res.statistic), float(res.pvalue), p2)


def midranks(a: np.ndarray) -> np.ndarray:
    """Ranks 1..n of ``a``, ties at their mean rank: :func:`scipy.stats.rankdata`'s
    ``"average"`` (the same values: integers and halves, exact in float), without its
    per-call overhead; an input with NaN goes to scipy."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 1 or np.isnan(a).any():
        return np.asarray(stats.rankdata(a), dtype=float)
    order = np.argsort(a, kind="mergesort")
    s = a[order]
    new = np.empty(s.size, dtype=bool)
    new[:1] = True
    np.not_equal(s[1:], s[:-1], out=new[1:])
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], s.size)
    ranks = np.empty(s.size)
    ranks[order] = ((starts + ends + 1) / 2.0)[np.cumsum(new) - 1]
    return ranks


def ttest_rel_1d(d: np.ndarray, alternative: str = "two-sided") -> tuple[float, float]:
    """``scipy.stats.ttest_rel(x, y, alternative=...)`` of the differences ``d = x - y``
    (1-D, n >= 2, no NaN), as (statistic, p): scipy's arithmetic step by step (the mean, the
    second central moment times n / (n - 1), ``t = mean / sqrt(var / n)``, p from
    :func:`scipy.special.stdtr`), without its per-call dispatch. The same values
    (``tests/test_fast_stats.py``)."""
    n = d.size
    mean = np.mean(d)
    var = np.mean((d - np.mean(d, keepdims=True)) ** 2) * (float(n) / float(n - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.divide(mean - 0.0, np.sqrt(var / n))
    df = float(n - 1)
    if alternative == "greater":
        p = special.stdtr(df, -t)
    elif alternative == "less":
        p = special.stdtr(df, t)
    else:
        p = 2 * special.stdtr(df, -np.abs(t))
    return float(t), float(p)


def _t_p(t: float, df: int, alternative: str) -> float:
    """p of Student's t statistic ``t`` on ``df`` for ``alternative`` (+/-inf allowed):
    :func:`scipy.special.stdtr`, which ``scipy.stats.t.sf`` and ``.cdf`` evaluate."""
    if alternative == "greater":
        return float(special.stdtr(df, -t))
    if alternative == "less":
        return float(special.stdtr(df, t))
    return float(min(1.0, 2.0 * special.stdtr(df, -abs(t))))


def paired_ttest(
    x: np.ndarray,
    y: np.ndarray,
    *,
    confidence: float = 0.95,
    alternative: str = "two-sided",
    dz_ci: bool = True,
    signed_rank: bool = True,
    describe: bool = True,
) -> PairedTest:
    """Paired Student t-test of ``x`` against ``y`` with CI, d_z and Wilcoxon test.

    Parameters
    ----------
    x, y : array_like
        Paired scores (same length; pair ``i`` is one participant).
    confidence : float
        Coverage of the (two-sided) CIs of the mean difference and of d_z.
    alternative : {"two-sided", "greater", "less"}
        H1 of the t and Wilcoxon tests: ``"greater"`` is ``mean(x - y) > 0``.
    dz_ci : bool
        Compute the CI of d_z; False leaves it NaN, for a caller that computes those of many
        tests in one call (:func:`with_dz_cis`).
    signed_rank : bool
        Run the Wilcoxon signed-rank test; False leaves its figures NaN, for a caller that
        does not report them (:func:`analysis.order.order_effects`).
    describe : bool
        Compute the means and SDs of ``x`` and ``y`` themselves; False leaves them NaN, for
        a caller that reports the differences only (:func:`analysis.order.order_effects`).

    Returns
    -------
    PairedTest
        ``t``, ``df``, ``p`` (for ``alternative``), ``p_two_sided`` and the rest at full
        precision. With ``n < 2`` every test figure is NaN; with zero variance of the
        differences ``t`` is NaN when they are all 0 and +/-inf otherwise (``p`` is then
        the limit as the SD goes to 0: 0 when the sign agrees with ``alternative``, 1 when
        it does not), and ``d_z`` likewise.

    Examples
    --------
    Student's sleep data (R's ``sleep``), group 2 against group 1:

    >>> g1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
    >>> g2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]
    >>> r = paired_ttest(g2, g1)
    >>> round(r.t, 4), r.df, round(r.p, 6), round(r.dz, 4)
    (4.0621, 9, 0.002833, 1.2846)
    >>> round(paired_ttest(g2, g1, alternative="greater").p, 6)  # R: 0.001416
    0.001416
    """
    check_alternative(alternative)
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise ValueError("paired_ttest needs two 1-D arrays of the same length")
    n = int(xa.size)
    d = xa - ya
    nan = math.nan
    described = describe and n
    mean_d = float(d.mean()) if n else nan
    sd_d = _sd(d)
    common: dict[str, Any] = dict(
        n=n,
        mean_x=float(xa.mean()) if described else nan,
        sd_x=_sd(xa) if describe else nan,
        mean_y=float(ya.mean()) if described else nan,
        sd_y=_sd(ya) if describe else nan,
        mean_diff=mean_d,
        sd_diff=sd_d,
        df=max(n - 1, 0),
        confidence=confidence,
        alternative=alternative,
    )
    if n < 2:
        return PairedTest(
            **common,
            t=nan,
            p=nan,
            ci_low=nan,
            ci_high=nan,
            dz=nan,
            dz_ci_low=nan,
            dz_ci_high=nan,
            wilcoxon_w=nan,
            wilcoxon_p=nan,
            note=f"n = {n} < 2: no test",
        )
    if signed_rank:
        w, wp, wp2 = _wilcoxon(xa, ya, alternative)
    else:
        w = wp = wp2 = nan
    # Exact zero variance (ratings on a 4-point scale often tie exactly). Round-off
    # guard: differences equal to within 1e-12 of their scale are treated as equal.
    scale = max(1.0, float(np.max(np.abs(d))))
    if float(np.ptp(d)) <= 1e-12 * scale:
        if abs(mean_d) <= 1e-12 * scale:
            t, p, p2, dz, note = nan, nan, nan, nan, "zero variance of the differences (all 0)"
            ci = (0.0, 0.0)
        else:
            t = math.copysign(math.inf, mean_d)
            p, p2, dz = _t_p(t, n - 1, alternative), 0.0, t
            note = "zero variance of the differences (all equal, non-zero)"
            ci = (mean_d, mean_d)
        return PairedTest(
            **{**common, "sd_diff": 0.0},
            t=t,
            p=p,
            ci_low=ci[0],
            ci_high=ci[1],
            dz=dz,
            dz_ci_low=nan,
            dz_ci_high=nan,
            wilcoxon_w=w,
            wilcoxon_p=wp,
            note=note,
            p_two_sided=p2,
            wilcoxon_p_two_sided=wp2,
        )
    t_stat, p_alt = ttest_rel_1d(d, alternative)
    p2 = p_alt if alternative == "two-sided" else _t_p(t_stat, n - 1, "two-sided")
    # scipy.stats.t.ppf is special.stdtrit
    half = float(special.stdtrit(n - 1, 0.5 + confidence / 2.0)) * sd_d / math.sqrt(n)
    dz = mean_d / sd_d
    dz_lo, dz_hi = dz_confidence_interval(dz, n, confidence) if dz_ci else (nan, nan)
    return PairedTest(
        **common,
        t=t_stat,
        p=p_alt,
        ci_low=mean_d - half,
        ci_high=mean_d + half,
        dz=dz,
        dz_ci_low=dz_lo,
        dz_ci_high=dz_hi,
        wilcoxon_w=w,
        wilcoxon_p=wp,
        p_two_sided=p2,
        wilcoxon_p_two_sided=wp2,
    )
