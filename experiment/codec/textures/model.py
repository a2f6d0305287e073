"""The :class:`Texture` data model: a 1-D signal with explicit units, and the loaders' limits.

A *profile* holds heights in micrometres sampled every ``dx_um`` micrometres along the stroke
(X); a *time signal* holds samples of a vibration recorded at ``rate_hz`` (its unit is stated
in ``unit``). Every other module of :mod:`experiment.codec.textures` builds on this one.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from experiment.errors import InputError

Kind = Literal["profile", "time"]

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_LINE_BYTES",
    "MAX_SAMPLES",
    "SPACING_TOLERANCE",
    "UNIT_RE",
    "Kind",
    "Texture",
    "is_real",
]


@dataclass(frozen=True)
class Texture:
    """A texture signal with explicit units.

    Parameters
    ----------
    values : ndarray of float64
        Heights in ``unit`` (``"um"`` for profiles).
    kind : {"profile", "time"}
        ``"profile"``: samples along X every ``dx_um``; ``"time"``: samples at ``rate_hz``.
    dx_um : float or None
        Sampling interval in micrometres (profiles).
    rate_hz : float or None
        Sampling rate in Hz (time signals).
    name : str
        Short name (``"wood"``, a file stem ...).
    source : str
        Where it came from: a path, or ``"synthetic:wood:seed=0"``.
    unit : str
        Unit of ``values``: always ``"um"`` for height profiles; for time signals ``"um"``,
        ``"m/s"``, ``"m/s2"``, ``"g"`` or ``"arb"`` (unknown; see
        :mod:`experiment.codec.units`), or another spelling, which threshold methods refuse.
    """

    values: NDArray[np.float64]
    kind: Kind = "profile"
    dx_um: float | None = None
    rate_hz: float | None = None
    name: str = "texture"
    source: str = ""
    unit: str = "um"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        v = np.asarray(self.values)
        if v.ndim != 1:
            raise InputError(f"texture {self.name!r}: expected a 1-D signal, got shape {v.shape}")
        if v.size == 0:
            raise InputError(f"texture {self.name!r}: no samples")
        if not np.issubdtype(v.dtype, np.number) or np.iscomplexobj(v):
            raise InputError(f"texture {self.name!r}: samples must be real numbers")
        v = v.astype(np.float64, copy=False)
        # every sample is finite exactly when the extremes are (NaN propagates through min and
        # max): two reductions and no N-element mask, on the decoder's hot path too
        if not (math.isfinite(v.min()) and math.isfinite(v.max())):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError(
                f"texture {self.name!r}: sample {bad} is {float(v[bad])!r}; NaN and Inf are not allowed"
            )
        object.__setattr__(self, "values", v)
        if not isinstance(self.unit, str) or not UNIT_RE.match(self.unit):
            raise InputError(f"texture {self.name!r}: unit {self.unit!r} is not valid")
        if self.kind == "profile":
            if self.dx_um is None or not np.isfinite(self.dx_um) or self.dx_um <= 0:
                raise InputError(
                    f"texture {self.name!r}: a profile needs a positive sampling interval dx_um"
                )
            if self.unit != "um":
                raise InputError(
                    f"texture {self.name!r}: a profile holds heights in um, not {self.unit!r}"
                )
        elif self.kind == "time":
            if self.rate_hz is None or not np.isfinite(self.rate_hz) or self.rate_hz <= 0:
                raise InputError(f"texture {self.name!r}: a time signal needs a positive rate_hz")
        else:
            raise InputError(f"texture {self.name!r}: unknown kind {self.kind!r}")

    @classmethod
    def _checked_elsewhere(
        cls,
        values: NDArray[np.float64],
        kind: Kind,
        dx_um: float | None,
        rate_hz: float | None,
        name: str,
        source: str,
        unit: str,
    ) -> Texture:
        """A texture whose fields the caller has already checked (the decoder: a float64
        1-D array known to be finite, and the checked header's kind, spacing and unit),
        built without :meth:`__post_init__`'s passes over the samples."""
        obj = object.__new__(cls)
        for key, value in (
            ("values", values),
            ("kind", kind),
            ("dx_um", dx_um),
            ("rate_hz", rate_hz),
            ("name", name),
            ("source", source),
            ("unit", unit),
            ("meta", {}),
        ):
            object.__setattr__(obj, key, value)
        return obj

    @property
    def n(self) -> int:
        """Number of samples N."""
        return int(self.values.size)

    @property
    def dx(self) -> float:
        """Sampling interval ``dx_um`` of a profile (um); a time signal has none.

        Raises
        ------
        InputError
            For a time signal.
        """
        if self.dx_um is None:
            raise InputError(f"texture {self.name!r} is a time signal: it has no sampling interval")
        return self.dx_um

    @property
    def fs(self) -> float:
        """Sampling rate ``rate_hz`` of a time signal (Hz); a profile has none.

        Raises
        ------
        InputError
            For a profile.
        """
        if self.rate_hz is None:
            raise InputError(f"texture {self.name!r} is a profile: it has no sampling rate")
        return self.rate_hz

    @property
    def length_um(self) -> float | None:
        """Length N dx of a profile in micrometres (None for time signals)."""
        return None if self.dx_um is None else self.n * self.dx_um

    @property
    def duration_s(self) -> float | None:
        """Duration N / fs of a time signal in seconds (None for profiles)."""
        return None if self.rate_hz is None else self.n / self.rate_hz


#: Largest number of samples any loader accepts (16.8 M; 2**24 float64 = 128 MiB).
MAX_SAMPLES = 2**24
#: Largest file any loader opens (256 MiB); checked with ``stat`` before reading.
MAX_FILE_BYTES = 256 * 2**20
#: Longest line a text loader accepts, in bytes (a number is ~25; a provenance line names a
#: path). Checked before parsing: one line of a million digits made v1 allocate 540 times the
#: file's size.
MAX_LINE_BYTES = 8192
#: Tolerance of the uniform-spacing check of an x (or t) column, relative to the interval.
SPACING_TOLERANCE = 0.01
#: What a unit may be spelled with (letters, digits, ``_.^/-``).
UNIT_RE = re.compile(r"^[A-Za-z0-9_.^/-]+$")


def is_real(value: object) -> bool:
    """True for a real number (int, float or a numpy scalar of either), never for a bool."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
