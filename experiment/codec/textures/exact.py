"""Arithmetic that gives the same bits on every numpy: for the synthetic textures.

numpy's transcendental ufuncs (``exp``, ``log``, ``power``, ``sin``) and its FFT changed
between versions (SIMD kernels; pocketfft's C++ port in numpy 2.0), so the same seed gave
different synthetic profiles on numpy 1.26 and 2.x, and a stimulus id, which hashes the
samples, changed with an upgrade. What does not change is IEEE 754 itself: numpy's
elementwise ``+ - * /`` and ``sqrt`` are correctly rounded on every version and CPU. So here

- ``exp``, ``log``, ``pow`` and ``sin``/``cos`` (:func:`exp`, :func:`log`, :func:`power`,
  :func:`cos_sin`) are written in those operations: an exact range reduction (Cody-Waite
  splitting of ln 2 and pi/2, :func:`numpy.frexp`, :func:`numpy.ldexp`, :func:`numpy.rint`)
  and a Horner polynomial, within about 2 units in the last place of the correctly rounded
  value;
- sums are :func:`math.fsum` (exactly rounded; :func:`exact_sum`);
- the inverse real DFT (:func:`irfft`) is a mixed-radix Cooley-Tukey FFT written in
  elementwise ``+ - *`` on separate real and imaginary float64 arrays, in a fixed order;
  prime factors above :data:`DIRECT_MAX` go through Bluestein's chirp-z algorithm (a
  power-of-two convolution).

The results are the same on every numpy version and CPU; they differ from numpy's own by a
few units in the last place.

References
----------
J. W. Cooley and J. W. Tukey, "An algorithm for the machine calculation of complex Fourier
series," Math. Comp. 19:297-301, 1965. L. I. Bluestein, "A linear filtering approach to the
computation of discrete Fourier transform," IEEE Trans. Audio Electroacoust. 18(4):451-455,
1970.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["DIRECT_MAX", "cos_sin", "exact_sum", "exp", "fft", "irfft", "log", "power"]

#: Prime factors up to this size are combined directly (cost p N); larger ones by Bluestein.
DIRECT_MAX = 31

Pair = tuple[NDArray[np.float64], NDArray[np.float64]]


# Cody-Waite splits (fdlibm): the high parts have trailing zero bits, so k * HI is exact.
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_PIO2_HI = 1.57079632673412561417e00
_PIO2_LO = 6.07710050650619224932e-11
_INV_LN2 = 1.0 / math.log(2.0)
_TWO_OVER_PI = 2.0 / math.pi


def _horner(x: NDArray[np.float64], coefficients: list[float]) -> NDArray[np.float64]:
    """sum_i a_i x^i by Horner's rule, highest power first, in separate ufunc calls."""
    acc = np.full(x.shape, coefficients[-1])
    for a in reversed(coefficients[:-1]):
        acc = acc * x + a
    return acc


_EXP_TAYLOR = [1.0 / math.factorial(i) for i in range(15)]


def exp(x: NDArray[np.floating]) -> NDArray[np.float64]:
    """e^x: x = k ln 2 + r, |r| <= ln(2)/2, e^x = 2^k e^r (Taylor to r^14; error < 1e-17)."""
    a = np.asarray(x, dtype=np.float64)
    k = np.rint(a * _INV_LN2)
    r = (a - k * _LN2_HI) - k * _LN2_LO
    out = np.ldexp(_horner(r, _EXP_TAYLOR), np.clip(k, -2000, 2000).astype(np.int64))
    return np.where(a < -746.0, 0.0, out)


_ATANH_ODD = [2.0 / (2 * i + 1) for i in range(14)]  # log m = sum 2 s^(2i+1) / (2i+1)


def log(x: NDArray[np.floating]) -> NDArray[np.float64]:
    """ln x for x > 0: x = m 2^e, m in [sqrt(1/2), sqrt(2)), ln m = 2 atanh((m-1)/(m+1))."""
    a = np.asarray(x, dtype=np.float64)
    m, e = np.frexp(a)
    low = m < math.sqrt(0.5)
    m = np.where(low, m * 2.0, m)
    e = np.where(low, e - 1, e).astype(np.float64)
    s = (m - 1.0) / (m + 1.0)
    lm = s * _horner(s * s, _ATANH_ODD)
    return e * _LN2_HI + (e * _LN2_LO + lm)


