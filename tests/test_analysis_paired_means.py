"""A row's reference mean covers the participants its test pairs, and says so: with a
participant missing the level and another missing the reference, ``mean_diff`` is
``paired_mean - ref_mean`` (v1 reported the level's mean over every rater beside a reference
mean over the paired ones only, which did not add up)."""

from __future__ import annotations

import contextlib
import io
import json

import pandas as pd
import pytest

from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from experiment.cli import main

DESIGN = [PlantedMethod("wood", "linear", ((14, None, 0.238, 0.0), (8, None, 0.1875, 1.0)))]


def test_paired_means_add_up_to_the_difference(tmp_path):
    records = planted_records(DESIGN, participants=8, repetitions=3, seed=5)
    # P01 never rated L14, P02 never rated the reference pairs
    records["P01"] = [r for r in records["P01"] if r["condition"] != "wood/linear/L14"]
    records["P02"] = [r for r in records["P02"] if r["condition"] != "wood/none"]
    write_dataset(tmp_path / "ds", records)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["analyze", str(tmp_path / "ds"), "--format", "json", "-q"]) == 0
    out = json.loads(buf.getvalue())
    row = next(r for r in out["rows"] if r["condition"] == "wood/linear/L14")
    # an independent computation from the records: participant means, then the paired ones
    df = pd.DataFrame([r for recs in records.values() for r in recs])
    df = df[(df["status"] == "completed") & ~df["is_practice"].astype(bool)]
    means = df.groupby(["condition", "subject"])["rating"].mean().unstack("condition")
    level, ref = means["wood/linear/L14"], means["wood/none"]
    paired = level.notna() & ref.notna()
    assert row["raters"] == int(level.notna().sum()) == 7
    assert row["n"] == int(paired.sum()) == 6
    assert row["mean"] == pytest.approx(level.mean(), abs=1e-12)  # every rater
    assert row["paired_mean"] == pytest.approx(level[paired].mean(), abs=1e-12)
    assert row["paired_sd"] == pytest.approx(level[paired].std(ddof=1), abs=1e-12)
    assert row["ref_mean"] == pytest.approx(ref[paired].mean(), abs=1e-12)
    assert row["mean_diff"] == pytest.approx(row["paired_mean"] - row["ref_mean"], abs=1e-12)
    assert row["mean"] != pytest.approx(row["paired_mean"])  # the case the columns tell apart
