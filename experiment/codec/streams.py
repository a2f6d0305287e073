"""The lossless stage of the codec: the symbol stream and the zero map of a ``.vtc`` file.

Writers and their readers, bit for bit inverse (:mod:`experiment.codec.pipeline` calls them):

- **Huffman block** (:func:`huffman_block`): symbol width (u8), the canonical code table
  (:mod:`experiment.codec.huffman`), the bit count (u64) and the code bits.
- **Fixed-length block** (:func:`fixed_block`): the code length b = ceil(log2 L) (u8), then b
  bits an index, most significant first.
- **Zero map** (:func:`zeromap_block`): which of the K in-band components are stored, as the
  smallest of a bitmap (K bits), Huffman- or Rice-coded run lengths of the stored positions
  (``runlength``) or of the zeroed ones (``zeroruns``), or a short list of u32 positions.
- **Fill level** (:func:`level_to_map`): a dominant quantization level leaves the Huffman
  stream, which cannot go below one bit a symbol; the positions the map leaves out take it
  (the header's ``fill``, :func:`fill_value`).

Every reader refuses a section that does not match its header with a one-line
:class:`~experiment.errors.CodecError`.
"""

from __future__ import annotations

import math
import struct
from typing import Any, cast

import numpy as np
from bitarray import bitarray
from numpy.typing import NDArray

from experiment.codec import huffman
from experiment.codec.bitstream import Header
from experiment.codec.huffman import need
from experiment.codec.quantize import QuantParams, dequantize, log_levels
from experiment.codec.rice import read_rice_block, rice_block, rice_parameter, run_lengths
from experiment.errors import CodecError

__all__ = [
    "check_section_sizes",
    "dequantize_checked",
    "fill_value",
    "fixed_block",
    "huffman_block",
    "level_to_map",
    "read_fixed_block",
    "read_huffman_block",
    "read_zeromap",
    "zeromap_block",
    "zeromap_size",
    "zeromap_plan",
    "ZeroMapPlan",
    "ZeroMapMemo",
    "huffman_block_size",
    "huffman_block_lower_bound",
]


def _symbol_width(alphabet: int) -> int:
    """Bytes a symbol takes in a Huffman block's table: 1, 2 or 4."""
    return 1 if alphabet <= 256 else 2 if alphabet <= 65536 else 4


def _huffman_block_bytes(used: int, longest: int, alphabet: int, nbits: float) -> int:
    """Bytes of a Huffman block of ``used`` symbols, codes up to ``longest`` bits and
    ``nbits`` code bits: width (1), the table's lengths count (1 + 4 a length) and symbols,
    the bit count (8), the bits."""
    return 1 + 1 + 4 * longest + _symbol_width(alphabet) * used + 8 + math.ceil(nbits / 8.0)


def huffman_block(symbols: NDArray[np.int64], alphabet: int) -> bytes:
    """Huffman block of ``symbols`` in 0..alphabet-1: width, code table, bit count, bits."""
    width = _symbol_width(alphabet)
    table = huffman.build_table(symbols)
    bits = huffman.encode(symbols, table)
    return b"".join(
        [
            struct.pack("<B", width),
            table.to_bytes(width),
            struct.pack("<Q", len(bits)),
            bits.tobytes(),
        ]
    )


def read_huffman_block(buf: memoryview, alphabet: int, count: int) -> NDArray[np.int64]:
    """The ``count`` symbols of a block written by :func:`huffman_block`, checked."""
    need(buf, 0, 1)
    (width,) = struct.unpack_from("<B", buf, 0)
    if width not in (1, 2, 4):
        raise CodecError(f"implausible Huffman symbol width {width}")
    table, off = huffman.HuffmanTable.from_bytes(buf, 1, width, alphabet)
    need(buf, off, 8)
    (nbits,) = struct.unpack_from("<Q", buf, off)
    off += 8
    nbytes = (nbits + 7) // 8
    if off + nbytes != len(buf):
        raise CodecError(f"Huffman payload of {nbits} bits does not fill its section")
    if count > nbits:
        raise CodecError(f"{count} symbols cannot fit in {nbits} bits")
    if nbits > count * table.max_length:
        raise CodecError(
            f"Huffman payload of {nbits} bits is longer than {count} symbols of at most "
            f"{table.max_length} bits"
        )
    bits = bitarray(endian="big")
    bits.frombytes(bytes(buf[off:]))
    del bits[nbits:]
    return huffman.decode(bits, table, count)


def _fixed_bits(levels: int) -> int:
    """Code length b = ceil(log2 L), at least 1, of a fixed-length index of L levels."""
    return max(1, math.ceil(math.log2(levels)))


