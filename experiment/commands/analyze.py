"""``vibrotex analyze DATA_DIR``: significance tables, acceptable levels and plots.

Thin glue over :mod:`analysis` (imported inside the handler). Settings come from the
sessions' metadata (``analysis`` key) and are overridden by the flags.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from experiment.errors import InputError
from experiment.fileio import atomic_write


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``analyze`` subcommand."""
    p = sub.add_parser(
        "analyze",
        help="analyse a Psych-DS dataset: paired t-tests, acceptable levels, tables, plots",
        description="Analyse every session under a Psych-DS dataset directory: per texture x "
        "method a repeated-measures ANOVA, paired t-tests of each level against the "
        "uncompressed reference (one-sided by default, adjusted over the levels), Wilcoxon "
        "and TOST, the acceptable compression level by the paper, sequence and equivalence "
        "rules, the pair-order effect and, on request, ordinal and mixed models.",
    )
    p.add_argument(
        "data_dir",
        metavar="DATA_DIR",
        help="Psych-DS dataset directory (holds data/); with --columns, an exported CSV "
        "file or a folder of them",
    )
    p.add_argument(
        "--format",
        choices=("markdown", "latex", "csv", "json"),
        default=None,
        help="output format (default: from the --out extension .md/.tex/.csv/.json, "
        "else markdown); must agree with the --out extension",
    )
    p.add_argument(
        "--correction",
        choices=("holm", "bonferroni", "fdr_bh", "none"),
        help="p adjustment over the levels of a texture x method "
        "(default: the protocol's setting, else holm)",
    )
    p.add_argument("--alpha", type=float, help="significance level (default: protocol, else 0.05)")
    p.add_argument(
        "--alternative",
        choices=("greater", "two-sided"),
        help="H1 of the t and Wilcoxon tests: greater = compressed rated more different than "
        "the reference pairs (default: the protocol's, else greater)",
    )
    p.add_argument(
        "--rule",
        choices=("paper", "sequence", "equivalence"),
        help="acceptable-level rule the tables lead with and the figure marks; every rule is "
        "reported (default: the protocol's, else paper)",
    )
    p.add_argument(
        "--models",
        metavar="LIST",
        default="none",
        help="second opinions fitted to the trial-level ratings: ordinal, mixed, "
        "ordinal,mixed, all or none (default: none; they take seconds on a large study)",
    )
    p.add_argument(
        "--columns",
        metavar="SPEC",
        help="read exported ratings (PsychoPy, jsPsych, ...): field=column pairs such as "
        "subject=participant,rating=response, or a YAML column map (.yaml) "
        "(default: DATA_DIR is a vibrotex Psych-DS dataset)",
    )
    p.add_argument(
        "--margin",
        type=float,
        dest="equivalence_margin",
        help="TOST equivalence margin in scale points (default: protocol, else 0.5)",
    )
    p.add_argument(
        "--study",
        metavar="NAME",
        help="analyse this study only (default: the dataset's one study; a dataset that mixes "
        "studies is refused)",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        help="write the table to FILE, ending in .md, .markdown, .tex, .csv or .json "
        "(default: stdout)",
    )
    p.add_argument("--plot", metavar="FILE", help="write the figure to FILE (.png or .svg)")
    p.add_argument(
        "--power", action="store_true", help="also report the power the data gave (per level)"
    )
    p.add_argument("--dz", type=float, default=0.5, help="target d_z for --power (default: 0.5)")
    p.add_argument(
        "--target-power",
        type=float,
        default=0.8,
        help="power for the detectable d_z of --power (default: 0.8)",
    )
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 2 if any data file is bad, instead of analysing the rest",
    )
    p.add_argument(
        "--include-simulated",
        action="store_true",
        help="analyse simulated or mixed sessions together with people's (default: refuse "
        "such a mixture; the outputs then name them)",
    )
    p.add_argument(
        "--exclude",
        metavar="ID[,ID...]",
        type=_ids,
        default=(),
        help="leave these participants out (comma-separated ids; an id that no data file "
        "has is an error); the outputs record them (default: none)",
    )
    p.add_argument(
        "--pool-stimuli",
        action="store_true",
        help="analyse a condition that sessions presented as different stimuli (the "
        "protocol, a texture or vibrotex changed between them) as one condition (default: "
        "refuse such a dataset)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no warnings or progress on stderr")
    p.set_defaults(func=run_analyze)


_SUFFIX_FORMAT = {
    ".md": "markdown",
    ".markdown": "markdown",
    ".tex": "latex",
    ".csv": "csv",
    ".json": "json",
}


def output_format(fmt: str | None, out: str | None) -> str:
    """The format to write: ``--format``, else inferred from the ``--out`` extension, else
    Markdown. An ``--out`` extension that names no format, or another format than
    ``--format``, is refused (:class:`InputError`)."""
    if out is None:
        return fmt or "markdown"
    suffix = Path(out).suffix.lower()
    inferred = _SUFFIX_FORMAT.get(suffix)
    if inferred is None:
        known = ", ".join(sorted(set(_SUFFIX_FORMAT)))
        what = f"extension {suffix}" if suffix else "no extension"
        raise InputError(
            f"--out: {what} names no output format; use one of {known} "
            "(markdown, latex, csv, json)",
            path=out,
        )
    if fmt is not None and fmt != inferred:
        raise InputError(
            f"--format {fmt} does not match the --out extension {suffix} ({inferred}); "
            "change one of them",
            path=out,
        )
    return inferred


