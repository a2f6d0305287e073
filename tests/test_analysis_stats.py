"""Statistics of analysis/: checked against published values and independent computations."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from analysis.acceptable import LevelEvidence, equivalence_rule, paper_rule
from analysis.anova import gg_epsilon, rm_anova
from analysis.equivalence import tost_paired
from analysis.multicomp import adjust
from analysis.power import achieved_power, detectable_dz, participants_needed
from analysis.ttest import dz_confidence_interval, paired_ttest, wilcoxon_paired
from experiment.errors import InputError

# Student's sleep data (R's `sleep`; /work/shared/REFERENCES.md)
G1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
G2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


# -- paired t-test --------------------------------------------------------------------
def test_sleep_data_matches_r():
    r = paired_ttest(G2, G1)
    assert r.t == pytest.approx(4.0621, abs=5e-5)
    assert r.df == 9
    assert r.p == pytest.approx(0.002833, abs=5e-7)
    assert r.mean_diff == pytest.approx(1.58, abs=1e-12)
    assert r.ci_low == pytest.approx(0.7001142, abs=5e-8)
    assert r.ci_high == pytest.approx(2.4598858, abs=5e-8)
    assert r.dz == pytest.approx(1.2846, abs=5e-5)
    assert r.note == ""


def test_sleep_data_reversed_sign_as_in_issue():
    r = paired_ttest(G1, G2)  # group 1 minus group 2, as the issue quotes it
    assert r.t == pytest.approx(-4.0621, abs=5e-5)
    assert (r.ci_low, r.ci_high) == pytest.approx((-2.4598858, -0.7001142), abs=5e-8)
    assert r.dz_ci_high < 0


def _dz_bound_by_grid(t_obs: float, df: int, target: float) -> float:
    """Independent inversion: bisection on a plain grid of scipy.stats.nct.sf."""
    lo, hi = t_obs - 20, t_obs + 20
    for _ in range(200):
        mid = (lo + hi) / 2
        # sf increases with the noncentrality
        if stats.nct.sf(t_obs, df, mid) < target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def test_dz_ci_inverts_noncentral_t():
    r = paired_ttest(G2, G1)
    n = 10
    lo = _dz_bound_by_grid(r.t, 9, 0.025) / math.sqrt(n)
    hi = _dz_bound_by_grid(r.t, 9, 0.975) / math.sqrt(n)
    assert r.dz_ci_low == pytest.approx(lo, abs=1e-6)
    assert r.dz_ci_high == pytest.approx(hi, abs=1e-6)
    assert r.dz_ci_low < r.dz < r.dz_ci_high


def test_dz_ci_large_n_matches_normal_approximation():
    # For large n, SE(d_z) ~ sqrt(1/n + d_z^2 / (2n)) (Hedges & Olkin 1985).
    dz, n = 0.4, 4000
    lo, hi = dz_confidence_interval(dz, n)
    se = math.sqrt(1 / n + dz**2 / (2 * n))
    assert lo == pytest.approx(dz - 1.959964 * se, abs=2e-3)
    assert hi == pytest.approx(dz + 1.959964 * se, abs=2e-3)


def test_degenerate_cases_do_not_raise():
    r = paired_ttest([1.0], [0.0])
    assert r.n == 1 and math.isnan(r.p) and "n = 1" in r.note
    r = paired_ttest([], [])
    assert r.n == 0 and math.isnan(r.t)
    r = paired_ttest([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert r.zero_variance and math.isnan(r.p) and "all 0" in r.note
    r = paired_ttest([1.5, 2.5], [1.0, 2.0])
    assert r.zero_variance and r.t == math.inf and r.p == 0.0
    with pytest.raises(ValueError):
        paired_ttest([1.0, 2.0], [1.0])


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 3), st.integers(0, 3)), min_size=3, max_size=25),
    st.floats(-2, 2),
)
def test_ttest_properties(pairs, shift):
    x = np.array([a for a, _ in pairs], float)
    y = np.array([b for _, b in pairs], float)
    r = paired_ttest(x, y)
    r2 = paired_ttest(x + shift, y + shift)  # adding a constant to both changes nothing
    if r.note:
        assert math.isnan(r.p) or r.p in (0.0,)
        return
    assert r2.t == pytest.approx(r.t, rel=1e-6, abs=1e-9)
    assert 0 <= r.p <= 1
    assert r.ci_low <= r.mean_diff <= r.ci_high
    assert r.dz_ci_low <= r.dz <= r.dz_ci_high
    # the 95 % CI excludes 0 exactly when p < 0.05
    assert (r.ci_low > 0 or r.ci_high < 0) == (r.p < 0.05)
    ref = stats.ttest_1samp(x - y, 0.0)
    assert r.p == pytest.approx(float(ref.pvalue), rel=1e-9)


# -- Wilcoxon -------------------------------------------------------------------------
def test_wilcoxon_exact_by_enumeration():
    x = np.array([1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30])
    y = np.array([0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29])
    d = x - y
    ranks = stats.rankdata(np.abs(d))
    w_plus = ranks[d > 0].sum()
    w = min(w_plus, ranks.sum() - w_plus)
    # enumerate the 2^n equally likely sign patterns
    sums = [
        sum(r for r, s in zip(ranks, signs, strict=True) if s)
        for signs in itertools.product([0, 1], repeat=len(d))
    ]
    sums = np.array(sums)
    p = min(1.0, 2 * np.mean(sums <= w))
    got_w, got_p = wilcoxon_paired(x, y)
    assert got_w == pytest.approx(w)
    assert got_p == pytest.approx(p, abs=1e-12)


def _signed_rank_p_by_enumeration(d: np.ndarray) -> float:
    """Independent reference: all 2^n sign patterns of the midranks, zeros dropped."""
    nz = d[d != 0]
    ranks = stats.rankdata(np.abs(nz))
    w_plus = ranks[nz > 0].sum()
    w = min(w_plus, ranks.sum() - w_plus)
    signs = np.array(list(itertools.product([0, 1], repeat=nz.size)), dtype=float)
    sums = signs @ ranks
    return min(1.0, 2 * float(np.mean(sums <= w + 1e-9)))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-6, 6), min_size=1, max_size=12))
def test_wilcoxon_with_ties_and_zeros_is_exact(quarters):
    # participant means on a 0..3 scale with 4 repetitions: multiples of 1/4, many ties
    d = np.array(quarters, float) / 4
    w, p = wilcoxon_paired(d, np.zeros_like(d))
    if not d.any():
        assert math.isnan(w) and math.isnan(p)
        return
    assert p == pytest.approx(_signed_rank_p_by_enumeration(d), abs=1e-12)
    if np.unique(np.abs(d[d != 0])).size == np.count_nonzero(d):  # no ties: scipy agrees
        assert p == pytest.approx(
            float(stats.wilcoxon(d[d != 0], method="exact").pvalue), abs=1e-12
        )


def test_wilcoxon_small_n_never_below_the_attainable_p():
    # 6 equal positive differences: exactly 1 of the 64 sign patterns is as extreme each way
    w, p = wilcoxon_paired(np.full(6, 2.96), np.zeros(6))
    assert (w, p) == (0.0, pytest.approx(2 / 64, abs=1e-15))


def test_wilcoxon_large_n_is_the_tie_corrected_normal_approximation():
    rng = np.random.default_rng(5)
    d = rng.integers(-3, 7, size=70) / 2.0
    nz = d[d != 0]
    assert nz.size > 60
    r = stats.rankdata(np.abs(nz))
    n = nz.size
    w_plus = r[nz > 0].sum()
    mu = n * (n + 1) / 4
    _, counts = np.unique(np.abs(nz), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24 - (counts**3 - counts).sum() / 48
    z = (w_plus - mu) / math.sqrt(var)
    p = 2 * stats.norm.sf(abs(z))
    got_w, got_p = wilcoxon_paired(d, np.zeros_like(d))
    assert got_p == pytest.approx(p, rel=1e-9)
    assert got_w == pytest.approx(min(w_plus, r.sum() - w_plus))
    assert all(math.isnan(v) for v in wilcoxon_paired([1.0, 2.0], [1.0, 2.0]))


# -- multiple comparisons -------------------------------------------------------------
def _holm_by_hand(p):
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    out, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out


def _bh_by_hand(p):
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i], reverse=True)
    out, running = [0.0] * m, 1.0
    for k, i in enumerate(order):
        rank = m - k
        running = min(running, p[i] * m / rank)
        out[i] = min(1.0, running)
    return out


# statsmodels' Holm branch calls gc.collect() (~0.1 s per call): keep the examples few.
@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-6, 1.0), min_size=1, max_size=12))
def test_adjustments_match_hand_computation(p):
    holm, bonf = adjust(p, "holm"), adjust(p, "bonferroni")
    assert holm == pytest.approx(_holm_by_hand(p), rel=1e-12)
    assert bonf == pytest.approx([min(1, len(p) * x) for x in p], rel=1e-12)
    assert adjust(p, "fdr_bh") == pytest.approx(_bh_by_hand(p), rel=1e-12)
    assert adjust(p, "none") == pytest.approx(p)
    assert np.all(holm <= bonf + 1e-15) and np.all(holm >= np.asarray(p) - 1e-15)


def test_adjust_skips_undefined_p_values():
    out = adjust([0.01, math.nan, 0.04], "bonferroni")
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1]) and out[2] == pytest.approx(0.08)
    assert np.isnan(adjust([math.nan], "holm")).all()
    with pytest.raises(InputError):
        adjust([0.1], "sidak-ish")


# -- TOST -----------------------------------------------------------------------------
def test_tost_is_two_one_sided_t_tests():
    rng = np.random.default_rng(4)
    x = rng.normal(1.0, 0.4, 15)
    y = x + rng.normal(0.1, 0.3, 15)
    m = 0.4
    d = x - y
    p_low = stats.ttest_1samp(d, -m, alternative="greater").pvalue
    p_up = stats.ttest_1samp(d, m, alternative="less").pvalue
    r = tost_paired(x, y, m)
    assert r.p_lower == pytest.approx(p_low, rel=1e-9)
    assert r.p_upper == pytest.approx(p_up, rel=1e-9)
    assert r.p == pytest.approx(max(p_low, p_up), rel=1e-9)
    assert r.df == 14


def test_tost_degenerate():
    assert math.isnan(tost_paired([1.0], [1.0], 0.5).p)
    assert tost_paired([1.0, 2.0], [1.0, 2.0], 0.5).p == 0.0  # identical: inside the margin
    assert tost_paired([2.0, 3.0], [1.0, 2.0], 0.5).p == 1.0  # constant 1.0 > margin
    with pytest.raises(ValueError):
        tost_paired([1.0, 2.0], [1.0, 2.0], 0.0)


# -- repeated-measures ANOVA ----------------------------------------------------------
def _rm_anova_by_hand(y: np.ndarray) -> tuple[float, float, float, float]:
    n, k = y.shape
    g = y.mean()
    ss_cells = n * ((y.mean(axis=0) - g) ** 2).sum()
    ss_subj = k * ((y.mean(axis=1) - g) ** 2).sum()
    ss_err = ((y - g) ** 2).sum() - ss_cells - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    f = (ss_cells / df1) / (ss_err / df2)
    return f, df1, df2, float(stats.f.sf(f, df1, df2))


def test_rm_anova_matches_sums_of_squares():
    rng = np.random.default_rng(7)
    y = rng.normal(size=(9, 4)) + np.array([0, 0.3, 0.8, 0.2]) + rng.normal(size=(9, 1))
    r = rm_anova(pd.DataFrame(y))
    f, df1, df2, p = _rm_anova_by_hand(y)
    assert (r.f, r.df_num, r.df_den, r.p) == pytest.approx((f, df1, df2, p), rel=1e-9)
    assert 1 / 3 - 1e-12 <= r.gg_epsilon <= 1 + 1e-12
    assert r.p_gg == pytest.approx(stats.f.sf(f, r.gg_epsilon * df1, r.gg_epsilon * df2))


@pytest.mark.parametrize(("n", "k"), [(12, 5), (5, 5), (4, 30), (3, 400)])
def test_gg_epsilon_by_orthonormal_contrasts(n, k):
    """Against the eigenvalues of the contrasts' covariance, with fewer cells than
    participants (the k x k matrices) and more (computed from the n x k data)."""
    rng = np.random.default_rng(3)
    y = rng.normal(size=(n, k)) * rng.uniform(0.5, 3.0, size=k)
    # Helmert-like orthonormal contrasts: eigenvalues of their covariance give epsilon.
    c = np.linalg.qr(np.vstack([np.ones(k), np.eye(k)[:-1]]).T)[0][:, 1:]
    lam = np.linalg.eigvalsh(c.T @ np.cov(y, rowvar=False) @ c)
    eps = lam.sum() ** 2 / ((k - 1) * (lam**2).sum())
    assert gg_epsilon(y) == pytest.approx(eps, rel=1e-9)


def test_rm_anova_degenerate_and_incomplete():
    wide = pd.DataFrame({"a": [1.0, 2.0, np.nan], "b": [1.5, 2.5, 3.0], "c": [1.0, 2.2, 1.0]})
    r = rm_anova(wide)
    assert r.n == 2 and r.n_excluded == 1
    assert math.isnan(rm_anova(pd.DataFrame({"a": [1.0, 2.0]})).f)
    flat = rm_anova(pd.DataFrame({"a": [1.0, 1.0, 1.0], "b": [1.0, 1.0, 1.0]}))
    assert math.isnan(flat.f) and "zero residual" in flat.note


# -- power ----------------------------------------------------------------------------
def _power_closed_form(dz: float, n: int, alpha: float) -> float:
    df = n - 1
    tc = stats.t.ppf(1 - alpha / 2, df)
    nc = dz * math.sqrt(n)
    return float(stats.nct.sf(tc, df, nc) + stats.nct.cdf(-tc, df, nc))


@pytest.mark.parametrize("dz,alpha", [(0.5, 0.05), (0.8, 0.05), (1.2846, 0.01), (0.3, 0.1)])
def test_power_against_noncentral_t(dz, alpha):
    n = participants_needed(dz, 0.8, alpha)
    assert _power_closed_form(dz, n, alpha) >= 0.8 > _power_closed_form(dz, n - 1, alpha)
    assert achieved_power(dz, n, alpha) == pytest.approx(_power_closed_form(dz, n, alpha), rel=1e-6)
    d = detectable_dz(n, 0.8, alpha)
    assert _power_closed_form(d, n, alpha) == pytest.approx(0.8, abs=1e-5)


def test_power_published_gpower_values():
    # G*Power 3 (Faul et al. 2007), paired t-test two-sided, alpha 0.05, power 0.8
    assert participants_needed(0.5) == 34
    assert participants_needed(0.8) == 15
    with pytest.raises(InputError):
        participants_needed(0.0)
    with pytest.raises(InputError):
        participants_needed(0.5, power=1.2)
    assert math.isnan(achieved_power(0.5, 1))


# -- acceptable-level rules -----------------------------------------------------------
def _ev(spec):
    return [
        LevelEvidence(f"w/linear/L{L}", f"L = {L}", L, None, math.log2(L) / 16, p, pt, z)
        for L, p, pt, z in spec
    ]


def test_paper_rule_requires_every_milder_level():
    # L=14 fine, L=12 differs, L=10 fine again: the paper rule stops at 14
    ev = _ev([(14, 0.8, 0.01, False), (12, 0.01, 0.4, False), (10, 0.6, 0.02, False)])
    acc = paper_rule("w", "linear", ev, 0.05)
    assert acc.levels == 14 and "L = 12" in acc.reason
    eq = equivalence_rule("w", "linear", ev, 0.05)
    # L = 10 is shown equivalent, but the equivalence rule never passes L = 12, which differs
    assert eq.levels == 14 and "L = 12" in eq.reason and eq.equivalent == ("w/linear/L14",)
    # order of the input does not matter, only data size
    assert paper_rule("w", "linear", ev[::-1], 0.05).levels == 14


def test_paper_rule_edge_cases():
    assert paper_rule("w", "linear", _ev([(14, 0.01, 1, False)]), 0.05).condition is None
    assert paper_rule("w", "linear", [], 0.05).condition is None
    untestable = _ev([(14, 0.5, 1, False), (12, math.nan, 1, False), (10, 0.5, 1, False)])
    r = paper_rule("w", "linear", untestable, 0.05)
    assert r.levels == 14 and "could not be tested" in r.reason
    identical = _ev([(14, math.nan, 1, True), (12, 0.5, 1, False)])
    assert paper_rule("w", "linear", identical, 0.05).levels == 12
    assert equivalence_rule("w", "linear", identical, 0.05).condition is None


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1.5, 1.5, allow_nan=False), min_size=3, max_size=20), st.floats(0.1, 1.0)
)
def test_tost_duality_with_90_percent_ci(d, margin):
    """TOST at alpha rejects exactly when the (1 - 2 alpha) CI lies inside +/- margin."""
    d = np.asarray(d)
    if np.ptp(d) < 1e-6:
        return
    r = tost_paired(d, np.zeros_like(d), margin)
    lo, hi = stats.t.interval(0.90, d.size - 1, loc=d.mean(), scale=stats.sem(d))
    inside = -margin < lo and hi < margin
    if abs(abs(lo) - margin) > 1e-9 and abs(abs(hi) - margin) > 1e-9:
        assert (r.p < 0.05) == inside


def test_doctests_of_analysis_modules():
    import doctest

    import analysis.acceptable
    import analysis.equivalence
    import analysis.multicomp
    import analysis.power
    import analysis.ttest

    for mod in (
        analysis.ttest,
        analysis.multicomp,
        analysis.equivalence,
        analysis.power,
        analysis.acceptable,
    ):
        res = doctest.testmod(mod)
        assert res.attempted > 0 and res.failed == 0, mod.__name__


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.01, 1.0), st.one_of(st.just(math.nan), st.floats(0, 1)), st.floats(0, 1)
        ),
        min_size=0,
        max_size=8,
        unique_by=lambda t: t[0],
    )
)
def test_rules_match_brute_force_definitions(levels):
    ev = [
        LevelEvidence(f"c{i}", f"c{i}", None, None, size, p, pt)
        for i, (size, p, pt) in enumerate(levels)
    ]

    def ok(e):
        return math.isfinite(e.p_adjusted) and e.p_adjusted >= 0.05

    # paper rule by definition: every level at least as large as the candidate is ok
    cands = [e for e in ev if all(ok(o) for o in ev if o.data_size_ratio >= e.data_size_ratio)]
    want = min(cands, key=lambda e: e.data_size_ratio).condition if cands else None
    assert paper_rule("t", "m", ev, 0.05).condition == want

    def eq_ok(e):
        return e.p_tost_adjusted < 0.05 and not e.p_adjusted < 0.05

    # equivalence rule by definition: every level at least as large is equivalent and none differs
    cands = [e for e in ev if all(eq_ok(o) for o in ev if o.data_size_ratio >= e.data_size_ratio)]
    want_eq = min(cands, key=lambda e: e.data_size_ratio).condition if cands else None
    assert equivalence_rule("t", "m", ev, 0.05).condition == want_eq


def test_unreachable_sample_size_is_an_error_without_solver_noise():
    """A d_z too small to plan for is one InputError; statsmodels' ConvergenceWarning
    (which forces an "always" filter on import) must not escape to the user."""
    import warnings

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("default")
        with pytest.raises(InputError, match="needs more than"):
            participants_needed(1e-9)
    assert not [w for w in seen if "converge" in str(w.message).lower()]


@settings(max_examples=80, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 3), st.integers(0, 3)).map(lambda p: (float(p[0]), float(p[1]))),
        min_size=0,
        max_size=12,
    )
)
def test_paired_ttest_without_description_leaves_only_the_four_out(pairs):
    """``describe=False`` (the order effects) changes nothing but the means and SDs of x and
    y, which it leaves NaN: every other figure, degenerate cases included, is the same."""
    x = np.array([a for a, _ in pairs])
    y = np.array([b for _, b in pairs])
    full = paired_ttest(x, y, dz_ci=False, signed_rank=False)
    lean = paired_ttest(x, y, dz_ci=False, signed_rank=False, describe=False)
    four = ("mean_x", "sd_x", "mean_y", "sd_y")
    for name, value in full.__dict__.items():
        other = getattr(lean, name)
        if name in four:
            assert math.isnan(other), name
        elif isinstance(value, float) and math.isnan(value):
            assert math.isnan(other), name
        else:
            assert other == value, name
