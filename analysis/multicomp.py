"""Adjustment of p values over the levels of one texture x method.

Wraps :func:`statsmodels.stats.multitest.multipletests`:

- ``holm``: Holm (1979) step-down, ``p_(i)' = max_{j<=i} min(1, (m - j + 1) p_(j))``;
- ``bonferroni``: ``min(1, m p)``;
- ``fdr_bh``: Benjamini & Hochberg (1995) step-up,
  ``p_(i)' = min_{j>=i} min(1, m p_(j) / j)``;
- ``none``: unadjusted.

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

__all__ = ["CORRECTIONS", "adjust"]

#: Accepted correction names (the protocol's ``analysis.correction`` and ``--correction``).
CORRECTIONS = ("holm", "bonferroni", "fdr_bh", "none")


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
    if method == "none":
        out[ok] = arr[ok]
        return out
    from statsmodels.stats.multitest import multipletests

    out[ok] = multipletests(arr[ok], method=method)[1]
    return out
