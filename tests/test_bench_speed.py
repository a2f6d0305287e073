"""The speed benchmark (issue 14): its baseline does the same work, its ratios and verdicts.

No timing thresholds: the plain-script baseline is checked to compute the t-tests vibrotex
computes, the ratio helpers against closed forms, and the report against a made-up result.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from analysis.load import load_dataset
from analysis.summary import summarize
from experiment.commands.bench import benchmark_module, load_benchmark

speed = load_benchmark("speed")
run_all = benchmark_module("run_all")
bench_analysis = load_benchmark("analysis")


def test_registered_in_run_all():
    assert "speed" in run_all.discover()


def test_plain_script_computes_the_same_t_tests(tmp_path):
    root = tmp_path / "ds"
    bench_analysis.write_study(root, 5, 2)
    proc = subprocess.run(
        [sys.executable, "-c", speed.PLAIN_SCRIPT, str(root)],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    plain = json.loads(proc.stdout)
    res = summarize(load_dataset(root))
    ours = {c.condition: (c.test.t, c.test.p) for m in res.methods for c in m.conditions}
    assert set(plain) == set(ours)
    for cond, (t, p) in ours.items():
        assert plain[cond] == pytest.approx([t, p], rel=1e-9, abs=1e-12), cond


def test_round_ratio_is_the_median_of_per_round_ratios():
    samples = {"a": [2.0, 9.0, 3.0], "b": [1.0, 3.0, 1.0]}
    assert speed.round_ratio(samples, "a", "b") == 3.0  # ratios 2, 3, 3
    assert speed.round_ratio({"a": [1.0], "b": [0.0]}, "a", "b") is None


def test_process_rounds_and_failures():
    times = speed.process_rounds({"ok": [sys.executable, "-c", "pass"]}, 2, warmup=0)
    assert len(times["ok"]) == 2 and all(t > 0 for t in times["ok"])
    with pytest.raises(RuntimeError, match="exited 3"):
        speed.process_rounds({"bad": [sys.executable, "-c", "raise SystemExit(3)"]}, 1)


def test_goals_and_report():
    goals = [
        speed._goal("prepare_cold_vs_dct", 4.0, "wood: cold prepare", "19 stimuli"),
        speed._goal("load_summarize_s", 1.2, "load + summarize", "1 s"),
        speed._goal("help_vs_import_numpy", None, "vibrotex --help", "numpy"),
    ]
    assert [g["met"] for g in goals] == [True, False, False]
    result = {
        "rounds": 3,
        "vibrotex_command": "vibrotex",
        "goals": goals,
        "stimuli": [
            {
                "protocol": "wood",
                "stimuli": 19,
                "bare_dct_idct_s": 0.01,
                "cold_s": 0.04,
                "warm_s": 0.005,
                "cold_vs_dct": 4.0,
                "warm_vs_dct": 0.5,
            }
        ],
        "analysis": {
            "trial_rows": 18990,
            "files": 30,
            "read_csv_s": 0.1,
            "load_summarize_s": 1.2,
            "load_summarize_vs_read_csv": 12.0,
            "plain_script_s": 2.0,
            "analyze_s": 2.5,
        },
        "startup": {"import_numpy": 0.1, "help": 0.08, "validate": 0.15},
    }
    text = speed.report_markdown(result)
    assert "1 of 3 goals met" in text
    assert "4.00 x" in text and "1.20 s" in text and "n/a" in text and "**not met**" in text
    assert set(speed.GOALS) == {
        "prepare_cold_vs_dct",
        "prepare_warm_vs_dct",
        "load_summarize_s",
        "analyze_vs_plain_script",
        "help_vs_import_numpy",
        "validate_vs_import_numpy",
    }
    assert all(math.isfinite(v) and v > 0 for v in speed.GOALS.values())


def test_cases_pick_parts_and_a_partial_report(capsys):
    assert speed._parts(None) == speed.PARTS
    assert speed._parts("analysis") == ("analysis",)
    assert speed._parts("st*") == ("startup", "stimuli")
    with pytest.raises(ValueError, match="the parts are"):
        speed._parts("analysis,nothing")
    with pytest.raises(SystemExit) as exc:  # a usage error: one line, exit 2
        speed.main(["--cases", "nothing"])
    assert exc.value.code == 2
    assert "--cases 'nothing': the parts are startup, stimuli, analysis" in capsys.readouterr().err
    goals = [speed._goal("load_summarize_s", 0.8, "load + summarize", "1 s")]
    analysis = {
        "read_csv_s": 0.1,
        "load_summarize_s": 0.8,
        "load_summarize_min_s": 0.7,
        "plain_script_s": 2.0,
        "analyze_s": 2.5,
    }
    result = {"rounds": 3, "goals": goals, "stimuli": [], "analysis": analysis, "startup": None}
    text = speed.report_markdown(result)
    assert "1 of 1 goals met" in text and "load + summarize 0.8 s (best 0.7 s)" in text
