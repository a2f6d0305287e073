"""Issue 10: the ``.vtc`` decoder and its command line against hostile files.

Every crafted file of the issue (tests/fuzz/crafted.py) is refused with one line, or decoded
within the memory its size justifies. Memory is the peak that :mod:`tracemalloc` sees during
the call (NumPy reports its buffers to it), against the bounds stated here:

- a crafted file is refused or decoded in at most ``CRAFTED_PEAK_PER_BYTE`` bytes per byte
  of the file, plus ``SLACK`` (the fixed-length case decodes: 2 bytes an index in, one
  float64 index, value and sample out);
- any file decodes in at most ``PEAK_PER_SAMPLE`` bytes per output sample plus twice the
  file, and a file may declare at most ``MAX_EXPANSION`` samples per byte of itself.
"""

from __future__ import annotations

import json
import math
import os
import resource
import subprocess
import sys
import tracemalloc
import warnings

import numpy as np
import pytest
from fuzz import crafted
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment.cli import main
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.textures import Texture
from experiment.errors import CodecError

CRAFTED_PEAK_PER_BYTE = 16
PEAK_PER_SAMPLE = 48
SLACK = 2 << 20


def peak_of(fn, *args, **kwargs):
    """(result or exception, peak traced bytes) of one call."""
    tracemalloc.start()
    try:
        try:
            out = fn(*args, **kwargs)
        except Exception as exc:  # noqa: BLE001 - returned for the caller to check
            out = exc
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


#: Every crafted file of the issue, at the size v1 failed on (the fixed-length stream at
#: M = 2**20 rather than 2**24, to keep the run small: its decoding is linear in M), and the
#: refusal it must meet (None: it is a valid file and decodes).
CRAFTED = {
    "huffman M=1, 8 MB payload": (lambda: crafted.huffman_long_payload(8 << 20), "longer than"),
    "N=2**24 in 150 bytes": (crafted.huge_n_header, "samples per byte"),
    "fixed-length M=2**20": (lambda: crafted.fixed_many_symbols(1 << 20), None),
    "NaN velocity": (crafted.nan_velocity, "velocity_mm_s nan"),
    "method none, paper quantizer": (crafted.method_quantizer_mismatch, "paper quantizer"),
    "overflowing spectrum": (crafted.overflowing_spectrum, "overflows"),
    "overflowing base": (crafted.overflowing_base, "overflows"),
}


@pytest.mark.parametrize("name", list(CRAFTED))
def test_every_crafted_file_stays_within_the_stated_multiple(name, tmp_path, capsys):
    """decode, decompress and inspect of each crafted file: refused with one line naming the
    file (or decoded). decode peaks at CRAFTED_PEAK_PER_BYTE bytes per byte of the file plus
    SLACK; decompress, which also holds and writes the output, at PEAK_PER_SAMPLE bytes per
    output sample plus twice the file plus SLACK; inspect, which parses the header only, at
    the file itself plus SLACK."""
    from experiment.codec.bitstream import MAX_EXPANSION

    build, refusal = CRAFTED[name]
    data = build()
    bound = CRAFTED_PEAK_PER_BYTE * len(data) + SLACK
    out, peak = peak_of(decode, data)
    if refusal is None:
        assert not isinstance(out, Exception), out
    else:
        assert isinstance(out, CodecError) and refusal in str(out), out
    assert peak <= bound, (peak, len(data))
    n_out = 0 if refusal else out.texture.n
    del out

    f = tmp_path / "crafted.vtc"
    f.write_bytes(data)
    target = tmp_path / "out.npy"
    rc, peak = peak_of(main, ["decompress", str(f), "-o", str(target)])
    err = capsys.readouterr().err
    assert peak <= PEAK_PER_SAMPLE * n_out + 2 * len(data) + SLACK, (peak, len(data))
    if refusal is None:
        assert rc == 0 and target.stat().st_size <= 8 * MAX_EXPANSION * len(data) + 128
    else:
        assert rc == 2 and not target.exists()
        assert err.count("\n") == 1 and err.startswith(f"vibrotex: error: {f}: "), err
        assert refusal in err

    rc, peak = peak_of(main, ["inspect", str(f), "--json"])
    cap = capsys.readouterr()
    assert peak <= len(data) + SLACK, (peak, len(data))
    assert rc in (0, 2) and cap.err.count("\n") == (rc == 2)
    if rc == 0:
        json.loads(cap.out, parse_constant=lambda c: pytest.fail(f"{c} in strict JSON"))
    else:
        assert cap.out == ""