def _models(text: str) -> tuple[str, ...]:
    """``--models`` value -> model names (``all``, ``none`` or a comma list)."""
    names = ("ordinal", "mixed")
    parts = [t.strip() for t in text.split(",") if t.strip()]
    if parts == ["all"]:
        return names
    if parts in ([], ["none"]):
        return ()
    bad = [t for t in parts if t not in names]
    if bad:
        raise InputError(f"--models: unknown model {bad[0]!r}; choose ordinal, mixed, all or none")
    return tuple(n for n in names if n in parts)


def _ids(text: str) -> tuple[str, ...]:
    """``--exclude`` value -> participant ids (comma-separated, blanks ignored)."""
    ids = tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    if not ids:
        raise argparse.ArgumentTypeError("give one or more participant ids, e.g. P03,P07")
    return ids


#: The flag of each analysis setting that is not spelt as its key.
_FLAGS = {"equivalence_margin": "--margin"}


def _atomic_write(path: Path, text: str) -> None:
    atomic_write(path, text)


def run_analyze(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex analyze``."""
    from analysis.columns import column_map, load_export
    from analysis.load import check_setting, grouped, load_dataset
    from analysis.plots import PLOT_FORMATS, plot_study
    from analysis.summary import power_rows, summarize
    from analysis.tables import provenance, render
    from experiment.outputs import check_outputs

    if args.plot and Path(args.plot).suffix.lower() not in PLOT_FORMATS:
        raise InputError(f"--plot file must end in {' or '.join(PLOT_FORMATS)}", path=args.plot)
    # Checked before any work, so that one output is never written without the other, and
    # none replaces what is read (an imported file, the column map, a session's files).
    check_outputs(
        (("--out", args.out), ("--plot", args.plot)),
        inputs=(args.data_dir, args.columns),
        datasets=(args.data_dir,),
    )
    fmt = output_format(args.format, args.out)
    if not (args.dz > 0 and args.dz < 100):
        raise InputError(f"--dz must be a positive effect size, got {args.dz}")
    if not 0 < args.target_power < 1:
        raise InputError(f"--target-power must be between 0 and 1, got {args.target_power}")
    models = _models(args.models)
    cmap = column_map(args.columns) if args.columns else None
    tty = sys.stderr.isatty() and not args.quiet

    def progress(i: int, n: int, name: str) -> None:
        if tty:
            print(
                f"\rloading {i}/{n} {name[:60]:<60}",
                end="" if i < n else "\n",
                file=sys.stderr,
                flush=True,
            )

    overrides = {
        "alpha": args.alpha,
        "correction": args.correction,
        "equivalence_margin": args.equivalence_margin,
        "alternative": args.alternative,
        "rule": args.rule,
    }
    for key, value in overrides.items():  # before any file is read; the error names the flag
        if value is not None:
            try:
                check_setting(key, value)
            except InputError as exc:
                raise InputError(f"{_FLAGS.get(key, '--' + key)}: {exc.message}") from None
    if cmap is not None:
        ds = load_export(
            args.data_dir, cmap, overrides=overrides, progress=progress, exclude=args.exclude
        )
    else:
        ds = load_dataset(
            args.data_dir,
            overrides=overrides,
            progress=progress,
            include_simulated=args.include_simulated,
            study=args.study,
            pool_stimuli=args.pool_stimuli,
            exclude=args.exclude,
        )
    bad = [p for p in ds.problems if p.severity == "error"]
    if not args.quiet:
        for line in grouped(ds.problems):
            print(f"vibrotex: {line}", file=sys.stderr)
    if bad and args.strict:
        raise InputError(f"{len(bad)} bad data file(s) (--strict); first: {bad[0]}")
    result = summarize(ds, models=models)
    pw = power_rows(result, target_dz=args.dz, power=args.target_power) if args.power else None
    prov = provenance(ds)
    text = render(fmt, result, prov, ds.problems, pw)
    # the figure first (the slow part), then the tables: an interrupted analysis leaves
    # either neither new file or both, never new tables beside an old figure
    if args.plot:
        plot_study(result, args.plot)
    if args.out:
        _atomic_write(Path(args.out), text)
    else:
        sys.stdout.write(text)
    if not args.quiet:
        for written in (args.plot, args.out):
            if written:
                print(f"vibrotex: wrote {written}", file=sys.stderr)
    if not args.quiet:
        n_sub = len({s.subject for s in ds.sessions})
        print(
            f"vibrotex: analysed {len(ds.sessions)} session(s) of {n_sub} participant(s); "
            f"{len(bad)} bad file(s) left out",
            file=sys.stderr,
        )
        if ds.origin_text():
            print(f"vibrotex: {ds.origin_text()}", file=sys.stderr)
    return 0
