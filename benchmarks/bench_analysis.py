"""Analysis benchmark: a large study through ``vibrotex analyze`` (issue 6, section 4).

Study: 30 participants x 3 textures x 20 compressed conditions each x 10 repetitions
(18,000 compressed trials, plus 10 control pairs per texture and practice trials per
participant), planted effects from :mod:`analysis.synthetic`. ``--quick``: 10 participants,
4 repetitions.

Phases timed (median and minimum over repeats of the whole phase):

- ``load``: :func:`analysis.load.load_dataset` (every row parsed and validated against
  ``data_schema/trial.schema.json``, file checks, duplicates);
- ``summarize``: participant means, 60 paired t-tests + Wilcoxon + TOST + d_z CIs,
  9 repeated-measures ANOVAs, adjustments, the three acceptable-level rules and the
  pair-order effects;
- ``models``: the same with the second opinions of ``analyze --models all`` (an ordinal
  and a mixed model per texture x method, 9 of each), and each model alone;
- ``render``: all four table formats; ``plot``: the PNG figure.

Baselines, timed in the same run: ``pandas.read_csv`` of the same files without any
validation (for ``load``), and bare :func:`scipy.stats.ttest_rel` over the same 60
condition/reference pairs (for ``summarize``). Ratios are quoted, not absolute times: the
machine is shared.

The dataset is written with :func:`experiment.session.records.format_row` and :mod:`csv` directly
(the fsync-per-trial storage is the session runner's cost, not the analysis's).

Run ``python benchmarks/bench_analysis.py [--quick] [--json] [--out FILE]``.
"""

from __future__ import annotations

import csv
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .common import bench_parser, emit, fmt, markdown_table, provenance  # noqa: E402


def write_study(root: Path, participants: int, repetitions: int) -> int:
    """Write the planted study as a Psych-DS dataset; return the number of trial rows."""
    from analysis.synthetic import paper_like_design, planted_records, session_metadata
    from experiment.session.records import TRIAL_COLUMNS, format_row

    design = paper_like_design(n_conditions=20, accept_at=3)
    recs = planted_records(
        design,
        participants=participants,
        repetitions=repetitions,
        controls=repetitions,
        seed=2013,
        study="bench",
    )
    data = root / "data"
    data.mkdir(parents=True)
    (root / "dataset_description.json").write_text(
        json.dumps(
            {
                "@context": "https://schema.org/",
                "@type": "Dataset",
                "name": "bench",
                "description": "analysis benchmark",
                "variableMeasured": list(TRIAL_COLUMNS),
            }
        )
    )
    rows = 0
    for subj, rs in recs.items():
        stem = f"study-bench_subject-{subj}_session-1"
        with open(data / f"{stem}_data.csv", "w", encoding="utf-8", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(TRIAL_COLUMNS), lineterminator="\n")
            w.writeheader()
            for r in rs:
                w.writerow(format_row(r))
        rows += len(rs)
        (data / f"{stem}_session.json").write_text(json.dumps(session_metadata("bench", subj)))
    return rows


def _time(fn, repeats: int) -> tuple[float, float, Any]:
    out = None
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples), min(samples), out


