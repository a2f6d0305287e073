"""The codec end to end: sizes in the paper's accounting, bit-exact decoding, threshold
truncation and band limits against independent computations, hostile bitstreams."""

import math
import struct
import zlib
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from experiment.codec import bitstream
from experiment.codec.dct import dct, idct
from experiment.codec.pipeline import CodecParams, band_limit, compress, decode, encode, evaluate
from experiment.codec.textures import Texture, synthetic
from experiment.codec.threshold import load_curve
from experiment.errors import CodecError

ALL_METHODS = [
    CodecParams(),
    CodecParams("linear", 14),
    CodecParams("linear", 14, quantizer="midtread"),
    CodecParams("log", 8),
    CodecParams("threshold", shift_db=0.0),
    CodecParams("threshold+linear", 10, shift_db=2.0),
    CodecParams("threshold+log", 12, shift_db=-4.0),
    CodecParams("linear", 14, entropy="fixed"),
    CodecParams("linear", 6, skin_limit_hz=None),
    CodecParams("threshold", shift_db=0.0, velocity_range_mm_s=(20.0, 200.0)),
    CodecParams("linear", 14, quantizer="midtread", skin_limit_hz=None),
    CodecParams("log", 14, skin_limit_hz=None),
]


@pytest.fixture(scope="module")
def wood() -> Texture:
    return synthetic("wood", seed=0)


@pytest.mark.parametrize(
    "levels,percent", [(4, 12.5), (6, 16.2), (8, 18.8), (10, 20.8), (12, 22.4), (14, 23.8)]
)
def test_paper_accounting_reproduces_the_published_sizes(wood, levels, percent):
    stats = encode(wood, CodecParams("linear", levels)).stats
    assert round(100 * stats.paper_ratio, 1) == percent
    assert stats.paper_ratio == pytest.approx(math.log2(levels) / 16)


@pytest.mark.parametrize(
    "params", ALL_METHODS, ids=lambda p: f"{p.method}-{p.levels}-{p.quantizer}"
)
def test_decoding_is_bit_exact_and_sizes_are_honest(wood, params):
    enc = encode(wood, params)
    dec = decode(enc.data)
    np.testing.assert_array_equal(dec.spectrum, enc.spectrum)
    assert dec.texture.n == wood.n and dec.texture.dx_um == wood.dx_um
    s = enc.stats
    assert s.compressed_bytes == len(enc.data)
    assert s.original_bytes == 2 * wood.n
    assert s.ratio == len(enc.data) / (2 * wood.n)
    assert s.ratio_in_band == len(enc.data) / (2 * s.kept_components)
    assert s.kept_components + s.dropped_components == wood.n
    assert s.nonzero_components == np.count_nonzero(dec.spectrum)


def test_method_none_is_lossless_within_the_band(wood):
    enc = encode(wood, CodecParams())
    c = dct(wood.values - enc.header.offset)  # the AC part, less the mean the header records
    np.testing.assert_array_equal(enc.spectrum, c[: enc.header.k])
    # that mean against the exactly rounded one: pairwise summation's bound (22 ulp of sum |x|)
    exact = math.fsum(wood.values.tolist()) / wood.n
    assert enc.header.detrend == "mean"
    assert abs(enc.header.offset - exact) <= 22 * 2**-53 * float(np.abs(wood.values).mean())
    plain = encode(wood, CodecParams(detrend="none"))
    np.testing.assert_array_equal(plain.spectrum, dct(wood.values)[: plain.header.k])
    full = encode(wood, CodecParams(skin_limit_hz=None))
    np.testing.assert_allclose(decode(full.data).texture.values, wood.values, atol=1e-9)


def test_band_limit_of_the_paper_scene(wood):
    # f_k = v k / (2 N dx) = 2.5 k Hz: skin 1 kHz -> k <= 400; display 1.5 kHz -> k <= 600
    assert band_limit(wood, CodecParams()) == 401
    # range 20..200 mm/s: display at 200 mm/s gives f = 10 k <= 1500 -> k <= 150
    assert band_limit(wood, CodecParams(velocity_range_mm_s=(20, 200))) == 151
    assert band_limit(wood, CodecParams(skin_limit_hz=None)) == wood.n


