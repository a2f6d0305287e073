"""Issue 16, item 1: one-sided tests, the fixed-sequence rule, the fixed equivalence rule.

Checked against independent references: R's sleep data, scipy's one-sided ttest_rel and
wilcoxon, brute-force sign-flip enumeration, statsmodels' multipletests, a hand-rolled
fixed-sequence procedure, the rules' definitions and simulations of their error rates.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from analysis.acceptable import LevelEvidence, equivalence_rule, paper_rule, sequence_rule
from analysis.power import achieved_power, detectable_dz, participants_needed, t_tail
from analysis.synthetic import WOOD_DIRECTION, PlantedMethod, planted_records, write_dataset
from analysis.ttest import paired_ttest, signed_rank_exact_p, wilcoxon_paired
from experiment.cli import main

G1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
G2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


# -- one-sided t and Wilcoxon -----------------------------------------------------------------
def test_one_sided_t_matches_r_and_scipy():
    r = paired_ttest(G2, G1, alternative="greater")
    # R: t.test(g2, g1, paired = TRUE, alternative = "greater"): p-value = 0.001416
    assert r.p == pytest.approx(0.001416, abs=5e-7)
    assert r.p_two_sided == pytest.approx(0.002833, abs=5e-7)
    assert r.p == pytest.approx(stats.ttest_rel(G2, G1, alternative="greater").pvalue, rel=1e-12)
    down = paired_ttest(G1, G2, alternative="greater")
    assert down.p == pytest.approx(1 - 0.001416, abs=5e-7) and down.t < 0
    # the CI stays the two-sided 95 % interval whatever the alternative
    assert (r.ci_low, r.ci_high) == pytest.approx((0.7001142, 2.4598858), abs=5e-8)


def _signflip_p(d: np.ndarray, alternative: str) -> float:
    """Brute force: every sign pattern of the non-zero |d| with their midranks."""
    nz = d[d != 0]
    ranks = stats.rankdata(np.abs(nz))
    w_obs = ranks[nz > 0].sum()
    ws = np.array(
        [ranks[np.array(s, bool)].sum() for s in itertools.product((0, 1), repeat=nz.size)]
    )
    if alternative == "greater":
        return float(np.mean(ws >= w_obs - 1e-9))
    if alternative == "less":
        return float(np.mean(ws <= w_obs + 1e-9))
    total = ranks.sum()
    w = min(w_obs, total - w_obs)
    return float(min(1.0, 2 * np.mean(ws <= w + 1e-9)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(-6, 6).map(lambda k: k / 4), min_size=2, max_size=11))
def test_wilcoxon_one_sided_exact_by_enumeration(quarters):
    d = np.asarray(quarters, float)
    if np.count_nonzero(d) == 0:
        assert math.isnan(wilcoxon_paired(d, np.zeros_like(d), "greater")[1])
        return
    for alt in ("greater", "less", "two-sided"):
        w, p = wilcoxon_paired(d, np.zeros_like(d), alt)
        assert p == pytest.approx(_signflip_p(d, alt), abs=1e-12), alt
        if alt != "two-sided":  # scipy's convention: W+ for a one-sided test
            nz = d[d != 0]
            assert w == pytest.approx(stats.rankdata(np.abs(nz))[nz > 0].sum())


def test_wilcoxon_one_sided_without_ties_matches_scipy_exact():
    rng = np.random.default_rng(5)
    for _ in range(20):
        d = rng.normal(0.3, 1.0, size=int(rng.integers(4, 15)))
        for alt in ("greater", "less"):
            want = stats.wilcoxon(d, alternative=alt, method="exact")
            assert signed_rank_exact_p(d, alt) == pytest.approx(want.pvalue, rel=1e-10)


def test_zero_variance_one_sided_limits():
    up = paired_ttest([2.0, 2.0, 2.0], [1.0, 1.0, 1.0], alternative="greater")
    assert up.t == math.inf and up.p == 0.0 and up.p_two_sided == 0.0
    down = paired_ttest([0.0, 0.0, 0.0], [1.0, 1.0, 1.0], alternative="greater")
    assert down.t == -math.inf and down.p == 1.0 and down.p_two_sided == 0.0
    same = paired_ttest([1.0, 1.0], [1.0, 1.0], alternative="greater")
    assert math.isnan(same.p) and math.isnan(same.p_two_sided)


# -- the rules --------------------------------------------------------------------------------
def _ev(levels):
    """(size, p, p_adjusted, p_equivalence_adjusted) -> LevelEvidence, ids c0, c1, ..."""
    return [
        LevelEvidence(f"c{i}", f"c{i}", None, None, size, pa, pe, p=p)
        for i, (size, p, pa, pe) in enumerate(levels)
    ]


def _fixed_sequence(levels, alpha):
    """Hand-rolled fixed-sequence procedure (Maurer et al. 1995): order by size ascending
    (most compressed first), reject while p < alpha, stop at the first non-rejection."""
    order = sorted(levels, key=lambda e: (e.data_size_ratio, e.condition))
    rejected = []
    for e in order:
        if math.isfinite(e.p) and e.p < alpha:
            rejected.append(e.condition)
        else:
            return (e.condition if math.isfinite(e.p) else None), rejected
    return None, rejected


_level = st.tuples(st.floats(0.01, 1.0), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1))


@settings(max_examples=120, deadline=None)
@given(st.lists(_level, min_size=0, max_size=8, unique_by=lambda t: t[0]))
def test_sequence_rule_is_the_fixed_sequence_procedure(levels):
    ev = _ev(levels)
    got = sequence_rule("t", "m", ev, 0.05)
    want, rejected = _fixed_sequence(ev, 0.05)
    assert got.condition == want
    assert list(got.differs) == rejected
    # every level more compressed than the acceptable one was found to differ
    if got.condition is not None:
        size = next(e.data_size_ratio for e in ev if e.condition == got.condition)
        assert all(e.condition in got.differs for e in ev if e.data_size_ratio < size)


@settings(max_examples=120, deadline=None)
@given(st.lists(_level, min_size=0, max_size=8, unique_by=lambda t: t[0]))
def test_equivalence_rule_never_passes_a_level_that_differs(levels):
    ev = _ev(levels)
    eq = equivalence_rule("t", "m", ev, 0.05)
    paper = paper_rule("t", "m", ev, 0.05)
    if eq.condition is None:
        return
    size = next(e.data_size_ratio for e in ev if e.condition == eq.condition)
    milder = [e for e in ev if e.data_size_ratio >= size]
    assert all(not e.p_adjusted < 0.05 for e in milder)  # none of them differs
    assert all(e.p_tost_adjusted < 0.05 for e in milder)  # all shown equivalent
    # hence never more compressed than the paper rule's level
    assert paper.data_size_ratio is not None and size >= paper.data_size_ratio


def test_issue_equivalence_case():
    """The v1 equivalence rule returned L = 12 although L = 14 differed (p = 1.5e-7)."""
    ev = [
        LevelEvidence("w/linear/L16", "L = 16", 16, None, 0.25, 0.8, 0.01),
        LevelEvidence("w/linear/L14", "L = 14", 14, None, 0.238, 1.5e-7, 0.9),
        LevelEvidence("w/linear/L12", "L = 12", 12, None, 0.224, 0.6, 0.02),
    ]
    eq = equivalence_rule("w", "linear", ev, 0.05)
    assert eq.levels == 16 and "L = 14" in eq.reason and "differs" in eq.reason


def _holm_rows(p: np.ndarray) -> np.ndarray:
    """Holm's adjusted p for every row of ``p`` (vectorised; statsmodels' own is checked
    in test_analysis_stats and is slow to call thousands of times)."""
    m = p.shape[1]
    order = np.argsort(p, axis=1)
    ranked = np.take_along_axis(p, order, axis=1) * (m - np.arange(m))[None, :]
    ranked = np.minimum(1.0, np.maximum.accumulate(ranked, axis=1))
    out = np.empty_like(p)
    np.put_along_axis(out, order, ranked, axis=1)
    return out


def test_vectorised_holm_matches_statsmodels():
    from statsmodels.stats.multitest import multipletests

    p = np.random.default_rng(0).random((4, 5)) ** 3
    want = np.array([multipletests(r, method="holm")[1] for r in p])
    assert _holm_rows(p) == pytest.approx(want, rel=1e-12)


def _simulate_fwer(effects, n=8, sims=4000, alpha=0.05, seed=0):
    """Rate of a false "differs" claim by each rule, paired t-tests on a shared reference."""
    rng = np.random.default_rng(seed)
    m = len(effects)
    sizes = [0.25 - 0.01 * i for i in range(m)]  # index 0 least compressed
    ref = rng.normal(0, 1, (sims, n))
    lv = rng.normal(0, 1, (sims, m, n)) + np.asarray(effects)[None, :, None]
    d = lv - ref[:, None, :]
    t = d.mean(2) / (d.std(2, ddof=1) / math.sqrt(n))
    p = stats.t.sf(t, n - 1)
    holm = _holm_rows(p)
    null = [i for i, e in enumerate(effects) if e == 0]
    false = {"paper": 0, "sequence": 0, "mildest-first": 0}
    for k in range(sims):
        pa = holm[k]
        ev = [
            LevelEvidence(f"c{i}", f"c{i}", None, None, sizes[i], pa[i], 1.0, p=p[k, i])
            for i in range(m)
        ]
        for name, acc in (("paper", paper_rule), ("sequence", sequence_rule)):
            differs = acc("t", "m", ev, alpha).differs
            false[name] += any(f"c{i}" in differs for i in null)
        # the other direction at full alpha: the first significant from the mildest
        first = next((i for i in range(m) if p[k, i] < alpha), None)
        false["mildest-first"] += first is not None and first in null
    return {k: v / sims for k, v in false.items()}


@pytest.mark.slow
@pytest.mark.parametrize(
    "effects",
    [
        [0.0, 0.0, 0.0, 0.0],  # global null
        [0.0, 0.0, 1.5, 2.0],  # monotone: the two mildest levels are the same
        [0.0, 2.0, 0.0, 2.0],  # not monotone
    ],
)
def test_rules_control_the_familywise_error(effects):
    rates = _simulate_fwer(effects)
    se = math.sqrt(0.05 * 0.95 / 4000)
    assert rates["paper"] <= 0.05 + 3 * se
    assert rates["sequence"] <= 0.05 + 3 * se
    if effects == [0.0, 0.0, 0.0, 0.0]:
        # what stopping at the first significant level from the mildest, each at full
        # alpha, would give: well above alpha (this is why the sequence starts at the
        # most compressed level)
        assert rates["mildest-first"] > 0.05 + 6 * se


# -- the issue's wood study, end to end ------------------------------------------------------
def _analyse(root, *flags):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["analyze", str(root), "--format", "json", "-q", *flags]) == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def wood(tmp_path_factory):
    """Issue 16's wood study: L = 20 rated less different (-0.25), L = 16 the same."""
    root = tmp_path_factory.mktemp("wood") / "ds"
    write_dataset(
        root, planted_records(WOOD_DIRECTION, participants=12, repetitions=6, base=1.0, seed=1)
    )
    return root


