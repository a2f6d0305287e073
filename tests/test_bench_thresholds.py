"""The threshold accuracy benchmark (``benchmarks/bench_thresholds.py``, issue 12 item 7).

Its summary statistics against their closed forms, its shortcut (a track of N trials is the
first N trials of a longer one) against separate tracks, a small run's shape and convergence,
and the committed result (``docs/benchmarks/thresholds.json``, written by ``make bench``)
against itself and against the README, which states the trials each procedure needs.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from experiment.commands.bench import load_benchmark

REPO = Path(__file__).resolve().parents[1]
RESULT = REPO / "docs" / "benchmarks" / "thresholds.json"
bench = load_benchmark("thresholds")


def test_summary_statistics_in_closed_form() -> None:
    s = bench._summary([1.0, -1.0, 3.0, -2.5])
    assert s["bias_db"] == pytest.approx(0.125)
    assert s["rms_db"] == pytest.approx(math.sqrt((1 + 1 + 9 + 6.25) / 4))
    assert s["within_2db"] == pytest.approx(0.5) and s["tracks"] == 4
    assert s["p90_abs_db"] == pytest.approx(float(np.percentile([1, 1, 3, 2.5], 90)))


@pytest.mark.parametrize("method", ["questplus", "staircase"])
def test_a_short_track_is_the_start_of_a_long_one(method: str) -> None:
    """The benchmark runs each track once to its longest length and reads the estimate after
    N trials; that is what a track stopped at N trials gives, for both procedures."""
    from experiment.protocol.model import load_protocol
    from experiment.psychophysics.observer import DetectionObserver

    proto = load_protocol(REPO / "protocols" / "thresholds.yaml")
    proc, specs = bench._tracks(proto, method)
    spec = specs[250.0]
    obs = DetectionObserver("S07", bench.SEED, lambda f: spec.prior_db + 2.0)
    long = bench._run_track(proc, spec, obs, 30, (12, 30))
    short = bench._run_track(proc, spec, obs, 12, (12,))
    assert long[12] == pytest.approx(short[12], abs=1e-12)
    assert long[30] != long[12]


@pytest.mark.slow
def test_a_small_run_has_its_shape_and_converges(monkeypatch) -> None:
    monkeypatch.setattr(bench, "PARTICIPANTS_QUICK", 4)
    monkeypatch.setattr(bench, "TRIALS_QUICK", (10, 40))
    r = bench.run(True, progress=False)
    rows = {(x["method"], x["trials"]): x for x in r["results"]}
    assert set(rows) == {(m, n) for m in ("questplus", "staircase") for n in (10, 40)}
    assert all(x["tracks"] == 4 * 8 for x in rows.values())  # 8 frequencies, 20 Hz to 1 kHz
    q10, q40 = rows["questplus", 10], rows["questplus", 40]
    assert q40["rms_db"] < q10["rms_db"] and abs(q40["bias_db"]) < 1.5
    assert rows["staircase", 40]["rms_db"] < rows["staircase", 10]["rms_db"]
    for m, n in r["trials_for_target"].items():
        ok = [x["trials"] for x in r["results"] if x["method"] == m and x["rms_db"] <= 2.0]
        assert n == (min(ok) if ok else None)
    text = bench.report_markdown(json.loads(json.dumps(r)))
    assert "QUEST+ (posterior mean)" in text and "staircase (ML fit)" in text


def _committed() -> dict:
    if not RESULT.is_file():
        pytest.skip("docs/benchmarks/thresholds.json is not in this checkout (run make bench)")
    return json.loads(RESULT.read_text(encoding="utf-8"))


def test_the_committed_result_is_a_full_run_consistent_with_itself() -> None:
    r = _committed()
    s = r["settings"]
    assert not r["quick"] and s["participants"] == 50 and s["target_rms_db"] == 2.0
    n_tracks = s["participants"] * len(s["frequencies_hz"])
    for m in ("questplus", "staircase"):
        mine = sorted((x for x in r["results"] if x["method"] == m), key=lambda x: x["trials"])
        assert [x["trials"] for x in mine] == s["trials"]
        assert all(x["tracks"] == n_tracks for x in mine)
        assert all(abs(x["bias_db"]) <= x["rms_db"] for x in mine)  # |mean| <= RMS
        ok = [x["trials"] for x in mine if x["rms_db"] <= s["target_rms_db"]]
        assert r["trials_for_target"][m] == (min(ok) if ok else None)


def test_the_readme_states_the_trials_the_benchmark_measured() -> None:
    r = _committed()
    text = " ".join((REPO / "README.md").read_text(encoding="utf-8").split())
    m = re.search(
        r"QUEST\+ needs (\d+) trials per frequency for an RMS error within ±(\d+) dB, "
        r"the staircase (\d+)",
        text,
    )
    assert m, "the README's sentence on the threshold benchmark"
    need = r["trials_for_target"]
    assert int(m.group(1)) == need["questplus"] and int(m.group(3)) == need["staircase"]
    assert float(m.group(2)) == r["settings"]["target_rms_db"]
    assert f"QUEST+ needs {need['questplus']} trials per frequency" in bench.report_markdown(r)
