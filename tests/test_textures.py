"""Textures: loaders, savers, synthetic material models and the ``textures`` CLI.

Numbers are checked against closed forms (ISO roughness of known signals, integrals of the
PSD terms, Gaussian Ra/Rq = sqrt(2/pi)), a second method (numerical quadrature of the
continuous model PSD against the DCT periodogram of generated profiles), or an independent
reader (``numpy.loadtxt`` for the real recording).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import integrate
from scipy.io import wavfile

import experiment.codec.textures as tx
from experiment.cli import main
from experiment.codec.dct import dct
from experiment.codec.textures import (
    MATERIALS,
    SYNTHETIC_NAMES,
    Texture,
    load,
    roughness_ra,
    roughness_rq,
    save,
    synthetic,
)
from experiment.codec.textures import checks as tx_checks
from experiment.codec.textures import io as tx_io
from experiment.codec.textures import text as tx_text
from experiment.errors import InputError

RECORDING = "G1EpoxyRasterPlate_Movement_X_test1.txt"


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def same(a: Texture, b: Texture) -> None:
    """Texture equality: values bit for bit, and the fields that define the signal."""
    assert a.values.dtype == b.values.dtype == np.float64
    assert np.array_equal(a.values, b.values)
    assert (a.kind, a.dx_um, a.rate_hz, a.unit, a.name) == (
        b.kind,
        b.dx_um,
        b.rate_hz,
        b.unit,
        b.name,
    )


def error_of(excinfo: pytest.ExceptionInfo, path: Path) -> str:
    msg = str(excinfo.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


# ---------------------------------------------------------------------------------------------
# CSV / text
# ---------------------------------------------------------------------------------------------


def test_csv_profile_with_x_column(tmp_path):
    # x written with 3 decimals (as a profilometer export might); dx = 1/3 um
    x = np.arange(7) / 3.0
    h = np.sin(x)
    body = "\n".join(f"{a:.3f},{b!r}" for a, b in zip(x, h.tolist(), strict=True))
    p = write(tmp_path / "prof.csv", "# exported by some tool\nx_um,height_um\n" + body + "\n")
    t = load(p)
    assert t.kind == "profile" and t.unit == "um" and t.n == 7
    assert t.dx_um == pytest.approx((2.0 - 0.0) / 6)  # (x_last - x_first) / (N - 1)
    assert np.array_equal(t.values, h)
    assert t.name == "prof" and t.source == str(p)


def test_csv_offset_start_and_given_dx_agreeing(tmp_path):
    p = write(tmp_path / "a.csv", "x_um,height_um\n10,1\n10.5,2\n11,3\n")
    t = load(p, dx_um=0.5)
    assert t.dx_um == 0.5 and t.meta["x0_um"] == 10.0
    with pytest.raises(InputError, match="disagrees") as e:
        load(p, dx_um=0.7)
    error_of(e, p)


@pytest.mark.parametrize(
    ("rows", "pattern"),
    [
        ("0,1\n0.5,2\n1.6,3\n1.5,4\n", r"not uniformly spaced: line 4"),
        ("2,1\n1,2\n0,3\n", r"must increase"),
        ("0,1\n0,2\n", r"must increase"),
    ],
)
def test_csv_bad_x_column(tmp_path, rows, pattern):
    p = write(tmp_path / "bad.csv", "x_um,height_um\n" + rows)
    with pytest.raises(InputError, match=pattern) as e:
        load(p)
    error_of(e, p)


def test_csv_single_column_needs_dx(tmp_path):
    p = write(tmp_path / "h.csv", "height_um\n1.5\n-2\n3e-3\n")
    t = load(p, dx_um=0.25)
    assert t.kind == "profile" and t.dx_um == 0.25
    assert np.array_equal(t.values, [1.5, -2.0, 3e-3])
    with pytest.raises(InputError, match="dx_um") as e:
        load(p)
    error_of(e, p)
    with pytest.raises(InputError, match="height profile, but rate_hz") as e:
        load(p, rate_hz=100.0)
    error_of(e, p)


def test_bare_column_is_profile_or_time(tmp_path):
    p = write(tmp_path / "v.txt", "  1.0\n\n  2.0\n# a comment in the middle\n  -3.5e-1\n")
    prof = load(p, dx_um=0.5)
    assert prof.kind == "profile" and np.array_equal(prof.values, [1.0, 2.0, -0.35])
    sig = load(p, rate_hz=10_000)
    assert sig.kind == "time" and sig.rate_hz == 10_000.0 and sig.unit == "arb"
    assert load(p, rate_hz=8000, unit="m/s^2").unit == "m/s^2"
    with pytest.raises(InputError, match="does not state its sampling") as e:
        load(p)
    error_of(e, p)
    with pytest.raises(InputError, match="not both") as e:
        load(p, dx_um=0.5, rate_hz=10.0)
    error_of(e, p)


def test_time_csv_with_t_column_and_unit(tmp_path):
    p = write(tmp_path / "acc.csv", "t_s,value_m/s^2\n0,0.1\n0.001,0.2\n0.002,-0.3\n")
    t = load(p)
    assert t.kind == "time" and t.unit == "m/s^2"
    assert t.rate_hz == pytest.approx(1000.0)
    with pytest.raises(InputError, match="time signal, but dx_um") as e:
        load(p, dx_um=1.0)
    error_of(e, p)


def test_value_column_is_a_time_signal(tmp_path):
    p = write(tmp_path / "v.csv", "value_V\n0.5\n-0.5\n")
    t = load(p, rate_hz=1000)
    assert (t.kind, t.unit, t.rate_hz) == ("time", "V", 1000.0)
    with pytest.raises(InputError, match="time signal, but dx_um") as e:
        load(p, dx_um=1.0)
    error_of(e, p)
    with pytest.raises(InputError, match="needs a sampling rate") as e:
        load(p)
    error_of(e, p)


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        ("height_um\n1.0\n2.0\nabc\n", r"line 4: 'abc' is not a number"),
        ("height_um\n1.0\nnan\n", r"line 3: nan is not allowed"),
        ("# c\nheight_um\n1\n2\n-inf\n", r"line 5: -inf is not allowed"),
        ("x_um,height_um\n0,1\n1\n", r"line 3: expected 2 column"),
        ("0,1\n1,2\n", r"2 columns without a header"),
        ("depth_mm\n1\n2\n", r"line 1: unrecognised header"),
        ("height_um\n", r"no data rows"),
        ("# only a comment\n\n", r"no data rows"),
        ("\n\n   \n", r"no samples"),
    ],
)
def test_csv_errors_are_one_line_with_file_and_line(tmp_path, content, pattern):
    p = write(tmp_path / "e.csv", content)
    with pytest.raises(InputError, match=pattern) as e:
        load(p, dx_um=1.0)
    error_of(e, p)


@pytest.mark.parametrize(
    "content",
    [
        "# vibrotex 0.1.0 kind=profile n=3 dx_um=0.5 unit=um name=x source=\nx_um,height_um\n"
        "0,1\n\n0.5,2 # inline\n# mid\n1.0,3\n",
        "  1\n  2\n\n  3\n",
        "height_um\n1\n2\n3",
    ],
)
def test_fast_and_slow_text_parsers_agree(tmp_path, content):
    p = write(tmp_path / "f.csv", content)
    fast, slow = tx_text._parse_text_fast(p), tx_text._parse_text_slow(p)
    assert fast is not None and fast.lines is None
    assert np.array_equal(fast.data, slow.data)
    assert (fast.prov, fast.header, fast.header_line, fast.ncol) == (
        slow.prov,
        slow.header,
        slow.header_line,
        slow.ncol,
    )


def test_missing_empty_binary_and_bom(tmp_path):
    missing = tmp_path / "nope.csv"
    with pytest.raises(InputError, match="no such file") as e:
        load(missing, dx_um=1)
    error_of(e, missing)
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty file") as e:
        load(empty, dx_um=1)
    error_of(e, empty)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    with pytest.raises(InputError, match="not a UTF-8 text file") as e:
        load(binary, dx_um=1)
    error_of(e, binary)
    with pytest.raises(InputError, match="not a regular file"):
        load(tmp_path, dx_um=1)
    bom = tmp_path / "bom.csv"
    bom.write_bytes("\ufeffheight_um\n1\n2\n".encode())
    assert np.array_equal(load(bom, dx_um=1).values, [1.0, 2.0])


def test_bad_arguments(tmp_path):
    p = write(tmp_path / "v.txt", "1\n2\n")
    for bad in (0, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(InputError, match="positive number"):
            load(p, dx_um=bad)
    with pytest.raises(InputError, match="unit"):
        load(p, rate_hz=10, unit="m s")


def test_size_limits_refuse_before_reading(tmp_path, monkeypatch):
    p = write(tmp_path / "v.txt", "1\n2\n3\n4\n5\n")
    for module in (tx_text, tx_io):  # the modules whose loaders read the limit
        monkeypatch.setattr(module, "MAX_SAMPLES", 4)
    with pytest.raises(InputError, match="limit is 4") as e:
        load(p, dx_um=1)
    error_of(e, p)
    n = tmp_path / "v.npy"
    np.save(n, np.zeros(5))
    with pytest.raises(InputError, match="limit is 4"):
        load(n, dx_um=1)
    monkeypatch.setattr(tx_checks, "MAX_FILE_BYTES", 5)
    with pytest.raises(InputError, match="limit is 0 MiB") as e:
        load(p, dx_um=1)
    error_of(e, p)


def test_real_recording_loads_as_10khz_time_signal(shared_data_dir):
    path = shared_data_dir / RECORDING
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    t = load(path, rate_hz=10_000)
    assert t.kind == "time" and t.n == 48_000 and t.rate_hz == 10_000.0
    assert t.duration_s == pytest.approx(4.8)
    assert np.array_equal(t.values, np.loadtxt(path))  # an independent reader
    assert t.values[0] == 5.7656277e-02


# ---------------------------------------------------------------------------------------------
# .npy
# ---------------------------------------------------------------------------------------------


def test_npy_plain_arrays(tmp_path):
    p = tmp_path / "plain.npy"
    np.save(p, np.array([1, -2, 3], dtype=np.int16))
    t = load(p, dx_um=2.0)
    assert t.kind == "profile" and t.values.dtype == np.float64
    assert np.array_equal(t.values, [1.0, -2.0, 3.0])
    assert load(p, rate_hz=50).kind == "time"
    with pytest.raises(InputError, match="does not state its sampling") as e:
        load(p)
    error_of(e, p)


@pytest.mark.parametrize(
    ("array", "pattern"),
    [
        (np.zeros((3, 2)), r"expected a 1-D array"),
        (np.zeros(0), r"no samples"),
        (np.array([1 + 2j, 3]), r"expected real numbers"),
        (np.array([1.0, np.nan]), r"sample 1 is nan"),
        (np.array(["a", "b"]), r"expected real numbers"),
        (np.zeros(3, dtype=[("a", "f8"), ("b", "f8")]), r"fields \('a', 'b'\)"),
    ],
)
def test_npy_errors(tmp_path, array, pattern):
    p = tmp_path / "bad.npy"
    np.save(p, array)
    with pytest.raises(InputError, match=pattern) as e:
        load(p, dx_um=1.0)
    error_of(e, p)


def test_npy_object_and_corrupt_files_refused(tmp_path):
    obj = tmp_path / "obj.npy"
    np.save(obj, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="not a readable .npy") as e:
        load(obj, dx_um=1)
    error_of(e, obj)
    corrupt = tmp_path / "corrupt.npy"
    corrupt.write_bytes(b"\x93NUMPY\x01\x00garbage")
    with pytest.raises(InputError, match="not a readable .npy") as e:
        load(corrupt, dx_um=1)
    error_of(e, corrupt)


def test_npy_structured_from_another_tool(tmp_path):
    rec = np.zeros(4, dtype=[("x_um", "f8"), ("height_um", "f4")])
    rec["x_um"] = [5.0, 5.25, 5.5, 5.75]
    rec["height_um"] = [1, 2, 3, 4]
    p = tmp_path / "s.npy"
    np.save(p, rec)
    t = load(p)
    assert t.kind == "profile" and t.dx_um == 0.25 and t.meta["x0_um"] == 5.0
    rec["x_um"][2] = 9.0
    np.save(p, rec)
    with pytest.raises(InputError, match="not uniformly spaced: row 2") as e:
        load(p)
    error_of(e, p)
    ts = np.zeros(3, dtype=[("t_s", "f8"), ("value", "f8")])
    ts["t_s"] = [0.0, 0.5, 1.0]
    np.save(p, ts)
    t = load(p)
    assert t.kind == "time" and t.rate_hz == 2.0 and t.unit == "arb"


# ---------------------------------------------------------------------------------------------
# WAV
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("samples", "expected"),
    [
        (np.array([-32768, 0, 16384, 32767], dtype=np.int16), [-1.0, 0.0, 0.5, 32767 / 32768]),
        (np.array([-(2**31), 2**30], dtype=np.int32), [-1.0, 0.5]),
        (np.array([0, 128, 192, 255], dtype=np.uint8), [-1.0, 0.0, 0.5, 127 / 128]),
        (np.array([0.25, -0.75], dtype=np.float32), [0.25, -0.75]),
    ],
)
def test_wav_scaling_to_full_scale(tmp_path, samples, expected):
    p = tmp_path / "s.wav"
    wavfile.write(p, 48_000, samples)
    t = load(p)
    assert t.kind == "time" and t.rate_hz == 48_000.0 and t.unit == "full_scale"
    assert np.array_equal(t.values, np.asarray(expected, dtype=np.float64))


def test_wav_24_bit(tmp_path):
    import struct

    samples = [-(2**23), 0, 2**22, 2**23 - 1]
    payload = b"".join(v.to_bytes(3, "little", signed=True) for v in samples)
    fmt = struct.pack("<HHIIHH", 1, 1, 16_000, 16_000 * 3, 3, 24)
    riff = b"WAVE" + b"fmt " + struct.pack("<I", 16) + fmt + b"data"
    riff += struct.pack("<I", len(payload)) + payload
    p = tmp_path / "s24.wav"
    p.write_bytes(b"RIFF" + struct.pack("<I", len(riff)) + riff)
    t = load(p)  # 24-bit cannot be memory-mapped: the loader falls back to a plain read
    assert t.rate_hz == 16_000.0
    assert np.array_equal(t.values, np.array(samples) / 2.0**23)


def test_wav_first_channel_and_errors(tmp_path):
    p = tmp_path / "st.wav"
    stereo = np.array([[100, -1], [200, -2], [300, -3]], dtype=np.int16)
    wavfile.write(p, 8000, stereo)
    t = load(p, rate_hz=8000)
    assert np.array_equal(t.values, stereo[:, 0] / 32768.0) and t.meta["channels"] == 2
    with pytest.raises(InputError, match="file's rate is 8000 Hz") as e:
        load(p, rate_hz=10_000)
    error_of(e, p)
    with pytest.raises(InputError, match="dx_um does not apply") as e:
        load(p, dx_um=1)
    error_of(e, p)
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF\x10\x00\x00\x00WAVEjunkjunk")
    with pytest.raises(InputError, match="not a readable WAV") as e:
        load(bad)
    error_of(e, bad)
    nanwav = tmp_path / "nan.wav"
    wavfile.write(nanwav, 1000, np.array([0.0, np.inf], dtype=np.float32))
    with pytest.raises(InputError, match="sample 1 is inf") as e:
        load(nanwav)
    error_of(e, nanwav)


# ---------------------------------------------------------------------------------------------
# save and round trips
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".csv", ".npy"])
def test_round_trip_profile_and_time(tmp_path, suffix):
    prof = synthetic("sandpaper", 7)
    back = load(save(prof, tmp_path / f"p{suffix}"))
    same(back, prof)
    assert back.meta["provenance"]["source"] == "synthetic:sandpaper:seed=7"
    for rate in (10_000.0, 44_100.0, 12_345.678, 3.0e3 / 7):
        sig = Texture(
            values=np.linspace(-1, 1, 101) ** 3,
            kind="time",
            rate_hz=rate,
            name="my signal 100%",
            source="lab rig #3\nrun 2",
            unit="m/s^2",
        )
        back = load(save(sig, tmp_path / f"t{suffix}"))
        same(back, sig)
        assert back.meta["provenance"]["source"] == "lab rig #3\nrun 2"


def test_csv_layout_and_provenance(tmp_path):
    from experiment import __version__

    t = Texture(
        values=np.array([0.1, 0.2]),
        kind="profile",
        dx_um=0.5,
        name="w",
        source="synthetic:w:seed=0",
    )
    lines = save(t, tmp_path / "w.csv").read_text().splitlines()
    assert lines[0] == (
        f"# vibrotex {__version__} kind=profile n=2 dx_um=0.5 unit=um name=w "
        "source=synthetic:w:seed=0"
    )
    assert lines[1:] == ["x_um,height_um", "0.0,0.1", "0.5,0.2"]
    s = Texture(values=np.array([1.0]), kind="time", rate_hz=4.0, unit="full_scale")
    assert save(s, tmp_path / "s.csv").read_text().splitlines()[1:] == [
        "t_s,value_full_scale",
        "0.0,1.0",
    ]
    # readers that ignore the title see the contract's plain fields
    rec = np.load(save(s, tmp_path / "s.npy"))
    assert rec.dtype.names == ("t_s", "value")


@settings(max_examples=40, deadline=None)
@given(
    values=arrays(
        np.float64,
        st.integers(1, 40),
        elements=st.floats(allow_nan=False, allow_infinity=False, width=64),
    ),
    dx=st.floats(1e-6, 1e6, allow_nan=False),
)
def test_round_trip_is_exact_for_any_floats(tmp_path_factory, values, dx):
    d = tmp_path_factory.mktemp("rt")
    t = Texture(values=values, kind="profile", dx_um=dx, name="h")
    for suffix in (".csv", ".npy"):
        same(load(save(t, d / f"h{suffix}")), t)


def test_save_errors_and_atomicity(tmp_path, monkeypatch):
    t = synthetic("wood", n=64)
    with pytest.raises(InputError, match="use .csv or .npy"):
        save(t, tmp_path / "w.txt")
    with pytest.raises(InputError, match="does not exist"):
        save(t, tmp_path / "no" / "w.csv")
    with pytest.raises(InputError, match="heights in um"):
        Texture(values=np.ones(3), kind="profile", dx_um=1.0, unit="mm")
    target = tmp_path / "keep.npy"
    target.write_bytes(b"old contents")

    def boom(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(np, "save", boom)
    with pytest.raises(RuntimeError):
        save(t, target)
    assert target.read_bytes() == b"old contents"
    assert sorted(os.listdir(tmp_path)) == ["keep.npy"]  # no temp file left behind


# ---------------------------------------------------------------------------------------------
# synthetic textures
# ---------------------------------------------------------------------------------------------


def test_names_and_defaults():
    assert SYNTHETIC_NAMES == ("wood", "sandpaper", "leather")
    t = synthetic("wood")
    assert (t.n, t.dx_um, t.length_um, t.kind, t.unit) == (20_000, 0.5, 10_000.0, "profile", "um")
    assert t.source == "synthetic:wood:seed=0"


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_reproducible_zero_mean_exact_rq(name):
    legacy = np.random.mtrand._rand  # the global RandomState
    legacy.seed(1)
    state = legacy.get_state()[1].copy()
    a, b, c = synthetic(name, 5), synthetic(name, 5), synthetic(name, 6)
    assert np.array_equal(legacy.get_state()[1], state)  # global RNG untouched
    assert np.array_equal(a.values, b.values)
    assert not np.allclose(a.values, c.values)
    rq = MATERIALS[name].rq_um
    assert abs(a.values.mean()) < 1e-12 * rq
    assert roughness_rq(a.values) == pytest.approx(rq, rel=1e-12)
    assert math.sqrt(np.mean(a.values**2)) == pytest.approx(rq, rel=1e-12)


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_ra_matches_gaussian_closed_form(name):
    # Gaussian heights: E|z| = sqrt(2/pi) sigma, the documented nominal Ra.
    ra = np.mean([roughness_ra(synthetic(name, s).values) for s in range(12)])
    assert ra == pytest.approx(MATERIALS[name].ra_um, rel=0.03)
    assert MATERIALS[name].ra_um == pytest.approx(0.7979 * MATERIALS[name].rq_um, rel=1e-4)


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_psd_terms_have_unit_integrals(name):
    m = MATERIALS[name]

    def area(fn, scale):
        """Integral over (0, 1e4 scale), in pieces so quad sees the peak."""
        pieces = ((0, scale), (scale, 10 * scale), (10 * scale, 1e4 * scale))
        return sum(
            integrate.quad(lambda v: float(fn(np.array([v]))[0]), a, b, limit=400)[0]
            for a, b in pieces
        )

    for peak in m.peaks:
        assert area(peak.shape, peak.frequency_per_mm) == pytest.approx(1.0, rel=1e-6)
    # the background's integral is ~ nu^-2H at the top; the tail beyond 1e4 nu_c is tiny
    assert area(m.background, m.corner_per_mm) == pytest.approx(1.0, rel=2e-3)
    assert sum(p.weight for p in m.peaks) + m.background_weight == pytest.approx(1.0)


def _model_integral(m, lo_per_mm, hi_per_mm):
    return integrate.quad(lambda v: float(m.psd(v)[0]), lo_per_mm, hi_per_mm, limit=400)[0]


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_band_energy_follows_the_model(name):
    """Periodogram of 128 profiles vs quadrature of the continuous model PSD, per band."""
    m = MATERIALS[name]
    power = sum(np.abs(np.fft.rfft(synthetic(name, s).values)) ** 2 for s in range(128))
    step = 1.0 / (20_000 * 0.5e-3)  # Fourier bin spacing, cycles/mm
    f = 50.0 * np.arange(power.size) * step  # Hz at the paper's 50 mm/s
    total = _model_integral(m, 1e-9, (power.size - 0.5) * step)
    edges = [5, 20, 50, 100, 200, 500, 1000, 5000]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = np.flatnonzero((f >= lo) & (f < hi))
        empirical = power[sel].sum() / power.sum()
        # the bins' own extent, so the comparison is not biased by half a bin
        modelled = _model_integral(m, (sel[0] - 0.5) * step, (sel[-1] + 0.5) * step) / total
        assert empirical == pytest.approx(modelled, abs=0.04), (lo, hi)
    # most energy lies within 5-500 Hz at 50 mm/s
    assert _model_integral(m, 0.1, 10.0) / total > 0.8


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_spectral_peak_at_the_characteristic_spacing(name):
    """Smoothed DCT periodogram (the codec's view) of 64 profiles vs the model's peak."""
    from scipy.ndimage import gaussian_filter1d

    m = MATERIALS[name]
    power = sum(dct(synthetic(name, s).values) ** 2 for s in range(64))
    nu = np.arange(power.size) / (2 * power.size * 0.5e-3)  # cycles/mm of DCT component k
    smooth = gaussian_filter1d(power, 5.0)  # sigma 0.25 / mm
    nu_emp = nu[np.argmax(smooth[1:]) + 1]
    grid = np.geomspace(0.05, 100, 20001)
    nu_model = grid[np.argmax(m.psd(grid))]
    assert nu_emp == pytest.approx(nu_model, rel=0.12)
    # ... which is the material's characteristic spacing
    assert nu_model == pytest.approx(1.0 / m.spacing_mm, rel=0.05)


def test_materials_are_clearly_different():
    cent = {n: tx.spectral_centroid_per_mm(synthetic(n)) for n in SYNTHETIC_NAMES}
    order = sorted(cent, key=cent.get)
    assert order == ["leather", "wood", "sandpaper"]
    for lo, hi in zip(order[:-1], order[1:], strict=True):
        assert cent[hi] > 1.5 * cent[lo]
    rq = sorted(MATERIALS[n].rq_um for n in SYNTHETIC_NAMES)
    assert rq[1] > 1.5 * rq[0] and rq[2] > 1.5 * rq[1]


@pytest.mark.parametrize("name", SYNTHETIC_NAMES)
def test_irregular_and_loops_without_a_seam(name):
    x = synthetic(name, 0).values
    p = np.abs(np.fft.rfft(x)) ** 2
    assert p.max() / p.sum() < 0.6  # a grating would put ~all its power in one bin
    assert np.count_nonzero(p > 1e-3 * p.max()) > 50
    # periodic over its length: the step from the last sample to the first is an ordinary one
    assert abs(x[0] - x[-1]) <= np.abs(np.diff(x)).max()


def test_other_grids_and_bad_arguments():
    t = synthetic("leather", 3, n=4001, dx_um=1.0)
    assert t.n == 4001 and t.dx_um == 1.0 and "n=4001" in t.source
    assert roughness_rq(t.values) == pytest.approx(10.0, rel=1e-12)
    for kwargs, pattern in [
        ({"name": "oak"}, r"unknown texture 'oak'; valid names: wood, sandpaper, leather"),
        ({"name": "wood", "seed": -1}, "seed"),
        ({"name": "wood", "seed": True}, "seed"),
        ({"name": "wood", "seed": 1.5}, "seed"),
        ({"name": "wood", "n": 8}, "n must be"),
        ({"name": "wood", "dx_um": 0.0}, "dx_um"),
    ]:
        with pytest.raises(InputError, match=pattern):
            synthetic(**kwargs)


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------


def test_cli_list(capsys):
    assert main(["textures", "list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == list(SYNTHETIC_NAMES)
    for ln, name in zip(lines, SYNTHETIC_NAMES, strict=True):
        m = MATERIALS[name]
        assert f"Rq {m.rq_um:5.1f} um" in ln and f"spacing {m.spacing_mm:5.2f} mm" in ln
    import json

    assert main(["textures", "list", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["wood"]["rq_um"] == MATERIALS["wood"].rq_um


@pytest.mark.parametrize("suffix", [".csv", ".npy"])
def test_cli_make_writes_the_same_profile(tmp_path, capsys, suffix):
    out = tmp_path / f"s{suffix}"
    assert main(["textures", "make", "sandpaper", "-o", str(out), "--seed", "4"]) == 0
    assert "wrote" in capsys.readouterr().out
    same(load(out), synthetic("sandpaper", 4))
    assert main(["textures", "info", str(out), "--json"]) == 0
    assert '"samples": 20000' in capsys.readouterr().out


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "experiment.cli", *args], capture_output=True, text=True, timeout=60
    )


def test_cli_errors_are_one_line_no_traceback(tmp_path):
    proc = _run("textures", "make", "oak", "-o", str(tmp_path / "x.csv"))
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "vibrotex: error: unknown texture 'oak'; valid names: wood, sandpaper, leather"
    )
    assert not (tmp_path / "x.csv").exists()
    bad = write(tmp_path / "bad.csv", "height_um\n1\nfoo\n")
    proc = _run("textures", "info", str(bad), "--dx", "0.5")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"vibrotex: error: {bad}: line 3: 'foo' is not a number"
    proc = _run("textures", "info", str(tmp_path / "missing.npy"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "missing.npy: no such file" in proc.stderr


@pytest.mark.parametrize("token", ["1_000", "\u0664", "1.0\x00", "\uff11"])
def test_numbers_in_other_notations_are_refused_by_line(tmp_path, token):
    """Python's float() takes 1_000 and other scripts' digits, numpy drops a trailing NUL:
    the texture loader read them as numbers (the input audit)."""
    from experiment.codec import textures as tx

    path = tmp_path / "t.csv"
    path.write_bytes(f"height_um\n0.1\n{token}\n0.3\n0.4\n".encode())
    with pytest.raises(InputError, match="line 3: .* is not a number"):
        tx.load(path, dx_um=0.5)
    path.write_bytes(b"height_um\n0.1\n-2.5E-3\n+3\n.4\n")
    assert tx.load(path, dx_um=0.5).values.tolist() == [0.1, -0.0025, 3.0, 0.4]


def test_roughness_and_centroid_do_not_depend_on_the_scale():
    """At 1e-300 um Rq read 0 beside Ra 8e-301 (Rq >= Ra always), at 1e300 Rq inf and the
    centroid nan (the input audit)."""
    from experiment.codec.textures import Texture, synthetic
    from experiment.codec.textures.measures import (
        roughness_ra,
        roughness_rq,
        spectral_centroid_per_mm,
    )

    wood = synthetic("wood")
    rq, ra, cen = (
        roughness_rq(wood.values),
        roughness_ra(wood.values),
        spectral_centroid_per_mm(wood),
    )
    for s in (1e-300, 1e300):
        scaled = Texture(wood.values * s, dx_um=wood.dx_um)
        assert roughness_rq(scaled.values) / s == pytest.approx(rq, rel=1e-12)
        assert roughness_ra(scaled.values) / s == pytest.approx(ra, rel=1e-12)
        assert spectral_centroid_per_mm(scaled) == pytest.approx(cen, rel=1e-12)
