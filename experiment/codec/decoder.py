"""The decoder side of the codec: a ``.vtc`` file back to its spectrum and its signal.

:func:`decode` inverts the pipeline of :mod:`experiment.codec.pipeline` bit for bit: the
container (:mod:`experiment.codec.bitstream`), the entropy stage
(:func:`experiment.codec.entropy.read_indices`), the dequantization and the fill levels
(:func:`spectrum_of`), then the inverse DCT zero-padded to N, times the perceptual
quantizer's envelope gain where there is one (:func:`synthesize`).

:func:`render` decodes straight to another resolution, the display's: the in-band spectrum
goes through an inverse DCT of the output's N_out points (band-limited resampling,
:func:`experiment.codec.dct.resample`), so neither the N-point inverse DCT nor a second
forward DCT of the decoded profile runs. ``vibrotex decompress`` still writes the full N.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import fft as _sfft

from experiment.codec import dct as dctmod
from experiment.codec import geometric
from experiment.codec import perceptual as pq
from experiment.codec.bitstream import MAX_EXPANSION, Header, check_expansion, unpack_all
from experiment.codec.detrend import Trend, restore_trend
from experiment.codec.entropy import read_indices
from experiment.codec.streams import (
    check_section_sizes,
    dequantize_checked,
    fill_value,
    read_zeromap,
)
from experiment.codec.textures import Texture
from experiment.errors import CodecError

__all__ = [
    "Decoded",
    "Rendered",
    "decode",
    "decode_parts",
    "decoded_from_parts",
    "decoded_many",
    "decode_spectrum",
    "header_trend",
    "render",
    "render_at",
    "spectrum_of",
    "synthesize",
]


@dataclass(frozen=True)
class Decoded:
    """Result of :func:`decode`."""

    texture: Texture
    spectrum: NDArray[np.float64]
    header: Header
    side: pq.Side | None = None


def spectrum_of(
    header: Header,
    mask: NDArray[np.bool_] | NDArray[np.int64] | None,
    stored: NDArray[np.float64],
    selector: NDArray[np.bool_] | None,
) -> NDArray[np.float64]:
    """The K in-band components: the stored values at the listed positions (a mask, or
    positions; None: all K), the fill level(s) elsewhere. A mask is scattered through its
    positions (``np.flatnonzero``): NumPy's boolean scatter into a scattered mask costs
    several times that and an integer scatter together."""
    if mask is None:
        return stored
    pos = np.flatnonzero(mask) if mask.dtype == np.bool_ else mask
    spectrum = np.full(header.k, fill_value(header))
    spectrum[pos] = stored
    if header.fill2:
        assert selector is not None
        unlisted = np.ones(header.k, dtype=bool)
        unlisted[pos] = False
        second = float(dequantize_checked(np.array([header.fill2 - 1]), header)[0])
        spectrum[np.flatnonzero(unlisted)[selector]] = second
    return spectrum


def decode_parts(
    data: bytes, *, max_expansion: float | None = MAX_EXPANSION
) -> tuple[Header, NDArray[np.float64], pq.Side | None]:
    """Header, the K in-band spectral components and the perceptual side information.

    Nothing is allocated from a count before the count is bounded (issue 10): N by
    ``max_expansion`` samples per byte of the file
    (:func:`~experiment.codec.bitstream.check_expansion`; None lifts it, for files this
    process has just encoded), K and M by the sizes of the sections that code them
    (:func:`~experiment.codec.streams.check_section_sizes`).
    """
    header, zbuf, sbuf, side_buf = unpack_all(data)
    check_expansion(header, len(data), max_expansion)
    if header.quantizer == "perceptual":
        return _decode_perceptual(header, zbuf, sbuf, side_buf)
    check_section_sizes(header, len(zbuf), len(sbuf))
    k, m = header.k, header.m
    if header.quantizer == "raw":
        pos = read_zeromap(header.zeromap, zbuf, k, m)
        if len(sbuf) != 8 * m:
            raise CodecError(f"raw spectrum section of {len(sbuf)} bytes for M={m} components")
        values = np.frombuffer(sbuf, "<f8").astype(np.float64)
        if not np.all(np.isfinite(values)):
            raise CodecError("raw spectrum holds NaN or Inf")
        return header, spectrum_of(header, pos, values, None), None
    pos, idx, selector = read_indices(header, zbuf, sbuf)
    values = dequantize_checked(idx, header)
    return header, spectrum_of(header, pos, values, selector), None


def _decode_perceptual(
    header: Header, zbuf: memoryview, sbuf: memoryview, side_buf: memoryview
) -> tuple[Header, NDArray[np.float64], pq.Side]:
    """The perceptual quantizer's spectrum: its side section first (version 4 says K_c, the
    components the zero map and the symbols cover; the rest of the K are 0)."""
    k = header.k
    side = pq.Side.from_bytes(side_buf, header.n, k, header.version)
    kc = k if side.coded is None else side.coded
    if header.m > kc or (header.zeromap == "none" and header.m != kc):
        raise CodecError(f"header stores M={header.m} components of the K_c={kc} coded")
    coded = header if kc == k else replace(header, k=kc)
    check_section_sizes(coded, len(zbuf), len(sbuf))
    if header.entropy == "geometric":  # every one of the K_c indices, in one stream
        pos, idx, selector = None, geometric.decode(sbuf, header.levels, kc), None
    else:
        pos, idx, selector = read_indices(coded, zbuf, sbuf)
    steps = header.step * pq.multipliers(side.steps, kc, side.energy)
    values = pq.dequantize(pq.unzigzag(idx), steps if pos is None else steps[pos])
    spectrum = np.zeros(k)
    spectrum[:kc] = spectrum_of(coded, pos, values, selector)
    spectrum[0] = header.base
    if not np.all(np.isfinite(spectrum)):
        raise CodecError("perceptual quantizer parameters give non-finite values")
    return header, spectrum, side


def decode_spectrum(
    data: bytes, *, max_expansion: float | None = MAX_EXPANSION
) -> tuple[Header, NDArray[np.float64]]:
    """Decode a ``.vtc`` file to its header and its K in-band spectral components."""
    header, spectrum, _ = decode_parts(data, max_expansion=max_expansion)
    return header, spectrum


def synthesize(
    spectrum: NDArray[np.float64], n: int, side: pq.Side | None = None
) -> NDArray[np.float64]:
    """The N-sample signal of an in-band spectrum: inverse DCT zero-padded to N, times the
    perceptual quantizer's envelope gain where there is one."""
    if spectrum.size == n:  # the full band: nothing to pad, the transform's own output
        values = _sfft.idct(np.asarray(spectrum, dtype=np.float64), type=2, norm="ortho")
    else:
        # zero-padded to N in the buffer that the inverse transform then overwrites: one
        # N-sample array instead of two (fresh memory costs page faults)
        values = np.zeros(n)
        values[: spectrum.size] = spectrum
        values = _sfft.idct(values, type=2, norm="ortho", overwrite_x=True)
    if side is not None and side.has_envelope:
        values *= pq.gain(side.gains, side.block, n)
    return values


