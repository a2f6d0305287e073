"""Mean dissimilarity against data size: one panel per texture and method family.

A grid of panels, one row per texture and one column per method family (quantization:
linear and log; threshold truncation; threshold + quantization), each with its own x
range, because the families live at very different data sizes (quantization at log2(L)/16,
12.5-25 % for L = 4-16; truncation at the share of the in-band components it keeps, a few %
to tens of %). In each panel:

- x is the data size in % of the original (logarithmic only when the panel's sizes span
  more than a factor of 20), y the mean over participants of their mean rating
  (0 same .. 3 different);
- each method has one colour and marker, the same in every panel and legend
  (:data:`METHOD_COLOURS`);
- error bars are 95 % confidence intervals across participants,
  ``mean +/- t_{0.975, n-1} SD / sqrt(n)`` (none at n = 1);
- each data size carries its level (``L = 14``, ``b0 = 4``), centred below its lowest error
  bar (clear of every bar and ring; linear and log at one L share one label); methods of one
  panel that share data sizes (linear and log at the same L) are drawn a few points apart
  (a dodge of the display; the plotted data are exact);
- the reference (the uncompressed control pairs) is a dashed line with its 95 % CI band
  (no band, and the legend says so, at n = 1), and the y axis always holds the whole band;
- the legend, under the panel (never on the data), gives each method's n (participants),
  and the reference's;
- marks follow the chosen acceptable-level rule (``settings.rule``): ``*`` above a level
  the rule declares different, a ring around the acceptable level; ``†`` on every level
  shown equivalent on its own (its adjusted equivalence p below alpha, as the tables mark
  it, under any rule). A mark is drawn in its
  method's colour just above its own error bar; marks of several methods at one data size
  are stacked a line apart (never side by side, where two ``*`` would read as ``**``).

Labels and marks are placed in points, so after a layout pass of the finished figure.

The figure is 7 in wide (a journal's two-column width) with every text at least 7 pt, so it
prints at its own size. Written with matplotlib's Agg backend, as PNG or SVG by the file
extension, atomically; the file's metadata (PNG text chunks, SVG Dublin Core) say where the
figure came from (:func:`figure_provenance`). :func:`build_figure` returns the figure without
writing it (tests inspect it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.summary import METHOD_ORDER, ConditionResult, MethodResult, Reference, StudyResult
from experiment.errors import InputError

__all__ = [
    "PLOT_FORMATS",
    "FAMILIES",
    "METHOD_COLOURS",
    "FONT_PT",
    "FIGURE_WIDTH_IN",
    "plot_study",
    "build_figure",
    "ci_half_width",
    "method_colours",
    "figure_provenance",
    "savefig_metadata",
]

PLOT_FORMATS = (".png", ".svg")
#: Method families, one panel column each (the paper's Tables 2 and 3 group them so too).
FAMILIES = (
    ("quantization", ("linear", "log")),
    ("threshold truncation", ("threshold",)),
    ("threshold + quantization", ("threshold+linear", "threshold+log")),
)
_MARKERS = {
    "linear": "o",
    "log": "s",
    "threshold": "^",
    "threshold+linear": "D",
    "threshold+log": "v",
}
#: One colour per method (matplotlib's tab10), the same in every panel, legend and figure.
METHOD_COLOURS = {
    "linear": "#1f77b4",
    "log": "#ff7f0e",
    "threshold": "#2ca02c",
    "threshold+linear": "#d62728",
    "threshold+log": "#9467bd",
}
#: Colours of methods :data:`METHOD_COLOURS` does not know, given in name order.
_SPARE_COLOURS = ("#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
#: Font sizes in points at the figure's own size (7 in wide): none below 7 pt.
FONT_PT = {
    "tick": 7.0,
    "axis": 7.5,
    "level": 7.0,
    "legend": 7.0,
    "title": 8.0,
    "suptitle": 8.0,
    "mark": 10.0,
}
#: The figure's width: a journal's two-column width, so it prints at its own size.
FIGURE_WIDTH_IN = 7.0
#: Height of one texture's row of panels, and of the figure's title lines.
_ROW_HEIGHT_IN = 2.6
#: How far, in points, the legend sits below the axes: past the tick labels and x label.
_LEGEND_DROP_PT = 29.0
_TITLE_LINE_IN = 0.17
#: Horizontal distance, in points, between the methods of one panel at the same data size.
_DODGE_PT = 5.0
#: Room, in points, between the lowest error bar at a data size and its level label.
_LABEL_GAP_PT = 3.0
#: Vertical step, in points, between stacked marks (more than one line of the mark's font).
_MARK_STEP_PT = 1.35 * FONT_PT["mark"]
_RING_PT = 11.0
_RULE_NAMES = {
    "paper": "paper rule",
    "sequence": "sequence rule",
    "equivalence": "equivalence rule",
}


def ci_half_width(sd: float, n: int, confidence: float = 0.95) -> float:
    """Half width of the t-based CI of a mean over ``n`` participants; NaN for n < 2.

    Examples
    --------
    >>> round(ci_half_width(1.0, 10), 4)  # t_{0.975, 9} / sqrt(10)
    0.7154
    """
    if n < 2 or not math.isfinite(sd):
        return math.nan
    from scipy import stats

    return float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * sd / math.sqrt(n)


def method_colours(methods: Iterable[str]) -> dict[str, str]:
    """Each method's colour: :data:`METHOD_COLOURS`, then spare colours in name order.

    Examples
    --------
    >>> method_colours(["log", "zeta", "linear"])
    {'linear': '#1f77b4', 'log': '#ff7f0e', 'zeta': '#8c564b'}
    """
    names = sorted(set(methods))
    out = {m: METHOD_COLOURS[m] for m in names if m in METHOD_COLOURS}
    others = [m for m in names if m not in METHOD_COLOURS]
    for i, m in enumerate(others):
        out[m] = _SPARE_COLOURS[i % len(_SPARE_COLOURS)]
    return out


def _family(method: str) -> str:
    for name, members in FAMILIES:
        if method in members:
            return name
    return method


def _short_label(c: ConditionResult) -> str:
    parts = []
    if c.shift_db is not None:
        parts.append(f"b0={c.shift_db:g}")
    if c.levels is not None:
        parts.append(f"L={c.levels}")
    return ",".join(parts) or c.label


def _n_text(ns: list[int]) -> str:
    if not ns:
        return "n = 0"
    lo, hi = min(ns), max(ns)
    return f"n = {lo}" if lo == hi else f"n = {lo}-{hi}"


@dataclass(frozen=True)
class _Point:
    """A drawn point whose level label and mark wait for the layout (they are in points)."""

    rank: int  # the method's place in its panel
    x: float  # the exact data size (%)
    mean: float
    half: float  # half the error bar (0 at n = 1)
    label: str
    mark: str  # "", "*", "†" or "*†"
    color: str
    trans: Any  # the method's (dodged) data transform


def _reference(ax: Any, ref: Reference | None) -> tuple[float, float]:
    """Draw the reference line and (at n >= 2) its CI band; return the y extent it needs."""
    if ref is None or not math.isfinite(ref.mean):
        return 0.0, 3.0
    h = ci_half_width(ref.sd, ref.n)
    band = math.isfinite(h)
    what = f"{_n_text([ref.n])}), 95 % CI" if band else f"{_n_text([ref.n])}, no CI)"
    ax.axhline(ref.mean, color="0.3", ls="--", lw=1, label=f"reference ({what}")
    if not band:
        return min(0.0, ref.mean), max(3.0, ref.mean)
    ax.axhspan(ref.mean - h, ref.mean + h, color="0.85", zorder=0)
    return min(0.0, ref.mean - h), max(3.0, ref.mean + h)


def _method(
    ax: Any, m: MethodResult, k: int, n_methods: int, rule: str, color: str, alpha: float
) -> list[_Point]:
    """Draw one method's line, error bars and ring; return its points (to label and mark)."""
    from matplotlib.transforms import ScaledTranslation

    pts = [c for c in m.conditions if c.raters > 0 and math.isfinite(c.mean)]
    if not pts:
        return []
    acc = m.acceptable(rule)
    # Methods of one family share data sizes (linear and log at the same L): each is drawn a
    # few points to the side of the true x (a dodge of the display only; the data stay exact).
    dodge = ScaledTranslation(
        _DODGE_PT * (k - (n_methods - 1) / 2) / 72.0, 0.0, ax.figure.dpi_scale_trans
    )
    trans = ax.transData + dodge
    x = [100 * c.data_size_ratio for c in pts]
    half = [ci_half_width(c.sd, c.raters) for c in pts]
    err = [h if math.isfinite(h) else 0.0 for h in half]
    no_ci = any(not math.isfinite(h) for h in half)
    ax.errorbar(
        x,
        [c.mean for c in pts],
        yerr=err,
        marker=_MARKERS.get(m.method, "o"),
        ms=4,
        capsize=2,
        lw=1.2,
        color=color,
        label=f"{m.method} ({_n_text([c.raters for c in pts])}{', no CI' if no_ci else ''})",
        transform=trans,
    )
    out = []
    for xi, ei, c in zip(x, err, pts, strict=True):
        # † as the tables print it: the level shown equivalent on its own (under any rule)
        mark = ("*" if c.condition in acc.differs else "") + (
            "†" if c.shown_equivalent(alpha) else ""
        )
        out.append(_Point(k, xi, c.mean, ei, _short_label(c), mark, color, trans))
        if acc.condition == c.condition:
            ax.plot(
                [xi],
                [c.mean],
                marker="o",
                ms=_RING_PT,
                mfc="none",
                mec=color,
                mew=1.4,
                ls="none",
                color=color,  # an explicit colour: the ring never advances the colour cycle
                transform=trans,
            )
    return out


