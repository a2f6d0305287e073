"""DC, trend and units in the codec; the log quantizer's floor (issue 16, items 3 and 4).

The references are independent of the pipeline: the exactly rounded mean (math.fsum), a
least-squares line by numpy.polyfit, the closed forms V = 2 pi f D and A = (2 pi f)^2 D,
files written by the version-1 codec (commit b542394).
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import subprocess
import sys
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import dct
from experiment.codec.bitstream import pack, unpack
from experiment.codec.pipeline import CodecParams, compress, decode, encode
from experiment.codec.quantize import within_log_range
from experiment.codec.textures import Texture, load, synthetic
from experiment.codec.threshold import load_curve
from experiment.codec.units import STANDARD_GRAVITY, threshold_in_unit_db
from experiment.errors import CodecError, InputError

DATA = Path(__file__).resolve().parent / "data"
REAL = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL_FILE = REAL / "G1EpoxyRasterPlate_Movement_X_test1.txt"
DB_PER_NEPER = 20.0 / math.log(10.0)


@pytest.fixture(scope="module")
def wood() -> Texture:
    return synthetic("wood", seed=1)  # the wood of the shipped protocols


def _shifted(t: Texture, values: np.ndarray) -> Texture:
    return Texture(values=values, dx_um=t.dx_um, name=t.name)


# ------------------------------------------------------------------ item 3: DC and trend


def _pairwise_bound(x: np.ndarray) -> float:
    """What NumPy's pairwise mean may differ from the exactly rounded one: (16 + log2(n/128))
    units of 2^-53 of mean |x| (blocks of 128 in eight accumulators, then halving)."""
    depth = 16 + max(0, math.ceil(math.log2(max(x.size, 1) / 128)))
    return depth * 2.0**-53 * float(np.mean(np.abs(x)))


@settings(max_examples=80, deadline=None)
@given(
    st.integers(2, 5000),
    st.floats(-1e6, 1e6),
    st.floats(-10.0, 10.0),
    st.floats(1e-6, 1e3),
    st.integers(0, 2**32 - 1),
)
def test_the_removed_mean_and_line_are_accurate(n, offset, slope, scale, seed):
    """The mean and the least-squares line against math.fsum of the same terms (an exactly
    rounded sum), within pairwise summation's bound; a strided view gives the same bits."""
    from experiment.codec.detrend import fit_trend

    rng = np.random.default_rng(seed)
    u = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
    x = offset + slope * u + scale * rng.standard_normal(n)
    mean = fit_trend(x, "mean")
    assert abs(mean.offset - math.fsum(x.tolist()) / n) <= _pairwise_bound(x) + 2**-52 * abs(
        mean.offset
    )
    line = fit_trend(x, "linear")
    suu = n * (n * n - 1.0) / 12.0
    ux = u * x
    exact_slope = math.fsum(ux.tolist()) / suu
    assert abs(line.slope - exact_slope) <= n * _pairwise_bound(ux) / suu + 2**-52 * abs(
        exact_slope
    )
    strided = np.repeat(x, 2)[::2]  # the same values in a non-contiguous view
    assert fit_trend(strided, "linear") == line


def test_a_mean_that_overflows_is_refused():
    from experiment.codec.detrend import fit_trend

    with pytest.raises(CodecError, match="overflows"):
        fit_trend(np.full(4, 1e308), "mean")
    with pytest.raises(CodecError, match="overflows"):
        fit_trend(np.array([1e308, -1e308, 1e308, 1e308]), "linear")


