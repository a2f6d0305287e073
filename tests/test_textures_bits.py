"""Synthetic textures are the same bits on every numpy the floor allows (issue 16, item 6).

The digests were computed on numpy 1.26.0 (the floor in pyproject.toml), 2.0.2 and 2.4.6, in
scratch environments, and agreed; a change of the synthesis that changes a sample fails here
(and changes every stimulus id). The deterministic arithmetic of
:mod:`experiment.codec.textures.exact` is checked against numpy's FFT and Python's math.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec.textures import exact, synthetic

#: SHA-256 of the little-endian float64 samples of the shipped synthetic textures (the
#: defaults, seed 0, and the seeds of the shipped protocols).
SHIPPED = {
    ("wood", 0): "3599c0c44740e841f6198b1784b7dd2cdec16ef715779e1f431672837bb3ad80",
    ("wood", 1): "b9cecfe93c1e0e7abd10126957d7c7daf850d2b2151a640f652e59e65cda2eaa",
    ("sandpaper", 0): "d972f8481f8327013f1736833dc8218e838378359fb71c37170e0e166d5a5b84",
    ("sandpaper", 2): "52b1e00ce751996ba05bff514c14d31ff0a2e1134e052ffb365b3bb7c2be4ae5",
    ("leather", 0): "61c645f7ef2e81001ff5dc8271bc2d6a8d7975225f3590ba51936f06d4839c9f",
    ("leather", 3): "02913eec62d3572d1a19881e9ed044373dac0206919ac40dc74bb487134a22e2",
}


@pytest.mark.parametrize("name,seed", sorted(SHIPPED))
def test_shipped_textures_have_pinned_digests(name, seed):
    values = synthetic(name, seed=seed).values
    assert hashlib.sha256(values.astype("<f8").tobytes()).hexdigest() == SHIPPED[(name, seed)]


def test_the_shipped_protocols_use_pinned_textures():
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols

    checked = 0
    for path in shipped_protocols().values():
        # threshold protocols (sinusoid bursts) have no textures
        for t in getattr(load_protocol(path), "textures", ()):
            if t.synthetic:
                assert (t.synthetic, t.seed) in SHIPPED, (path, t.id)
                checked += 1
    assert checked >= 4  # demo (wood, sandpaper) and the okamoto2013 protocols


def test_synthesis_agrees_with_numpys_own_arithmetic():
    """The same profile as numpy's exp/power/irfft would give, to round-off."""
    from experiment.codec.textures.synthesis import MATERIALS

    m, n, dx = MATERIALS["wood"], 20000, 0.5
    nu = np.arange(n // 2 + 1) / (n * dx * 1e-3)
    bg = (1 + (nu / m.corner_per_mm) ** 2) ** (-(1 + 2 * m.hurst) / 2)
    ratio = m.background(nu) / bg  # the constant 1 / I_B
    np.testing.assert_allclose(ratio, np.full(ratio.size, ratio[0]), rtol=1e-13)
    g = np.random.default_rng(1).standard_normal((2, n // 2 + 1))
    amp = np.sqrt(m.psd(nu))
    amp[0] = amp[-1] = 0.0
    x = np.fft.irfft((g[0] + 1j * g[1]) * amp, n=n)
    x -= x.mean()
    x *= m.rq_um / np.sqrt(np.mean(x * x))
    np.testing.assert_allclose(synthetic("wood", seed=1).values, x, atol=1e-12 * m.rq_um)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 700), st.integers(0, 2**32 - 1))
def test_exact_fft_matches_numpy(n, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n) + 1j * rng.normal(size=n)
    re, im = exact.fft((x.real, x.imag), -1)
    ref = np.fft.fft(x)
    scale = max(1.0, float(np.abs(ref).max()))
    assert np.abs(re + 1j * im - ref).max() <= 1e-13 * scale
    z = rng.normal(size=n // 2 + 1) + 1j * rng.normal(size=n // 2 + 1)
    np.testing.assert_allclose(exact.irfft(z.real, z.imag, n), np.fft.irfft(z, n=n), atol=1e-14)


@pytest.mark.parametrize("n", [997, 2 * 1009, 3 * 37 * 41, 4096, 20000])
def test_exact_fft_on_big_prime_factors_and_the_default_length(n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=(3, n)) + 1j * rng.normal(size=(3, n))
    re, im = exact.fft((x.real, x.imag), +1)
    ref = np.fft.ifft(x, axis=-1) * n
    assert np.abs(re + 1j * im - ref).max() <= 1e-13 * np.abs(ref).max()


def test_exact_elementary_functions_against_math():
    rng = np.random.default_rng(3)
    for fn, ref, xs, ulps in (
        (exact.exp, math.exp, rng.uniform(-700, 700, 20000), 1),
        (exact.exp, math.exp, rng.uniform(-1, 1, 20000), 1),
        (exact.log, math.log, np.exp(rng.uniform(-700, 700, 20000)), 2),
        (exact.log, math.log, rng.uniform(0.5, 2.0, 20000), 4),
    ):
        want = np.array([ref(v) for v in xs.tolist()])
        assert np.all(np.abs(fn(xs) - want) <= ulps * np.spacing(np.abs(want))), fn.__name__
    t = rng.uniform(0, 2 * math.pi, 20000)
    c, s = exact.cos_sin(t)
    assert np.abs(c - np.cos(t)).max() <= 2.3e-16 and np.abs(s - np.sin(t)).max() <= 2.3e-16
    assert exact.exp(np.array([-800.0]))[0] == 0.0
    assert exact.exact_sum(np.array([1e16, 1.0, -1e16])) == 1.0  # exactly rounded