def _points_per_unit(ax: Any) -> float:
    """Points per y data unit of ``ax`` as laid out (after a layout pass)."""
    lo, hi = ax.get_ylim()
    return float(ax.get_window_extent().height) * 72.0 / ax.figure.dpi / (hi - lo)


def _text(ax: Any, text: str, at: tuple[float, float], trans: Any, dy: float, **kw: Any) -> None:
    """``text`` centred ``dy`` points above (below if negative) ``at`` (in ``trans``)."""
    ax.annotate(
        text,
        at,
        xycoords=trans,
        xytext=(0, dy),
        textcoords="offset points",
        ha="center",
        in_layout=False,  # the layout the text was placed in stays as it is
        **kw,
    )


def _place_marks(ax: Any, group: Sequence[_Point], ppu: float) -> None:
    """The marks of one data size, each just above its own error bar, none touching another.

    Taken from the lowest up, a mark that would come within :data:`_MARK_STEP_PT` of the one
    below it is raised to that distance: two ``*`` of methods dodged a few points apart never
    sit side by side, where they would read as ``**``.
    """
    below = -math.inf
    for p in sorted((p for p in group if p.mark), key=lambda p: (p.mean + p.half, p.rank)):
        top = (p.mean + p.half) * ppu
        at = max(top + 1.0, below + _MARK_STEP_PT)  # in points
        below = at
        _text(
            ax,
            p.mark,
            (p.x, p.mean + p.half),
            p.trans,
            at - top,
            va="bottom",
            color=p.color,
            fontsize=FONT_PT["mark"],
        )


