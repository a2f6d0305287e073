"""Loading datasets: bad, duplicated and torn files, settings, and degenerate data."""

from __future__ import annotations

import json
import math
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis.load import load_dataset
from analysis.summary import summarize
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from analysis.tables import provenance, render
from experiment.cli import main
from experiment.errors import InputError

DESIGN = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 1.2)))]


def _records(**kw):
    kw.setdefault("participants", 4)
    kw.setdefault("repetitions", 3)
    return planted_records(DESIGN, seed=3, **kw)


@pytest.fixture
def ds_dir(tmp_path):
    root = tmp_path / "ds"
    write_dataset(root, _records())
    return root


def _file(root, subj):
    return root / "data" / f"study-planted_subject-{subj}_session-1_data.csv"


def _errors(ds):
    return {p.path.rsplit("/", 1)[-1]: p.reason for p in ds.problems if p.severity == "error"}


def test_clean_dataset(ds_dir):
    ds = load_dataset(ds_dir)
    assert not ds.problems  # session metadata valid against session.schema.json too
    assert len(ds.sessions) == 4
    assert ds.excluded_practice == 8 and ds.excluded_skipped == 4
    assert set(ds.trials["subject"]) == {"P01", "P02", "P03", "P04"}
    assert ds.settings.alpha == 0.05 and ds.settings.source["alpha"] == "session metadata"


