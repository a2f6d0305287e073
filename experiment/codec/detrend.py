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

The sums are exactly rounded (the value of :func:`math.fsum`, :func:`exact_sum`), and the
removed part at sample i is the one float64 expression ``(i - c) * b + a`` in encoder and
decoder alike, so the decoder adds back exactly what the encoder subtracted. Errors and SNR are reported on the AC part r, what the
participant feels (:func:`experiment.codec.pipeline.evaluate`).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "DETRENDS",
    "Trend",
    "exact_sum",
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
    mean = exact_sum(x) / n
    if not math.isfinite(mean):
        raise CodecError("the mean of the signal overflows float64")
    if kind == "mean" or n < 2:
        return Trend(kind, mean, 0.0)
    # sum u^2 = N (N^2 - 1) / 12 exactly (a closed form, no rounding of a long sum)
    suu = n * (n * n - 1.0) / 12.0
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below
        slope = exact_sum(_centred(n) * x) / suu
    if not math.isfinite(slope):
        raise CodecError("the trend of the signal overflows float64")
    return Trend(kind, mean, slope)


def _fsum(x: NDArray[np.float64]) -> float:
    """Exactly rounded sum of ``x`` (:func:`math.fsum`), fed in chunks: bounded memory."""
    chunks = (x[i : i + 65536].tolist() for i in range(0, x.size, 65536))
    try:
        return math.fsum(itertools.chain.from_iterable(chunks))
    except (OverflowError, ValueError):  # inf - inf, or an intermediate overflow
        raise CodecError("the trend of the signal overflows float64") from None


#: Below this many values :func:`math.fsum` of the list is as fast as the array passes.
_EXACT_SUM_MIN = 256
#: Extraction rounds of :func:`exact_sum` before it hands over to :func:`math.fsum`.
_EXACT_SUM_ROUNDS = 4


def exact_sum(x: NDArray[np.float64]) -> float:
    """The exactly rounded sum of ``x``: the value of :func:`math.fsum`, in a few array passes.

    Error-free extraction (Rump, Ogita and Oishi, "Accurate floating-point summation part I",
    SIAM J. Sci. Comput. 31(1), 2008, Algorithm 3.2): with 2^p >= n + 2, 2^e >= max |x_i|
    and sigma = 2^(p + e), q_i = (sigma + x_i) - sigma and r_i = x_i - q_i are exact, every
    q_i is a multiple of 2^-53 sigma and |q_i| <= 2^e, so S = sum q_i is exact in float64 in
    any order, and |r_i| <= 2^(e + p - 53). Round j extracts S_j from the rest of round
    j - 1; the rest left, whatever it is, lies within B = n 2^(e + j (p - 53)). Rounding is
    monotone, so when fsum(S_1, ..., S_j, -B) and fsum(S_1, ..., S_j, B) agree (exact sums
    of a few terms, then one rounding), that value is the rounded sum of ``x`` (38 more
    bits a round at n = 20,000: two rounds for a signal with a mean, three when the sum
    cancels to nothing). The result is defined, not the path: deterministic. NaN, Inf, a
    sum near the float64 limit or one that no round decides go to :func:`math.fsum`
    itself, which raises :class:`CodecError` as before.

    Examples
    --------
    >>> import numpy as np
    >>> exact_sum(np.array([1e16, 1.0, -1e16] * 100))
    100.0
    """
    v = np.asarray(x, dtype=np.float64).ravel()
    n = v.size
    if n < _EXACT_SUM_MIN:
        return _fsum(v)
    top = max(float(v.max()), -float(v.min()))
    if not math.isfinite(top):
        return _fsum(v)  # NaN or Inf: fsum's own result or error
    if top == 0.0:
        return 0.0
    p = (n + 1).bit_length()  # 2^p >= n + 2
    e = math.frexp(top)[1]  # 2^e > top
    parts: list[float] = []
    rest = v
    for j in range(_EXACT_SUM_ROUNDS):
        if e + p > 1000 or e + p - 53 < -1000:
            break  # sigma would overflow, or the rest reach the subnormals: fsum decides
        sigma = math.ldexp(1.0, e + p)
        q = np.add(rest, sigma)
        q -= sigma
        parts.append(float(np.einsum("i->", q)))  # exact, so in any order (einsum: SIMD)
        e += p - 53  # |rest - q| <= 2^e
        bound = math.ldexp(float(n), e)
        lo = math.fsum([*parts, -bound])
        if lo == math.fsum([*parts, bound]):
            return lo
        if j + 1 < _EXACT_SUM_ROUNDS:
            rest = np.subtract(rest, q, out=q)  # exact
    return _fsum(v)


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
    with np.errstate(over="ignore", invalid="ignore"):
        if trend.slope == 0.0:
            out = np.add(r, trend.offset, out=r if overwrite else None)
        else:
            out = np.add(r, trend_values(trend, r.size), out=r if overwrite else None)
    if not checked and not (math.isfinite(out.min()) and math.isfinite(out.max())):
        raise CodecError("the signal with its removed trend overflows float64")
    return out