def run(quick: bool) -> dict[str, Any]:
    import pandas as pd
    from scipy import stats

    from analysis.load import load_dataset
    from analysis.plots import plot_study
    from analysis.summary import summarize
    from analysis.tables import FORMATS, render
    from analysis.tables import provenance as table_prov

    participants, reps = (10, 4) if quick else (30, 10)
    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="vibrotex-bench-analysis-") as tmp:
        root = Path(tmp) / "ds"
        rows = write_study(root, participants, reps)
        files = sorted((root / "data").glob("*_data.csv"))
        t_csv, t_csv_min, _ = _time(lambda: [pd.read_csv(f) for f in files], repeats)
        t_load, t_load_min, ds = _time(lambda: load_dataset(root), repeats)
        t_sum, t_sum_min, res = _time(lambda: summarize(ds), repeats)
        t_mod, t_mod_min, res_m = _time(lambda: summarize(ds, models=("ordinal", "mixed")), repeats)
        t_ord, t_ord_min, _ = _time(lambda: summarize(ds, models=("ordinal",)), repeats)
        t_mix, t_mix_min, _ = _time(lambda: summarize(ds, models=("mixed",)), repeats)
        means = ds.trials.groupby(["condition", "subject"])["rating"].mean()
        ref = ds.trials[ds.trials["is_control"]].groupby(["texture", "subject"])["rating"].mean()
        pairs = [
            (means[c.condition].to_numpy(), ref[c.texture].to_numpy())
            for c in ds.conditions.itertuples()
            if c.method != "none"
        ]
        t_bare, t_bare_min, _ = _time(
            lambda: [stats.ttest_rel(x, y) for x, y in pairs], max(repeats, 3)
        )
        prov = table_prov(ds)
        t_render, t_render_min, _ = _time(
            lambda: [render(f, res, prov, ds.problems) for f in FORMATS], repeats
        )
        t_plot, t_plot_min, _ = _time(lambda: plot_study(res, Path(tmp) / "fig.png"), repeats)
    conds = sum(len(m.conditions) for m in res.methods)
    recovered = {
        rule: sum(
            1
            for m in res.methods
            if m.acceptable(rule).condition is not None
            and m.acceptable(rule).condition == m.conditions[2].condition
        )
        for rule in ("paper", "sequence", "equivalence")
    }
    disagree = sum(1 for n in res_m.notes if " model " in n and "t-test" in n)
    return {
        "benchmark": "analysis",
        "provenance": provenance("analysis"),
        "study": {
            "participants": participants,
            "textures": 3,
            "conditions_per_texture": 20,
            "repetitions": reps,
            "trial_rows": rows,
            "files": len(files),
            "tests": conds,
            "anovas": len(res.methods),
        },
        "seconds": {
            "read_csv_baseline": t_csv,
            "load": t_load,
            "bare_ttests": t_bare,
            "summarize": t_sum,
            "summarize_models": t_mod,
            "summarize_ordinal": t_ord,
            "summarize_mixed": t_mix,
            "render_all_formats": t_render,
            "plot_png": t_plot,
        },
        "seconds_min": {
            "read_csv_baseline": t_csv_min,
            "load": t_load_min,
            "bare_ttests": t_bare_min,
            "summarize": t_sum_min,
            "summarize_models": t_mod_min,
            "summarize_ordinal": t_ord_min,
            "summarize_mixed": t_mix_min,
            "render_all_formats": t_render_min,
            "plot_png": t_plot_min,
        },
        "ratios": {
            "load_vs_read_csv": t_load / t_csv,
            "summarize_vs_bare_ttests": t_sum / t_bare,
            "models_vs_summarize": t_mod / t_sum,
            "us_per_row_load": 1e6 * t_load / rows,
        },
        "check": {
            "paper_rule_recovers_planted_level": f"{recovered['paper']}/{len(res.methods)}",
            "sequence_rule_recovers_planted_level": f"{recovered['sequence']}/{len(res.methods)}",
            "equivalence_rule_recovers_planted_level": (
                f"{recovered['equivalence']}/{len(res.methods)}"
            ),
            "model_disagreements": disagree,
        },
        "repeats": repeats,
    }


def report_markdown(r: dict[str, Any]) -> str:
    """The markdown report of a result object (also of one read back from its JSON)."""
    s, m, q = r["seconds"], r["seconds_min"], r["ratios"]
    st = r["study"]
    head = (
        f"# Analysis benchmark\n\n{st['participants']} participants x {st['textures']} "
        f"textures x {st['conditions_per_texture']} conditions x {st['repetitions']} "
        f"repetitions: {st['trial_rows']} trial rows in {st['files']} files, "
        f"{st['tests']} level tests, {st['anovas']} ANOVAs; median of {r['repeats']}.\n"
    )
    rows = [
        ["read_csv (baseline)", fmt(s["read_csv_baseline"]), fmt(m["read_csv_baseline"]), ""],
        [
            "load + validate",
            fmt(s["load"]),
            fmt(m["load"]),
            f"{q['load_vs_read_csv']:.1f} x read_csv",
        ],
        ["bare ttest_rel (baseline)", fmt(s["bare_ttests"]), fmt(m["bare_ttests"]), ""],
        [
            "summarize",
            fmt(s["summarize"]),
            fmt(m["summarize"]),
            f"{q['summarize_vs_bare_ttests']:.0f} x bare t-tests",
        ],
    ]
    if "summarize_models" in s:  # results written before the models were benchmarked lack it
        rows += [
            [
                "summarize + ordinal + mixed models",
                fmt(s["summarize_models"]),
                fmt(m["summarize_models"]),
                f"{q['models_vs_summarize']:.1f} x summarize",
            ],
            ["summarize + ordinal", fmt(s["summarize_ordinal"]), fmt(m["summarize_ordinal"]), ""],
            ["summarize + mixed", fmt(s["summarize_mixed"]), fmt(m["summarize_mixed"]), ""],
        ]
    rows += [
        ["render 4 formats", fmt(s["render_all_formats"]), fmt(m["render_all_formats"]), ""],
        ["plot PNG", fmt(s["plot_png"]), fmt(m["plot_png"]), ""],
    ]
    return (
        head
        + "\n"
        + markdown_table(["phase", "median s", "min s", "ratio"], rows)
        + f"\n\nload: {q['us_per_row_load']:.0f} us per trial row; the planted level is "
        f"recovered in {_recovered(r['check'])} texture x method families.\n"
    )


def _recovered(check: dict[str, Any]) -> str:
    out = [f"{check['paper_rule_recovers_planted_level']} (paper rule)"]
    for rule in ("sequence", "equivalence"):
        key = f"{rule}_rule_recovers_planted_level"
        if key in check:
            out.append(f"{check[key]} ({rule} rule)")
    return ", ".join(out)


def main(argv: list[str] | None = None) -> int:
    args = bench_parser("bench_analysis", __doc__.splitlines()[0]).parse_args(argv)
    r = run(args.quick)
    emit(r, report_markdown(r), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
