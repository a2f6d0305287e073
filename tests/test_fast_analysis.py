"""The numpy paths of the loader and the summary (issue 14) against the pandas/scipy code
they replaced (written out here as the reference, a second method each).

Each reference is the previous implementation: ``groupby("trial").tail(1)`` for the completed
rows, ``value_counts`` for the skip counts, one ``pivot_table`` per condition for the pair-order
effects, ``scipy.stats.ttest_rel`` / ``rankdata`` / ``t.sf`` for the tests, and the per-session
row checks for the dataset-wide flags. A whole load + summarize of generated studies with
skipped trials, missing control pairs and a planted order effect is checked against a load
that runs every per-session check the slow way.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

import analysis.load as load_mod
from analysis.checks import completed_rows, not_completed_counts
from analysis.consistency import check_rows, flagged_sessions
from analysis.load import load_dataset
from analysis.order import _FIRST, order_effects
from analysis.summary import summarize
from analysis.synthetic import paper_like_design, planted_records, write_dataset
from analysis.ttest import _t_p, midranks, paired_ttest, ttest_rel_1d
from experiment.errors import InputError


# -- references: the previous pandas / scipy code ---------------------------------------
def completed_rows_ref(df: pd.DataFrame) -> pd.DataFrame:
    df = df.assign(rated=df["status"].eq("completed") & df["rating"].notna())
    last = df.sort_values("rated", kind="stable").groupby("trial", sort=False).tail(1)
    return last.sort_index()


def not_completed_ref(df: pd.DataFrame) -> dict[str, int]:
    rows = df[~df["is_practice"].astype(bool) & df["status"].ne("completed")]
    return {str(k): int(v) for k, v in rows["status"].value_counts().sort_index().items()}


def per_participant_ref(rows: pd.DataFrame) -> pd.DataFrame:
    wide = rows.pivot_table(index="subject", columns="pair_order", values="rating", aggfunc="mean")
    if not all(c in wide.columns for c in _FIRST):
        return wide.iloc[0:0]
    return wide[list(_FIRST)].dropna()


def order_effects_ref(trials: pd.DataFrame, conditions: list[str]) -> list[tuple]:
    """(scope, n, mean, ci_low, ci_high, t, p) per condition and overall, by pivot tables."""
    comp = trials[~trials["is_control"].astype(bool) & trials["pair_order"].isin(_FIRST)]
    by_cond = dict(tuple(comp.groupby("condition", sort=False)))
    out, per_subject = [], []
    for cond in conditions:
        rows = by_cond.get(cond)
        wide = per_participant_ref(rows) if rows is not None else pd.DataFrame()
        if rows is None or wide.shape[0] == 0:
            out.append((cond, 0))
            continue
        r = paired_ttest(wide[_FIRST[0]].to_numpy(float), wide[_FIRST[1]].to_numpy(float))
        out.append((cond, r.n, r.mean_diff, r.ci_low, r.ci_high, r.t, r.p))
        per_subject.append((wide[_FIRST[0]] - wide[_FIRST[1]]).rename(cond))
    if not per_subject:
        return [*out, ("overall", 0)]
    overall = pd.concat(per_subject, axis=1).mean(axis=1, skipna=True).dropna()
    r = paired_ttest(overall.to_numpy(float), np.zeros(overall.size))
    out.append(("overall", r.n, r.mean_diff, r.ci_low, r.ci_high, r.t, r.p))
    return out


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _order_effects_as_pivot_tables(trials: pd.DataFrame, conditions: list[str]) -> tuple:
    """order_effects of ``trials``, checked against :func:`order_effects_ref` bit for bit."""
    got = order_effects(trials, conditions)
    want = order_effects_ref(trials, conditions)
    assert [e.scope for e in got] == [w[0] for w in want]
    for e, w in zip(got, want, strict=True):
        assert e.n == w[1], e.scope
        if e.n:
            got_figures = (e.mean, e.ci_low, e.ci_high, e.t, e.p)
            assert all(_same(a, b) for a, b in zip(got_figures, w[2:], strict=True)), e.scope
    return got


def _by_level(trials: pd.DataFrame) -> list[str]:
    """The conditions of generated trials, finest level first."""
    return sorted(set(trials["condition"]), key=lambda c: int(c.split("L")[1]))[::-1]


# -- generated studies -------------------------------------------------------------------
def _messy_records(seed: int) -> dict[str, list[dict]]:
    """A planted study with skipped and timed-out presentations (some completed later),
    a participant without one texture's control pairs, and an order effect."""
    design = paper_like_design(n_conditions=5, accept_at=2)
    recs = planted_records(design, participants=7, repetitions=3, seed=seed, order_effect=0.5)
    rng = random.Random(seed)
    for subj, rs in recs.items():
        extra = []
        for r in rs:
            if not r["is_practice"] and r["status"] == "completed" and rng.random() < 0.06:
                again = dict(r)
                r.update(status=rng.choice(["skipped", "timeout"]), rating=None)
                r.update(rating_label=None, rt_s=None)
                if rng.random() < 0.5:  # presented again later, completed
                    again.update(attempt=2)
                    extra.append(again)
        rs.extend(extra)
        if subj == "P03":
            rs[:] = [r for r in rs if not (r["is_control"] and r["texture"] == "wood")]
    return recs