@pytest.mark.slow
def test_wood_one_sided_finds_the_acceptable_level(wood):
    doc = _analyse(wood)
    acc = {a["rule"]: a for a in doc["acceptable"]}
    assert {r: a["label"] for r, a in acc.items()} == {
        "paper": "L = 16",
        "sequence": "L = 16",
        "equivalence": "L = 16",
    }
    rows = {r["label"]: r for r in doc["rows"]}
    l20 = rows["L = 20"]
    assert l20["mean_diff"] < 0 and l20["p_two_sided_adjusted"] < 0.05 and l20["p_adjusted"] > 0.5
    assert any("wood/linear/L20" in n and "less different" in n for n in doc["notes"])
    assert doc["settings"]["alternative"] == "greater" and doc["settings"]["rule"] == "paper"
    # Holm over the four levels, recomputed by statsmodels on the one-sided p values
    from statsmodels.stats.multitest import multipletests

    ps = [r["p"] for r in doc["rows"]]
    holm = multipletests(ps, method="holm")[1]
    assert [r["p_adjusted"] for r in doc["rows"]] == pytest.approx(list(holm), rel=1e-12)
    wil = multipletests([r["wilcoxon_p"] for r in doc["rows"]], method="holm")[1]
    assert [r["wilcoxon_p_adjusted"] for r in doc["rows"]] == pytest.approx(list(wil), rel=1e-12)


