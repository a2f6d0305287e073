"""Numerical stress tests of the codec: degenerate, extreme and hostile signals."""

import numpy as np
import pytest

from experiment.codec.dct import dct
from experiment.codec.pipeline import CodecParams, compress, decode, encode
from experiment.codec.textures import Texture, synthetic
from experiment.errors import InputError

METHODS = [
    CodecParams(),
    CodecParams("linear", 14),
    CodecParams("linear", 14, quantizer="midtread"),
    CodecParams("log", 14),
    CodecParams("threshold", shift_db=0.0),
    CodecParams("threshold+linear", 8, shift_db=0.0),
    CodecParams("threshold+log", 8, shift_db=0.0),
    CodecParams("linear", 14, entropy="fixed"),
    CodecParams("linear", 14, entropy="huffman"),
    CodecParams("linear", 14, entropy="rans"),
    CodecParams("perceptual", step=0.3),
    CodecParams("perceptual", step=0.3, skin_limit_hz=None, entropy="huffman"),
]
IDS = [f"{p.method}-{p.quantizer}-{p.entropy}" for p in METHODS]


def roundtrip(values, params, **kw):
    tex = Texture(values=np.asarray(values), dx_um=kw.pop("dx_um", 0.5), **kw)
    rep = compress(tex, params)
    dec = decode(rep.encoded.data)
    np.testing.assert_array_equal(dec.spectrum, rep.encoded.spectrum)
    assert np.all(np.isfinite(dec.texture.values))
    return tex, rep, dec


@pytest.mark.parametrize("params", METHODS, ids=IDS)
@pytest.mark.parametrize("value", [0.0, 3.5, -1e-9])
def test_constant_and_all_zero_signals(params, value):
    tex, rep, dec = roundtrip(np.full(1000, value), params)
    # only the mean is non-zero; max == min in the spectrum of the survivors
    if params.method in ("log", "threshold+log") and value == 0.0:
        assert rep.encoded.stats.nonzero_components == 0
    np.testing.assert_allclose(dec.texture.values, value, atol=1e-12 + 1e-9 * abs(value))
    assert rep.errors.max_abs_error <= 1e-9 * max(1.0, abs(value))


@pytest.mark.parametrize("params", METHODS, ids=IDS)
def test_single_spike(params):
    x = np.zeros(2001)
    x[1000] = 10.0
    tex, rep, dec = roundtrip(x, params)
    # a spike spreads over every component: the band limit keeps only part of its energy
    c = dct(x)
    k = rep.encoded.header.k
    in_band = np.dot(c[:k], c[:k])
    assert in_band < np.dot(c, c) or (k == tex.n and params.skin_limit_hz is None)
    if params.method == "none":
        assert rep.errors.snr_in_band_db == float("inf")  # exact within the band
        assert rep.errors.as_dict()["snr_in_band_db"] is None  # JSON has no inf


@pytest.mark.parametrize("params", METHODS, ids=IDS)
@pytest.mark.parametrize("scale", [1e-9, 1e-3, 1.0, 1e3, 1e6])
def test_dynamic_range(params, scale):
    base = synthetic("sandpaper", seed=3).values[:4000]
    base = base / np.abs(base).max()
    tex, rep, dec = roundtrip(base * scale, params)
    if params.method in ("linear",) and params.entropy != "fixed":
        # linear quantization is scale-invariant: the same indices at every scale
        ref = encode(Texture(values=base, dx_um=0.5), params)
        np.testing.assert_allclose(
            rep.encoded.spectrum / scale, ref.spectrum, rtol=1e-9, atol=1e-12
        )


@pytest.mark.parametrize("params", METHODS, ids=IDS)
@pytest.mark.parametrize("n", [1, 2, 3, 1001])
def test_tiny_and_odd_lengths(params, n):
    x = np.random.default_rng(n).normal(size=n)
    tex, rep, dec = roundtrip(x, params)
    assert dec.texture.n == n


def test_a_million_samples():
    x = np.random.default_rng(0).normal(size=1_000_000)
    for params in (CodecParams("linear", 14), CodecParams("threshold", shift_db=-10.0)):
        tex, rep, dec = roundtrip(x, params)
        assert rep.encoded.header.k == 20001  # k <= 1000 Hz * 2 N dx / v
        assert dec.texture.n == 1_000_000


def test_float32_input_equals_float64_of_the_same_values():
    x32 = synthetic("wood").values.astype(np.float32)
    a = encode(Texture(values=x32, dx_um=0.5), CodecParams("linear", 14))
    b = encode(Texture(values=x32.astype(np.float64), dx_um=0.5), CodecParams("linear", 14))
    assert a.data == b.data


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_and_inf_are_clear_errors(bad):
    x = np.zeros(10)
    x[4] = bad
    with pytest.raises(InputError, match="sample 4"):
        Texture(values=x, dx_um=0.5)


def test_overflowing_input_is_a_clear_error():
    from experiment.errors import CodecError

    x = np.full(100, 1e307)
    x[::2] = -1e307
    with pytest.raises(CodecError, match="overflow"):
        encode(Texture(values=x, dx_um=0.5), CodecParams("linear", 4))


@pytest.mark.parametrize("levels", [2, 65536])
@pytest.mark.parametrize("method", ["linear", "log"])
def test_extreme_level_counts(levels, method):
    tex, rep, dec = roundtrip(synthetic("leather").values, CodecParams(method, levels))
    idx_levels = rep.encoded.header.levels
    assert idx_levels == levels
    if levels == 65536 and method == "linear":
        assert rep.errors.snr_in_band_db > 80


def test_log_quantization_of_single_sign_spectra_and_zeros():
    n = 512
    i = np.arange(n)
    # a sum of basis cosines with positive coefficients and exact zeros elsewhere
    c = np.zeros(n)
    c[[1, 5, 9, 40]] = [4.0, 1.0, 0.25, 0.5]
    x = np.array(
        [
            sum(
                ck * np.sqrt(2 / n) * np.cos(np.pi * k * (2 * i + 1) / (2 * n))
                for k, ck in enumerate(c)
                if ck
            )
        ]
    ).ravel()
    tex, rep, dec = roundtrip(x, CodecParams("log", 4, skin_limit_hz=None))
    assert rep.encoded.header.n_neg == 0  # all levels went to the positive side
    kept = np.abs(dec.spectrum) > 1e-6
    assert set(np.flatnonzero(kept)) <= set(np.flatnonzero(np.abs(dct(x)) > 1e-12))
    tex, rep, dec = roundtrip(-x, CodecParams("log", 4, skin_limit_hz=None))
    assert rep.encoded.header.n_neg == 4


@pytest.mark.parametrize("shift", [-200.0, 200.0])
def test_extreme_threshold_shifts(shift):
    tex = synthetic("wood")
    enc = encode(tex, CodecParams("threshold", shift_db=shift))
    c = dct(tex.values)[: enc.header.k]
    if shift > 0:
        assert enc.stats.nonzero_components == (1 if c[0] != 0 else 0)  # only the mean survives
    else:
        assert enc.stats.nonzero_components == np.count_nonzero(c)  # nothing is truncated
    np.testing.assert_array_equal(decode(enc.data).spectrum, enc.spectrum)
