"""End to end: a dataset with planted effects, written by the real storage, analysed by the CLI.

The planted acceptable levels are known by construction (analysis.synthetic); the analysis
must recover them by both rules, and every output format must carry them.
"""

from __future__ import annotations

import csv
import io
import json
import math

import pandas as pd
import pytest

from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from experiment.cli import main

Q = [16, 14, 12, 10, 8]


def _q(texture: str, method: str, effects: list[float]) -> PlantedMethod:
    return PlantedMethod(
        texture,
        method,
        tuple((L, None, math.log2(L) / 16, e) for L, e in zip(Q, effects, strict=True)),
    )


DESIGN = [
    # wood linear: L = 12 is the last level without an effect -> both rules give L = 12
    _q("wood", "linear", [0, 0, 0, 1.2, 1.4]),
    # wood threshold: b0 = 2 dB acceptable
    PlantedMethod(
        "wood",
        "threshold",
        ((None, 0.0, 0.6, 0), (None, 2.0, 0.5, 0), (None, 4.0, 0.4, 1.3), (None, 6.0, 0.3, 1.5)),
    ),
    # sandpaper linear: an effect at L = 14 and from L = 10 on -> paper and equivalence rules
    # L = 16 (never beyond L = 14, which differs); the fixed sequence from the most compressed
    # level stops at L = 12 (and says the effect is not monotone)
    _q("sandpaper", "linear", [0, 1.3, 0, 1.2, 1.5]),
    # sandpaper log: every level differs -> no acceptable level
    _q("sandpaper", "log", [1.2, 1.3, 1.4, 1.5, 1.6]),
]
PLANTED = {  # (texture, method) -> the condition by the paper, sequence and equivalence rules
    ("wood", "linear"): ("wood/linear/L12",) * 3,
    ("wood", "threshold"): ("wood/threshold/b2",) * 3,
    ("sandpaper", "linear"): (
        "sandpaper/linear/L16",
        "sandpaper/linear/L12",
        "sandpaper/linear/L16",
    ),
    ("sandpaper", "log"): (None, None, None),
}


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    root = tmp_path_factory.mktemp("planted") / "ds"
    recs = planted_records(DESIGN, participants=16, repetitions=5, seed=11)
    write_dataset(root, recs)
    return root


@pytest.fixture(scope="module")
def planted_json(planted, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "result.json"
    assert (
        main(["analyze", str(planted), "--format", "json", "--out", str(out), "-q", "--power"]) == 0
    )
    return json.loads(out.read_text())


def test_recovers_planted_acceptable_levels(planted_json):
    got = {}
    for a in planted_json["acceptable"]:
        got.setdefault((a["texture"], a["method"]), {})[a["rule"]] = a["condition"]
    for key, (paper, seq, equiv) in PLANTED.items():
        assert got[key]["paper"] == paper, key
        assert got[key]["sequence"] == seq, key
        assert got[key]["equivalence"] == equiv, key
    reasons = {
        (a["texture"], a["method"], a["rule"]): a["reason"] for a in planted_json["acceptable"]
    }
    assert "not monotone" in reasons[("sandpaper", "linear", "sequence")]
    assert "L = 14" in reasons[("sandpaper", "linear", "equivalence")]
    # the acceptable results carry the data size they imply
    acc = {(a["texture"], a["method"], a["rule"]): a for a in planted_json["acceptable"]}
    assert acc[("wood", "linear", "paper")]["data_size_ratio"] == pytest.approx(math.log2(12) / 16)
    assert acc[("wood", "linear", "paper")]["levels"] == 12


def test_json_rows_have_contract_keys_at_full_precision(planted_json):
    keys = {
        "texture",
        "method",
        "levels",
        "shift_db",
        "data_size_ratio",
        "n",
        "mean",
        "sd",
        "mean_diff",
        "t",
        "df",
        "p",
        "p_adjusted",
        "dz",
    }
    rows = planted_json["rows"]
    assert len(rows) == sum(len(m.levels) for m in DESIGN)
    for r in rows:
        assert keys <= set(r)
        assert r["n"] == 16 and r["df"] == 15
    # p_adjusted is Holm over the levels of one texture x method (recomputed here)
    fam = [r for r in rows if r["texture"] == "wood" and r["method"] == "linear"]
    ps = sorted((r["p"], i) for i, r in enumerate(fam))
    m, running, holm = len(ps), 0.0, {}
    for k, (p, i) in enumerate(ps):
        running = max(running, min(1.0, (m - k) * p))
        holm[i] = running
    for i, r in enumerate(fam):
        assert r["p_adjusted"] == pytest.approx(holm[i], rel=1e-12)
    # unrounded: a p value keeps more than 3 decimals
    assert any(len(repr(r["p"])) > 8 for r in rows)
    assert planted_json["settings"]["correction"] == "holm"
    assert planted_json["settings"]["source"]["alpha"] == "session metadata"
    assert {a["texture"] for a in planted_json["anova"]} == {"wood", "sandpaper"}
    assert len(planted_json["provenance"]["files"]) == 16
    assert planted_json["provenance"]["excluded"]["practice_trials"] == 32
    assert len(planted_json["power"]) == len(rows)


def test_practice_and_skipped_excluded(planted_json):
    refs = {r["texture"]: r for r in planted_json["references"]}
    # practice trials were all rated 3; with them the reference mean would be far higher
    assert refs["wood"]["mean"] < 1.0
    assert planted_json["provenance"]["excluded"]["skipped_trials"] == 16


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["markdown", "latex", "csv"])
def test_text_formats(planted, tmp_path, fmt, capsys):
    assert main(["analyze", str(planted), "--format", fmt, "-q"]) == 0
    text = capsys.readouterr().out
    if fmt == "markdown":
        assert "## wood: quantization" in text and "| L = 12 | 22.4 |" in text
        assert "acceptable, paper rule" in text and "L = 12 (22.4 %)" in text
        assert "*" in text and "ANOVA (omnibus)" in text and "provenance" in text
    elif fmt == "latex":
        # 3 significance tables and the pair-order table
        assert text.count(r"\begin{tabular}") == 4 and r"\toprule" in text
        assert text.count("Pair-order effect") == 1
        assert r"\bottomrule" in text and "$^{***}$" in text and r"22.4" in text
    else:
        df = pd.read_csv(io.StringIO(text), comment="#")
        assert len(df) == sum(len(m.levels) for m in DESIGN)
        row = df[df["condition"] == "wood/linear/L12"].iloc[0]
        assert bool(row["acceptable_paper"]) and row["n"] == 16
        assert {"t", "df", "p", "p_adjusted", "dz", "mark"} <= set(df.columns)


