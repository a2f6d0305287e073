"""The threshold curve figure: each participant's thresholds and the group curve.

Frequency on a logarithmic axis; threshold in dB re 1 um on the left axis (a logarithmic scale
of amplitude), with the matching peak displacement in micrometres on the right. Each
participant is a thin line of markers with their intervals; the group curve (median) is the
thick line, its interval the shaded band. An optional reference curve (the prior, or the curve
a simulation was run around) is dashed. Written with matplotlib's Agg backend, PNG or SVG by
the extension, atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from analysis.thresholds import CurveResult
from experiment.errors import InputError
from experiment.fileio import atomic_write

__all__ = ["PLOT_FORMATS", "curve_figure_provenance", "plot_curve"]

PLOT_FORMATS = (".png", ".svg")


def _um_of_db(d: Any) -> Any:
    """dB re 1 um peak to um (the figure's right axis)."""
    import numpy as np

    return np.power(10.0, np.asarray(d, dtype=np.float64) / 20.0)


def _db_of_um(a: Any) -> Any:
    """um to dB re 1 um peak (the inverse of :func:`_um_of_db`)."""
    import numpy as np

    return 20.0 * np.log10(np.maximum(np.asarray(a, dtype=np.float64), 1e-12))


def plot_curve(
    result: CurveResult,
    path: str | Path,
    *,
    reference: tuple[str, Any] | None = None,
    dpi: int = 150,
) -> Path:
    """Draw the figure and write it to ``path``.

    Parameters
    ----------
    result : CurveResult
    path : path
        ``.png`` or ``.svg``.
    reference : (label, ThresholdCurve), optional
        A curve to draw dashed for comparison.
    """
    path = Path(path)
    if path.suffix.lower() not in PLOT_FORMATS:
        raise InputError(f"plot file must end in {' or '.join(PLOT_FORMATS)}", path=path)
    import matplotlib

    matplotlib.use("Agg", force=True)
    import numpy as np
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullLocator

    fig = Figure(figsize=(7.0, 4.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_xscale("log")
    subjects = sorted({t.subject for t in result.fits})
    for i, s in enumerate(subjects):
        fs = sorted((t for t in result.fits if t.subject == s), key=lambda t: t.frequency_hz)
        f = np.array([t.frequency_hz for t in fs])
        y = np.array([t.threshold_db for t in fs])
        err = np.array(
            [
                [t.threshold_db - t.ci_low_db for t in fs],
                [t.ci_high_db - t.threshold_db for t in fs],
            ]
        )
        jitter = 1.0 + 0.012 * (i - (len(subjects) - 1) / 2)
        ax.errorbar(
            f * jitter, y, yerr=err, fmt="o-", ms=3, lw=0.7, elinewidth=0.6, alpha=0.55, label=s
        )
    if len(subjects) > 1:
        f = np.array([p.frequency_hz for p in result.points])
        ax.fill_between(
            f,
            [p.ci_low_db for p in result.points],
            [p.ci_high_db for p in result.points],
            color="k",
            alpha=0.12,
            lw=0,
        )
        ax.plot(f, [p.threshold_db for p in result.points], "k-", lw=2.4, label="group (median)")
    if reference is not None:
        label, curve = reference
        fr = np.geomspace(
            min(p.frequency_hz for p in result.points),
            max(p.frequency_hz for p in result.points),
            200,
        )
        ax.plot(fr, curve.at(fr), "k--", lw=1.0, label=label)
    ticks = sorted({p.frequency_hz for p in result.points})
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{f:g}" for f in ticks])
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("threshold (dB re 1 µm peak)")
    sec = ax.secondary_yaxis(
        "right",
        functions=(_um_of_db, _db_of_um),
    )
    sec.set_yscale("log")
    sec.set_ylabel("peak displacement (µm)")
    title = "Detection thresholds"
    if result.simulated:
        title += " (SIMULATED participants)"
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=7, ncol=2 if len(subjects) > 6 else 1, loc="best")
    fig.tight_layout()
    fmt = path.suffix.lower().lstrip(".")
    from analysis.plots import savefig_metadata

    meta = savefig_metadata(path.suffix.lower(), curve_figure_provenance(result))
    atomic_write(
        path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi, metadata=meta), make_parents=False
    )
    return path


def curve_figure_provenance(result: CurveResult) -> dict[str, str]:
    """Where the thresholds figure came from, as its PNG text chunks (SVG: Dublin Core)
    write it: the tool and version, the time (UTC), the dataset, the curve file's provenance
    lines (:attr:`CurveResult.provenance`) and the command line."""
    import shlex
    import sys
    from datetime import UTC, datetime

    from experiment import __version__

    out = {
        "Title": "vibrotex thresholds: detection thresholds",
        "Software": f"vibrotex {__version__} thresholds",
        "Creation Time": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
        "Source": str(result.dataset),
        "Data origin": "simulated" if result.simulated else "people",
    }
    out.update({str(k): str(v) for k, v in result.provenance.items()})
    out["Command"] = shlex.join(str(a) for a in sys.argv)
    return out
