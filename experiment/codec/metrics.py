"""Objective quality of a decoded texture: ST-SIM and SPQI (vibromaf), at the metrics' 8 kHz.

ST-SIM (spectral-temporal similarity) and SPQI (spectral perceptual quality index) are the
objective metrics of the vibrotactile codec work for IEEE 1918.1.1 (Steinbach's group, TUM),
implemented by the ``vibromaf`` package (MIT). Both score a distorted signal against its
reference in 512-sample blocks of a signal sampled at 8 kHz: the perceptual threshold they
subtract (``vibromaf.signal.perception.PerceptualThreshold(8000)``) places DCT bin b of a
block at b 8000 / 1024 Hz, so a signal at another rate must be resampled to 8 kHz first.
Both are 1 for identical signals; ST-SIM >= 0.95 is the level this project aims at.

What is scored
    A time signal as it is. A height profile as the time signal the display renders at the
    scene's hand velocity v: sampled at fs = v / dx (v in mm/s, dx in um: fs = 1000 v / dx Hz).
Resampling (:func:`to_metric_rate`)
    ``scipy.signal.resample_poly(x, up, down)`` with up / down = 8000 / fs as a fraction
    (denominator at most 1000), its default anti-aliasing filter: a Kaiser-windowed sinc
    FIR (``window=("kaiser", 5.0)``) of 2 * 10 * max(up, down) + 1 taps, cut-off at the lower
    of the two Nyquist frequencies, and zero-phase (its delay is compensated), so that the
    reference and the decoded signal stay aligned sample for sample. The samples are
    ``resample_poly``'s, computed as matrix products (:mod:`experiment.codec.resample`; equal
    to within 1e-13 of the peak, about 4x faster at 100 kHz).
Level
    The metrics' spectrum is in dB re full scale. Both signals are divided by the peak
    magnitude of the reference, so the reference spans full scale ([-1, 1]); the mean is
    kept (the metrics' temporal part removes it block by block).

The optional extra ``vibrotex[metrics]`` installs vibromaf (which pulls scikit-learn); without
it :func:`objective_quality` returns ``None`` values and :func:`require_metrics` raises a
one-line :class:`~experiment.errors.InputError` naming the extra.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures import Texture
from experiment.errors import InputError

__all__ = [
    "METRIC_RATE_HZ",
    "BLOCK",
    "MISSING_EXTRA",
    "RESAMPLE_WINDOW",
    "Quality",
    "available",
    "require_metrics",
    "scene_rate_hz",
    "to_metric_rate",
    "objective_quality",
    "stsim",
    "spqi",
]

#: Sampling rate the vibromaf metrics assume (Hz).
METRIC_RATE_HZ = 8000.0
#: Block length of the vibromaf metrics (samples at 8 kHz); shorter signals cannot be scored.
BLOCK = 512
#: Window of the anti-aliasing FIR of :func:`to_metric_rate` (scipy's default, stated).
RESAMPLE_WINDOW = ("kaiser", 5.0)
#: The one-line message where the optional extra is missing.
MISSING_EXTRA = (
    "objective quality (ST-SIM, SPQI) needs the optional extra vibrotex[metrics]: "
    "pip install 'vibrotex[metrics]'"
)


@dataclass(frozen=True)
class Quality:
    """ST-SIM and SPQI of a decoded texture (None where they could not be computed)."""

    stsim: float | None
    spqi: float | None
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"stsim": self.stsim, "spqi": self.spqi}


def available() -> bool:
    """True if vibromaf can be imported."""
    try:
        _vibromaf()
    except InputError:
        return False
    return True


def require_metrics() -> None:
    """Raise the one-line :class:`InputError` naming the extra unless vibromaf is installed."""
    _vibromaf()


def _vibromaf() -> tuple[Any, Any]:
    try:
        from vibromaf.metrics.spqi import spqi as _spqi
        from vibromaf.metrics.stsim import st_sim as _st_sim
    except ImportError:
        raise InputError(MISSING_EXTRA) from None
    return _st_sim, _spqi


def scene_rate_hz(texture: Texture, velocity_mm_s: float = 50.0) -> float:
    """Sampling rate of ``texture`` as a time signal: fs, or v / dx for a profile (Hz)."""
    if texture.kind == "time":
        assert texture.rate_hz is not None
        return float(texture.rate_hz)
    assert texture.dx_um is not None
    return 1000.0 * float(velocity_mm_s) / float(texture.dx_um)


@lru_cache(maxsize=256)
def _ratio(rate_hz: float) -> tuple[int, int]:
    frac = Fraction(METRIC_RATE_HZ / rate_hz).limit_denominator(1000)
    if frac.numerator == 0:
        raise InputError(f"cannot resample {rate_hz:g} Hz to {METRIC_RATE_HZ:g} Hz")
    return frac.numerator, frac.denominator


#: The longest signal the metrics score, in samples at 8 kHz (17 minutes), and the most
#: taps of the resampling filter (20 max(up, down) + 1): a scene whose texture spans
#: metres at a slow hand would otherwise ask for gigabytes (the input audit: 11.9 GiB).
MAX_METRIC_SAMPLES = 1 << 23
MAX_FILTER_TAPS = 1 << 21


def metric_length_problem(n: int, rate_hz: float) -> str | None:
    """Why ``n`` samples at ``rate_hz`` are not scored at 8 kHz (too long a signal, or a
    resampling ratio whose filter is too long), or None."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        return f"sampling rate must be positive, got {rate_hz!r}"
    ratio = METRIC_RATE_HZ / rate_hz
    if not math.isfinite(ratio) or n * ratio > MAX_METRIC_SAMPLES:
        seconds = n / rate_hz
        return (
            f"the signal lasts {seconds:.4g} s in its scene ({n} samples at {rate_hz:.4g} Hz), "
            f"more than the {MAX_METRIC_SAMPLES / METRIC_RATE_HZ:.0f} s the metrics score"
        )
    up, down = _ratio(rate_hz)
    if 20 * max(up, down) + 1 > MAX_FILTER_TAPS:
        return f"resampling {rate_hz:.4g} Hz to 8 kHz needs a filter of more than {MAX_FILTER_TAPS} taps"
    return None


