"""The polyphase resampler against scipy's ``resample_poly`` (experiment.codec.resample)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import resample_poly

from experiment.codec import metrics
from experiment.codec.resample import MAX_PHASES, design_fir, resample

WINDOW = metrics.RESAMPLE_WINDOW


def _check(x: np.ndarray, up: int, down: int) -> None:
    g = math.gcd(up, down)
    h = design_fir(up // g, down // g, WINDOW) if up != down else design_fir(2, 3, WINDOW)
    want = resample_poly(x, up, down, window=h)
    got = resample(x, up, down, h)
    assert got.shape == want.shape and got.dtype == np.float64
    scale = max(float(np.max(np.abs(x))), 1e-300) if x.size else 1.0
    assert np.max(np.abs(got - want), initial=0.0) <= 1e-13 * scale


@pytest.mark.parametrize(
    ("n", "up", "down"),
    [
        (20000, 2, 25),  # a 0.5 um profile at 50 mm/s: 100 kHz -> 8 kHz
        (20000, 4, 5),  # a 10 kHz recording
        (44100, 80, 441),  # 44.1 kHz audio
        (1000, 1, 3),
        (1000, 3, 1),
        (999, 7, 13),
        (5, 2, 25),  # shorter than the filter
        (1, 2, 25),
        (3000, 999, 1000),  # more phases than MAX_PHASES: scipy itself
        (100, 1000, 1),
    ],
)
def test_equals_resample_poly(n: int, up: int, down: int) -> None:
    _check(np.random.default_rng(n + up).standard_normal(n), up, down)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 3000),
    up=st.integers(1, MAX_PHASES + 4),
    down=st.integers(1, 200),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-200, 1e-6, 1.0, 1e150]),
)
def test_equals_resample_poly_for_any_ratio(n, up, down, seed, scale) -> None:
    x = scale * np.random.default_rng(seed).standard_normal(n)
    _check(x, up, down)


def test_reduces_the_ratio_and_copies_at_unity() -> None:
    x = np.arange(50.0)
    h = design_fir(2, 25, WINDOW)
    assert np.array_equal(resample(x, 4, 50, h), resample(x, 2, 25, h))
    same = resample(x, 3, 3, h)
    assert np.array_equal(same, x) and same is not x


def test_a_tone_in_the_passband_survives() -> None:
    """An independent reference: a 500 Hz sine at 100 kHz is the same sine at 8 kHz (the
    filter's passband ripple, Kaiser beta 5, is below 1e-3) away from the edges."""
    t = np.arange(20000) / 100_000.0
    y = metrics.to_metric_rate(np.sin(2 * np.pi * 500.0 * t), 100_000.0)
    t8 = np.arange(y.size) / 8000.0
    mid = slice(100, -100)
    assert np.max(np.abs(y[mid] - np.sin(2 * np.pi * 500.0 * t8[mid]))) < 2e-3


@pytest.mark.parametrize("bad", [(np.zeros((2, 2)), 2, 3), (np.zeros(4), 0, 3)])
def test_refuses_what_it_cannot_mean(bad) -> None:
    x, up, down = bad
    with pytest.raises(ValueError, match="resample"):
        resample(x, up, down, design_fir(2, 3, WINDOW))