def fixed_block(indices: NDArray[np.int64], levels: int) -> bytes:
    """Fixed-length block: b (u8), then b bits an index, most significant first, packed.

    The bits of each index come from its big-endian bytes (one or two for L <= 65536) by
    ``np.unpackbits``, the b low ones kept: no N x b integer array of shifts and masks.
    """
    b = _fixed_bits(levels)
    width = (b + 7) // 8
    if width > 2:
        raise CodecError(f"fixed-length code of {b} bits (at most 16: L <= 65536)")
    raw = indices.astype(">u2" if width == 2 else np.uint8).view(np.uint8).reshape(-1, width)
    bits = np.unpackbits(raw, axis=1)[:, 8 * width - b :]
    return struct.pack("<B", b) + np.packbits(bits).tobytes()


def read_fixed_block(buf: memoryview, levels: int, count: int) -> NDArray[np.int64]:
    """The ``count`` indices of a block written by :func:`fixed_block`, checked.

    Unpacked without a count x b bit matrix: index i starts at bit o = i b, so it lies in
    the 24-bit big-endian window of bytes o // 8 .. o // 8 + 2 (b <= 16), shifted right by
    24 - (o mod 8) - b. Windows are built a block of indices at a time, so the temporary
    memory is bounded whatever the count.
    """
    need(buf, 0, 1)
    (b,) = struct.unpack_from("<B", buf, 0)
    if b != _fixed_bits(levels):
        raise CodecError(f"fixed-length code of {b} bits does not match L={levels}")
    if len(buf) - 1 != (count * b + 7) // 8:
        raise CodecError(
            f"fixed-length section holds {len(buf) - 1} bytes, expected {(count * b + 7) // 8}"
        )
    width = (b + 7) // 8
    if width > 2:
        raise CodecError(f"fixed-length code of {b} bits (at most 16: L <= 65536)")
    raw = np.frombuffer(buf, np.uint8, offset=1)
    idx = np.empty(count, np.int64)
    mask = np.uint32((1 << b) - 1)
    for start in range(0, count, _FIXED_BLOCK):
        o = np.arange(start, min(count, start + _FIXED_BLOCK), dtype=np.int64) * b
        q = o >> 3
        q0 = int(q[0])
        seg = np.zeros(int(q[-1]) - q0 + 3, np.uint32)  # this block's bytes, zero-padded
        part = raw[q0 : q0 + seg.size]
        seg[: part.size] = part
        q -= q0
        window = (seg[q] << 16) | (seg[q + 1] << 8) | seg[q + 2]
        shift = (24 - b - (o & 7)).astype(np.uint32)
        idx[start : start + o.size] = (window >> shift) & mask
    if idx.size and int(idx.max()) >= levels:
        raise CodecError(f"fixed-length index {int(idx.max())} outside 0..{levels - 1}")
    return idx


#: Indices unpacked at a time by :func:`read_fixed_block` (bounds its temporary arrays).
_FIXED_BLOCK = 1 << 16


def zeromap_block(mask: NDArray[np.bool_], plan: tuple | None = None) -> tuple[str, bytes]:
    """Code which of the K components are stored: the smallest of a bitmap (K bits),
    Huffman- or Rice-coded (:mod:`experiment.codec.rice`) run lengths of the stored positions
    (``runlength``, for sparse spectra)
    and of the zeroed positions (``zeroruns``, for nearly full ones), or, for a handful of
    marks, a plain list of u32 positions. ``plan`` (from :func:`zeromap_plan`) is the choice
    already made; only the chosen encoding is built.
    """
    kind, _, form, marked, rice = plan if plan is not None else zeromap_plan(mask)
    if kind == "none":
        return kind, b""
    if kind == "bitmap":
        return kind, np.packbits(mask).tobytes()
    if form == "list":
        return kind, b"\x01" + marked.astype("<u4").tobytes()
    if form == "rice":
        return kind, b"\x02" + rice_block(run_lengths(marked), rice)
    return kind, b"\x00" + huffman_block(run_lengths(marked), mask.size)


#: A zero map's plan (:func:`zeromap_plan`): its kind, exact size in bytes, form ("list",
#: "huffman", "rice" or "" for none and bitmap), the marked positions (None for none and
#: bitmap) and the Rice parameter (-1 unless the form is "rice").
ZeroMapPlan = tuple[str, int, str, NDArray[np.int64] | None, int]