def to_metric_rate(x: NDArray[np.floating], rate_hz: float) -> NDArray[np.float64]:
    """``x`` sampled at ``rate_hz``, resampled to 8 kHz: ``resample_poly``'s samples
    (module docstring), computed by :func:`experiment.codec.resample.resample` with the
    filter designed once per ratio; :class:`InputError` for a signal the metrics do not
    score (:func:`metric_length_problem`)."""
    from experiment.codec import resample

    why = metric_length_problem(int(np.size(x)), rate_hz)
    if why is not None:
        raise InputError(why)
    up, down = _ratio(rate_hz)
    x64 = np.asarray(x, dtype=np.float64)
    if up == down:
        return x64.copy()
    return resample.resample(x64, up, down, resample.design_fir(up, down, RESAMPLE_WINDOW))


def _prepared(
    original: Texture, decoded: Texture, velocity_mm_s: float
) -> tuple[NDArray, NDArray] | str:
    """Reference and decoded signal at 8 kHz and full scale, or the reason they cannot be."""
    if original.n != decoded.n:
        return f"decoded signal has {decoded.n} samples, the original {original.n}"
    rate = scene_rate_hz(original, velocity_mm_s)
    why = metric_length_problem(original.n, rate)
    if why is not None:
        return why
    ref = to_metric_rate(original.values, rate)
    dist = to_metric_rate(decoded.values, rate)
    if ref.size < BLOCK:
        return f"signal too short for the metrics: {ref.size} samples at 8 kHz, they need {BLOCK}"
    peak = float(np.max(np.abs(ref)))
    if peak == 0.0:
        return "reference signal is zero"
    return ref / peak, dist / peak


def _score(fn: Any, dist: NDArray, ref: NDArray) -> float | None:
    """The metric, or None where it is not a real number (ST-SIM raises a negative temporal
    similarity, a decoded signal anti-correlated with the reference, to the power 2/3)."""
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # log10(0) of exact bins inside vibromaf
        value = fn(dist, ref)
    if isinstance(value, complex):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def objective_quality(original: Texture, decoded: Texture, velocity_mm_s: float = 50.0) -> Quality:
    """ST-SIM and SPQI of ``decoded`` against ``original`` (both in the texture's unit).

    Returns ``Quality(None, None, reason)`` when vibromaf is missing or the signal cannot be
    scored (shorter than one 512-sample block at 8 kHz, or zero); a single score is None
    where it is not a real number (ST-SIM of a decoded signal anti-correlated with the
    reference).
    """
    try:
        st_sim, spqi_fn = _vibromaf()
    except InputError as exc:
        return Quality(None, None, exc.message)
    prepared = _prepared(original, decoded, velocity_mm_s)
    if isinstance(prepared, str):
        return Quality(None, None, prepared)
    ref, dist = prepared
    return Quality(_score(st_sim, dist, ref), _score(spqi_fn, dist, ref))


def stsim(original: Texture, decoded: Texture, velocity_mm_s: float = 50.0) -> float:
    """ST-SIM alone (NaN where not real); raises :class:`InputError` where it cannot be
    computed."""
    st_sim, _ = _vibromaf()
    prepared = _prepared(original, decoded, velocity_mm_s)
    if isinstance(prepared, str):
        raise InputError(f"ST-SIM: {prepared}")
    ref, dist = prepared
    value = _score(st_sim, dist, ref)
    return float("nan") if value is None else value


def spqi(original: Texture, decoded: Texture, velocity_mm_s: float = 50.0) -> float:
    """SPQI alone (NaN where not real); raises :class:`InputError` where it cannot be
    computed."""
    _, spqi_fn = _vibromaf()
    prepared = _prepared(original, decoded, velocity_mm_s)
    if isinstance(prepared, str):
        raise InputError(f"SPQI: {prepared}")
    ref, dist = prepared
    value = _score(spqi_fn, dist, ref)
    return float("nan") if value is None else value
