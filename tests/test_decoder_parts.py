"""The encoder's parts are the decoder's: header, in-band spectrum and side information.

Stimulus preparation builds the display table and the scored profile from
``(enc.header, enc.spectrum, enc.side)`` instead of parsing the file it has just written
(issue 14); that is only right if :func:`decode_parts` of ``enc.data`` gives the same three,
bit for bit, for every method, quantizer, coder and band.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec.decoder import decode, decode_parts, decoded_from_parts
from experiment.codec.pipeline import CodecParams, encode
from experiment.codec.textures import Texture, synthetic


def _same_parts(enc) -> None:
    header, spectrum, side = decode_parts(enc.data, max_expansion=None)
    assert repr(header) == repr(enc.header)  # repr: NaN fields compare equal
    assert spectrum.dtype == enc.spectrum.dtype == np.float64
    assert spectrum.tobytes() == enc.spectrum.tobytes()
    assert (side is None) == (enc.side is None)
    if side is not None:
        assert side.to_bytes() == enc.side.to_bytes()
    a = decode(enc.data, max_expansion=None).texture
    b = decoded_from_parts(enc.header, enc.spectrum, enc.side).texture
    assert a.values.tobytes() == b.values.tobytes()
    assert (a.kind, a.dx_um, a.rate_hz, a.unit) == (b.kind, b.dx_um, b.rate_hz, b.unit)


def _params(method: str, level: int, band: float | None, quantizer: str, entropy: str):
    if method == "none":
        return CodecParams("none", skin_limit_hz=band)
    if method == "perceptual":
        return CodecParams("perceptual", step=0.25 * level, skin_limit_hz=band)
    kw: dict = {"skin_limit_hz": band, "entropy": entropy}
    if method in ("linear", "log", "threshold+linear", "threshold+log"):
        kw["levels"] = level
        if method.endswith("linear"):
            kw["quantizer"] = quantizer
    if method.startswith("threshold"):
        kw["shift_db"] = float(level - 8)
    return CodecParams(method, **kw)


METHODS = ["none", "linear", "log", "threshold", "threshold+linear", "threshold+log", "perceptual"]


@pytest.mark.parametrize("name", ["wood", "sandpaper", "leather"])
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("band", [1000.0, None])
def test_synthetic_textures(name: str, method: str, band: float | None) -> None:
    tex = synthetic(name)
    for level in (2, 8, 14):
        _same_parts(encode(tex, _params(method, level, band, "paper", "auto")))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(64, 4000),
    method=st.sampled_from(METHODS),
    level=st.integers(2, 64),
    band=st.sampled_from([1000.0, 300.0, None]),
    quantizer=st.sampled_from(["paper", "midtread"]),
    entropy=st.sampled_from(["auto", "huffman", "rans", "fixed"]),
    kind=st.sampled_from(["profile", "time"]),
    detrend=st.sampled_from(["mean", "linear", "none"]),
)
def test_random_signals(seed, n, method, level, band, quantizer, entropy, kind, detrend) -> None:
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal(n)) + 3.0 * rng.standard_normal()
    if rng.random() < 0.2:
        x[rng.random(n) < 0.5] = 0.0  # many exact zeros
    tex = (
        Texture(x, kind="profile", dx_um=0.5, unit="um")
        if kind == "profile"
        else Texture(x, kind="time", rate_hz=10000.0)
    )
    params = _params(method, level, band, quantizer, entropy)
    try:
        params = CodecParams(**(params.as_dict() | {"detrend": detrend}))
        enc = encode(tex, params)
    except Exception as exc:  # a combination the codec refuses is not this test's subject
        from experiment.errors import VibrotexError

        assert isinstance(exc, VibrotexError), exc
        return
    _same_parts(enc)


def _bursty(rng: np.random.Generator, n: int, kind: str) -> Texture:
    """A random walk whose amplitude steps up fivefold halfway: at 10 kHz and 5,000 samples
    or more, the perceptual quantizer gives it an envelope."""
    x = np.cumsum(rng.standard_normal(n)) * np.where(np.arange(n) < n // 2, 1.0, 5.0)
    if kind == "time":
        return Texture(x, kind="time", rate_hz=10000.0)
    return Texture(x, kind="profile", dx_um=0.5, unit="um")


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    lengths=st.lists(st.sampled_from([97, 400, 1009, 5000, 6007]), min_size=1, max_size=6),
    methods=st.lists(st.sampled_from(METHODS), min_size=6, max_size=6),
    band=st.sampled_from([1000.0, None]),
    detrend=st.sampled_from(["mean", "linear", "none"]),
    kind=st.sampled_from(["profile", "time"]),
)
def test_decoding_many_is_decoding_each(seed, lengths, methods, band, detrend, kind) -> None:
    """decoded_many gives each file's decoded_from_parts bit for bit: files of several
    lengths (prime ones among them), in band and over the full band, every method (the
    perceptual envelope, trends), one transform per length."""
    from experiment.codec.decoder import decoded_many

    rng = np.random.default_rng(seed)
    parts, expected = [], []
    for i, n in enumerate(lengths):
        params = _params(methods[i], 2 + 4 * i, band, "paper", "auto")
        params = CodecParams(**(params.as_dict() | {"detrend": detrend}))
        enc = encode(_bursty(rng, n, kind), params)
        parts.append((enc.header, enc.spectrum, enc.side))
        expected.append(decoded_from_parts(*parts[-1]).texture)
    got = [d.texture for d in decoded_many(parts)]
    assert len(got) == len(expected)
    for a, b in zip(expected, got, strict=True):
        assert a.values.tobytes() == b.values.tobytes()
        assert (a.kind, a.dx_um, a.rate_hz, a.unit) == (b.kind, b.dx_um, b.rate_hz, b.unit)


def test_decoding_many_keeps_each_files_envelope() -> None:
    """Two perceptual files with an envelope and one without, of one length: each decodes
    as on its own (the envelope is applied row by row after the shared transform)."""
    from experiment.codec.decoder import decoded_many

    rng = np.random.default_rng(7)
    texs = [_bursty(rng, 6000, "time") for _ in range(2)]
    texs.append(Texture(rng.standard_normal(6000), kind="time", rate_hz=10000.0))  # steady
    parts = []
    for tex in texs:
        enc = encode(tex, CodecParams("perceptual", step=0.5))
        parts.append((enc.header, enc.spectrum, enc.side))
    assert [p[2].has_envelope for p in parts] == [True, True, False]
    for d, p in zip(decoded_many(parts), parts, strict=True):
        assert d.texture.values.tobytes() == decoded_from_parts(*p).texture.values.tobytes()
