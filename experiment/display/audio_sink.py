"""A display that renders to WAV files, for labs that drive their actuator from a sound card.

``wav://PATH?velocity=50&rate=48000`` sits behind :class:`experiment.display.base.Display` like
the serial device. Each :meth:`WavDisplay.play` renders the selected table along a stroke and
writes ``PATH`` (atomically) plus a provenance sidecar ``PATH.json``.

The stroke is either constant velocity, x(t) = x0 + v t, or a scripted trajectory (CSV with
``t_s,x_mm``, as for the emulator). A texture h(x) stroked at v is the time signal
y(t) = h(x0 + v t): a spatial sine of wavelength lambda becomes a tone of f = v / lambda
(Okamoto & Yamada, IEEE ToH 6(1), 2013, Sec. 3.1). The table is first refined 8-fold by
band-limited DCT resampling (:func:`experiment.codec.dct.resample`) so that the final linear
interpolation is accurate to better than 1.3 % up to the table's Nyquist frequency.

Query options
-------------
``velocity`` (mm/s, default 50), ``rate`` (Hz, default 48000), ``duration`` (s; default one
pass over the table), ``start_mm`` (default 0), ``trajectory`` (CSV path), and the
calibration: ``counts_per_um`` (int16 WAV) or ``volts_per_um`` with ``full_scale_v``
(float32 WAV, +-1.0 = +-full_scale_v, default 1 V). Without a calibration the WAV holds
the table's own counts (int16). ``{n}`` in PATH numbers the plays (1, 2, ...), after the
highest number already on disk (a resumed session never writes over a play).

Time signals (the threshold task's sinusoid bursts, :mod:`experiment.display.signal`): the sink
announces the time-signal mode at its own sample rate (``signal_rate_hz`` = ``rate``), and
:meth:`WavDisplay.play_signal` writes the selected signal sample for sample, with the same
calibration.
"""

from __future__ import annotations

import glob
import math
import os
import re
import time
import urllib.parse
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment import __version__
from experiment.codec import dct as _dct
from experiment.display.framing import DeviceError
from experiment.display.signal import SignalTable
from experiment.display.table import DisplayTable, sample_mirrored
from experiment.errors import CalibrationError, InputError
from experiment.fileio import atomic_write, dumps_json

__all__ = ["WavDisplay", "last_play_number", "render_stroke", "write_wav_atomic"]

MAX_SAMPLES = 50_000_000  # 17 min at 48 kHz
REFINE = 8
MAX_REFINED = 1 << 23

_FLOAT_OPTS = (
    "velocity",
    "rate",
    "duration",
    "start_mm",
    "counts_per_um",
    "volts_per_um",
    "full_scale_v",
)


def render_stroke(
    table: DisplayTable,
    positions_um: NDArray[np.floating],
) -> NDArray[np.float64]:
    """Displacement (um, mean removed) of ``table`` at ``positions_um``, band-limited.

    Notes
    -----
    The table is refined ``REFINE``-fold with :func:`experiment.codec.dct.resample` (exact for its
    components) and then interpolated linearly, played mirrored as on the device.
    """
    fine, factor = _refined(table)
    return sample_mirrored(fine, table.dx_um / factor, positions_um) * table.um_per_count