@settings(max_examples=60, deadline=None)
@given(
    st.integers(10, 5000),
    st.floats(0.05, 5.0),
    st.floats(5.0, 300.0),
    st.floats(1.0, 20.0),
    st.floats(100.0, 2000.0),
)
def test_band_limit_matches_a_direct_count(n, dx, v_min, span, skin):
    t = Texture(values=np.zeros(n), dx_um=dx)
    p = CodecParams(velocity_range_mm_s=(v_min, v_min * span), skin_limit_hz=skin)
    k = np.arange(n)
    f_lo = v_min * k / (2 * n * dx * 1e-3)
    f_hi = v_min * span * k / (2 * n * dx * 1e-3)
    ok = (f_hi <= 1500.0 * (1 + 1e-9)) & (f_lo <= skin * (1 + 1e-9))
    expect = int(np.flatnonzero(~ok)[0]) if not ok.all() else n
    assert abs(band_limit(t, p) - expect) <= (
        1 if np.any(np.isclose(f_hi, 1500) | np.isclose(f_lo, skin)) else 0
    )


def _interp_threshold(curve, f):
    """Scalar linear interpolation in log10 f with flat ends (second implementation)."""
    fs, ts = list(curve.frequency_hz), list(curve.threshold_db)
    if f <= fs[0]:
        return ts[0]
    if f >= fs[-1]:
        return ts[-1]
    for i in range(len(fs) - 1):
        if fs[i] <= f <= fs[i + 1]:
            w = (math.log10(f) - math.log10(fs[i])) / (math.log10(fs[i + 1]) - math.log10(fs[i]))
            return ts[i] + w * (ts[i + 1] - ts[i])
    raise AssertionError


@pytest.mark.parametrize("shift", [-6.0, 0.0, 4.0])
def test_threshold_truncation_matches_a_scalar_reference(shift):
    tex = synthetic("sandpaper", seed=1)
    enc = encode(tex, CodecParams("threshold", shift_db=shift))
    c = dct(tex.values - enc.header.offset)  # the AC part the codec transforms
    curve = load_curve("fingertip-default")
    n = tex.n
    kept = []
    for k in range(enc.header.k):
        amp = abs(c[k]) * math.sqrt(2 / n)
        f = 50.0 * k / (2 * n * 0.5e-3)
        if k == 0 or (amp > 0 and 20 * math.log10(amp) >= _interp_threshold(curve, f) + shift):
            kept.append(k)
    assert np.flatnonzero(enc.spectrum).tolist() == [k for k in kept if c[k] != 0]
    np.testing.assert_array_equal(enc.spectrum[kept], c[kept])
    assert 0 < len(kept) < enc.header.k  # the scene actually truncates something


def test_velocity_robust_truncation_matches_dense_velocity_sampling():
    tex = synthetic("leather", seed=2)
    lo, hi = 20.0, 120.0
    p = CodecParams("threshold", shift_db=0.0, velocity_range_mm_s=(lo, hi))
    enc = encode(tex, p)
    k = enc.header.k
    c = dct(tex.values)[:k]
    curve = load_curve("fingertip-default")
    amp_db = 20 * np.log10(np.maximum(np.abs(c) * np.sqrt(2 / tex.n), 1e-300))
    v = np.geomspace(lo, hi, 4001)
    f = v[:, None] * np.arange(k)[None, :] / (2 * tex.n * 0.5e-3)
    t_min = curve.at(f).min(axis=0)
    dense = amp_db >= t_min
    dense[0] = True
    exact = enc.spectrum != 0
    exact[0] = True
    # sampling can only miss minima, never invent them
    assert np.all(dense <= exact)
    margin = np.abs(amp_db - t_min)
    assert np.all((dense == exact) | (margin < 0.05))
    # robust keeps at least what any single speed in the range keeps
    for speed in (lo, 50.0, hi):
        single = encode(
            tex,
            CodecParams("threshold", shift_db=0.0, velocity_mm_s=speed, velocity_range_mm_s=None),
        )
        kk = min(k, single.header.k)
        assert np.all((single.spectrum[:kk] != 0) <= exact[:kk])