def _bounded(header: Header, spectrum: NDArray[np.float64], side: pq.Side | None) -> bool:
    """True when no decoded sample can overflow, so that the N samples need no check.

    The orthonormal inverse DCT gives |x_i| <= sqrt(2/N) sum_k |C_k| <= sqrt(2/N) K max |C_k|
    (every basis vector is at most sqrt(2/N) in magnitude); the perceptual envelope multiplies by at most
    2^(max(e_j, 0) / 8), and the trend adds at most |offset| + |slope| N / 2. Decided from
    the K components when K is small against N (else the two reductions over the N
    samples cost no more); 1e290 leaves the transform's intermediate sums room.
    """
    n, k = header.n, spectrum.size
    if 4 * k > n:
        return False
    gain = 1.0
    if side is not None and side.has_envelope:
        gain = 2.0 ** (max(int(side.gains.max()), 0) / 8.0)
    top = max(float(spectrum.max()), -float(spectrum.min())) if k else 0.0
    bound = math.sqrt(2.0 / n) * k * top * gain  # Python floats: an overflow is inf, no warning
    bound += abs(header.offset) + abs(header.slope) * n
    return bound < 1e290


def header_trend(header: Header) -> Trend:
    """The removed part a header records (none for version 1 and 2 files)."""
    return Trend(header.detrend, header.offset, header.slope)


