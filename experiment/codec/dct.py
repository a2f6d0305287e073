"""Orthonormal DCT-II spectra of textures (Okamoto & Yamada 2013, Sec. 3.1).

For an N-sample profile x_n with spacing dx, the orthonormal DCT-II is

    C_k = w_k * sum_n x_n cos(pi k (2n + 1) / (2N)),  w_0 = sqrt(1/N), w_k = sqrt(2/N),

and the inverse is x_n = sum_k w_k C_k cos(pi k (2n + 1) / (2N)). Component k is a cosine
of spatial frequency k / (2 N dx); at hand velocity v it is felt at the temporal frequency
f_k = v k / (2 N dx). For a time signal sampled at fs, f_k = k fs / (2N). Its physical peak
amplitude is |C_k| sqrt(2/N) for k >= 1 (and |C_0| / sqrt(N) for the mean).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import fft as sfft

__all__ = [
    "root_sum_squares",
    "dct",
    "idct",
    "spatial_frequency_per_mm",
    "temporal_frequency_hz",
    "time_signal_frequency_hz",
    "peak_amplitude",
    "resample",
]


def dct(x: NDArray[np.floating]) -> NDArray[np.float64]:
    """Orthonormal DCT-II of a 1-D signal (float64 result)."""
    return sfft.dct(np.asarray(x, dtype=np.float64), type=2, norm="ortho")


def idct(c: NDArray[np.floating], n: int | None = None) -> NDArray[np.float64]:
    """Inverse of :func:`dct`; ``n`` zero-pads a band-limited spectrum to length ``n``."""
    return sfft.idct(np.asarray(c, dtype=np.float64), type=2, norm="ortho", n=n)


def spatial_frequency_per_mm(k: NDArray[np.integer] | int, n: int, dx_um: float) -> NDArray:
    """Spatial frequency k / (2 N dx) of component k, in cycles per mm."""
    return np.asarray(k, dtype=np.float64) / (2.0 * n * dx_um * 1e-3)


def temporal_frequency_hz(
    k: NDArray[np.integer] | int, n: int, dx_um: float, velocity_mm_s: float
) -> NDArray:
    """Temporal frequency f_k = v k / (2 N dx) in Hz at hand velocity v (mm/s)."""
    return velocity_mm_s * spatial_frequency_per_mm(k, n, dx_um)


def time_signal_frequency_hz(k: NDArray[np.integer] | int, n: int, rate_hz: float) -> NDArray:
    """Frequency f_k = k fs / (2N) of component k of a time signal sampled at fs."""
    return np.asarray(k, dtype=np.float64) * rate_hz / (2.0 * n)


#: The smallest normal float64: a sum of squares below it has lost its precision.
TINY = float(np.finfo(np.float64).tiny)


def root_sum_squares(c: NDArray[np.floating], divisor: float = 1.0) -> float:
    """sqrt(sum c^2 / divisor), without overflow or underflow.

    Where the plain sum of squares is a normal float64 it is used as it stands (so the
    result is bit for bit the plain formula); where it overflows (|c| above about 1e154) or
    underflows (below about 1e-154) the values are first divided by max |c|, and the scale
    multiplied back: sqrt(sum c^2) = m sqrt(sum (c / m)^2).
    """
    a = np.asarray(c, dtype=np.float64)
    with np.errstate(over="ignore", under="ignore"):
        s = float(np.sum(a * a))
    if TINY <= s < math.inf:
        return math.sqrt(s / divisor)
    peak = float(np.max(np.abs(a))) if a.size else 0.0
    if peak == 0.0 or not math.isfinite(peak):
        return peak
    scaled = a / peak
    return peak * math.sqrt(float(np.sum(scaled * scaled)) / divisor)


def peak_amplitude(c: NDArray[np.floating], n: int) -> NDArray[np.float64]:
    """Physical peak amplitude of each component: |C_k| sqrt(2/N), and |C_0|/sqrt(N) for k=0.

    ``c`` holds components 0..len(c)-1 of an N-sample signal (it may be band-limited).
    """
    a = np.abs(np.asarray(c, dtype=np.float64)) * np.sqrt(2.0 / n)
    if a.size:
        a[0] = abs(float(c[0])) / np.sqrt(n)
    return a


def resample(
    c: NDArray[np.floating], n: int, n_out: int, *, keep: int | None = None
) -> NDArray[np.float64]:
    """Band-limited resampling of the signal whose spectrum is ``c`` (of an N-sample signal).

    Returns ``n_out`` samples at the cell centres of a grid with spacing N/n_out times the
    original, i.e. at fractional original indices (m + 1/2) N / n_out - 1/2. Components
    ``k >= n_out`` cannot be represented and are dropped (anti-aliasing by truncation
    in the DCT domain, which is exact for the components that remain); so are those
    ``k >= keep`` when ``keep`` is given (a band limit below the new grid's).

    Notes
    -----
    With w_k(N) = sqrt(2/N), x(t) = sum_k w_k(N) C_k cos(pi k (2t+1)/(2N)); evaluating at
    t = (m + 1/2) N/n_out - 1/2 gives cos(pi k (2m+1)/(2 n_out)), the DCT-II kernel of length
    n_out. Hence x_m = IDCT_{n_out}(C * sqrt(n_out / N)).
    """
    c = np.asarray(c, dtype=np.float64)
    k = min(c.size, n_out) if keep is None else min(c.size, n_out, keep)
    scaled = c[:k] * np.sqrt(n_out / n)  # a new array: the transform may work in place
    return sfft.idct(scaled, type=2, norm="ortho", n=n_out, overwrite_x=True)