def test_a_huffman_payload_longer_than_its_count_is_refused_before_decoding():
    data = crafted.huffman_long_payload(1 << 20)  # v1: 8 M symbols decoded, then compared
    out, peak = peak_of(decode, data)
    assert isinstance(out, CodecError) and "longer than 1 symbols" in str(out)
    assert peak <= CRAFTED_PEAK_PER_BYTE * len(data) + SLACK
    assert peak <= SLACK  # nothing was copied out of the payload


def test_a_small_file_cannot_declare_a_huge_signal():
    data = crafted.huge_n_header()  # ~150 bytes declaring N = 2**24 (v1: 569 MB)
    assert len(data) < 200
    out, peak = peak_of(decode, data)
    assert isinstance(out, CodecError) and "samples per byte" in str(out)
    assert peak <= CRAFTED_PEAK_PER_BYTE * len(data) + SLACK
    # the bound can be lifted, and the file is then what it says it is
    dec = decode(crafted.huge_n_header(4096), max_expansion=None)
    assert dec.texture.n == 4096


def test_the_huge_header_through_the_command_line(tmp_path, capsys):
    f = tmp_path / "big.vtc"
    f.write_bytes(crafted.huge_n_header())
    out = tmp_path / "big.csv"
    _, peak = peak_of(main, ["decompress", str(f), "-o", str(out)])
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(f) in err and "--max-expansion" in err
    assert not out.exists() and peak <= SLACK  # v1 wrote 268 MB
    # inspect parses the header only (v1 decoded the whole signal: 583 MB)
    rc, peak = peak_of(main, ["inspect", str(f), "--json"])
    assert rc == 0 and peak <= SLACK
    assert json.loads(capsys.readouterr().out)["n"] == 1 << 24


def test_fixed_length_indices_unpack_without_a_bit_matrix():
    m = 1 << 20
    data = crafted.fixed_many_symbols(m)  # 2 MB; v1 built an M x 16 int64 matrix (128 MB)
    out, peak = peak_of(decode, data)
    assert not isinstance(out, Exception), out
    assert out.texture.n == m
    assert peak <= CRAFTED_PEAK_PER_BYTE * len(data) + SLACK


@pytest.mark.parametrize("levels", [2, 3, 14, 255, 256, 257, 4097, 65536])
def test_fixed_length_unpacking_matches_the_writer(levels):
    from experiment.codec.streams import fixed_block, read_fixed_block

    rng = np.random.default_rng(levels)
    for count in (1, 7, 8, 9, 1000, (1 << 16) + 3):
        idx = rng.integers(0, levels, count)
        block = fixed_block(idx, levels)
        np.testing.assert_array_equal(read_fixed_block(memoryview(block), levels, count), idx)