@pytest.mark.slow
def test_wood_two_sided_reproduces_v1(wood):
    doc = _analyse(wood, "--alternative", "two-sided")
    acc = {a["rule"]: a for a in doc["acceptable"]}
    assert acc["paper"]["condition"] is None and "L = 20" in acc["paper"]["reason"]
    assert doc["settings"]["alternative"] == "two-sided"
    assert doc["settings"]["source"]["alternative"] == "command line"
    for r in doc["rows"]:
        assert r["p"] == r["p_two_sided"]


@pytest.mark.slow
def test_rule_flag_marks_the_chosen_rule(wood, capsys):
    assert main(["analyze", str(wood), "-q", "--rule", "sequence"]) == 0
    text = capsys.readouterr().out
    assert "acceptable, sequence rule (chosen)" in text and "unadjusted p" in text
    doc = _analyse(wood, "--rule", "sequence")
    assert doc["settings"]["rule"] == "sequence"


@pytest.mark.slow
def test_json_keeps_the_sign_of_infinite_t(tmp_path):
    design = [
        PlantedMethod(
            "wood", "linear", ((16, None, 0.25, 1.0), (12, None, math.log2(12) / 16, -1.0))
        )
    ]
    recs = planted_records(
        design, participants=4, repetitions=2, base=1.0, subject_sd=0.0, noise_sd=0.0
    )
    write_dataset(tmp_path / "ds", recs)
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert main(["analyze", str(tmp_path / "ds"), "--format", "json", "-q"]) == 0
    doc = json.loads(text.getvalue())  # strict JSON (no Infinity literal)
    rows = {r["levels"]: r for r in doc["rows"]}
    assert rows[16]["t"] == "inf" and rows[16]["dz"] == "inf" and rows[16]["p"] == 0.0
    assert rows[12]["t"] == "-inf" and rows[12]["p"] == 1.0
    assert doc["settings"]["inf_sentinels"] == ["inf", "-inf"]
    assert "Infinity" not in text.getvalue() and "NaN" not in text.getvalue()


