"""Psychometric functions of a displacement amplitude, on a dB scale.

A sinusoid of peak displacement A (um) has the level x = 20 log10(A / 1 um) dB re 1 um, the
unit of vibrotex's threshold curves (:mod:`experiment.codec.threshold`). The probability of a
"correct" (two-interval forced choice) or "yes" (yes/no) answer at level x is

    psi(x) = g + (1 - g - l) F(z),    z = beta ln(A / alpha) = beta (ln 10 / 20) (x - t)

with the threshold t = 20 log10(alpha / 1 um), the slope beta, the guess rate g (0.5 in
2IFC, the false-alarm rate in yes/no) and the lapse rate l. Two shapes F:

* ``weibull``: F(z) = 1 - exp(-e^z), i.e. F = 1 - exp(-(A/alpha)^beta), the Weibull function
  in amplitude (REFERENCES.md, "Measuring thresholds"; Wichmann & Hill 2001). At the
  threshold F = 1 - 1/e: in 2IFC with l = 0, 81.6 % correct.
* ``logistic``: F(z) = 1 / (1 + e^-z), the log-logistic function; at the threshold F = 1/2.

The threshold of a fitted function is its parameter t (alpha), whatever percentage correct
that means for its shape; :func:`inverse` gives the level of any other probability in closed
form. A zero amplitude (a catch trial) has x = -inf and psi = g.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit

from experiment.errors import InputError

__all__ = [
    "FAMILIES",
    "DB_TO_NEPER",
    "Psychometric",
    "psi",
    "inverse",
    "level_db",
    "amplitude_um",
]

#: Shapes of the psychometric function.
FAMILIES = ("weibull", "logistic")
#: ln(10) / 20: a level difference in dB times this is the natural log of the amplitude ratio.
DB_TO_NEPER = math.log(10.0) / 20.0


def level_db(amplitude: ArrayLike) -> NDArray[np.float64]:
    """20 log10(A / 1 um); a zero amplitude gives -inf."""
    a = np.asarray(amplitude, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(a)


def amplitude_um(level: ArrayLike) -> NDArray[np.float64]:
    """The amplitude (um) of a level in dB re 1 um: 10^(x / 20)."""
    return np.power(10.0, np.asarray(level, dtype=np.float64) / 20.0)


def _shape(z: NDArray[np.float64], family: str) -> NDArray[np.float64]:
    if family == "weibull":
        with np.errstate(over="ignore"):
            return -np.expm1(-np.exp(z))
    if family == "logistic":
        return expit(z)
    raise InputError(f"psychometric family must be one of {', '.join(FAMILIES)}, got {family!r}")


def psi(
    x_db: ArrayLike,
    threshold_db: ArrayLike,
    slope: ArrayLike,
    guess: ArrayLike = 0.5,
    lapse: ArrayLike = 0.0,
    family: str = "weibull",
) -> NDArray[np.float64]:
    """Probability of a correct (or yes) answer at level ``x_db``; arguments broadcast.

    Parameters
    ----------
    x_db : array_like
        Stimulus level, dB re 1 um (``-inf`` for no stimulus).
    threshold_db : array_like
        Threshold t = 20 log10(alpha), dB re 1 um.
    slope : array_like
        beta (> 0), the Weibull exponent in amplitude.
    guess, lapse : array_like
        g and l, with g + l < 1.
    family : {"weibull", "logistic"}

    Notes
    -----
    psi = g + (1 - g - l) F(beta (ln 10 / 20) (x - t)); see the module docstring.
    """
    x = np.asarray(x_db, dtype=np.float64)
    t = np.asarray(threshold_db, dtype=np.float64)
    b = np.asarray(slope, dtype=np.float64)
    g = np.asarray(guess, dtype=np.float64)
    lam = np.asarray(lapse, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        z = b * DB_TO_NEPER * (x - t)
    z = np.where(np.isneginf(x), -np.inf, z)
    return g + (1.0 - g - lam) * _shape(z, family)


def inverse(
    p: ArrayLike,
    threshold_db: float,
    slope: float,
    guess: float = 0.5,
    lapse: float = 0.0,
    family: str = "weibull",
) -> NDArray[np.float64]:
    """The level x (dB re 1 um) at which :func:`psi` equals ``p``, in closed form.

    Notes
    -----
    With F = (p - g) / (1 - g - l): Weibull z = ln(-ln(1 - F)), logistic z = ln(F / (1 - F)),
    and x = t + z / (beta ln 10 / 20). ``p`` must lie strictly between g and 1 - l.
    """
    pa = np.asarray(p, dtype=np.float64)
    f = (pa - guess) / (1.0 - guess - lapse)
    if np.any((f <= 0) | (f >= 1)):
        raise InputError(f"p must lie strictly between {guess} and {1 - lapse}")
    if family == "weibull":
        z = np.log(-np.log1p(-f))
    elif family == "logistic":
        z = np.log(f / (1.0 - f))
    else:
        raise InputError(f"psychometric family must be one of {', '.join(FAMILIES)}")
    return threshold_db + z / (slope * DB_TO_NEPER)


@dataclass(frozen=True)
class Psychometric:
    """One psychometric function (see the module docstring for the parameters).

    Examples
    --------
    >>> f = Psychometric(threshold_db=-20.0, slope=3.0, guess=0.5, lapse=0.0)
    >>> round(float(f.p(-20.0)), 4)  # 0.5 + 0.5 (1 - 1/e)
    0.8161
    >>> round(float(f.level_at(f.p(-14.0))), 6)
    -14.0
    """

    threshold_db: float
    slope: float = 3.0
    guess: float = 0.5
    lapse: float = 0.0
    family: str = "weibull"

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise InputError(f"psychometric family must be one of {', '.join(FAMILIES)}")
        if not (math.isfinite(self.threshold_db) and self.slope > 0):
            raise InputError("psychometric: threshold must be finite and slope positive")
        if not (0 <= self.guess < 1 and 0 <= self.lapse < 1 and self.guess + self.lapse < 1):
            raise InputError("psychometric: need 0 <= guess, 0 <= lapse, guess + lapse < 1")

    def p(self, x_db: ArrayLike) -> NDArray[np.float64]:
        """Probability of a correct (yes) answer at ``x_db``."""
        return psi(x_db, self.threshold_db, self.slope, self.guess, self.lapse, self.family)

    def level_at(self, p: ArrayLike) -> NDArray[np.float64]:
        """The level at which the probability is ``p`` (closed form, :func:`inverse`)."""
        return inverse(p, self.threshold_db, self.slope, self.guess, self.lapse, self.family)
