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
        # as the tables mark it: every level whose adjusted equivalence p is below alpha, under
        # any rule (v1 drew the equivalence rule's run only, beside a table that marked more)
        alpha = res.settings.alpha
        want = sum(c.p_equivalence_adjusted < alpha for m in ms for c in m.conditions)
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


# --- the audit of the figure (colours, marks, legend, provenance, print size) ---------------


def _drawn(fig):
    """``fig`` drawn on an Agg canvas; returns its renderer (for window extents)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


@pytest.fixture(scope="module")
def no_level_study(tmp_path_factory):
    """wood: every method has an acceptable level (its ring drawn); leather/linear has none:
    the audit's dataset where ``log`` was orange in one panel and green in the other."""
    from dataclasses import replace

    design = paper_like_design(textures=("wood", "leather"), n_conditions=12, accept_at=2)
    design = [
        replace(m, levels=tuple((L, b, r, 2.5) for L, b, r, _e in m.levels))
        if (m.texture, m.method) == ("leather", "linear")
        else m
        for m in design
    ]
    root = tmp_path_factory.mktemp("colours") / "ds"
    write_dataset(root, planted_records(design, participants=8, repetitions=2, seed=5))
    return summarize(load_dataset(root))


def _method_of_marker():
    from analysis.plots import _MARKERS

    return {v: k for k, v in _MARKERS.items()}


def test_each_method_has_one_colour_in_every_panel_and_legend(no_level_study):
    from matplotlib.colors import to_hex

    res = no_level_study
    leather = next(m for m in res.methods if (m.texture, m.method) == ("leather", "linear"))
    wood = next(m for m in res.methods if (m.texture, m.method) == ("wood", "linear"))
    assert leather.acceptable("paper").condition is None  # the case of the audit
    assert wood.acceptable("paper").condition is not None
    fig = build_figure(res)
    by_marker = _method_of_marker()
    seen: dict[str, set[str]] = {}
    for ax in (a for a in fig.axes if a.get_visible()):
        for ln in ax.lines:
            if ln.get_markersize() == 4 and ln.get_marker() in by_marker:  # a method's line
                seen.setdefault(by_marker[ln.get_marker()], set()).add(to_hex(ln.get_color()))
            elif ln.get_markersize() == 11:  # a ring: its method's colour, not the next one
                assert to_hex(ln.get_markeredgecolor()) in {
                    to_hex(x.get_color()) for x in ax.lines if x.get_marker() in by_marker
                }
        leg = ax.get_legend()
        for text, handle in zip(leg.get_texts(), leg.legend_handles, strict=True):
            name = text.get_text().split(" (")[0]
            if name != "reference":
                seen.setdefault(name, set()).add(to_hex(handle.get_color()))
    assert set(seen) == {"linear", "log", "threshold"}
    assert all(len(colours) == 1 for colours in seen.values()), seen
    assert len({c for cs in seen.values() for c in cs}) == 3  # and no two methods share one


def test_marks_of_two_methods_at_one_level_never_touch(study, no_level_study):
    """linear and log both differ at one L (one data size): two ``*`` a few points apart read as
    ``**``; each is drawn in its method's colour, and they never touch."""
    pairs = 0
    for res in (study, no_level_study):
        fig = build_figure(res)
        renderer = _drawn(fig)
        for ax in (a for a in fig.axes if a.get_visible()):
            marks = [t for t in ax.texts if "*" in t.get_text()]
            for i, a in enumerate(marks):
                for b in marks[i + 1 :]:
                    if a.xy[0] != pytest.approx(b.xy[0], rel=1e-9):
                        continue
                    pairs += 1
                    assert a.get_color() != b.get_color()
                    ea, eb = a.get_window_extent(renderer), b.get_window_extent(renderer)
                    assert not ea.overlaps(eb), (ax.get_title(), a.xy, ea, eb)
    assert pairs >= 2  # the case occurs in these data


def _error_bars(ax, renderer):
    """Display-space boxes of the panel's error bars (the vertical lines and their caps) and
    of the rings around the acceptable levels, grown by 1 pt (touching counts)."""
    from matplotlib.transforms import Bbox

    boxes = []
    for coll in ax.collections:
        if hasattr(coll, "get_segments"):
            tr = coll.get_transform()
            boxes += [Bbox(tr.transform(seg)) for seg in coll.get_segments()]
    px = renderer.points_to_pixels(1.0)
    for ln in ax.lines:
        if ln.get_marker() == "_":  # caps: markersize points wide
            half, tall = ln.get_markersize() / 2 * px, px
        elif ln.get_markersize() == 11:  # a ring, 11 pt across
            half = tall = (11 + ln.get_markeredgewidth()) / 2 * px
        else:
            continue
        for x, y in ln.get_transform().transform(ln.get_xydata()):
            boxes.append(Bbox([[x - half, y - tall], [x + half, y + tall]]))
    return [b.expanded(1, 1).padded(px) for b in boxes]


