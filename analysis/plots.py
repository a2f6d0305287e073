"""Mean dissimilarity against data size: one panel per texture and method family.

A grid of panels, one row per texture and one column per method family (quantization:
linear and log; threshold truncation; threshold + quantization), each with its own x
range, because the families live at very different data sizes (quantization at log2(L)/16,
12.5-25 % for L = 4-16; truncation at the share of the in-band components it keeps, a few %
to tens of %). In each panel:

- x is the data size in % of the original (logarithmic only when the panel's sizes span
  more than a factor of 20), y the mean over participants of their mean rating
  (0 same .. 3 different);
- error bars are 95 % confidence intervals across participants,
  ``mean +/- t_{0.975, n-1} SD / sqrt(n)`` (none at n = 1);
- each point carries its level (``L = 14``, ``b0 = 4``); methods of one panel that share
  data sizes (linear and log at the same L) are drawn a few points apart (a dodge of the
  display; the plotted data are exact);
- the reference (the uncompressed control pairs) is a dashed line with its 95 % CI band,
  and the y axis always holds the whole band (never clipped);
- the legend gives each method's n (participants), and the reference's;
- marks follow the chosen acceptable-level rule (``settings.rule``): ``*`` above a level
  the rule declares different, a ring around the acceptable level, ``†`` on the levels
  the equivalence rule shows equivalent (equivalence rule only).

Written with matplotlib's Agg backend, as PNG or SVG by the file extension, atomically.
:func:`build_figure` returns the figure without writing it (tests inspect it).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from analysis.summary import METHOD_ORDER, ConditionResult, MethodResult, StudyResult
from experiment.errors import InputError

__all__ = ["PLOT_FORMATS", "FAMILIES", "plot_study", "build_figure", "ci_half_width"]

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
#: Horizontal distance, in points, between the methods of one panel at the same data size.
_DODGE_PT = 5.0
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


def _panel(ax: Any, ms: list[MethodResult], ref: Any, rule: str) -> tuple[float, float]:
    """Draw one texture x family panel; return the y extent it needs."""
    from matplotlib.ticker import FuncFormatter
    from matplotlib.transforms import ScaledTranslation

    y_lo, y_hi = 0.0, 3.0
    if ref is not None and math.isfinite(ref.mean):
        h = ci_half_width(ref.sd, ref.n)
        h = h if math.isfinite(h) else 0.0
        ax.axhline(
            ref.mean, color="0.3", ls="--", lw=1, label=f"reference ({_n_text([ref.n])}), 95 % CI"
        )
        ax.axhspan(ref.mean - h, ref.mean + h, color="0.85", zorder=0)
        y_lo, y_hi = min(y_lo, ref.mean - h), max(y_hi, ref.mean + h)
    sizes = []
    for k, m in enumerate(ms):
        pts = [c for c in m.conditions if c.raters > 0 and math.isfinite(c.mean)]
        if not pts:
            continue
        acc = m.acceptable(rule)
        # Methods of one family share data sizes (linear and log at the same L): each is
        # drawn a few points to the side of the true x (a dodge of the display only; the
        # data coordinates stay exact), and its level labels go below (even k) or above.
        dodge = ScaledTranslation(
            _DODGE_PT * (k - (len(ms) - 1) / 2) / 72.0, 0.0, ax.figure.dpi_scale_trans
        )
        trans = ax.transData + dodge
        label_dy = -9 if k % 2 == 0 else 4
        left = len(ms) > 1 and k < (len(ms) - 1) / 2  # labels away from the other methods
        x = [100 * c.data_size_ratio for c in pts]
        y = [c.mean for c in pts]
        half = [ci_half_width(c.sd, c.raters) for c in pts]
        err = [h if math.isfinite(h) else 0.0 for h in half]
        no_ci = any(not math.isfinite(h) for h in half)
        label = f"{m.method} ({_n_text([c.raters for c in pts])}{', no CI' if no_ci else ''})"
        line = ax.errorbar(
            x,
            y,
            yerr=err,
            marker=_MARKERS.get(m.method, "o"),
            ms=4,
            capsize=2,
            lw=1.2,
            label=label,
            transform=trans,
        )
        color = line[0].get_color()
        sizes += [v for v in x if v > 0]
        for xi, yi, ei, c in zip(x, y, err, pts, strict=True):
            ax.annotate(
                _short_label(c),
                (xi, yi),
                xycoords=trans,
                xytext=(-4 if left else 4, label_dy),
                textcoords="offset points",
                ha="right" if left else "left",
                fontsize=6,
                color=color,
            )
            marks = ""
            if c.condition in acc.differs:
                marks += "*"
            if rule == "equivalence" and c.condition in acc.equivalent:
                marks += "†"
            if marks:
                ax.annotate(
                    marks,
                    (xi, yi + ei),
                    xycoords=trans,
                    xytext=(0, 1),
                    textcoords="offset points",
                    ha="center",
                    va="bottom",
                    color=color,
                    fontsize=11,
                )
            if acc.condition == c.condition:
                ax.plot(
                    [xi],
                    [yi],
                    marker="o",
                    ms=11,
                    mfc="none",
                    mec=color,
                    mew=1.4,
                    ls="none",
                    transform=trans,
                )
            y_lo, y_hi = min(y_lo, yi - ei), max(y_hi, yi + ei)
    if sizes and max(sizes) / min(sizes) > 20:
        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.set_xlabel("data size (% of original, log scale)")
    else:
        ax.set_xlabel("data size (% of original)")
        if sizes:  # room for the level labels on the right
            span = max(sizes) - min(sizes) or max(sizes) * 0.2 or 1.0
            ax.set_xlim(min(sizes) - 0.12 * span, max(sizes) + 0.25 * span)
    return y_lo, y_hi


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

    st = result.settings
    textures = sorted({m.texture for m in result.methods})
    families = [f for f, _ in FAMILIES if any(_family(m.method) == f for m in result.methods)]
    families += sorted({_family(m.method) for m in result.methods} - set(families))
    refs = {r.texture: r for r in result.references}
    nrow, ncol = len(textures), len(families)
    fig = Figure(figsize=(4.4 * ncol, 3.5 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    extent = [0.0, 3.0]
    used = []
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
            lo, hi = _panel(ax, ms, refs.get(tex), st.rule)
            extent = [min(extent[0], lo), max(extent[1], hi)]
            ax.set_title(f"{tex}: {fam}", fontsize=9)
            ax.set_yticks([0, 1, 2, 3])
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6.5, loc="best", framealpha=0.85)
            used.append(ax)
    # One y range for every panel, holding every band and error bar (nothing clipped).
    for ax in used:
        ax.set_ylim(extent[0] - 0.15, extent[1] + 0.45)
    for i in range(nrow):
        axes[i, 0].set_ylabel("mean dissimilarity (0 same - 3 different)", fontsize=8)
    test = "one-sided" if st.alternative == "greater" else "two-sided"
    adj = "unadjusted" if st.rule == "sequence" else st.correction
    title = (
        "Mean ± 95 % CI across participants; * differs, ○ acceptable by the "
        f"{_RULE_NAMES.get(st.rule, st.rule)} ({test} t-tests, {adj}, α = {st.alpha:g})"
        + ("; † equivalent" if st.rule == "equivalence" else "")
    )
    if result.origin_text:  # simulated data say so on the figure
        title = f"{result.origin_text}\n{title}"
    fig.suptitle(title, fontsize=9, color="firebrick" if result.origin_text else None)
    return fig


def plot_study(result: StudyResult, path: str | Path, *, dpi: int = 150) -> Path:
    """Draw the study's figure and write it to ``path`` (``.png`` or ``.svg``).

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

    atomic_write(path, lambda fh: fig.savefig(fh, format=ext[1:], dpi=dpi, metadata=_metadata(ext)))
    return path


def _metadata(ext: str) -> dict[str, str]:
    from experiment import __version__

    key = "Software" if ext == ".png" else "Creator"
    return {key: f"vibrotex {__version__} analyze"}
