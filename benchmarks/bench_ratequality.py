"""Rate against quality: every method of the codec and the published anchors on one set of axes.

Size is the whole ``.vtc`` file (header included) as a percentage of the 16-bit original (2
bytes a sample); quality is ST-SIM, with SPQI and the SNR beside it (vibromaf at 8 kHz,
:mod:`experiment.codec.metrics`), and, for the synthetic profiles, the simulated
participant's pooled difference D in JNDs (:func:`experiment.session.observer.perceived_difference`;
D < 1, no band a JND apart, is the criterion: stricter than the model's own t-test, whose felt
difference S = (D / D_0)^gamma stays near zero until D comes near D_0 = 4.75).

Textures: the real recording (a 10 kHz acceleration time signal of the LMT database) and the
synthetic ``wood``, ``sandpaper`` and ``leather`` (seed 0, played at 50 mm/s); every
component kept (band limit none), the paper's comparison and the setting of the goal.

For every method:

- a sweep of its parameter (L, b0 or the relative step w) gives the rate-quality curve;
- rate control (:func:`experiment.codec.ratecontrol.search`, what ``vibrotex compress
  --target stsim:0.95`` runs) gives the smallest file with ST-SIM >= 0.95;
- on the synthetic profiles, the same bisection over the parameter gives the smallest file
  the simulated participant cannot tell from the original (D < 1).

Anchors (REFERENCES.md), placed on the size axis only, since neither publishes ST-SIM on
these signals: the seed paper's lossy methods with Huffman coding reach 10-20 % of the
original (Okamoto & Yamada 2013), L = 14 (23.8 % in the paper's accounting) with no
noticeable difference; VC-PWQ (DWT, psychohaptic bit allocation, SPIHT, arithmetic coding;
Nockenberg, Steinbach et al.) claims a factor of about 10 with practically no perceptual
impairment.

Threshold methods need a signal in a physical unit; the real recording states none, so they
are reported as not applicable there.

Run ``python -m benchmarks.bench_ratequality [--quick] [--json] [--out FILE] [--plot FILE]``;
``make bench`` runs it with the others. :func:`plot` draws the figure (one panel a texture:
ST-SIM against size, every method's curve, its rate-control point, the anchors) from a result,
so the documentation renders it from the saved JSON (``<!-- generated: benchmark-plot
ratequality -->``).
"""

from __future__ import annotations

import io
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .codec_cases import REAL_FILE, REAL_RATE_HZ  # noqa: E402
from .common import (  # noqa: E402
    Progress,
    bench_main,
    bench_parser,
    check_out,
    emit,
    fmt,
    markdown_table,
    provenance,
    shared_dir,
)

__all__ = ["ANCHORS", "METHODS", "TARGET", "run", "report_markdown", "plot", "plot_svg", "main"]

#: ST-SIM the rate control aims at.
TARGET = 0.95
#: The published anchors (size as a share of the 16-bit original).
ANCHORS: tuple[dict[str, Any], ...] = (
    {
        "name": "seed paper (Okamoto & Yamada 2013)",
        "ratio_lo": 0.10,
        "ratio_hi": 0.20,
        "claim": "lossy methods + Huffman: 10-20 % of the original; L = 14 (23.8 % in the "
        "paper's accounting) not noticeably different",
    },
    {
        "name": "VC-PWQ (Nockenberg, Steinbach et al.)",
        "ratio_lo": 0.10,
        "ratio_hi": 0.10,
        "claim": "DWT + psychohaptic bit allocation + SPIHT + arithmetic coding: a factor of "
        "about 10 with practically no perceptual impairment",
    },
)

_LEVELS = (4, 6, 8, 10, 14, 20, 32, 48, 64, 96, 128, 256)
_STEPS = (3.0, 2.0, 1.5, 1.0, 0.7, 0.5, 0.35, 0.25, 0.15, 0.1, 0.05)
#: name -> (CodecParams keywords, swept parameter, sweep, quick sweep)
METHODS: dict[str, tuple[dict[str, Any], str, tuple[float, ...], tuple[float, ...]]] = {
    "linear (paper)": ({"method": "linear", "levels": 4}, "levels", _LEVELS, (4, 14, 64, 256)),
    "linear (mid-tread)": (
        {"method": "linear", "levels": 4, "quantizer": "midtread"},
        "levels",
        _LEVELS,
        (4, 14, 64, 256),
    ),
    "log": ({"method": "log", "levels": 4}, "levels", _LEVELS, (4, 14, 64)),
    "threshold": (
        {"method": "threshold", "shift_db": 0.0},
        "shift_db",
        (20.0, 10.0, 5.0, 0.0, -5.0, -10.0, -20.0),
        (10.0, 0.0, -10.0),
    ),
    "threshold+linear (b0 = 0)": (
        {"method": "threshold+linear", "levels": 4, "shift_db": 0.0},
        "levels",
        _LEVELS,
        (4, 14, 64),
    ),
    "perceptual": ({"method": "perceptual", "step": 1.0}, "step", _STEPS, (2.0, 0.5, 0.15)),
}
SYNTHETIC = ("wood", "sandpaper", "leather")