# -- power: one answer for very large effects --------------------------------------------------
def _tail_by_simulation(c, df, delta, upper, draws=400_000, seed=3):
    rng = np.random.default_rng(seed)
    t = (rng.standard_normal(draws) + delta) / np.sqrt(rng.chisquare(df, draws) / df)
    return float(np.mean(t > c) if upper else np.mean(t < c))


def test_noncentral_t_tail_is_robust_where_scipy_fails():
    # scipy's nct.cdf returns NaN here (lower tail at a large noncentrality)
    c, df, delta = -2.3646, 7, 5 * math.sqrt(8)
    p = t_tail(c, df, delta, upper=False)
    assert math.isfinite(p) and 0 <= p < 1e-12
    for c, df, delta in [(1.9, 7, 1.5), (-1.0, 3, 0.5), (2.5, 12, 3.0)]:
        for upper in (True, False):
            assert t_tail(c, df, delta, upper) == pytest.approx(
                _tail_by_simulation(c, df, delta, upper), abs=3e-3
            )


@pytest.mark.parametrize("alternative", ["greater", "two-sided"])
def test_power_is_one_consistent_answer_for_large_effects(alternative):
    from statsmodels.stats.power import TTestPower

    alt_sm = "larger" if alternative == "greater" else "two-sided"
    for n in (3, 4, 8, 16):
        prev = 0.0
        for dz in np.concatenate([np.linspace(0.1, 3, 12), [5, 8, 10.97, 12, 14.29, 20, 40]]):
            for a in (0.05, 0.05 / 6):
                pw = achieved_power(float(dz), n, a, alternative)
                assert math.isfinite(pw) and 0 <= pw <= 1, (dz, n, a)
                ref = TTestPower().power(float(dz), n, a, alternative=alt_sm)
                if math.isfinite(ref):  # statsmodels is NaN at some large effects
                    assert pw == pytest.approx(ref, abs=1e-7)
            pw = achieved_power(float(dz), n, 0.05, alternative)
            assert pw >= prev - 1e-12  # never falls as the effect grows
            prev = pw
        assert achieved_power(10.97, n, 0.05, alternative) > 0.98
        assert achieved_power(14.29, n, 0.05, alternative) > 0.99
    assert achieved_power(math.inf, 8, 0.05, "greater") == 1.0
    assert achieved_power(-math.inf, 8, 0.05, "greater") == 0.0


def test_sample_size_and_sensitivity_invert_the_power():
    for alt in ("greater", "two-sided"):
        for dz in (0.3, 0.5, 0.8, 1.2, 3.0):
            n = participants_needed(dz, 0.8, 0.05, alt)
            assert achieved_power(dz, n, 0.05, alt) >= 0.8
            assert n == 2 or achieved_power(dz, n - 1, 0.05, alt) < 0.8
        for n in (4, 8, 20):
            d = detectable_dz(n, 0.8, 0.05, alt)
            assert achieved_power(d, n, 0.05, alt) == pytest.approx(0.8, abs=1e-9)


@pytest.mark.slow
def test_analyze_power_has_no_na_for_huge_effects(tmp_path, capsys):
    design = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (8, None, 0.1875, 2.5)))]
    recs = planted_records(
        design, participants=8, repetitions=4, base=0.2, noise_sd=0.15, subject_sd=0.02
    )
    write_dataset(tmp_path / "ds", recs)
    doc = _analyse(tmp_path / "ds", "--power")
    big = next(p for p in doc["power"] if p["condition"].endswith("L8"))
    assert isinstance(big["dz"], float | str) and big["power_observed"] == pytest.approx(
        1.0, abs=1e-9
    )
    assert main(["analyze", str(tmp_path / "ds"), "-q", "--power"]) == 0
    text = capsys.readouterr().out
    power_section = text.split("## Achieved power", 1)[1].split("##", 1)[0]
    row = next(line for line in power_section.splitlines() if "wood/linear/L8" in line)
    assert "n/a" not in row and "| 1.00 |" in row  # d_z in the tens: power 1, not n/a