@pytest.mark.slow
def test_correction_flag_overrides_metadata(planted, capsys):
    assert (
        main(["analyze", str(planted), "--format", "json", "-q", "--correction", "bonferroni"]) == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["correction"] == "bonferroni"
    assert doc["settings"]["source"]["correction"] == "command line"
    fam = [r for r in doc["rows"] if r["texture"] == "wood" and r["method"] == "linear"]
    for r in fam:
        assert r["p_adjusted"] == pytest.approx(min(1.0, len(fam) * r["p"]), rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("ext", ["png", "svg"])
def test_plot(planted, tmp_path, ext, capsys):
    out = tmp_path / f"fig.{ext}"
    assert main(["analyze", str(planted), "--plot", str(out), "-q"]) == 0
    data = out.read_bytes()
    assert data.startswith(b"\x89PNG") if ext == "png" else b"<svg" in data[:2000]
    assert not list(tmp_path.glob(".*"))  # no temp file left behind


def test_plot_bad_extension_is_one_line_error(planted, capsys):
    assert main(["analyze", str(planted), "--plot", "fig.pdf"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "png" in err


@pytest.mark.parametrize("missing", ["out", "plot"])
def test_unwritable_output_is_refused_before_any_file_is_written(
    planted, tmp_path, capsys, missing
):
    table, fig = tmp_path / "t.md", tmp_path / "fig.png"
    gone = tmp_path / "no-such-folder" / ("t.md" if missing == "out" else "fig.png")
    args = [
        "--out",
        str(gone if missing == "out" else table),
        "--plot",
        str(gone if missing == "plot" else fig),
    ]
    assert main(["analyze", str(planted), *args, "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "folder does not exist" in err and f"--{missing}" in err
    assert list(tmp_path.iterdir()) == []  # neither output, no temp file


def test_protocol_power_cli(capsys):
    from pathlib import Path

    proto = Path(__file__).resolve().parents[1] / "protocols" / "okamoto2013-wood.yaml"
    if not proto.exists():
        pytest.skip("shipped protocol not present")
    args = ["protocol", "power", str(proto), "--dz", "0.5", "0.8", "--json"]
    assert main([*args, "--alternative", "two-sided"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in doc["rows"]] == [34, 15]  # G*Power 3, paired, alpha .05, power .8
    assert main(args) == 0  # the protocol's alternative: one-sided "greater" by default
    one = json.loads(capsys.readouterr().out)
    assert one["alternative"] == "greater" and "one-sided" in one["test"]
    from statsmodels.stats.power import TTestPower

    for r in one["rows"]:  # the smallest n reaching the power, by statsmodels' one-sided power
        tp = TTestPower()
        assert tp.power(r["dz"], r["n"], 0.05, alternative="larger") >= 0.8
        assert tp.power(r["dz"], r["n"] - 1, 0.05, alternative="larger") < 0.8
    assert [r["n"] for r in one["rows"]] == [27, 12]
    m = doc["largest_family"]
    assert m >= 2 and doc["rows"][0]["alpha_family"] == pytest.approx(0.05 / m)
    assert doc["rows"][0]["n_family"] > doc["rows"][0]["n"]
    assert main(["protocol", "power", str(proto), "--power", "1.5"]) == 2
    assert main(["protocol", "power", "/nonexistent.yaml"]) == 2


@pytest.mark.slow
def test_csv_rows_round_trip_full_precision(planted, capsys):
    assert main(["analyze", str(planted), "--format", "csv", "-q"]) == 0
    text = capsys.readouterr().out
    assert main(["analyze", str(planted), "--format", "json", "-q"]) == 0
    doc = json.loads(capsys.readouterr().out)
    body = "\n".join(line for line in text.splitlines() if not line.startswith("#"))
    rows = list(csv.DictReader(io.StringIO(body)))
    for r, j in zip(rows, doc["rows"], strict=True):
        assert float(r["p"]) == j["p"] and float(r["dz"]) == j["dz"]
