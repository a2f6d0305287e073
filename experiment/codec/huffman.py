"""Canonical Huffman coding of integer symbols (Huffman 1952; canonical form as in DEFLATE).

The table travels as the number of codes of each length and the symbols in canonical order
(shortest codes first, ties by symbol value); codes are assigned consecutively, so code
lengths alone define the code. Code lengths come from the textbook heap merge (one step per distinct symbol); encoding
packs codes with NumPy (large inputs) or bitarray's C encoder (small ones), and decoding runs
in bitarray's C canonical decoder, each chosen by measurement (``benchmarks/bench_codec.py``).
No Python loop runs per coded symbol.
"""

from __future__ import annotations

import functools
import itertools
import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from bitarray import bitarray
from bitarray.util import canonical_decode
from numpy.typing import NDArray

from experiment.errors import CodecError

__all__ = [
    "HuffmanTable",
    "build_table",
    "encode",
    "decode",
    "code_lengths",
    "code_lengths_of",
    "cost_of",
    "entropy_bits",
]

#: Longest code accepted from a file. With at most 2**32 symbols a Huffman code is never
#: longer than 46 bits (Fibonacci bound), so anything longer is corrupt.
MAX_CODE_LENGTH = 48


@dataclass(frozen=True)
class HuffmanTable:
    """A canonical Huffman code: ``count[l]`` codes of length l, ``symbols`` in code order."""

    count: tuple[int, ...]
    symbols: tuple[int, ...]

    @property
    def max_length(self) -> int:
        return len(self.count) - 1

    def lengths(self) -> dict[int, int]:
        """Code length of every symbol."""
        out: dict[int, int] = {}
        pos = 0
        for length, n in enumerate(self.count):
            for s in self.symbols[pos : pos + n]:
                out[s] = length
            pos += n
        return out

    def to_bytes(self, width: int) -> bytes:
        """Serialise: u8 max length, u32 count[1..max], symbols as ``width``-byte integers."""
        dtype = {1: "<u1", 2: "<u2", 4: "<u4"}[width]
        head = struct.pack("<B", self.max_length) + struct.pack(
            f"<{self.max_length}I", *self.count[1:]
        )
        return head + np.asarray(self.symbols, dtype=dtype).tobytes()

    @classmethod
    def from_bytes(
        cls, buf: memoryview, offset: int, width: int, alphabet: int
    ) -> tuple[HuffmanTable, int]:
        """Parse a table written by :meth:`to_bytes`; check it is a valid prefix code.

        Every size comes from the buffer itself and is checked against its length and the
        alphabet size before anything is allocated.
        """
        need(buf, offset, 1)
        (max_len,) = struct.unpack_from("<B", buf, offset)
        offset += 1
        if not 1 <= max_len <= MAX_CODE_LENGTH:
            raise CodecError(f"implausible Huffman code length {max_len}")
        need(buf, offset, 4 * max_len)
        count = (0, *struct.unpack_from(f"<{max_len}I", buf, offset))
        offset += 4 * max_len
        nsym = sum(count)
        if nsym == 0 or nsym > alphabet:
            raise CodecError(f"Huffman table lists {nsym} symbols for an alphabet of {alphabet}")
        # Kraft sum in exact integer arithmetic: sum n_l 2^(m - l) <= 2^m
        if sum(n << (max_len - length) for length, n in enumerate(count)) > (1 << max_len):
            raise CodecError("Huffman table is not a prefix code (Kraft sum > 1)")
        need(buf, offset, width * nsym)
        dtype = {1: "<u1", 2: "<u2", 4: "<u4"}[width]
        syms = np.frombuffer(buf, dtype=dtype, count=nsym, offset=offset)
        offset += width * nsym
        if int(syms.max()) >= alphabet:
            raise CodecError(
                f"Huffman symbol {int(syms.max())} outside the alphabet 0..{alphabet - 1}"
            )
        symbols = tuple(syms.tolist())
        if len(set(symbols)) != nsym:
            raise CodecError("Huffman table repeats a symbol")
        return cls(count=count, symbols=symbols), offset


def need(buf: memoryview, offset: int, n: int) -> None:
    """Raise :class:`CodecError` unless ``n`` more bytes exist at ``offset``."""
    if n < 0 or offset + n > len(buf):
        raise CodecError(f"truncated: needs {n} bytes at offset {offset}, file has {len(buf)}")


