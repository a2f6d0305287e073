"""Codec benchmark: speed, size and error of every method and level (issue 2, section 6).

For each case (a texture, a method and level, a band) it reports the encode and decode time,
the sizes (``ratio`` = .vtc bytes / 16-bit original, ``ratio_in_band``, ``paper_ratio``), and
the error (SNR, maximum absolute error, perceptual error components), using
:func:`experiment.codec.pipeline.compress` (which also checks that decoding is bit exact).

What is measured lives in :mod:`benchmarks.codec_cases` (the textures, the cases and their
bands, the baselines, the stage breakdown) and :mod:`benchmarks.codec_entropy` (the
entropy-coder comparison); how it is reported, in :mod:`benchmarks.codec_report` (the summary
against the goal and the markdown tables, :func:`report_markdown`). This module runs them
and assembles the result object (:func:`run`, printed by ``--json``). The key figure is

    encode_decode_vs_dct = (encode time + decode time) / (bare DCT + IDCT time)

timed in interleaved rounds (one batch of the bare DCT + IDCT, one of ``encode``, one of
``decode`` per round, :func:`benchmarks.common.interleaved`), so that the ratio compares
calls made within milliseconds of each other on a shared machine; the figure is the median
over rounds (``_min`` variants: the ratio of the minima). The goal of issue 2 is <= 2 for a
20,000-sample profile.

Run ``python -m benchmarks.bench_codec [--quick] [--json] [--out FILE]`` or
``vibrotex bench``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .codec_cases import (  # noqa: E402
    LEVELS,
    LOSSLESS_TIMING,
    REAL_FILE,
    REAL_RATE_HZ,
    REAL_UNIT,
    SHIFTS_DB,
    STAGE_CASES,
    SYNTHETIC,
    TIMING,
    BenchTexture,
    Case,
    Spec,
    baselines,
    build_cases,
    case_record,
    case_specs,
    dct_idct_timing,
    int16_original,
    load_textures,
    matches,
    stage_breakdown,
    stage_params,
)
from .codec_entropy import (  # noqa: E402
    ENTROPY_SIZES,
    bitarray_encode,
    canonical_codes,
    decodetree_decode,
    entropy_comparison,
    numpy_encode_mask,
    numpy_encode_words,
)
from .codec_report import midtread_vs_paper, report_markdown, summary  # noqa: E402
from .common import (  # noqa: E402
    Progress,
    bench_main,
    bench_parser,
    check_out,
    emit,
    provenance,
    ratio,
)

__all__ = [
    "LEVELS",
    "SHIFTS_DB",
    "Spec",
    "Case",
    "case_specs",
    "build_cases",
    "int16_original",
    "baselines",
    "canonical_codes",
    "numpy_encode_mask",
    "numpy_encode_words",
    "bitarray_encode",
    "decodetree_decode",
    "entropy_comparison",
    "stage_breakdown",
    "midtread_vs_paper",
    "run",
    "report_markdown",
    "main",
]


def _texture_records(
    tex: BenchTexture,
    cases: Sequence[Case],
    timing: dict[str, Any],
    base_timing: dict[str, Any],
    lossless_timing: dict[str, Any],
    bar: Progress,
) -> list[dict[str, Any]]:
    """The cases of one texture, between its baselines and a second bare DCT + IDCT.

    The second timing (``dct_idct_drift``) shows how much the machine's speed moved while
    the cases ran; the baselines are stored on ``tex``.
    """
    tex.baseline = baselines(tex.texture.values, base_timing, lossless_timing)
    bar.step(f"{tex.name}: baselines")
    records = []
    for case in cases:
        records.append(case_record(case, tex, timing))
        bar.step(case.id)
    after = dct_idct_timing(tex.texture.values, base_timing)
    bar.step(f"{tex.name}: baseline again")
    tex.baseline = tex.baseline | {
        "source": tex.source,
        "kind": tex.texture.kind,
        "dct_idct_after_s": after.median_s,
        "dct_idct_drift": ratio(after.median_s, tex.baseline["dct_idct_s"]),
    }
    return records


def _stage_rows(
    wood: BenchTexture,
    stage_specs: Sequence[tuple[str, str]],
    timing: dict[str, Any],
    bar: Progress,
) -> list[dict[str, Any]]:
    """The stage breakdowns ``(spec, band)`` on wood, one row each."""
    rows = []
    for spec, band in stage_specs:
        row = stage_breakdown(wood.texture, stage_params(spec, band), timing)
        rows.append({"id": f"stages/{spec}@{band}", "spec": spec, "band": band, **row})
        bar.step(f"stages/{spec}@{band}")
    return rows


def run(
    *,
    quick: bool = False,
    patterns: Sequence[str] | None = None,
    progress: bool | None = None,
    argv: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run the codec benchmark; return the JSON-able result object.

    Parameters
    ----------
    quick : bool
        Reduced case set and fewer, shorter timing batches (under 30 s on 2 shared cores).
    patterns : sequence of str, optional
        Shell patterns; only cases (``<texture>/<spec>@<band>``) and entropy rows
        (``entropy/<n>``) whose id matches one are run. Baselines are measured for every
        texture that has a case.
    progress : bool, optional
        Show a progress line on stderr (default: when stderr is a terminal).
    """
    timing = TIMING[bool(quick)]
    base_timing = timing | {"repeats": 2 * timing["repeats"] + 1}
    lossless_timing = LOSSLESS_TIMING[bool(quick)]
    names = [*SYNTHETIC, Path(REAL_FILE).stem]
    cases = build_cases(names, quick, patterns)
    wanted = [n for n in names if any(c.texture == n for c in cases)]
    entropy_ids = [f"entropy/{n}" for n in ENTROPY_SIZES]
    entropy_sizes = [
        n for n, i in zip(ENTROPY_SIZES, entropy_ids, strict=True) if matches(i, patterns)
    ]
    stage_specs = [
        (spec, band)
        for spec, band in (STAGE_CASES[:2] if quick else STAGE_CASES)
        if matches(f"stages/{spec}@{band}", patterns)
    ]
    if (entropy_sizes or stage_specs) and "wood" not in wanted:
        wanted.insert(0, "wood")  # the entropy-coder comparison runs on wood
    skipped: list[dict] = []
    texs = load_textures(wanted, skipped)
    records: list[dict[str, Any]] = []
    bar = Progress(
        len(cases) + 2 * len(texs) + len(stage_specs) + (1 if entropy_sizes else 0),
        enabled=progress,
        label="bench codec ",
    )
    for tex in texs:
        my = [c for c in cases if c.texture == tex.name]
        if my:
            records += _texture_records(tex, my, timing, base_timing, lossless_timing, bar)
    stage_rows: list[dict[str, Any]] = []
    wood = next((t for t in texs if t.name == "wood"), None)
    if wood is not None:
        stage_rows = _stage_rows(wood, stage_specs, timing, bar)
    entropy_rows: list[dict[str, Any]] = []
    if entropy_sizes:
        wood = next((t for t in texs if t.name == "wood"), None)
        if wood is not None:
            entropy_rows = entropy_comparison(wood.texture, entropy_sizes, timing)
        bar.step("entropy coder comparison")
    bar.close()
    return {
        "benchmark": "codec",
        "provenance": provenance("codec", argv),
        "quick": bool(quick),
        "settings": {
            "case_timing": timing,
            "baseline_timing": base_timing,
            "lossless_timing": lossless_timing,
            "textures": {t.name: t.source for t in texs},
            "synthetic_seed": 0,
            "real_rate_hz": REAL_RATE_HZ,
            "real_unit": REAL_UNIT,
            "patterns": list(patterns) if patterns else None,
        },
        "skipped": skipped,
        "baselines": {t.name: t.baseline for t in texs if t.baseline},
        "cases": records,
        "midtread_vs_paper": midtread_vs_paper(records),
        "entropy_coder": entropy_rows,
        "stages": stage_rows,
        "summary": summary(records),
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.bench_codec [--quick] [--json] [--out FILE]``."""
    args = bench_parser("bench_codec", __doc__.splitlines()[0]).parse_args(argv)
    check_out(args.out)
    patterns = [p.strip() for p in args.cases.split(",") if p.strip()] if args.cases else None
    cmd = ["python -m benchmarks.bench_codec", *(sys.argv[1:] if argv is None else argv)]
    result = run(quick=args.quick, patterns=patterns, argv=cmd)
    emit(result, report_markdown(result), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(bench_main(main))
