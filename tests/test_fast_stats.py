"""The fast statistics of issue 14 against the libraries they replace (a second method each).

Vectorised p-value adjustment against :func:`statsmodels.stats.multitest.multipletests`, the
closed-form repeated-measures ANOVA against :class:`statsmodels.stats.anova.AnovaRM`, the
closed-form TOST against :func:`statsmodels.stats.weightstats.ttost_paired`, and the
vectorised d_z confidence intervals against the scalar Brent solution on scipy's noncentral t.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from analysis.anova import rm_anova
from analysis.equivalence import tost_paired
from analysis.multicomp import adjust
from analysis.ttest import (
    dz_confidence_interval,
    dz_confidence_interval_brentq,
    dz_confidence_intervals,
    paired_ttest,
    with_dz_cis,
)


# -- p-value adjustment -----------------------------------------------------------------
@pytest.mark.slow  # statsmodels' Holm runs gc.collect() on every call: keep the examples few
@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.one_of(st.floats(1e-12, 1.0), st.sampled_from([0.0, 0.01, 0.05, 1.0])),
        min_size=1,
        max_size=40,
    )
)
def test_adjust_matches_multipletests(p):
    from statsmodels.stats.multitest import multipletests

    for method in ("holm", "bonferroni", "fdr_bh"):
        ref = multipletests(np.asarray(p), method=method)[1]
        assert adjust(p, method) == pytest.approx(ref, rel=1e-12, abs=1e-15), method


def test_adjust_ties_and_order_independence():
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(11)
    p = np.round(rng.uniform(0, 0.2, 60), 2)  # many ties
    for method in ("holm", "bonferroni", "fdr_bh"):
        out = adjust(p, method)
        assert out == pytest.approx(multipletests(p, method=method)[1], rel=1e-12)
        perm = rng.permutation(p.size)
        assert adjust(p[perm], method) == pytest.approx(out[perm], rel=1e-15)


# -- repeated-measures ANOVA and TOST against statsmodels --------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_rm_anova_matches_anovarm(seed):
    from statsmodels.stats.anova import AnovaRM

    rng = np.random.default_rng(seed)
    n, k = 6 + 3 * seed, 2 + seed
    y = rng.normal(size=(n, k)) + rng.normal(size=k) + rng.normal(size=(n, 1))
    long = pd.DataFrame(
        {"s": np.repeat(np.arange(n), k), "c": np.tile(np.arange(k), n), "y": y.reshape(-1)}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        row = AnovaRM(long, depvar="y", subject="s", within=["c"]).fit().anova_table.iloc[0]
    r = rm_anova(pd.DataFrame(y))
    assert (r.f, r.df_num, r.df_den, r.p) == pytest.approx(
        (row["F Value"], row["Num DF"], row["Den DF"], row["Pr > F"]), rel=1e-9
    )


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 40),
    st.floats(-1.0, 1.0),
    st.floats(0.05, 1.5),
    st.integers(0, 2**31 - 1),
)
def test_tost_matches_ttost_paired(n, shift, margin, seed):
    from statsmodels.stats.weightstats import ttost_paired

    rng = np.random.default_rng(seed)
    x = rng.normal(1.5, 0.5, n)
    y = x + rng.normal(shift, 0.4, n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p, lower, upper = ttost_paired(x, y, -margin, margin)
    r = tost_paired(x, y, margin)
    assert (r.t_lower, r.p_lower, r.t_upper, r.p_upper, r.df, r.p) == pytest.approx(
        (lower[0], lower[1], upper[0], upper[1], lower[2], p), rel=1e-9, abs=1e-300
    )


# -- d_z confidence intervals --------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    # scipy.stats.nct.cdf, the reference's function, returns NaN for a t of about 1e-142 on
    # 1 df (both cdf and sf), so the reference cannot be evaluated at such tiny d_z
    st.floats(-6.0, 6.0, allow_nan=False).filter(lambda v: v == 0.0 or abs(v) >= 1e-12),
    st.integers(2, 400),
    st.sampled_from([0.8, 0.9, 0.95, 0.99]),
)
def test_vectorised_dz_ci_matches_brent(dz, n, conf):
    ref = dz_confidence_interval_brentq(dz, n, conf)
    got = dz_confidence_interval(dz, n, conf)
    assert got == pytest.approx(ref, rel=1e-8, abs=1e-9)


def test_vectorised_dz_ci_many_at_once_and_degenerate():
    rng = np.random.default_rng(5)
    dz = np.concatenate([rng.normal(0, 2, 50), [0.0, math.nan, math.inf, 1.0]])
    n = np.concatenate([rng.integers(2, 200, 50), [10, 10, 10, 1]])
    lo, hi = dz_confidence_intervals(dz, n, 0.95)
    for i in range(dz.size):
        ref = dz_confidence_interval_brentq(float(dz[i]), int(n[i]), 0.95)
        if math.isnan(ref[0]):
            assert math.isnan(lo[i]) and math.isnan(hi[i])
        else:
            assert (lo[i], hi[i]) == pytest.approx(ref, rel=1e-8, abs=1e-9)
    # coverage definition: at the bounds the noncentral t tail is (1 - c) / 2
    k = 3
    t = dz[k] * math.sqrt(n[k])
    assert stats.nct.sf(t, n[k] - 1, lo[k] * math.sqrt(n[k])) == pytest.approx(0.025, rel=1e-7)
    assert stats.nct.cdf(t, n[k] - 1, hi[k] * math.sqrt(n[k])) == pytest.approx(0.025, rel=1e-7)


def test_with_dz_cis_equals_per_test_cis():
    rng = np.random.default_rng(2)
    tests = []
    for i in range(8):
        x = rng.normal(1, 0.5, 5 + i)
        tests.append(paired_ttest(x, x + rng.normal(0.2, 0.3, x.size), dz_ci=False))
    assert all(math.isnan(t.dz_ci_low) for t in tests)
    filled = with_dz_cis(tests)
    for t, f in zip(tests, filled, strict=True):
        assert (f.dz_ci_low, f.dz_ci_high) == pytest.approx(dz_confidence_interval(t.dz, t.n))
        assert f.p == t.p and f.dz == t.dz