def _code_lengths(freq: list[int]) -> list[int]:
    """Optimal (Huffman) code length of each symbol with frequency ``freq[i]``.

    The textbook merge of the two lightest trees (Huffman 1952), ties broken by node id (a
    leaf's id is its index, merged nodes follow in creation order) so the result is
    deterministic; one step per distinct symbol, none per coded symbol. The lightest trees
    are found by the two-queue method (van Leeuwen 1976): the leaves sorted by (frequency,
    index), the merged nodes in a FIFO, whose weights never decrease, so the two fronts hold
    the two lightest, and a tie between a leaf and a merged node goes to the leaf (the
    smaller id): the merges of a heap of (weight, id), without the heap.
    """
    n = len(freq)
    if n == 1:
        return [1]
    order = sorted(range(n), key=freq.__getitem__)  # stable: ties by index
    lw = [freq[i] for i in order]
    mw: list[int] = []  # merged weights, in creation order (node n + position)
    parent = [0] * (2 * n - 1)  # by node: leaves 0..n-1 (as ``order``), merged nodes after
    i = j = 0
    for node in range(n, 2 * n - 1):
        w = 0
        for _ in range(2):
            if i < n and (j >= len(mw) or lw[i] <= mw[j]):
                parent[order[i]] = node
                w += lw[i]
                i += 1
            else:
                parent[n + j] = node
                w += mw[j]
                j += 1
        mw.append(w)
    depth = [0] * (2 * n - 1)
    for k in range(2 * n - 3, -1, -1):  # children were created before their parents
        depth[k] = depth[parent[k]] + 1
    return depth[:n]


def cost_of(freq: list[int]) -> tuple[int, int]:
    """(sum f_i l_i, max l_i) of the Huffman code of :func:`code_lengths_of`, without it.

    The same merges as the heap of :func:`_code_lengths`, by the two-queue method: leaves
    sorted by frequency, merged nodes in a FIFO (their weights never decrease, and on equal
    weight the heap's tie-break by node id takes a leaf first; leaves of equal weight are
    interchangeable). The cost is the sum of the merged weights, the longest code the
    height of the tree.
    """
    n = len(freq)
    if n == 1:
        return freq[0], 1
    lw = sorted(freq)
    mw: list[int] = []  # merged weights, in creation order
    mh: list[int] = []  # their heights
    i = j = m = 0
    total = 0
    for _ in range(n - 1):
        if i < n and (j >= m or lw[i] <= mw[j]):
            fa, ha = lw[i], 0
            i += 1
        else:
            fa, ha = mw[j], mh[j]
            j += 1
        if i < n and (j >= m or lw[i] <= mw[j]):
            fb, hb = lw[i], 0
            i += 1
        else:
            fb, hb = mw[j], mh[j]
            j += 1
        w = fa + fb
        total += w
        mw.append(w)
        mh.append((ha if ha > hb else hb) + 1)
        m += 1
    return total, mh[-1]


def code_lengths_of(freq: list[int]) -> list[int]:
    """Huffman code length of each symbol of frequency ``freq[i]`` (> 0), as in a table."""
    return _code_lengths(freq)


def build_table(symbols: NDArray[np.integer]) -> HuffmanTable:
    """Build the canonical Huffman code of the empirical symbol frequencies.

    Symbols are ordered by (code length, symbol value), as in DEFLATE (RFC 1951, 3.2.2).
    """
    s = np.asarray(symbols)
    if s.size == 0:
        raise CodecError("no symbols to code")
    if int(s.min()) >= 0 and int(s.max()) < (1 << 20):
        counts = np.bincount(s)
        values = np.flatnonzero(counts)
        freq = counts[values]
    else:
        values, freq = np.unique(s, return_counts=True)
    lengths = np.asarray(_code_lengths(freq.tolist()), dtype=np.int64)
    order = np.lexsort((values, lengths))
    count = np.bincount(lengths, minlength=int(lengths.max()) + 1)
    count[0] = 0
    return HuffmanTable(count=tuple(int(c) for c in count), symbols=tuple(values[order].tolist()))