def test_a_nan_velocity_is_refused_and_no_half_json_is_printed(tmp_path, capsys):
    f = tmp_path / "nan.vtc"
    f.write_bytes(crafted.nan_velocity())
    assert main(["inspect", str(f), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err.count("\n") == 1 and "velocity" in cap.err and str(f) in cap.err


def test_the_method_must_agree_with_the_quantizer():
    with pytest.raises(CodecError, match="does not use the paper quantizer"):
        decode(crafted.method_quantizer_mismatch())


def test_an_overflowing_spectrum_is_a_codec_error_naming_the_file(tmp_path, capsys):
    f = tmp_path / "overflow.vtc"
    f.write_bytes(crafted.overflowing_spectrum())
    assert main(["decompress", str(f), "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"vibrotex: error: {f}: ")


def _cli(*args, timeout=30):
    """Run the CLI in a child limited to 1 GiB of address space and ``timeout`` seconds."""

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))

    return subprocess.run(
        [sys.executable, "-m", "experiment.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        preexec_fn=limit,
    )


def test_devices_and_fifos_are_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for args in (["inspect", "/dev/zero"], ["inspect", str(fifo)]):
        r = _cli(*args)  # v1: /dev/zero ran out of memory, the FIFO hung
        assert r.returncode == 2 and "not a regular file" in r.stderr, r.stderr
        assert r.stderr.count("\n") == 1
    r = _cli("protocol", "validate", str(fifo))
    assert r.returncode == 2 and "not a regular file" in r.stderr, r.stderr


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(16, 5000),
    seed=st.integers(0, 2**32 - 1),
    kw=st.sampled_from(
        [
            {},
            {"method": "linear", "levels": 2, "skin_limit_hz": None},
            {"method": "linear", "levels": 65536, "entropy": "fixed", "skin_limit_hz": None},
            {"method": "log", "levels": 300, "skin_limit_hz": None},
            {"method": "threshold", "shift_db": 20.0},
        ]
    ),
)
def test_decoding_memory_is_bounded_by_the_output_and_the_input(n, seed, kw):
    rng = np.random.default_rng(seed)
    tex = Texture(np.cumsum(rng.standard_normal(n)), dx_um=0.5)
    from experiment.codec.bitstream import MAX_EXPANSION

    data = encode(tex, CodecParams(**kw)).data
    assert n <= MAX_EXPANSION * len(data)  # every file of this size is within the bound
    out, peak = peak_of(decode, data)
    assert not isinstance(out, Exception), out
    assert peak <= PEAK_PER_SAMPLE * n + 2 * len(data) + (256 << 10)


def test_a_genuine_file_beyond_the_bound_decodes_with_max_expansion(tmp_path, capsys):
    data = crafted.huge_n_header(1 << 18)  # a valid mean-only file, ~1,760 samples a byte
    f = tmp_path / "mean.vtc"
    f.write_bytes(data)
    out = tmp_path / "mean.npy"
    assert main(["decompress", str(f), "-o", str(out)]) == 2
    assert "--max-expansion" in capsys.readouterr().err and not out.exists()
    assert main(["decompress", str(f), "-o", str(out), "--max-expansion", "2000"]) == 0
    got = np.load(out)["height_um"]
    want = decode(data, max_expansion=None).texture.values
    assert got.size == 1 << 18 and np.array_equal(got, want)
    assert main(["decompress", str(f), "-o", str(out), "--max-expansion", "1500"]) == 2


_SCALES = (1e-300, 1e-150, 1e150, 1e160, 1e300)


@pytest.mark.parametrize(
    "kw",
    [
        {"method": "linear", "levels": 8},
        {"method": "linear", "levels": 8, "quantizer": "midtread"},
        {"method": "log", "levels": 8},
    ],
    ids=["linear", "midtread", "log"],
)
def test_quantizers_errors_and_snr_do_not_depend_on_the_scale(kw):
    """A texture at 1e-300 or 1e300 um decodes to the unit texture's decoding times the
    scale, with its SNR and RMS error (the input audit: at 1e-300 the error's squares
    underflowed, "SNR exact", and --target snr picked L = 2; above 1e154 the log
    quantizer's floor overflowed and the file decoded to silence)."""
    from experiment.codec.pipeline import CodecParams, compress
    from experiment.codec.textures import Texture, synthetic

    wood = synthetic("wood")
    params = CodecParams(skin_limit_hz=None, **kw)
    unit = compress(wood, params)
    ref = unit.decoded.values
    for s in _SCALES:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # and no RuntimeWarning on the way
            got = compress(Texture(wood.values * s, dx_um=wood.dx_um), params)
        assert got.errors.snr_db == pytest.approx(unit.errors.snr_db, abs=1e-9), s
        assert got.errors.rms_error / s == pytest.approx(unit.errors.rms_error, rel=1e-9), s
        assert np.max(np.abs(got.decoded.values / s - ref)) <= 1e-9 * np.max(np.abs(ref)), s
        d = got.errors.as_dict()
        assert all(v is None or math.isfinite(v) for v in d.values() if isinstance(v, float))


def test_the_perceptual_method_refuses_magnitudes_its_energies_cannot_hold():
    from experiment.codec.pipeline import CodecParams, compress
    from experiment.codec.textures import Texture, synthetic
    from experiment.errors import CodecError

    wood = synthetic("wood")
    params = CodecParams("perceptual", step=0.3, skin_limit_hz=None)
    unit = compress(wood, params).errors.snr_db
    assert compress(Texture(wood.values * 1e-140, dx_um=0.5), params).errors.snr_db == (
        pytest.approx(unit, abs=1e-9)
    )
    for s in (1e-300, 1e160):
        with pytest.raises(CodecError, match=r"outside 1e-150\.\.1e\+150"):
            compress(Texture(wood.values * s, dx_um=0.5), params)


def test_rate_control_for_snr_finds_the_same_level_at_any_scale(tmp_path, capsys):
    from experiment.cli import main
    from experiment.codec.textures import Texture, save, synthetic

    wood = synthetic("wood")
    chosen = []
    for s in (1.0, 1e-300):
        path = tmp_path / f"w{s:g}.csv"
        save(Texture(wood.values * s, dx_um=wood.dx_um), path)
        argv = ["compress", str(path), "-o", str(tmp_path / "w.vtc"), "--method", "linear"]
        argv += ["--band-hz", "none"]
        assert main([*argv, "--target", "snr:20", "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        chosen.append(doc["rate_control"]["value"])
        assert doc["snr_db"] >= 20
    assert chosen[0] == chosen[1]


def test_compress_json_of_a_huge_texture_is_valid_json(tmp_path, capsys):
    from experiment.cli import main
    from experiment.codec.textures import Texture, save, synthetic

    path = tmp_path / "huge.csv"
    save(Texture(synthetic("wood").values * 1e300, dx_um=0.5), path)
    assert main(["compress", str(path), "-o", str(tmp_path / "h.vtc"), "--json"]) == 0
    said = capsys.readouterr()
    doc = json.loads(said.out)  # no NaN, no inf, no traceback
    assert doc["rms_error"] > 1e290 and "Warning" not in said.err


def test_the_metrics_never_resample_to_more_than_their_bound(tmp_path, capsys):
    """A 4-sample texture at 10 m a sample is 800 s at 50 mm/s: scoring it at 8 kHz asked for
    1.7 GB, and a protocol's 20,000 samples at 10 mm for 11.9 GiB (the input audit); the
    metrics now say why they are not computed, without allocating."""
    from experiment.codec.metrics import (
        MAX_METRIC_SAMPLES,
        metric_length_problem,
        objective_quality,
    )
    from experiment.codec.textures import Texture

    assert metric_length_problem(20000, 1e5) is None  # the paper's scene
    assert "more than the 1049 s the metrics score" in metric_length_problem(20000, 5.0)
    assert metric_length_problem(MAX_METRIC_SAMPLES, 8000.0) is None
    assert metric_length_problem(MAX_METRIC_SAMPLES + 1, 8000.0) is not None
    assert "filter" in metric_length_problem(10, 8000.0 / 300000)  # 3e6 samples, 6e6 taps
    tex = Texture(np.array([0.1, 0.5, -0.2, 0.3]), dx_um=1e7)
    objective_quality(tex, tex, 50.0)  # its imports (vibromaf's), before the measurement
    tracemalloc.start()
    q = objective_quality(tex, tex, 50.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert q.stsim is None and "needs a filter of more than" in q.reason and peak < 10 * 2**20


def test_an_snr_beyond_float64_ratios_is_a_number():
    """The ratio of the norms overflowed and read as "no signal" (the review)."""
    from experiment.codec.evaluation import _snr

    e = np.zeros(100)
    e[3] = 1e-320
    assert _snr(np.ones(100), e) == pytest.approx(20 * (1 - np.log10(1e-320)), rel=1e-6)
    big, tiny = np.full(10, 1e200), np.zeros(10)
    tiny[0] = 1e-200
    assert _snr(big, tiny) == pytest.approx(20 * (200 + 0.5 + 200), rel=1e-9)
    assert _snr(np.zeros(5), np.zeros(5)) == math.inf and _snr(np.zeros(5), np.ones(5)) is None