def test_bad_file_reported_by_name_rest_analysed(ds_dir, capsys):
    f = _file(ds_dir, "P02")
    lines = f.read_text().splitlines(keepends=True)
    cols = lines[5].split(",")
    cols[lines[0].split(",").index("rating")] = "7"  # rating out of 0..3
    lines[5] = ",".join(cols)
    f.write_text("".join(lines))
    ds = load_dataset(ds_dir)
    errs = _errors(ds)
    assert list(errs) == [f.name]
    assert "line 6" in errs[f.name] and "rating" in errs[f.name]
    assert set(ds.trials["subject"]) == {"P01", "P03", "P04"}
    assert main(["analyze", str(ds_dir), "--format", "json"]) == 0
    err = capsys.readouterr().err
    assert f.name in err and "left out" in err
    assert main(["analyze", str(ds_dir), "--strict", "-q"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_duplicates(ds_dir):
    src = _file(ds_dir, "P01")
    copy = ds_dir / "data" / "sub" / src.name
    copy.parent.mkdir()
    shutil.copy(src, copy)  # identical content elsewhere in data/
    other = _file(ds_dir, "P03")
    changed = ds_dir / "data" / "more" / other.name
    changed.parent.mkdir()
    lines = other.read_text().splitlines(keepends=True)
    lines.pop(4)  # same session, different content
    changed.write_text("".join(lines))
    ds = load_dataset(ds_dir)
    reasons = [p.reason for p in ds.problems if p.severity == "error"]
    assert any("identical to" in r for r in reasons)
    assert any("also in" in r and "'P03'" in r for r in reasons)
    assert len(ds.sessions) == 4


def test_file_name_disagreeing_with_rows(ds_dir):
    f = _file(ds_dir, "P02")
    f.rename(f.with_name(f.name.replace("P02", "P99")))
    ds = load_dataset(ds_dir)
    (reason,) = _errors(ds).values()
    assert "file name says" in reason and "'P99'" in reason


def test_torn_last_line_is_a_warning(ds_dir):
    f = _file(ds_dir, "P04")
    with open(f, "a", encoding="utf-8") as fh:
        fh.write("planted,P04,1,999,1,wood,lin")
    ds = load_dataset(ds_dir)
    assert not _errors(ds)
    assert any("torn last line" in p.reason for p in ds.problems)
    assert "P04" in set(ds.trials["subject"])


def test_not_utf8_and_empty_files(ds_dir):
    _file(ds_dir, "P01").write_bytes(b"\xff\xfe" + b"x" * 10)
    header = _file(ds_dir, "P02").read_text().splitlines()[0]
    _file(ds_dir, "P02").write_text(header + "\n")
    ds = load_dataset(ds_dir)
    assert "UTF-8" in _errors(ds)[_file(ds_dir, "P01").name]
    assert any(p.reason == "no trials" for p in ds.problems)
    assert len(ds.sessions) == 2


def test_settings_from_metadata_override_and_conflict(ds_dir):
    meta = ds_dir / "data" / "study-planted_subject-P01_session-1_session.json"
    doc = json.loads(meta.read_text())
    doc["analysis"] = {"alpha": 0.01, "correction": "fdr_bh", "equivalence_margin": 0.25}
    meta.write_text(json.dumps(doc))
    ds = load_dataset(ds_dir)
    assert ds.settings.alpha == 0.05  # 3 of 4 sessions say 0.05
    assert any("disagree on analysis.alpha" in p.reason for p in ds.problems)
    for subj in ("P02", "P03", "P04"):
        m = meta.with_name(meta.name.replace("P01", subj))
        m.write_text(json.dumps(doc))
    ds = load_dataset(ds_dir, overrides={"alpha": None, "correction": "none"})
    assert ds.settings.alpha == 0.01 and ds.settings.equivalence_margin == 0.25
    assert ds.settings.correction == "none" and ds.settings.source["correction"] == "command line"
    doc["analysis"] = {"alpha": 7}
    meta.write_text(json.dumps(doc))
    ds = load_dataset(ds_dir)
    assert any("analysis.alpha" in p.reason and "ignored" in p.reason for p in ds.problems)
    with pytest.raises(InputError):
        load_dataset(ds_dir, overrides={"alpha": 2.0})


@pytest.mark.parametrize("make", ["missing", "no_data", "file"])
def test_not_a_dataset_is_one_line_error(tmp_path, capsys, make):
    target = tmp_path / "x"
    if make == "no_data":
        target.mkdir()
    elif make == "file":
        target.write_text("hi")
    assert main(["analyze", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vibrotex: error:") and err.count("\n") == 1


def test_no_usable_file(ds_dir, capsys):
    for f in (ds_dir / "data").glob("*_data.csv"):
        f.write_text("garbage\n")
    assert main(["analyze", str(ds_dir)]) == 2
    assert "no usable session" in capsys.readouterr().err


def _degenerate_dataset(tmp_path):
    design = [
        PlantedMethod(
            "wood",
            "linear",
            (
                (16, None, 0.25, 0.0),
                (14, None, 0.238, 0.0),
                (12, None, 0.224, 0.0),
                (10, None, 0.208, 0.0),
            ),
        )
    ]
    recs = planted_records(design, participants=4, repetitions=2, seed=5)
    for subj, rows in recs.items():
        for r in rows:
            if r["is_practice"] or r["status"] != "completed":
                continue
            if r["condition"] == "wood/linear/L12" or (
                r["condition"] == "wood/linear/L10" and subj != "P01"
            ):
                r.update(rating=None, rating_label=None, rt_s=None, status="skipped")
            else:  # everyone answers "same" to everything
                r.update(rating=0, rating_label="same")
    root = tmp_path / "deg"
    write_dataset(root, recs)
    return root


@pytest.mark.slow
def test_degenerate_cases_reported_not_crashing(tmp_path, capsys):
    root = _degenerate_dataset(tmp_path)
    ds = load_dataset(root)
    res = summarize(ds)
    (m,) = res.methods
    by = {c.condition: c for c in m.conditions}
    assert "nobody rated" in by["wood/linear/L12"].note and by["wood/linear/L12"].test.n == 0
    assert by["wood/linear/L10"].test.n == 1 and "n = 1" in by["wood/linear/L10"].note
    assert "all ratings identical" in by["wood/linear/L16"].note
    assert "zero variance" in by["wood/linear/L16"].note
    assert math.isnan(by["wood/linear/L16"].test.p)
    assert "zero residual variance" in m.anova.note
    # identical ratings count as no difference; the untestable L12 stops the paper rule
    assert m.paper.condition == "wood/linear/L14" and "could not be tested" in m.paper.reason
    for fmt in ("markdown", "latex", "csv", "json"):
        text = render(fmt, res, provenance(ds), ds.problems)
        assert text
    doc = json.loads(render("json", res, provenance(ds), ds.problems))
    assert doc["rows"][0]["t"] is None
    assert main(["analyze", str(root), "--plot", str(tmp_path / "d.png"), "-q"]) == 0
    assert "n/a" in capsys.readouterr().out


def test_sessions_of_one_participant_are_pooled(tmp_path):
    """Two sessions of a participant give the same means as one session with all trials."""
    from analysis.synthetic import session_metadata
    from experiment.session.storage import Storage

    recs = _records(participants=3)
    one = tmp_path / "one"
    write_dataset(one, recs)
    two = tmp_path / "two"
    store = Storage(two)
    store.ensure_dataset(
        {
            "@context": "https://schema.org/",
            "@type": "Dataset",
            "name": "x",
            "description": "x",
            "variableMeasured": ["rating"],
        }
    )
    for subj, rows in recs.items():
        half = len(rows) // 2
        for sess, part in ((1, rows[:half]), (2, rows[half:])):
            meta = {**session_metadata("planted", subj), "session": sess}
            with store.create_session("planted", subj, sess, meta) as w:
                for i, r in enumerate(part, start=1):
                    w.append_trial({**r, "session": sess, "trial": i})
    a, b = summarize(load_dataset(one)), summarize(load_dataset(two))
    assert len(load_dataset(two).sessions) == 6
    assert [r["t"] for r in a.rows()] == pytest.approx([r["t"] for r in b.rows()], rel=1e-12)


@pytest.mark.slow
def test_format_from_out_extension(ds_dir, tmp_path):
    for ext, probe in (
        (".json", '"rows"'),
        (".tex", r"\toprule"),
        (".csv", "mean_diff"),
        (".md", "## wood"),
    ):
        out = tmp_path / f"t{ext}"
        assert main(["analyze", str(ds_dir), "--out", str(out), "-q"]) == 0
        assert probe in out.read_text()


_FUZZ_BASE: dict[str, str] = {}


def _fuzz_base(tmp_root) -> str:
    if not _FUZZ_BASE:
        root = tmp_root / "base"
        write_dataset(root, _records(participants=1, repetitions=1))
        _FUZZ_BASE["csv"] = _file(root, "P01").read_text()
    return _FUZZ_BASE["csv"]


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mutated_file_is_reported_never_a_traceback(tmp_path, data):
    """Any damage to one file gives a problem line or a clean load, never an exception."""
    import tempfile
    from pathlib import Path

    base = _fuzz_base(tmp_path)
    raw = bytearray(base.encode())
    kind = data.draw(st.sampled_from(["flip", "cut", "insert", "nul", "quote", "long"]))
    pos = data.draw(st.integers(0, len(raw) - 1))
    if kind == "flip":
        raw[pos] = data.draw(st.integers(0, 255))
    elif kind == "cut":
        raw = raw[:pos]
    elif kind == "insert":
        raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
    elif kind == "nul":
        raw[pos:pos] = b"\x00"
    elif kind == "quote":
        raw[pos:pos] = b'"'
    else:
        raw[pos:pos] = b"x" * 200_000  # over csv's default field size limit
    with tempfile.TemporaryDirectory(dir=tmp_path) as d:
        root = Path(d)
        (root / "data").mkdir()
        f = root / "data" / "study-planted_subject-P01_session-1_data.csv"
        f.write_bytes(bytes(raw))
        try:
            ds = load_dataset(root)
        except InputError as exc:  # nothing usable: one clear message
            assert "no usable session data" in str(exc)
        else:
            assert len(ds.sessions) == 1


def test_without_controls_or_without_compressed_levels(tmp_path, capsys):
    recs = _records(participants=3, repetitions=2)
    write_dataset(
        tmp_path / "noref", {k: [r for r in v if r["method"] != "none"] for k, v in recs.items()}
    )
    res = summarize(load_dataset(tmp_path / "noref"))
    assert any("no reference score" in n for n in res.notes)
    for c in res.methods[0].conditions:
        assert c.test.n == 0 and c.raters == 3 and math.isfinite(c.mean)
        assert "no reference score" in c.note
    assert res.methods[0].paper.condition is None
    write_dataset(
        tmp_path / "ctl", {k: [r for r in v if r["method"] == "none"] for k, v in recs.items()}
    )
    assert main(["analyze", str(tmp_path / "ctl"), "-q"]) == 0
    assert "No compressed condition" in capsys.readouterr().out
    assert main(["analyze", str(tmp_path / "ctl"), "-q", "--plot", str(tmp_path / "p.png")]) == 2


def test_dataset_description_checked(ds_dir):
    desc = ds_dir / "dataset_description.json"
    desc.write_text("[1, 2]")
    ds = load_dataset(ds_dir)
    assert any(p.path == str(desc) and "Psych-DS" in p.reason for p in ds.problems)
    assert len(ds.sessions) == 4  # a warning only
    desc.unlink()
    assert any("missing" in p.reason for p in load_dataset(ds_dir).problems)


def test_a_simulated_session_is_named_without_repeating_its_origin():
    """``P02 session 1 (simulated)``, not ``(simulated: simulated)`` (the wheel audit); the
    responders appear where they say more than the origin."""
    from analysis.checks import _origin_label
    from analysis.load import SessionFile

    def session(origin, *responders):
        return SessionFile("x", "s", "P02", 1, 1, 1, "0", None, None, responders, origin)

    assert _origin_label(session("simulated", "simulated")) == "P02 session 1 (simulated)"
    assert _origin_label(session("mixed", "keyboard", "simulated")) == (
        "P02 session 1 (mixed: keyboard+simulated)"
    )
    assert _origin_label(session("simulated", "script")) == "P02 session 1 (simulated: script)"
