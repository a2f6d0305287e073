"""Quantizers for DCT amplitude spectra (Okamoto & Yamada 2013, Sec. 3.2-3.3).

Every quantizer maps values to integer indices 0..L-1 and back. The inverse is a closed
formula of the index and a few float64 parameters stored in the bitstream, so the decoder
reproduces the encoder's quantized spectrum bit for bit.

Linear, paper definition (the default, for replication)
    step = (Cmax - Cmin) / (L - 1),  i = round((C - Cmin) / step),  C' = Cmin + i step.
    Mid-rise in general: zero is a level only by accident, so every near-zero component gets
    an error of up to step / 2.
Linear, mid-tread variant (``"midtread"``)
    step = (Cmax - Cmin) / (L - 2),  j0 = round(Cmin / step),  i = round(C / step) - j0,
    C' = j0 step + i step. Zero is a level whenever Cmin <= 0 <= Cmax, so small components
    are reproduced as exact zeros. Needs L >= 3 (one level is spent aligning the grid).
Log (log-PCM style, Weber-law motivated)
    Positive and negative values are quantized separately, uniformly in ln|C| between the
    smallest and largest magnitude of each sign. Of the L levels, the negative values get
    floor(L/2) and the positive ones the rest, unless one sign is absent, in which case the
    other gets all L. A sign with a single level reproduces the geometric mean of its
    magnitude range. Exact zeros cannot be placed on a log scale: the codec keeps them (and
    components at the float64 round-off floor of the DCT, 16 eps ||C||_2) out of the
    quantizer and codes them in the zero map, so they decode as exact zeros.
    Index order follows value: 0 is the most negative level, L-1 the most positive.
Log, its floor (:func:`within_log_range`)
    A log grid spanning min..max of each sign is fragile: one tiny component (a zero that
    round-off made 1e-9 of the maximum) stretches the span by decades and every step with
    it. So the codec first sends to the zero map every value more than R dB below the
    largest magnitude of its sign, |C| < max_s |C| 10^(-R/20); the levels then span at most
    R dB below each sign's maximum. R is the ``log_range_db`` of
    :class:`~experiment.codec.pipeline.CodecParams`: by default 60 dB, and for
    ``threshold+log`` the range from the largest stored amplitude down to the lowest
    (shifted) detection threshold of the band, so that the floor never removes a component
    that the truncation kept.

``round`` is round-half-up, floor(u + 1/2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = ["QuantParams", "quantize", "dequantize", "within_log_range", "MAX_LEVELS", "KINDS"]

#: Largest number of levels (indices must fit 16 bits, like the paper's uncompressed data).
MAX_LEVELS = 65536
KINDS = ("paper", "midtread", "log")


@dataclass(frozen=True)
class QuantParams:
    """Everything the decoder needs to map indices back to values.

    For ``paper``/``midtread``: value = base + i * step (``base2``/``step2`` unused).
    For ``log``: indices < ``n_neg`` are negative, value = -exp(base + (n_neg - 1 - i) step);
    the others positive, value = exp(base2 + (i - n_neg) step2).
    """

    kind: str
    levels: int
    base: float = 0.0
    step: float = 0.0
    base2: float = 0.0
    step2: float = 0.0
    n_neg: int = 0


def _round_half_up(u: NDArray[np.float64] | np.float64) -> NDArray[np.float64]:
    return np.floor(u + 0.5)


def _check_levels(levels: int, kind: str) -> None:
    if kind not in KINDS:
        raise CodecError(f"unknown quantizer {kind!r} (choose from {', '.join(KINDS)})")
    lo = 3 if kind == "midtread" else 2
    if not (lo <= int(levels) <= MAX_LEVELS):
        raise CodecError(f"{kind} quantization needs {lo} <= L <= {MAX_LEVELS}, got L={levels}")


def _linear(c: NDArray[np.float64], levels: int, midtread: bool) -> tuple[NDArray, QuantParams]:
    kind = "midtread" if midtread else "paper"
    if c.size == 0:
        return np.zeros(0, np.int64), QuantParams(kind, levels)
    cmin, cmax = float(c.min()), float(c.max())
    span = cmax - cmin
    step = span / (levels - (2 if midtread else 1))
    if not np.isfinite(step):
        raise CodecError("spectrum range overflows float64")
    if step == 0.0:  # constant spectrum: one level reproduces it exactly
        return np.zeros(c.size, np.int64), QuantParams(kind, levels, base=cmin, step=0.0)
    if midtread:
        j0 = float(_round_half_up(np.float64(cmin / step)))
        base = j0 * step
        idx = _round_half_up(c / step) - j0
    else:
        base = cmin
        idx = _round_half_up((c - cmin) / step)
    idx = np.minimum(np.maximum(idx, 0), levels - 1).astype(np.int64)
    return idx, QuantParams(kind, levels, base=base, step=step)


def _log_grid(lo: float, hi: float, n: int) -> tuple[float, float]:
    """(base, step) of n levels uniform in ln between ln-magnitudes lo and hi.

    A single level sits at the geometric mean; ``step`` then records the span (hi - lo),
    which index 0 never multiplies, so that :func:`max_error` can state the bound
    (hi - lo) / 2.
    """
    if n == 1 or hi == lo:
        return 0.5 * (lo + hi), hi - lo
    return lo, (hi - lo) / (n - 1)


def _log_index(lmag: NDArray[np.float64], base: float, step: float, n: int) -> NDArray:
    """Unclipped level of every value on one side's grid (the caller clips what it keeps)."""
    if n <= 1 or step == 0.0:
        return np.zeros(lmag.size)
    return _round_half_up((lmag - base) / step)