def _textures(quick: bool, skipped: list[dict[str, str]]) -> list[tuple[str, Any]]:
    from experiment.codec import textures

    out = []
    path = shared_dir() / "data" / REAL_FILE
    if path.is_file():
        out.append((Path(REAL_FILE).stem, textures.load(path, rate_hz=REAL_RATE_HZ)))
    else:
        reason = f"real recording not found at {path} (set VIBROTEX_SHARED)"
        skipped.append({"texture": Path(REAL_FILE).stem, "reason": reason})
        print(f"bench_ratequality: skipping the real recording: {reason}", file=sys.stderr)
    for name in SYNTHETIC[:1] if quick else SYNTHETIC:
        out.append((name, textures.synthetic(name, 0)))
    return out


def _measure(texture: Any, params: Any) -> dict[str, Any]:
    """Size and quality of one setting: encode, decode (bit exact), score."""
    from experiment.codec.pipeline import compress

    rep = compress(texture, params, quality=True)
    out: dict[str, Any] = {
        "compressed_bytes": rep.encoded.stats.compressed_bytes,
        "ratio": rep.encoded.stats.ratio,
        "stsim": rep.quality.stsim,
        "spqi": rep.quality.spqi,
        "snr_db": rep.errors.as_dict()["snr_db"],
        "coder": rep.encoded.stats.entropy_coder,
        # where the bytes go: header (with the side section), side section, zero map, symbols
        "header_bytes": rep.encoded.stats.header_bytes,
        "side_bytes": rep.encoded.stats.side_bytes,
        "zeromap_bytes": rep.encoded.stats.zeromap_bytes,
        "payload_bytes": rep.encoded.stats.payload_bytes,
    }
    if texture.kind == "profile":
        from experiment.session.observer import perceived_difference

        out["observer_d"] = perceived_difference(texture, rep.decoded)
    return out


def _params(base: dict[str, Any], parameter: str, value: float) -> Any:
    from experiment.codec.pipeline import CodecParams

    kw = dict(base, skin_limit_hz=None)
    kw[parameter] = int(value) if parameter == "levels" else float(value)
    return CodecParams(**kw)


def _undetectable(texture: Any, base: dict[str, Any], parameter: str) -> dict[str, Any] | None:
    """The coarsest setting on the rate-control grid with observer D < 1 (a bisection): no
    band a JND apart, a stricter criterion than the model's rated difference."""
    from experiment.codec import ratecontrol

    probe = _params(base, parameter, base[parameter])
    values = ratecontrol.grid(parameter, probe)
    seen: dict[int, dict[str, Any]] = {}

    def ok(i: int) -> bool:
        if i not in seen:
            seen[i] = _measure(texture, ratecontrol.with_parameter(probe, parameter, values[i]))
        return seen[i]["observer_d"] < 1.0

    best = ratecontrol.boundary(ok, len(values), coarsest=True)
    if best is None:
        return None
    return {parameter: values[best], **seen[best], "evaluations": len(seen)}


def _method_row(name: str, texture: Any, quick: bool) -> dict[str, Any]:
    from experiment.codec import ratecontrol
    from experiment.errors import VibrotexError

    base, parameter, sweep, quick_sweep = METHODS[name]
    row: dict[str, Any] = {"method": name, "parameter": parameter, "points": []}
    try:
        for value in quick_sweep if quick else sweep:
            point = _measure(texture, _params(base, parameter, value))
            row["points"].append({parameter: value, **point})
        probe = _params(base, parameter, base[parameter])
        target = ratecontrol.Target("stsim", TARGET)
        out = ratecontrol.search(texture, probe, target, parameter=parameter)
        row["at_target"] = {parameter: out.value, **_measure(texture, out.params)}
        row["at_target"]["evaluations"] = len(out.trace)
    except VibrotexError as exc:
        row["not_applicable"] = exc.message
        row.pop("at_target", None)
        return row
    if texture.kind == "profile":
        row["undetectable"] = _undetectable(texture, base, parameter)
    return row


