"""The fast paths of issue 14's last analysis goal against the code they stand in for.

Plain trial files (no quote, carriage return or NUL; every line as wide as the header) are
tokenised by pandas' C reader; the reference is the :mod:`csv` path that reads every other
file (forced here by switching the plainness test off): the same rows, line numbers,
errors and typed frames. The exact two-sided signed-rank p comes from the one-sided test's
null distribution (reference: a second :func:`wilcoxon_paired` call); TOST and ANOVA tails
by :mod:`scipy.special` (reference: :mod:`scipy.stats`' distributions); the d_z CIs of
every family in one call (reference: one call per family); the loader's concatenations of
whole frames, then the columns (reference: the columns of each frame, concatenated).
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

import analysis.trialfiles as trialfiles
from analysis.anova import _f_sf
from analysis.checks import completed_positions, not_completed_counts, rated_rows, session_rows
from analysis.consistency import _ROW_CHECK_COLUMNS, check_rows, flagged_sessions
from analysis.equivalence import tost_paired
from analysis.load import _KEEP, _kept_rows
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from analysis.trialfiles import read_rows, typed_frames
from analysis.ttest import (
    _wilcoxon,
    dz_confidence_intervals,
    paired_ttest,
    wilcoxon_paired,
    with_dz_cis,
)
from experiment.errors import VibrotexError
from experiment.session.records import TRIAL_COLUMNS, parse_row

DESIGN = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 1.2)))]


@pytest.fixture(scope="module")
def trial_csv(tmp_path_factory) -> str:
    root = tmp_path_factory.mktemp("plain")
    write_dataset(root, planted_records(DESIGN, seed=4, participants=1, repetitions=2))
    return next((root / "data").glob("*_data.csv")).read_text()


def _read(path, plain: bool, monkeypatch):
    """read_rows with the plainness test on, or off (every file by the csv module)."""
    with monkeypatch.context() as m:
        if not plain:
            m.setattr(trialfiles, "_plain_body", lambda *_args: None)
        try:
            r = read_rows(path)
        except VibrotexError as exc:
            return exc.message
        r.rows  # noqa: B018  (make the rows of a plain file while the switch holds)
        return r


def _same_reading(path, monkeypatch) -> trialfiles.Rows | str:
    fast, ref = _read(path, True, monkeypatch), _read(path, False, monkeypatch)
    if isinstance(ref, str):
        assert fast == ref
        return ref
    assert not isinstance(fast, str) and ref.body is None
    assert (fast.header, fast.rows, fast.lines, fast.count) == (
        ref.header,
        ref.rows,
        ref.lines,
        ref.count,
    )
    assert (fast.digest, fast.version, fast.warnings) == (ref.digest, ref.version, ref.warnings)
    got, want = typed_frames({0: fast}), typed_frames({0: ref})
    if isinstance(want[0], pd.DataFrame):
        pd.testing.assert_frame_equal(got[0], want[0])
    else:
        assert isinstance(got[0], VibrotexError) and got[0].message == want[0].message
    return fast


def _edit(text: str, kind: str) -> str:
    lines = text.splitlines(keepends=True)
    if kind == "quoted comma":  # a field that needs the csv module's quoting rule
        lines[2] = lines[2].replace(",completed,", ',"completed,x",', 1)
    elif kind == "quoted":  # the same value, quoted
        lines[2] = lines[2].replace(",completed,", ',"completed",', 1)
    elif kind == "crlf":
        lines = [ln.replace("\n", "\r\n") for ln in lines]
    elif kind == "empty line":
        lines.insert(3, "\n")
    elif kind == "short row":
        lines[2] = lines[2].rsplit(",", 1)[0] + "\n"
    elif kind == "long row":
        lines[2] = lines[2].replace("\n", ",x\n")
    elif kind == "nul":
        lines[2] = lines[2].replace("simulated", "simu\x00lated", 1)
    elif kind == "bom":
        lines[0] = "\ufeff" + lines[0]
    elif kind == "bom in a cell":  # U+FEFF opening the first data line: a character, kept
        lines[1] = "\ufeff" + lines[1]
    elif kind == "torn":
        lines[-1] = lines[-1][:10]
    elif kind == "leading blanks":  # pandas' reader looks for a blank line here: kept as text
        lines[2] = " \t " + lines[2]
    elif kind == "bad cell":
        lines[2] = lines[2].replace(",completed,", ",bogus,", 1)
    elif kind == "header only":
        lines = lines[:1]
    return "".join(lines)


PLAIN = {"as written", "bom", "torn", "bad cell", "leading blanks"}


@pytest.mark.parametrize(
    "kind",
    sorted(
        PLAIN
        | {
            "bom in a cell",
            "quoted",
            "quoted comma",
            "crlf",
            "empty line",
            "short row",
            "long row",
            "nul",
            "header only",
        }
    ),
)
def test_plain_files_read_as_the_csv_module_reads_them(trial_csv, tmp_path, monkeypatch, kind):
    path = tmp_path / "study-x_subject-P01_session-1_data.csv"
    path.write_bytes(_edit(trial_csv, kind).encode("utf-8"))
    fast = _same_reading(path, monkeypatch)
    if not isinstance(fast, str):  # the fast path is the one taken where it should be
        assert (fast.body is not None) == (kind in PLAIN), kind
    if kind == "bad cell":  # explained by the row's own line, through jsonschema
        frame = typed_frames({0: read_rows(path)})[0]
        header, *rows = csv.reader(io.StringIO(path.read_text()))
        with pytest.raises(VibrotexError) as want:
            parse_row(dict(zip(header, rows[1], strict=True)), where="line 3")
        assert isinstance(frame, VibrotexError) and frame.message == want.value.message


CELLS = st.sampled_from(
    ["", "1", " 1", "x", "a,b", 'say "hi"', "two\nlines", "cr\r", "é", "0.5"]
    + ["\ufeffx", "\x0c", "\x1a", "\u2028", "#", "\\", "\t1", "1 "]
)


@settings(
    max_examples=60,
    deadline=None,
    # monkeypatch is used through monkeypatch.context() per example (undone each time)
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_any_csv_written_file_reads_the_same_either_way(
    trial_csv, tmp_path_factory, monkeypatch, data
):
    rows = list(csv.reader(io.StringIO(trial_csv)))
    header, body = rows[0], rows[1:]
    for _ in range(data.draw(st.integers(0, 4))):
        i = data.draw(st.integers(0, len(body) - 1))
        j = data.draw(st.integers(0, len(header) - 1))
        body[i][j] = data.draw(CELLS)
    out = io.StringIO()
    csv.writer(out, lineterminator=data.draw(st.sampled_from(["\n", "\r\n"]))).writerows(
        [header, *body]
    )
    path = tmp_path_factory.mktemp("any") / "study-x_subject-P01_session-1_data.csv"
    path.write_bytes(out.getvalue().encode("utf-8"))
    _same_reading(path, monkeypatch)


def test_plain_and_csv_files_typed_together(trial_csv, tmp_path, monkeypatch):
    """A batch of plain and other files: each frame as when typed alone."""
    paths = []
    for k, kind in enumerate(["as written", "quoted", "bom", "crlf"]):
        p = tmp_path / f"study-x_subject-P0{k + 1}_session-1_data.csv"
        p.write_bytes(_edit(trial_csv.replace("P01", f"P0{k + 1}"), kind).encode("utf-8"))
        paths.append(p)
    files = {i: read_rows(p) for i, p in enumerate(paths)}
    assert [f.body is not None for f in files.values()] == [True, False, True, False]
    together = typed_frames(files)
    assert list(together) == list(files)
    for i, p in enumerate(paths):
        alone = typed_frames({0: read_rows(p)})[0]
        assert isinstance(alone, pd.DataFrame)
        pd.testing.assert_frame_equal(together[i], alone)


# -- statistics ------------------------------------------------------------------------------
scores = st.lists(st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, 3.0]), min_size=2, max_size=70)


@settings(max_examples=150, deadline=None)
@given(scores, scores, st.sampled_from(["two-sided", "greater", "less"]))
def test_two_sided_signed_rank_from_the_same_distribution(x, y, alternative):
    n = min(len(x), len(y))
    xa, ya = np.array(x[:n]), np.array(y[:n])
    got = _wilcoxon(xa, ya, alternative)
    want = (*wilcoxon_paired(xa, ya, alternative), wilcoxon_paired(xa, ya)[1])
    assert np.array_equal(got, want, equal_nan=True)
    t = paired_ttest(xa, ya, alternative=alternative)
    assert np.array_equal(
        (t.wilcoxon_w, t.wilcoxon_p, t.wilcoxon_p_two_sided), want, equal_nan=True
    )


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=2, max_size=40), st.floats(0.05, 2.0))
def test_tost_tails_are_scipy_t(d, margin):
    r = tost_paired(np.array(d), np.zeros(len(d)), margin)
    if r.note:  # zero variance: no t-test
        return
    assert r.p_lower == float(stats.t.sf(r.t_lower, r.df))
    assert r.p_upper == float(stats.t.cdf(r.t_upper, r.df))


@given(
    st.one_of(st.floats(-1, 1e4), st.sampled_from([0.0, math.inf, -math.inf, math.nan])),
    st.floats(0.0, 60.0),
    st.floats(0.0, 2000.0),
)
def test_anova_tail_is_scipy_f(f, dfn, dfd):
    want = float(stats.f.sf(f, dfn, dfd))
    assert np.array_equal(_f_sf(f, dfn, dfd), want, equal_nan=True)


def test_every_familys_dz_cis_in_one_call_equal_one_call_each():
    rng = np.random.default_rng(9)
    families = []
    for k in range(9):
        fam = []
        for i in range(2 + k % 4):
            x = rng.normal(1, 0.6, 4 + 3 * i + k)
            fam.append(paired_ttest(x, x + rng.normal(0.3, 0.4, x.size), dz_ci=False))
        families.append(fam)
    one_call = with_dz_cis([t for fam in families for t in fam])
    each = [t for fam in families for t in with_dz_cis(fam)]
    assert [(t.dz_ci_low, t.dz_ci_high) for t in one_call] == [
        (t.dz_ci_low, t.dz_ci_high) for t in each
    ]
    lo, hi = dz_confidence_intervals([t.dz for t in each], [t.n for t in each])
    assert lo.tolist() == [t.dz_ci_low for t in each] and hi.tolist() == [
        t.dz_ci_high for t in each
    ]


# -- the loader's concatenations ---------------------------------------------------------------
def _mixed_frames() -> list[pd.DataFrame]:
    """Session frames whose columns differ in dtype (a level column all empty, an attempt
    beyond int64, a rating column of floats), as the typed frames of different files."""
    recs = planted_records(DESIGN, seed=8, participants=3, repetitions=2)
    frames = [pd.DataFrame.from_records(r, columns=list(TRIAL_COLUMNS)) for r in recs.values()]
    frames[1] = frames[1].assign(levels=[None] * len(frames[1]))
    frames[2] = frames[2].assign(attempt=[10**30] * len(frames[2]))
    return frames


def test_kept_rows_equal_the_columns_of_each_frame_concatenated():
    frames = _mixed_frames()
    assert len({str(f["levels"].dtype) for f in frames}) > 1  # the case the test is about
    rng = np.random.default_rng(1)
    parts = []
    for k, f in enumerate(frames):
        pos = np.sort(rng.choice(len(f), size=len(f) // 2, replace=False))
        parts.append((f, pos, rng.random(pos.size) < 0.7, f"file{k}"))
    cols = _kept_cols()
    ref = pd.concat([f[cols] for f, _, _, _ in parts], ignore_index=True)
    offsets = np.cumsum([0] + [len(f) for f, _, _, _ in parts[:-1]])
    ref = ref.iloc[np.concatenate([p + o for (_, p, _, _), o in zip(parts, offsets, strict=True)])]
    ref = ref.reset_index(drop=True)
    ref["rated"] = np.concatenate([r for _, _, r, _ in parts])
    ref["file"] = np.repeat([n for *_, n in parts], [p.size for _, p, _, _ in parts])
    pd.testing.assert_frame_equal(_kept_rows(parts), ref)


def _kept_cols() -> list[str]:
    return [*_KEEP, "status"]


def test_row_check_columns_of_whole_frames_concatenated():
    frames = _mixed_frames()
    whole = pd.concat(frames, ignore_index=True)[_ROW_CHECK_COLUMNS]
    each = pd.concat([f[_ROW_CHECK_COLUMNS] for f in frames], ignore_index=True)
    pd.testing.assert_frame_equal(whole, each)
    # the emptied levels contradict the condition ids: that frame, and only it, is flagged
    assert flagged_sessions(dict(enumerate(frames))) == {1}
    with pytest.raises(VibrotexError, match="contradicts"):
        check_rows(frames[1])
    # a frame without a checked column: every frame flagged, as before
    short = {0: frames[0], 1: frames[1].drop(columns=["repetition"])}
    assert flagged_sessions(short) == {0, 1}


@pytest.mark.parametrize("seed", [1, 2])
def test_session_rows_equal_each_sessions_own_checks(tmp_path, seed):
    """For many sessions at once, what the per-session functions give each session."""
    from test_fast_analysis import _messy_records  # skipped, timed-out and repeated trials

    write_dataset(tmp_path, _messy_records(seed))
    files = sorted((tmp_path / "data").glob("*_data.csv"))
    frames = [f for f in typed_frames({i: read_rows(p) for i, p in enumerate(files)}).values()]
    frames += _mixed_frames()  # trial and attempt columns of other dtypes
    frames[0] = frames[0].iloc[::-1].reset_index(drop=True)  # trials out of file order
    together = pd.concat(frames, ignore_index=True)
    got = session_rows(together, [len(f) for f in frames])
    assert sum(len(g.not_completed) for g in got) > 0  # the case the test is about
    for df, g in zip(frames, got, strict=True):
        rated = rated_rows(df)
        assert np.array_equal(g.rated, rated)
        assert np.array_equal(g.picked, completed_positions(df, rated))
        assert g.not_completed == not_completed_counts(df)
        assert g.responders == set(df["responder"].unique())
        assert np.array_equal(g.practice, df["is_practice"].astype(bool).to_numpy())