@pytest.mark.parametrize("which", ["study", "no_level_study"])
def test_level_labels_are_off_every_error_bar_and_ring(which, request):
    fig = build_figure(request.getfixturevalue(which))
    renderer = _drawn(fig)
    for ax in (a for a in fig.axes if a.get_visible()):
        bars = _error_bars(ax, renderer)
        labels = [t for t in ax.texts if "=" in t.get_text()]
        assert bars and labels
        for t in labels:
            box = t.get_window_extent(renderer)
            hit = [b for b in bars if b.overlaps(box)]
            assert not hit, (ax.get_title(), t.get_text())


def test_the_legend_names_only_what_is_drawn_at_one_participant(tmp_path):
    """n = 1 has no CI: no band, no error bar, and neither legend nor title claims one."""
    design = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (8, None, 0.1875, 1.5)))]
    write_dataset(tmp_path / "ds", planted_records(design, participants=1, repetitions=3))
    fig = build_figure(summarize(load_dataset(tmp_path / "ds")))
    ax = next(a for a in fig.axes if a.get_visible())
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[0] == "reference (n = 1, no CI)"
    assert not any("95 %" in t for t in legend)
    assert "95 %" not in fig.get_suptitle() and "no CI" in fig.get_suptitle()
    assert not ax.patches  # no band


def test_text_is_at_least_7_pt_on_a_figure_two_journal_columns_wide(study):
    from matplotlib.text import Text

    from analysis.plots import FIGURE_WIDTH_IN, FONT_PT

    assert min(FONT_PT.values()) >= 7
    three = paper_like_design(n_conditions=18)  # the shipped protocols: three textures
    res3 = summarize(_frame(three))
    for res in (study, res3):
        fig = build_figure(res)
        width, height = fig.get_size_inches()
        assert width == FIGURE_WIDTH_IN <= 7.5
        assert height <= 9.0  # fits a journal page with its caption
        visible = [a for a in fig.axes if a.get_visible()]
        assert len({a.get_title().split(":")[0] for a in visible}) == len(
            {m.texture for m in res.methods}
        )  # one row of panels per texture
        for t in fig.findobj(Text):
            if t.get_text().strip() and t.get_visible():
                assert t.get_fontsize() >= 7, t.get_text()


def _frame(design):
    import tempfile
    from pathlib import Path

    root = Path(tempfile.mkdtemp()) / "ds"
    write_dataset(root, planted_records(design, participants=4, repetitions=1, seed=2))
    return load_dataset(root)


@pytest.mark.parametrize("ext", ["png", "svg"])
def test_the_file_says_where_the_figure_came_from(tmp_path, ext, monkeypatch):
    """The dataset, the SHA-256 of its files (the tables' ``files_sha256``), the settings, the
    command, the version and the time, in the PNG's text chunks and the SVG's metadata."""
    import hashlib
    import json
    import re
    import shlex
    import xml.etree.ElementTree as ET

    from experiment import __version__
    from experiment.cli import main

    root = tmp_path / "ds"
    design = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (8, None, 0.1875, 1.5)))]
    write_dataset(root, planted_records(design, participants=3, repetitions=2))
    fig, table = tmp_path / f"fig.{ext}", tmp_path / "t.md"
    argv = [
        "analyze",
        str(root),
        "--plot",
        str(fig),
        "--out",
        str(table),
        "-q",
        "--rule",
        "sequence",
    ]
    argv += ["--correction", "bonferroni"]
    monkeypatch.setattr("sys.argv", ["vibrotex", *argv])
    assert main(argv) == 0
    prov = json.loads(re.search(r"<!-- provenance: (.*) -->", table.read_text()).group(1))
    files = sorted((root / "data").glob("*_data.csv"))
    lines = sorted(
        f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.relative_to(root)}" for f in files
    )
    digest = hashlib.sha256("\n".join(lines).encode()).hexdigest()
    assert prov["files_sha256"] == digest  # the figure names the same files as the tables
    settings = "rule=sequence correction=bonferroni alpha=0.05 alternative=greater"
    if ext == "png":
        from PIL import Image

        info = Image.open(fig).info
        assert info["Source"] == str(root.resolve())
        assert info["Files SHA-256"] == digest and info["Files"] == str(len(files))
        assert info["Settings"].startswith(settings)
        assert info["Software"] == f"vibrotex {__version__} analyze"
        assert info["Creation Time"] == prov["created_utc"]
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", info["Creation Time"])
        assert info["Command"] == shlex.join(["vibrotex", *argv])
        return
    dc = "{http://purl.org/dc/elements/1.1/}"
    work = ET.parse(fig).getroot().find(".//{http://creativecommons.org/ns#}Work")
    assert work.findtext(f"{dc}source") == str(root.resolve())
    assert work.findtext(f"{dc}identifier") == f"sha256:{digest}"
    assert work.findtext(f"{dc}date") == prov["created_utc"]
    assert work.find(f"{dc}creator").findtext(f".//{dc}title") == f"vibrotex {__version__} analyze"
    desc = work.findtext(f"{dc}description")
    assert f"Settings: {settings}" in desc and digest in desc
    assert f"Command: {shlex.join(['vibrotex', *argv])}" in desc
