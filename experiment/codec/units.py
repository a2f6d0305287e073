"""Units of a texture's samples, and their conversion to the displacement of a threshold curve.

Every texture carries its unit (:attr:`experiment.codec.textures.Texture.unit`):

========= ===================================================================
``um``    displacement in micrometres: every height profile, and displacement time signals
``m/s``   velocity (a laser vibrometer)
``m/s2``  acceleration (an accelerometer, such as the LMT Haptic Texture Database)
``g``     acceleration in standard gravities, g = 9.80665 m/s2 (ISO 80000-3)
``arb``   as recorded, unknown (a bare column of numbers)
========= ===================================================================

Detection-threshold curves are displacements in dB re 1 um peak
(:mod:`experiment.codec.threshold`). For a sinusoid of frequency f, displacement D, velocity
V and acceleration A obey V = 2 pi f D and A = (2 pi f)^2 D, so a component of amplitude a
at f is a displacement of a / (2 pi f) (velocity) or a / (2 pi f)^2 (acceleration), times
10^6 um/m (and g for ``g``). :func:`threshold_in_unit_db` moves the curve into the signal's
unit instead, T_u(f) = T(f) + 20 log10(u(f)), with u(f) the amplitude in the unit of
1 um displacement at f; comparing a with T_u is the same comparison.
A unit without a physical meaning (``arb``, ``full_scale``, anything else) cannot be compared
with a threshold: :func:`check_physical` refuses it with a one-line error naming ``--unit``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "PHYSICAL_UNITS",
    "STANDARD_GRAVITY",
    "TIME_UNITS",
    "check_physical",
    "threshold_in_unit_db",
    "um_to_unit_db",
]

#: Standard gravity in m/s2 (ISO 80000-3; CGPM 1901).
STANDARD_GRAVITY = 9.80665
#: Units a time signal may be declared in (``--unit``); profiles are always ``um``.
TIME_UNITS = ("um", "m/s", "m/s2", "g", "arb")
#: Units with a conversion to displacement: (power of 2 pi f, metres of the unit per um).
PHYSICAL_UNITS: dict[str, tuple[int, float]] = {
    "um": (0, 1.0),
    "m/s": (1, 1e-6),
    "m/s2": (2, 1e-6),
    "g": (2, 1e-6 / STANDARD_GRAVITY),
}


def check_physical(unit: str) -> None:
    """Refuse a unit that cannot be converted to displacement (one line, names ``--unit``)."""
    if unit not in PHYSICAL_UNITS:
        raise CodecError(
            f"threshold methods need the signal's physical unit, but it is {unit!r}; "
            f"give --unit ({', '.join(PHYSICAL_UNITS)})"
        )


def um_to_unit_db(unit: str, f_hz: NDArray[np.floating]) -> NDArray[np.float64]:
    """20 log10 of the amplitude, in ``unit``, of a 1 um displacement sinusoid at ``f_hz``.

    0 dB for ``um``; 20 log10(2 pi f 1e-6) for ``m/s``; 20 log10((2 pi f)^2 1e-6) for
    ``m/s2`` and that minus 20 log10(9.80665) for ``g``. At f = 0 a velocity or acceleration
    carries no displacement: -inf dB (the caller keeps the mean anyway).
    """
    check_physical(unit)
    power, scale = PHYSICAL_UNITS[unit]
    f = np.asarray(f_hz, dtype=np.float64)
    if power == 0:
        return np.zeros(f.shape)
    with np.errstate(divide="ignore"):
        return 20.0 * (power * np.log10(2.0 * math.pi * f) + math.log10(scale))


def threshold_in_unit_db(
    threshold_um_db: NDArray[np.floating], unit: str, f_hz: NDArray[np.floating]
) -> NDArray[np.float64]:
    """A displacement threshold (dB re 1 um) expressed in dB re 1 ``unit`` at ``f_hz``.

    Examples
    --------
    >>> import numpy as np
    >>> round(float(threshold_in_unit_db(np.array([-20.0]), "m/s2", np.array([250.0]))[0]), 2)
    -12.16
    """
    return np.asarray(threshold_um_db, dtype=np.float64) + um_to_unit_db(unit, f_hz)
