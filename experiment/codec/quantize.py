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

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "QuantParams",
    "quantize",
    "dequantize",
    "log_levels",
    "within_log_range",
    "MAX_LEVELS",
    "KINDS",
]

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
    # the formulas of the module docstring, computed in one buffer (fresh arrays cost page
    # faults): paper floor((C - Cmin) / step + 1/2), mid-tread floor(C / step + 1/2) - j0
    if midtread:
        j0 = float(_round_half_up(np.float64(cmin / step)))
        base = j0 * step
        u = np.divide(c, step)
    else:
        base = cmin
        u = np.subtract(c, cmin)
        u /= step
    u += 0.5
    np.floor(u, out=u)
    if midtread:
        u -= j0
    np.maximum(u, 0.0, out=u)
    np.minimum(u, float(levels - 1), out=u)
    return u.astype(np.int64), QuantParams(kind, levels, base=base, step=step)


def _log_grid(lo: float, hi: float, n: int) -> tuple[float, float]:
    """(base, step) of n levels uniform in ln between ln-magnitudes lo and hi.

    A single level sits at the geometric mean; ``step`` then records the span (hi - lo),
    which index 0 never multiplies, so that :func:`max_error` can state the bound
    (hi - lo) / 2.
    """
    if n == 1 or hi == lo:
        return 0.5 * (lo + hi), hi - lo
    return lo, (hi - lo) / (n - 1)


def _log(c: NDArray[np.float64], levels: int) -> tuple[NDArray, QuantParams]:
    """Log quantization, branch-free and without gathers or ``np.where``: each element's side
    is a 0/1 float (``negf``, ``posf``) and its base, step and top index are selected by
    ``a * posf + b * negf``, which is exact (x * 1 = x, x * 0 = 0, x + 0 = x for finite x).
    The per-side extremes are plain reductions of ``lmag`` pushed out of range (by 1e300)
    on the other side. The same arithmetic per element as the definition, so the same
    indices (``tests/test_quantize.py`` checks it against a one-value-at-a-time reference).
    Every step writes into one of four buffers: fresh arrays cost page faults on every call.
    """
    if (c == 0.0).any():
        raise CodecError("log quantization cannot place exact zeros; code them in the zero map")
    if c.size <= _LOG_SHORT:
        return _log_short(c, levels)
    negf = (c < 0).view(np.uint8).astype(np.float64)
    n_negvals = int(negf.sum())
    if n_negvals == 0:
        n_neg = 0
    elif n_negvals == c.size:
        n_neg = levels
    else:
        n_neg = levels // 2
    n_pos = levels - n_neg
    posf = np.subtract(1.0, negf)
    q = np.abs(c)
    np.log(q, out=q)  # ln|C|
    tmp = np.empty_like(q)
    other = np.empty_like(q)

    def select(a: float, b: float) -> NDArray[np.float64]:  # a on the positive side, b negative
        np.multiply(posf, a, out=tmp)
        np.multiply(negf, b, out=other)
        return np.add(tmp, other, out=tmp)

    def extremes(away: NDArray[np.float64]) -> tuple[float, float]:
        np.multiply(away, _FAR, out=tmp)
        lo = float(np.add(q, tmp, out=tmp).min())
        np.multiply(away, -_FAR, out=tmp)
        return lo, float(np.add(q, tmp, out=tmp).max())

    base = step = base2 = step2 = 0.0
    if n_negvals:
        base, step = _log_grid(*extremes(posf), n_neg)
    if n_negvals < c.size:
        base2, step2 = _log_grid(*extremes(negf), n_pos)
    # a side with one level (or a zero step) puts every value on index 0
    live_neg = n_neg > 1 and step != 0.0
    live_pos = n_pos > 1 and step2 != 0.0
    np.subtract(q, select(base2, base), out=q)
    np.divide(q, select(step2 if live_pos else 1.0, step if live_neg else 1.0), out=q)
    if not (live_neg and live_pos):
        np.multiply(q, select(float(live_pos), float(live_neg)), out=q)
    q += 0.5
    np.floor(q, out=q)  # round half up
    np.maximum(q, 0.0, out=q)
    np.minimum(q, select(float(max(n_pos - 1, 0)), float(max(n_neg - 1, 0))), out=q)
    # negative side: n_neg - 1 - j; positive side: n_neg + j (small integers, exact in float)
    np.subtract(posf, negf, out=tmp)
    q *= tmp
    q += float(n_neg)
    q -= negf
    return q.astype(np.int64), QuantParams("log", levels, base, step, base2, step2, n_neg)