def test_an_offset_profile_compresses_as_well_as_without_it(wood):
    """25 um above the datum, as a profilometer file is: the same errors, SNR and size."""
    offset = _shifted(wood, wood.values + 25.0)
    p = CodecParams("linear", 14)
    a, b = compress(wood, p), compress(offset, p)
    for key in ("rms_error", "max_abs_error", "snr_db", "snr_in_band_db"):
        assert getattr(b.errors, key) == pytest.approx(getattr(a.errors, key), rel=1e-9), key
    assert b.encoded.stats.compressed_bytes == a.encoded.stats.compressed_bytes
    exact = math.fsum(offset.values.tolist()) / offset.n
    assert abs(b.encoded.header.offset - exact) <= _pairwise_bound(offset.values) + 2**-52 * 25
    dec = decode(b.encoded.data).texture.values
    np.testing.assert_allclose(dec - 25.0, decode(a.encoded.data).texture.values, atol=1e-9)
    # the paper's pipeline quantizes C_0 = 25 sqrt(N) with the rest: far worse, and its
    # SNR counts the offset as signal (the numbers of issue 16)
    old = compress(offset, replace(p, detrend="none"))
    assert old.errors.rms_error > 4 * a.errors.rms_error
    assert old.errors.max_abs_error > 10 * a.errors.max_abs_error
    assert old.errors.snr_db > a.errors.snr_db and old.errors.error_basis == "signal"
    # the figures of issue 16 and docs/explanation/codec.md
    assert (round(a.errors.rms_error, 2), round(a.errors.max_abs_error, 2)) == (1.65, 8.95)
    assert (round(old.errors.rms_error, 2), round(old.errors.max_abs_error)) == (7.83, 182)
    assert round(old.errors.snr_db, 2) == 10.25
    assert b.errors.error_basis == "ac"


def test_linear_detrend_removes_a_tilt_exactly(wood):
    i = np.arange(wood.n)
    tilted = _shifted(wood, wood.values + 25.0 + 0.002 * i)  # 40 um over the 10 mm
    p = CodecParams("linear", 14)
    ref = compress(wood, p)
    lin = compress(tilted, replace(p, detrend="linear"))
    slope, intercept = np.polyfit(i - (wood.n - 1) / 2, tilted.values, 1)
    assert lin.encoded.header.slope == pytest.approx(slope, rel=1e-12)
    assert lin.encoded.header.offset == pytest.approx(intercept, rel=1e-12)
    assert lin.errors.rms_error == pytest.approx(ref.errors.rms_error, rel=0.05)
    mean_only = compress(tilted, p)  # the tilt stays in the spectrum: much worse
    assert mean_only.errors.rms_error > 2 * lin.errors.rms_error
    # the decoder adds back exactly the line the encoder removed
    # the decoder adds back exactly the line it removed: the error is that of the untilted
    # wood with its own (small) line removed
    flat = compress(wood, replace(p, detrend="linear"))
    err = decode(lin.encoded.data).texture.values - tilted.values
    err_flat = decode(flat.encoded.data).texture.values - wood.values
    np.testing.assert_allclose(err, err_flat, atol=1e-9)