@functools.lru_cache(maxsize=64)
def canonical_codes(table: HuffmanTable) -> tuple[NDArray[np.uint64], NDArray[np.int64]]:
    """Code value and length of every symbol 0..max(symbol) of ``table`` (read-only arrays,
    remembered for a few tables: the table of a zero map or a level stream recurs).

    Codes of length l are consecutive integers starting at
    first(l) = (first(l-1) + count(l-1)) << 1, in the table's symbol order (RFC 1951, 3.2.2).
    """
    count = np.asarray(table.count, np.int64)
    syms = np.asarray(table.symbols, np.int64)
    length_of = np.repeat(np.arange(count.size), count)
    first = np.zeros(count.size, np.int64)
    code = 0
    for length in range(1, count.size):  # one step per code length (<= 48)
        first[length] = code
        code = (code + int(count[length])) << 1
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    codes = np.zeros(int(syms.max()) + 1, np.uint64)
    lengths = np.zeros(codes.size, np.int64)
    codes[syms] = (first[length_of] + np.arange(syms.size) - start[length_of]).astype(np.uint64)
    lengths[syms] = length_of
    codes.setflags(write=False)
    lengths.setflags(write=False)
    return codes, lengths


@functools.lru_cache(maxsize=64)
def _codebook(table: HuffmanTable) -> dict[int, bitarray]:
    """The canonical code of each symbol as a bitarray (for bitarray's C encoder).

    The same assignment as :func:`canonical_codes`, in plain Python: tables are small, and
    one step per distinct symbol is cheaper than NumPy's call overhead here. Remembered for
    a few tables (a pure function of the table; the encoder only reads it).
    """
    book: dict[int, bitarray] = {}
    code = 0
    pos = 0
    for length in range(1, len(table.count)):
        n = table.count[length]
        for s in table.symbols[pos : pos + n]:
            book[s] = bitarray(format(code, f"0{length}b"))
            code += 1
        pos += n
        code <<= 1
    return book


#: Above this many symbols the NumPy word packer beats bitarray's dict-driven encoder
#: (measured in ``benchmarks/bench_codec.py``: 0.43x bitarray's time at 20,000 symbols,
#: about 20 us slower at 400).
_WORDS_ABOVE = 1024


#: Most entries of the table of symbol groups that :func:`_encode_words` builds.
_GROUP_TABLE_MAX = 4096


