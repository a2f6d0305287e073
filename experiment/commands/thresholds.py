"""``vibrotex thresholds DATA_DIR -o CURVE.csv``: fit detection thresholds, write the curve.

Thin glue over :mod:`analysis.thresholds` (imported inside the handler): every threshold
session of the dataset, one fit per participant and frequency, the group curve (the median),
written as a threshold-curve CSV that ``vibrotex compress --curve`` and a protocol's
``codec.curve`` read.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from experiment.errors import InputError
from experiment.fileio import atomic_write


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``thresholds`` subcommand."""
    p = sub.add_parser(
        "thresholds",
        help="fit detection thresholds of threshold sessions and write the curve the codec uses",
        description="Fit, per participant and frequency, the detection threshold of every "
        "threshold session (task: threshold) in a Psych-DS dataset: the QUEST+ posterior mean "
        "with its 95 % credible interval, or for a staircase a maximum-likelihood fit of the "
        "psychometric function with its 95 % profile-likelihood interval. The group curve is "
        "the median over participants. Writes a threshold-curve CSV "
        "(data_schema/threshold_curve.schema.json) with its provenance.",
    )
    p.add_argument("data_dir", metavar="DATA_DIR", help="Psych-DS dataset directory (holds data/)")
    p.add_argument(
        "-o", "--output", required=True, metavar="CURVE.csv", help="the curve file to write"
    )
    p.add_argument(
        "--participant", metavar="ID", help="only this participant (default: every participant)"
    )
    p.add_argument(
        "--json", action="store_true", help="print every fit and the curve as one JSON object"
    )
    p.add_argument("--plot", metavar="FILE", help="write the figure to FILE (.png or .svg)")
    p.add_argument(
        "--reference",
        metavar="NAME|CSV",
        help="a curve to draw dashed in the figure (default: none)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no warnings on stderr")
    p.set_defaults(func=run_thresholds)


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse unwritable outputs before any work."""
    from analysis.threshold_plots import PLOT_FORMATS
    from experiment.outputs import check_outputs

    if not args.output.lower().endswith(".csv"):
        raise InputError("-o: the curve file must end in .csv", path=args.output)
    if args.plot and Path(args.plot).suffix.lower() not in PLOT_FORMATS:
        raise InputError(f"--plot file must end in {' or '.join(PLOT_FORMATS)}", path=args.plot)
    check_outputs(
        (("-o", args.output), ("--plot", args.plot)),
        inputs=(args.data_dir, args.reference),
        datasets=(args.data_dir,),
    )


def run_thresholds(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex thresholds``."""
    from analysis.load import grouped
    from analysis.thresholds import curve_csv, fit_dataset, result_json
    from experiment.codec.threshold import load_curve, parse_curve

    _check_outputs(args)
    reference = None
    if args.reference:
        reference = (f"reference: {args.reference}", load_curve(args.reference))
    if args.participant is not None:
        from experiment.session.storage import file_label

        file_label(args.participant, "participant")
    result = fit_dataset(args.data_dir, participant=args.participant)
    text = curve_csv(result)
    parse_curve(text, name=args.output)  # the file must load as a curve (and fit its schema)
    if args.plot:
        from analysis.threshold_plots import plot_curve

        plot_curve(result, args.plot, reference=reference)
    atomic_write(args.output, text)
    if not args.quiet:
        for line in grouped(list(result.problems)):
            print(f"vibrotex: {line}", file=sys.stderr)
        note = _band_note(result)
        if note:
            print(f"vibrotex: note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(result_json(result, args.output), indent=1, allow_nan=False))
    else:
        _print(result)
    if not args.quiet:
        sim = " (SIMULATED participants)" if result.simulated else ""
        print(
            f"vibrotex: wrote {args.output}: {len(result.points)} frequencies, "
            f"{len(result.participants)} participant(s){sim}"
            + (f"; figure {args.plot}" if args.plot else ""),
            file=sys.stderr,
        )
    return 0


def _band_note(result) -> str | None:  # noqa: ANN001 - analysis.thresholds.CurveResult
    """A note when the curve stops below the codec's default band edge (its skin limit):
    above its last frequency the codec holds that threshold
    (:func:`experiment.codec.scene.curve_coverage_note` says so again where it is used)."""
    from experiment.codec.pipeline import CodecParams

    edge = CodecParams.__dataclass_fields__["skin_limit_hz"].default
    if not result.points or edge is None or result.points[-1].frequency_hz >= edge:
        return None
    last = result.points[-1].frequency_hz
    return (
        f"the curve ends at {last:g} Hz, below the codec's band edge of {edge:g} Hz: above "
        f"{last:g} Hz the codec holds its last threshold, where the skin's rises; measure up "
        f"to {edge:g} Hz to truncate there by measurement"
    )


def _print(result) -> None:  # noqa: ANN001 - analysis.thresholds.CurveResult
    subjects = sorted({t.subject for t in result.fits})
    freqs = [p.frequency_hz for p in result.points]
    print(f"thresholds (dB re 1 um peak), {result.fits[0].estimator}; {result.ci}")
    print(f"{'participant':<12}" + "".join(f"{f:>9g}" for f in freqs))
    for s in subjects:
        by_f = {t.frequency_hz: t for t in result.fits if t.subject == s}
        cells = "".join(
            f"{by_f[f].threshold_db:>9.1f}" if f in by_f else f"{'-':>9}" for f in freqs
        )
        print(f"{s:<12}{cells}")
    label = "group" if len(subjects) > 1 else "curve"
    print(f"{label:<12}" + "".join(f"{p.threshold_db:>9.1f}" for p in result.points))
    print(
        f"{'  interval':<12}"
        + "".join(f"{f'{p.ci_low_db:.0f}..{p.ci_high_db:.0f}':>9}" for p in result.points)
    )
