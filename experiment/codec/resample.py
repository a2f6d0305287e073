"""Rational resampling by a polyphase FIR: ``scipy.signal.resample_poly``'s output, as GEMMs.

The objective metrics resample every decoded stimulus to 8 kHz
(:func:`experiment.codec.metrics.to_metric_rate`); a height profile played at 50 mm/s is a
100 kHz signal, so that is a decimation by 25/2 through a 501-tap filter.
``scipy.signal.upfirdn`` evaluates it output by output (about 1 ms for 20,000 samples, as long
as the DCT of the texture). This module computes the same samples as matrix products.

Definition (``resample_poly(x, up, down, window=h)``, ``padtype="constant"``): with the
filter ``g = up h`` delayed by ``p = down - H mod down`` zeros (H = (len(h) - 1) / 2, so that
output sample n sits at input time n down / up),

    y[n] = sum_j x[j] g'[(n + r0) down - j up],    n = 0 .. ceil(N up / down) - 1,

where ``g'`` is the delayed filter (zero outside its taps), ``r0 = (H + p) // down`` and x is
zero outside 0..N-1. For one output phase (n mod up fixed) the window of x moves by ``down``
samples per output: cut the padded signal into rows of ``down`` samples and the taps into
C = ceil(T / down) chunks of ``down`` (T taps per phase), and y is the sum of C shifted
columns of one matrix product ``rows @ chunks``. The products and sums are those of the
definition in another order: the result equals ``resample_poly``'s to a few units in the
last place (``tests/test_resample.py`` bounds it by 1e-13 of the signal's peak).

References
----------
Crochiere, R. E. and Rabiner, L. R., *Multirate Digital Signal Processing*, Prentice-Hall,
1983, ch. 3 (polyphase structures for sampling-rate conversion by a rational factor).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["MAX_PHASES", "design_fir", "resample"]

#: Above this many output phases (``up`` after reduction) the per-phase loop costs more
#: than it saves and :func:`resample` calls ``scipy.signal.resample_poly`` itself.
MAX_PHASES = 64


@lru_cache(maxsize=16)  # a few ratios a process; each filter is up to 160 kB
def design_fir(up: int, down: int, window: tuple[str, float]) -> NDArray[np.float64]:
    """``resample_poly``'s default anti-aliasing filter for ``up / down`` (read-only):
    ``firwin(2 * 10 * max(up, down) + 1, 1 / max(up, down), window=window)``."""
    from scipy.signal import firwin

    top = max(up, down)
    h = np.asarray(firwin(2 * 10 * top + 1, 1.0 / top, window=window), dtype=np.float64)
    h.setflags(write=False)
    return h


def resample(
    x: NDArray[np.floating], up: int, down: int, h: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``scipy.signal.resample_poly(x, up, down, window=h)`` of a 1-D signal (module docstring).

    Parameters
    ----------
    x : ndarray
        The signal (converted to float64).
    up, down : int
        Positive resampling factors (reduced by their greatest common divisor here).
    h : ndarray
        The FIR's taps, odd length (for example :func:`design_fir`).

    Returns
    -------
    ndarray of float64
        ``ceil(len(x) up / down)`` samples.
    """
    x64 = np.asarray(x, dtype=np.float64)
    if x64.ndim != 1 or up < 1 or down < 1 or h.ndim != 1 or h.size % 2 == 0:
        raise ValueError("resample: a 1-D signal, positive factors and an odd-length filter")
    g = math.gcd(up, down)
    up, down = up // g, down // g
    if up == down:
        return x64.copy()
    n_in = x64.size
    n_out = -(-n_in * up // down)
    if up > MAX_PHASES or n_in == 0:
        from scipy.signal import resample_poly

        return np.asarray(resample_poly(x64, up, down, window=h), dtype=np.float64)
    half = (h.size - 1) // 2
    pre = down - half % down  # zeros before the taps: output 0 at input time 0
    first = (half + pre) // down  # outputs resample_poly drops at the start
    taps_len = pre + h.size
    per_phase = -(-taps_len // up)  # T: taps of one output phase
    chunks = -(-per_phase // down)  # C: chunks of `down` taps
    width = chunks * down
    g_pad = np.zeros(width * up)
    g_pad[pre:taps_len] = h * up
    # phase p's taps g'[p + i up], i = 0..width-1, reversed: they meet x[jmax - width + 1 .. jmax]
    phase_taps = g_pad.reshape(width, up).T[:, ::-1]
    last = (first + n_out - 1) * down // up
    xpad = np.zeros(max(last + 1 + down * (chunks + 1), width + n_in))
    xpad[width - 1 : width - 1 + n_in] = x64
    y = np.empty(n_out)
    for r in range(min(up, n_out)):
        rows = (n_out - r + up - 1) // up
        t0 = (first + r) * down
        p, j0 = t0 % up, t0 // up
        # output q of this phase: xpad[j0 + q down : j0 + q down + width] . phase_taps[p]
        block = xpad[j0 : j0 + (rows + chunks - 1) * down].reshape(rows + chunks - 1, down)
        z = block @ np.ascontiguousarray(phase_taps[p].reshape(chunks, down).T)
        acc = z[:rows, 0].copy()
        for c in range(1, chunks):
            acc += z[c : c + rows, c]
        y[r::up] = acc
    return y
