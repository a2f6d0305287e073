"""Tests of the benchmark harness (``benchmarks/``, ``vibrotex bench``).

No timing thresholds: only the shape of the output, the consistency of its ratios, and the
numbers checked against closed forms or a second, independent computation.
"""

from __future__ import annotations

import json
import lzma
import math
import statistics
import sys
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.cli import main as cli_main
from experiment.codec import huffman
from experiment.commands.bench import benchmark_module, load_benchmark

bench = load_benchmark("codec")
common = benchmark_module("common")
run_all = benchmark_module("run_all")

PATTERNS = [
    "wood/none@default",
    "wood/linear/L14@*",
    "wood/midtread/L14@default",
    "wood/threshold/b0=+0@default",
    "wood/linear/L14/fixed@default",
    "entropy/400",
    "stages/linear/L14@default",
]


@pytest.fixture(scope="module")
def result() -> dict:
    return bench.run(quick=True, patterns=PATTERNS, progress=False)


def _finite_positive(x: object) -> bool:
    return isinstance(x, float) and math.isfinite(x) and x > 0


def test_json_shape(result: dict) -> None:
    text = json.dumps(common.jsonable(result), allow_nan=False)  # strict JSON
    back = json.loads(text)
    for key in (
        "benchmark",
        "provenance",
        "baselines",
        "cases",
        "midtread_vs_paper",
        "entropy_coder",
        "stages",
        "summary",
        "skipped",
        "settings",
    ):
        assert key in back
    assert back["benchmark"] == "codec"
    assert back["provenance"]["numpy"] == np.__version__
    ids = sorted(c["id"] for c in back["cases"])
    assert ids == sorted(
        [
            "wood/none@default",
            "wood/linear/L14@default",
            "wood/linear/L14@full",
            "wood/midtread/L14@default",
            "wood/threshold/b0=+0@default",
            "wood/linear/L14/fixed@default",
        ]
    )


def test_case_ratios_consistent(result: dict) -> None:
    for c in result["cases"]:
        assert _finite_positive(c["encode_decode_vs_dct"]), c["id"]
        assert _finite_positive(c["encode_decode_vs_dct_min"]), c["id"]
        for k in ("encode_s", "decode_s", "dct_idct_s"):
            assert _finite_positive(c[k]), (c["id"], k)
        assert c["original_bytes"] == 2 * c["n"] == 40000
        assert c["ratio"] == c["compressed_bytes"] / c["original_bytes"]
        assert c["ratio_in_band"] == c["compressed_bytes"] / (2 * c["kept_components"])
        assert c["kept_components"] + c["dropped_components"] == c["n"]
        assert c["zero_components"] == c["kept_components"] - c["nonzero_components"]
        # band limit, closed form: k_max = skin 1 kHz * 2 N dx / v  (N=20000, dx=0.5 um, 50 mm/s)
        expect_k = 20000 if c["band"] == "full" else int(1000 * 2 * 20000 * 0.5e-3 / 50) + 1
        assert c["kept_components"] == expect_k, c["id"]
        if c["method"] == "linear":
            # the paper's accounting log2(L)/16: 23.8 % at L = 14 (Okamoto & Yamada 2013)
            assert c["paper_ratio"] == pytest.approx(math.log2(14) / 16)
            assert round(100 * c["paper_ratio"], 1) == 23.8
        if c["method"] == "none":
            assert c["paper_ratio"] == 1.0


def test_fixed_length_size_closed_form(result: dict) -> None:
    """Fixed-length indices cost ceil(log2 L) bits each: 4 bits x 401 components, packed."""
    by_id = {c["id"]: c for c in result["cases"]}
    fixed = by_id["wood/linear/L14/fixed@default"]
    assert fixed["payload_bytes"] == 1 + math.ceil(401 * 4 / 8)
    huff = by_id["wood/linear/L14@default"]
    assert huff["snr_db"] == fixed["snr_db"]  # same quantizer, lossless stage differs only


