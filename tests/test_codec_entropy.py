"""The entropy stage: rANS blocks, the choice per stream, the two-level fill, old files.

Sizes are checked against the zeroth-order bound computed here from scratch (a Counter), and
decoding against the encoder's indices, never against figures pasted from a run.
"""

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import bitstream, rans
from experiment.codec.entropy import code_indices, huffman_size, read_indices
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.streams import huffman_block
from experiment.codec.textures import Texture, load, synthetic
from experiment.errors import CodecError

V1 = Path(__file__).parent / "data" / "vtc_v1"
V2 = Path(__file__).parent / "data" / "vtc_v2"
REAL = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL_FILE = REAL / "G1EpoxyRasterPlate_Movement_X_test1.txt"


def h0_bits(symbols) -> float:
    """N H0 in bits, from a Counter (independent of the codec's own helpers)."""
    counts = Counter(int(s) for s in symbols)
    n = sum(counts.values())
    return -sum(c * math.log2(c / n) for c in counts.values())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 2**62), min_size=0, max_size=300))
def test_varints_round_trip(values):
    v = np.array(values, dtype=np.int64)
    raw = rans.varints(v)
    back, end = rans.read_varints(memoryview(raw), 0, v.size)
    assert back.tolist() == values and end == len(raw)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 40).flatmap(
        lambda a: st.lists(st.integers(0, a - 1), min_size=1, max_size=3000).map(lambda s: (a, s))
    )
)
def test_rans_round_trip(case):
    alphabet, symbols = case
    s = np.array(symbols, dtype=np.int64)
    block = rans.rans_block(s)
    np.testing.assert_array_equal(rans.read_rans_block(memoryview(block), alphabet, s.size), s)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1025, 5000).flatmap(
        lambda a: st.tuples(
            st.just(a),
            st.lists(st.integers(0, a - 1), min_size=1, max_size=4000),
            st.floats(0.05, 1.0),
        )
    )
)
def test_rans_round_trip_over_large_alphabets(case):
    """Large alphabets take the vectorised paths (estimate, symbol list and table reads)."""
    alphabet, symbols, power = case
    u = np.array(symbols, dtype=np.float64) / alphabet  # skewed towards 0 by the power
    s = np.minimum((alphabet * u ** (1 / power)).astype(np.int64), alphabet - 1)
    block = rans.rans_block(s)
    np.testing.assert_array_equal(rans.read_rans_block(memoryview(block), alphabet, s.size), s)
    counts = np.bincount(s, minlength=alphabet)
    loop = rans._ESTIMATE_VECTOR_MIN
    try:
        rans._ESTIMATE_VECTOR_MIN = 1 << 62  # the one-symbol-at-a-time loop: the reference
        reference = rans.estimate_size(counts)
    finally:
        rans._ESTIMATE_VECTOR_MIN = loop
    assert rans.estimate_size(counts) == reference  # exactly: the choice depends on it
    assert rans.estimate_size(counts.tolist()) == reference


