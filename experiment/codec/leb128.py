"""LEB128 varints: the small integers of the rANS block and the perceptual side section.

An unsigned LEB128 varint holds 7 bits a byte, least significant group first, the top bit
set on every byte but the last. :func:`varints` writes them (vectorised for long inputs),
:func:`read_varints` reads a run of them with every length checked against the buffer, and
:class:`Reader` reads a block's fields one at a time (:mod:`experiment.codec.rans`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = ["Reader", "read_varints", "varints", "varints_py"]


def varints_py(values: list[int]) -> bytes:
    """LEB128 encoding of a short list of non-negative integers, in plain Python."""
    out = bytearray()
    for v in values:
        while v >= 0x80:
            out.append((v & 0x7F) | 0x80)
            v >>= 7
        out.append(v)
    return bytes(out)


def varints(values: NDArray[np.integer]) -> bytes:
    """LEB128 encoding of non-negative integers (< 2**63), vectorised for long inputs."""
    v = np.asarray(values, dtype=np.int64).ravel()
    if v.size == 0:
        return b""
    if v.size <= 128:
        return varints_py(v.tolist())
    top = int(v.max())
    if top < 0x80:
        return v.astype(np.uint8).tobytes()
    u = v.astype(np.uint64)
    nbytes = np.ones(v.size, np.int64)
    for shift in range(7, top.bit_length(), 7):
        nbytes += u >= (np.uint64(1) << np.uint64(shift))
    ends = np.cumsum(nbytes)
    starts = ends - nbytes
    owner = np.repeat(np.arange(v.size), nbytes)
    pos = np.arange(int(ends[-1])) - starts[owner]
    chunk = (u[owner] >> (7 * pos).astype(np.uint64)) & np.uint64(0x7F)
    cont = (pos < nbytes[owner] - 1).astype(np.uint8) << 7
    return (chunk.astype(np.uint8) | cont).tobytes()


def read_varints(buf: memoryview, offset: int, count: int) -> tuple[NDArray[np.int64], int]:
    """``count`` LEB128 integers at ``offset`` (each at most 9 bytes); the offset after them."""
    if count < 0:
        raise CodecError("negative varint count")
    if count <= 32:
        return _read_varints_py(buf, offset, count)
    window = np.frombuffer(buf, np.uint8, count=min(len(buf) - offset, 9 * count), offset=offset)
    ends = np.flatnonzero(window < 0x80)
    if ends.size < count:
        raise CodecError(f"truncated: {count} varints expected, {ends.size} found")
    ends = ends[:count]
    last = int(ends[-1])
    if ends.size == last + 1:  # every value fits one byte
        return window[:count].astype(np.int64), offset + count
    starts = np.concatenate([[0], ends[:-1] + 1])
    lengths = ends - starts + 1
    if int(lengths.max()) > 9:
        raise CodecError("implausible varint (over 9 bytes)")
    owner = np.repeat(np.arange(count), lengths)
    pos = np.arange(last + 1) - starts[owner]
    parts = (window[: last + 1].astype(np.uint64) & np.uint64(0x7F)) << (7 * pos).astype(np.uint64)
    vals = np.add.reduceat(parts, starts)
    return vals.astype(np.int64), offset + last + 1


def _read_varints_py(buf: memoryview, offset: int, count: int) -> tuple[NDArray[np.int64], int]:
    out = []
    end = len(buf)
    for _ in range(count):
        value = shift = 0
        while True:
            if offset >= end:
                raise CodecError(f"truncated: {count} varints expected")
            byte = buf[offset]
            offset += 1
            value |= (byte & 0x7F) << shift
            if byte < 0x80:
                break
            shift += 7
            if shift > 56:
                raise CodecError("implausible varint (over 9 bytes)")
        out.append(value)
    return np.array(out, dtype=np.int64), offset


class Reader:
    """LEB128 varints and bytes from a buffer, one field at a time (a block's small fields),
    each checked against the buffer's end."""

    __slots__ = ("buf", "off", "end")

    def __init__(self, buf: memoryview, off: int = 0) -> None:
        self.buf, self.off, self.end = buf, off, len(buf)

    def varint(self) -> int:
        buf, off, end = self.buf, self.off, self.end
        value = shift = 0
        while True:
            if off >= end:
                raise CodecError("truncated rANS block")
            byte = buf[off]
            off += 1
            value |= (byte & 0x7F) << shift
            if byte < 0x80:
                self.off = off
                return value
            shift += 7
            if shift > 56:
                raise CodecError("implausible varint (over 9 bytes)")

    def varints(self, count: int) -> list[int]:
        if count > 32:  # a long run (a large alphabet's symbol list or table): vectorised
            values, self.off = read_varints(self.buf, self.off, count)
            return values.tolist()
        buf, off, end = self.buf, self.off, self.end
        out = []
        for _ in range(count):  # the loop of :meth:`varint`, inlined (a table of a few)
            if off >= end:
                raise CodecError("truncated rANS block")
            byte = buf[off]
            off += 1
            if byte < 0x80:
                out.append(byte)
                continue
            value, shift = byte & 0x7F, 7
            while True:
                if off >= end:
                    raise CodecError("truncated rANS block")
                byte = buf[off]
                off += 1
                value |= (byte & 0x7F) << shift
                if byte < 0x80:
                    break
                shift += 7
                if shift > 56:
                    raise CodecError("implausible varint (over 9 bytes)")
            out.append(value)
        self.off = off
        return out

    def byte(self) -> int:
        if self.off >= self.end:
            raise CodecError("truncated rANS block")
        self.off += 1
        return self.buf[self.off - 1]