def test_baselines_independent(result: dict) -> None:
    from experiment.codec import textures

    b = result["baselines"]["wood"]
    x = textures.synthetic("wood", 0).values
    # second, independent int16 quantization over the range
    lo, hi = x.min(), x.max()
    q = (np.rint((x - lo) / (hi - lo) * 65535) - 32768).astype("<i2").tobytes()
    assert b["zlib"]["ratio"] == len(zlib.compress(q, 9)) / (2 * x.size)
    assert b["lzma"]["ratio"] == len(lzma.compress(q, preset=6)) / (2 * x.size)
    for k in ("dct_idct_s", "dct_s", "idct_s"):
        assert _finite_positive(b[k])
    # uniform quantization noise of step s has variance s^2/12: SNR within 1 dB of it
    s = (hi - lo) / 65535
    snr = 10 * math.log10(float(np.mean(x * x)) / (s * s / 12))
    assert b["int16"]["snr_db"] == pytest.approx(snr, abs=1.0)


def test_midtread_pairs(result: dict) -> None:
    rows = result["midtread_vs_paper"]
    assert len(rows) == 1
    r = rows[0]
    by_id = {c["id"]: c for c in result["cases"]}
    mt, pp = by_id["wood/midtread/L14@default"], by_id["wood/linear/L14@default"]
    assert (r["midtread_bytes"], r["paper_bytes"]) == (
        mt["compressed_bytes"],
        pp["compressed_bytes"],
    )
    assert r["midtread_zeros"] == mt["zero_components"]
    assert r["bytes_change"] == pytest.approx(mt["compressed_bytes"] / pp["compressed_bytes"] - 1)


def test_entropy_row(result: dict) -> None:
    (row,) = result["entropy_coder"]
    assert row["symbols"] == 400 and row["bit_exact"] is True
    # Huffman: entropy <= mean code length < entropy + 1
    assert (
        row["entropy_bits_per_symbol"]
        <= row["bits_per_symbol"]
        < row["entropy_bits_per_symbol"] + 1
    )
    for k in ("bitarray_encode_s", "numpy_mask_encode_s", "numpy_words_encode_s"):
        assert _finite_positive(row[k])


def test_stage_breakdown(result: dict) -> None:
    (row,) = result["stages"]
    assert row["id"] == "stages/linear/L14@default" and row["kept_components"] == 401
    t = row["seconds"]
    for k in (
        "dct",
        "quantize",
        "build_table",
        "huffman_encode",
        "encode",
        "unpack",
        "huffman_decode",
        "dequantize",
        "idct",
        "decode",
        "dct_idct",
    ):
        assert _finite_positive(t[k]), k
    assert t["encode_other"] == pytest.approx(
        t["encode"] - t["dct"] - t["quantize"] - t["build_table"] - t["huffman_encode"]
    )
    assert row["vs_dct_idct"]["dct_idct"] == 1.0
    assert _finite_positive(row["encode_decode_vs_dct"])


def test_summary_and_markdown(result: dict) -> None:
    s = result["summary"]["default"]
    assert s["cases"] == 5
    assert s["max_encode_decode_vs_dct"] >= s["median_encode_decode_vs_dct"] > 0
    md = bench.report_markdown(result)
    assert "### Cases" in md and "### Entropy coder" in md and "### Mid-tread" in md
    assert "### Where the time goes" in md
    assert md.count("| wood ") >= len(result["cases"])


def _reference_bits(symbols: list[int], table: huffman.HuffmanTable) -> str:
    """Canonical codes by the textbook rule, as a string of '0'/'1' (pure Python)."""
    code, pos, book = 0, 0, {}
    for length in range(1, len(table.count)):
        for s in table.symbols[pos : pos + table.count[length]]:
            book[s] = format(code, f"0{length}b")
            code += 1
        pos += table.count[length]
        code <<= 1
    return "".join(book[s] for s in symbols)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=600), st.integers(1, 8))
def test_numpy_encoders_match_bitarray(symbols: list[int], skew: int) -> None:
    sym = np.asarray(symbols, np.int64) // skew  # skew: fewer, more frequent symbols
    table = huffman.build_table(sym)
    ref = huffman.encode(sym, table)
    bits = _reference_bits(sym.tolist(), table)
    assert ref.to01() == bits
    for enc in (bench.numpy_encode_mask, bench.numpy_encode_words):
        data, nbits = enc(sym, table)
        assert nbits == len(bits)
        assert data == ref.tobytes()


def test_numpy_words_long_codes_spill() -> None:
    """Codes up to 20+ bits (Fibonacci frequencies) straddle 64-bit words."""
    fib = [1, 1]
    while len(fib) < 24:
        fib.append(fib[-1] + fib[-2])
    sym = np.repeat(np.arange(len(fib)), fib)[::-1].copy()
    table = huffman.build_table(sym)
    assert table.max_length >= 20
    data, nbits = bench.numpy_encode_words(sym, table)
    ref = huffman.encode(sym, table)
    assert (data, nbits) == (ref.tobytes(), len(ref))


