"""The observer calibrated to the paper's pattern, and consistent with the analysis (issue 16, 5).

The paper's pattern (Okamoto & Yamada 2013; REFERENCES.md): wood, linear L = 14 not
significant, L <= 12 significant; wood truncation significant from b0 = 4 dB; sandpaper
significant at 18.8 % (L = 8) and below. The default observer must imply the acceptable
levels that pattern gives by the paper rule, with every target level decided as the paper did
more often than not by simulated studies (an independent simulation of the sessions), and
real sessions through the runner, storage and analysis must find the implied levels.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from experiment.session import calibration as cal
from experiment.session.detection import Design, implied_level, simulate_family
from experiment.session.observer import ObserverParams, felt, rating_model

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def rows() -> list[dict]:
    return cal.target_probabilities(ObserverParams())


def test_the_defaults_imply_the_papers_acceptable_levels(rows):
    implied = cal._implied(rows)
    assert (
        implied
        == cal.paper_implied()
        == {
            "wood linear": "L = 14",
            "wood threshold": "b0 = 2 dB",
            "sandpaper linear": "L = 10",
        }
    )
    for r in rows:  # every level, not only the acceptable one, decided as the paper did
        assert (r["predicted_p_adjusted"] < 0.05) == r["paper_significant"], r


def test_the_fit_keeps_levels_off_the_knife_edge_as_far_as_the_model_allows(rows):
    """Each target level is decided as in the paper with probability >= 0.8 (noncentral t);
    the closest calls are named in the docs: wood L = 14 (0.81) and wood b0 = 4 dB."""
    worst = min(r["agreement"] for r in rows)
    assert worst >= 0.8
    close = {(r["texture"], r["level"]) for r in rows if r["agreement"] < 0.9}
    assert close <= {
        ("wood", "L = 14"),
        ("wood", "b0 = 2 dB"),
        ("wood", "b0 = 4 dB"),
        ("sandpaper", "L = 8"),
    }
    # the limit is the data: the mildest significant level's D over the most different
    # non-significant one's is only about 1.3
    d_sig = min(r["D"] for r in rows if r["paper_significant"])
    d_ns = max(r["D"] for r in rows if not r["paper_significant"])
    assert 1.2 < d_sig / d_ns < 1.45


def test_simulated_studies_reproduce_the_implied_levels():
    """P(the analysis's paper rule finds the implied level) in 4000 simulated studies."""
    p = ObserverParams()
    model = rating_model(p)
    for case in cal.cases():
        s = [felt(d, p) for d in cal.differences(case, p)]
        index, _, _ = implied_level(s, model, cal.PAPER_DESIGN)
        _, outcome = simulate_family(s, model, cal.PAPER_DESIGN, replicates=4000, seed=9)
        assert outcome[index] > 0.75, (case.target, outcome)


@pytest.mark.slow
def test_the_defaults_are_the_fit():
    """``python -m experiment.session.calibration --fit`` gives the shipped observer."""
    p = ObserverParams()
    for name, value in (
        ("threshold_offset_db", 12.25),
        ("d0_jnd", 4.75),
        ("transducer_exponent", 5),
    ):
        assert any(v == pytest.approx(value) for v in cal.FIT_GRID[name]), name
    best, _ = cal.fit(p)
    assert (best.threshold_offset_db, best.d0_jnd, best.transducer_exponent) == pytest.approx(
        (p.threshold_offset_db, p.d0_jnd, p.transducer_exponent)
    )


def test_the_pattern_rewards_a_steeper_transducer(rows):
    """Why gamma is chosen, not fitted: a steeper observer scores higher on the same criterion."""
    steeper = cal.target_probabilities(replace(ObserverParams(), **cal.STEEPER))
    assert cal._implied(steeper) == cal.paper_implied()
    assert min(r["agreement"] for r in steeper) > min(r["agreement"] for r in rows) + 0.03


@pytest.mark.slow
def test_sensitivity_report():
    doc = cal.report()
    assert doc["implied"] == cal.paper_implied()
    moves = {(s["parameter"], s["value"]) for s in doc["sensitivity"]}
    assert ("participants", 12) in moves and len(moves) >= 25
    text = cal.report_markdown(doc)
    assert "| wood | linear | L = 14 | n.s. |" in text
    # one parameter moved by a little keeps the pattern; a 3 dB shift of the anchor does not
    small = [s for s in doc["sensitivity"] if s["parameter"] == "d0_jnd"]
    assert any(s["implied"] == cal.paper_implied() for s in small)
    # no drift: the documentation's sensitivity table (make observer-calibration) is this one
    shipped = json.loads((DOCS / "observer-calibration.json").read_text(encoding="utf-8"))
    assert cal.sensitivity_markdown(shipped["sensitivity"], shipped["paper"]) == (
        cal.sensitivity_markdown(doc["sensitivity"], doc["paper"])
    ), "docs/observer-calibration.json is stale: make observer-calibration"
    assert cal.levels_markdown(shipped["levels"]) == cal.levels_markdown(doc["levels"])


def _write_protocol(path, levels):
    path.write_text(
        "format: vibrotex-protocol/1\n"
        "study: {name: calib, version: '1'}\n"
        "display: {url: 'loop://', refresh_hz: 3000.0, contactor_diameter_mm: 11.6,"
        " velocity_mm_s: 50.0, velocity_range_mm_s: null}\n"
        "textures:\n  - {id: wood, synthetic: wood, seed: 1}\n"
        "codec: {quantizer: paper, entropy: huffman, skin_limit_hz: null,"
        " curve: fingertip-default}\n"
        f"conditions:\n  linear: {{levels: {list(levels)}}}\n"
        "controls: {per_texture: 8}\n"
        "design: {repetitions: 4, blocks: repetition, break_s: 0, no_repeat: true,"
        " practice_trials: 0}\n"
        "presentation: {mode: sequential, stimulus_s: 0.05, isi_s: 0.0, iti_s: 0.0,"
        " expected_response_s: 0.1}\n"
        "rating:\n  points:\n"
        "    - {value: 0, label: same, key: '1'}\n"
        "    - {value: 1, label: probably same, key: '2'}\n"
        "    - {value: 2, label: probably different, key: '3'}\n"
        "    - {value: 3, label: different, key: '4'}\n"
        "randomisation: {seed: 2013}\n"
        "analysis: {alpha: 0.05, correction: holm, equivalence_margin: 0.5}\n",
        encoding="utf-8",
    )


@pytest.mark.slow
def test_sessions_through_the_runner_find_the_models_level_for_wood(tmp_path, monkeypatch):
    """8 simulated participants of the paper's wood linear study (4 repetitions, 8 control
    pairs) on loop://, the real storage and the analysis: the model's level is found."""
    from scipy import stats

    from analysis.acceptable import LevelEvidence, paper_rule
    from analysis.load import load_dataset
    from analysis.multicomp import adjust
    from analysis.summary import summarize
    from experiment.demo import model_expectations
    from experiment.protocol.model import load_protocol
    from experiment.session.orchestrate import RunOptions, run_protocol

    monkeypatch.setenv("VIBROTEX_CACHE", str(tmp_path / "cache"))
    proto = tmp_path / "calib.yaml"
    _write_protocol(proto, [14, 12, 10, 8])
    data = tmp_path / "data"
    for i in range(1, 9):
        opts = RunOptions(
            protocol=str(proto),
            participant=f"P{i:02d}",
            session=1,
            device="loop://",
            responses="simulated",
            data_dir=str(data),
            time_scale=0.01,
            device_check=False,
            verbose=False,
        )
        assert run_protocol(opts, out=__import__("io").StringIO()).status == "completed"
    design = Design.from_protocol(load_protocol(proto), 8)
    assert (design.repetitions, design.controls) == (4, 8)
    model = model_expectations(proto, participants=8, design=design)
    from experiment.demo import implied_levels

    implied = implied_levels(model)[("wood", "linear")]
    assert implied == "L = 14"
    result = summarize(load_dataset(data))
    (method,) = [m for m in result.methods if m.method == "linear"]
    conds = list(method.conditions)
    p = [float(stats.t.sf(c.test.t, c.test.df)) for c in conds]  # one-sided, from t and df
    ev = [
        LevelEvidence(c.condition, c.label, c.levels, c.shift_db, c.data_size_ratio, pa, 1.0)
        for c, pa in zip(conds, adjust(p, "holm"), strict=True)
    ]
    assert paper_rule("wood", "linear", ev, 0.05).label == implied
    assert np.isfinite([c.test.t for c in conds]).all()


def test_design_from_the_shipped_protocols():
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols

    d = Design.from_protocol(load_protocol(shipped_protocols()["okamoto2013-wood"]), 8)
    assert replace(d, participants=8) == cal.PAPER_DESIGN
    demo = Design.from_protocol(load_protocol(shipped_protocols()["demo"]), 8)
    assert (demo.repetitions, demo.controls) == (3, 4)
