"""A two-parameter model per band for the perceptual quantizer's short index streams.

On a short texture over the full band the perceptual quantizer leaves a few hundred indices
(:mod:`experiment.codec.perceptual`, K_c of them). A histogram per band then costs more
than it saves, and a zero map costs its positions. This coder sends one byte a half-octave
band instead, and codes every one of the K_c indices q_k, zeros included, in one stream:

Model
    In band b (:func:`experiment.codec.perceptual.band_edges` of K_c) the magnitude m = |q|
    is 0 with probability P_0 = (2 z_b + 1) / 32 and otherwise geometric,
    P(m) = (1 - P_0) (1 - rho) rho^(m-1) / Z for m = 1..A (A = floor(L / 2) for the zig-zag
    alphabet of L letters; Z makes the tail sum to 1), rho ~ (2 r_b + 1) / 32: the
    Laplace-like spread of DCT coefficients around zero that a dead-zone quantizer leaves.
    z_b and r_b are 4-bit codes, fitted by the encoder (the pair of least cost for the band's
    histogram). The weights are integers, w_0 = (2 z + 1) G and w_m = (31 - 2 z) g_m, with
    g_1 = 2^20, g_(m+1) = floor(g_m (2 r + 1) / 32) (at least 1) and G = sum g_m: no
    floating-point rounding, so encoder and decoder build the same model on every machine.
    The sign of a non-zero q_k follows as a raw bit.
Coder
    rANS (``constriction``'s ``AnsCoder``, as :mod:`experiment.codec.rans`), one categorical
    model a band, the whole stream in one block.

Block layout::

    B bytes        (z_b << 4) | r_b of the B bands
    varint W       number of 32-bit payload words
    W x u32        the ANS stack (little-endian)
    S bytes        the signs of the non-zero indices in order, one bit each (1 = negative),
                   most significant first, padded with 0 to a byte

Streams of more than :data:`MAX_SYMBOLS` indices, or with magnitudes above
:data:`MAX_MAGNITUDE`, are left to the other coders (banded rANS comes within a few bytes of
H0 on long streams).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from experiment.codec.entropy import Coded, code_indices, size_floor
from experiment.codec.perceptual import band_edges, band_widths
from experiment.codec.rans import read_varints, varints
from experiment.errors import CodecError

__all__ = ["MAX_MAGNITUDE", "MAX_SYMBOLS", "choose", "code", "decode", "encode", "weights"]

#: Longest stream, and largest magnitude, this coder takes.
MAX_SYMBOLS = 4096
MAX_MAGNITUDE = 1024
_CODES = 16


@lru_cache(maxsize=4096)
def _weights(z: int, r: int, top: int) -> tuple[float, ...]:
    g, tail = 1 << 20, []
    for _ in range(top):
        tail.append(g)
        g = max(1, (g * (2 * r + 1)) >> 5)
    total = sum(tail)
    return ((2 * z + 1) * total, *((31 - 2 * z) * t for t in tail))


def weights(z: int, r: int, top: int) -> NDArray[np.float64]:
    """The integer weights of magnitudes 0..top for the codes (z, r), as float64 (exact:
    every weight is below 2^53)."""
    return np.array(_weights(z, r, top), dtype=np.float64)


def _fit(m: NDArray[np.int64], edges: NDArray[np.int64], top: int) -> NDArray[np.int64]:
    """Per band, the code (z << 4) | r of least cost -sum h_m log2 P(m) for the band's
    histogram h of the magnitudes ``m`` (the first such code where several tie).

    Only the magnitudes that occur enter the sums: a few dozen of the top + 1 letters at a
    fine Weber fraction, where the product over all of them (bands x (top + 1) x 256) cost
    as much as the texture's DCT."""
    nb = edges.size - 1
    band = np.repeat(np.arange(nb), band_widths(int(edges[-1])))
    hist = np.bincount(band * (top + 1) + m, minlength=nb * (top + 1)).reshape(nb, top + 1)
    used = np.flatnonzero(hist.any(axis=0))
    return np.argmin(hist[:, used].astype(np.float64) @ _log_table(top)[used], axis=1)


@lru_cache(maxsize=64)
def _log_table(top: int) -> NDArray[np.float64]:
    """-log2 P(m | code): row m = 0..top, column code = (z << 4) | r (read-only)."""
    rows = [weights(c >> 4, c & 15, top) for c in range(_CODES * _CODES)]
    w = np.array(rows)
    table = np.ascontiguousarray((-np.log2(w / w.sum(axis=1, keepdims=True))).T)
    table.setflags(write=False)
    return table


@lru_cache(maxsize=4096)
def _model(code: int, top: int):
    """The categorical model of a band code (built once: models are immutable)."""
    model_mod, _ = _constriction()
    return model_mod.Categorical(weights(code >> 4, code & 15, top), perfect=False)