def test_int16_original() -> None:
    q, lo, scale = bench.int16_original(np.array([2.0, 2.0, 2.0]))
    assert scale == 0.0 and lo == 2.0 and np.all(q == -32768)
    x = np.linspace(-3.0, 5.0, 1001)
    q, lo, scale = bench.int16_original(x)
    assert q.min() == -32768 and q.max() == 32767
    xr = lo + (q.astype(float) + 32768) * scale
    assert np.max(np.abs(xr - x)) <= scale / 2 * (1 + 1e-9)


def test_rounds_ratio_closed_form() -> None:
    r = common.Rounds(
        samples={"a": [1.0, 2.0, 3.0], "b": [2.0, 2.0, 2.0]}, numbers={"a": 1, "b": 1}
    )
    med, best = r.ratio(["a"], ["b"])
    assert med == 1.0  # median of 0.5, 1.0, 1.5
    assert best == 0.5  # min(a) / min(b)
    t = r.timing("a")
    assert (t.median_s, t.min_s, t.repeats) == (2.0, 1.0, 3)


def test_measure_and_interleaved_positive() -> None:
    t = common.measure(lambda: sum(range(100)), repeats=3, min_batch_s=0.0005, warmup=1)
    assert t.min_s <= t.median_s and t.min_s > 0 and t.number >= 1
    r = common.interleaved(
        {"x": lambda: None, "y": lambda: sum(range(50))}, repeats=3, min_batch_s=0.0005, warmup=0
    )
    assert all(len(v) == 3 for v in r.samples.values())
    with pytest.raises(ValueError):
        common.measure(lambda: None, repeats=0)


def test_function_calls_counts_what_a_call_calls() -> None:
    def leaf() -> None:
        pass

    def calls_leaf(k: int) -> None:
        for _ in range(k):
            leaf()
        len("abc")  # a C function: one more

    assert common.function_calls(leaf) == 0  # the function itself is not counted
    for k in (0, 1, 7):
        assert common.function_calls(lambda k=k: calls_leaf(k)) == 1 + k + 1
    before = sys.getprofile()
    with pytest.raises(ZeroDivisionError):
        common.function_calls(lambda: 1 / 0)
    assert sys.getprofile() is before  # restored after an error too


def test_function_calls_of_cases_repeat_and_sum_in_the_summary(result: dict) -> None:
    from experiment.codec.pipeline import decode, encode

    wood = next(t for t in bench.load_textures(["wood"], []) if t.name == "wood")
    case = next(c for c in bench.build_cases(["wood"], patterns=["wood/linear/L14@default"]))
    data = encode(wood.texture, case.params).data
    (rec,) = [c for c in result["cases"] if c["id"] == case.id]
    # counted again here, after other cases ran: the same count
    assert common.function_calls(lambda: encode(wood.texture, case.params)) == rec["encode_calls"]
    assert common.function_calls(lambda: decode(data)) == rec["decode_calls"]
    assert rec["encode_calls"] > rec["dct_idct_calls"] > 0
    s = result["summary"]["default"]
    counts = [
        c["encode_calls"] + c["decode_calls"] for c in result["cases"] if c["band"] == "default"
    ]
    assert s["max_calls"] == max(counts) and s["median_calls"] == statistics.median(counts)
    assert "Function calls an encode + decode" in bench.report_markdown(result)


def test_markdown_table() -> None:
    md = common.markdown_table(["a", "b"], [["x", 1], ["yy|z", 22]])
    lines = md.splitlines()
    assert len(lines) == 4 and lines[1] == "|-------|---:|"
    assert "yy\\|z" in lines[3]
    with pytest.raises(ValueError):
        common.markdown_table(["a", "b"], [["only one"]])
    assert common.fmt(None) == "n/a" and common.fmt(float("inf")) == "inf"
    assert common.fmt(0.1234, ".1f", scale=100) == "12.3"


def test_case_specs_cover_issue() -> None:
    full = {s.name for s in bench.case_specs(False)}
    for L in (4, 6, 8, 10, 12, 14):
        assert {f"linear/L{L}", f"midtread/L{L}", f"log/L{L}"} <= full
    for b in (-10, -5, 0, 2, 4, 6, 10):
        assert f"threshold/b0={b:+d}" in full
    assert "linear/L14/fixed" in full and any(n.startswith("threshold+linear/") for n in full)
    assert {s.name for s in bench.case_specs(True)} <= full
    sweep = [s for s in bench.case_specs(False) if s.name.startswith("linear/L")]
    assert all("full" in s.bands for s in sweep)  # the paper comparison, every component