def test_combination_quantizes_only_the_survivors(wood):
    thr = encode(wood, CodecParams("threshold", shift_db=0.0))
    comb = encode(wood, CodecParams("threshold+linear", 8, shift_db=0.0))
    assert np.array_equal(thr.spectrum != 0, comb.spectrum != 0)
    survivors = thr.spectrum[thr.spectrum != 0]
    step = (survivors.max() - survivors.min()) / 7
    assert np.abs(comb.spectrum[comb.spectrum != 0] - survivors).max() <= step / 2 * (1 + 1e-9)
    assert comb.stats.paper_ratio == pytest.approx(thr.stats.paper_ratio * 3 / 16)


def test_huffman_beats_fixed_length_and_both_decode_identically(wood):
    huff = encode(wood, CodecParams("linear", 14, skin_limit_hz=None))
    fixed = encode(wood, CodecParams("linear", 14, skin_limit_hz=None, entropy="fixed"))
    np.testing.assert_array_equal(decode(huff.data).spectrum, decode(fixed.data).spectrum)
    assert huff.stats.compressed_bytes < fixed.stats.compressed_bytes
    # fixed length: ceil(log2 14) = 4 bits a component
    assert fixed.stats.payload_bytes == 1 + math.ceil(4 * wood.n / 8)


def test_zero_map_runlength_and_bitmap_give_the_same_positions(wood):
    from experiment.codec.streams import read_zeromap, zeromap_block

    rng = np.random.default_rng(5)
    masks = [rng.random(3000) < d for d in (0.02, 0.5, 0.98)]
    few = np.zeros(3000, bool)
    few[[7, 2999]] = True
    masks += [few, ~few, ~np.eye(1, 3000, 0, dtype=bool)[0]]
    periodic = np.arange(3000) % 50 == 3  # equal gaps: one Huffman code beats any Rice code
    masks += [periodic, ~periodic]
    kinds = set()
    for mask in masks:
        kind, block = zeromap_block(mask)
        kinds.add((kind, block[:1]))
        pos = read_zeromap(kind, memoryview(block), mask.size, int(mask.sum()))
        np.testing.assert_array_equal(pos, np.flatnonzero(mask))
        bitmap_len = (mask.size + 7) // 8
        assert len(block) <= bitmap_len
    # random (geometric gaps: Rice), periodic (Huffman), sparse and nearly full, and a
    # handful of marks (plain position list) all occur
    assert {
        ("runlength", b"\x00"),
        ("zeroruns", b"\x00"),
        ("runlength", b"\x01"),
        ("zeroruns", b"\x01"),
        ("runlength", b"\x02"),
        ("zeroruns", b"\x02"),
    } <= kinds


def test_error_stats_agree_with_parseval(wood):
    rep = compress(wood, CodecParams("linear", 6))
    c = dct(wood.values)
    err = c.copy()
    err[: rep.encoded.header.k] -= rep.encoded.spectrum
    expect = 10 * math.log10(np.dot(c, c) / np.dot(err, err))
    assert rep.errors.snr_db == pytest.approx(expect, rel=1e-9)
    xr = idct(rep.encoded.spectrum, n=wood.n)
    assert rep.errors.max_abs_error == pytest.approx(np.abs(wood.values - xr).max())
    assert rep.errors.perceptual_error_components > 0