def _refined(table: DisplayTable) -> tuple[NDArray[np.float64], int]:
    """The table's counts refined ``factor``-fold (band-limited) and the factor: what
    :func:`render_stroke` interpolates, so no stroke leaves the range of these samples."""
    n = table.n
    factor = max(1, min(REFINE, MAX_REFINED // n))
    counts = table.heights.astype(np.float64)
    if factor > 1:
        return _dct.resample(_dct.dct(counts), n, n * factor), factor
    return counts, factor


def at_most(x: float, digits: int) -> float:
    """``x`` rounded down to ``digits`` significant digits: a limit to suggest, which a value
    rounded to nearest could exceed (0.03845 suggested as 0.0385 fails the same check)."""
    from decimal import ROUND_FLOOR, Decimal

    d = Decimal(repr(float(x)))
    q = d.quantize(Decimal(1).scaleb(d.adjusted() - digits + 1), rounding=ROUND_FLOOR)
    out = float(q)
    return out if out <= x else math.nextafter(out, 0.0)


def last_play_number(template: str) -> int:
    """The highest n of the existing files that ``template`` names with ``{n}`` (every
    ``{n}`` of it the same number), 0 if there are none or the template has no ``{n}``."""
    if "{n}" not in template:
        return 0
    template = os.path.normpath(template)  # glob returns a//b as a/b
    pattern = re.compile(re.escape(template).replace(re.escape("{n}"), r"([0-9]+)") + r"\Z")
    best = 0
    for name in glob.iglob(glob.escape(template).replace("{n}", "*")):
        m = pattern.match(os.path.normpath(name))
        if m and len(set(m.groups())) == 1:
            best = max(best, int(m.group(1)))
    return best


def write_wav_atomic(path: Path, rate: int, data: NDArray) -> None:
    """Write a WAV file atomically (:func:`experiment.fileio.atomic_write`)."""
    from scipy.io import wavfile

    atomic_write(path, lambda fh: wavfile.write(fh, rate, data), make_parents=True)


def _write_json_atomic(path: Path, obj: dict) -> None:
    atomic_write(path, dumps_json(obj, indent=2) + "\n")


class WavDisplay:
    """Render each play to a WAV file (see the module docstring for the options)."""

    def __init__(
        self,
        path: str | Path,
        *,
        velocity: float = 50.0,
        rate: float = 48000,
        duration: float | None = None,
        start_mm: float = 0.0,
        counts_per_um: float | None = None,
        volts_per_um: float | None = None,
        full_scale_v: float = 1.0,
        trajectory: str | None = None,
    ) -> None:
        self.path = str(path)
        if not self.path:
            raise InputError("wav:// display needs a file path, e.g. wav://out.wav")
        checks = {
            "velocity": (velocity, 0 < velocity <= 10000),
            "rate": (rate, 1000 <= rate <= 384000 and float(rate).is_integer()),
            "full_scale_v": (full_scale_v, full_scale_v > 0),
        }
        if duration is not None:
            checks["duration"] = (duration, 0 < duration <= 3600)
        if counts_per_um is not None:
            checks["counts_per_um"] = (counts_per_um, counts_per_um > 0)
        if volts_per_um is not None:
            checks["volts_per_um"] = (volts_per_um, volts_per_um > 0)
        for name, (value, ok) in checks.items():
            if not (math.isfinite(float(value)) and ok):
                raise InputError(f"wav display: {name}={value!r} is out of range")
        if counts_per_um is not None and volts_per_um is not None:
            raise InputError("wav display: give counts_per_um or volts_per_um, not both")
        self.velocity = float(velocity)
        self.rate = int(rate)
        self.duration = duration
        self.start_mm = float(start_mm)
        self.counts_per_um = counts_per_um
        self.volts_per_um = volts_per_um
        self.full_scale_v = float(full_scale_v)
        self.hand = None
        if trajectory:
            from experiment.display.emulator import load_trajectory

            self.hand = load_trajectory(trajectory)
            self.hand.repeat = False
        self._trajectory = trajectory
        self._tables: dict[int, DisplayTable] = {}
        self._slot: int | None = None
        self._state = "closed"
        self.plays = 0
        self.written: list[str] = []

    @classmethod
    def from_url(cls, url: str, **options: object) -> WavDisplay:
        """Build from ``wav://PATH?key=value``; keyword options override the query."""
        rest = url.split("://", 1)[1]
        path_part, _, query = rest.partition("?")
        kwargs: dict[str, object] = {}
        for key, values in urllib.parse.parse_qs(query, keep_blank_values=True).items():
            if key in _FLOAT_OPTS:
                try:
                    kwargs[key] = float(values[-1])
                except ValueError:
                    raise InputError(f"{url}: {key}={values[-1]!r} is not a number") from None
            elif key == "trajectory":
                kwargs[key] = values[-1]
            else:
                known = ", ".join((*_FLOAT_OPTS, "trajectory"))
                raise InputError(f"{url}: unknown wav:// option {key!r} (known: {known})")
        kwargs.update(options)
        return cls(urllib.parse.unquote(path_part), **kwargs)  # type: ignore[arg-type]

    # -- Display protocol -------------------------------------------------------------
    @property
    def state(self) -> str:
        """``closed``, ``idle`` or ``playing``."""
        return self._state

    def open(self) -> dict:
        """Nothing to connect; return what the sink will do. With ``{n}`` in the path the
        plays are numbered after the highest number already on disk, so that a resumed
        session (or the next participant given the same URL) never writes over a play."""
        if self._state == "closed":
            self.plays = max(self.plays, last_play_number(self.path))
        self._state = "idle"
        return {
            "url": f"wav://{self.path}",
            "name": "vibrotex-wav-sink",
            "rate_hz": self.rate,
            "velocity_mm_s": None if self.hand else self.velocity,
            "trajectory": self._trajectory,
            "calibration": self._calibration(),
            "refresh_hz": float(self.rate),
            "slots": 256,  # any number of tables: every stimulus is checked in the preflight
            "features": ["time_signal"],
            "signal_rate_hz": self.rate,
        }

    def upload(self, slot: int, table: DisplayTable) -> dict:
        """Keep ``table`` for ``slot`` (no transfer)."""
        self._need_open()
        if not 0 <= int(slot) <= 255:
            raise InputError(f"wav display: slot {slot} out of range 0..255")
        t0 = time.perf_counter()
        self._check_peak(table)  # at upload, in the preflight: not at trial 1's playback
        self._tables[int(slot)] = table
        raw = int(table.meta.get("raw_bytes", table.nbytes))
        return {
            "slot": int(slot),
            "samples": table.n,
            "bytes": table.nbytes,
            "raw_bytes": raw,
            "size_ratio": table.nbytes / raw if raw else 1.0,
            "seconds": time.perf_counter() - t0,
            "retries": 0,
            "crc32": table.crc32,
            "verified": "local",
        }

    def select(self, slot: int) -> None:
        """Choose the table to render."""
        self._need_open()
        if slot not in self._tables:
            raise DeviceError(f"wav display: no table in slot {slot}")
        self._slot = slot

    def play(self) -> None:
        """Render the selected table along the stroke and write the WAV file."""
        self._need_open()
        if self._slot is None:
            raise DeviceError("wav display: select a slot before play")
        table = self._tables[self._slot]
        if isinstance(table, SignalTable):
            raise DeviceError("wav display: a time signal is played with play_signal()")
        self.plays += 1
        path = Path(self.path.replace("{n}", str(self.plays)))
        data, info = self.render(table)
        write_wav_atomic(path, self.rate, data)
        _write_json_atomic(
            path.with_name(path.name + ".json"),
            {
                "generator": f"vibrotex {__version__}",
                "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "wav": path.name,
                "table": {
                    "name": table.name,
                    "samples": table.n,
                    "dx_um": table.dx_um,
                    "um_per_count": table.um_per_count,
                    "crc32": table.crc32,
                    "meta": table.meta,
                },
                **info,
            },
        )
        self.written.append(str(path))
        self._state = "playing"

    def play_signal(self) -> None:
        """Write the selected time signal (:class:`SignalTable`) to the WAV file, as it is."""
        self._need_open()
        if self._slot is None:
            raise DeviceError("wav display: select a slot before play_signal")
        sig = self._tables[self._slot]
        if not isinstance(sig, SignalTable):
            raise DeviceError("wav display: play_signal needs a time signal in the slot")
        if sig.rate_hz != self.rate:
            raise DeviceError(
                f"wav display: the signal is sampled at {sig.rate_hz} Hz, the sink at {self.rate}"
            )
        self.plays += 1
        path = Path(self.path.replace("{n}", str(self.plays)))
        data, clipped = self._encode(sig.samples_um(), sig.um_per_count)
        write_wav_atomic(path, self.rate, data)
        _write_json_atomic(
            path.with_name(path.name + ".json"),
            {
                "generator": f"vibrotex {__version__}",
                "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "wav": path.name,
                "signal": {
                    "name": sig.name,
                    "samples": sig.n,
                    "rate_hz": sig.rate_hz,
                    "um_per_count": sig.um_per_count,
                    "crc32": sig.crc32,
                    "meta": sig.meta,
                },
                "clipped_samples": clipped,
                "rate_hz": self.rate,
                "samples": sig.n,
                "duration_s": sig.duration_s,
                "calibration": self._calibration(sig),
            },
        )
        self.written.append(str(path))
        self._state = "playing"

    def render(self, table: DisplayTable) -> tuple[NDArray, dict]:
        """The WAV samples for ``table`` and a description of how they were made."""
        if self.hand is not None:
            dur = self.duration if self.duration is not None else float(self.hand.t_s[-1])
        else:
            dur = (
                self.duration
                if self.duration is not None
                else (table.length_um / (self.velocity * 1000.0))
            )
        n = int(round(dur * self.rate))
        if not 1 <= n <= MAX_SAMPLES:
            raise InputError(f"wav display: {n} samples is out of range 1..{MAX_SAMPLES}")
        t = np.arange(n) / self.rate
        if self.hand is not None:
            x = self.hand.position_um(t)
        else:
            x = self.start_mm * 1000.0 + self.velocity * 1000.0 * t
        y_um = render_stroke(table, x)
        data, clipped = self._encode(y_um, table.um_per_count)
        info = {
            "clipped_samples": clipped,
            "rate_hz": self.rate,
            "samples": n,
            "duration_s": dur,
            "velocity_mm_s": None if self.hand is not None else self.velocity,
            "start_mm": self.start_mm,
            "trajectory": self._trajectory,
            "calibration": self._calibration(table),
        }
        return data, info

    def stop(self) -> None:
        """Nothing plays in real time; go idle."""
        if self._state == "playing":
            self._state = "idle"

    def heartbeat(self) -> None:
        """No link to keep alive."""

    def close(self) -> None:
        """Idempotent."""
        self._state = "closed"

    # -- internals --------------------------------------------------------------------
    def _check_peak(self, table: DisplayTable) -> None:
        """Refuse a table whose stroke would exceed the calibration's range: its refined
        samples' peak (a stroke interpolates between them, :func:`render_stroke`) against
        the full scale of ``volts_per_um`` or the int16 range of ``counts_per_um``."""
        if self.volts_per_um is None and self.counts_per_um is None:
            return  # the table's own counts: clipped and counted at playback
        fine, _ = _refined(table)
        peak_um = float(np.max(np.abs(fine))) * table.um_per_count if fine.size else 0.0
        name = str(table.meta.get("source") or table.name)  # a stimulus's id, where it has one
        if self.volts_per_um is not None:
            volts = peak_um * self.volts_per_um
            if volts > self.full_scale_v:
                limit = at_most(self.full_scale_v / peak_um, 3)
                raise CalibrationError(
                    f"wav display: table {name!r} peaks at {volts:.4g} V, over the full "
                    f"scale {self.full_scale_v:g} V; set volts_per_um to at most {limit:g}",
                    setting="volts_per_um",
                    limit=limit,
                )
        elif self.counts_per_um is not None and round(peak_um * self.counts_per_um) > 32767:
            limit = at_most(32767 / peak_um, 4)
            raise CalibrationError(
                f"wav display: table {name!r} peaks at {peak_um * self.counts_per_um:.0f} "
                f"counts, over int16; set counts_per_um to at most {limit:g}",
                setting="counts_per_um",
                limit=limit,
            )

    def _encode(self, y_um: NDArray[np.float64], um_per_count: float) -> tuple[NDArray, int]:
        """WAV samples of a displacement (um) under the calibration; how many were clipped."""
        clipped = 0
        if self.volts_per_um is not None:
            v = y_um * self.volts_per_um / self.full_scale_v
            peak = float(np.max(np.abs(v))) if v.size else 0.0
            if peak > 1.0:
                raise InputError(
                    f"wav display: peak {peak * self.full_scale_v:.3g} V exceeds full scale "
                    f"{self.full_scale_v:g} V; lower volts_per_um"
                )
            return v.astype(np.float32), 0
        cpu = self.counts_per_um if self.counts_per_um is not None else 1 / um_per_count
        c = np.rint(y_um * cpu)
        peak = float(np.max(np.abs(c))) if c.size else 0.0
        if self.counts_per_um is None:
            # the table's own counts: band-limited reconstruction may overshoot the
            # samples' peak slightly between them; clip and say how often
            clipped = int(np.count_nonzero(np.abs(c) > 32767))
            c = np.clip(c, -32767, 32767)
        elif peak > 32767:
            raise InputError(
                f"wav display: peak {peak:.0f} counts exceeds int16; lower counts_per_um"
            )
        return c.astype(np.int16), clipped

    def _need_open(self) -> None:
        if self._state == "closed":
            raise DeviceError("wav display is not open")

    def _calibration(self, table: DisplayTable | SignalTable | None = None) -> dict:
        if self.volts_per_um is not None:
            return {
                "unit": "V",
                "volts_per_um": self.volts_per_um,
                "full_scale_v": self.full_scale_v,
                "format": "float32",
            }
        cpu = self.counts_per_um
        if cpu is None and table is not None:
            cpu = 1 / table.um_per_count
        return {"unit": "counts", "counts_per_um": cpu, "format": "int16"}