def test_the_report_says_errors_are_on_the_ac_part(tmp_path, capsys):
    from experiment.cli import main

    out = tmp_path / "w.vtc"
    assert main(["compress", "synthetic:wood", "-o", str(out), "--levels", "14", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["error_basis"] == "ac" and d["removed"]["detrend"] == "mean"
    assert d["params"]["detrend"] == "mean"
    assert main(["compress", "synthetic:wood", "-o", str(out), "--levels", "14"]) == 0
    assert "error on the AC part; the mean" in capsys.readouterr().out
    argv = ["compress", "synthetic:wood", "-o", str(out), "--levels", "14", "--detrend", "none"]
    assert main(argv) == 0
    assert "its mean included" in capsys.readouterr().out
    assert main(["inspect", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["detrend"] == "none"


@pytest.mark.parametrize(
    "name,digest",
    [
        ("v1-linear.vtc", "972dd4ebba46e7632498e2f3cb6bd4d1a91a4ae69cf1688464e43c433f67d147"),
        (
            "v1-threshold-log.vtc",
            "469459d305fc3e28c741120a2baadb1c4eb816146f3a86b0b89618716b67a387",
        ),
    ],
)
def test_version_1_files_still_decode_to_the_same_samples(name, digest):
    """Files written by the version-1 codec (main at b542394, a 2000-sample wood + 25 um);
    the digests are of the samples that codec decoded them to."""
    data = (DATA / "vtc-v1" / name).read_bytes()
    assert data[4] == 1
    dec = decode(data)
    assert dec.header.version == 1 and dec.header.detrend == "none"
    got = hashlib.sha256(dec.texture.values.astype("<f8").tobytes()).hexdigest()
    assert got == digest


def _resign(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def test_implausible_trend_fields_are_refused(wood):
    enc = encode(wood, CodecParams("linear", 8, detrend="linear"))
    h, z, s = unpack(enc.data)
    for bad in (replace(h, offset=math.inf), replace(h, slope=1e308), replace(h, log_range_db=-1)):
        with pytest.raises(CodecError):
            decode(pack(bad, bytes(z), bytes(s)))
    body = bytearray(enc.data[:-4])
    flags_at = body.index(b"um") + 2  # the trend flags follow the unit string
    body[flags_at] = 0x0B  # an unknown flag bit
    with pytest.raises(CodecError, match="trend flags"):
        decode(_resign(bytes(body)))


@pytest.mark.parametrize("unit", [b"u\x01", b"mm"])
def test_a_profile_with_an_implausible_unit_is_a_codec_error(wood, unit):
    """A corrupt unit string is the file's fault (CodecError), not a caller's InputError."""
    body = bytearray(encode(wood, CodecParams("linear", 8)).data[:-4])
    at = body.index(b"\x02um")
    body[at + 1 : at + 3] = unit
    with pytest.raises(CodecError, match="unit"):
        decode(_resign(bytes(body)))


# ------------------------------------------------------------------ item 3: units


def _tone(unit: str, f_hz: float, displacement_um: float, rate: float = 8000.0, n: int = 8000):
    """A time signal: a sinusoid of the given displacement amplitude, in ``unit``."""
    w = 2 * math.pi * f_hz
    scale = {"um": 1.0, "m/s": w * 1e-6, "m/s2": w * w * 1e-6, "g": w * w * 1e-6 / 9.80665}
    t = np.arange(n) / rate
    x = displacement_um * scale[unit] * np.cos(w * t + 0.3)
    return Texture(values=x, kind="time", rate_hz=rate, unit=unit)


@pytest.mark.parametrize("unit", ["um", "m/s", "m/s2", "g"])
@pytest.mark.parametrize("margin_db", [-3.0, 3.0])
def test_threshold_methods_compare_displacement(unit, margin_db):
    """A 250 Hz tone 3 dB above its displacement threshold is kept, 3 dB below dropped,
    whatever unit it is recorded in (V = 2 pi f D, A = (2 pi f)^2 D)."""
    f = 250.0  # k = 2 N f / fs = 500: on the grid, so the tone is one DCT component
    thr_um = 10 ** (float(load_curve("fingertip-default").at(f)) / 20)
    sig = _tone(unit, f, thr_um * 10 ** (margin_db / 20))
    enc = encode(sig, CodecParams("threshold", shift_db=0.0))
    kept = np.flatnonzero(enc.spectrum)
    if margin_db > 0:
        assert 500 in kept.tolist()
    else:
        assert 500 not in kept.tolist()


def test_unit_conversion_closed_forms():
    f = np.array([10.0, 250.0, 1000.0])
    w = 2 * np.pi * f
    t = np.array([-20.0, -20.0, -20.0])  # 0.1 um
    np.testing.assert_allclose(threshold_in_unit_db(t, "um", f), t)
    np.testing.assert_allclose(
        threshold_in_unit_db(t, "m/s2", f), 20 * np.log10(0.1e-6 * w * w), rtol=1e-12
    )
    np.testing.assert_allclose(
        threshold_in_unit_db(t, "g", f),
        20 * np.log10(0.1e-6 * w * w / STANDARD_GRAVITY),
        rtol=1e-12,
    )
    np.testing.assert_allclose(threshold_in_unit_db(t, "m/s", f), 20 * np.log10(0.1e-6 * w))


def test_a_signal_of_unknown_unit_is_refused_by_threshold_methods():
    sig = _tone("um", 250.0, 1.0)
    arb = Texture(values=sig.values, kind="time", rate_hz=8000.0, unit="arb")
    with pytest.raises(CodecError, match="--unit"):
        encode(arb, CodecParams("threshold", shift_db=0.0))
    rep = compress(arb, CodecParams("linear", 14))  # other methods need no unit
    assert rep.errors.perceptual_error_components is None


def test_units_of_loaded_files(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("\n".join(str(v) for v in np.sin(np.arange(100))) + "\n")
    assert load(p, rate_hz=1000.0).unit == "arb"
    assert load(p, rate_hz=1000.0, unit="m/s2").unit == "m/s2"
    q = tmp_path / "g.csv"
    q.write_text("t_s,value_g\n" + "".join(f"{i / 1000},{math.sin(i)}\n" for i in range(50)))
    assert load(q).unit == "g"
    with pytest.raises(InputError, match="states unit 'g'"):
        load(q, unit="m/s2")
    with pytest.raises(InputError, match="heights in um"):
        Texture(values=np.ones(4), dx_um=0.5, unit="m/s2")


def test_cli_refuses_arb_in_one_line(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("\n".join(str(v) for v in np.sin(np.arange(400) / 3)) + "\n")
    argv = [sys.executable, "-m", "experiment.cli", "compress", str(p), "--rate", "10000"]
    argv += ["--shift", "0", "-o", str(tmp_path / "a.vtc")]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--unit" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "a.vtc").exists()
    ok = subprocess.run(argv + ["--unit", "m/s2"], capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr


@pytest.mark.skipif(not REAL_FILE.is_file(), reason=f"real recording absent ({REAL})")
def test_the_real_recording_compresses_by_threshold_once_its_unit_is_given():
    """LMT acceleration, 10 kHz, unit not stated in the file: m/s2 is given here. Read as
    a displacement in um, truncation at b0 >= -20 dB deletes everything but the mean."""
    as_um = load(REAL_FILE, rate_hz=10000.0, unit="um")
    for b0 in (-20.0, 0.0):
        assert encode(as_um, CodecParams("threshold", shift_db=b0)).header.m == 1
    sig = load(REAL_FILE, rate_hz=10000.0, unit="m/s2")
    enc = encode(sig, CodecParams("threshold", shift_db=0.0))
    k, m = enc.header.k, enc.header.m
    assert 10 < m < k // 10  # keeps the supra-threshold components, drops the rest
    assert enc.stats.compressed_bytes < 0.01 * enc.stats.original_bytes
    # an independent check of what is kept: displacement amplitude against the curve
    c = dct.dct(sig.values - enc.header.offset)[:k]  # the AC part the codec transforms
    f = np.arange(k) * 10000.0 / (2 * sig.n)
    with np.errstate(divide="ignore"):
        disp_um = np.abs(c) * math.sqrt(2 / sig.n) / (2 * np.pi * f) ** 2 * 1e6
        above = 20 * np.log10(disp_um) >= load_curve("fingertip-default").at(f)
    above[0] = False
    np.testing.assert_array_equal(np.flatnonzero(enc.spectrum[1:]) + 1, np.flatnonzero(above))
    lower = encode(sig, CodecParams("threshold", shift_db=-20.0)).header.m
    assert lower > m  # a lower curve keeps more
    # what is kept is a finding the docs state (codec.md, limitations.md): read as m/s2, no
    # component in the skin's band (10 Hz - 1 kHz) reaches the curve; only slow drift below
    # 10 Hz does, where a / (2 pi f)^2 is a large displacement
    assert f[np.flatnonzero(enc.spectrum)].max() < 10.0
    skin = (f >= 10.0) & (f <= 1000.0)
    margin = 20 * np.log10(disp_um[skin]) - load_curve("fingertip-default").at(f[skin])
    assert -30.0 < margin.max() < -20.0


# ------------------------------------------------------------------ item 4: the log floor


def _steps_db(h) -> tuple[float, float]:
    return (DB_PER_NEPER * h.step, DB_PER_NEPER * h.step2)


def _with_tiny_component(t: Texture, p: CodecParams) -> Texture:
    """Set one mid-sized in-band component (negative) to 1e-9 of the largest magnitude."""
    c = dct.dct(t.values)
    k = encode(t, p).header.k
    big = float(np.max(np.abs(c[1:k])))
    order = np.argsort(np.abs(c[1:k]))
    j = int(order[k // 2]) + 1
    assert c[j] < 0
    c[j] = -1e-9 * big
    return _shifted(t, dct.idct(c))


def test_the_log_floor_removes_the_fragility(wood):
    """Issue 16: one component at 1e-9 of the maximum widened the step from 11.6 to 29.9 dB
    and dropped the in-band SNR from 7.96 to -0.62 dB (wood, seed 1, log L = 14)."""
    p = CodecParams("log", 14)
    tiny = _with_tiny_component(wood, p)
    # without a floor (a range wide enough for anything), the old behaviour comes back
    wide = replace(p, log_range_db=400.0)
    a, b = compress(wood, wide), compress(tiny, wide)
    assert _steps_db(a.encoded.header)[0] == pytest.approx(11.6, abs=0.05)
    assert _steps_db(b.encoded.header)[0] == pytest.approx(29.9, abs=0.05)
    assert a.errors.snr_in_band_db == pytest.approx(7.96, abs=0.01)
    assert b.errors.snr_in_band_db == pytest.approx(-0.62, abs=0.01)
    # with the default 60 dB floor the tiny component goes to the zero map
    a, b = compress(wood, p), compress(tiny, p)
    assert a.encoded.header.log_range_db == 60.0
    np.testing.assert_allclose(_steps_db(b.encoded.header), _steps_db(a.encoded.header))
    assert max(_steps_db(a.encoded.header)) <= 60.0 / 6 + 1e-9  # 7 levels a side, 6 steps
    assert b.errors.snr_in_band_db == pytest.approx(a.errors.snr_in_band_db, abs=0.01)
    assert a.errors.snr_in_band_db > 7.96


def test_levels_span_at_most_the_range_below_each_sign_maximum(wood):
    for r in (20.0, 40.0, 60.0):
        enc = encode(wood, CodecParams("log", 10, log_range_db=r))
        c = dct.dct(wood.values - enc.header.offset)[: enc.header.k]
        q = enc.spectrum
        for side in (c > 0, c < 0):
            top = np.abs(c[side]).max()
            below = side & (np.abs(c) < top * 10 ** (-r / 20))
            assert np.all(q[below] == 0)  # below the floor: the zero map
            stored = side & (q != 0)
            span = 20 * np.log10(np.abs(q[stored]).max() / np.abs(q[stored]).min())
            assert span <= r + 1e-9
    np.testing.assert_array_equal(
        within_log_range(np.array([4.0, 0.04, 0.039, -2.0, -0.02, -0.019]), 40.0),
        [True, True, False, True, True, False],
    )


def test_threshold_log_floor_keeps_every_truncation_survivor(wood):
    """Default range for threshold+log: from the top amplitude to the lowest shifted threshold."""
    for b0 in (-10.0, 0.0, 6.0):
        trunc = encode(wood, CodecParams("threshold", shift_db=b0))
        log = encode(wood, CodecParams("threshold+log", 12, shift_db=b0))
        kept = set(np.flatnonzero(trunc.spectrum[1:]) + 1)
        assert set(np.flatnonzero(log.spectrum[1:]) + 1) == kept
        assert 0 < log.header.log_range_db < 60.0


def test_log_range_flag(tmp_path, capsys):
    from experiment.cli import main

    out = str(tmp_path / "w.vtc")
    assert (
        main(
            [
                "compress",
                "synthetic:wood",
                "-o",
                out,
                "--method",
                "log",
                "--levels",
                "8",
                "--log-range",
                "40",
                "--json",
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert d["params"]["log_range_db"] == 40.0
    assert (
        main(["compress", "synthetic:wood", "-o", out, "--levels", "8", "--log-range", "40"]) == 2
    )
    assert "only the log quantizer" in capsys.readouterr().err
