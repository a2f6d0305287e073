"""Reconstruction error of an encoding, on what is felt (:func:`evaluate`).

SNR over the whole signal and over the kept band, the largest and RMS error, and the
perceptual error of Okamoto & Yamada (2013, sec. 3.4): the error components whose peak
amplitude lies above the detection threshold T(f_k) of the scene (b0 = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from experiment.codec import dct as dctmod
from experiment.codec import units
from experiment.codec.decoder import synthesize
from experiment.codec.detrend import remove_trend, restore_trend
from experiment.codec.scene import supra_threshold, threshold_db
from experiment.codec.textures import Texture
from experiment.codec.threshold import load_curve

if TYPE_CHECKING:
    from experiment.codec.pipeline import CodecParams, Encoded

__all__ = ["ErrorStats", "evaluate"]


@dataclass(frozen=True)
class ErrorStats:
    """Reconstruction error of a decoded texture against the original (see :func:`evaluate`).

    ``error_basis`` is ``"ac"`` when the SNRs' signal is the AC part (the removed mean or
    trend travels exactly, so it has no error) and ``"signal"`` with ``detrend="none"``.
    """

    snr_db: float | None
    snr_in_band_db: float | None
    max_abs_error: float
    rms_error: float
    perceptual_error_components: int | None
    perceptual_error_energy: float | None
    error_basis: str = "ac"  # "ac": on the signal less its removed trend; "signal": all of it

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}  # flat: no deep copy
        for key in ("snr_db", "snr_in_band_db", "max_abs_error", "rms_error"):
            if d[key] is not None and not math.isfinite(d[key]):
                d[key] = None  # exact reconstruction: infinite SNR, JSON has no inf
        if d["perceptual_error_energy"] is not None and not math.isfinite(
            d["perceptual_error_energy"]
        ):
            d["perceptual_error_energy"] = None  # its mean square overflowed
        return d


def evaluate(original: Texture, encoded: Encoded, decoded: Texture | None = None) -> ErrorStats:
    """Error of the decoded texture against the original, on what is felt: the AC part.

    With ``x`` the original, ``t`` the removed trend (step 0; stored exactly and added back,
    so it carries no error) and ``r = x - t`` the AC part: SNR = 10 log10(sum r^2 /
    sum (x - x')^2) over the whole signal (band limit included) and, ``snr_in_band_db``,
    over the kept band only (the lossy stage alone, by Parseval in the DCT domain of r).
    With ``detrend="none"`` r = x, the offset counting as signal (``error_basis`` says which).
    The perceptual error counts the error components E_k = C_k - C'_k whose amplitude lies
    above the detection threshold (b0 = 0) in the scene, and their energy sum E_k^2 / N
    (mean square, in unit^2); None for a signal without a physical unit. For the perceptual
    method, whose spectrum is that of the envelope-normalised signal, C'_k is the DCT of the
    decoded AC part.
    """
    params = encoded.params
    trend = encoded.trend
    x = original.values
    if decoded is not None:
        xr = decoded.values
    else:
        xr = restore_trend(synthesize(encoded.spectrum, original.n, encoded.side), trend)
    err = x - xr
    ac = remove_trend(x, trend)
    c = dctmod.dct(ac)
    k = encoded.header.k
    c_dec = encoded.spectrum if encoded.side is None else dctmod.dct(remove_trend(xr, trend))[:k]
    e_band = c[:k] - c_dec
    # plain ufunc reductions, not BLAS dot: no helper threads on a shared machine; norms
    # that neither overflow nor underflow (dct.root_sum_squares: the plain sums wherever
    # they are normal numbers), so that a texture at 1e-300 um has the SNR it has at 1 um
    components, energy = _perceptual_error(original, e_band, params)
    return ErrorStats(
        snr_db=_snr(ac, err),
        snr_in_band_db=_snr(c[:k], e_band),
        max_abs_error=float(np.max(np.abs(err))),
        rms_error=dctmod.root_sum_squares(err, original.n),
        perceptual_error_components=components,
        perceptual_error_energy=energy,
        error_basis="signal" if trend.kind == "none" else "ac",
    )


def _perceptual_error(
    original: Texture, e_band: NDArray[np.float64], params: CodecParams
) -> tuple[int | None, float | None]:
    """Error components above the detection threshold, and their mean-square energy."""
    if original.kind == "time" and original.unit not in units.PHYSICAL_UNITS:
        return None, None  # no threshold in an unknown unit
    thr = threshold_db(original, e_band.size, params, load_curve(params.curve))
    above = supra_threshold(e_band, original.n, thr)
    above[0] = False
    with np.errstate(over="ignore"):  # an energy past float64 is reported as None
        energy = float(np.sum(e_band[above] ** 2) / original.n)
    return int(above.sum()), energy


def _snr(x: NDArray[np.float64], e: NDArray[np.float64]) -> float | None:
    """10 log10(sum x^2 / sum e^2): inf for no error, None for no signal. The plain ratio of
    the two sums where both are normal numbers; else 20 log10 of the ratio of their scaled
    norms (:func:`experiment.codec.dct.root_sum_squares`), which neither underflows (an
    error of 1e-300 was taken for none: "SNR exact") nor overflows."""
    with np.errstate(over="ignore", under="ignore"):  # out of range: the scaled norms
        signal, noise = float(np.sum(x * x)), float(np.sum(e * e))
    if not (dctmod.TINY <= signal < math.inf and dctmod.TINY <= noise < math.inf):
        s, n = dctmod.root_sum_squares(x), dctmod.root_sum_squares(e)
        if s == 0.0:
            return None if n > 0 else math.inf
        if n == 0.0:
            return math.inf
        return 20.0 * (math.log10(s) - math.log10(n))  # finite for finite, non-zero norms
    return 10.0 * math.log10(signal / noise)
