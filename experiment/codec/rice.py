"""Golomb-Rice codes of run lengths: the zero map's compact form for geometric gaps.

A zero map lists the positions of the stored (``runlength``) or zeroed (``zeroruns``)
components by the gaps g between them (:mod:`experiment.codec.streams`). Where the marks are
scattered at random with probability p, the gaps are geometric and the Rice code with
parameter r ~ log2(ln 2 / p) spends within about 3 % of the binary entropy H(p) a position
(Golomb, "Run-length encodings", IEEE Trans. Inf. Theory 12(3), 1966; Gallager & van Voorhis,
IEEE Trans. Inf. Theory 21(2), 1975), where a Huffman code of the gaps pays a table entry per
distinct gap (on the real recording's log L6 stream: 381 bytes against H(p) = 179).

Layout (after the zero map's form byte 2): r (u8, 0..30); the unary parts, for each gap
``g >> r`` one bits then a zero, most significant bit first, zero-padded to a byte; then the
remainders ``g & (2^r - 1)``, r bits each, zero-padded to a byte. The two parts are kept
apart so that both directions are a few array operations, with no loop over the gaps.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "MAX_RICE_PARAMETER",
    "read_rice_block",
    "rice_block",
    "rice_parameter",
    "rice_size",
    "run_lengths",
]

#: Largest parameter r written or read.
MAX_RICE_PARAMETER = 30
#: Zero bits in each byte value (the unary parts' terminators).
_ZEROS = np.array([8 - bin(b).count("1") for b in range(256)], dtype=np.int32)


def run_lengths(marked: NDArray[np.int64]) -> NDArray[np.int64]:
    """Run lengths before each of the increasing positions ``marked`` (the gaps a zero map
    codes): ``np.diff(marked, prepend=-1) - 1``, in two array operations (``np.diff`` with
    ``prepend`` concatenates and broadcasts)."""
    gaps = np.empty_like(marked)
    gaps[0] = marked[0]
    np.subtract(marked[1:], marked[:-1], out=gaps[1:])
    gaps[1:] -= 1
    return gaps


def rice_size(gaps: NDArray[np.int64], r: int) -> int:
    """Exact bytes of :func:`rice_block` of ``gaps`` with parameter ``r`` (its r byte
    included): ``1 + ceil((sum(g >> r) + n) / 8) + ceil(n r / 8)``."""
    n = int(gaps.size)
    return _rice_bytes(int(np.sum(gaps >> r)), n, r)


def _rice_bytes(quotients: int, n: int, r: int) -> int:
    """Bytes of a Rice block of n gaps whose quotients g >> r sum to ``quotients``: the r
    byte, the unary parts (a terminator each) and the remainders, each padded to a byte."""
    return 1 + (quotients + n + 7) // 8 + (n * r + 7) // 8


def rice_parameter(
    gaps: NDArray[np.int64], hist: NDArray[np.int64] | None = None
) -> tuple[int, int]:
    """The parameter r (and its size in bytes) of the smallest Rice code of ``gaps``, among
    the three around the geometric optimum r* = floor(log2(ln 2 x mean gap)) (Gallager &
    van Voorhis 1975).

    ``hist``: ``np.bincount(gaps)``, when the caller has it. The sums then come from the
    histogram, sum(g >> r) = sum_v hist[v] (v >> r) over the distinct values v, in exact
    integer arithmetic: the same sizes as :func:`rice_size`, in a pass over the histogram
    instead of the gaps (the mean too: its sum is exact either way, then divided by n).
    """
    n = int(gaps.size)
    if hist is None:
        mean = float(np.mean(gaps)) if n else 0.0
    else:
        values = np.arange(hist.size, dtype=np.int64)
        mean = float(np.dot(hist, values)) / n if n else 0.0
    centre = int(math.floor(math.log2(math.log(2.0) * mean))) if mean > 1.0 else 0
    best: tuple[int, int] | None = None
    for r in range(max(0, centre - 1), min(MAX_RICE_PARAMETER, centre + 1) + 1):
        if hist is None:
            size = rice_size(gaps, r)
        else:
            size = _rice_bytes(int(np.dot(hist, values >> r)), n, r)
        if best is None or size < best[1]:
            best = (r, size)
    assert best is not None
    return best


def rice_block(gaps: NDArray[np.int64], r: int) -> bytes:
    """The Rice code of the non-negative ``gaps`` with parameter ``r`` (module docstring)."""
    if not 0 <= r <= MAX_RICE_PARAMETER:
        raise CodecError(f"Rice parameter {r} out of 0..{MAX_RICE_PARAMETER}")
    g = np.asarray(gaps, dtype=np.int64)
    q = g >> r
    unary = np.ones(int(q.sum()) + g.size, dtype=np.uint8)
    unary[np.cumsum(q + 1) - 1] = 0  # each gap's terminating zero
    out = bytes([r]) + np.packbits(unary).tobytes()
    if r:
        shifts = np.arange(r - 1, -1, -1, dtype=np.int64)
        bits = ((g & ((1 << r) - 1))[:, None] >> shifts) & 1
        out += np.packbits(bits.astype(np.uint8).ravel()).tobytes()
    return out


def read_rice_block(buf: memoryview | bytes, count: int, limit: int) -> NDArray[np.int64]:
    """The ``count`` gaps of a :func:`rice_block`; each must be below ``limit`` (K, the
    positions a zero map can mark). Refuses a truncated, over-long or non-canonical block
    (padding bits set) with a one-line :class:`CodecError`; memory is bounded by the block's
    size (about 5 bytes a byte) and ``count``."""
    data = np.frombuffer(buf, dtype=np.uint8)
    if data.size < 1:
        raise CodecError("Rice zero map without its parameter")
    r = int(data[0])
    if r > MAX_RICE_PARAMETER:
        raise CodecError(f"Rice parameter {r} out of 0..{MAX_RICE_PARAMETER}")
    body = data[1:]
    if count <= 0:
        raise CodecError("Rice zero map with nothing to mark")
    seen = np.cumsum(_ZEROS[body], dtype=np.int64)
    if seen.size == 0 or seen[-1] < count:
        raise CodecError(f"Rice zero map truncated: fewer than {count} run lengths")
    ubytes = int(np.searchsorted(seen, count)) + 1
    bits = np.unpackbits(body[:ubytes])
    zeros = np.flatnonzero(bits == 0)
    last = int(zeros[count - 1])
    if bits[last + 1 :].any() or ubytes != (last + 1 + 7) // 8:
        raise CodecError("Rice zero map: padding bits set after the run lengths")
    q = run_lengths(zeros[:count])  # the unary parts: the ones before each terminator
    rbytes = (count * r + 7) // 8
    if body.size != ubytes + rbytes:
        raise CodecError(
            f"Rice zero map of {body.size} bytes, its run lengths need {ubytes + rbytes}"
        )
    g = q
    if r:
        rbits = np.unpackbits(body[ubytes:])
        if rbits[count * r :].any():
            raise CodecError("Rice zero map: padding bits set after the remainders")
        rows = rbits[: count * r].reshape(count, r)
        rem = rows[:, 0].astype(np.int64)  # most significant bit first, as written
        for j in range(1, r):
            rem <<= 1
            rem |= rows[:, j]
        if np.any(q >= (limit >> r) + 1):
            raise CodecError("Rice zero map: a run length past K")
        g = (q << r) | rem
    if np.any(g >= limit):
        raise CodecError("Rice zero map: a run length past K")
    return g
