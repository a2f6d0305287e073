"""Hand models: where the finger on the display's guide is at device time t.

The emulator renders by position, so it needs a hand: :class:`StrokeHand` (back-and-forth
strokes with natural speed variation) or :class:`ScriptedHand` (a recorded or scripted
trajectory, read with :func:`load_trajectory`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment.errors import InputError

__all__ = ["StrokeHand", "ScriptedHand", "load_trajectory"]


@dataclass
class StrokeHand:
    """Back-and-forth strokes with natural speed variation.

    Stroke i goes from one end of a ``stroke_mm`` segment (centred on the guide) to the other
    with a minimum-jerk profile x(s) = a + (b - a)(10 s^3 - 15 s^4 + 6 s^5) (Flash & Hogan,
    J. Neurosci. 5(7), 1985); its mean speed is ``speed * exp(sd * z - sd^2 / 2)``, z ~ N(0,1)
    (log-normal with mean ``speed``); the peak speed is 1.875 times the mean.
    """

    speed_mm_s: float = 50.0
    speed_sd: float = 0.2
    stroke_mm: float = 40.0
    travel_um: float = 80000.0
    seed: int = 0
    _starts: list[float] = field(default_factory=list, repr=False)
    _durs: list[float] = field(default_factory=list, repr=False)
    _rng: np.random.Generator | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng([self.seed, 1])
        self._a = self.travel_um / 2.0 - self.stroke_mm * 500.0
        self._b = self.travel_um / 2.0 + self.stroke_mm * 500.0
        self._t_end = 0.0

    def _extend(self, t_end: float) -> None:
        assert self._rng is not None
        while not self._starts or self._starts[-1] + self._durs[-1] <= t_end:
            start = self._starts[-1] + self._durs[-1] if self._starts else 0.0
            z = float(self._rng.standard_normal())
            v = self.speed_mm_s * math.exp(self.speed_sd * z - self.speed_sd**2 / 2.0)
            self._starts.append(start)
            self._durs.append(self.stroke_mm / max(v, 1e-3))

    def position_um(self, t: NDArray[np.floating]) -> NDArray[np.float64]:
        """Hand position (um along the guide) at device times ``t`` (s, sorted ascending)."""
        t = np.asarray(t, dtype=np.float64)
        if t.size == 0:
            return np.zeros(0)
        if len(self._starts) != getattr(self, "_cached_n", -1) or t[-1] >= self._t_end:
            self._extend(float(t[-1]))
            self._starts_a = np.asarray(self._starts)
            self._durs_a = np.asarray(self._durs)
            self._cached_n = len(self._starts)
            self._t_end = self._starts[-1] + self._durs[-1]
        starts, durs = self._starts_a, self._durs_a
        i0 = int(np.searchsorted(starts, t[0], side="right")) - 1
        if i0 >= 0 and t[-1] < starts[i0] + durs[i0]:  # fast path: one stroke
            s = (t - starts[i0]) * (1.0 / durs[i0])
            forward = i0 % 2 == 0
        else:
            i = np.maximum(np.searchsorted(starts, t, side="right") - 1, 0)
            s = np.minimum(np.maximum((t - starts[i]) / durs[i], 0.0), 1.0)
            forward = (i % 2) == 0
        p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        frac = (
            np.where(forward, p, 1.0 - p)
            if isinstance(forward, np.ndarray)
            else (p if forward else 1.0 - p)
        )
        return self._a + (self._b - self._a) * frac


@dataclass
class ScriptedHand:
    """A scripted trajectory: positions ``x_um`` at times ``t_s``, linearly interpolated.

    With ``repeat`` the script loops; otherwise the hand rests at its last position.
    """

    t_s: NDArray[np.float64]
    x_um: NDArray[np.float64]
    repeat: bool = True

    def position_um(self, t: NDArray[np.floating]) -> NDArray[np.float64]:
        """Hand position at device times ``t``."""
        t = np.asarray(t, dtype=np.float64)
        if self.repeat and self.t_s[-1] > self.t_s[0]:
            t = self.t_s[0] + np.mod(t - self.t_s[0], self.t_s[-1] - self.t_s[0])
        return np.interp(t, self.t_s, self.x_um)


def load_trajectory(path: str | Path, *, max_rows: int = 1_000_000) -> ScriptedHand:
    """Read a CSV trajectory with columns ``t_s,x_mm`` (header row required)."""
    from experiment.fileio import read_bounded

    p = Path(path)
    raw = read_bounded(p, 64 * max_rows)  # a row is "t_s,x_mm": a few dozen bytes
    try:
        lines = raw.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise InputError(
            f"cannot read trajectory: not UTF-8 text (byte {exc.start})", path=p
        ) from None
    if not lines or [c.strip() for c in lines[0].split(",")][:2] != ["t_s", "x_mm"]:
        raise InputError("line 1: expected the header 't_s,x_mm'", path=p)
    if len(lines) - 1 > max_rows:
        raise InputError(f"more than {max_rows} rows", path=p)
    t: list[float] = []
    x: list[float] = []
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        try:
            tv, xv = float(cells[0]), float(cells[1])
        except (ValueError, IndexError):
            raise InputError(f"line {no}: expected two numbers t_s,x_mm", path=p) from None
        if not (math.isfinite(tv) and math.isfinite(xv)):
            raise InputError(f"line {no}: values must be finite", path=p)
        if t and tv <= t[-1]:
            raise InputError(f"line {no}: t_s must increase", path=p)
        t.append(tv)
        x.append(xv * 1000.0)
    if len(t) < 2:
        raise InputError("a trajectory needs at least two rows", path=p)
    return ScriptedHand(np.asarray(t), np.asarray(x))
