"""Time signals for the display's time-signal mode: sinusoid bursts for threshold tasks.

A texture table is played by hand position (:mod:`experiment.display.table`); a detection
threshold needs the opposite: a vibration of a given frequency and amplitude while the finger
rests on the contactor. The wire protocol's extension 1 (``docs/wire-protocol.md``, section 8)
plays an uploaded table by time instead: sample n at refresh k0 + n D, D = refresh_hz /
signal_rate_hz, once, then zero. This module makes such tables.

A burst is s(t) = A sin(2 pi f t) w(t) for 0 <= t < T, with raised-cosine ramps of ``ramp_s``
at both ends, w(t) = (1 - cos(pi t / ramp)) / 2 rising (and mirrored falling), so that the
switch-on is not a click (a rectangular onset spreads energy over every frequency). A is the
peak displacement in micrometres, the unit of the threshold curves (dB re 1 um peak).

:class:`SignalTable` has the upload interface of
:class:`~experiment.display.table.DisplayTable` (``n``, ``to_bytes``, ``crc32``, ``dx_um``,
``um_per_count``), so :meth:`experiment.display.serial_link.SerialDisplay.upload` sends it
unchanged; its ``dx_um`` is the sample period in microseconds (the device ignores it in the
time-signal mode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from experiment.display.payload import Int16Payload
from experiment.errors import InputError

__all__ = ["SignalTable", "sine_burst_um", "make_signal", "INT16_PEAK", "MAX_SIGNAL_SAMPLES"]

#: Largest count of a scaled signal (the peak maps to it).
INT16_PEAK = 32767
#: Longest signal vibrotex builds (samples): 10 min at 48 kHz. A device reports its own limit.
MAX_SIGNAL_SAMPLES = 1 << 25


@dataclass(frozen=True)
class SignalTable(Int16Payload):
    """An int16 time signal sampled at ``rate_hz``, ready for upload.

    Parameters
    ----------
    heights : ndarray of int16
        Samples in counts; ``heights * um_per_count`` is the displacement in micrometres.
    rate_hz : int
        Sample rate (the device's ``signal_rate_hz``).
    um_per_count : float
        Micrometres per count.
    name : str
    meta : dict
        How the signal was made (frequency, amplitude, duration, ramps).
    """

    heights: NDArray[np.int16]
    rate_hz: int
    um_per_count: float
    name: str = "signal"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        h = np.ascontiguousarray(self.heights)
        if h.ndim != 1 or h.size == 0 or h.dtype != np.int16:
            raise InputError(f"signal {self.name!r}: samples must be a non-empty int16 array")
        object.__setattr__(self, "heights", h)
        if not (isinstance(self.rate_hz, int) and 1 <= self.rate_hz <= 10_000_000):
            raise InputError(f"signal {self.name!r}: rate_hz must be a positive integer")
        if not (math.isfinite(self.um_per_count) and self.um_per_count > 0):
            raise InputError(f"signal {self.name!r}: um_per_count must be positive")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.heights.size)

    @property
    def duration_s(self) -> float:
        """n / rate."""
        return self.n / self.rate_hz

    @property
    def dx_um(self) -> float:
        """The sample period in microseconds (BeginUpload's ``dx_um`` field for a signal)."""
        return 1e6 / self.rate_hz

    def samples_um(self) -> NDArray[np.float64]:
        """The signal in micrometres."""
        return self.heights.astype(np.float64) * self.um_per_count


def sine_burst_um(
    frequency_hz: float,
    amplitude_um: float,
    duration_s: float,
    ramp_s: float,
    rate_hz: int,
) -> NDArray[np.float64]:
    """A raised-cosine-gated sinusoid (um) sampled at ``rate_hz`` (module docstring).

    Raises
    ------
    InputError
        A frequency at or above the Nyquist limit rate/2, a ramp longer than half the burst,
        or a non-positive duration or amplitude.
    """
    f, a, d, r = float(frequency_hz), float(amplitude_um), float(duration_s), float(ramp_s)
    if not all(math.isfinite(v) for v in (f, a, d, r)):
        raise InputError("sine burst: values must be finite")
    if not 0 < f < rate_hz / 2:
        raise InputError(f"sine burst: {f:g} Hz must be below the Nyquist limit {rate_hz / 2:g} Hz")
    if not (a >= 0 and d > 0 and 0 <= r <= d / 2):
        raise InputError("sine burst: need amplitude >= 0, duration > 0, 0 <= ramp <= duration/2")
    n = int(round(d * rate_hz))
    if not 1 <= n <= MAX_SIGNAL_SAMPLES:
        raise InputError(f"sine burst: {n} samples is out of range")
    t = np.arange(n) / rate_hz
    y = a * np.sin(2.0 * math.pi * f * t)
    if r > 0:
        m = int(round(r * rate_hz))
        if m > 0:
            w = 0.5 * (1.0 - np.cos(math.pi * np.arange(m) / m))
            y[:m] *= w
            y[n - m :] *= w[::-1]
    return y


def make_signal(
    samples_um: NDArray[np.floating],
    rate_hz: int,
    *,
    name: str = "signal",
    meta: dict | None = None,
) -> SignalTable:
    """Scale a signal (um) to int16 with its peak at :data:`INT16_PEAK` counts.

    The full int16 range carries the signal whatever its amplitude, so a signal at a
    threshold of a few nanometres keeps 15 bits of shape; the device multiplies by
    ``um_per_count``. A signal of zeros gets ``um_per_count = 1``.
    """
    y = np.asarray(samples_um, dtype=np.float64)
    if y.ndim != 1 or y.size == 0 or not np.all(np.isfinite(y)):
        raise InputError(f"signal {name!r}: samples must be a non-empty finite 1-D array")
    peak = float(np.max(np.abs(y)))
    upc = peak / INT16_PEAK if peak > 0 else 1.0
    counts = np.clip(np.rint(y / upc), -INT16_PEAK, INT16_PEAK).astype(np.int16)
    return SignalTable(counts, int(rate_hz), upc, name=name, meta=dict(meta or {}))
