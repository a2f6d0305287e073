"""The perceptual quantizer: its definition, its side section, and the decoder's inverse."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import perceptual as pq
from experiment.codec.bitstream import unpack_all
from experiment.codec.dct import dct, idct
from experiment.codec.pipeline import CodecParams, band_limit, compress, decode, encode
from experiment.codec.rans import varints
from experiment.codec.scene import scene_threshold_db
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
    """The version 2-3 layout (envelope and step table), read as such."""
    side = pq.Side(
        block=500, gains=np.array([-3, 0, 4]), steps=np.arange(pq.band_edges(1500).size - 1)
    )
    raw = side.to_bytes()
    back = pq.Side.from_bytes(memoryview(raw), 1500, 1500, 3)
    assert back.block == 500 and back.gains.tolist() == [-3, 0, 4]
    assert back.coded is None and back.energy is None
    np.testing.assert_array_equal(back.steps, side.steps)
    with pytest.raises(CodecError):
        pq.Side.from_bytes(memoryview(raw), 1600, 1500, 3)  # envelope does not cover N
    with pytest.raises(CodecError):
        pq.Side.from_bytes(memoryview(raw[:-1]), 1500, 1500, 3)
    # big jumps between bands: one byte a band; no envelope: block 0, no codes
    nb = pq.band_edges(1500).size - 1
    jumpy = pq.Side(block=0, gains=np.zeros(0, np.int64), steps=np.arange(nb) * 20 % 256)
    back = pq.Side.from_bytes(memoryview(jumpy.to_bytes()), 1500, 1500, 3)
    assert not back.has_envelope and back.steps.tolist() == jumpy.steps.tolist()
    np.testing.assert_array_equal(pq.gain(back.gains, back.block, 7), np.ones(7))


@pytest.mark.parametrize("with_energy", [True, False])
def test_version_4_side_section_round_trip_and_checks(with_energy):
    """Version 4 adds K_c and the energy codes; the step table covers the bands of K_c."""
    kc, k = 700, 1500
    nb = pq.band_edges(kc).size - 1
    energy = (np.arange(nb) % 16) - 8 if with_energy else None
    side = pq.Side(
        block=0, gains=np.zeros(0, np.int64), steps=np.arange(nb), coded=kc, energy=energy
    )
    raw = side.to_bytes()
    back = pq.Side.from_bytes(memoryview(raw), k, k)
    assert back.coded == kc and back.steps.tolist() == side.steps.tolist()
    if with_energy:
        assert back.energy is not None and back.energy.tolist() == energy.tolist()
    else:
        assert back.energy is None
    for bad in (raw[:-1], raw + b"\x00"):
        with pytest.raises(CodecError):
            pq.Side.from_bytes(memoryview(bad), k, k)
    with pytest.raises(CodecError, match="codes 700 of K=600"):
        pq.Side.from_bytes(memoryview(raw), 600, 600)
    # an all-zero energy table is written as none (one byte)
    flat = pq.Side(
        block=0, gains=side.gains, steps=side.steps, coded=kc, energy=np.zeros(nb, np.int64)
    )
    assert len(flat.to_bytes()) == len(side.to_bytes()) - (((nb + 1) // 2) if with_energy else 0)


@given(st.integers(1, 5000), st.integers(1, 5000))
def test_the_bands_of_a_prefix_are_a_prefix_of_the_bands(kc, extra):
    """The step table of K_c components is the first entries of that of K >= K_c: the same
    edges below K_c, and the same multiplier on every component below K_c."""
    k = kc + extra
    ek, ec = pq.band_edges(k), pq.band_edges(kc)
    assert ec[:-1].tolist() == ek[ek < kc].tolist() and ec[-1] == kc
    codes = np.arange(ek.size - 1) % 37
    np.testing.assert_array_equal(
        pq.multipliers(codes[: ec.size - 1], kc), pq.multipliers(codes, k)[:kc]
    )


def _by_definition(c, steps, energy):
    """The quantizer's output from its definition (the module docstring), independently of
    :func:`pq.plan`: dead-zone indices, K_c, the energy codes and the reconstruction."""
    q = np.sign(c) * np.floor(np.abs(c) / steps + 1 - pq.DEAD_ZONE)
    q[0] = 0
    kc = int(np.flatnonzero(q)[-1]) + 1 if q.any() else 1
    rec = q[:kc] * steps[:kc]
    edges = pq.band_edges(kc)
    codes = np.zeros(edges.size - 1, np.int64)
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        lo = max(int(lo), 1)
        e_orig, e_rec = np.sum(c[lo:hi] ** 2), np.sum(rec[lo:hi] ** 2)
        if energy and e_orig > 0 and e_rec > 0:
            codes[b] = min(7, max(-8, round(8 * np.log2(e_orig / e_rec))))
        rec[lo:hi] *= 2.0 ** (codes[b] / 16.0)
    return kc, codes, rec


@pytest.mark.parametrize("band", [1000.0, None])
@pytest.mark.parametrize("step", [0.05, 0.5, 3.0])
def test_perceptual_round_trip_matches_its_definition(band, step):
    """Decoding is bit exact, and the spectrum is the definition applied to x / g: dead-zone
    indices up to the last non-zero one (K_c), each band scaled by its energy code."""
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
    full_table = pq.step_codes(scene_threshold_db(tex, k, params), k)
    steps = delta * 10.0 ** (full_table / 80.0).repeat(np.diff(pq.band_edges(k)))
    kc, codes, rec = _by_definition(c, steps, energy=True)
    assert side.coded == dec.side.coded == kc
    np.testing.assert_array_equal(side.steps, full_table[: pq.band_edges(kc).size - 1])
    np.testing.assert_array_equal(0 if side.energy is None else side.energy, codes)
    expected = np.zeros(k)
    expected[:kc] = rec
    expected[0] = c[0]
    assert dec.spectrum.size == k
    np.testing.assert_allclose(dec.spectrum, expected, rtol=1e-12, atol=1e-12 * np.abs(c).max())
    np.testing.assert_allclose(dec.texture.values, idct(dec.spectrum, n=tex.n) * g, rtol=1e-12)
    assert enc.header.method == enc.header.quantizer == "perceptual"
    assert enc.data[4] == 4


def test_the_energy_codes_keep_each_bands_energy():
    """Where its code is not clipped, a band of the decoded spectrum holds the original's
    energy within 2^(1/32) in amplitude (half a code); without energy codes (a time signal
    of no unit) the bands lose energy to the dead zone."""
    tex = synthetic("wood")
    enc = encode(tex, CodecParams("perceptual", step=2.0, skin_limit_hz=None))
    side = enc.side
    assert side is not None and side.energy is not None and side.coded is not None
    c = dct(tex.values - tex.values.mean())
    edges = pq.band_edges(side.coded)
    checked = 0
    for b, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        lo = max(int(lo), 1)
        e_dec = np.sum(enc.spectrum[lo:hi] ** 2)
        if e_dec > 0 and -8 < side.energy[b] < 7:
            ratio = 0.5 * np.log2(np.sum(c[lo:hi] ** 2) / e_dec)
            assert abs(ratio) <= 1 / 32 + 1e-12
            checked += 1
    assert checked >= 5
    unitless = Texture(values=tex.values, kind="time", rate_hz=20000.0, unit="arb")
    plain = encode(unitless, CodecParams("perceptual", step=2.0, skin_limit_hz=None))
    assert plain.side is not None and plain.side.energy is None


def test_components_past_the_last_non_zero_index_are_not_coded():
    """The zero map and the symbols cover K_c components only: at a coarse step on the full
    band (K = N), K_c is a small part of K, and a zero map of K_c positions is smaller."""
    tex = synthetic("leather")
    enc = encode(tex, CodecParams("perceptual", step=2.0, skin_limit_hz=None))
    side = enc.side
    assert side is not None and side.coded is not None
    assert enc.header.k == tex.n and side.coded < tex.n // 10
    assert np.flatnonzero(enc.spectrum)[-1] == side.coded - 1
    assert not enc.spectrum[side.coded :].any()
    if enc.header.zeromap == "bitmap":
        assert len(enc.stage.zblock) == (side.coded + 7) // 8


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


V3 = Path(__file__).parent / "data" / "vtc_v3"


@pytest.mark.parametrize("name", sorted(p.stem for p in V3.glob("*.vtc")))
def test_version_3_perceptual_files_still_decode(name):
    """Perceptual files of the version 3 codec (tests/data/vtc_v3, CODEC_VERSION 4: every
    in-band component coded, no energy codes) decode to the spectra that codec gave."""
    data = (V3 / f"{name}.vtc").read_bytes()
    assert data[4] == 3
    dec = decode(data)
    meta = json.loads((V3 / "manifest.json").read_text())[name]
    assert dec.header.version == 3 and dec.side is not None
    assert dec.side.coded is None and dec.side.energy is None
    assert dec.side.has_envelope == meta["envelope"]
    np.testing.assert_array_equal(dec.spectrum, np.load(V3 / "spectra.npz")[name])
    assert (dec.texture.n, dec.header.k, len(data)) == (meta["n"], meta["k"], meta["bytes"])


def _smallest_undetectable_linear(tex: Texture) -> tuple[int, str]:
    """The smallest file of the linear quantizers (paper and mid-tread, L up to 64, full
    band) that the simulated observer cannot tell from the original (D < 1)."""
    from experiment.session.observer import perceived_difference

    best: tuple[int, str] | None = None
    for quantizer, lowest in (("paper", 2), ("midtread", 3)):
        for levels in range(lowest, 65):
            data = encode(
                tex, CodecParams("linear", levels, quantizer=quantizer, skin_limit_hz=None)
            ).data
            if best is not None and len(data) >= best[0]:
                continue
            if perceived_difference(tex, decode(data).texture) < 1.0:
                best = (len(data), f"{quantizer} L={levels}")
    assert best is not None
    return best


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wood", "sandpaper", "leather"])
def test_undetectable_at_the_smallest_size_the_linear_quantizers_reach_unnoticed(name):
    """Issue 13 goal: at the size of the smallest file of the linear quantizers that the
    simulated observer cannot detect (every L scanned, not bisected), the perceptual file
    that rate control fits into it (``size:``) is not detectable either."""
    from experiment.codec import ratecontrol
    from experiment.session.observer import perceived_difference

    tex = synthetic(name, 0)
    floor, which = _smallest_undetectable_linear(tex)
    target = ratecontrol.Target("size", 100.0 * floor / (2 * tex.n))
    out = ratecontrol.search(tex, CodecParams("perceptual", step=1.0, skin_limit_hz=None), target)
    data = encode(tex, out.params).data
    assert len(data) <= floor
    d = perceived_difference(tex, decode(data).texture)
    assert d < 1.0, f"{name}: D = {d:.2f} at {len(data)} bytes (floor {floor}, {which})"


def _resealed(body: bytearray) -> bytes:
    import struct
    import zlib

    return bytes(body) + struct.pack("<I", zlib.crc32(bytes(body)))


def test_tampered_version_4_fields_are_refused():
    """K_c beyond K, M beyond K_c, a stream of K_c symbols with another M, an unknown energy
    table kind, and a version 4 side section read as version 3: one-line CodecErrors."""
    tex = synthetic("leather")
    enc = encode(tex, CodecParams("perceptual", step=2.0, skin_limit_hz=None))
    data = enc.data
    h, z, s, side = unpack_all(data)
    assert h.version == 4 and enc.side is not None and enc.side.coded is not None
    start = data.index(bytes(side))
    k_at = start + len(varints(np.array([enc.side.block, enc.side.gains.size])))
    kc_len = len(varints(np.array([enc.side.coded])))
    body = bytearray(data[:-4])
    from dataclasses import replace

    from experiment.codec.bitstream import pack

    beyond = replace(enc.side, coded=h.k + 1).to_bytes()
    with pytest.raises(CodecError, match=f"codes {h.k + 1} of K={h.k}"):
        decode(pack(h, bytes(z), bytes(s), beyond))
    bad = bytearray(body)
    bad[k_at + kc_len] = 7  # energy table kind
    with pytest.raises(CodecError, match="energy table"):
        decode(_resealed(bad))
    bad = bytearray(body)
    bad[4] = 3  # the same bytes read as version 3: the side section does not parse
    with pytest.raises(CodecError):
        decode(_resealed(bad))
    bad = bytearray(body)
    struct_m = 20  # offset of M in the fixed header
    bad[struct_m : struct_m + 4] = (enc.side.coded + 1).to_bytes(4, "little")
    with pytest.raises(CodecError):
        decode(_resealed(bad))