def _constriction():
    import constriction

    return constriction.stream.model, constriction.stream.stack


def encode(z: NDArray[np.int64], levels: int) -> bytes:
    """The block of the zig-zag indices ``z`` (0..levels-1)."""
    top = levels // 2
    if z.size > MAX_SYMBOLS or top > MAX_MAGNITUDE:
        raise CodecError(f"geometric coder: {z.size} symbols of {levels} letters is too many")
    m = (z + 1) >> 1
    edges = band_edges(z.size)
    codes = _fit(m, edges, top).tolist()
    _, stack = _constriction()
    coder = stack.AnsCoder()
    m32 = m.astype(np.int32)
    for b in range(len(codes) - 1, -1, -1):  # a stack: the last band in is the first out
        coder.encode_reverse(m32[edges[b] : edges[b + 1]], _model(codes[b], top))
    words = coder.get_compressed()
    signs = np.packbits((z[m > 0] & 1).astype(np.uint8)).tobytes()
    return b"".join(
        [bytes(codes), varints(np.array([words.size])), words.astype("<u4").tobytes(), signs]
    )


def decode(buf: memoryview | bytes, levels: int, count: int) -> NDArray[np.int64]:
    """The ``count`` zig-zag indices of a block written by :func:`encode`, checked."""
    top = levels // 2
    if not 1 <= count <= MAX_SYMBOLS or not 1 <= top <= MAX_MAGNITUDE:
        raise CodecError(f"geometric-coded stream of {count} symbols of {levels} letters")
    view = memoryview(buf)
    edges = band_edges(count)
    nb = edges.size - 1
    if len(view) < nb + 1:
        raise CodecError("truncated geometric-coded block")
    codes = bytes(view[:nb])
    (count_words,), off = read_varints(view, nb, 1)
    nwords = int(count_words)  # a Python int: a hostile 9-byte count must not overflow int64
    if off + 4 * nwords > len(view):
        raise CodecError(f"geometric-coded payload of {nwords} words overruns its section")
    words = np.frombuffer(view, "<u4", count=nwords, offset=off).astype(np.uint32)
    off += 4 * nwords
    _, stack = _constriction()
    coder = stack.AnsCoder(words)
    m = np.empty(count, np.int64)
    try:
        for b in range(nb):
            m[edges[b] : edges[b + 1]] = coder.decode(
                _model(codes[b], top), int(edges[b + 1] - edges[b])
            )
    except (ValueError, RuntimeError) as exc:
        raise CodecError(f"corrupt geometric-coded payload ({exc})") from None
    if not coder.is_empty():
        raise CodecError("geometric-coded payload holds more than the header's symbols")
    nonzero = np.flatnonzero(m)
    if len(view) - off != (nonzero.size + 7) // 8:
        raise CodecError("geometric-coded sign bits do not fill the block")
    bits = np.unpackbits(np.frombuffer(view, np.uint8, offset=off))
    if bits[nonzero.size :].any():
        raise CodecError("geometric-coded sign bits set past the last non-zero index")
    z = 2 * m
    z[nonzero] -= bits[: nonzero.size].astype(np.int64)
    if z.size and int(z.max()) >= levels:
        raise CodecError(f"geometric-coded index outside {levels} letters")
    return z


def choose(
    z: NDArray[np.int64], levels: int, coded: Coded, coder: str, block: bytes | None = None
) -> Coded:
    """``coded`` (the entropy stage's best) or this coder's block of all of ``z``, whichever
    is smaller; only when the coder is chosen by size (``auto``) and the stream fits.
    ``block`` is ``encode(z, levels)`` when the caller has it."""
    if coder != "auto" or not _fits(z, levels):
        return coded
    block = encode(z, levels) if block is None else block
    if len(block) >= coded.nbytes:
        return coded
    return Coded("geometric", "none", b"", block, np.ones(z.size, dtype=bool), z)


def _fits(z: NDArray[np.int64], levels: int) -> bool:
    return 1 <= z.size <= MAX_SYMBOLS and levels // 2 <= MAX_MAGNITUDE


def code(z: NDArray[np.int64], levels: int, coder: str) -> Coded:
    """The entropy stage of the perceptual indices ``z`` (every position listed, the dead
    zone's 0 the zero level): :func:`choose` of
    :func:`~experiment.codec.entropy.code_indices` and this coder, the same choice, but the
    other coders are not run when this block is already below any size they could reach
    (:func:`~experiment.codec.entropy.size_floor`: their tables alone often are)."""
    block = None
    if coder == "auto" and _fits(z, levels):
        block = encode(z, levels)
        if len(block) < size_floor(z, levels, zero_level=0):
            return Coded("geometric", "none", b"", block, np.ones(z.size, dtype=bool), z)
    coded = code_indices(z, np.ones(z.size, dtype=bool), levels, coder, zero_level=0)
    return choose(z, levels, coded, coder, block)
