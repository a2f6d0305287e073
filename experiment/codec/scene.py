"""The scene of an encoding: which components the display renders and the skin feels.

Split from :mod:`experiment.codec.pipeline` (steps 2-4 of its pipeline): the band limit K,
the detection threshold T(f_k) of each in-band component in the scene of the parameters
(in the texture's unit, :mod:`experiment.codec.units`), the supra-threshold mask of the
truncation (Okamoto & Yamada 2013, Sec. 3.4), and the log quantizer's range R.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from experiment.codec import dct as dctmod
from experiment.codec import units
from experiment.codec.textures import Texture
from experiment.codec.threshold import CURVE_NAMES, ThresholdCurve, amplitude_db, load_curve

if TYPE_CHECKING:  # pragma: no cover - types only (pipeline imports this module)
    from experiment.codec.pipeline import CodecParams

#: Dynamic range (dB below each sign's maximum) of the log quantizer without a threshold curve.
DEFAULT_LOG_RANGE_DB = 60.0

__all__ = [
    "DEFAULT_LOG_RANGE_DB",
    "band_limit",
    "curve_coverage_note",
    "log_range_db",
    "scene_threshold_db",
    "supra_threshold",
    "threshold_db",
]


def band_limit(texture: Texture, params: CodecParams) -> int:
    """Number K of leading components that the display can render and the skin can feel.

    Component k is felt at f_k = v k / (2 N dx) (profiles) or k fs / (2N) (time signals).
    The display renders f <= refresh/2 at the fastest velocity v_max; the skin feels
    f <= skin limit at the slowest velocity v_min. K counts k = 0..k_max.
    """
    n = texture.n
    if params.skin_limit_hz is None:
        return n
    nyquist = params.refresh_hz / 2.0
    if texture.kind == "profile":
        v_min, v_max = params.velocities
        per_hz = 2.0 * n * texture.dx * 1e-3  # k per (Hz / (mm/s))
        k_lim = min(nyquist * per_hz / v_max, params.skin_limit_hz * per_hz / v_min)
    else:
        k_lim = min(nyquist, params.skin_limit_hz) * 2.0 * n / texture.fs
    k_max = math.floor(k_lim * (1 + 1e-12))
    return int(min(n, k_max + 1))


def curve_coverage_note(texture: Texture, params: CodecParams) -> str | None:
    """One line when the band reaches above the last knot of the threshold curve that the
    method uses (threshold truncation, the perceptual quantizer), else None.

    Beyond its end rows a curve is held constant (:meth:`ThresholdCurve.at`), while skin
    thresholds rise by about 9 dB per octave above some 250 Hz (Verrillo 1966): a measured
    curve that stops at 500 Hz then sets the thresholds of the band's top components too low,
    and the truncation keeps components there that the skin may not feel.
    """
    if not (params.method.startswith("threshold") or params.method == "perceptual"):
        return None
    k = band_limit(texture, params)
    if k < 2:
        return None
    curve = load_curve(params.curve)
    top = float(_frequencies(texture, np.array([k - 1]), params.velocities[1])[0])
    top = min(top, params.refresh_hz / 2.0)  # no display renders above its Nyquist limit
    last = float(curve.frequency_hz[-1])
    if top <= last * (1 + 1e-9):
        return None
    return (
        f"the curve {curve.name} ends at {last:g} Hz but the band reaches {top:.4g} Hz: above "
        f"{last:g} Hz its last threshold ({curve.threshold_db[-1]:.1f} dB) is held, where the "
        "skin's threshold rises (about 9 dB per octave); measure the curve up to the band edge"
    )


def _frequencies(texture: Texture, k: NDArray[np.int64], v: float) -> NDArray[np.float64]:
    if texture.kind == "time":
        return dctmod.time_signal_frequency_hz(k, texture.n, texture.fs)
    return dctmod.temporal_frequency_hz(k, texture.n, texture.dx, v)


def threshold_db(texture: Texture, k: int, params: CodecParams, curve: ThresholdCurve) -> NDArray:
    """Detection threshold of components 0..k-1 in the scene of ``params``, in dB re 1 unit
    of the texture (dB re 1 um for profiles).

    With a velocity range, the lowest threshold over the frequencies the component takes as
    the velocity sweeps [v_min, v_max] (keep it if it is felt at any speed). A time signal's
    threshold is the displacement curve moved into its unit (:mod:`experiment.codec.units`);
    a signal without a physical unit raises :class:`CodecError` naming ``--unit``.
    """
    ks = np.arange(k)
    v_min, v_max = params.velocities
    if texture.kind == "time":
        units.check_physical(texture.unit)
        f = _frequencies(texture, ks, v_min)
        return units.threshold_in_unit_db(curve.at(f), texture.unit, f)
    if v_min == v_max:
        return curve.at(_frequencies(texture, ks, params.velocity_mm_s))
    return curve.min_over_band(_frequencies(texture, ks, v_min), _frequencies(texture, ks, v_max))


def scene_threshold_db(texture: Texture, k: int, params: CodecParams) -> NDArray[np.float64]:
    """:func:`threshold_db` with the curve of ``params``, remembered per scene (read-only).

    Encoding the same kind of texture in the same scene again (a protocol's levels, the
    rate control's search) looks the curve up once. A curve file enters the key by path,
    size and modification time, so an edited file is read again.
    """
    spacing = texture.dx_um if texture.kind == "profile" else texture.rate_hz
    curve_key: tuple = (params.curve,)
    if params.curve not in CURVE_NAMES:
        try:
            st = os.stat(params.curve)
            curve_key = (params.curve, st.st_size, st.st_mtime_ns)
        except OSError:
            pass  # load_curve gives the one-line error
    key = (
        texture.kind,
        texture.unit,
        texture.n,
        spacing,
        k,
        params.velocity_mm_s,
        params.velocities,
        curve_key,
    )
    thr = _THRESHOLDS.get(key)
    if thr is None:
        thr = threshold_db(texture, k, params, load_curve(params.curve))
        thr.flags.writeable = False
        if len(_THRESHOLDS) >= _THRESHOLDS_MAX:
            _THRESHOLDS.pop(next(iter(_THRESHOLDS)))  # the oldest
        _THRESHOLDS[key] = thr
    return thr


_THRESHOLDS: dict[tuple, NDArray[np.float64]] = {}
_THRESHOLDS_MAX = 64


def supra_threshold(
    c: NDArray[np.float64], n: int, thr_db: NDArray[np.float64], shift_db: float = 0.0
) -> NDArray[np.bool_]:
    """Mask of components with 20 log10(peak amplitude / 1 um) >= T(f_k) + b0."""
    return amplitude_db(dctmod.peak_amplitude(c, n)) >= thr_db + shift_db


def log_range_db(
    c: NDArray[np.float64],
    mask: NDArray[np.bool_],
    n: int,
    params: CodecParams,
    shifted_threshold_db: NDArray[np.float64] | None,
) -> float:
    """R, the dynamic range of the log quantizer's levels below each sign's maximum (dB).

    ``params.log_range_db`` when given. Otherwise, with a threshold curve (``threshold+log``),
    from the largest stored peak amplitude down to the lowest shifted threshold T(f_k) + b0
    of the band (k >= 1), so that no component the truncation kept falls below the floor;
    without one, :data:`DEFAULT_LOG_RANGE_DB`.
    """
    if params.log_range_db is not None:
        return float(params.log_range_db)
    if shifted_threshold_db is None or shifted_threshold_db.size < 2 or not mask.any():
        return DEFAULT_LOG_RANGE_DB
    top = float(amplitude_db(dctmod.peak_amplitude(c, n)[mask]).max())
    lowest = float(np.min(shifted_threshold_db[1:]))
    return max(0.0, top - lowest) if math.isfinite(top - lowest) else DEFAULT_LOG_RANGE_DB