def _place_labels(ax: Any, group: Sequence[_Point], ppu: float) -> None:
    """The level labels of one data size, centred below its lowest error bar (never on one).

    Methods that share the size and the level (linear and log at one L) share one label, in
    dark grey; otherwise each method's label, in its colour, one under the other. Each is at
    least clear of the acceptable level's ring.
    """
    texts = list(dict.fromkeys(p.label for p in sorted(group, key=lambda p: p.rank)))
    color = group[0].color if len(group) == 1 else "0.2"
    bottom = min(p.mean - p.half for p in group)
    # clear of the bar's end, and of a ring (or a marker, at n = 1) around any point there
    gap = max(_LABEL_GAP_PT, max(_RING_PT / 2 + 1.0 - (p.mean - bottom) * ppu for p in group))
    for i, text in enumerate(texts):
        if len(texts) > 1:
            color = next(p.color for p in group if p.label == text)
        _text(
            ax,
            text,
            (group[0].x, bottom),
            ax.transData,
            -gap - i * 1.2 * FONT_PT["level"],
            va="top",
            color=color,
            fontsize=FONT_PT["level"],
        )


def _annotate(ax: Any, points: Sequence[_Point]) -> None:
    """Label and mark the points of a laid-out panel, one data size at a time."""
    ppu = _points_per_unit(ax)
    groups: dict[float, list[_Point]] = {}
    for p in points:
        groups.setdefault(round(p.x, 9), []).append(p)
    for group in groups.values():
        _place_labels(ax, group, ppu)
        _place_marks(ax, group, ppu)


def _x_axis(ax: Any, sizes: list[float]) -> None:
    """Logarithmic x when the sizes span more than 20x; room for the level labels."""
    from matplotlib.ticker import FuncFormatter

    if sizes and max(sizes) / min(sizes) > 20:
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.set_xlabel("data size (% of original, log scale)", fontsize=FONT_PT["axis"])
        return
    ax.set_xlabel("data size (% of original)", fontsize=FONT_PT["axis"])
    if sizes:  # room for the level labels on either side
        span = max(sizes) - min(sizes) or max(sizes) * 0.2 or 1.0
        ax.set_xlim(min(sizes) - 0.2 * span, max(sizes) + 0.25 * span)