@pytest.fixture(scope="module", params=[1, 2])
def messy_dataset(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"messy{request.param}")
    write_dataset(root, _messy_records(request.param))
    return root


def test_completed_rows_and_skip_counts_equal_pandas(messy_dataset):
    from analysis.trialfiles import read_rows, typed_frames

    files = sorted((messy_dataset / "data").glob("*_data.csv"))
    typed = typed_frames({i: read_rows(p) for i, p in enumerate(files)})
    skipped = 0
    for df in typed.values():
        assert isinstance(df, pd.DataFrame)
        got, want = completed_rows(df), completed_rows_ref(df)
        pd.testing.assert_frame_equal(got, want)
        assert not_completed_counts(df) == not_completed_ref(df)
        skipped += sum(not_completed_ref(df).values())
    assert skipped > 0  # the study exercises the skipped presentations


def test_order_effects_equal_per_condition_pivot_tables(messy_dataset):
    ds = load_dataset(messy_dataset, include_simulated=True)
    conds = sorted(set(ds.trials.loc[~ds.trials["is_control"], "condition"])) + ["wood/none/x"]
    got = _order_effects_as_pivot_tables(ds.trials, conds)
    assert got[-1].scope == "overall" and got[-1].n == 7


def test_load_and_summary_equal_the_per_session_checks(messy_dataset, monkeypatch):
    """Every session through check_rows (the previous path) gives the same result."""
    fast = load_dataset(messy_dataset, include_simulated=True)
    monkeypatch.setattr(load_mod, "flagged_sessions", lambda frames, *_: set(frames))
    slow = load_dataset(messy_dataset, include_simulated=True)
    pd.testing.assert_frame_equal(fast.trials, slow.trials)
    pd.testing.assert_frame_equal(fast.conditions, slow.conditions)
    assert fast.sessions == slow.sessions and fast.problems == slow.problems
    assert fast.notes == slow.notes and any("not completed" in n for n in fast.notes)
    assert repr(summarize(fast)) == repr(summarize(slow))


# -- the dataset-wide row checks flag every session check_rows rejects -------------------
def _frame(seed: int) -> pd.DataFrame:
    recs = planted_records(
        paper_like_design(textures=("wood",), n_conditions=3), participants=1, seed=seed
    )
    return pd.DataFrame.from_records(recs["P01"])


DAMAGE = {
    "condition": lambda df, i: df.assign(
        condition=df["condition"].where(df.index != i, "wood/linear/L99")
    ),
    "control": lambda df, i: df.assign(is_control=df["is_control"] | (df.index == i)),
    "duplicate": lambda df, i: pd.concat(
        [df, df.iloc[[i]].assign(trial=len(df) + 1)], ignore_index=True
    ),
    "none": lambda df, i: df,
}


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.sampled_from(sorted(DAMAGE)), st.integers(0, 10**6)), min_size=1, max_size=5
    )
)
def test_flagged_sessions_cover_every_rejected_session(damage):
    frames = {}
    for k, (how, where) in enumerate(damage):
        df = _frame(k % 2)
        frames[k] = DAMAGE[how](df, where % len(df))
    rejected = set()
    for k, df in frames.items():
        try:
            check_rows(df)
        except InputError:
            rejected.add(k)
    flagged = flagged_sessions(frames)
    assert rejected <= flagged
    # a damaged completed non-practice row is always rejected, and nothing clean is flagged
    assert flagged <= {k for k, (how, _) in enumerate(damage) if how != "none"}


