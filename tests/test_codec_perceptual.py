"""The perceptual quantizer: its definition, its side section, and the decoder's inverse."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import perceptual as pq
from experiment.codec.bitstream import unpack_all
from experiment.codec.dct import dct, idct
from experiment.codec.pipeline import CodecParams, band_limit, compress, decode, encode
from experiment.codec.textures import Texture, synthetic
from experiment.errors import CodecError


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(-40000, 40000), max_size=200))
def test_zigzag_round_trip_and_order(values):
    q = np.array(values, dtype=np.int64)
    z = pq.zigzag(q)
    np.testing.assert_array_equal(pq.unzigzag(z), q)
    assert np.all(z >= 0)
    np.testing.assert_array_equal(z, np.where(q < 0, -2 * q - 1, 2 * q))


@pytest.mark.parametrize("k", [1, 3, 4, 5, 401, 20000, 48000])
def test_band_edges_are_half_octaves(k):
    e = pq.band_edges(k)
    assert e[0] == 0 and e[-1] == k and np.all(np.diff(e) > 0)
    inner = e[2:-1]
    if inner.size > 1:
        ratios = inner[1:] / inner[:-1]
        assert np.all(ratios <= 2**0.5 + 1e-12)  # never wider than half an octave...
        assert np.all(ratios[inner[:-1] >= 64] >= 1.40)  # ...and close to it when large


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=200),
    st.floats(0.05, 10.0),
)
def test_dead_zone_definition_and_error_bound(values, step):
    """q = sign(C) floor(|C|/step + 1 - theta): zero iff |C| < theta step, error <= theta step."""
    c = np.array(values)
    steps = np.full(c.size, step)
    q = pq.quantize(c, steps)
    theta = pq.DEAD_ZONE
    ratio = np.abs(c) / step
    assert np.all((q == 0) == (ratio + 1 - theta < 1))
    err = np.abs(c - pq.dequantize(q, steps))
    assert np.all(err <= theta * step * (1 + 1e-12) + 1e-12)
    assert np.all(np.sign(q) * np.sign(c) >= 0)


def test_gain_is_the_code_at_block_centres_and_linear_between():
    codes = np.array([0, 8, -8])
    block = 10
    centres = np.array([4.5, 14.5, 24.5])
    np.testing.assert_allclose(pq.gain_at(codes, block, centres), [1.0, 2.0, 0.5])
    np.testing.assert_allclose(pq.gain_at(codes, block, np.array([9.5])), [1.0 * 2**0.5])
    g = pq.gain(codes, block, 30)
    assert g[0] == 1.0 and g[-1] == 0.5  # constant beyond the end centres


def test_envelope_codes_follow_the_block_level():
    """Alternating +-a blocks (mean zero): RMS a; codes 8 gamma log2(a / median a)."""
    amps = [0.1, 1.6, 0.4, 0.4]
    x = np.concatenate([a * (-1.0) ** np.arange(500) for a in amps])
    codes = pq.envelope_codes(x, 500, gamma=0.75)
    median = 0.4
    expected = [round(8 * 0.75 * np.log2(a / median)) for a in amps]
    assert codes.tolist() == expected  # [-12, 12, 0, 0]


def test_side_section_round_trip_and_checks():
    side = pq.Side(
        block=500, gains=np.array([-3, 0, 4]), steps=np.arange(pq.band_edges(1500).size - 1)
    )
    raw = side.to_bytes()
    back = pq.Side.from_bytes(memoryview(raw), 1500, 1500)
    assert back.block == 500 and back.gains.tolist() == [-3, 0, 4]
    np.testing.assert_array_equal(back.steps, side.steps)
    with pytest.raises(CodecError):
        pq.Side.from_bytes(memoryview(raw), 1600, 1500)  # envelope does not cover N
    with pytest.raises(CodecError):
        pq.Side.from_bytes(memoryview(raw[:-1]), 1500, 1500)
    # big jumps between bands: one byte a band; no envelope: block 0, no codes
    nb = pq.band_edges(1500).size - 1
    jumpy = pq.Side(block=0, gains=np.zeros(0, np.int64), steps=np.arange(nb) * 20 % 256)
    back = pq.Side.from_bytes(memoryview(jumpy.to_bytes()), 1500, 1500)
    assert not back.has_envelope and back.steps.tolist() == jumpy.steps.tolist()
    np.testing.assert_array_equal(pq.gain(back.gains, back.block, 7), np.ones(7))


@pytest.mark.parametrize("band", [1000.0, None])
@pytest.mark.parametrize("step", [0.05, 0.5, 3.0])
def test_perceptual_round_trip_matches_its_definition(band, step):
    """Decoding is bit exact, and the spectrum is the definition applied to x / g."""
    tex = synthetic("sandpaper")
    params = CodecParams("perceptual", step=step, skin_limit_hz=band)
    enc = encode(tex, params)
    dec = decode(enc.data)
    np.testing.assert_array_equal(dec.spectrum, enc.spectrum)
    side = enc.side
    assert side is not None and dec.side is not None
    g = pq.gain(side.gains, side.block, tex.n)
    k = band_limit(tex, params)
    c = dct(tex.values / g)[:k]
    delta = step * np.sqrt(np.sum(c[1:] ** 2) / tex.n)
    steps = delta * 10.0 ** (side.steps / 80.0).repeat(np.diff(pq.band_edges(k)))
    expected = np.sign(c) * np.floor(np.abs(c) / steps + 1 - pq.DEAD_ZONE) * steps
    expected[0] = c[0]
    np.testing.assert_allclose(dec.spectrum, expected, rtol=1e-12, atol=1e-12 * np.abs(c).max())
    np.testing.assert_allclose(dec.texture.values, idct(dec.spectrum, n=tex.n) * g, rtol=1e-12)
    assert enc.header.method == enc.header.quantizer == "perceptual"


def test_finer_steps_give_larger_files_and_less_error():
    tex = synthetic("wood")
    sizes, snrs = [], []
    for step in (2.0, 0.5, 0.1):
        rep = compress(tex, CodecParams("perceptual", step=step, skin_limit_hz=None))
        sizes.append(rep.encoded.stats.compressed_bytes)
        snrs.append(rep.errors.snr_db)
    assert sizes == sorted(sizes) and snrs == sorted(snrs)


def test_the_step_table_follows_the_threshold_curve():
    """Codes are 4 alpha (T_b - T_min) quarter-dB: zero where the curve is lowest, and
    larger where it is higher."""
    tex = synthetic("wood")
    enc = encode(tex, CodecParams("perceptual", step=0.3, skin_limit_hz=None))
    steps = enc.side.steps
    assert steps.min() == 0 and steps.max() > 0


def test_tampered_side_sections_are_refused():
    import struct
    import zlib

    tex = synthetic("wood")
    data = encode(tex, CodecParams("perceptual", step=0.3)).data
    h, z, s, side = unpack_all(data)
    start = data.index(bytes(side))
    body = bytearray(data[:-4])
    body[start] = (body[start] + 1) % 128  # block length no longer tiles N
    with pytest.raises(CodecError):
        decode(bytes(body) + struct.pack("<I", zlib.crc32(bytes(body))))


def test_a_constant_signal_is_exact():
    tex = Texture(values=np.full(3000, 2.5), dx_um=0.5)
    rep = compress(tex, CodecParams("perceptual", step=0.3))
    np.testing.assert_allclose(decode(rep.encoded.data).texture.values, 2.5, rtol=1e-12)
