"""Issue 16, item 2: pair-order effects and the ordinal and mixed second opinions.

The models are checked against a second fit method (statsmodels' own OrderedModel with
numerical derivatives; OLS with participant dummies for the balanced mixed model), the
analytic gradient against a numerical one, and simulations where the truth is known.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.special import expit

from analysis.models import (
    _ordered_model_class,
    disagreements,
    fit_mixed,
    fit_ordinal,
    untested,
)
from analysis.order import order_effects
from analysis.synthetic import PlantedMethod, planted_records

LEVELS = ["w/linear/L14", "w/linear/L12", "w/linear/L10"]


def _ordinal_data(beta, n_subj=20, reps=12, cuts=(-0.5, 0.8, 2.0), subj_sd=0.8, seed=0):
    """Trials from a cumulative-logit model: P(Y <= j) = expit(cut_j - beta_level - u_i)."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_subj):
        u = rng.normal(0, subj_sd)
        for cond, b in [("w/none", 0.0), *zip(LEVELS, beta, strict=True)]:
            for _ in range(reps):
                cdf = expit(np.asarray(cuts) - b - u)
                y = int(np.searchsorted(cdf, rng.random()))  # first j with U <= P(Y <= j)
                rows.append((f"P{s:02d}", cond, float(y), cond == "w/none"))
    return pd.DataFrame(rows, columns=["subject", "condition", "rating", "is_control"])


def test_analytic_gradient_matches_numerical():
    from statsmodels.tools.numdiff import approx_fprime

    df = _ordinal_data([0.0, 0.7, 1.5], n_subj=6, reps=5)
    x = np.column_stack([(df["condition"] == c).to_numpy(float) for c in LEVELS])
    cls = _ordered_model_class()
    m = cls(df["rating"].to_numpy(int), x, distr="logit", hasconst=False)
    rng = np.random.default_rng(1)
    for _ in range(5):
        params = rng.normal(0, 0.7, m.k_vars + m.k_levels - 1)
        num = approx_fprime(params, m.loglike, centered=True)
        assert m.score(params) == pytest.approx(num, rel=1e-5, abs=1e-6)


def test_ordinal_fit_equals_statsmodels_numerical_fit():
    df = _ordinal_data([0.0, 0.7, 1.5], n_subj=6, reps=6, seed=2)
    fast = fit_ordinal(df, LEVELS, alternative="two-sided")
    slow = fit_ordinal(df, LEVELS, alternative="two-sided", analytic=False)
    for a, b in zip(fast, slow, strict=True):
        assert a.estimate == pytest.approx(b.estimate, abs=2e-4)
        assert a.se == pytest.approx(b.se, rel=2e-3)
        assert a.p == pytest.approx(b.p, abs=1e-3)


@pytest.mark.slow
def test_ordinal_recovers_the_planted_log_odds_ratios():
    beta = [0.0, 0.8, 2.0]
    est = []
    for seed in range(6):
        fx = fit_ordinal(_ordinal_data(beta, seed=seed), LEVELS, alternative="two-sided")
        est.append([e.estimate for e in fx])
        for e, b in zip(fx, beta, strict=True):
            assert abs(e.estimate - b) < 4 * e.se, (seed, e)
    # the estimator is close to unbiased here (fixed participant effects, 48 trials each)
    assert np.mean(est, axis=0) == pytest.approx(beta, abs=0.15)


def test_ordinal_separation_is_reported_not_fitted():
    df = _ordinal_data([0.0, 0.5, 0.5], n_subj=6, reps=4, seed=3)
    df.loc[df["condition"] == LEVELS[2], "rating"] = 3.0  # every rating at the top
    fx = {e.condition: e for e in fit_ordinal(df, LEVELS)}
    top = fx[LEVELS[2]]
    assert top.estimate == math.inf and math.isnan(top.p) and "separated" in top.note
    assert math.isfinite(fx[LEVELS[1]].estimate) and math.isfinite(fx[LEVELS[1]].p)
    ref0 = df.copy()
    ref0.loc[ref0["is_control"], "rating"] = 0.0
    fx = fit_ordinal(ref0, LEVELS)
    assert all("reference is separated" in e.note and math.isnan(e.p) for e in fx)


def _balanced(seed=0, n_subj=10, reps=4, effects=(0.0, 0.4, 1.1)):
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_subj):
        u = rng.normal(0, 0.5)
        for cond, b in [("w/none", 0.0), *zip(LEVELS, effects, strict=True)]:
            for _ in range(reps):
                rows.append((f"P{s:02d}", cond, 1.0 + b + u + rng.normal(0, 0.6), cond == "w/none"))
    return pd.DataFrame(rows, columns=["subject", "condition", "rating", "is_control"])