def _panel(
    ax: Any,
    ms: list[MethodResult],
    ref: Reference | None,
    rule: str,
    colours: dict[str, str],
    alpha: float = 0.05,
) -> tuple[list[_Point], float, float]:
    """Draw one texture x family panel; return its points (to annotate) and y extent."""
    y_lo, y_hi = _reference(ax, ref)
    points: list[_Point] = []
    for k, m in enumerate(ms):
        points += _method(ax, m, k, len(ms), rule, colours[m.method], alpha)
    if points:
        y_lo = min(y_lo, min(p.mean - p.half for p in points))
        y_hi = max(y_hi, max(p.mean + p.half for p in points))
    _x_axis(ax, [p.x for p in points if p.x > 0])
    return points, y_lo, y_hi


def _any_ci(result: StudyResult) -> bool:
    """Whether the figure draws any confidence interval (none when every n is 1)."""
    ns = [r.n for r in result.references] + [
        c.raters for m in result.methods for c in m.conditions if c.raters > 0
    ]
    return any(n >= 2 for n in ns)


def _any_equivalent(result: StudyResult) -> bool:
    """True if the figure draws a ``†`` (a level shown equivalent, as in the tables)."""
    a = result.settings.alpha
    return any(c.shown_equivalent(a) for m in result.methods for c in m.conditions)


def _suptitle(result: StudyResult) -> str:
    st = result.settings
    test = "one-sided" if st.alternative == "greater" else "two-sided"
    adj = "unadjusted" if st.rule == "sequence" else st.correction
    what = "Mean ± 95 % CI across participants" if _any_ci(result) else "Mean (n = 1: no CI)"
    title = (
        f"{what}; * differs, ○ acceptable by the {_RULE_NAMES.get(st.rule, st.rule)}\n"
        f"({test} t-tests, {adj}, α = {st.alpha:g})"
        + ("; † shown equivalent" if _any_equivalent(result) else "")
    )
    if result.origin_text:  # simulated data say so on the figure
        title = f"{result.origin_text}\n{title}"
    return title


def _families(result: StudyResult) -> list[str]:
    families = [f for f, _ in FAMILIES if any(_family(m.method) == f for m in result.methods)]
    return families + sorted({_family(m.method) for m in result.methods} - set(families))


def _style(ax: Any, title: str, ncol: int) -> None:
    """Title, ticks, grid, and the legend under the x axis label (never on the data)."""
    from matplotlib.transforms import ScaledTranslation

    ax.set_title(title, fontsize=FONT_PT["title"])
    ax.set_yticks([0, 1, 2, 3])
    ax.tick_params(labelsize=FONT_PT["tick"])
    ax.grid(alpha=0.3)
    below = ScaledTranslation(0.0, -_LEGEND_DROP_PT / 72.0, ax.figure.dpi_scale_trans)
    ax.legend(
        fontsize=FONT_PT["legend"],
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        bbox_transform=ax.transAxes + below,
        ncol=ncol,
        frameon=False,
        handlelength=1.6,
        columnspacing=1.0,
        borderaxespad=0.0,
    )


