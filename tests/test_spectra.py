"""An encoding handed a shared :class:`TextureSpectra` writes the same bytes as one that is not.

Stimulus preparation computes each texture's trend, transform, amplitude spectrum, log
stage and recurring zero maps once for the many levels and shifts a protocol encodes it at
(issue 14); that is only right if the file, the in-band spectrum and the statistics are
those of a plain :func:`encode` (which makes a one-off :class:`TextureSpectra` of its own and
keeps no zero maps), for every method, quantizer, coder, band and detrend, whatever was
encoded with the shared one before.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec.pipeline import CodecParams, encode
from experiment.codec.spectra import TextureSpectra
from experiment.codec.textures import Texture, synthetic
from tests.test_decoder_parts import METHODS, _params


def _same(tex: Texture, params: CodecParams, memo: TextureSpectra) -> None:
    plain, shared = encode(tex, params), encode(tex, params, memo)
    assert shared.data == plain.data
    assert shared.spectrum.tobytes() == plain.spectrum.tobytes()
    assert shared.stats.as_dict() == plain.stats.as_dict()


@pytest.mark.parametrize("name", ["wood", "sandpaper", "leather"])
@pytest.mark.parametrize("band", [1000.0, None])
def test_synthetic_textures_every_method_and_level(name: str, band: float | None) -> None:
    tex = synthetic(name)
    memo = TextureSpectra(tex)  # one memo for all of them, as in a protocol
    for method in METHODS:
        for level in (2, 8, 14):
            for detrend in ("mean", "linear", "none"):
                params = _params(method, level, band, "paper", "auto")
                try:
                    params = CodecParams(**(params.as_dict() | {"detrend": detrend}))
                except Exception:  # a combination CodecParams refuses
                    continue
                _same(tex, params, memo)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(64, 4000),
    method=st.sampled_from(METHODS),
    levels=st.lists(st.integers(2, 64), min_size=1, max_size=4),
    band=st.sampled_from([1000.0, 300.0, None]),
    quantizer=st.sampled_from(["paper", "midtread"]),
    entropy=st.sampled_from(["auto", "huffman", "rans", "fixed"]),
    kind=st.sampled_from(["profile", "time"]),
    detrend=st.sampled_from(["mean", "linear", "none"]),
)
def test_random_signals(seed, n, method, levels, band, quantizer, entropy, kind, detrend):
    from experiment.errors import VibrotexError

    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal(n)) + 3.0 * rng.standard_normal()
    tex = (
        Texture(x, kind="profile", dx_um=0.5, unit="um")
        if kind == "profile"
        else Texture(x, kind="time", rate_hz=10000.0, unit="um")
    )
    memo = TextureSpectra(tex)
    for level in levels:
        try:
            params = _params(method, level, band, quantizer, entropy)
            params = CodecParams(**(params.as_dict() | {"detrend": detrend}))
            encode(tex, params)
        except VibrotexError:  # a combination the codec refuses is not this test's subject
            continue
        _same(tex, params, memo)


def test_arrays_are_read_only_and_computed_once() -> None:
    tex = synthetic("wood")
    memo = TextureSpectra(tex)
    c = memo.spectrum("mean", 500)
    assert c.base is memo.spectrum("mean", 9).base  # one transform, sliced per band
    with pytest.raises(ValueError):
        c[0] = 1.0
    db = memo.amplitude_db("mean", 500)
    assert db is memo.amplitude_db("mean", 500)
    with pytest.raises(ValueError):
        db[0] = 1.0
    assert memo.trend("linear") is memo.trend("linear")


def test_a_memo_of_another_texture_is_ignored() -> None:
    wood, sand = synthetic("wood"), synthetic("sandpaper")
    params = CodecParams("linear", levels=14)
    assert encode(sand, params, TextureSpectra(wood)).data == encode(sand, params).data


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 5000), density=st.floats(0.0, 1.0))
def test_zero_map_memo_gives_the_plan_and_block_of_the_mask(seed, k, density):
    from experiment.codec.streams import ZeroMapMemo, zeromap_block, zeromap_plan

    rng = np.random.default_rng(seed)
    mask = rng.random(k) < density
    other = mask.copy()
    other[rng.integers(k)] ^= True  # one position apart: another key
    memo = ZeroMapMemo()
    for m in (mask, other, mask.copy(), other):
        plan = memo.plan(m)
        want = zeromap_plan(m)
        assert plan[:3] == want[:3]
        assert (plan[3] is None) == (want[3] is None)
        if want[3] is not None:
            assert np.array_equal(plan[3], want[3])
        assert memo.block(m, plan) == zeromap_block(m)


def test_zero_map_memo_is_bounded_and_stays_exact() -> None:
    from experiment.codec.streams import ZeroMapMemo

    tex = synthetic("sandpaper")
    params = [CodecParams("log", levels=level, skin_limit_hz=None) for level in (4, 8, 14)]
    memo = TextureSpectra(tex)
    memo.zeromaps = ZeroMapMemo(max_bytes=0)  # keeps nothing
    for p in params:
        assert encode(tex, p, memo).data == encode(tex, p).data
    assert memo.zeromaps._bytes == 0 and not memo.zeromaps._plans
    roomy = TextureSpectra(tex)
    for p in params:
        assert encode(tex, p, roomy).data == encode(tex, p).data
    assert len(roomy.zeromaps._plans) == 1  # one mask for every level of log quantization