# -- scipy's arithmetic without its dispatch ---------------------------------------------
values = st.lists(
    st.one_of(st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0]), st.floats(-1e3, 1e3, width=32)),
    min_size=2,
    max_size=40,
)


@settings(max_examples=300, deadline=None)
@given(values, values, st.sampled_from(["two-sided", "greater", "less"]))
def test_ttest_rel_1d_is_scipys_ttest_rel(x, y, alternative):
    n = min(len(x), len(y))
    xa, ya = np.array(x[:n]), np.array(y[:n])
    d = xa - ya
    if np.ptp(d) <= 1e-12 * max(1.0, float(np.max(np.abs(d)))):
        return  # paired_ttest handles zero variance before the t-test
    want = stats.ttest_rel(xa, ya, alternative=alternative)
    assert ttest_rel_1d(d, alternative) == (float(want.statistic), float(want.pvalue))


@settings(max_examples=300, deadline=None)
@given(values)
def test_midranks_are_rankdata(x):
    a = np.abs(np.array(x))
    assert np.array_equal(midranks(a), stats.rankdata(a))


@given(
    st.one_of(st.floats(-50, 50), st.sampled_from([math.inf, -math.inf, 0.0])),
    st.integers(1, 200),
)
def test_t_tails_are_scipy_t(t, df):
    assert _t_p(t, df, "greater") == float(stats.t.sf(t, df))
    assert _t_p(t, df, "less") == float(stats.t.cdf(t, df))
    assert _t_p(t, df, "two-sided") == float(min(1.0, 2.0 * stats.t.sf(abs(t), df)))


def _random_trials(rng: np.random.Generator, n_cond: int, n_subj: int) -> pd.DataFrame:
    """Rated trials of ``n_cond`` conditions and ``n_subj`` participants, each order met 0-3
    times (0: some participants meet one order only, or none), rows shuffled."""
    reps = rng.integers(0, 4, size=(n_cond, n_subj, 2))
    cond, subj, order = np.nonzero(reps)
    times = reps[cond, subj, order]
    cond, subj, order = (np.repeat(a, times) for a in (cond, subj, order))
    frame = pd.DataFrame(
        {
            "subject": [f"P{s:02d}" for s in subj],
            "condition": [f"t/linear/L{c + 2}" for c in cond],
            "texture": "t",
            "method": "linear",
            "pair_order": np.asarray(_FIRST, dtype=object)[order],
            "rating": rng.integers(0, 4, size=cond.size).astype(float),
            "is_control": False,
        }
    )
    return frame.iloc[rng.permutation(len(frame))]


@st.composite
def _rated_trials(draw) -> pd.DataFrame:
    """:func:`_random_trials` of up to 30 conditions (past the 8 terms where NumPy's
    pairwise sums start) and 9 participants: the sizes drawn by hypothesis, the rows from a
    generator it seeds."""
    n_cond, n_subj = draw(st.integers(1, 30)), draw(st.integers(1, 9))
    return _random_trials(np.random.default_rng(draw(st.integers(0, 2**32 - 1))), n_cond, n_subj)


def test_order_effects_of_one_participant_over_many_conditions():
    """A single participant's average over many conditions: pandas adds the row left to
    right, where NumPy's sum of one contiguous row would add pairwise (other last bits)."""
    rng = np.random.default_rng(2013)
    for _ in range(12):
        trials = _random_trials(rng, int(rng.integers(12, 31)), 1)
        _order_effects_as_pivot_tables(trials, _by_level(trials))


@settings(max_examples=25, deadline=None)
@given(_rated_trials(), st.sampled_from(["whole", "whole", "halves", "no subject"]))
def test_order_effects_by_counting_equal_the_pivot_tables(trials, kind):
    """The counted means of whole-number ratings (and the grouped means of others) and the
    participants' averages over conditions give the pivot tables' figures bit for bit."""
    if kind == "halves":  # not whole numbers: the grouped means' path
        trials = trials.assign(rating=trials["rating"] + 0.5)
    elif kind == "no subject" and len(trials) > 1:  # a row left out by both paths
        trials = trials.copy()
        trials.iloc[0, trials.columns.get_loc("subject")] = None
    if not trials.empty:
        _order_effects_as_pivot_tables(trials, _by_level(trials))
