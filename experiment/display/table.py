"""Stimulus tables for a position-rendering display: what vibrotex uploads to the device.

The display of Okamoto & Yamada (IEEE ToH 6(1), 2013, Sec. 4.1) is a voice-coil vibrator on a
linear guide refreshed at 3.0 kHz: at every refresh the device reads the hand position x and
outputs the profile height h(x). The device renders from a table of int16 heights on a uniform
grid of spacing ``dx_um``; this module decides that spacing, resamples the texture onto it
with anti-aliasing, and scales it to int16.

Resolution
----------
A spatial component of u cycles/mm is felt at f = v u Hz when the hand moves at v mm/s.

* Perceptual band. The skin (and the codec, see ``CodecParams.skin_limit_hz``) is limited to
  ``band_hz``; the band can never exceed the display's temporal Nyquist limit ``refresh/2``.
  Let ``f_b = min(band_hz, refresh_hz / 2)``. At the slowest scene velocity v_min the
  highest spatial frequency that still matters is ``u_max = f_b / v_min`` cycles/mm, so the
  band-limited profile needs ``2 f_b / v_min`` samples per mm (Nyquist), i.e.

      dx_N = v_min / (2 f_b).

  The table keeps the components up to u_max (inclusive, as the codec's band limit counts
  them) and no others.
* Interpolation. The device interpolates the table linearly at the hand position. Linear
  interpolation of a grid of spacing dx is a convolution with a triangle of half-width dx:
  a component of u cycles/mm comes out with the gain ``sinc^2(u dx)`` (sinc(z) =
  sin(pi z) / (pi z)) and with images at ``m / dx +- u`` (m >= 1) of gain
  ``sinc^2(m - u dx)``. On the Nyquist grid (u_max dx = 1/2) the band edge would lose
  7.8 dB, and 500 Hz of a 1 kHz band 1.8 dB with an image of 9 %. So the table is
  :data:`OVERSAMPLING` times finer than the Nyquist grid, dx = dx_N / 4: the band edge
  loses at most 0.45 dB (sinc^2(1/8) = 0.950), 500 Hz 0.11 dB, and every image is below
  2 % of its component (sinc^2(7/8) = 0.019). The WAV sink refines its tables further
  (8-fold) before the same interpolation.
* Refresh. Between two refreshes the hand moves at most ``v_max / refresh`` mm. At v_max,
  components above ``refresh / (2 v_max)`` cycles/mm alias in time; the codec drops them
  already (``CodecParams.refresh_hz``), and ``make_table(..., alias_free=True)`` drops them
  here too (then ``u_max = min(f_b / v_min, refresh / (2 v_max))``). The table records
  ``alias_free_up_to_mm_s = refresh / (2 u_max)``: the speed up to which every kept component
  is rendered without temporal aliasing.
* A source coarser than the table is interpolated band-limited (its DCT zero-padded): the
  table then holds no more than the source, but the device's interpolation keeps it.

The resampling is band-limited DCT resampling (:func:`experiment.codec.dct.resample`): components
above the new grid's Nyquist limit are dropped before the grid changes, which is exact
anti-aliasing for what remains; on the finer grid the components above u_max are dropped as
well. With the paper's 10 mm at 0.5 um (20,000 samples, 40,000 bytes as int16), v in
[10, 200] mm/s and a 1 kHz band, dx_N = 5 um and dx = 1.25 um: 8,000 samples, 16,000 bytes;
at the paper's 50 mm/s, dx = 6.25 um: 1,600 samples, 3,200 bytes.

Playback geometry
-----------------
Sample m sits at the cell centre x_m = (m + 1/2) dx, as in the DCT-II. The DCT's implied
extension is even at both ends, so the device plays the table *mirrored*: positions are
folded into the period 2 L (L = N dx) and the second half is the table reversed. The
rendered profile is then continuous everywhere, and the material is endless, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec import dct as _dct
from experiment.codec.textures import Texture
from experiment.display.payload import Int16Payload
from experiment.errors import InputError

#: Version of the table layout and resampling. Bump it whenever a table could change for the
#: same texture and scene; stimulus caches are keyed by it (with the codec version).
TABLE_VERSION = "3"

__all__ = [
    "DisplayTable",
    "make_table",
    "table_from_vtc",
    "table_from_parts",
    "table_resolution_um",
    "sample_mirrored",
    "INT16_MAX",
    "OVERSAMPLING",
    "interpolation_gain",
]

INT16_MAX = 32767
#: Table samples per sample of the band's Nyquist grid (module docstring, "Interpolation"):
#: the device's linear interpolation then loses at most 0.45 dB inside the band.
OVERSAMPLING = 4
#: Largest table vibrotex will build (samples); a device reports its own limit.
MAX_TABLE_SAMPLES = 1 << 20


@dataclass(frozen=True)
class DisplayTable(Int16Payload):
    """An int16 height table on a uniform grid, ready for upload.

    Parameters
    ----------
    heights : ndarray of int16
        Heights in counts; ``heights * um_per_count + offset_um`` are micrometres.
    dx_um : float
        Grid spacing in micrometres (sample m sits at (m + 1/2) dx).
    um_per_count : float
        Micrometres per count.
    offset_um : float
        Mean height removed before scaling (the contactor's rest position carries it).
    name : str
        Texture name.
    meta : dict
        How the table was derived (velocities, band, cut-off, source size ...).
    """

    heights: NDArray[np.int16]
    dx_um: float
    um_per_count: float
    offset_um: float = 0.0
    name: str = "table"
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        h = np.ascontiguousarray(self.heights)
        if h.ndim != 1 or h.size == 0:
            raise InputError(f"table {self.name!r}: heights must be a non-empty 1-D array")
        if h.dtype != np.int16:
            if not np.issubdtype(h.dtype, np.integer) or h.min() < -32768 or h.max() > 32767:
                raise InputError(f"table {self.name!r}: heights must be int16 counts")
            h = h.astype(np.int16)
        object.__setattr__(self, "heights", h)
        for label, value in (("dx_um", self.dx_um), ("um_per_count", self.um_per_count)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"table {self.name!r}: {label} must be positive, got {value!r}")

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.heights.size)

    @property
    def length_um(self) -> float:
        """Length L = N dx covered by the table, in micrometres."""
        return self.n * self.dx_um

    def heights_um(self) -> NDArray[np.float64]:
        """Heights in micrometres."""
        return self.heights.astype(np.float64) * self.um_per_count + self.offset_um

    def sample_um(self, x_um: NDArray[np.floating] | float) -> NDArray[np.float64]:
        """Height in micrometres at positions ``x_um``, as the device renders it."""
        counts = sample_mirrored(self.heights, self.dx_um, np.asarray(x_um, dtype=np.float64))
        return counts * self.um_per_count + self.offset_um


def sample_mirrored(
    heights: NDArray[np.integer] | NDArray[np.floating], dx_um: float, x_um: NDArray[np.floating]
) -> NDArray[np.float64]:
    """Linear interpolation of a table played mirrored with period 2 N dx.

    Sample m sits at (m + 1/2) dx; the table is extended evenly at both ends (the DCT-II's
    implied symmetry), so the result is continuous for every real position.

    Parameters
    ----------
    heights : ndarray
        The N table values (counts or micrometres).
    dx_um : float
        Grid spacing.
    x_um : ndarray
        Positions in micrometres (any real values).

    Returns
    -------
    ndarray of float64
        Interpolated values, in the unit of ``heights``.
    """
    h = np.asarray(heights, dtype=np.float64)
    ext = np.concatenate([h, h[::-1]])
    period = ext.size
    s = np.asarray(x_um, dtype=np.float64) / dx_um - 0.5
    i0 = np.floor(s)
    frac = s - i0
    i0 = np.mod(i0.astype(np.int64), period)
    i1 = i0 + 1
    i1[i1 == period] = 0
    return ext[i0] * (1.0 - frac) + ext[i1] * frac


def table_resolution_um(
    *,
    refresh_hz: float,
    v_min_mm_s: float,
    v_max_mm_s: float,
    band_hz: float,
    alias_free: bool = False,
) -> tuple[float, float]:
    """Nyquist spacing dx_N (um) and highest kept spatial frequency u_max (cycles/mm).

    Notes
    -----
    ``f_b = min(band_hz, refresh_hz / 2)``; ``u_max = f_b / v_min`` (and, with
    ``alias_free``, at most ``refresh_hz / (2 v_max)``); ``dx_N = 1 / (2 u_max)`` mm, i.e.
    ``2 u_max`` samples per mm. The table's own grid is :data:`OVERSAMPLING` times finer
    (:func:`make_table`). See the module docstring for the derivation.
    """
    for label, value in (
        ("refresh_hz", refresh_hz),
        ("v_min_mm_s", v_min_mm_s),
        ("v_max_mm_s", v_max_mm_s),
        ("band_hz", band_hz),
    ):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"display table: {label} must be positive, got {value!r}")
    if v_min_mm_s > v_max_mm_s:
        raise InputError(
            f"display table: v_min_mm_s ({v_min_mm_s}) exceeds v_max_mm_s ({v_max_mm_s})"
        )
    f_b = min(band_hz, refresh_hz / 2.0)
    u_max = f_b / v_min_mm_s
    if alias_free:
        u_max = min(u_max, refresh_hz / (2.0 * v_max_mm_s))
    return 1000.0 / (2.0 * u_max), u_max


def make_table(
    texture: Texture,
    *,
    refresh_hz: float = 3000.0,
    v_min_mm_s: float,
    v_max_mm_s: float,
    band_hz: float = 1000.0,
    alias_free: bool = False,
    um_per_count: float | None = None,
    max_samples: int = MAX_TABLE_SAMPLES,
) -> DisplayTable:
    """Resample a height profile into an int16 display table for the given scene.

    Parameters
    ----------
    texture : Texture
        A height profile (``kind="profile"``, heights in um).
    refresh_hz : float
        Display refresh rate (3.0 kHz in Okamoto & Yamada 2013).
    v_min_mm_s, v_max_mm_s : float
        Range of hand velocities the scene allows.
    band_hz : float
        Perceptual band kept at the slowest velocity (1 kHz: vibrotactile sensitivity ends
        near there; Verrillo 1966).
    alias_free : bool
        Also drop components that alias at v_max (above refresh / (2 v_max) cycles/mm).
    um_per_count : float, optional
        Fixed scale; by default the largest excursion from the mean maps to 32767 counts.
    max_samples : int
        Refuse tables larger than this (a device's limit).

    Returns
    -------
    DisplayTable
        ``meta`` records the derivation and the upload size against the source profile.

    Notes
    -----
    The table has N_out = 4 round(L / max(texture.dx, dx_N)) samples (:data:`OVERSAMPLING`;
    at most ``max_samples``), with dx_N = 1000 / (2 u_max) from :func:`table_resolution_um`,
    its grid stretched slightly so that N_out dx = L exactly. It keeps the K components up to
    u_max, k <= 2 L u_max, that the source has. Heights are
    ``resample(dct(h), N, N_out, keep=K)`` (band-limited; a coarse source's DCT zero-padded),
    mean removed, scaled and rounded to int16.

    Examples
    --------
    >>> import numpy as np
    >>> from experiment.codec.textures import Texture
    >>> tex = Texture(np.sin(np.arange(20000) * 0.01), dx_um=0.5)
    >>> t = make_table(tex, v_min_mm_s=10, v_max_mm_s=200)
    >>> t.n, t.dx_um, t.nbytes
    (8000, 1.25, 16000)
    """
    if texture.kind != "profile" or texture.dx_um is None:
        raise InputError(
            f"texture {texture.name!r}: a display table needs a height profile (kind='profile')"
        )
    scene = _Scene(refresh_hz, v_min_mm_s, v_max_mm_s, band_hz, alias_free)
    grid = scene.grid(texture.n, texture.dx_um, texture.name, max_samples)
    if grid.n_out == texture.n and grid.keep == texture.n:
        values = texture.values.astype(np.float64)
    else:
        values = _dct.resample(_dct.dct(texture.values), texture.n, grid.n_out, keep=grid.keep)
    src = (texture.source, texture.n, texture.dx_um)
    return _finish(values, grid, um_per_count, texture.name, scene, *src)


def table_from_vtc(
    data: bytes,
    *,
    refresh_hz: float = 3000.0,
    v_min_mm_s: float,
    v_max_mm_s: float,
    band_hz: float = 1000.0,
    alias_free: bool = False,
    um_per_count: float | None = None,
    max_samples: int = MAX_TABLE_SAMPLES,
    name: str = "table",
    source: str = "",
) -> DisplayTable:
    """The display table of a ``.vtc`` profile, rendered straight from its spectrum.

    The same table as ``make_table(decode(data).texture, ...)`` (the same grid, scale and
    rounding), but the decoder goes from the in-band spectrum to the table's N_out samples
    with one inverse DCT of N_out points (:func:`experiment.codec.decoder.render_at`): no
    N-point inverse DCT, and no forward DCT of the decoded profile. The two agree to
    round-off (a count where a value sits on a rounding boundary).
    """
    from experiment.codec.decoder import decode_parts

    header, spectrum, side = decode_parts(data)
    return table_from_parts(
        header,
        spectrum,
        side,
        refresh_hz=refresh_hz,
        v_min_mm_s=v_min_mm_s,
        v_max_mm_s=v_max_mm_s,
        band_hz=band_hz,
        alias_free=alias_free,
        um_per_count=um_per_count,
        max_samples=max_samples,
        name=name,
        source=source,
    )


def table_from_parts(
    header: Any,
    spectrum: NDArray[np.float64],
    side: Any,
    *,
    refresh_hz: float = 3000.0,
    v_min_mm_s: float,
    v_max_mm_s: float,
    band_hz: float = 1000.0,
    alias_free: bool = False,
    um_per_count: float | None = None,
    max_samples: int = MAX_TABLE_SAMPLES,
    name: str = "table",
    source: str = "",
) -> DisplayTable:
    """:func:`table_from_vtc` of a file already decoded to its parts
    (:func:`experiment.codec.decoder.decode_parts`: header, in-band spectrum, side
    information), for a caller that decodes the profile as well and parses the file once."""
    from experiment.codec.decoder import render_at

    if header.kind != "profile":
        raise InputError(f"{name!r}: a display table needs a height profile, not a time signal")
    scene = _Scene(refresh_hz, v_min_mm_s, v_max_mm_s, band_hz, alias_free)
    grid = scene.grid(header.n, header.spacing, name, max_samples)
    values = render_at(header, spectrum, side, grid.n_out, keep=grid.keep)
    return _finish(values, grid, um_per_count, name, scene, source, header.n, header.spacing)


@dataclass(frozen=True)
class _Scene:
    """The scene a table is made for (see :func:`make_table`)."""

    refresh_hz: float
    v_min_mm_s: float
    v_max_mm_s: float
    band_hz: float
    alias_free: bool

    def grid(self, n_src: int, dx_src: float, name: str, max_samples: int) -> _Grid:
        """The table grid of a source of N samples at ``dx_src`` in this scene."""
        dx_nyquist, u_max = table_resolution_um(
            refresh_hz=self.refresh_hz,
            v_min_mm_s=self.v_min_mm_s,
            v_max_mm_s=self.v_max_mm_s,
            band_hz=self.band_hz,
            alias_free=self.alias_free,
        )
        return _grid(n_src, dx_src, dx_nyquist, u_max, name, max_samples)


@dataclass(frozen=True)
class _Grid:
    """A table's grid: ``keep`` leading DCT components (those up to u_max: the Nyquist
    grid's size) rendered at ``n_out`` samples of spacing ``dx`` (um)."""

    u_max: float
    keep: int
    n_out: int
    dx: float


def interpolation_gain(u_per_mm: float, dx_um: float) -> float:
    """Gain of the device's linear interpolation for a component of ``u_per_mm`` cycles/mm
    on a grid of ``dx_um``: ``sinc^2(u dx)``, the Fourier transform of the triangle kernel
    (module docstring, "Interpolation")."""
    z = u_per_mm * dx_um / 1000.0
    return 1.0 if z == 0.0 else (math.sin(math.pi * z) / (math.pi * z)) ** 2


def _finish(
    values: NDArray[np.float64],
    grid: _Grid,
    um_per_count: float | None,
    name: str,
    scene: _Scene,
    source: str,
    n_src: int,
    dx_src: float,
) -> DisplayTable:
    """Scale to int16 and record how the table was derived."""
    counts, scale, offset = _to_counts(values, um_per_count, name)
    n_out, dx, u_max = values.size, grid.dx, grid.u_max
    length_mm = n_src * dx_src / 1000.0
    u_top = min(u_max, (grid.keep - 1) / (2.0 * length_mm))  # the highest component it holds
    raw_bytes = 2 * n_src
    meta = {
        "source": source,
        "source_samples": n_src,
        "source_dx_um": dx_src,
        "raw_bytes": raw_bytes,
        "table_bytes": 2 * n_out,
        "size_ratio": (2 * n_out) / raw_bytes,
        "refresh_hz": scene.refresh_hz,
        "v_min_mm_s": scene.v_min_mm_s,
        "v_max_mm_s": scene.v_max_mm_s,
        "band_hz": scene.band_hz,
        "alias_free": scene.alias_free,
        "u_max_per_mm": u_max,
        "alias_free_up_to_mm_s": scene.refresh_hz / (2.0 * u_top),
        "band_components": grid.keep,
        "interpolation_loss_db": -20.0 * math.log10(interpolation_gain(u_top, dx)),
        "max_step_per_refresh_um": 1000.0 * scene.v_max_mm_s / scene.refresh_hz,
    }
    return DisplayTable(
        heights=counts, dx_um=dx, um_per_count=scale, offset_um=offset, name=name, meta=meta
    )


def _grid(
    n_src: int, dx_src: float, dx_nyquist: float, u_max: float, name: str, max_samples: int
) -> _Grid:
    """The table: N_out = :data:`OVERSAMPLING` round(L / dx_N) samples (a coarse source is
    interpolated band-limited; at most ``max_samples``) of spacing L / N_out, holding the
    components k = 0 .. floor(2 L u_max) (those up to u_max inclusive, as the codec's band
    limit counts them) that the source has."""
    length = n_src * dx_src
    n_nyquist = max(2, int(round(length / max(dx_nyquist, dx_src))))
    # finer than a coarse source too (band-limited: the DCT zero-padded), so that the
    # device's interpolation keeps the band; within the largest table allowed
    n_out = max(n_nyquist, min(OVERSAMPLING * n_nyquist, max_samples))
    top = 2.0 * u_max * length / 1000.0  # the index of the component at u_max
    keep = min(n_out, n_src, math.floor(top * (1 + 1e-12)) + 1) if math.isfinite(top) else n_src
    if n_out > max_samples:
        raise InputError(
            f"texture {name!r}: the table would need {n_out} samples, more than the "
            f"limit of {max_samples}; raise v_min_mm_s or lower band_hz"
        )
    return _Grid(u_max, keep, n_out, length / n_out)


def _to_counts(
    values: NDArray[np.float64], um_per_count: float | None, name: str
) -> tuple[NDArray[np.int16], float, float]:
    """Heights (um) as int16 counts: the mean removed, scaled so that the largest excursion
    is 32767 counts (or by a fixed ``um_per_count``). Returns counts, um/count, offset (um)."""
    offset = float(values.mean())
    centred = values - offset
    peak = float(np.max(np.abs(centred)))
    if um_per_count is None:
        scale = peak / INT16_MAX if peak > 0 else 1e-6
    else:
        if not (math.isfinite(um_per_count) and um_per_count > 0):
            raise InputError(f"display table: um_per_count must be positive, got {um_per_count!r}")
        scale = float(um_per_count)
        if peak / scale > INT16_MAX + 0.5:
            raise InputError(
                f"texture {name!r}: peak {peak:.4g} um exceeds int16 at "
                f"{scale:.4g} um/count; use a larger um_per_count"
            )
    # np.clip(np.rint(centred / scale), -32768, 32767), in place in the fresh ``centred``
    levels = np.divide(centred, scale, out=centred)
    np.rint(levels, out=levels)
    np.maximum(levels, -32768.0, out=levels)
    np.minimum(levels, float(INT16_MAX), out=levels)
    return levels.astype(np.int16), scale, offset