def zeromap_plan(mask: NDArray[np.bool_], marked: NDArray[np.int64] | None = None) -> ZeroMapPlan:
    """The plan of the smallest zero map of ``mask`` (:data:`ZeroMapPlan`); the run lengths'
    Huffman and Rice sizes come from their histogram and sums (:mod:`experiment.codec.rice`),
    so nothing is packed. A run-length code costs at least one bit a run plus its table, so
    it is only sized when that lower bound beats the best so far (for the Huffman form,
    :func:`huffman_block_lower_bound`: its table and the gaps' zeroth-order entropy).
    ``marked``: ``np.flatnonzero(mask)``, when the caller has it."""
    if mask.all():
        return "none", 0, "", None, -1
    k = mask.size
    best: ZeroMapPlan = ("bitmap", (k + 7) // 8, "", None, -1)
    m = int(np.count_nonzero(mask)) if marked is None else int(marked.size)
    for kind, count in (("runlength", m), ("zeroruns", k - m)):
        if count == 0 or (count + 7) // 8 + 1 >= best[1]:
            continue  # even one bit a run cannot beat what we have
        if kind == "zeroruns":
            marks = np.flatnonzero(~mask)
        else:
            marks = np.flatnonzero(mask) if marked is None else marked
        if count <= _POSITION_LIST_MAX and 1 + 4 * count < best[1]:
            best = (kind, 1 + 4 * count, "list", marks, -1)  # no table beats a few u32
            continue
        if (count + 7) // 8 + 2 >= best[1]:
            continue
        gaps = run_lengths(marks)
        hist = np.bincount(gaps)  # at most K + 1 entries: the gaps are below K
        r, size = rice_parameter(gaps, hist)
        if 1 + size < best[1]:
            best = (kind, 1 + size, "rice", marks, r)
        if (count + 7) // 8 + 16 >= best[1]:
            continue
        if 1 + huffman_block_lower_bound(hist, count, k) >= best[1]:
            continue  # its table and the gaps' entropy alone cannot beat the best
        size = 1 + huffman_block_size(hist, k)
        if size < best[1]:
            best = (kind, size, "huffman", marks, -1)
    return best


class ZeroMapMemo:
    """Zero maps already planned and coded, by mask (:func:`zeromap_plan`,
    :func:`zeromap_block`: pure functions of the mask, so a remembered one is the same).

    The stored positions of a method that does not depend on the level (log quantization's
    range, a threshold shift) are the same mask at every level of a protocol;
    :class:`experiment.codec.spectra.TextureSpectra` keeps one memo per texture. Bounded:
    plans and blocks beyond :attr:`max_bytes` are computed and not kept.
    """

    def __init__(self, max_bytes: int = 16 * 2**20) -> None:
        self.max_bytes = max_bytes
        self._plans: dict[bytes, tuple] = {}
        self._blocks: dict[bytes, tuple[str, bytes]] = {}
        self._bytes = 0

    @staticmethod
    def _key(mask: NDArray[np.bool_]) -> bytes:
        return int(mask.size).to_bytes(8, "little") + np.packbits(mask).tobytes()

    def plan(self, mask: NDArray[np.bool_]) -> ZeroMapPlan:
        key = self._key(mask)
        plan = self._plans.get(key)
        if plan is None:
            plan = zeromap_plan(mask)
            marked = plan[3]
            self._keep(self._plans, key, plan, 0 if marked is None else marked.nbytes)
        return plan

    def block(self, mask: NDArray[np.bool_], plan: tuple) -> tuple[str, bytes]:
        key = self._key(mask)
        block = self._blocks.get(key)
        if block is None:
            block = zeromap_block(mask, plan)
            self._keep(self._blocks, key, block, len(block[1]))
        return block

    def _keep(self, memo: dict, key: bytes, value: Any, nbytes: int) -> None:
        nbytes += len(key)
        if self._bytes + nbytes <= self.max_bytes:
            memo[key] = value
            self._bytes += nbytes


def zeromap_size(mask: NDArray[np.bool_]) -> tuple[str, int]:
    """The kind and exact size in bytes of :func:`zeromap_block` of ``mask``."""
    kind, size = zeromap_plan(mask)[:2]
    return kind, size


#: Up to this many marked positions, a run-length zero map is a plain u32 list.
_POSITION_LIST_MAX = 8


def huffman_block_size(counts: NDArray[np.int64], alphabet: int) -> int:
    """Exact size in bytes of :func:`huffman_block` of symbols with histogram ``counts``."""
    freq = [f for f in counts.tolist() if f > 0] if counts.size <= 4096 else counts[counts > 0]
    nbits, longest = huffman.cost_of(freq if isinstance(freq, list) else freq.tolist())
    return _huffman_block_bytes(len(freq), longest, alphabet, nbits)


def huffman_block_lower_bound(
    counts: NDArray[np.int64], n: int, alphabet: int, h0_bits: float | None = None
) -> float:
    """Bytes a :func:`huffman_block` of ``n`` symbols with histogram ``counts`` takes at
    least (:func:`huffman_block_size` is exact; this is cheaper and only decides what need
    not be sized): its table with the longest code at least ceil(log2 A) bits for A used
    symbols, and at least max(n, n H0) code bits, one bit a symbol and Shannon's bound
    (``h0_bits`` = n H0 where the caller has it)."""
    from experiment.codec.rans import entropy_bits

    used = int(np.count_nonzero(counts))
    longest = max(1, (used - 1).bit_length())
    h0 = entropy_bits(counts) if h0_bits is None else h0_bits
    return _huffman_block_bytes(used, longest, alphabet, max(float(n), h0 * (1.0 - 1e-9)))


def read_zeromap(kind: str, buf: memoryview, k: int, m: int) -> NDArray[np.int64] | None:
    """Positions (sorted, < K) of the M stored components; None when all K are stored."""
    if kind == "none":
        if len(buf):
            raise CodecError("zero-map section present but the header says none")
        return None
    if kind == "bitmap":
        if len(buf) != (k + 7) // 8:
            raise CodecError(f"zero bitmap of {len(buf)} bytes for K={k} components")
        bits = np.unpackbits(np.frombuffer(buf, np.uint8))
        if bits[k:].any():
            raise CodecError("zero bitmap has bits set beyond K")
        pos = np.flatnonzero(bits[:k])
    else:
        count = m if kind == "runlength" else k - m
        if count == 0:
            raise CodecError(f"{kind} zero map with nothing to mark")
        need(buf, 0, 1)
        if buf[0] == 1:  # plain list of u32 positions
            if len(buf) != 1 + 4 * count:
                raise CodecError(f"position list of {len(buf) - 1} bytes for {count} positions")
            marked = np.frombuffer(buf, "<u4", offset=1).astype(np.int64)
            if np.any(np.diff(marked) <= 0):
                raise CodecError("zero-map positions are not increasing")
        elif buf[0] == 0:
            marked = np.cumsum(read_huffman_block(buf[1:], k, count) + 1) - 1
        elif buf[0] == 2:  # Rice-coded run lengths
            marked = np.cumsum(read_rice_block(buf[1:], count, k) + 1) - 1
        else:
            raise CodecError(f"unknown zero-map encoding {buf[0]}")
        if marked[-1] >= k:
            raise CodecError("zero-map positions run past K")
        if kind == "runlength":
            pos = marked
        else:
            keep = np.ones(k, dtype=bool)
            keep[marked] = False
            pos = np.flatnonzero(keep)
    if pos.size != m:
        raise CodecError(f"zero map marks {pos.size} components, header says {m}")
    return pos


#: Fewest bits one stored value takes in each symbol coding (the Huffman code spends at
#: least one bit a symbol, a raw value 64); a kind not listed is only checked by its reader.
_MIN_SYMBOL_BITS = {"raw": 64, "huffman": 1}


def check_section_sizes(header: Header, zbytes: int, sbytes: int) -> None:
    """Refuse counts that the two sections are too small to hold, before anything is allocated.

    The counts K and M come from the header; the sections' sizes bound what they can hold:
    a bitmap takes ceil(K / 8) bytes, a run-length map at least one bit a marked position,
    a raw spectrum 8 M bytes, a Huffman stream at least one bit a symbol and a fixed-length
    stream ceil(M b / 8) + 1 bytes. These are lower bounds; the readers check the exact
    layouts; this check only keeps a small file from declaring a large count.
    """
    k, m = header.k, header.m
    if header.zeromap == "bitmap" and zbytes < (k + 7) // 8:
        raise CodecError(f"zero bitmap of {zbytes} bytes for K={k} components")
    if header.zeromap in ("runlength", "zeroruns"):
        marked = m if header.zeromap == "runlength" else k - m
        if marked > 8 * zbytes:
            raise CodecError(f"zero map of {zbytes} bytes cannot mark {marked} positions")
    if m == 0:
        return
    if header.entropy == "fixed":
        need_bytes = 1 + (m * _fixed_bits(max(header.levels, 2)) + 7) // 8
        if sbytes < need_bytes:
            raise CodecError(
                f"fixed-length section holds {sbytes} bytes, expected {need_bytes} for M={m}"
            )
        return
    bits = _MIN_SYMBOL_BITS.get(header.entropy)
    if bits is not None and m * bits > 8 * sbytes:
        raise CodecError(f"symbol section of {sbytes} bytes cannot hold M={m} components")


def _huffman_cost_bits(counts: NDArray[np.int64]) -> float:
    """Estimated Huffman cost in bits of symbols with histogram ``counts``: n max(H, 1),
    H the empirical entropy (Huffman spends at least one bit a symbol and at most H + 1)."""
    n = int(counts.sum())
    if n == 0:
        return 0.0
    p = counts[counts > 0] / n
    return float(n * max(-(p * np.log2(p)).sum(), 1.0))


#: A mid-rise fill level is only considered for at least this many symbols (the full band);
#: below it the saving is at most a few dozen bytes and costs more time than it saves.
_FILL_MIN_SYMBOLS = 1024


def level_to_map(
    idx: NDArray[np.int64], qp: QuantParams, mask: NDArray[np.bool_]
) -> tuple[NDArray[np.int64], NDArray[np.bool_], int]:
    """Move the dominant level out of the Huffman stream into the zero map, when the
    estimated cost (entropy bound of the indices plus the map) is smaller.

    Huffman coding spends at least one bit a symbol, so a spectrum that is mostly one level
    (the exact zero of a mid-tread grid; over the full band, the level nearest zero of the
    paper's mid-rise grid) codes far better as the positions of the other components. The
    positions the map leaves out decode as 0 or, for a non-zero level, as the header's
    ``fill`` level. A non-zero fill needs every other position to be stored (no truncation).

    Returns the remaining indices, the new map and the header's ``fill`` field (0 or level + 1).
    """
    if qp.step == 0.0 or idx.size == 0:
        return idx, mask, 0
    if qp.kind == "paper" and idx.size < _FILL_MIN_SYMBOLS:
        return idx, mask, 0  # at most idx.size bits to win: not worth the histogram
    counts = np.bincount(idx, minlength=qp.levels)
    if qp.kind == "midtread":
        i0 = -round(qp.base / qp.step)
        if not 0 <= i0 < qp.levels:
            return idx, mask, 0
    else:
        i0 = int(np.argmax(counts))
    value = float(dequantize(np.array([i0]), qp)[0])
    fill = 0 if value == 0.0 else i0 + 1
    if fill and (not mask.all() or i0 >= 65535):
        return idx, mask, 0
    nz = int(counts[i0])
    if nz == 0 or (qp.kind == "midtread" and value != 0.0):
        return idx, mask, 0
    k = mask.size
    stored = int(np.count_nonzero(mask))
    marked = max(1, min(stored - nz, k - stored + nz))
    # a zero map costs a bitmap (k bits) or about 2 + log2(k / runs) bits a run, plus a table
    map_bits = min(k, marked * (2.0 + math.log2(k / marked)) + 128)
    rest = counts.copy()
    rest[i0] = 0
    if _huffman_cost_bits(rest) + map_bits >= _huffman_cost_bits(counts):
        return idx, mask, 0
    keep = idx != i0
    if stored == k:
        new_mask = keep
    else:
        new_mask = mask.copy()
        new_mask[np.flatnonzero(mask)[~keep]] = False
    return idx[keep], new_mask, fill


def dequantize_checked(idx: NDArray[np.int64], header: Header) -> NDArray[np.float64]:
    """Dequantize with the header's parameters; refuse values that are not finite.

    Linear grids whose every level is finite by construction (|base| + L |step| < 1e300)
    skip the check; log levels are checked once each, as a table of L values.
    """
    if header.quantizer in ("paper", "midtread"):
        if abs(header.base) + header.levels * abs(header.step) < 1e300:
            # float64: base and step are Python floats (NumPy types the sum as floating[Any])
            return cast("NDArray[np.float64]", header.base + idx * header.step)
    qp = QuantParams(
        header.quantizer,
        header.levels,
        header.base,
        header.step,
        header.base2,
        header.step2,
        header.n_neg,
    )
    if header.quantizer == "log":
        table = log_levels(qp)
        if not np.isfinite(table).all():
            if not np.isfinite(table[np.unique(idx)]).all():
                raise CodecError("quantizer parameters give non-finite values")
        return table[idx]
    with np.errstate(over="ignore", invalid="ignore"):
        values = dequantize(idx, qp)
    if not np.isfinite(values).all():
        raise CodecError("quantizer parameters give non-finite values")
    return values


def fill_value(header: Header) -> float:
    """Value of the components the zero map leaves out: 0, or the header's fill level."""
    if not header.fill:
        return 0.0
    return float(dequantize_checked(np.array([header.fill - 1]), header)[0])
