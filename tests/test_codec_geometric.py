"""The two-parameter band model of short perceptual streams (experiment.codec.geometric)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import geometric
from experiment.codec.perceptual import band_edges
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.codec.textures import synthetic
from experiment.errors import CodecError


def _zigzag(m: np.ndarray, negative: np.ndarray) -> np.ndarray:
    return np.where(m == 0, 0, 2 * m - negative.astype(np.int64))


def test_weights_are_the_documented_integers():
    """w_0 = (2z + 1) G, w_m = (31 - 2z) g_m, g_1 = 2^20, g_(m+1) = floor(g_m (2r + 1) / 32)."""
    z, r, top = 5, 9, 4
    g = [1 << 20]
    for _ in range(top - 1):
        g.append(max(1, g[-1] * 19 // 32))
    expected = [11 * sum(g)] + [21 * x for x in g]
    assert geometric.weights(z, r, top).tolist() == expected
    w = geometric.weights(15, 0, 3)
    assert w[0] / w.sum() == pytest.approx(31 / 32) and w[2] == (31 - 30) * (2**20 // 32)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 40), min_size=1, max_size=700), st.integers(0, 30))
def test_round_trip(values, extra):
    z = np.array(values, dtype=np.int64)
    levels = max(2, int(z.max()) + 1 + extra)
    block = geometric.encode(z, levels)
    np.testing.assert_array_equal(geometric.decode(block, levels, z.size), z)


def test_a_laplace_source_costs_about_its_entropy():
    """Band by band a geometric magnitude with a fair sign: the block is within 3 % (plus a
    byte a band and the coder's few words) of the source's entropy n H."""
    rng = np.random.default_rng(4)
    n, p = 3000, 0.45
    m = np.minimum(rng.geometric(p, n) - 1, 30)
    z = _zigzag(m, rng.integers(0, 2, n))
    ps = p * (1 - p) ** np.arange(31)
    ps[-1] = (1 - p) ** 30
    h_bits = n * (-float(np.sum(ps * np.log2(ps))) + (1 - p))
    bands = band_edges(n).size - 1
    assert len(geometric.encode(z, 61)) <= 1.03 * h_bits / 8 + bands + 12


def test_it_beats_a_histogram_per_band_on_a_few_hundred_indices():
    """Where the codec uses it: the perceptual indices of a full-band profile at a coarse step
    (a few hundred), smaller than rANS with its table, and decoded bit exact."""
    tex = synthetic("leather")
    enc = encode(tex, CodecParams("perceptual", step=2.0, skin_limit_hz=None))
    assert enc.header.entropy == "geometric" and enc.header.zeromap == "none"
    assert enc.side is not None and enc.header.m == enc.side.coded
    np.testing.assert_array_equal(decode(enc.data).spectrum, enc.spectrum)
    forced = encode(tex, CodecParams("perceptual", step=2.0, skin_limit_hz=None, entropy="rans"))
    assert forced.header.entropy == "rans" and len(forced.data) > len(enc.data)
    # a long stream (a fine step) is left to the other coders
    fine = encode(synthetic("sandpaper"), CodecParams("perceptual", step=0.01, skin_limit_hz=None))
    assert fine.side is not None and fine.side.coded > geometric.MAX_SYMBOLS
    assert fine.header.entropy != "geometric"


@settings(max_examples=80, deadline=None)
@given(st.binary(min_size=0, max_size=64), st.integers(2, 40), st.integers(1, 300))
def test_untrusted_blocks_give_one_line_errors(raw, levels, count):
    """A random block either decodes to indices inside the alphabet or is refused with a
    CodecError (never another exception)."""
    try:
        z = geometric.decode(raw, levels, count)
    except CodecError as exc:
        assert "\n" not in str(exc)
        return
    assert z.size == count and (z >= 0).all() and (z < levels).all()


def test_bad_blocks_are_refused():
    z = np.array([0, 3, 4, 0, 0, 1, 2, 0, 7, 0] * 20, dtype=np.int64)
    block = geometric.encode(z, 8)
    for bad in (block[:-1], block + b"\x00", block[:3]):
        with pytest.raises(CodecError):
            geometric.decode(bad, 8, z.size)
    with pytest.raises(CodecError):
        geometric.decode(block, 8, geometric.MAX_SYMBOLS + 1)
    signs = bytearray(block)
    signs[-1] |= 0x01  # a sign bit past the last non-zero index (the padding)
    nonzero = int(np.count_nonzero(z))
    if nonzero % 8:
        with pytest.raises(CodecError, match="sign bits"):
            geometric.decode(bytes(signs), 8, z.size)


@settings(max_examples=120, deadline=None)
@given(
    st.integers(1, 2000),
    st.integers(2, 400),
    st.floats(0.05, 3.0),
    st.integers(0, 2**32 - 1),
)
def test_the_shortcut_chooses_as_the_full_comparison(n, levels, spread, seed):
    """geometric.code skips the other coders only below their size floor: the floor never
    exceeds what code_indices reaches, and the choice (and bytes) equal choose()'s."""
    from experiment.codec.entropy import code_indices, size_floor

    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.full(levels, spread))
    z = rng.choice(levels, size=n, p=p).astype(np.int64)
    levels = max(2, int(z.max()) + 1)
    full = code_indices(z, np.ones(n, dtype=bool), levels, "auto", zero_level=0)
    assert size_floor(z, levels, zero_level=0) <= full.nbytes
    expect = geometric.choose(z, levels, full, "auto")
    got = geometric.code(z, levels, "auto")
    assert (got.entropy, got.zblock, got.sym_block) == (
        expect.entropy,
        expect.zblock,
        expect.sym_block,
    )


def _models(top: int) -> list[tuple[list[int], int]]:
    """Each of the 256 codes' integer weights of magnitudes 0..top and their sum."""
    out = []
    for code in range(256):
        w = geometric.weights(code >> 4, code & 15, top).tolist()
        out.append((w, sum(w)))
    return out


def _band_costs(h: dict[int, int], models: list[tuple[list[int], int]]) -> list[float]:
    """-sum h_m log2 P(m) of one band under each code, in plain Python from the integer
    weights (an independent evaluation of the model, no tables)."""
    return [
        sum(-count * math.log2(w[mag] / total) for mag, count in h.items()) for w, total in models
    ]


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 700), st.integers(1, 400), st.integers(1, 30), st.integers(0, 2**32 - 1))
def test_each_band_gets_a_code_of_least_cost(n, top, distinct, seed):
    """The fitted code of every band costs the least of the 256 (to rounding), with the
    magnitudes drawn from a few values spread over 0..top: the sparse histograms of a fine
    Weber fraction, where the fit sums over the magnitudes that occur only."""
    rng = np.random.default_rng(seed)
    values = rng.choice(top + 1, size=min(distinct, top + 1), replace=False)
    m = rng.choice(values, size=n).astype(np.int64)
    edges = band_edges(n)
    codes = geometric._fit(m, edges, top).tolist()
    assert len(codes) == edges.size - 1
    models = _models(top)
    for b, code in enumerate(codes):
        mags, counts = np.unique(m[edges[b] : edges[b + 1]], return_counts=True)
        costs = _band_costs(dict(zip(mags.tolist(), counts.tolist(), strict=True)), models)
        assert costs[code] <= min(costs) + 1e-9 * max(1.0, min(costs))