finite_signals = st.integers(1, 400).flatmap(
    lambda n: st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=n, max_size=n)
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(finite_signals, st.integers(2, 64), st.sampled_from(["paper", "midtread", "log"]))
@example([2.0188339726383824e-286, 2.316007289110099e-279], 2, "log")  # found by CI's draw
def test_round_trip_error_within_the_quantizer_bound(values, levels, kind):
    if kind == "midtread":
        levels = max(levels, 3)
    tex = Texture(values=np.array(values), dx_um=0.5)
    method = "log" if kind == "log" else "linear"
    quantizer = "paper" if kind == "log" else kind
    enc = encode(tex, CodecParams(method, levels, quantizer=quantizer, skin_limit_hz=None))
    dec = decode(enc.data)
    np.testing.assert_array_equal(dec.spectrum, enc.spectrum)
    c = dct(tex.values - enc.header.offset)  # the AC part the codec transforms
    h = enc.header
    if kind == "log":
        # the round-off floor, 16 eps ||c||, with a norm that does not underflow (numpy's
        # sqrt(c . c) is 0 for values near 1e-280, where the codec's floor is not)
        peak = np.abs(c).max()
        norm = peak * np.linalg.norm(c / peak) if peak > 0 else 0.0
        nz = np.abs(c) > 16 * np.finfo(float).eps * norm
        for side in (c > 0, c < 0):  # and the 60 dB floor below each sign's maximum
            if side.any():
                nz[side] &= np.abs(c[side]) >= np.abs(c[side]).max() * 1e-3
        step = max(h.step, h.step2)
        assert np.all(np.sign(dec.spectrum[nz]) == np.sign(c[nz]))
        ratio = np.abs(np.log(np.abs(dec.spectrum[nz])) - np.log(np.abs(c[nz])))
        assert np.all(ratio <= step / 2 * (1 + 1e-9) + 1e-9)
        assert np.all(dec.spectrum[~nz] == 0)
    else:
        bound = h.step / 2 * (1 + 1e-9) + 1e-9 * (1 + np.abs(c).max())
        assert np.all(np.abs(dec.spectrum - c) <= bound)
        # Parseval: the signal error is the coefficient error
        e = dec.texture.values - tex.values
        assert np.dot(e, e) <= c.size * bound**2 * (1 + 1e-6) + 1e-12


def _resign(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def test_every_truncation_and_single_byte_flip_is_rejected(wood):
    data = encode(wood, CodecParams("threshold+linear", 8, shift_db=0.0)).data
    for cut in range(0, len(data), 7):
        with pytest.raises(CodecError):
            decode(data[:cut])
    for i in range(0, len(data), 3):
        bad = bytearray(data)
        bad[i] ^= 0x5A
        with pytest.raises(CodecError):
            decode(bytes(bad))


@pytest.mark.parametrize(
    "offset,fmt,value,match",
    [
        (12, "<I", 2**31, "implausible sample count"),
        (16, "<I", 10**6, "band limit"),
        (20, "<I", 10**6, "stores M"),
        (24, "<I", 70000, "levels"),
        (4, "<B", 9, "version"),
        (6, "<B", 77, "method"),
        (32, "<d", float("nan"), "spacing"),
        (10, "<H", 60000, "fill level"),
    ],
)
def test_implausible_fields_are_rejected_before_allocation(wood, offset, fmt, value, match):
    data = bytearray(encode(wood, CodecParams("linear", 8)).data[:-4])
    struct.pack_into(fmt, data, offset, value)
    with pytest.raises(CodecError, match=match):
        decode(_resign(bytes(data)))


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(st.data())
def test_fuzzed_bitstreams_with_valid_crc_never_crash(data):
    tex = synthetic("wood", seed=0)
    base = _BASES.setdefault("wood", [encode(tex, p).data[:-4] for p in ALL_METHODS[:8]])
    body = bytearray(data.draw(st.sampled_from(base)))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(body) - 1))
        body[i] = data.draw(st.integers(0, 255))
    try:
        dec = decode(_resign(bytes(body)))
    except CodecError:
        return
    assert dec.texture.n <= bitstream.MAX_SAMPLES and np.all(np.isfinite(dec.spectrum))


_BASES: dict[str, list[bytes]] = {}


def test_evaluate_without_decoded_texture_matches(wood):
    enc = encode(wood, CodecParams("log", 10))
    assert evaluate(wood, enc) == evaluate(wood, enc, decode(enc.data).texture)


def test_midtread_zero_level_travels_in_the_zero_map(wood):
    """Full band, most indices are the zero level: with Huffman (at least one bit a symbol),
    coding them as positions must pay off; the automatic choice is never larger."""
    from experiment.codec.quantize import dequantize, quantize

    p = CodecParams("linear", 14, quantizer="midtread", skin_limit_hz=None, entropy="huffman")
    enc = encode(wood, p)
    assert enc.header.zeromap != "none" and enc.header.m < wood.n
    auto = encode(wood, replace(p, entropy="auto"))
    assert auto.stats.compressed_bytes <= enc.stats.compressed_bytes
    np.testing.assert_array_equal(auto.spectrum, enc.spectrum)
    idx, qp = quantize(dct(wood.values), 14, "midtread")
    np.testing.assert_array_equal(enc.spectrum, dequantize(idx, qp))  # same values as plain
    # cost of the plain Huffman stream of all N indices, >= 1 bit each
    assert enc.stats.compressed_bytes < wood.n / 8