def _group(
    symbols: NDArray[np.int64], table: HuffmanTable
) -> tuple[NDArray[np.uint64], NDArray[np.int64]]:
    """Code and length of each run of g consecutive symbols, then of the N mod g last ones.

    The code of a group is the concatenation of its symbols' codes: for symbols a, b of
    codes c_a, c_b and lengths l_a, l_b, (c_a << l_b) | c_b of length l_a + l_b, and so on.
    g is the largest group (at most 4) whose code fits in 64 bits (g l_max <= 64) and whose
    table of A^g entries (A = largest symbol + 1) stays small against the input (at most
    :data:`_GROUP_TABLE_MAX` and N / 16): the packer then runs over N / g codes.
    """
    codes, lengths = canonical_codes(table)
    alpha, longest = codes.size, len(table.count) - 1
    g = 1
    while (
        g < 4
        and (g + 1) * longest <= 64
        and alpha ** (g + 1) <= min(_GROUP_TABLE_MAX, symbols.size // 16)
    ):
        g += 1
    if g == 1:
        return codes[symbols], lengths[symbols]
    gc, gl = codes, lengths
    shift = lengths.astype(np.uint64)
    for _ in range(g - 1):  # index a A + b: the group's symbols in order
        gc = ((gc[:, None] << shift[None, :]) | codes[None, :]).ravel()
        gl = (gl[:, None] + lengths[None, :]).ravel()
    head = symbols.size - symbols.size % g
    rows = symbols[:head].reshape(-1, g)
    gidx = rows[:, 0].copy()
    for j in range(1, g):
        gidx *= alpha
        gidx += rows[:, j]
    if head == symbols.size:
        return gc[gidx], gl[gidx]
    tail = symbols[head:]
    return np.concatenate([gc[gidx], codes[tail]]), np.concatenate([gl[gidx], lengths[tail]])


def _encode_words(symbols: NDArray[np.int64], table: HuffmanTable) -> tuple[bytes, int]:
    """Pack codes into big-endian 64-bit words without a per-symbol Python loop.

    Consecutive symbols are first joined into groups of one code each (:func:`_group`).
    Code i (length l_i <= 64) starts at bit o_i = l_0 + ... + l_{i-1}: in word o_i // 64,
    after r = o_i mod 64 used bits. Its top min(l_i, 64 - r) bits go there and the rest (at
    most one word's worth) into the top of the next word. Codes occupy disjoint bits, so OR
    is addition and ``np.add.reduceat`` merges each word's codes.
    """
    cd, ln = _group(symbols, table)
    end = np.cumsum(ln)
    nbits = int(end[-1])
    nwords = (nbits + 63) >> 6
    out = np.zeros(nwords + 1, np.uint64)
    off = end - ln
    w = off >> 6
    over = ln - (64 - (off & 63))  # > 0: bits that spill into word w + 1
    part = (cd >> np.maximum(over, 0).astype(np.uint64)) << np.maximum(-over, 0).astype(np.uint64)
    first = np.empty(w.size, bool)  # the first code of each word (w never decreases)
    first[0] = True
    np.not_equal(w[1:], w[:-1], out=first[1:])
    starts = np.flatnonzero(first)
    out[w[starts]] = np.add.reduceat(part, starts)
    spill = np.flatnonzero(over > 0)
    if spill.size:
        o = over[spill].astype(np.uint64)
        low = cd[spill] & ((np.uint64(1) << o) - np.uint64(1))
        out[w[spill] + 1] += low << (np.uint64(64) - o)
    return out[:nwords].astype(">u8").tobytes()[: (nbits + 7) // 8], nbits


def encode(symbols: NDArray[np.integer], table: HuffmanTable) -> bitarray:
    """Huffman-code ``symbols`` with ``table``; the result has sum of code lengths bits.

    Small inputs go through bitarray's C encoder, large ones through :func:`_encode_words`;
    both give the same bits (tested).
    """
    s = np.asarray(symbols, dtype=np.int64)
    out = bitarray(endian="big")
    if s.size > _WORDS_ABOVE:
        raw, nbits = _encode_words(s, table)
        out.frombytes(raw)
        del out[nbits:]
    else:
        out.encode(_codebook(table), s.tolist())
    return out


def decode(bits: bitarray, table: HuffmanTable, n: int) -> NDArray[np.int64]:
    """Decode exactly ``n`` symbols that fill ``bits``; raise :class:`CodecError` otherwise.

    Decoding stops after ``n`` symbols (a payload longer than its count is refused, not
    decoded to the end), and the symbols' code lengths must add up to ``len(bits)``.
    """
    it = canonical_decode(bits, list(table.count), list(table.symbols))
    try:
        out = np.fromiter(itertools.islice(it, n), dtype=np.int64, count=n)
    except ValueError as exc:
        if "iterator too short" in str(exc):
            msg = f"Huffman payload holds fewer than the {n} symbols of the header"
        else:
            msg = f"corrupt Huffman payload ({exc})"
        raise CodecError(msg) from None
    used = _total_bits(out, table) if n else 0
    if used != len(bits):
        raise CodecError(
            f"Huffman payload has {len(bits) - used} bits beyond the {n} symbols of the header"
        )
    return out


def _total_bits(symbols: NDArray[np.int64], table: HuffmanTable) -> int:
    """sum of the code lengths of ``symbols`` (every one in ``table``): the histogram of the
    symbols times a length table indexed by symbol, in exact integer arithmetic."""
    lut = np.zeros(max(table.symbols) + 1, np.int64)
    lut[list(table.symbols)] = np.repeat(np.arange(len(table.count)), table.count)
    hist = np.bincount(symbols, minlength=lut.size)
    return int(np.sum(hist * lut))


def code_lengths(symbols: NDArray[np.integer], table: HuffmanTable) -> NDArray[np.int64]:
    """Code length of each symbol of ``symbols`` under ``table``."""
    lengths = table.lengths()
    s = np.asarray(symbols)
    keys = np.fromiter(lengths.keys(), np.int64)
    vals = np.fromiter(lengths.values(), np.int64)
    order = np.argsort(keys)
    return vals[order][np.searchsorted(keys[order], s)]


def entropy_bits(symbols: Sequence[int] | NDArray[np.integer]) -> float:
    """Empirical Shannon entropy H = -sum p log2 p of the symbols, in bits per symbol."""
    _, freq = np.unique(np.asarray(symbols), return_counts=True)
    p = freq / freq.sum()
    return float(-(p * np.log2(p)).sum())