def test_corrupt_large_alphabet_rans_blocks_are_refused():
    s = np.random.default_rng(4).choice(400, 3000)
    block = rans.rans_block(s)
    assert rans.read_varints(memoryview(block), 0, 1)[0][0] > 32  # the long symbol list
    for cut in range(0, len(block) - 1, max(1, len(block) // 40)):
        with pytest.raises(CodecError):
            rans.read_rans_block(memoryview(block[:cut]), 400, 3000)


@pytest.mark.parametrize("mode,bands", [(rans.STATIC, 1), (rans.STATIC, 8), (rans.ADAPTIVE, 32)])
def test_rans_modes_round_trip(mode, bands):
    rng = np.random.default_rng(mode + bands)
    s = rng.geometric(0.3, 20000) - 1
    block = rans.rans_block(s, bands=bands, mode=mode)
    assert block[len(rans.varints(np.r_[np.unique(s).size]))] is not None
    np.testing.assert_array_equal(
        rans.read_rans_block(memoryview(block), int(s.max()) + 1, 20000), s
    )


@pytest.mark.parametrize("p0", [0.2, 0.5, 0.9])
def test_rans_reaches_the_zeroth_order_bound(p0):
    """An i.i.d. stream of 20,000 symbols: within 1 % of N H0 (plus its small table)."""
    rng = np.random.default_rng(int(p0 * 10))
    probs = np.r_[p0, np.full(9, (1 - p0) / 9)]
    s = rng.choice(10, 20000, p=probs)
    bound = h0_bits(s) / 8
    assert bound / s.size >= 0.5 / 8
    size = len(rans.rans_block(s))
    assert size <= 1.01 * bound + 64
    # Huffman spends a whole number of bits a symbol: here it cannot get as close
    hsize, _ = huffman_size(s, 10)
    assert size < hsize


def test_banded_models_code_below_the_stream_entropy():
    """Two halves with different statistics: per-band models beat the pooled H0."""
    rng = np.random.default_rng(1)
    s = np.concatenate([rng.choice(8, 10000), rng.choice(2, 10000, p=[0.9, 0.1])])
    assert len(rans.rans_block(s)) < h0_bits(s) / 8


def test_single_symbol_stream_has_no_payload():
    block = rans.rans_block(np.full(1000, 7))
    assert len(block) < 8
    np.testing.assert_array_equal(rans.read_rans_block(memoryview(block), 8, 1000), 7)


def test_corrupt_rans_blocks_are_refused():
    s = np.random.default_rng(2).choice(5, 2000)
    block = rans.rans_block(s)
    for cut in range(0, len(block) - 1, max(1, len(block) // 20)):
        with pytest.raises(CodecError):
            rans.read_rans_block(memoryview(block[:cut]), 5, 2000)
    with pytest.raises(CodecError):
        rans.read_rans_block(memoryview(block), 5, 1999)  # counts do not add up
    with pytest.raises(CodecError):
        rans.read_rans_block(memoryview(block), 3, 2000)  # symbol outside the alphabet


def test_the_automatic_choice_is_the_smallest_candidate():
    rng = np.random.default_rng(3)
    mask = np.ones(5000, dtype=bool)
    for probs in ([0.5, 0.5], [0.97, 0.01, 0.01, 0.01], np.full(14, 1 / 14)):
        idx = rng.choice(len(probs), 5000, p=probs)
        levels = len(probs)
        auto = code_indices(idx, mask, levels, "auto")
        for forced in ("huffman", "rans", "fixed"):
            assert auto.nbytes <= code_indices(idx, mask, levels, forced).nbytes
        assert code_indices(idx, mask, levels, "huffman").entropy == "huffman"


def test_huffman_size_is_exact():
    s = np.random.default_rng(4).choice(9, 777, p=np.r_[0.6, np.full(8, 0.05)])
    size, _ = huffman_size(s, 9)
    assert size == len(huffman_block(s, 9))


def test_two_dominant_levels_travel_as_fill_and_selector():
    """A mid-rise stream: two central levels take 95 %; with Huffman (>= 1 bit a symbol) the
    two-level fill wins, and decoding gives back every index."""
    rng = np.random.default_rng(5)
    k = 20000
    idx = rng.choice([6, 7], k, p=[0.52, 0.48])
    rare = rng.choice(k, 1000, replace=False)
    idx[rare] = rng.choice(14, 1000)
    mask = np.ones(k, dtype=bool)
    coded = code_indices(idx, mask, 14, "huffman", dominant_nonzero=True)
    assert coded.fill2 and {coded.fill - 1, coded.fill2 - 1} == {6, 7}
    assert coded.nbytes < code_indices(idx, mask, 14, "huffman").nbytes
    header = _header_for(coded, k)
    pos, stored, selector = read_indices(
        header, memoryview(coded.zblock), memoryview(coded.sym_block)
    )
    out = np.full(k, coded.fill - 1)
    unlisted = np.setdiff1d(np.arange(k), pos)
    out[unlisted[selector]] = coded.fill2 - 1
    out[pos] = stored
    np.testing.assert_array_equal(out, idx)


def _header_for(coded, k):
    from dataclasses import replace

    base = encode(synthetic("wood"), CodecParams("linear", 14)).header
    return replace(
        base,
        k=k,
        n=k,
        m=int(coded.mask.sum()),
        levels=14,
        entropy=coded.entropy,
        zeromap=coded.zkind,
        fill=coded.fill,
        fill2=coded.fill2,
    )


def test_the_choice_is_recorded_in_the_header_and_decodes():
    wood = synthetic("wood")
    for entropy in ("huffman", "rans", "fixed", "auto"):
        enc = encode(wood, CodecParams("log", 14, skin_limit_hz=None, entropy=entropy))
        dec = decode(enc.data)
        assert dec.header.entropy == (enc.header.entropy if entropy == "auto" else entropy)
        np.testing.assert_array_equal(dec.spectrum, enc.spectrum)
        assert enc.stats.entropy_coder == dec.header.entropy


@pytest.mark.parametrize("name", sorted(p.stem for p in V1.glob("*.vtc")))
def test_version_1_files_still_decode(name):
    """Files written by the version 1 codec (tests/data/vtc_v1, made before the format
    changed) decode to the spectra that codec decoded them to."""
    data = (V1 / f"{name}.vtc").read_bytes()
    assert data[4] == 1
    dec = decode(data)
    assert dec.header.version == 1 and dec.header.fill2 == 0
    expected = np.load(V1 / "spectra.npz")[name]
    np.testing.assert_array_equal(dec.spectrum, expected)
    meta = json.loads((V1 / "manifest.json").read_text())[name]
    assert (dec.texture.n, dec.header.k, len(data)) == (meta["n"], meta["k"], meta["bytes"])


def test_version_1_files_with_version_2_fields_are_refused():
    import struct
    import zlib

    data = bytearray((V1 / "wood-linear-L14.vtc").read_bytes()[:-4])
    data[8] = bitstream.ENTROPY.index("rans")
    with pytest.raises(CodecError, match="version 1"):
        decode(bytes(data) + struct.pack("<I", zlib.crc32(bytes(data))))


@pytest.mark.parametrize("name", sorted(p.stem for p in V2.glob("*.vtc")))
def test_version_2_files_still_decode(name):
    """Files written by the version 2 codec (tests/data/vtc_v2, CODEC_VERSION 3, before the
    trend field of version 3) decode to the spectra that codec decoded them to, with
    nothing removed."""
    data = (V2 / f"{name}.vtc").read_bytes()
    assert data[4] == 2
    dec = decode(data)
    meta = json.loads((V2 / "manifest.json").read_text())[name]
    assert dec.header.version == 2 and dec.header.detrend == "none"
    assert dec.header.entropy == meta["entropy"] and dec.header.fill2 == meta["fill2"]
    np.testing.assert_array_equal(dec.spectrum, np.load(V2 / "spectra.npz")[name])
    assert (dec.texture.n, dec.header.k, len(data)) == (meta["n"], meta["k"], meta["bytes"])
    # nothing to add back: the samples are the synthesis of the spectrum alone
    from experiment.codec.decoder import synthesize

    np.testing.assert_array_equal(
        dec.texture.values, synthesize(dec.spectrum, dec.header.n, dec.side)
    )


def test_new_files_are_version_3_but_perceptual_ones_version_4():
    """Version 4 changed only the perceptual side section: the other quantizers' files keep
    the version 3 bytes (an older decoder still reads them)."""
    assert bitstream.VERSION == 4 and 4 in bitstream.READABLE_VERSIONS
    for params in (CodecParams("linear", 14), CodecParams("log", 8), CodecParams("none")):
        assert encode(synthetic("wood"), params).data[4] == 3
    assert encode(synthetic("wood"), CodecParams("perceptual", step=1.0)).data[4] == 4


def _real() -> Texture:
    if not REAL_FILE.is_file():
        pytest.skip(f"real recording not found at {REAL_FILE}")
    return load(REAL_FILE, rate_hz=10000.0)


def test_real_recording_at_paper_L14_full_band_within_7_35_percent():
    """Issue 13 goal: the paper's quantizer, L = 14, every component, header included."""
    tex = _real()
    enc = encode(tex, CodecParams("linear", 14, skin_limit_hz=None))
    assert enc.stats.compressed_bytes <= 0.0735 * 2 * tex.n
    np.testing.assert_array_equal(decode(enc.data).spectrum, enc.spectrum)


@pytest.mark.parametrize(
    "params",
    [
        CodecParams("linear", 14, skin_limit_hz=None),
        CodecParams("linear", 14),
        # the log quantizer without its floor (400 dB): every component is in its stream
        CodecParams("log", 14, skin_limit_hz=None, log_range_db=400.0),
        CodecParams("log", 8, log_range_db=400.0),
        CodecParams("linear", 14, quantizer="midtread"),
    ],
    ids=lambda p: f"{p.quantizer_kind}-L{p.levels}-{p.skin_limit_hz}",
)
def test_real_recording_streams_within_2_percent_of_the_bound(params):
    """Issue 13 goal: on every index stream with H0 >= 0.5 bit, zero map + symbol section
    within 2 % of K H0 (K H0 from a Counter of the quantizer's own output, on the signal
    less the mean the codec removes first)."""
    from experiment.codec.dct import dct
    from experiment.codec.pipeline import band_limit
    from experiment.codec.quantize import quantize

    tex = _real()
    k = band_limit(tex, params)
    enc = encode(tex, params)
    c = dct(tex.values - enc.header.offset)[:k]  # params.detrend == "mean": the AC part
    if params.quantizer_kind == "log":  # no log level for round-off (the removed mean's C_0)
        c = c[np.abs(c) > 16 * np.finfo(np.float64).eps * math.sqrt(float(np.sum(c * c)))]
    idx, _ = quantize(c, params.levels, params.quantizer_kind)
    bound = h0_bits(idx) / 8
    if bound / k < 0.5 / 8:
        pytest.skip("H0 below 0.5 bit a symbol")
    st_ = enc.stats
    assert st_.zeromap_bytes + st_.payload_bytes <= 1.02 * bound


def _fixed_reference(indices: list[int], levels: int) -> bytes:
    """The fixed-length block by its definition, one bit at a time: b = ceil(log2 L) (at
    least 1) as a byte, then every index's b bits, most significant first, zero-padded."""
    b = max(1, (levels - 1).bit_length())
    bits = "".join(format(i, f"0{b}b") for i in indices)
    bits += "0" * (-len(bits) % 8)
    return bytes([b]) + bytes(int(bits[j : j + 8], 2) for j in range(0, len(bits), 8))


@settings(max_examples=80, deadline=None)
@given(st.integers(2, 65536), st.data())
def test_fixed_block_matches_its_definition_bit_for_bit(levels, data):
    from experiment.codec.streams import fixed_block, read_fixed_block

    indices = data.draw(st.lists(st.integers(0, levels - 1), max_size=200))
    block = fixed_block(np.array(indices, dtype=np.int64), levels)
    assert block == _fixed_reference(indices, levels)
    assert read_fixed_block(memoryview(block), levels, len(indices)).tolist() == indices


def test_a_rans_payload_that_cannot_end_a_stream_is_a_codec_error() -> None:
    """constriction refuses a payload whose last word is zero (no stream ends so) with a
    ValueError while the coder is built; the reader turns it into a one-line CodecError
    (hypothesis found a crafted file with a valid CRC that escaped as ValueError)."""
    from experiment.codec.rans import rans_block, read_rans_block
    from experiment.errors import CodecError

    symbols = np.random.default_rng(3).integers(0, 6, 500)
    block = bytearray(rans_block(symbols))
    np.testing.assert_array_equal(read_rans_block(memoryview(bytes(block)), 6, 500), symbols)
    block[-4:] = b"\x00\x00\x00\x00"  # the last payload word
    with pytest.raises(CodecError, match="corrupt rANS payload"):
        read_rans_block(memoryview(bytes(block)), 6, 500)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(0, 6),
    st.integers(1, 600),
    st.floats(0.05, 400.0),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32 - 1),
)
def test_the_vectorised_static_search_is_the_loop(log_bands, width, scale, density, seed):
    """rans._static_search_np gives the loop's cost (exactly: the band count depends on
    it), band count and table, trailing zero columns and sparse rows included."""
    rng = np.random.default_rng(seed)
    shape = (1 << log_bands, width)
    table = np.floor(rng.exponential(scale, shape) * (rng.random(shape) < density))
    table = table.astype(np.int64)
    table[:, width - width // 4 :] = 0
    if int(table.sum()) >= rans._XLOGX_MAX:
        table //= int(table.sum()) // rans._XLOGX_MAX + 1
    loop = rans._SEARCH_VECTOR_MIN
    try:
        rans._SEARCH_VECTOR_MIN = 1 << 62  # the loop: the reference
        cost, bands, rows = rans._static_search(table.copy())
    finally:
        rans._SEARCH_VECTOR_MIN = loop
    got = rans._static_search_np(table.copy())
    assert got[0] == cost and got[1] == bands
    assert got[2].shape == rows.shape and np.array_equal(got[2], rows)


@settings(max_examples=150, deadline=None)
@given(
    st.integers(rans._ESTIMATE_BOUND_VECTOR_MIN + 1, rans._ESTIMATE_VECTOR_MIN),
    st.floats(0.01, 500.0),
    st.floats(0.0, 1.0),
    st.integers(0, 2**32 - 1),
)
def test_the_vectorised_estimate_and_bound_are_the_loops(size, scale, density, seed):
    """Between the two thresholds estimate_size_and_bound takes _estimate_np: both figures
    exactly the loop's (a list takes the loop), zero, one and many used symbols."""
    rng = np.random.default_rng(seed)
    counts = np.floor(rng.exponential(scale, size) * (rng.random(size) < density))
    counts = counts.astype(np.int64)
    assert rans.estimate_size_and_bound(counts) == rans.estimate_size_and_bound(counts.tolist())