def test_mixed_model_equals_the_fixed_effects_fit_on_balanced_data():
    """Balanced data: the random-intercept GLS contrasts are the OLS contrasts with
    participant dummies, and REML's residual variance is that model's residual mean
    square, so estimates and SEs agree (when the participant variance is positive)."""
    df = _balanced()
    fx = fit_mixed(df, LEVELS, alternative="two-sided")
    x = np.column_stack(
        [(df["condition"] == c).to_numpy(float) for c in LEVELS]
        + [(df["subject"] == s).to_numpy(float) for s in sorted(df["subject"].unique())]
    )
    y = df["rating"].to_numpy(float)
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    resid = y - x @ beta
    dof = len(y) - np.linalg.matrix_rank(x)
    cov = (resid @ resid / dof) * np.linalg.inv(x.T @ x)
    for i, e in enumerate(fx):
        ref_mean = df.loc[df["is_control"], "rating"].mean()
        cell = df.loc[df["condition"] == LEVELS[i], "rating"].mean()
        assert e.estimate == pytest.approx(cell - ref_mean, abs=1e-6)
        assert e.estimate == pytest.approx(beta[i], abs=1e-6)
        assert e.se == pytest.approx(math.sqrt(cov[i, i]), rel=1e-4)


def test_disagreements_name_the_differing_decisions():
    from analysis.models import ModelEffect

    fx = [
        ModelEffect("mixed", c, 0.0, 1.0, -1, 1, p, p, 10, 5)
        for c, p in zip(LEVELS, [0.2, 0.01, math.nan], strict=True)
    ]
    got = disagreements({LEVELS[0]: 0.01, LEVELS[1]: 0.01, LEVELS[2]: 0.01}, fx, 0.05)
    assert got == [(LEVELS[0], True, False)]
    # the level the model cannot test is no disagreement, but it is named apart
    assert untested({LEVELS[0]: 0.01, LEVELS[1]: 0.01, LEVELS[2]: 0.01}, fx) == [LEVELS[2]]
    assert untested({LEVELS[0]: 0.01, LEVELS[1]: 0.01, LEVELS[2]: math.nan}, fx) == []


# -- pair order -----------------------------------------------------------------------------
def _records_frame(recs):
    df = pd.DataFrame([r for rs in recs.values() for r in rs])
    df = df[~df["is_practice"] & (df["status"] == "completed")].copy()
    df["rating"] = df["rating"].astype(float)
    return df


def test_order_effect_matches_a_hand_computation_and_recovers_the_planted_one():
    design = [
        PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 0.8))),
    ]
    recs = planted_records(
        design, participants=14, repetitions=8, base=1.0, order_effect=0.6, seed=4
    )
    df = _records_frame(recs)
    conds = ["wood/linear/L16", "wood/linear/L12"]
    out = order_effects(df, conds, "holm")
    assert [e.scope for e in out] == [*conds, "overall"]
    for e in out[:2]:
        rows = df[df["condition"] == e.scope]
        per = rows.groupby(["subject", "pair_order"])["rating"].mean().unstack().dropna()
        d = per["reference_first"] - per["compressed_first"]
        assert e.n == len(d) and e.mean == pytest.approx(d.mean(), rel=1e-12)
        from scipy import stats

        assert e.p == pytest.approx(stats.ttest_1samp(d, 0).pvalue, rel=1e-10)
    overall = out[-1]
    assert overall.ci_low < 0.6 < overall.ci_high and overall.p < 0.01


@pytest.mark.slow
def test_no_order_effect_is_found_where_none_is_planted():
    design = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 0.8)))]
    hits = 0
    for seed in range(40):
        df = _records_frame(
            planted_records(design, participants=10, repetitions=6, base=1.0, seed=seed)
        )
        hits += order_effects(df, ["wood/linear/L16", "wood/linear/L12"])[-1].p < 0.05
    assert hits <= 6  # 40 datasets at alpha 0.05: 2 expected, P(> 6) < 0.005


def test_order_effects_need_pair_order():
    df = pd.DataFrame(
        {"subject": ["a"], "condition": ["w/linear/L12"], "rating": [1.0], "is_control": [False]}
    )
    assert order_effects(df, ["w/linear/L12"]) == ()