def _log_short(c: NDArray[np.float64], levels: int) -> tuple[NDArray, QuantParams]:
    """:func:`_log` for a short spectrum (the default band's few hundred components), where
    the calls, not the passes, cost: each side's extremes by a gather and the per-side base,
    step and top index by ``np.where``. The same arithmetic per element as :func:`_log`, so
    the same indices (``tests/test_quantize.py`` checks both against the definition)."""
    neg = c < 0
    n_negvals = int(np.count_nonzero(neg))
    if n_negvals == 0:
        n_neg = 0
    elif n_negvals == c.size:
        n_neg = levels
    else:
        n_neg = levels // 2
    n_pos = levels - n_neg
    q = np.abs(c)
    np.log(q, out=q)
    base = step = base2 = step2 = 0.0
    if n_negvals:
        qn = q[neg]
        base, step = _log_grid(float(qn.min()), float(qn.max()), n_neg)
    if n_negvals < c.size:
        qs = q[~neg]
        base2, step2 = _log_grid(float(qs.min()), float(qs.max()), n_pos)
    live_neg = n_neg > 1 and step != 0.0
    live_pos = n_pos > 1 and step2 != 0.0
    q -= np.where(neg, base, base2)
    q /= np.where(neg, step if live_neg else 1.0, step2 if live_pos else 1.0)
    if not (live_neg and live_pos):
        q *= np.where(neg, float(live_neg), float(live_pos))
    q += 0.5
    np.floor(q, out=q)
    np.maximum(q, 0.0, out=q)
    np.minimum(q, np.where(neg, float(max(n_neg - 1, 0)), float(max(n_pos - 1, 0))), out=q)
    idx = np.where(neg, (n_neg - 1) - q, q + n_neg)
    return idx.astype(np.int64), QuantParams("log", levels, base, step, base2, step2, n_neg)


#: Spectra up to this many values take :func:`_log_short`.
_LOG_SHORT = 1024


#: Pushes the other side's log-magnitudes (|ln| < 800) out of a per-side min or max.
_FAR = 1e300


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
    if c.size == 0:
        return np.zeros(c.shape, dtype=bool)
    ratio = 10.0 ** (-float(range_db) / 20.0)
    # per side, |C| >= top * ratio: for the negative side -C >= top * ratio, that is
    # C <= -(top * ratio) (negation is exact); two comparisons instead of gathers
    top_pos, top_neg = float(c.max()), -float(c.min())
    lim_pos = top_pos * ratio if top_pos > 0 else math.inf
    lim_neg = top_neg * ratio if top_neg > 0 else math.inf
    keep = np.greater_equal(c, lim_pos)
    keep |= c <= -lim_neg
    if lim_pos == 0.0 or lim_neg == 0.0:
        keep &= c != 0.0  # a limit that underflowed to 0 must not take the zeros
    return keep


def quantize(
    values: NDArray[np.floating], levels: int, kind: str = "paper", *, checked: bool = False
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
    checked : bool
        The caller has checked that every value is finite (the encoder checks its spectrum).

    Returns
    -------
    indices : ndarray of int64 in 0..L-1
    params : QuantParams
        Parameters for :func:`dequantize`.
    """
    _check_levels(levels, kind)
    c = np.asarray(values, dtype=np.float64)
    if not checked and not np.isfinite(c).all():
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
    return log_levels(params)[i]


def log_levels(params: QuantParams) -> NDArray[np.float64]:
    """The L values of a log quantizer's levels, level i at index i (dequantization is a
    table lookup; each level is the closed formula, the same arithmetic as elementwise).

    A short table's exponents are Python floats (the same IEEE operations as the arrays'
    elementwise ones), then one ``np.exp`` (no error-state context unless one may overflow).
    """
    n, n_neg = params.levels, params.n_neg
    if n > _SHORT_TABLE:
        i = np.arange(n, dtype=np.int64)
        with np.errstate(over="ignore"):
            negative = -np.exp(params.base + (n_neg - 1 - i).astype(np.float64) * params.step)
            positive = np.exp(params.base2 + (i - n_neg).astype(np.float64) * params.step2)
        return np.where(i < n_neg, negative, positive)
    b, s, b2, s2 = params.base, params.step, params.base2, params.step2
    exps = [b + float(n_neg - 1 - i) * s for i in range(n_neg)]
    exps += [b2 + float(i - n_neg) * s2 for i in range(n_neg, n)]
    e = np.array(exps)
    if max(exps) < 709.0:  # exp stays finite: no overflow to silence
        out = np.exp(e)
    else:
        with np.errstate(over="ignore"):
            out = np.exp(e)
    np.negative(out[:n_neg], out=out[:n_neg])
    return out


#: Log tables of at most this many levels are built from Python-float exponents.
_SHORT_TABLE = 256


def max_error(params: QuantParams) -> tuple[float, str]:
    """The error bound the quantizer implies per coefficient.

    Returns ``(bound, "abs")`` for linear quantizers (|C - C'| <= step / 2) and
    ``(bound, "log")`` for log quantization (|ln|C| - ln|C'|| <= max(step) / 2).
    """
    if params.kind == "log":
        return 0.5 * max(params.step, params.step2), "log"
    return 0.5 * params.step, "abs"