def run(
    *,
    quick: bool = False,
    patterns: Sequence[str] | None = None,
    progress: bool | None = None,
    argv: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run the rate-quality benchmark; return the JSON-able result.

    ``patterns`` (shell patterns on ``<texture>/<method>``) restricts the run.
    """
    import fnmatch

    from experiment.codec import metrics

    metrics.require_metrics()
    skipped: list[dict[str, str]] = []
    texs = _textures(quick, skipped)
    jobs = [
        (t, tex, m)
        for t, tex in texs
        for m in METHODS
        if patterns is None or any(fnmatch.fnmatchcase(f"{t}/{m}", p) for p in patterns)
    ]
    bar = Progress(len(jobs), enabled=progress, label="bench ratequality ")
    rows: dict[str, list[dict[str, Any]]] = {}
    kinds = {t: tex.kind for t, tex in texs}
    for t, tex, m in jobs:
        rows.setdefault(t, []).append(_method_row(m, tex, quick))
        bar.step(f"{t}/{m}")
    bar.close()
    at_floor = {t: _perceptual_at_floor(dict(texs)[t], r) for t, r in rows.items()}
    result = {
        "benchmark": "ratequality",
        "provenance": provenance("ratequality", argv),
        "quick": bool(quick),
        "settings": {
            "target_stsim": TARGET,
            "band": "full (band limit none)",
            "velocity_mm_s": 50.0,
            "real_rate_hz": REAL_RATE_HZ,
            "metric_rate_hz": metrics.METRIC_RATE_HZ,
        },
        "anchors": list(ANCHORS),
        "skipped": skipped,
        "kinds": kinds,
        "textures": rows,
        "perceptual_at_floor": {t: v for t, v in at_floor.items() if v is not None},
    }
    result["summary"] = summary(result)
    return result


def _perceptual_at_floor(texture: Any, rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The perceptual quantizer at the smallest size any other method reaches unnoticed
    (D < 1): the finest step that fits that size (rate control ``size:``), and its D."""
    from experiment.codec import ratecontrol
    from experiment.errors import VibrotexError

    others = [
        r["undetectable"] for r in rows if r.get("undetectable") and r["method"] != "perceptual"
    ]
    if not others or not any(r["method"] == "perceptual" for r in rows):
        return None
    floor = min(u["ratio"] for u in others)
    base, parameter, _, _ = METHODS["perceptual"]
    probe = _params(base, parameter, base[parameter])
    try:
        out = ratecontrol.search(texture, probe, ratecontrol.Target("size", 100.0 * floor))
    except VibrotexError as exc:
        return {"floor_ratio": floor, "reached": False, "reason": exc.message}
    point = _measure(texture, out.params)
    return {
        "floor_ratio": floor,
        "reached": True,
        parameter: out.value,
        **point,
        "undetectable": point["observer_d"] < 1.0,
    }


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """Per texture, the smallest file at ST-SIM >= 0.95 over the methods; the goals."""
    out: dict[str, Any] = {}
    for t, rows in result["textures"].items():
        met = [r for r in rows if r.get("at_target")]
        best = min(met, key=lambda r: r["at_target"]["ratio"], default=None)
        entry: dict[str, Any] = {
            "smallest_at_target": None
            if best is None
            else {"method": best["method"], **best["at_target"]},
        }
        und = [r for r in rows if r.get("undetectable")]
        if und:
            small = min(und, key=lambda r: r["undetectable"]["ratio"])
            entry["smallest_undetectable"] = {"method": small["method"], **small["undetectable"]}
            perc = next((r for r in und if r["method"] == "perceptual"), None)
            others = [r for r in und if r["method"] != "perceptual"]
            if perc is not None and others:
                floor = min(r["undetectable"]["ratio"] for r in others)
                entry["perceptual_undetectable_vs_best_other"] = (
                    perc["undetectable"]["ratio"] / floor
                )
        at_floor = result.get("perceptual_at_floor", {}).get(t)
        if at_floor is not None:
            entry["perceptual_at_floor"] = at_floor
        out[t] = entry
    floors = result.get("perceptual_at_floor", {})
    if floors:
        out["goal_synthetic_perceptual"] = {
            "goal": "D < 1 at the smallest size any other method reaches with D < 1",
            "observer_d": {t: v.get("observer_d") for t, v in floors.items()},
            "met": all(v.get("undetectable", False) for v in floors.values()),
        }
    real = result["textures"].get(Path(REAL_FILE).stem)
    if real:
        perc = next((r for r in real if r["method"] == "perceptual"), None)
        if perc and perc.get("at_target"):
            a = perc["at_target"]
            out["goal_real_perceptual"] = {
                "goal": "ST-SIM >= 0.95 at <= 7 % of the 16-bit original",
                "ratio": a["ratio"],
                "stsim": a["stsim"],
                "met": a["ratio"] <= 0.07 and (a["stsim"] or 0) >= TARGET,
            }
    return out


# --------------------------------------------------------------------------- reporting


def _pct(x: float | None) -> str:
    return fmt(x, ".2f", scale=100.0)


def report_markdown(result: dict[str, Any]) -> str:
    """The rate-quality table: per texture, every method at ST-SIM 0.95, then the anchors."""
    prov = result["provenance"]
    lines = [
        "## Rate against quality" + (" (quick)" if result["quick"] else ""),
        "",
        f"vibrotex {prov['vibrotex']} (codec {prov['codec_version']}), commit "
        f"{(prov['git_commit'] or 'unknown')[:10]}{' (dirty)' if prov['git_dirty'] else ''}; "
        f"{prov['utc']}. Every component kept (band limit none). Size = the whole .vtc file "
        "(header included) / the 16-bit original. ST-SIM and SPQI: vibromaf at 8 kHz "
        "(profiles played at 50 mm/s). D: the simulated participant's pooled difference in "
        "JNDs (criterion D < 1, stricter than the simulated participant's t-test).",
        "",
    ]
    for s in result["skipped"]:
        lines += [f"Skipped {s['texture']}: {s['reason']}.", ""]
    for t, rows in result["textures"].items():
        lines += [f"### {t}", ""]
        table = []
        for r in rows:
            if r.get("not_applicable"):
                table.append([r["method"], "n/a", "", "", "", "", "", "", r["not_applicable"]])
                continue
            a = r.get("at_target") or {}
            u = r.get("undetectable") or {}
            table.append(
                [
                    r["method"],
                    _pct(a.get("ratio")),
                    fmt(a.get(r["parameter"]), ".4g"),
                    fmt(a.get("stsim"), ".4f"),
                    fmt(a.get("spqi"), ".3f"),
                    fmt(a.get("snr_db"), ".2f"),
                    fmt(a.get("observer_d"), ".2f"),
                    _pct(u.get("ratio")) if u else ("n/a" if t in SYNTHETIC else ""),
                    a.get("coder", ""),
                ]
            )
        for anc in result["anchors"]:
            lo, hi = anc["ratio_lo"], anc["ratio_hi"]
            size = f"{100 * lo:.0f}" if lo == hi else f"{100 * lo:.0f}-{100 * hi:.0f}"
            table.append([anc["name"], size, "", "not published", "", "", "", "", anc["claim"]])
        lines.append(
            markdown_table(
                [
                    "method",
                    "size % at ST-SIM 0.95",
                    "parameter",
                    "ST-SIM",
                    "SPQI",
                    "SNR dB",
                    "D",
                    "size % at D < 1",
                    "coder / note",
                ],
                table,
                align="lrrrrrrrl",
            )
        )
        lines.append("")
    lines += _summary_lines(result["summary"])
    return "\n".join(lines) + "\n"


def _summary_lines(summ: dict[str, Any]) -> list[str]:
    lines = ["### Summary", ""]
    for t, e in summ.items():
        if t.startswith("goal_"):
            continue
        b = e.get("smallest_at_target")
        text = f"- {t}: smallest file at ST-SIM >= {TARGET:g}: "
        text += "none" if b is None else f"{b['method']}, {100 * b['ratio']:.2f} %"
        u = e.get("smallest_undetectable")
        if u:
            text += f"; smallest with D < 1: {u['method']}, {100 * u['ratio']:.2f} %"
        rel = e.get("perceptual_undetectable_vs_best_other")
        if rel is not None:
            text += f" (perceptual at {rel:.2f}x the best other method's)"
        at = e.get("perceptual_at_floor")
        if at is not None and at.get("reached"):
            verdict = "not detectable" if at["undetectable"] else "DETECTABLE"
            text += (
                f"; perceptual within that size ({100 * at['floor_ratio']:.2f} %): "
                f"{100 * at['ratio']:.2f} %, D = {at['observer_d']:.2f}, {verdict}"
            )
        elif at is not None:
            text += f"; perceptual cannot fit {100 * at['floor_ratio']:.2f} %"
        lines.append(text + ".")
    g = summ.get("goal_synthetic_perceptual")
    if g:
        ds = ", ".join(f"{t} {d:.2f}" for t, d in g["observer_d"].items() if d is not None)
        lines.append(
            f"- goal ({g['goal']}, synthetic profiles, perceptual): D = {ds}: "
            f"{'met' if g['met'] else 'NOT met'}."
        )
    g = summ.get("goal_real_perceptual")
    if g:
        lines.append(
            f"- goal ({g['goal']}, real recording, perceptual): {100 * g['ratio']:.2f} % at "
            f"ST-SIM {g['stsim']:.4f}: {'met' if g['met'] else 'NOT met'}."
        )
    return lines


_COLOURS = {
    "linear (paper)": "tab:blue",
    "linear (mid-tread)": "tab:cyan",
    "log": "tab:green",
    "threshold": "tab:orange",
    "threshold+linear (b0 = 0)": "tab:brown",
    "perceptual": "tab:red",
}


def plot(result: dict[str, Any], path: str | Path | None = None) -> Any:
    """ST-SIM against size, one panel a texture, every method and the anchors.

    Returns the matplotlib figure; with ``path`` also saves it (format from the suffix).
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    names = list(result["textures"])
    cols = min(2, max(1, len(names)))
    nrows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(6.0 * cols, 4.2 * nrows), squeeze=False)
    for ax, t in zip(axes.ravel(), names, strict=False):
        for r in result["textures"][t]:
            pts = [p for p in r.get("points", []) if p.get("stsim") is not None]
            if not pts:
                continue
            pts.sort(key=lambda p: p["ratio"])
            colour = _COLOURS.get(r["method"], "k")
            ax.plot(
                [100 * p["ratio"] for p in pts],
                [p["stsim"] for p in pts],
                "-o",
                ms=3,
                lw=1.2,
                color=colour,
                label=r["method"],
            )
            a = r.get("at_target")
            if a and a.get("stsim") is not None:
                ax.plot([100 * a["ratio"]], [a["stsim"]], "*", ms=11, color=colour, mec="k")
        seed, vcpwq = result["anchors"]
        ax.axvspan(100 * seed["ratio_lo"], 100 * seed["ratio_hi"], color="0.85", zorder=0)
        ax.axvline(100 * vcpwq["ratio_lo"], color="0.3", ls=":", lw=1.2)
        ax.axhline(TARGET, color="0.5", ls="--", lw=0.8)
        ax.text(100 * seed["ratio_lo"] * 1.03, 0.52, "seed paper\n10-20 %", fontsize=7)
        ax.text(100 * vcpwq["ratio_lo"] * 0.97, 0.52, "VC-PWQ ~10x", fontsize=7, ha="right")
        ax.set_xscale("log")
        ax.set_ylim(0.5, 1.005)
        ax.set_xlabel("file size, % of the 16-bit original (header included)")
        ax.set_ylabel("ST-SIM (vibromaf, 8 kHz)")
        ax.set_title(t if len(t) < 30 else "real recording (10 kHz)", fontsize=10)
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    for ax in axes.ravel()[len(names) :]:
        ax.set_visible(False)
    labels: dict[str, Any] = {}
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    fig.suptitle("Rate against quality, every component kept; star: smallest file at ST-SIM 0.95")
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.legend(list(labels.values()), list(labels), loc="lower center", ncol=6, fontsize=8)
    if path is not None:
        fig.savefig(
            path, dpi=120, metadata={"Software": None} if str(path).endswith(".png") else None
        )
    return fig


def plot_svg(result: dict[str, Any]) -> str:
    """:func:`plot` as inline SVG markup (no XML declaration), for the documentation."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig = plot(result)
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": "vibrotex", "svg.fonttype": "none"}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None})
    plt.close(fig)
    text = buf.getvalue()
    return text[text.index("<svg") :]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.bench_ratequality [--quick] [--json] [--out FILE] [--plot FILE]``."""
    parser = bench_parser("bench_ratequality", __doc__.splitlines()[0])
    parser.add_argument("--plot", metavar="FILE", help="also draw the figure (.png or .svg)")
    args = parser.parse_args(argv)
    check_out(args.out)
    check_out(args.plot)
    patterns = [p.strip() for p in args.cases.split(",") if p.strip()] if args.cases else None
    cmd = ["python -m benchmarks.bench_ratequality", *(sys.argv[1:] if argv is None else argv)]
    result = run(quick=args.quick, patterns=patterns, argv=cmd)
    if args.plot:
        from matplotlib import pyplot as plt

        plt.close(plot(result, args.plot))
    emit(result, report_markdown(result), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(bench_main(main))
