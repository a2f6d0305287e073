"""The codec benchmark's reporting: the summary, and the markdown tables of a result.

:func:`midtread_vs_paper` and :func:`summary` derive the result's ``midtread_vs_paper`` and
``summary`` entries from the case records; :func:`report_markdown` turns a whole result
(:func:`benchmarks.bench_codec.run`) into the report that ``vibrotex bench`` prints, one
function a section. Column meanings are stated in the report itself.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any

from .codec_cases import BANDS
from .common import fmt, markdown_table, ratio

__all__ = [
    "ENTROPY_GOAL",
    "GOAL",
    "GOALS",
    "GOAL_N",
    "REAL_GOAL",
    "entropy_summary",
    "midtread_vs_paper",
    "report_markdown",
    "summary",
]

#: Goals of issue 13 for encode + decode against a bare DCT + IDCT, worst case over every
#: method and level on the three synthetic 20,000-sample profiles, per band.
GOALS = {"default": 1.3, "full": 3.0}
#: Goal of issue 2 (the median then); kept for the "within 2x" counts.
GOAL = 2.0
GOAL_N = 20_000
#: Entropy stage (zero map + symbol section) within this factor of K H0 on every index
#: stream with H0 >= ENTROPY_MIN_H0 bits a symbol.
ENTROPY_GOAL = 1.02
ENTROPY_MIN_H0 = 0.5
#: The real recording at the paper's L = 14 over the full band: at most this share.
REAL_GOAL = 0.0735


# ---------------------------------------------------------------------------------------------
# Derived entries of the result
# ---------------------------------------------------------------------------------------------


def midtread_vs_paper(cases: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Pair every ``midtread/L*`` case with its ``linear/L*`` (paper) twin: size, SNR, zeros."""
    by_id = {c["id"]: c for c in cases}
    rows = []
    for c in cases:
        if not c["spec"].startswith("midtread/"):
            continue
        twin = by_id.get(c["id"].replace("/midtread/", "/linear/", 1))
        if twin is None:
            continue
        rows.append(
            {
                "texture": c["texture"],
                "band": c["band"],
                "levels": c["levels"],
                "paper_bytes": twin["compressed_bytes"],
                "midtread_bytes": c["compressed_bytes"],
                "bytes_change": ratio(
                    c["compressed_bytes"] - twin["compressed_bytes"], twin["compressed_bytes"]
                ),
                "paper_snr_db": twin["snr_db"],
                "midtread_snr_db": c["snr_db"],
                "paper_zeros": twin["zero_components"],
                "midtread_zeros": c["zero_components"],
                "kept_components": c["kept_components"],
                "paper_perceptual_error_components": twin["perceptual_error_components"],
                "midtread_perceptual_error_components": c["perceptual_error_components"],
            }
        )
    return rows


def _calls(case: dict[str, Any]) -> int:
    """Function calls of one encode and one decode of a case (``function_calls``)."""
    return int(case["encode_calls"]) + int(case["decode_calls"])