def power(x: NDArray[np.floating], p: float) -> NDArray[np.float64]:
    """x^p = e^(p ln x) for x > 0."""
    return exp(p * log(x))


_SIN_TAYLOR = [(-1.0) ** i / math.factorial(2 * i + 1) for i in range(10)]
_COS_TAYLOR = [(-1.0) ** i / math.factorial(2 * i) for i in range(10)]


def cos_sin(theta: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(cos theta, sin theta) for |theta| up to about 1e6: theta = q pi/2 + r, |r| <= pi/4,
    Taylor series to r^19, then the quadrant q mod 4."""
    t = np.asarray(theta, dtype=np.float64)
    q = np.rint(t * _TWO_OVER_PI)
    r = (t - q * _PIO2_HI) - q * _PIO2_LO
    r2 = r * r
    sr = r * _horner(r2, _SIN_TAYLOR)
    cr = _horner(r2, _COS_TAYLOR)
    quad = np.mod(q, 4.0)
    cos = np.where(quad == 0, cr, np.where(quad == 1, -sr, np.where(quad == 2, -cr, sr)))
    sin = np.where(quad == 0, sr, np.where(quad == 1, cr, np.where(quad == 2, -sr, -cr)))
    return cos, sin


def exact_sum(x: NDArray[np.floating]) -> float:
    """The exactly rounded sum of ``x`` (:func:`math.fsum`, fed in bounded chunks)."""
    a = np.asarray(x, dtype=np.float64).ravel()
    chunks = (a[i : i + 65536].tolist() for i in range(0, a.size, 65536))
    return math.fsum(itertools.chain.from_iterable(chunks))


def _factors(n: int) -> list[int]:
    """Prime factors of n, smallest first (n >= 1)."""
    out, p = [], 2
    while p * p <= n:
        while n % p == 0:
            out.append(p)
            n //= p
        p += 1
    if n > 1:
        out.append(n)
    return out


@functools.lru_cache(maxsize=32)
def _twiddles(m: int, sign: int) -> Pair:
    """exp(sign 2 pi i j / m) for j = 0..m-1 (cached; read-only).

    The angle of j and of m - j is the same 2 pi min(j, m - j) / m, mirrored: the table is
    exactly symmetric.
    """
    j = np.arange(m)
    near = np.minimum(j, m - j).astype(np.float64)
    c, s = cos_sin(2.0 * math.pi * near / m)
    re = c
    im = np.where(j <= m - j, s, -s) * sign
    re.flags.writeable = False
    im.flags.writeable = False
    return re, im


def _combine(y: Pair, p: int, sign: int) -> Pair:
    """One Cooley-Tukey step: DFTs of length M of p interleaved sub-sequences -> length p M.

    ``y`` has shape (rows, p B, M): entry [., s, :] is the DFT of the sub-sequence of
    residue s modulo p B, and s = s' + B r is the r-th decimation of residue s' modulo B.
    Returns shape (rows, B, p M) with X_{s'}[k] = sum_r W^{r k} Y_{s' + B r}[k mod M],
    W = exp(sign 2 pi i / (p M)), summed over r = 0..p-1 in that order (for p = 2 the
    butterfly, W^(k + M) = -W^k).
    """
    yr, yi = y
    rows, pb, m = yr.shape
    b = pb // p
    size = p * m
    wr, wi = _twiddles(size, sign)
    yr = yr.reshape(rows, p, b, m)
    yi = yi.reshape(rows, p, b, m)
    if p == 2:  # the radix-2 butterfly: X[k] = Y0 + W^k Y1, X[k + M] = Y0 - W^k Y1
        cr, ci = wr[:m], wi[:m]
        tr = yr[:, 1] * cr - yi[:, 1] * ci
        ti = yr[:, 1] * ci + yi[:, 1] * cr
        return (
            np.concatenate([yr[:, 0] + tr, yr[:, 0] - tr], axis=-1),
            np.concatenate([yi[:, 0] + ti, yi[:, 0] - ti], axis=-1),
        )
    k = np.arange(size)
    xr = np.zeros((rows, b, size))
    xi = np.zeros((rows, b, size))
    for r in range(p):
        tr = np.tile(yr[:, r], (1, 1, p))
        ti = np.tile(yi[:, r], (1, 1, p))
        idx = (r * k) % size
        cr, ci = wr[idx], wi[idx]
        xr = xr + (tr * cr - ti * ci)
        xi = xi + (tr * ci + ti * cr)
    return xr, xi


def _bluestein(x: Pair, sign: int) -> Pair:
    """DFT of length P along the last axis of every row, by Bluestein's algorithm.

    X_k = c_k sum_j (x_j c_j) conj(c_{k-j}), c_j = exp(sign i pi j^2 / P): a convolution,
    done with power-of-two FFTs of length >= 2P - 1. The chirp's angle uses j^2 mod 2P,
    an exact integer.
    """
    xr, xi = x
    rows, p = xr.shape
    size = 1 << (2 * p - 2).bit_length()
    j = np.arange(p, dtype=np.int64)
    cr, ci = cos_sin(math.pi * ((j * j) % (2 * p)).astype(np.float64) / p)
    ci = ci * sign
    ar = np.zeros((rows, size))
    ai = np.zeros((rows, size))
    ar[:, :p] = xr * cr - xi * ci
    ai[:, :p] = xr * ci + xi * cr
    br = np.zeros(size)
    bi = np.zeros(size)
    br[:p], bi[:p] = cr, -ci  # conj(c_j) at j and at -j (wrapped)
    br[size - p + 1 :], bi[size - p + 1 :] = cr[1:][::-1], -ci[1:][::-1]
    far, fai = fft((ar, ai), -1)
    fbr, fbi = fft((br[None, :], bi[None, :]), -1)
    pr = far * fbr - fai * fbi
    pi_ = far * fbi + fai * fbr
    qr, qi = fft((pr, pi_), +1)
    qr, qi = qr[:, :p] / size, qi[:, :p] / size
    return qr * cr - qi * ci, qr * ci + qi * cr


def fft(x: Pair, sign: int = -1) -> Pair:
    """Unnormalised DFT along the last axis: X_k = sum_j x_j exp(sign 2 pi i j k / N).

    ``x`` is (real, imaginary), float64 arrays of shape (rows, N) or (N,); so is the result.
    Deterministic: elementwise IEEE arithmetic in a fixed order (see the module docstring).
    """
    xr = np.asarray(x[0], dtype=np.float64)
    xi = np.asarray(x[1], dtype=np.float64)
    flat = xr.ndim == 1
    if flat:
        xr, xi = xr[None, :], xi[None, :]
    rows, n = xr.shape
    factors = _factors(n)
    big = factors[-1] if factors and factors[-1] > DIRECT_MAX else None
    small = factors[:-1] if big else factors
    # decimation in time: residue s modulo B = prod(small) is the sub-sequence x[s::B],
    # of length M = N / B (1, or the big prime factor)
    b = math.prod(small)
    m = n // b
    yr = xr.reshape(rows, m, b).transpose(0, 2, 1).copy()
    yi = xi.reshape(rows, m, b).transpose(0, 2, 1).copy()
    if big:
        yr, yi = _bluestein((yr.reshape(rows * b, m), yi.reshape(rows * b, m)), sign)
        yr, yi = yr.reshape(rows, b, m), yi.reshape(rows, b, m)
    for p in reversed(small):
        yr, yi = _combine((yr, yi), p, sign)
    outr, outi = yr.reshape(rows, n), yi.reshape(rows, n)
    return (outr[0], outi[0]) if flat else (outr, outi)


def irfft(re: NDArray[np.floating], im: NDArray[np.floating], n: int) -> NDArray[np.float64]:
    """Inverse real DFT of the one-sided spectrum Z_j = re_j + i im_j, j = 0..n//2.

    x_t = (1/n) sum_{j=0}^{n-1} Z_j exp(2 pi i j t / n), with Z_{n-j} = conj(Z_j): the same
    transform as :func:`numpy.fft.irfft` (the imaginary parts of Z_0 and, for even n, of
    Z_{n/2} are ignored), computed by :func:`fft`.
    """
    h = n // 2 + 1
    zr = np.zeros(n)
    zi = np.zeros(n)
    zr[:h] = np.asarray(re, dtype=np.float64)[:h]
    zi[:h] = np.asarray(im, dtype=np.float64)[:h]
    zi[0] = 0.0
    if n % 2 == 0:
        zi[n // 2] = 0.0
    tail = np.arange(h, n)
    zr[tail] = zr[n - tail]
    zi[tail] = -zi[n - tail]
    xr, _ = fft((zr, zi), +1)
    return xr / n
