"""Issue 16, item 7: the figure a paper would print, checked on the figure object itself."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from analysis.load import load_dataset
from analysis.plots import FAMILIES, build_figure, ci_half_width, plot_study
from analysis.summary import summarize
from analysis.synthetic import PlantedMethod, paper_like_design, planted_records, write_dataset


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Two textures x linear, log and threshold (two method families per texture)."""
    root = tmp_path_factory.mktemp("plots") / "ds"
    design = paper_like_design(textures=("wood", "sandpaper"), n_conditions=12, accept_at=2)
    write_dataset(root, planted_records(design, participants=6, repetitions=2, seed=3))
    return summarize(load_dataset(root))


def _texts(ax):
    return [t.get_text() for t in ax.texts]


@pytest.mark.slow
def test_one_panel_per_texture_and_family_with_its_own_x_range(study):
    fig = build_figure(study)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    titles = sorted(ax.get_title() for ax in axes)
    assert titles == sorted(
        f"{t}: {f}" for t in ("sandpaper", "wood") for f in ("quantization", "threshold truncation")
    )
    for ax in axes:
        lo, hi = ax.get_xlim()
        family = ax.get_title().split(": ", 1)[1]
        members = dict(FAMILIES)[family]
        sizes = [
            100 * c.data_size_ratio
            for m in study.methods
            if m.texture == ax.get_title().split(":")[0] and m.method in members
            for c in m.conditions
        ]
        assert lo < min(sizes) and max(sizes) < hi
        assert (
            hi / max(sizes) < 1.5
        )  # the panel's range is its own, not shared with the other family


def test_error_bars_are_95_percent_cis_and_every_point_is_labelled(study):
    fig = build_figure(study)
    wood_q = next(ax for ax in fig.axes if ax.get_title() == "wood: quantization")
    m = next(m for m in study.methods if m.texture == "wood" and m.method == "linear")
    c = m.conditions[-1]
    half = ci_half_width(c.sd, c.raters)
    assert half == pytest.approx(stats.t.ppf(0.975, c.raters - 1) * c.sd / math.sqrt(c.raters))
    segs = [
        seg
        for coll in wood_q.collections
        if hasattr(coll, "get_segments")
        for seg in coll.get_segments()
    ]
    x = 100 * c.data_size_ratio
    spans = [abs(s[1][1] - s[0][1]) for s in segs if abs(s[0][0] - x) < 1e-9]
    assert any(span == pytest.approx(2 * half, rel=1e-9) for span in spans)
    labels = _texts(wood_q)
    for mm in study.methods:
        if mm.texture == "wood" and mm.method in ("linear", "log"):
            for cc in mm.conditions:
                assert f"L={cc.levels}" in labels
    legend = [t.get_text() for t in wood_q.get_legend().get_texts()]
    assert any(t.startswith("linear (n = 6") for t in legend)
    assert any(t.startswith("reference (n = 6)") for t in legend)


def test_reference_band_and_error_bars_are_never_clipped(study):
    fig = build_figure(study)
    refs = {r.texture: r for r in study.references}
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        ref = refs[ax.get_title().split(":")[0]]
        h = ci_half_width(ref.sd, ref.n)
        lo, hi = ax.get_ylim()
        assert lo < ref.mean - h and ref.mean + h < hi
        for m in study.methods:
            for c in m.conditions:
                e = ci_half_width(c.sd, c.raters)
                if math.isfinite(e):
                    assert lo < c.mean - e and c.mean + e < hi


@pytest.mark.parametrize("rule", ["paper", "sequence", "equivalence"])
def test_marks_follow_the_chosen_rule(study, rule):
    from dataclasses import replace

    res = replace(study, settings=replace(study.settings, rule=rule))
    fig = build_figure(res)
    assert rule in fig.get_suptitle()
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        tex, fam = ax.get_title().split(": ", 1)
        ms = [m for m in res.methods if m.texture == tex and m.method in dict(FAMILIES)[fam]]
        stars = sum(t.count("*") for t in _texts(ax))
        assert stars == sum(len(m.acceptable(rule).differs) for m in ms)
        daggers = sum(t.count("†") for t in _texts(ax))
        want = sum(len(m.acceptable(rule).equivalent) for m in ms) if rule == "equivalence" else 0
        assert daggers == want
        rings = [ln for ln in ax.lines if ln.get_markersize() == 11]
        assert len(rings) == sum(m.acceptable(rule).condition is not None for m in ms)


def test_one_participant_has_no_ci_and_says_so(tmp_path):
    design = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (8, None, 0.1875, 1.5)))]
    write_dataset(tmp_path / "ds", planted_records(design, participants=1, repetitions=3))
    res = summarize(load_dataset(tmp_path / "ds"))
    fig = build_figure(res)
    ax = next(a for a in fig.axes if a.get_visible())
    assert any("no CI" in t.get_text() for t in ax.get_legend().get_texts())
    assert "SD" not in fig.get_suptitle()
    out = plot_study(res, tmp_path / "fig.svg")
    assert out.read_text().startswith("<?xml")


def test_methods_at_the_same_size_are_drawn_apart_at_exact_data(study):
    """linear and log share data sizes (log2(L)/16): a display dodge keeps them apart while
    the plotted data stay the exact sizes."""
    fig = build_figure(study)
    fig.canvas.draw()
    ax = next(a for a in fig.axes if a.get_title() == "wood: quantization")
    data_lines = [
        ln for ln in ax.lines if ln.get_marker() in ("o", "s") and ln.get_markersize() == 4
    ]
    assert len(data_lines) == 2  # linear and log
    xs = [ln.get_xdata() for ln in data_lines]
    assert list(xs[0]) == pytest.approx(list(xs[1]), rel=1e-12)  # same data x
    px = [ln.get_transform().transform([[xs[0][0], 0.0]])[0][0] for ln in data_lines]
    assert abs(px[0] - px[1]) > 3  # ... drawn apart, in pixels