def test_time_signals_keep_their_rate_and_unit():
    rng = np.random.default_rng(9)
    sig = Texture(values=rng.normal(size=3000), kind="time", rate_hz=10000.0, unit="m_s2")
    enc = encode(sig, CodecParams("linear", 12))
    assert enc.header.k == 601  # f_k = k fs / 2N <= 1000 Hz
    dec = decode(enc.data).texture
    assert (dec.kind, dec.rate_hz, dec.dx_um, dec.unit) == ("time", 10000.0, None, "m_s2")


def test_dominant_mid_rise_level_travels_as_the_fill(wood):
    """Full band, the paper's grid puts most components on one non-zero level: the file
    lists the others' positions and names that level as the fill."""
    from experiment.codec.quantize import dequantize, quantize

    enc = encode(wood, CodecParams("linear", 14, skin_limit_hz=None, entropy="huffman"))
    idx, qp = quantize(dct(wood.values), 14, "paper")
    dominant = int(np.argmax(np.bincount(idx)))
    assert enc.header.fill == dominant + 1
    assert dequantize(np.array([dominant]), qp)[0] != 0.0
    np.testing.assert_array_equal(decode(enc.data).spectrum, dequantize(idx, qp))
    assert enc.stats.compressed_bytes < wood.n / 8  # below Huffman's 1-bit-a-symbol floor
    # with truncation the unlisted positions must stay zero: no fill
    comb = encode(wood, CodecParams("threshold+linear", 14, shift_db=-40.0, skin_limit_hz=None))
    assert comb.header.fill == 0


def test_a_fill_level_that_overflows_is_rejected(wood):
    """A fill level that dequantizes to inf must be refused even when every stored value is
    finite (here only the top level, the fill, overflows)."""
    from dataclasses import replace

    from experiment.codec.streams import fill_value

    h = encode(wood, CodecParams("linear", 14, skin_limit_hz=None)).header
    assert h.fill > 0 and fill_value(h) != 0.0
    crafted = replace(h, fill=14, base=0.0, step=1.4e307)  # level 12 finite, level 13 inf
    with pytest.raises(CodecError, match="non-finite"):
        fill_value(crafted)


def test_paper_accounting_counts_every_method_against_the_band(wood):
    """Under a band limit every method is counted against the K in-band components: a
    truncation that keeps them all is the original size (it was K/N, 2 %, beside linear
    quantization's log2(L)/16 of the same band), and a combination multiplies its survivors'
    share by log2(L)/16 (the scientific audit)."""
    everything = encode(wood, CodecParams("threshold", shift_db=-400.0))  # nothing truncated
    k = everything.header.k
    assert k == 401 < wood.n and np.count_nonzero(everything.spectrum) == k
    assert everything.stats.paper_ratio == 1.0
    thr = encode(wood, CodecParams("threshold", shift_db=0.0))
    survivors = np.count_nonzero(thr.spectrum)  # the decoded spectrum: what was stored
    assert 0 < survivors < k and thr.stats.paper_ratio == pytest.approx(survivors / k)
    comb = encode(wood, CodecParams("threshold+linear", 8, shift_db=0.0))
    assert comb.stats.paper_ratio == pytest.approx(survivors / k * 3 / 16)
    lin = encode(wood, CodecParams("linear", 14))
    assert lin.stats.paper_ratio == pytest.approx(math.log2(14) / 16)
    # without a band limit K = N: the paper's case, unchanged
    full = encode(wood, CodecParams("threshold", shift_db=0.0, skin_limit_hz=None))
    assert full.header.k == wood.n
    assert full.stats.paper_ratio == pytest.approx(np.count_nonzero(full.spectrum) / wood.n)