def _log(c: NDArray[np.float64], levels: int) -> tuple[NDArray, QuantParams]:
    if np.any(c == 0.0):
        raise CodecError("log quantization cannot place exact zeros; code them in the zero map")
    neg = c < 0
    n_negvals = int(np.count_nonzero(neg))
    if n_negvals == 0:
        n_neg = 0
    elif n_negvals == c.size:
        n_neg = levels
    else:
        n_neg = levels // 2
    n_pos = levels - n_neg
    lmag = np.log(np.abs(c))
    base = step = base2 = step2 = 0.0
    if n_negvals:
        side = lmag[neg]
        base, step = _log_grid(float(side.min()), float(side.max()), n_neg)
    if n_negvals < c.size:
        side = lmag[~neg]
        base2, step2 = _log_grid(float(side.min()), float(side.max()), n_pos)
    j_neg = np.minimum(np.maximum(_log_index(lmag, base, step, n_neg), 0), max(n_neg - 1, 0))
    j_pos = np.minimum(np.maximum(_log_index(lmag, base2, step2, n_pos), 0), max(n_pos - 1, 0))
    idx = np.where(neg, n_neg - 1 - j_neg, n_neg + j_pos).astype(np.int64)
    return idx, QuantParams("log", levels, base, step, base2, step2, n_neg)


def within_log_range(values: NDArray[np.floating], range_db: float) -> NDArray[np.bool_]:
    """Mask of the non-zero values within ``range_db`` dB of the largest magnitude of their sign.

    |C| >= max_s |C| 10^(-R/20), max_s over the values of the same sign; zeros are outside.
    The log quantizer's levels then span at most R dB below each sign's maximum (see the
    module docstring, "Log, its floor").

    Examples
    --------
    >>> import numpy as np
    >>> within_log_range(np.array([1.0, 1e-2, 1e-4, -0.5, -1e-3, 0.0]), 60.0).tolist()
    [True, True, False, True, True, False]
    """
    c = np.asarray(values, dtype=np.float64)
    if not (range_db >= 0.0):  # NaN too
        raise CodecError(f"log range must be a non-negative number of dB, got {range_db!r}")
    keep = np.zeros(c.shape, dtype=bool)
    ratio = 10.0 ** (-float(range_db) / 20.0)
    for side in (c > 0, c < 0):
        if side.any():
            mag = np.abs(c[side])
            keep[side] = mag >= float(mag.max()) * ratio
    return keep


def quantize(
    values: NDArray[np.floating], levels: int, kind: str = "paper"
) -> tuple[NDArray[np.int64], QuantParams]:
    """Quantize ``values`` into ``levels`` levels with quantizer ``kind``.

    Parameters
    ----------
    values : ndarray
        Finite spectrum values C_k (for ``log``: no exact zeros).
    levels : int
        Number of levels L, 2 <= L <= 65536 (3 for ``midtread``).
    kind : {"paper", "midtread", "log"}
        See the module docstring for the formulas.

    Returns
    -------
    indices : ndarray of int64 in 0..L-1
    params : QuantParams
        Parameters for :func:`dequantize`.
    """
    _check_levels(levels, kind)
    c = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(c)):
        raise CodecError("cannot quantize NaN or Inf")
    if kind == "log":
        return _log(c, int(levels))
    return _linear(c, int(levels), midtread=(kind == "midtread"))


def dequantize(indices: NDArray[np.integer], params: QuantParams) -> NDArray[np.float64]:
    """Map indices back to values with the closed formula of ``params.kind``."""
    i = np.asarray(indices, dtype=np.int64)
    if params.kind in ("paper", "midtread"):
        return params.base + i.astype(np.float64) * params.step
    if params.kind != "log":
        raise CodecError(f"unknown quantizer {params.kind!r}")
    neg = i < params.n_neg
    # both branches elementwise, then a select: the same values as masked assignment,
    # without the cost of boolean gathers
    with np.errstate(over="ignore"):
        negative = -np.exp(params.base + (params.n_neg - 1 - i).astype(np.float64) * params.step)
        positive = np.exp(params.base2 + (i - params.n_neg).astype(np.float64) * params.step2)
    return np.where(neg, negative, positive)


def max_error(params: QuantParams) -> tuple[float, str]:
    """The error bound the quantizer implies per coefficient.

    Returns ``(bound, "abs")`` for linear quantizers (|C - C'| <= step / 2) and
    ``(bound, "log")`` for log quantization (|ln|C| - ln|C'|| <= max(step) / 2).
    """
    if params.kind == "log":
        return 0.5 * max(params.step, params.step2), "log"
    return 0.5 * params.step, "abs"