def test_real_recording_skipped_with_reason(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("VIBROTEX_SHARED", str(tmp_path))
    res = bench.run(quick=True, patterns=["G1*/none@default"], progress=False)
    assert res["cases"] == []
    assert res["skipped"] and "not found" in res["skipped"][0]["reason"]


def test_real_recording_case(shared_data_dir) -> None:
    res = bench.run(quick=True, patterns=["G1*/linear/L14@default"], progress=False)
    (c,) = res["cases"]
    assert c["kind"] == "time" and c["n"] == 48000
    # time signal: k_max = 1 kHz * 2N / fs
    assert c["kept_components"] == int(1000 * 2 * 48000 / 10000) + 1
    assert _finite_positive(c["encode_decode_vs_dct"])


def test_cli_json_out(tmp_path, capsys) -> None:
    out = tmp_path / "bench.json"
    rc = cli_main(
        ["bench", "--quick", "--json", "--cases", "leather/none@default", "--out", str(out)]
    )
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    assert json.loads(out.read_text()) == printed
    (case,) = printed["cases"]
    assert case["id"] == "leather/none@default" and case["encode_decode_vs_dct"] > 0
    assert printed["provenance"]["command"].startswith("vibrotex bench --quick --json")


def test_cli_errors_one_line(tmp_path, capsys) -> None:
    rc = cli_main(["bench", "--out", str(tmp_path / "no" / "such" / "x.md")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "does not exist" in err
    rc = cli_main(["bench", "--quick", "--cases", "nothing/matches"])
    err = capsys.readouterr().err
    assert rc == 2 and "matches no benchmark case" in err


def test_run_all_codec_only(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(run_all, "discover", lambda folder=None: ["codec"])
    out = tmp_path / "all.json"
    rc = run_all.main(["--quick", "--json", "--cases", "sandpaper/none@default", "--out", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["failed"] == [] and res["benchmarks"] == ["codec"]
    (case,) = res["results"]["codec"]["cases"]
    assert case["id"] == "sandpaper/none@default"
    assert run_all.discover()[0] == "codec"


def test_run_all_save_writes_json_and_renders_it(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setattr(run_all, "discover", lambda folder=None: ["codec"])
    rc = run_all.main(["--quick", "--save", str(tmp_path), "--cases", "wood/none@default"])
    assert rc == 0
    saved = json.loads((tmp_path / "codec.json").read_text())
    (case,) = saved["cases"]
    assert case["id"] == "wood/none@default"
    printed = capsys.readouterr().out
    # the markdown printed is the benchmark's own rendering of the saved JSON (what the docs show)
    assert run_all.render("codec", saved).rstrip("\n") in printed
    assert not printed.lstrip().startswith("{")


def test_run_all_save_needs_a_folder(tmp_path) -> None:
    from experiment.errors import InputError

    with pytest.raises(InputError, match="does not exist"):
        run_all.main(["--quick", "--save", str(tmp_path / "missing")])


def test_benchmark_module_missing_is_one_line_error() -> None:
    from experiment.errors import VibrotexError

    with pytest.raises(VibrotexError, match="not installed"):
        benchmark_module("bench_nothing_here")


def test_every_benchmark_imports_as_installed(tmp_path) -> None:
    """Each ``benchmarks/bench_*.py`` imports as the installed package
    ``experiment._benchmarks`` from outside the checkout (as the wheel, ``vibrotex bench`` and
    the docs hooks under a plain ``mkdocs`` load them): no import of the checkout's
    ``benchmarks`` package by name (bench_thresholds did, and failed there)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    names = sorted(p.stem for p in (Path(__file__).parents[1] / "benchmarks").glob("bench_*.py"))
    assert len(names) >= 8
    code = (
        "import sys\n"
        "from experiment.commands.bench import benchmark_module\n"
        f"for name in {names!r}:\n"
        "    m = benchmark_module(name)\n"
        "    assert m.__name__ == 'experiment._benchmarks.' + name, m.__name__\n"
        "assert 'benchmarks' not in sys.modules, 'the checkout package was imported'\n"
        "print('ok')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
