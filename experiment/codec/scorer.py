"""ST-SIM and SPQI of many decodings of one texture, the reference's half computed once.

:func:`experiment.codec.metrics.objective_quality` scores one decoded texture against its
original: it resamples both to the metrics' 8 kHz, and vibromaf's ST-SIM and SPQI each
transform both signals again. A protocol's stimuli are a handful of textures each decoded at
many levels, so :class:`Scorer` does the original's part once per texture and scene velocity:
the original at 8 kHz and full scale, its perceptual spectrum, spectral support and
normalised blocks. Each decoded texture then costs one resampling
(:func:`~experiment.codec.metrics.to_metric_rate`, whose FIR is designed once per ratio) and
its own half of the two metrics.

The arithmetic is vibromaf's (0.0.8, ``vibromaf.metrics.stsim.STSIM.calculate`` and
``vibromaf.metrics.spqi.SPQI.calculate``), step by step on the same arrays, with one
change of route: the spectral support ``scipy.stats.norm.cdf(x, scale=12)``, applied
row by row, is :func:`scipy.special.ndtr` of ``x / 12``, the function ``norm.cdf``
evaluates. The scores are the same numbers as :func:`~experiment.codec.metrics.objective_quality`
gives (``tests/test_scorer.py`` compares them exactly).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec import metrics
from experiment.codec.textures import Texture
from experiment.errors import InputError

__all__ = ["Scorer"]

#: vibromaf's parameters: ST-SIM's eta, SPQI's eta and threshold, the spectral support's scale.
_STSIM_ETA = 2 / 3
_SPQI_ETA = 0.3
_SPQI_THRESHOLD = -2.0
_SUPPORT_SCALE = 12
_EPS = np.finfo(float).eps


class Scorer:
    """ST-SIM and SPQI against one original texture at one scene velocity.

    ``Scorer(original, velocity_mm_s).score(decoded)`` equals
    ``objective_quality(original, decoded, velocity_mm_s)``.
    """

    def __init__(self, original: Texture, velocity_mm_s: float = 50.0) -> None:
        self.original = original
        self.velocity_mm_s = velocity_mm_s
        self.reason = ""
        try:
            self._setup()
        except InputError as exc:
            self.reason = exc.message

    def _setup(self) -> None:
        from vibromaf.signal.transform import PerceptualSpectrumBuilder

        metrics.require_metrics()
        self._builder = PerceptualSpectrumBuilder()
        self._threshold = _threshold(self._builder)
        rate = metrics.scene_rate_hz(self.original, self.velocity_mm_s)
        if not (math.isfinite(rate) and rate > 0):
            raise InputError(f"sampling rate must be positive, got {rate!r}")
        self._rate = rate
        ref = self._resample(self.original.values)
        if ref.size < metrics.BLOCK:
            raise InputError(
                f"signal too short for the metrics: {ref.size} samples at 8 kHz, "
                f"they need {metrics.BLOCK}"
            )
        peak = float(np.max(np.abs(ref)))
        if peak == 0.0:
            raise InputError("reference signal is zero")
        self._peak = peak
        self._ref = ref / peak
        with np.errstate(divide="ignore", invalid="ignore"):
            self._ref_spectrum = self._spectrum(self._ref)
            self._ref_support = self._support(self._ref_spectrum)
            self._ref_blocks = self._normalised_blocks(self._ref)
            self._ref_power = _db2pow(self._ref_spectrum)
            self._ref_power_sum = np.sum(np.abs(self._ref_power), axis=-1)

    def _resample(self, x: NDArray[Any]) -> NDArray[np.float64]:
        """:func:`experiment.codec.metrics.to_metric_rate` (its FIR is designed once)."""
        return metrics.to_metric_rate(x, self._rate)

    def _spectrum(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """vibromaf's ``PerceptualSpectrumBuilder.compute_perceptual_spectrum``: its block
        transform of every row at once (a DCT along the last axis, the per-row transform of
        its ``apply_along_axis``), its threshold once."""
        from vibromaf.signal.transform import compute_block_dct

        blocks = self._blocks(x)
        return np.asarray(compute_block_dct(blocks)) - self._threshold  # each row's own DCT

    def _normalised_blocks(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """vibromaf's ``BlockBuilder.divide_and_normalize`` (its per-row mean and deviation
        along the rows: the same sums, ``tests/test_scorer.py`` compares them exactly)."""
        blocks = self._blocks(x)
        means = np.mean(blocks, axis=-1, keepdims=True)  # row by row, as np.mean of each row
        stds = np.std(blocks, axis=-1, keepdims=True)
        return (blocks - means) / (stds + _EPS)

    @staticmethod
    def _support(spectrum: NDArray[np.float64]) -> NDArray[np.float64]:
        """vibromaf's spectral support, ``norm.cdf(spectrum, scale=12)`` row by row."""
        from scipy.special import ndtr

        return np.asarray(ndtr(spectrum / _SUPPORT_SCALE))

    def score(self, decoded: Texture) -> metrics.Quality:
        """ST-SIM and SPQI of ``decoded`` (None where they cannot be computed or are not
        real numbers, as :func:`~experiment.codec.metrics.objective_quality`)."""
        return self.score_many([decoded])[0]

    def score_many(self, decoded: Sequence[Texture]) -> list[metrics.Quality]:
        """:meth:`score` of each texture of ``decoded``, the metrics' arithmetic done for all
        of them at once: each signal is resampled on its own, then the block transforms,
        supports, similarities and SPQI terms run over a (signals x blocks x samples) array.
        Every step is element by element or along a row of one block, in vibromaf's order,
        so each score is the number :meth:`score` gives for that texture alone
        (``tests/test_scorer.py`` compares them exactly); only the per-call overhead of
        some thirty small array operations is shared."""
        out: list[metrics.Quality | None] = [None] * len(decoded)
        rows: list[int] = []
        signals: list[NDArray[np.float64]] = []
        for i, d in enumerate(decoded):
            if self.reason:
                out[i] = metrics.Quality(None, None, self.reason)
                continue
            if d.n != self.original.n:
                why = f"decoded signal has {d.n} samples, the original {self.original.n}"
                out[i] = metrics.Quality(None, None, why)
                continue
            dist = self._resample(d.values) / self._peak
            if dist.size > self._ref.size:  # vibromaf truncates (never here: equal sizes)
                dist = np.resize(dist, self._ref.shape)
            if np.array_equal(dist, self._ref):
                out[i] = metrics.Quality(1.0, 1.0)
                continue
            rows.append(i)
            signals.append(dist)
        if signals:
            with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
                warnings.simplefilter("ignore", RuntimeWarning)
                dist = np.stack(signals)
                spectrum = self._spectrum(dist)
                stsim = self._stsim(dist, spectrum)
                spqi = self._spqi(spectrum)
            for j, i in enumerate(rows):
                out[i] = metrics.Quality(stsim[j], spqi[j])
        return [q for q in out if q is not None]

    def _blocks(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """vibromaf's ``BlockBuilder.divide`` (cut off to whole blocks) of each row of ``x``."""
        if x.ndim == 1:
            return np.asarray(self._builder.block_builder.divide(x))
        length = int(self._builder.block_builder.block_length)
        whole = (x.shape[-1] // length) * length
        return x[:, :whole].reshape(x.shape[0], -1, length)

    def _stsim(
        self, dist: NDArray[np.float64], spectrum: NDArray[np.float64]
    ) -> list[float | None]:
        spectral = _sim(self._ref_support, self._support(spectrum))
        temporal = _sim(self._ref_blocks, self._normalised_blocks(dist))
        out: list[float | None] = []
        for t, f in zip(temporal.tolist(), spectral.tolist(), strict=True):
            value = pow(t, _STSIM_ETA) * pow(f, 1 - _STSIM_ETA)
            if isinstance(value, complex):  # a temporal similarity below 0
                out.append(None)
            else:
                out.append(value if math.isfinite(value) else None)
        return out

    def _spqi(self, spectrum: NDArray[np.float64]) -> list[float | None]:
        difference = np.sum(np.abs(self._ref_power - _db2pow(spectrum)), axis=-1)
        normalised = 10.0 * np.log10(difference / (self._ref_power_sum + _EPS))
        blocks = (1 - np.tanh(_SPQI_ETA * normalised - _SPQI_THRESHOLD)) / 2
        values = np.mean(blocks, axis=-1).tolist()
        return [v if math.isfinite(v) else None for v in values]


_THRESHOLDS: dict[int, NDArray[np.float64]] = {}


def _threshold(builder: Any) -> NDArray[np.float64]:
    """vibromaf's perceptual threshold of a block (``PerceptualThreshold.calculate`` of the
    block length: a constant of the metric), computed once per block length, read-only."""
    length = int(builder.block_builder.block_length)
    if length not in _THRESHOLDS:
        value = np.array(builder.perceptual_threshold.calculate(length), dtype=np.float64)
        value.setflags(write=False)
        _THRESHOLDS[length] = value
    return _THRESHOLDS[length]


def _db2pow(decibel: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.power(10.0, decibel / 10.0)


def _sim(reference: NDArray[np.float64], distorted: NDArray[np.float64]) -> NDArray[np.float64]:
    """vibromaf's ``STSIM.compute_sim`` of each signal (the leading axis of ``distorted``)
    against the reference's blocks."""
    ratio = np.sum(reference * distorted, axis=-1) / (
        np.sum(np.power(reference, 2), axis=-1) + _EPS
    )
    return np.asarray(np.mean(ratio, axis=-1))
