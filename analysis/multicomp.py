"""Adjustment of p values over the levels of one texture x method.

Closed forms, vectorised with NumPy (``m`` finite p values, ``p_(1) <= ... <= p_(m)``):

- ``holm``: Holm (1979) step-down, ``p_(i)' = max_{j<=i} min(1, (m - j + 1) p_(j))``;
- ``bonferroni``: ``min(1, m p)``;
- ``fdr_bh``: Benjamini & Hochberg (1995) step-up,
  ``p_(i)' = min_{j>=i} min(1, m p_(j) / j)``;
- ``none``: unadjusted.

They give what :func:`statsmodels.stats.multitest.multipletests` gives (the tests check it
on random families), without its cost: statsmodels' Holm runs a full garbage collection on
every call (``gc.collect`` in ``multipletests``), which made the adjustment the slowest part
of a large analysis. Ties need no care: tied p values get the same adjusted value whatever
their order (the running maximum, or minimum, absorbs the order).

Only finite p values count as tests: a level with an undefined p (NaN, e.g. ``n < 2``)
keeps NaN and does not enlarge ``m``.

References
----------
.. [1] S. Holm, "A simple sequentially rejective multiple test procedure," Scand. J.
   Statist. 6:65-70, 1979.
.. [2] Y. Benjamini and Y. Hochberg, "Controlling the false discovery rate," J. R.
   Statist. Soc. B 57:289-300, 1995.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from experiment.errors import InputError

__all__ = ["CORRECTIONS", "adjust", "holm", "bonferroni", "fdr_bh"]

#: Accepted correction names (the protocol's ``analysis.correction`` and ``--correction``).
CORRECTIONS = ("holm", "bonferroni", "fdr_bh", "none")


def bonferroni(p: np.ndarray) -> np.ndarray:
    """Bonferroni: ``min(1, m p)`` for a 1-D array of ``m`` finite p values."""
    p = np.asarray(p, dtype=float)
    return np.minimum(1.0, p * p.size)


def holm(p: np.ndarray) -> np.ndarray:
    """Holm's step-down adjustment of a 1-D array of finite p values (same order)."""
    p = np.asarray(p, dtype=float)
    m = p.size
    order = np.argsort(p, kind="stable")
    steps = np.maximum.accumulate(p[order] * np.arange(m, 0, -1, dtype=float))
    out = np.empty(m)
    out[order] = np.minimum(1.0, steps)
    return out


def fdr_bh(p: np.ndarray) -> np.ndarray:
    """Benjamini-Hochberg step-up adjustment of a 1-D array of finite p values (same order)."""
    p = np.asarray(p, dtype=float)
    m = p.size
    order = np.argsort(p, kind="stable")
    raw = p[order] * (m / np.arange(1, m + 1, dtype=float))
    steps = np.minimum.accumulate(raw[::-1])[::-1]
    out = np.empty(m)
    out[order] = np.minimum(1.0, steps)
    return out


_METHODS = {"holm": holm, "bonferroni": bonferroni, "fdr_bh": fdr_bh}


def adjust(p: Sequence[float], method: str = "holm") -> np.ndarray:
    """Return adjusted p values (same order); NaN entries stay NaN and are not counted.

    Parameters
    ----------
    p : sequence of float
        Raw p values of one family (one- or two-sided, as the tests are).
    method : {"holm", "bonferroni", "fdr_bh", "none"}

    Examples
    --------
    >>> adjust([0.01, 0.04, 0.03], "holm").round(4).tolist()
    [0.03, 0.06, 0.06]
    """
    if method not in CORRECTIONS:
        raise InputError(f"unknown correction {method!r}; choose one of {', '.join(CORRECTIONS)}")
    arr = np.asarray(p, dtype=float)
    out = np.full(arr.shape, np.nan)
    ok = np.isfinite(arr)
    if not ok.any():
        return out
    out[ok] = arr[ok] if method == "none" else _METHODS[method](arr[ok])
    return out
