"""``vibrotex demo``: emulator process, simulated participants, analysis, table and paths."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from experiment.demo import DemoOptions, _prepare_out, implied_levels, run
from experiment.errors import VibrotexError

DOCS_RESULTS = Path(__file__).resolve().parents[1] / "docs" / "demo-results.json"


@pytest.mark.slow
def test_demo_end_to_end(tmp_path, monkeypatch):
    """The shipped demo, 8 participants: every step, the model's implied levels equal what
    the analysis finds, and the documentation's figures are those of this run."""
    monkeypatch.setenv("VIBROTEX_CACHE", str(tmp_path / "cache"))
    out = io.StringIO()
    results = tmp_path / "demo-results.json"
    opts = DemoOptions(
        participants=8,
        out_dir=str(tmp_path / "demo"),
        time_scale=0.02,
        results_json=str(results),
        check_every_session=False,  # the first session's device check; a loaded machine
    )
    rc = run(opts, out_stream=out)
    text = out.getvalue()
    assert rc == 0, text
    for step in ("[1/4]", "[2/4]", "[3/4]", "[4/4]", "P01: completed", "P08: completed"):
        assert step in text
    assert "socket://127.0.0.1:" in text  # the emulator ran in its own process, over TCP
    assert "adjusted p of the paired t-test" in text  # the significance table
    demo = tmp_path / "demo"
    assert f"data:   {demo / 'dataset'}" in text
    assert (demo / "plots" / "dissimilarity.png").stat().st_size > 1000
    doc = json.loads((demo / "significance.json").read_text())
    assert {r["texture"] for r in doc["rows"]} == {"wood", "sandpaper"}
    assert len(list((demo / "dataset" / "data").glob("*_data.csv"))) == 8
    assert "model implies" in text
    comparison = json.loads((demo / "model-comparison.json").read_text())
    assert comparison["agree"], comparison["text"]
    # no drift: docs/demo-results.json (rendered on the documentation's demo page) is what
    # this run writes; after a change that moves the results, `make demo-results` updates it
    made = json.loads(results.read_text())
    shipped = json.loads(DOCS_RESULTS.read_text())
    assert made["markdown"] == shipped["markdown"], "docs/demo-results.json is stale"


def test_out_dir_is_reused_only_if_a_demo_made_it(tmp_path):
    d = tmp_path / "d"
    _prepare_out(d)
    (d / "dataset").mkdir()
    (d / "dataset" / "old.csv").write_text("x")
    _prepare_out(d)  # a previous demo's directory: replaced
    assert not (d / "dataset").exists()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(VibrotexError, match="not made by vibrotex demo"):
        _prepare_out(other)
    assert (other / "thesis.tex").read_text() == "precious"


def test_implied_level_rule():
    """Predicted p's adjusted with Holm, then the paper rule: L8 (0.01 -> 0.03 adjusted)
    differs, L14 (0.4) does not; a significant milder level stops the walk."""
    rows = [
        {
            "texture": "w",
            "method": "linear",
            "condition": f"w/linear/L{L}",
            "levels": L,
            "shift_db": None,
            "data_size_ratio": r,
            "predicted_p": p,
        }
        for L, r, p in [(14, 0.24, 0.4), (8, 0.19, 0.01), (4, 0.12, 0.9)]
    ]
    assert implied_levels(rows) == {("w", "linear"): "L = 14"}
    rows[0]["predicted_p"] = 0.01
    assert implied_levels(rows) == {("w", "linear"): "none acceptable"}
    rows[0]["predicted_p"] = 0.4
    rows[1]["predicted_p"] = 0.03  # Holm: 0.03 x 3 = 0.09, not significant
    assert implied_levels(rows) == {("w", "linear"): "L = 4"}


def test_participant_count_is_bounded():
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "experiment.cli", "demo", "--participants", "501"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "at most 500" in proc.stderr and "Traceback" not in proc.stderr