def build_figure(result: StudyResult) -> Any:
    """The study's figure (a :class:`matplotlib.figure.Figure`), not yet written.

    Raises
    ------
    InputError
        Nothing to plot (no compressed condition).
    """
    if not result.methods:
        raise InputError("nothing to plot: no compressed condition in the data")
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    textures = sorted({m.texture for m in result.methods})
    families = _families(result)
    colours = method_colours(m.method for m in result.methods)
    refs = {r.texture: r for r in result.references}
    title = _suptitle(result)
    nrow, ncol = len(textures), len(families)
    height = _ROW_HEIGHT_IN * nrow + _TITLE_LINE_IN * (title.count("\n") + 1)
    fig = Figure(figsize=(FIGURE_WIDTH_IN, height), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    extent = [0.0, 3.0]
    used: list[tuple[Any, list[_Point]]] = []
    for i, tex in enumerate(textures):
        for j, fam in enumerate(families):
            ax = axes[i, j]
            ms = sorted(
                (m for m in result.methods if m.texture == tex and _family(m.method) == fam),
                key=lambda m: METHOD_ORDER.index(m.method) if m.method in METHOD_ORDER else 99,
            )
            if not ms:
                ax.set_visible(False)
                continue
            points, lo, hi = _panel(
                ax, ms, refs.get(tex), result.settings.rule, colours, result.settings.alpha
            )
            extent = [min(extent[0], lo), max(extent[1], hi)]
            _style(ax, f"{tex}: {fam}", 2 if ncol <= 2 else 1)
            used.append((ax, points))
    # One y range for every panel, holding every band and error bar (nothing clipped), and
    # room below for the level labels and above for the marks.
    for ax, _ in used:
        ax.set_ylim(extent[0] - 0.5, extent[1] + 0.75)
    for i in range(nrow):
        axes[i, 0].set_ylabel(
            "mean dissimilarity\n(0 same - 3 different)", fontsize=FONT_PT["axis"]
        )
    fig.suptitle(
        title,
        fontsize=FONT_PT["suptitle"],
        color="firebrick" if result.origin_text else None,
    )
    fig.draw_without_rendering()  # the layout: labels and marks are placed in points
    for ax, points in used:
        _annotate(ax, points)
    return fig


def _settings_text(result: StudyResult) -> str:
    """``rule=paper correction=holm alpha=0.05 alternative=greater margin=0.5``."""
    st = result.settings
    return (
        f"rule={st.rule} correction={st.correction} alpha={st.alpha:g} "
        f"alternative={st.alternative} margin={st.equivalence_margin:g}"
    )


def figure_provenance(result: StudyResult, prov: dict[str, Any] | None = None) -> dict[str, str]:
    """Where the figure came from, as the PNG text chunks write it (key to text).

    Parameters
    ----------
    result : StudyResult
        The analysis drawn (its settings are recorded).
    prov : dict, optional
        The analysis' provenance (:func:`analysis.provenance.provenance`, as the tables get
        it): its dataset, creation time, command and files. Without it the figure records
        the settings, the version, the current time and ``sys.argv`` only.

    Returns
    -------
    dict
        ``Title``, ``Software`` (vibrotex version), ``Creation Time`` (UTC, ISO 8601),
        ``Source`` (the dataset), ``Files SHA-256`` (the tables' ``files_sha256``: SHA-256 of
        the sorted ``"<sha256>  <path>"`` lines of the data files), ``Files`` (their number),
        ``Data origin``, ``Settings`` and ``Command``.
    """
    import shlex
    import sys
    from datetime import UTC, datetime

    from analysis.provenance import brief
    from experiment import __version__

    prov = prov or {}
    now = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    out = {
        "Title": "vibrotex analyze: mean dissimilarity against data size",
        "Software": f"vibrotex {prov.get('version', __version__)} analyze",
        "Creation Time": str(prov.get("created_utc") or now),
    }
    if prov.get("dataset"):
        out["Source"] = str(prov["dataset"])
    if "files" in prov:
        digest = brief(prov)
        out["Files SHA-256"] = str(digest["files_sha256"])
        out["Files"] = str(digest["files"])
    out["Data origin"] = result.origin
    out["Settings"] = _settings_text(result)
    out["Command"] = shlex.join(str(a) for a in prov.get("command", sys.argv))
    return out


def savefig_metadata(ext: str, fields: dict[str, str]) -> dict[str, Any]:
    """``savefig(metadata=...)`` for ``ext``: PNG text chunks, or SVG's Dublin Core."""
    if ext == ".png":
        return dict(fields)
    svg: dict[str, Any] = {
        "Title": fields["Title"],
        "Creator": fields["Software"],
        "Date": fields["Creation Time"],
        "Description": "\n".join(f"{k}: {v}" for k, v in fields.items()),
    }
    if "Source" in fields:
        svg["Source"] = fields["Source"]
    if "Files SHA-256" in fields:
        svg["Identifier"] = f"sha256:{fields['Files SHA-256']}"
    return svg


def plot_study(
    result: StudyResult,
    path: str | Path,
    *,
    dpi: int = 300,
    provenance: dict[str, Any] | None = None,
) -> Path:
    """Draw the study's figure and write it to ``path`` (``.png`` or ``.svg``).

    Parameters
    ----------
    result : StudyResult
    path : path
        ``.png`` or ``.svg``.
    dpi : int
        Resolution of a PNG (300: print quality at the figure's own 7 in width).
    provenance : dict, optional
        The analysis' provenance, written into the file's metadata
        (:func:`figure_provenance`).

    Raises
    ------
    InputError
        Unsupported extension, nothing to plot, or the file cannot be written.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in PLOT_FORMATS:
        raise InputError(f"plot file must end in {' or '.join(PLOT_FORMATS)}", path=path)
    try:
        fig = build_figure(result)
    except InputError as exc:
        raise InputError(exc.message, path=path) from None
    from experiment.fileio import atomic_write

    meta = savefig_metadata(ext, figure_provenance(result, provenance))
    atomic_write(path, lambda fh: fig.savefig(fh, format=ext[1:], dpi=dpi, metadata=meta))
    return path
