"""The rate-quality benchmark (``benchmarks/bench_ratequality.py``): its rows against an
independent re-encoding and re-scoring, the anchors, the summary and the figure."""

from __future__ import annotations

import json

import pytest

from experiment.commands.bench import load_benchmark

pytest.importorskip("vibromaf", reason="the optional extra vibrotex[metrics]")
rq = load_benchmark("ratequality")


@pytest.fixture(scope="module")
def result() -> dict:
    return rq.run(
        quick=True, patterns=["wood/linear (mid-tread)", "wood/perceptual"], progress=False
    )


@pytest.mark.slow
def test_rows_meet_their_targets_when_re_encoded(result) -> None:
    from experiment.codec import metrics
    from experiment.codec.pipeline import CodecParams, compress
    from experiment.codec.textures import synthetic
    from experiment.session.observer import perceived_difference

    rows = result["textures"]["wood"]
    assert [r["method"] for r in rows] == ["linear (mid-tread)", "perceptual"]
    tex = synthetic("wood", 0)
    for r in rows:
        base, parameter, _, quick = rq.METHODS[r["method"]]
        assert [p[parameter] for p in r["points"]] == list(quick)
        a = r["at_target"]
        kw = dict(base, skin_limit_hz=None)
        kw[parameter] = int(a[parameter]) if parameter == "levels" else a[parameter]
        rep = compress(tex, CodecParams(**kw))
        assert rep.encoded.stats.compressed_bytes == a["compressed_bytes"]
        st = metrics.stsim(tex, rep.decoded)
        assert st == pytest.approx(a["stsim"]) and st >= rq.TARGET
        u = r["undetectable"]
        kw[parameter] = int(u[parameter]) if parameter == "levels" else u[parameter]
        assert perceived_difference(tex, compress(tex, CodecParams(**kw)).decoded) < 1.0


@pytest.mark.slow
def test_summary_table_anchors_and_figure(result) -> None:
    json.dumps(result, allow_nan=False)
    s = result["summary"]["wood"]
    best = min(r["at_target"]["ratio"] for r in result["textures"]["wood"])
    assert s["smallest_at_target"]["ratio"] == best
    md = rq.report_markdown(result)
    assert "seed paper" in md and "VC-PWQ" in md and "10-20" in md
    svg = rq.plot_svg(result)
    assert svg.startswith("<svg") and "perceptual" in svg
    assert [a["ratio_lo"] for a in result["anchors"]] == [0.10, 0.10]
