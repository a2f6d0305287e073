"""What the printed tables say where the numbers run out: a rule that stopped at a level it
could not test says "none (untested)" rather than the "none" of every level differing (v1
printed "none" for both, and for a single participant every family read "none" with no
word why); the ANOVA's Greenhouse-Geisser correction gives its epsilon and "p =" (v1:
"GG p 0.046"); an exact zero is not printed "-0.00"; a test that does not exist has no df."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import pytest

from analysis.acceptable import LevelEvidence, apply_rules
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from analysis.tables import _acc_cell, _num
from experiment.cli import main

DESIGN = [
    PlantedMethod(
        "wood", "linear", ((16, None, 0.25, 0.0), (14, None, 0.238, 0.0), (8, None, 0.1875, 1.5))
    )
]


def _evidence(p_adjusted: float, p: float = math.nan) -> list[LevelEvidence]:
    return [LevelEvidence("w/linear/L14", "L = 14", 14, None, 0.238, p_adjusted, p_adjusted, p=p)]


@pytest.mark.parametrize("rule", ["paper", "sequence", "equivalence"])
def test_an_untested_level_is_not_read_as_a_difference(rule):
    untested = apply_rules("w", "linear", _evidence(math.nan), 0.05)[rule]
    differs = apply_rules("w", "linear", _evidence(1e-6, 1e-6), 0.05)[rule]
    assert untested.condition is None and untested.untested
    assert _acc_cell(untested) == "none (untested)"
    assert not differs.untested and _acc_cell(differs) == "none"
    assert untested.as_dict()["untested"] is True  # the JSON says it too


def _markdown(tmp_path, participants: int) -> tuple[str, dict]:
    records = planted_records(DESIGN, participants=participants, repetitions=3, seed=3)
    write_dataset(tmp_path / f"ds{participants}", records)
    out = {}
    for fmt in ("markdown", "json"):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            argv = ["analyze", str(tmp_path / f"ds{participants}"), "--format", fmt, "-q"]
            assert main(argv) == 0
        out[fmt] = buf.getvalue()
    return out["markdown"], json.loads(out["json"])


def test_one_participant_reads_untested_everywhere(tmp_path):
    text, doc = _markdown(tmp_path, 1)
    assert all(a["untested"] and a["condition"] is None for a in doc["acceptable"])
    assert "none (untested)" in text
    assert "| none |" not in text.replace("none (untested)", "")


def test_the_anova_cell_names_the_correction(tmp_path):
    text, doc = _markdown(tmp_path, 8)
    (anova,) = doc["anova"]
    eps = f"{anova['gg_epsilon']:.2f}"
    assert f"; GG ε = {eps}, p " in text
    assert "GG p " not in text


@pytest.mark.parametrize(
    ("x", "shown"), [(-4.6e-18, "0.00"), (-0.004, "0.00"), (-0.005001, "-0.01"), (0.0, "0.00")]
)
def test_no_negative_zero(x, shown):
    assert _num(x) == shown


def test_the_table_and_the_figure_mark_the_same_levels_equivalent(tmp_path):
    """The analyst audit: under the equivalence rule L = 14 read "0.122 †" in the table and
    had no † in the figure (the rule's walk had stopped at L = 16)."""
    from analysis.load import load_dataset
    from analysis.plots import build_figure
    from analysis.summary import summarize

    # L16 no effect but noisy, L14 no effect, L8 a large effect
    records = planted_records(DESIGN, participants=10, repetitions=4, seed=11)
    write_dataset(tmp_path / "ds", records)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        argv = ["analyze", str(tmp_path / "ds"), "--format", "csv", "-q", "--rule", "equivalence"]
        assert main(argv) == 0
    body = [ln for ln in buf.getvalue().splitlines() if not ln.startswith("#")]
    rows = list(csv.DictReader(body))
    in_table = sum(r["equivalent"].lower() == "true" for r in rows)
    assert in_table >= 1  # the case in question: some level is shown equivalent

    ds = load_dataset(tmp_path / "ds", overrides={"rule": "equivalence"})
    res = summarize(ds)
    fig = build_figure(res)
    in_figure = sum(t.get_text().count("†") for ax in fig.axes for t in ax.texts)
    assert in_figure == in_table
