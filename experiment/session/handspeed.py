"""The participant's hand speed while each stimulus of a pair plays, from the display's telemetry.

The spectra of the stimuli are computed for one constant hand velocity
(``display.velocity_mm_s``, 50 mm/s as in Okamoto & Yamada, IEEE ToH 6(1), 2013), and the
paper names that as its limitation: people explore at different speeds, and a texture stroked
at twice the speed puts each spatial frequency an octave higher in time. So each trial row
records how fast the participant actually moved (``speed_a_mm_s``, ``speed_b_mm_s``,
``data_schema/trial.schema.json``, trial format 3).

Where the numbers come from: the display streams telemetry (``TelemetryControl``,
``docs/wire-protocol.md``): one record every ``decimation`` refreshes, each with the refresh
index (its low 32 bits) and the hand's position along the guide in nm
(:data:`~experiment.display.messages.TELEMETRY_DTYPE`). The session asks for about
:data:`TELEMETRY_RATE_HZ` records a second (decimation 30 at 3 kHz: 1.3 kB/s of records, at
most about 2.5 kB/s with one record per frame, of a serial link's 11.5 kB/s at 115200 baud),
before the onset of the session's first presentation and of the first after every reconnect
(a handshake turns telemetry off), as a device request (``try_telemetry``): a device that
refuses it as unknown has no telemetry and the session goes on without speeds; a fault or a
lost link raises as on any request. The link keeps what arrives in a bounded queue. When a
stimulus starts playing, whatever is queued is dropped without a copy (records from before it
must not count); when it stops, its records are taken and kept until the row is written,
where :func:`travel` and :func:`speed_of` reduce them, outside the timing of the presentation.

The mean speed is the mean of \\|dx/dt\\| over the time the stimulus played: the distance the
hand travelled along the guide divided by that time, summed over the intervals between
consecutive records (:func:`travel`). The time of an interval is its number of refreshes over
the handshake's ``refresh_hz``, the refresh numbers taken modulo 2**32 (the index wraps every
16.6 days at 3 kHz). Intervals that say nothing about the hand are left out of both the
distance and the time: a repeated or out-of-order record, a gap of more than
:data:`MAX_GAP_STEPS` nominal intervals (lost telemetry frames: a straight line across the gap
would miss the strokes' turns) and a jump faster than :data:`MAX_HAND_SPEED_MM_S` (a glitch of
the position sensor, not a hand). With fewer than :data:`MIN_INTERVALS` usable intervals (about
40 ms of records) the speed is unknown (None, an empty cell), as it is for a display without
telemetry (the WAV sink, test doubles).

The pure functions (:func:`telemetry_decimation`, :func:`travel`, :func:`speed_of`,
:func:`mean_speed_mm_s`) are the definition; :class:`HandSpeed` is the session runner's
bookkeeping around them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_GAP_STEPS",
    "MAX_HAND_SPEED_MM_S",
    "MIN_INTERVALS",
    "TELEMETRY_RATE_HZ",
    "HandSpeed",
    "Travel",
    "mean_speed_mm_s",
    "speed_of",
    "telemetry_decimation",
    "travel",
]

#: Telemetry records a second the session asks for (our choice: 10 ms resolution, cheap on a
#: serial link, and at least 20 records in the demo's 0.2-s stimuli).
TELEMETRY_RATE_HZ = 100.0
#: Fewest usable intervals between records for a speed (fewer: unknown).
MIN_INTERVALS = 4
#: An interval longer than this many nominal intervals (the median of the records') spans
#: lost records and is left out.
MAX_GAP_STEPS = 3.0
#: An interval faster than this (mm/s) is a jump of the position, not a hand, and is left out.
MAX_HAND_SPEED_MM_S = 5000.0

_WRAP = 1 << 32


class Travel(NamedTuple):
    """What the records of a stretch of time say of the hand: the distance it travelled along
    the guide (mm), over how long (s), in how many usable intervals between records."""

    distance_mm: float
    seconds: float
    intervals: int


def telemetry_decimation(refresh_hz: float, rate_hz: float = TELEMETRY_RATE_HZ) -> int:
    """One telemetry record every this many refreshes, for about ``rate_hz`` records a second
    (``TelemetryControl.decimation``, a u16; at least 1).

    >>> telemetry_decimation(3000.0)
    30
    """
    return int(min(65535, max(1, round(float(refresh_hz) / float(rate_hz)))))


def travel(
    records: NDArray[Any],
    refresh_hz: float,
    *,
    max_gap_steps: float = MAX_GAP_STEPS,
    max_speed_mm_s: float = MAX_HAND_SPEED_MM_S,
) -> Travel:
    """The hand's travel over consecutive telemetry records (see the module docstring).

    Parameters
    ----------
    records : structured array
        With fields ``index`` (refresh number, low 32 bits) and ``pos_nm`` (position, nm), in
        the order they arrived (:data:`~experiment.display.messages.TELEMETRY_DTYPE`).
    refresh_hz : float
        The display's refresh rate (the handshake's ``refresh_hz``).
    max_gap_steps : float
        Intervals longer than this many times the records' median interval are left out.
    max_speed_mm_s : float
        Intervals faster than this are left out (a position jump).

    Returns
    -------
    Travel
        The summed \\|dx\\| and dt of the usable intervals, and how many there were.
    """
    rec = np.asarray(records)
    if rec.size < 2 or not (math.isfinite(refresh_hz) and refresh_hz > 0):
        return Travel(0.0, 0.0, 0)
    index = rec["index"].astype(np.int64)
    steps = np.mod(np.diff(index), _WRAP)  # refreshes between records, across the wrap
    usable = (steps > 0) & (steps < _WRAP // 2)  # a repeated or out-of-order record: no
    if not usable.any():
        return Travel(0.0, 0.0, 0)
    nominal = float(np.median(steps[usable]))
    usable &= steps <= max_gap_steps * nominal
    dx_mm = np.abs(np.diff(rec["pos_nm"].astype(np.int64))) / 1e6
    dt_s = steps / float(refresh_hz)
    usable &= dx_mm <= max_speed_mm_s * dt_s
    return Travel(float(dx_mm[usable].sum()), float(dt_s[usable].sum()), int(usable.sum()))


def speed_of(travels: Iterable[Travel], min_intervals: int = MIN_INTERVALS) -> float | None:
    """The mean speed (mm/s) over several stretches (the times one stimulus played): their
    distance over their time, or None with fewer than ``min_intervals`` usable intervals."""
    parts = list(travels)
    n = sum(t.intervals for t in parts)
    seconds = sum(t.seconds for t in parts)
    if n < min_intervals or seconds <= 0:
        return None
    return sum(t.distance_mm for t in parts) / seconds


def mean_speed_mm_s(
    records: NDArray[Any], refresh_hz: float, *, min_intervals: int = MIN_INTERVALS
) -> float | None:
    """The mean hand speed (mm/s, the mean of \\|dx/dt\\|) over telemetry ``records`` at
    ``refresh_hz`` (:func:`travel`), or None when they are too few to say.

    >>> import numpy as np
    >>> from experiment.display.messages import TELEMETRY_DTYPE
    >>> rec = np.zeros(11, TELEMETRY_DTYPE)
    >>> rec["index"] = np.arange(11) * 30                # every 10 ms at 3 kHz
    >>> rec["pos_nm"] = 20_000_000 + np.arange(11) * 800_000   # 0.8 mm each: 80 mm/s
    >>> round(mean_speed_mm_s(rec, 3000.0), 6)
    80.0
    """
    return speed_of([travel(records, refresh_hz)], min_intervals)


def _refresh_rate(capabilities: Mapping[str, Any] | None) -> float | None:
    value = (capabilities or {}).get("refresh_hz")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) and value > 0 else None


class HandSpeed:
    """The session runner's measurement of the hand speed, one presentation at a time.

    Before a presentation's onset call :meth:`ensure_on` (the first on each display asks it
    to stream); call :meth:`new_presentation` when a presentation of the pair starts,
    :meth:`playing` right after a stimulus starts and :meth:`stopped` right after it stops;
    :meth:`speeds` gives the row's ``(speed_a_mm_s, speed_b_mm_s)``. A display streams
    telemetry when it has ``try_telemetry`` and ``take_telemetry``
    (:class:`~experiment.display.serial_link.SerialDisplay`), its capabilities give a refresh
    rate and the device does not refuse the request; with any other the speeds are None.

    Parameters
    ----------
    capabilities : mapping or None
        The handshake's capabilities (``refresh_hz``).
    """

    def __init__(self, capabilities: Mapping[str, Any] | None) -> None:
        self.refresh_hz = _refresh_rate(capabilities)
        self.decimation = None if self.refresh_hz is None else telemetry_decimation(self.refresh_hz)
        self._parts: tuple[list[NDArray[Any]], list[NDArray[Any]]] = ([], [])
        self._which: int | None = None
        self._on: Any = None  # the display telemetry was last switched on for
        self._streaming = False  # whether that display agreed to stream

    def decimation_for(self, display: Any) -> int | None:
        """The decimation to ask of ``display``, or None when it gives no telemetry."""
        methods = (getattr(display, name, None) for name in ("try_telemetry", "take_telemetry"))
        return self.decimation if all(callable(f) for f in methods) else None

    def pending(self, display: Any) -> bool:
        """Whether ``display`` streams telemetry and has not been asked to yet (the session's
        first display, or a new one after a reconnect: a handshake turns telemetry off)."""
        return display is not self._on and self.decimation_for(display) is not None

    def switched_on(self, display: Any) -> int:
        """Note that ``display`` is asked to stream; the decimation to ask it for."""
        assert self.decimation is not None
        self._on = display
        self._streaming = True
        return self.decimation

    def ensure_on(
        self, display: Any, device: Callable[..., Any], journal: Callable[..., Any]
    ) -> None:
        """Ask ``display`` to stream telemetry if it has not been asked yet, through the
        runner's ``device`` call (``device("try_telemetry", decimation)``: a fault or a lost
        link raises as any request does), before a presentation's onset is taken. A device
        that refuses it has no telemetry (its speeds are None; the session goes on); either
        way the ``journal`` gets a ``telemetry`` event."""
        if not self.pending(display):
            return
        decimation = self.switched_on(display)
        self._streaming = bool(device("try_telemetry", decimation))
        journal(
            "telemetry",
            decimation=decimation,
            refresh_hz=self.refresh_hz,
            streaming=self._streaming,
        )

    def new_presentation(self) -> None:
        """Forget the records of the previous presentation."""
        self._parts = ([], [])
        self._which = None

    def playing(self, display: Any, which: int) -> None:
        """Stimulus ``which`` (0: A, 1: B) has just started: discard the records queued so far
        (without copying them: the queue of a rating pause or a break is thousands of
        frames, and this runs inside the stimulus's time)."""
        drop = getattr(display, "drop_telemetry", None)
        if callable(drop):
            drop()
        else:
            self._take(display)
        self._which = which

    def stopped(self, display: Any) -> None:
        """The stimulus playing has just stopped: keep its records."""
        if self._which is not None:
            rec = self._take(display)
            if rec is not None:
                self._parts[self._which].append(rec)
        self._which = None

    def speeds(self) -> tuple[float | None, float | None]:
        """The mean hand speed while A and while B played in this presentation (mm/s, to
        0.01), None for each one unknown."""
        if self.refresh_hz is None:
            return (None, None)
        rate = self.refresh_hz
        out = (speed_of(travel(r, rate) for r in part) for part in self._parts)
        return tuple(None if v is None else round(v, 2) for v in out)  # type: ignore[return-value]

    def _take(self, display: Any) -> NDArray[Any] | None:
        take = getattr(display, "take_telemetry", None)
        if self.refresh_hz is None or not self._streaming or not callable(take):
            return None
        return take()