def summary(cases: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per band, the speed goal on the synthetic 20,000-sample profiles (worst case and
    median); the entropy-stage goal; the real recording at L = 14; the paper ratio."""
    out: dict[str, Any] = {
        "goal": " and ".join(
            f"worst (encode + decode) <= {g:g} x (bare DCT + IDCT) in band {b}"
            for b, g in GOALS.items()
        )
        + f", over every case on the {GOAL_N}-sample synthetic profiles",
    }
    for band in BANDS:
        sel = [
            c
            for c in cases
            if c["band"] == band
            and c["kind"] == "profile"
            and c["n"] == GOAL_N
            and c["encode_decode_vs_dct"] is not None
        ]
        if not sel:
            continue
        goal = GOALS[band]
        vals = [c["encode_decode_vs_dct"] for c in sel]
        mins = [c["encode_decode_vs_dct_min"] for c in sel if c["encode_decode_vs_dct_min"]]
        worst = max(sel, key=lambda c: c["encode_decode_vs_dct"])
        row = {
            "cases": len(sel),
            "goal": goal,
            "median_encode_decode_vs_dct": statistics.median(vals),
            "max_encode_decode_vs_dct": worst["encode_decode_vs_dct"],
            "worst_case": worst["id"],
            "cases_within_goal": sum(v <= goal for v in vals),
            "goal_met": worst["encode_decode_vs_dct"] <= goal,
            "cases_within_2x": sum(v <= GOAL for v in vals),
            "median_encode_decode_vs_dct_min": statistics.median(mins) if mins else None,
            "max_encode_decode_vs_dct_min": max(mins) if mins else None,
            "cases_within_goal_min": sum(v <= goal for v in mins),
        }
        counted = [c for c in sel if c.get("encode_calls") is not None]
        if counted:
            most = max(counted, key=_calls)
            row["median_calls"] = statistics.median(_calls(c) for c in counted)
            row["max_calls"] = _calls(most)
            row["max_calls_case"] = most["id"]
            row["dct_idct_calls"] = most["dct_idct_calls"]
        disp = [c for c in sel if c.get("encode_display_vs_dct") is not None]
        if disp:
            wd = max(disp, key=lambda c: c["encode_display_vs_dct"])
            row["max_encode_display_vs_dct"] = wd["encode_display_vs_dct"]
            row["worst_display_case"] = wd["id"]
        out[band] = row
    out["entropy"] = entropy_summary(cases)
    real = [c for c in cases if c["kind"] == "time" and c["spec"] == "linear/L14"]
    for c in real:
        if c["band"] == "full":
            out["real_linear_L14_full"] = {
                "id": c["id"],
                "ratio": c["ratio"],
                "compressed_bytes": c["compressed_bytes"],
                "goal": REAL_GOAL,
                "goal_met": c["ratio"] <= REAL_GOAL,
            }
    paper = {}
    for c in cases:
        if c["spec"].startswith("linear/L") and c["spec"].count("/") == 1:
            paper[str(c["levels"])] = c["paper_ratio"]
    out["paper_ratio_linear"] = dict(sorted(paper.items(), key=lambda kv: int(kv[0])))
    return out


def entropy_summary(cases: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The entropy-stage goal: streams with H0 >= 0.5 bit within 2 % of K H0.

    ``attainable`` says whether any order-0 code can meet the goal on that stream: the
    minimax redundancy of coding K symbols of an unknown A-letter source is about
    (A - 1)/2 log2 K bits (Rissanen 1984; Krichevsky & Trofimov 1981), so a stream whose
    2 % margin, 0.02 K H0 bits, is below that cannot be within 2 % once the model travels.
    """
    rows = []
    for c in cases:
        ratio = c.get("entropy_vs_bound")
        h0 = c.get("index_entropy_bits") or 0.0
        if ratio is None or h0 < ENTROPY_MIN_H0 or c["entropy"] == "fixed":
            continue
        k = c["kept_components"]
        alphabet = (c.get("alphabet") or c["levels"] or 2) + 1
        regret = 0.5 * (alphabet - 1) * math.log2(max(k, 2))
        rows.append(
            {
                "id": c["id"],
                "kept_components": k,
                "h0_bits": h0,
                "entropy_vs_bound": ratio,
                "within_goal": ratio <= ENTROPY_GOAL,
                "attainable": (ENTROPY_GOAL - 1.0) * k * h0 >= regret,
            }
        )
    att = [r for r in rows if r["attainable"]]
    return {
        "goal": f"(zero map + symbols) <= {ENTROPY_GOAL:g} x K H0 on streams with "
        f"H0 >= {ENTROPY_MIN_H0:g} bit",
        "streams": len(rows),
        "within_goal": sum(r["within_goal"] for r in rows),
        "attainable_streams": len(att),
        "attainable_within_goal": sum(r["within_goal"] for r in att),
        "worst_attainable": max(att, key=lambda r: r["entropy_vs_bound"]) if att else None,
        "rows": rows,
    }


# ---------------------------------------------------------------------------------------------
# Markdown
# ---------------------------------------------------------------------------------------------


def _us(seconds: float | None) -> str:
    return fmt(seconds, ".0f", scale=1e6)


def _pct(value: float | None, spec: str = ".2f") -> str:
    return fmt(value, spec, scale=100.0)


def report_markdown(result: dict[str, Any]) -> str:
    """The human-readable report: baselines, cases, mid-tread vs paper, entropy coder."""
    lines = _header(result)
    for section in (
        _baselines_section,
        _cases_section,
        _midtread_section,
        _entropy_section,
        _stages_section,
    ):
        lines += section(result)
    lines += _summary_section(result["summary"])
    return "\n".join(lines) + "\n"


def _header(result: dict[str, Any]) -> list[str]:
    """Title, provenance, the meaning of the times, and the skipped textures."""
    prov = result["provenance"]
    lines = [
        "## Codec benchmark" + (" (quick)" if result["quick"] else ""),
        "",
        f"vibrotex {prov['vibrotex']} (codec {prov['codec_version']}), commit "
        f"{(prov['git_commit'] or 'unknown')[:10]}{' (dirty)' if prov['git_dirty'] else ''}; "
        f"Python {prov['python']}, NumPy {prov['numpy']}, SciPy {prov['scipy']}, bitarray "
        f"{prov['bitarray']}; {prov['cpu_count']} CPUs, load {prov['load_average']}; "
        f"{prov['utc']}.",
        "Times are medians of repeated batches (time.perf_counter). "
        "`enc+dec / DCT` = (encode + decode) / (bare scipy DCT + IDCT of all N samples), "
        "median over interleaved rounds of the three.",
        "",
    ]
    for s in result["skipped"]:
        lines.append(f"Skipped {s['texture']}: {s['reason']}.")
    if result["skipped"]:
        lines.append("")
    return lines


def _baselines_section(result: dict[str, Any]) -> list[str]:
    """Baselines table: bare DCT + IDCT, DCT and IDCT alone, zlib and lzma."""
    if not result["baselines"]:
        return []
    lines = ["### Baselines (16-bit original = N samples x 2 bytes)", ""]
    rows = []
    for name, b in result["baselines"].items():
        rows.append(
            [
                name,
                b["kind"],
                b["n"],
                _us(b["dct_idct_s"]),
                _us(b.get("dct_idct_after_s")),
                _us(b["dct_s"]),
                _us(b["idct_s"]),
                _pct(b["zlib"]["ratio"], ".1f"),
                _us(b["zlib"]["compress_s"]),
                _us(b["zlib"]["decompress_s"]),
                _pct(b["lzma"]["ratio"], ".1f"),
                _us(b["lzma"]["compress_s"]),
                _us(b["lzma"]["decompress_s"]),
            ]
        )
    lines.append(
        markdown_table(
            [
                "texture",
                "kind",
                "N",
                "DCT+IDCT µs",
                "(again) µs",
                "DCT µs",
                "IDCT µs",
                "zlib-9 %",
                "zlib µs",
                "unzlib µs",
                "lzma %",
                "lzma µs",
                "unlzma µs",
            ],
            rows,
            align="llr" + "r" * 10,
        )
    )
    lines.append("")
    return lines


def _cases_section(result: dict[str, Any]) -> list[str]:
    """One row a case: times, the ratio to the bare DCT + IDCT, sizes, errors."""
    if not result["cases"]:
        return []
    lines = [
        "### Cases",
        "",
        "`ratio` = .vtc bytes / 16-bit original; `in-band` = .vtc bytes / (2 bytes x K "
        "kept components); `paper` = the paper's accounting, log2(L)/16 (x M/N when "
        "truncating). Band `default`: the codec's band limit (display and skin, 1 kHz at "
        "50 mm/s); `full`: every component (`skin_limit_hz=None`). `perc.` = error "
        "components above the detection threshold. `coder`: the entropy coder chosen "
        "(`auto`: the smallest of Huffman, rANS, fixed and the fill variants); `/H0` = (zero "
        "map + symbol section) / (K H0 of the quantizer's K in-band indices). ST-SIM and "
        "SPQI: vibromaf at 8 kHz (profiles played at 50 mm/s). `enc+disp / DCT`: encode plus "
        "the display's decode of a profile (its table for the case's scene, straight from the "
        "in-band spectrum) over the bare DCT + IDCT. `calls`: the functions one encode and "
        "one decode call, Python and C, as `sys.setprofile` counts them (what the interpreter "
        "dispatches: load does not change the count).",
        "",
    ]
    rows = []
    for c in result["cases"]:
        rows.append(
            [
                c["texture"],
                c["spec"],
                c["band"],
                c["kept_components"],
                _us(c["encode_s"]),
                _us(c["decode_s"]),
                fmt(c["encode_decode_vs_dct"], ".2f"),
                fmt(c.get("encode_display_vs_dct"), ".2f"),
                _calls(c) if c.get("encode_calls") is not None else "n/a",
                c["compressed_bytes"],
                _pct(c["ratio"]),
                _pct(c["ratio_in_band"], ".1f"),
                _pct(c["paper_ratio"], ".1f"),
                fmt(c["snr_db"], ".2f", none="exact"),
                fmt(c["max_abs_error"], ".3g"),
                c["perceptual_error_components"],
                c.get("entropy_coder", c.get("entropy")),
                fmt(c.get("entropy_vs_bound"), ".3f"),
                fmt(c.get("stsim"), ".4f"),
                fmt(c.get("spqi"), ".3f"),
            ]
        )
    lines.append(
        markdown_table(
            [
                "texture",
                "case",
                "band",
                "K",
                "enc µs",
                "dec µs",
                "enc+dec / DCT",
                "enc+disp / DCT",
                "calls",
                "bytes",
                "ratio %",
                "in-band %",
                "paper %",
                "SNR dB",
                "max abs err",
                "perc.",
                "coder",
                "/H0",
                "ST-SIM",
                "SPQI",
            ],
            rows,
            align="lll" + "r" * 13 + "lrrr",
        )
    )
    lines.append("")
    return lines


def _midtread_section(result: dict[str, Any]) -> list[str]:
    """Mid-tread against the paper's linear quantizer, at the same L."""
    if not result["midtread_vs_paper"]:
        return []
    lines = [
        "### Mid-tread vs paper linear quantizer",
        "",
        "Zeros = in-band components reproduced as exact zeros.",
        "",
    ]
    rows = [
        [
            r["texture"],
            r["band"],
            r["levels"],
            r["paper_bytes"],
            r["midtread_bytes"],
            fmt(r["bytes_change"], "+.1%"),
            fmt(r["paper_snr_db"], ".2f"),
            fmt(r["midtread_snr_db"], ".2f"),
            r["paper_zeros"],
            r["midtread_zeros"],
            r["kept_components"],
        ]
        for r in result["midtread_vs_paper"]
    ]
    lines.append(
        markdown_table(
            [
                "texture",
                "band",
                "L",
                "paper bytes",
                "mid-tread bytes",
                "change",
                "paper SNR dB",
                "mid-tread SNR dB",
                "paper zeros",
                "mid-tread zeros",
                "K",
            ],
            rows,
            align="ll" + "r" * 9,
        )
    )
    lines.append("")
    return lines


def _entropy_section(result: dict[str, Any]) -> list[str]:
    """The entropy-coder comparison (bitarray against the NumPy encoders)."""
    if not result["entropy_coder"]:
        return []
    lines = [
        "### Entropy coder: bitarray (C) vs vectorised NumPy encoders",
        "",
        "Symbols: paper-quantizer indices (L = 14) of the first n DCT components of wood. "
        "All encoders give identical bytes (checked).",
        "",
    ]
    rows = [
        [
            r["symbols"],
            fmt(r["bits_per_symbol"], ".3f"),
            fmt(r["entropy_bits_per_symbol"], ".3f"),
            _us(r["build_table_s"]),
            _us(r["bitarray_encode_s"]),
            _us(r["numpy_mask_encode_s"]),
            _us(r["numpy_words_encode_s"]),
            _us(r.get("codec_encode_s")),
            _us(r["bitarray_decode_s"]),
            _us(r["bitarray_decodetree_decode_s"]),
            fmt(r["numpy_mask_vs_bitarray"], ".2f"),
            fmt(r["numpy_words_vs_bitarray"], ".2f"),
            fmt(r.get("codec_vs_bitarray"), ".2f"),
        ]
        for r in result["entropy_coder"]
    ]
    lines.append(
        markdown_table(
            [
                "symbols",
                "bits/sym",
                "entropy",
                "build table µs",
                "bitarray enc µs",
                "numpy mask µs",
                "numpy words µs",
                "codec µs",
                "canonical_decode µs",
                "decodetree µs",
                "mask / bitarray",
                "words / bitarray",
                "codec / bitarray",
            ],
            rows,
        )
    )
    lines.append("")
    return lines


def _stages_section(result: dict[str, Any]) -> list[str]:
    """Where the time goes: each stage as a multiple of the bare DCT + IDCT."""
    if not result.get("stages"):
        return []
    lines = [
        "### Where the time goes (wood)",
        "",
        "Each stage timed alone (interleaved rounds), as a multiple of the bare DCT + IDCT; "
        "`other` = the whole minus its stages.",
        "",
    ]
    cols = [
        "dct",
        "quantize",
        "build_table",
        "huffman_encode",
        "encode_other",
        "encode",
        "unpack",
        "huffman_decode",
        "dequantize",
        "idct",
        "decode_other",
        "decode",
    ]
    rows = [
        [f"{r['spec']}@{r['band']}", r["kept_components"], _us(r["seconds"]["dct_idct"])]
        + [fmt(r["vs_dct_idct"][c], ".2f") for c in cols]
        for r in result["stages"]
    ]
    lines.append(markdown_table(["case", "K", "DCT+IDCT µs", *cols], rows))
    lines.append("")
    return lines


def _summary_section(summ: dict[str, Any]) -> list[str]:
    """The goals, and how the cases meet them."""
    lines = ["### Summary", "", f"Goal: {summ['goal']}."]
    for band in BANDS:
        if band in summ:
            s = summ[band]
            goal = s.get("goal", GOALS[band])  # results saved before issue 13 lack it
            met = s.get("goal_met", s["max_encode_decode_vs_dct"] <= goal)
            disp = ""
            if s.get("max_encode_display_vs_dct") is not None:
                disp = (
                    f" Decoding to the display's resolution instead: worst "
                    f"{s['max_encode_display_vs_dct']:.2f}x ({s['worst_display_case']})."
                )
            if s.get("max_calls") is not None:
                disp += (
                    f" Function calls an encode + decode (`sys.setprofile`'s count, which load"
                    f" does not change): median {s['median_calls']:g}, most {s['max_calls']}"
                    f" ({s['max_calls_case']}); the bare DCT + IDCT makes"
                    f" {s['dct_idct_calls']}."
                )
            lines.append(
                f"- band `{band}` (goal {goal:g}x, {'met' if met else 'NOT met'}): worst "
                f"{s['max_encode_decode_vs_dct']:.2f}x ({s['worst_case']}), median "
                f"{s['median_encode_decode_vs_dct']:.2f}x; {s['cases_within_goal']} of "
                f"{s['cases']} cases within the goal (from the minima: worst "
                f"{fmt(s['max_encode_decode_vs_dct_min'], '.2f')}x, "
                f"{s['cases_within_goal_min']} within).{disp}"
            )
    ent = summ.get("entropy")
    if ent and ent["streams"]:
        worst = ent["worst_attainable"]
        tail = f"; worst of those {worst['entropy_vs_bound']:.3f} ({worst['id']})" if worst else ""
        lines.append(
            f"- entropy stage ({ent['goal']}): {ent['within_goal']} of {ent['streams']} "
            f"streams; of the {ent['attainable_streams']} where any order-0 code can be "
            f"within 2 % (margin above the minimax redundancy (A-1)/2 log2 K), "
            f"{ent['attainable_within_goal']}{tail}."
        )
    real = summ.get("real_linear_L14_full")
    if real:
        lines.append(
            f"- real recording, paper L = 14, full band: {100 * real['ratio']:.2f} % "
            f"({real['compressed_bytes']} bytes, header included; goal <= "
            f"{100 * real['goal']:.2f} %, {'met' if real['goal_met'] else 'NOT met'})."
        )
    if summ.get("paper_ratio_linear"):
        pr = ", ".join(f"L={k}: {100 * v:.2f} %" for k, v in summ["paper_ratio_linear"].items())
        lines.append(f"- paper accounting, linear: {pr}.")
    return lines