def decode(
    data: bytes, *, source: str | None = None, max_expansion: float | None = MAX_EXPANSION
) -> Decoded:
    """Decode a ``.vtc`` file to the texture it represents (inverse DCT, zero-padded to N,
    plus the removed mean or trend of the header, :mod:`experiment.codec.detrend`).

    Parameters
    ----------
    data : bytes
        The file.
    source : str, optional
        Where it came from (kept in the texture).
    max_expansion : float or None
        Most output samples per byte of ``data`` (default
        :data:`~experiment.codec.bitstream.MAX_EXPANSION`); None for a file this process has
        just encoded. Peak memory is then bounded by the input: about 40 bytes per output
        sample plus the file itself.

    Raises
    ------
    CodecError
        One-line reason when the file is corrupt, truncated or implausible.
    """
    header, spectrum, side = decode_parts(data, max_expansion=max_expansion)
    return decoded_from_parts(header, spectrum, side, source=source)


def decoded_from_parts(
    header: Header,
    spectrum: NDArray[np.float64],
    side: pq.Side | None,
    *,
    source: str | None = None,
) -> Decoded:
    """The :class:`Decoded` texture of a file's parts (:func:`decode_parts`): the inverse DCT
    zero-padded to N, times the perceptual envelope, plus the header's removed trend.

    :func:`decode` is ``decoded_from_parts(*decode_parts(data))``. A file this process has
    just encoded needs no parsing: :class:`~experiment.codec.pipeline.Encoded` holds the
    same header, spectrum and side information (``tests/test_decoder_parts.py`` checks
    that they are the decoder's, bit for bit).

    Raises
    ------
    CodecError
        When the decoded signal overflows float64.
    """
    return _finish(header, spectrum, side, synthesize(spectrum, header.n, side), source)


def decoded_many(
    parts: Sequence[tuple[Header, NDArray[np.float64], pq.Side | None]],
) -> list[Decoded]:
    """:func:`decoded_from_parts` of each file's parts, the inverse DCTs of equally long
    signals in one call.

    SciPy's transform of a stack of rows runs several rows at once in vector registers, each
    by the operations of the one-row transform: the samples are those of
    :func:`decoded_from_parts`, bit for bit (``tests/test_decoder_parts.py`` compares them),
    in less time than a call a file. Memory: the stack, 8 N bytes a file (the caller bounds
    how many it passes at once).
    """
    out: list[Decoded | None] = [None] * len(parts)
    by_length: dict[int, list[int]] = {}
    for i, (header, _, _) in enumerate(parts):
        by_length.setdefault(header.n, []).append(i)
    for n, rows in by_length.items():
        if len(rows) == 1:
            out[rows[0]] = decoded_from_parts(*parts[rows[0]])
            continue
        stack = np.zeros((len(rows), n))
        for j, i in enumerate(rows):
            spectrum = parts[i][1]
            stack[j, : spectrum.size] = spectrum
        stack = _sfft.idct(stack, type=2, norm="ortho", axis=-1, overwrite_x=True)
        for j, i in enumerate(rows):
            header, spectrum, side = parts[i]
            values = stack[j]
            if side is not None and side.has_envelope:
                values *= pq.gain(side.gains, side.block, n)
            out[i] = _finish(header, spectrum, side, values, None)
    return [d for d in out if d is not None]


