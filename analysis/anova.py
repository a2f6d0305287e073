"""Omnibus one-way repeated-measures ANOVA over the levels of one texture x method.

The within factor has the reference (the participant's mean over the uncompressed control
pairs) and every compressed level of the method as its cells; the paired t-tests of
:mod:`analysis.ttest` are its post-hoc comparisons. The design must be balanced:
participants missing any cell are left out (their number is reported), as in a
complete-case analysis.

For the ``n x k`` table ``y`` of complete participants (rows) by cells (columns), grand mean
``g``, cell means ``c_j`` and participant means ``s_i``:
``SS_levels = n sum_j (c_j - g)^2``, ``SS_error = sum_ij (y_ij - s_i - c_j + g)^2`` and
``F = (SS_levels / (k - 1)) / (SS_error / ((k - 1)(n - 1)))`` on ``(k - 1, (k - 1)(n - 1))``
df, the uncorrected F of :class:`statsmodels.stats.anova.AnovaRM` (the tests check it; the
closed form saves fitting a model per family). We add the Greenhouse-Geisser epsilon
(Greenhouse & Geisser 1959) from the covariance of the cells and the GG-corrected p, as
reviewers expect when sphericity is doubtful.

References
----------
.. [1] S. W. Greenhouse and S. Geisser, "On methods in the analysis of profile data,"
   Psychometrika 24:95-112, 1959.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import special, stats

__all__ = ["RMAnova", "rm_anova", "gg_epsilon"]


@dataclass(frozen=True)
class RMAnova:
    """Result of :func:`rm_anova`."""

    k: int  # number of cells (levels + reference)
    n: int  # participants with every cell
    n_excluded: int
    f: float
    df_num: float
    df_den: float
    p: float
    gg_epsilon: float
    p_gg: float
    note: str = ""


def gg_epsilon(wide: np.ndarray) -> float:
    """Greenhouse-Geisser epsilon of an ``n x k`` subjects-by-cells matrix.

    Notes
    -----
    With ``S`` the ``k x k`` sample covariance of the cells and ``C`` the double-centring
    matrix, ``eps = tr(CSC)^2 / ((k - 1) tr((CSC)^2))``; ``1/(k-1) <= eps <= 1``.

    With more cells than participants that is computed from the data instead of the
    ``k x k`` matrices: ``CSC = Z'Z / (n - 1)`` for ``Z`` the double-centred data (each
    column's mean, then each row's, removed), so ``tr(CSC) = ||Z||^2 / (n - 1)`` and
    ``tr((CSC)^2) = ||Z Z'||^2 / (n - 1)^2`` (the Frobenius norm of the ``n x n`` product;
    ``tr((Z'Z)^2) = tr((ZZ')^2)``): O(n^2 k) time and O(n k) memory, against O(k^3) and
    O(k^2), the same number to rounding (``tests/test_analysis_stats.py``).
    """
    n, k = wide.shape
    if k < 2 or n < 2:
        return math.nan
    if k > n:  # a dataset of many levels: a 20,000-level table would need 16 GB below
        z = wide - wide.mean(axis=0)
        z = z - z.mean(axis=1, keepdims=True)
        total = float(np.sum(z * z))
        den = (k - 1) * float(np.sum((z @ z.T) ** 2))
        return total**2 / den if den > 0 else math.nan
    s = np.cov(wide, rowvar=False)
    c = np.eye(k) - np.ones((k, k)) / k
    m = c @ s @ c
    den = (k - 1) * float(np.trace(m @ m))
    return float(np.trace(m) ** 2 / den) if den > 0 else math.nan


def _f_sf(f: float, dfn: float, dfd: float) -> float:
    """``scipy.stats.f.sf(f, dfn, dfd)``: inside the open support with valid degrees of
    freedom that is :func:`scipy.special.fdtrc`, called here without the distribution's
    per-call argument handling; anything else goes to scipy."""
    if 0.0 < f < math.inf and dfn > 0 and dfd > 0:
        return float(special.fdtrc(dfn, dfd, f))
    return float(stats.f.sf(f, dfn, dfd))


def rm_anova(wide: pd.DataFrame) -> RMAnova:
    """Repeated-measures ANOVA of a subjects x cells table of participant means.

    Parameters
    ----------
    wide : pandas.DataFrame
        One row per participant, one column per cell (reference and levels); NaN for a
        missing cell. Cells rated by fewer than 2 participants are left out (noted), then
        participants missing any remaining cell.

    Returns
    -------
    RMAnova
        NaN figures and a ``note`` for degenerate designs (fewer than 2 cells or 2 complete
        participants, or no within-participant variance at all).
    """
    table = wide.to_numpy(dtype=float)  # one array: the cells' counts and complete rows
    present = ~np.isnan(table)
    dense = present.sum(axis=0) >= 2
    sparse = [str(c) for c, ok in zip(wide.columns, dense.tolist(), strict=True) if not ok]
    dropped = (
        f"cells with fewer than 2 participants left out: {', '.join(sparse)}; " if sparse else ""
    )
    k = int(dense.sum())
    complete = present[:, dense].all(axis=1)
    n = int(complete.sum())
    excl = int(wide.shape[0] - n)
    nan = math.nan
    if k < 2:
        return RMAnova(k, n, excl, nan, nan, nan, nan, nan, nan, f"{dropped}fewer than 2 cells")
    if n < 2:
        return RMAnova(
            k,
            n,
            excl,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            f"{dropped}{n} participant(s) with every cell: no test",
        )
    # column-major, as DataFrame.to_numpy gives a frame's float columns (the sums below
    # follow the memory order)
    values = np.asfortranarray(table[complete][:, dense])
    resid = values - values.mean(axis=1, keepdims=True) - values.mean(axis=0) + values.mean()
    df_num, df_den = float(k - 1), float((k - 1) * (n - 1))
    if float(np.sum(resid**2)) <= 1e-24 * max(1.0, float(np.sum(values**2))):
        return RMAnova(
            k,
            n,
            excl,
            nan,
            df_num,
            df_den,
            nan,
            nan,
            nan,
            f"{dropped}zero residual variance: no test",
        )
    ss_levels = n * float(np.sum((values.mean(axis=0) - values.mean()) ** 2))
    ss_error = float(np.sum(resid**2))
    f = (ss_levels / df_num) / (ss_error / df_den)
    p = _f_sf(f, df_num, df_den)
    eps = gg_epsilon(values)
    p_gg = _f_sf(f, eps * df_num, eps * df_den) if math.isfinite(eps) else nan
    return RMAnova(k, n, excl, f, df_num, df_den, p, eps, p_gg, dropped.rstrip("; "))
