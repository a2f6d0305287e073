"""Roughness and spectra of a height profile: Ra, Rq (ISO 4287) and the spectral centroid."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures.model import Texture
from experiment.errors import InputError

__all__ = ["roughness_ra", "roughness_rq", "spectral_centroid_per_mm"]


def roughness_ra(values: NDArray[np.floating]) -> float:
    """Arithmetic mean roughness Ra = mean |z - mean(z)| (ISO 4287), in the unit of ``values``."""
    v = np.asarray(values, dtype=np.float64)
    return float(np.mean(np.abs(v - v.mean())))


def roughness_rq(values: NDArray[np.floating]) -> float:
    """Root-mean-square roughness Rq = sqrt(mean (z - mean(z))^2) (ISO 4287)."""
    from experiment.codec.dct import root_sum_squares

    v = np.asarray(values, dtype=np.float64)
    # without underflow or overflow: Rq of a profile at 1e-300 um is not 0 (nor inf at 1e300)
    return root_sum_squares(v - v.mean(), v.size) if v.size else float("nan")


def spectral_centroid_per_mm(texture: Texture) -> float:
    """Power-weighted mean spatial frequency sum(nu_k C_k^2) / sum(C_k^2), k >= 1, in 1/mm.

    Uses the orthonormal DCT-II of :mod:`experiment.codec.dct`, where component k has spatial
    frequency k / (2 N dx). Multiply by the hand velocity (mm/s) for Hz.
    """
    from experiment.codec.dct import TINY, dct, spatial_frequency_per_mm

    if texture.kind != "profile":
        raise InputError(f"texture {texture.name!r}: the spatial centroid needs a profile")
    c = dct(texture.values)[1:]
    with np.errstate(over="ignore", under="ignore"):
        power = c * c
        total = float(power.sum())
    peak = float(np.max(np.abs(c))) if c.size else 0.0
    if not (TINY <= total < np.inf) and 0.0 < peak < np.inf:
        c = c / peak  # the same ratio, without underflow or overflow (1e-300, 1e300 um)
        power = c * c
        total = float(power.sum())
    if total == 0.0:
        raise InputError(f"texture {texture.name!r}: a constant profile has no centroid")
    nu = spatial_frequency_per_mm(np.arange(1, texture.n), texture.n, texture.dx)
    return float((nu * power).sum() / total)