def _finish(
    header: Header,
    spectrum: NDArray[np.float64],
    side: pq.Side | None,
    values: NDArray[np.float64],
    source: str | None,
) -> Decoded:
    """The :class:`Decoded` of a file's synthesised AC signal ``values`` (:func:`synthesize`;
    changed in place): the header's trend added back, the samples checked."""
    if _bounded(header, spectrum, side):  # nothing can overflow: no checks, no warnings
        values = restore_trend(values, header_trend(header), overwrite=True, checked=True)
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            values = restore_trend(values, header_trend(header), overwrite=True)
        if not (np.isfinite(values.min()) and np.isfinite(values.max())):
            raise CodecError("the decoded signal overflows float64 (implausible spectrum)")
    profile = header.kind == "profile"
    texture = Texture._checked_elsewhere(
        values,
        "profile" if profile else "time",
        header.spacing if profile else None,
        None if profile else header.spacing,
        "decoded",
        source or "",
        header.unit,
    )
    return Decoded(texture=texture, spectrum=spectrum, header=header, side=side)


@dataclass(frozen=True)
class Rendered:
    """Result of :func:`render`: N_out samples on the output grid, and the file's header."""

    values: NDArray[np.float64]
    header: Header


def render_at(
    header: Header,
    spectrum: NDArray[np.float64],
    side: pq.Side | None,
    n_out: int,
    *,
    keep: int | None = None,
) -> NDArray[np.float64]:
    """The signal of a decoded spectrum at N_out cell centres, t_m = (m + 1/2) N / N_out - 1/2.

    ``resample(C, N, N_out)`` = IDCT_{N_out}(C_0..C_{N_out - 1} sqrt(N_out / N)): exact for
    the components below the new grid's Nyquist limit, the others dropped (anti-aliasing by
    truncation in the DCT domain); with ``keep``, only C_0..C_{keep - 1} (a display table's
    band, finer than its grid's limit). The perceptual envelope g is evaluated at t_m and
    multiplied in after resampling; g varies over tens of milliseconds, so the spectrum it
    adds above the new limit (which exact resampling of g u would drop) is negligible.
    The header's removed trend (:mod:`experiment.codec.detrend`) is added back at t_m:
    (t_m - (N-1)/2) slope + offset, the line itself (not its band-limited resampling).
    """
    n = header.n
    trend = header_trend(header)
    if n_out == n and (keep is None or keep >= min(n, spectrum.size)):
        return restore_trend(synthesize(spectrum, n, side), trend)
    values = dctmod.resample(spectrum, n, n_out, keep=keep)
    if side is not None and side.has_envelope:
        values *= pq.gain_at(side.gains, side.block, _cell_centres(n, n_out))
    if trend.kind != "none":
        with np.errstate(over="ignore", invalid="ignore"):
            if trend.slope == 0.0 and trend.offset != 0.0:
                values += trend.offset  # (t - c) 0 + offset is the offset: no line to evaluate
            else:
                t = _cell_centres(n, n_out)
                values = values + ((t - (n - 1) / 2.0) * trend.slope + trend.offset)
        if not np.all(np.isfinite(values)):
            raise CodecError("the signal with its removed trend overflows float64")
    return values


def _cell_centres(n: int, n_out: int) -> NDArray[np.float64]:
    """t_m = (m + 1/2) N / N_out - 1/2: the N_out cell centres in the N samples' index."""
    return (np.arange(n_out, dtype=np.float64) + 0.5) * (n / n_out) - 0.5


def render(data: bytes, n_out: int) -> Rendered:
    """Decode a ``.vtc`` file straight to ``n_out`` samples (see :func:`render_at`)."""
    header, spectrum, side = decode_parts(data, max_expansion=None)  # n_out bounds the output
    if not 1 <= n_out <= header.n:
        raise CodecError(f"cannot render {header.n} samples to {n_out}")
    return Rendered(render_at(header, spectrum, side, int(n_out)), header)
