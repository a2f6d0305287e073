"""The part of a signal that is not felt: its mean (or a linear trend), removed before the DCT.

A profilometer file carries the height of the surface above some datum, so a wood profile
measured 25 um above it holds C_0 = 25 sqrt(N) um, by far its largest DCT component: the
paper's quantizer, which spans min..max of C_k, would then spend its L levels on the offset,
and the reported SNR would count the offset as signal. A vibrotactile display renders the
displacement about the mean; the offset (and a slow tilt of the sample) is not felt.

So the codec removes it first (``detrend``) and stores it exactly in the ``.vtc`` header:

``none``
    Nothing is removed (the paper's pipeline; C_0 is quantized with the rest).
``mean`` (the default)
    x_i = m + r_i, m = (1/N) sum x_i: the removed part is the constant m.
``linear``
    x_i = a + b (i - c) + r_i, c = (N - 1)/2, the least-squares line: a = mean of x,
    b = sum (i - c) x_i / sum (i - c)^2 (per sample; form removal as in ISO 4287 practice).

The sums are NumPy's pairwise sums of the contiguous samples (:func:`accurate_sum`: a fixed
order, so the same input gives the same bits, with an error of a few units in the last place
of sum |x_i|, against an exactly rounded :func:`math.fsum` that costs 2 ms a 20,000-sample
signal), and the removed part at sample i is the one float64 expression ``(i - c) * b + a``
in encoder and decoder alike. The header stores that removed part exactly, so the decoder
adds back exactly what the encoder subtracted, whatever rounding the sums had. Errors and SNR are reported on the AC part r, what the
participant feels (:func:`experiment.codec.pipeline.evaluate`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "DETRENDS",
    "Trend",
    "accurate_sum",
    "fit_trend",
    "trend_values",
    "remove_trend",
    "restore_trend",
]

#: The detrending choices, in the order of their .vtc code.
DETRENDS = ("none", "mean", "linear")


@dataclass(frozen=True)
class Trend:
    """The removed part of a signal: ``offset + slope * (i - (N - 1)/2)`` at sample i.

    Attributes
    ----------
    kind : {"none", "mean", "linear"}
    offset : float
        The mean (in the signal's unit); 0 for ``none``.
    slope : float
        Per sample (unit per sample); 0 unless ``linear``.
    """

    kind: str = "none"
    offset: float = 0.0
    slope: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in DETRENDS:
            raise CodecError(f"unknown detrend {self.kind!r} (choose from {', '.join(DETRENDS)})")
        if not (math.isfinite(self.offset) and math.isfinite(self.slope)):
            raise CodecError("the removed trend is not finite")
        if self.kind == "none" and (self.offset != 0.0 or self.slope != 0.0):
            raise CodecError("detrend none with a non-zero removed part")
        if self.kind == "mean" and self.slope != 0.0:
            raise CodecError("detrend mean with a non-zero slope")

    def as_dict(self) -> dict:
        """JSON-able form: ``{"detrend", "offset", "slope_per_sample"}``."""
        return {"detrend": self.kind, "offset": self.offset, "slope_per_sample": self.slope}


def fit_trend(values: NDArray[np.float64], kind: str) -> Trend:
    """The part of ``values`` that ``kind`` removes (see the module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> t = fit_trend(np.array([1.0, 2.0, 3.0, 4.0]), "linear")
    >>> (t.offset, t.slope)
    (2.5, 1.0)
    """
    if kind not in DETRENDS:
        raise CodecError(f"unknown detrend {kind!r} (choose from {', '.join(DETRENDS)})")
    x = np.asarray(values, dtype=np.float64)
    n = x.size
    if kind == "none" or n == 0:
        return Trend("none" if n == 0 else kind)
    mean = accurate_sum(x) / n
    if not math.isfinite(mean):
        raise CodecError("the mean of the signal overflows float64")
    if kind == "mean" or n < 2:
        return Trend(kind, mean, 0.0)
    # sum u^2 = N (N^2 - 1) / 12 exactly (a closed form, no rounding of a long sum)
    suu = n * (n * n - 1.0) / 12.0
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
        slope = accurate_sum(_centred(n) * x) / suu
    if not math.isfinite(slope):
        raise CodecError("the trend of the signal overflows float64")
    return Trend(kind, mean, slope)


def accurate_sum(x: NDArray[np.float64]) -> float:
    """sum x_i by NumPy's pairwise summation over the contiguous samples.

    Pairwise summation (blocks of 128 in eight accumulators, then halving; Higham, "The
    accuracy of floating point summation", SIAM J. Sci. Comput. 14(4), 1993) errs by at most
    about (16 + log2(n / 128)) units of 2^-53 sum |x_i|: 22 at 20,000 samples, against n for
    a running sum. The order is fixed by the algorithm and the contiguous layout (a strided
    view is copied first, so that NumPy does not sum it in buffered chunks): one input, one
    result. An overflow (an infinite or NaN sum of finite samples) raises
    :class:`CodecError`.

    Examples
    --------
    >>> import numpy as np
    >>> accurate_sum(np.full(1000, 0.1))  # a running sum gives 99.9999999999986
    100.00000000000001
    """
    v = np.ascontiguousarray(x, dtype=np.float64).ravel()
    with np.errstate(over="ignore", invalid="ignore"):
        total = float(np.add.reduce(v))
    if not math.isfinite(total):
        raise CodecError("the trend of the signal overflows float64")
    return total


@functools.lru_cache(maxsize=8)
def _centred_cached(n: int) -> NDArray[np.float64]:
    u = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
    u.flags.writeable = False
    return u


def _centred(n: int) -> NDArray[np.float64]:
    """u_i = i - (n - 1)/2 for i = 0..n-1 (read-only, remembered for a few lengths)."""
    return _centred_cached(int(n))


def trend_values(trend: Trend, n: int) -> NDArray[np.float64]:
    """The removed part at samples 0..n-1: ``(i - (n - 1)/2) * slope + offset``."""
    if trend.kind == "none":
        return np.zeros(n)
    if trend.slope == 0.0:
        return np.full(n, trend.offset)
    with np.errstate(over="ignore", invalid="ignore"):
        out = _centred(n) * trend.slope
        out += trend.offset
    if not np.all(np.isfinite(out)):
        raise CodecError("the removed trend overflows float64 over the signal's length")
    return out


def remove_trend(values: NDArray[np.float64], trend: Trend) -> NDArray[np.float64]:
    """The AC part r = x - trend (a new array; ``values`` is left alone)."""
    x = np.asarray(values, dtype=np.float64)
    if trend.kind == "none":
        return x.copy()
    if trend.slope == 0.0:
        return np.subtract(x, trend.offset)  # x_i - offset, as against a constant array
    return x - trend_values(trend, x.size)


def restore_trend(
    ac: NDArray[np.float64], trend: Trend, *, overwrite: bool = False, checked: bool = False
) -> NDArray[np.float64]:
    """x = r + trend: what the decoder returns (into ``ac`` itself with ``overwrite``;
    ``checked``: the caller has shown that no sample can overflow)."""
    r = np.asarray(ac, dtype=np.float64)
    if trend.kind == "none":
        return r
    if checked and trend.slope == 0.0:  # no overflow to ignore: no error-state context
        return np.add(r, trend.offset, out=r if overwrite else None)
    with np.errstate(over="ignore", invalid="ignore"):
        if trend.slope == 0.0:
            out = np.add(r, trend.offset, out=r if overwrite else None)
        else:
            out = np.add(r, trend_values(trend, r.size), out=r if overwrite else None)
    if not checked and not (math.isfinite(out.min()) and math.isfinite(out.max())):
        raise CodecError("the signal with its removed trend overflows float64")
    return out
