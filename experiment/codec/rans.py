"""rANS coding of integer symbol streams with banded, count-based categorical models.

Range asymmetric numeral systems (Duda 2013) code a symbol of probability p in about
-log2 p bits, so a static model of the empirical frequencies reaches the zeroth-order bound
N H0 = sum_s c_s log2(N / c_s) within a few words; Huffman coding, which spends a whole
number of bits a symbol (at least one), cannot. The coder is ``constriction``'s
``AnsCoder`` (MIT/Apache-2.0; 32-bit words, 24-bit probabilities).

Bands
    The stream is cut into B equal bands (band b holds symbols floor(b n / B) to
    floor((b + 1) n / B) - 1, B a power of two) and each band has its own model: a DCT
    spectrum's statistics change with frequency, so B > 1 codes below the stream's own H0.
Models (the block's mode)
    ``static`` (0): every band's histogram travels in the block (B <= 16). ``adaptive``
    (1): only the first band's histogram travels; band b > 0 is coded with the decayed
    histogram of the bands before it, h_b = sum_{j<b} 2^-(b-1-j) c_j, plus 1/8 for every
    symbol (B <= 256), which the decoder rebuilds from the bands it has decoded. The mode
    and B are chosen by the estimated size: entropy of each band under its model, plus
    the tables (:func:`choose_model`). Only integer counts travel, and a model is built from
    them with additions and halvings alone (exact in binary floating point), so encoder
    and decoder build the same ``Categorical`` model on every machine.

Block layout (integers are LEB128 varints unless stated)::

    A              number of distinct symbols used (>= 1)
    s_0, d_1 ...   the used symbols, increasing: s_0, then s_i - s_(i-1) - 1
    mode           u8: 0 static, 1 adaptive
    B              varint number of bands (a power of two)
    tables         static: B rows; adaptive: 1 row. A row is t (how many leading counts
                   follow; the rest are 0), then t counts (they sum to the band's length)
    W              number of 32-bit payload words
    payload        W x u32 little-endian (the ANS stack, ``AnsCoder.get_compressed``)

With A = 1 every symbol is s_0: mode 0, B = 1, no rows, W = 0. :func:`read_rans_block`
checks every size against the buffer and the expected symbol count before it allocates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from experiment.codec.leb128 import Reader as _Reader
from experiment.codec.leb128 import read_varints, varints
from experiment.codec.leb128 import varints_py as _varints_py
from experiment.errors import CodecError

__all__ = [
    "MAX_BANDS",
    "ADAPTIVE",
    "STATIC",
    "adaptive_models",
    "best_band_count",
    "choose_model",
    "band_edges",
    "rans_block",
    "read_rans_block",
    "varints",
    "read_varints",
    "entropy_bits",
    "estimate_size",
    "estimate_size_and_bound",
    "single_band_block",
    "Plan",
    "plan",
    "encode_plan",
]

#: Model modes.
STATIC, ADAPTIVE = 0, 1
#: Largest number of bands of the static and of the adaptive mode.
MAX_BANDS = 16
MAX_ADAPTIVE_BANDS = 256
#: An adaptive band holds at least this many symbols (no table to pay for: only the model's lag).
MIN_ADAPTIVE_BAND = 128
#: The adaptive mode is considered only for streams of at least this many symbols (each band
#: costs a model and a coder call; below this the work would outweigh what it saves).
ADAPTIVE_MIN = 32768
#: Decay of the adaptive histogram from one band to the next, and the floor every symbol gets.
ADAPTIVE_DECAY = 0.5
ADAPTIVE_FLOOR = 0.125
#: A band holds at least this many symbols (a table per fewer symbols costs more than it saves).
MIN_BAND = 1024


def _constriction():  # imported on first use: the codec's other paths do not need it
    import constriction

    return constriction.stream.model, constriction.stream.stack


# ------------------------------------------------------------------------------- models


def entropy_bits(counts: NDArray[np.integer]) -> float:
    """sum_s c_s log2(n / c_s): the zeroth-order bound of a histogram, in bits."""
    c = np.asarray(counts, dtype=np.float64).ravel()
    c = c[c > 0]
    if c.size == 0:
        return 0.0
    n = float(c.sum())
    return float(n * math.log2(n) - float(np.sum(c * np.log2(c))))


def _xlog2x(c: NDArray[np.int64]) -> float:
    """sum c log2 c over an integer array (0 log 0 = 0)."""
    f = c.astype(np.float64)
    return float(np.sum(f * np.log2(np.maximum(f, 1.0))))


def _table_bits(table: NDArray[np.int64]) -> float:
    """Entropy bound of every row of a count table, summed: sum_b n_b log2 n_b - sum c log2 c."""
    return _xlog2x(table.sum(axis=1)) - _xlog2x(table)


def band_edges(n: int, bands: int) -> NDArray[np.int64]:
    """Start of every band and the end: floor(b n / B) for b = 0..B."""
    return (np.arange(bands + 1, dtype=np.int64) * n) // bands


def _varint_bytes(counts: NDArray[np.int64]) -> int:
    c = counts.ravel()
    return int(c.size + np.count_nonzero(c >= 128) + np.count_nonzero(c >= 16384)) + int(
        np.count_nonzero(c >= 1 << 21)
    )


def _bands_upto(n: int, limit: int, min_band: int = 0) -> int:
    top = 1
    while top * 2 <= limit and n // (top * 2) >= (min_band or MIN_BAND):
        top *= 2
    return top


def _histograms(codes: NDArray[np.int64], used: int, bands: int) -> NDArray[np.int64]:
    """B x A histogram of the bands of ``codes``."""
    if bands == 1:
        return np.bincount(codes, minlength=used)[None, :]
    keyed = _band_index(codes.size, bands) * used
    keyed += codes
    return np.bincount(keyed, minlength=bands * used).reshape(bands, used)


def _band_index(n: int, bands: int) -> NDArray[np.int64]:
    """The band of each of n positions (cached, read-only)."""
    key = (n, bands)
    band = _BAND_INDEX.get(key)
    if band is None:
        band = np.repeat(np.arange(bands, dtype=np.int64), np.diff(band_edges(n, bands)))
        band.flags.writeable = False
        if len(_BAND_INDEX) >= 16:
            _BAND_INDEX.pop(next(iter(_BAND_INDEX)))
        _BAND_INDEX[key] = band
    return band


_BAND_INDEX: dict[tuple[int, int], NDArray[np.int64]] = {}


def _static_search(table: NDArray[np.int64]) -> tuple[float, int, NDArray[np.int64]]:
    """(estimated bytes, B, B x A table) of the best static split, from the finest table:
    every coarser split halves it (bands nest). Each split costs its bands' entropy plus
    their trimmed rows (:func:`_row_bytes`). Plain Python: the table has at most
    ``MAX_BANDS`` rows of a few symbols, where NumPy's per-call cost would dominate; a
    larger table goes to :func:`_static_search_np` (the same figures)."""
    if table.size > _SEARCH_VECTOR_MIN and int(table.sum()) < _XLOGX_MAX:
        return _static_search_np(table)
    rows = table.tolist()
    log2 = math.log2
    best: tuple[float, int, list[list[int]]] | None = None
    while True:
        bits = 0.0
        nbytes = 0
        for row in rows:
            t = len(row)
            while t and row[t - 1] == 0:
                t -= 1
            nbytes += _vlen(t)
            total = 0
            for v in row[:t]:
                nbytes += _vlen(v)
                if v > 1:
                    bits -= v * log2(v)
                total += v
            if total > 1:
                bits += total * log2(total)
        cost = bits / 8.0 + nbytes
        if best is None or cost < best[0]:
            best = (cost, len(rows), rows)
        if len(rows) == 1:
            break
        rows = [
            [a + b for a, b in zip(r0, r1, strict=True)]
            for r0, r1 in zip(rows[0::2], rows[1::2], strict=True)
        ]
    cost, nb, rows = best
    return cost, nb, np.array(rows, dtype=np.int64).reshape(nb, table.shape[1])


#: Tables of more entries than this are searched by :func:`_static_search_np` (measured:
#: about where the loop's cost per entry passes NumPy's per call).
_SEARCH_VECTOR_MIN = 512


def _static_search_np(table: NDArray[np.int64]) -> tuple[float, int, NDArray[np.int64]]:
    """:func:`_static_search` by array operations: the same byte counts, and the same bits,
    added in the same order (``np.add.accumulate`` adds left to right, as the loop does; an
    entry the loop skips adds an exact 0.0) from terms computed by ``math.log2`` as in the
    loop (a table of the distinct counts). The tests compare the two."""
    best: tuple[float, int, NDArray[np.int64]] | None = None
    while True:
        nb, width = table.shape
        nz = table > 0
        t = np.where(nz.any(axis=1), width - np.argmax(nz[:, ::-1], axis=1), 0)
        inside = np.arange(width)[None, :] < t[:, None]
        nbytes = int(_vlens(t).sum()) + int(_vlens(table[inside]).sum())
        totals = table.sum(axis=1)
        lut = _xlogx(int(totals.max()))
        terms = np.empty((nb, width + 1))
        np.negative(lut[table], out=terms[:, :width])
        terms[:, :width][table <= 1] = 0.0
        terms[:, width] = lut[totals]
        bits = float(np.add.accumulate(terms.ravel())[-1])
        cost = bits / 8.0 + nbytes
        if best is None or cost < best[0]:
            best = (cost, nb, table)
        if nb == 1:
            break
        table = table[0::2] + table[1::2]
    cost, nb, rows = best
    return cost, nb, np.ascontiguousarray(rows, dtype=np.int64)


def _xlogx(top: int) -> NDArray[np.float64]:
    """x log2 x by ``math.log2`` (as the loop computes it) for x = 0..top at least (0 for
    x <= 1), read-only: one table for the process that grows as asked (top < :data:`_XLOGX_MAX`)."""
    global _XLOGX
    if top < _XLOGX.size:
        return _XLOGX
    log2 = math.log2
    size = min(max(top + 1, 2 * _XLOGX.size), _XLOGX_MAX)
    grown = np.empty(size)
    grown[: _XLOGX.size] = _XLOGX
    grown[_XLOGX.size :] = [x * log2(x) if x > 1 else 0.0 for x in range(_XLOGX.size, size)]
    grown.flags.writeable = False
    _XLOGX = grown
    return grown


#: Most entries of the x log2 x table (1 MiB).
_XLOGX_MAX = 1 << 17
_XLOGX: NDArray[np.float64] = np.zeros(2)


def _vlens(v: NDArray[np.int64]) -> NDArray[np.int64]:
    """:func:`_vlen` of each entry."""
    return 1 + (v >= 128).astype(np.int64) + (v >= 16384) + (v >= 2097152)


def _vlen(v: int) -> int:
    """Bytes of the LEB128 varint of a non-negative v < 2**28."""
    return 1 if v < 128 else (2 if v < 16384 else (3 if v < 2097152 else 4))


def _row_bytes(table: NDArray[np.int64]) -> int:
    """Bytes of the trimmed rows of a count table (t, then t counts)."""
    nz = table > 0
    t = np.where(nz.any(axis=1), table.shape[1] - np.argmax(nz[:, ::-1], axis=1), 0)
    inside = np.arange(table.shape[1])[None, :] < t[:, None]
    return _varint_bytes(t) + _varint_bytes(table[inside])


def adaptive_models(table: NDArray[np.int64]) -> NDArray[np.float64]:
    """Model of every band of the adaptive mode: row 0 its own counts, row b > 0 the
    decayed histogram of rows 0..b-1 plus ``ADAPTIVE_FLOOR``."""
    models = np.empty(table.shape, np.float64)
    models[0] = table[0]
    hist = table[0].astype(np.float64)
    for b in range(1, table.shape[0]):
        models[b] = hist + ADAPTIVE_FLOOR
        hist = hist * ADAPTIVE_DECAY + table[b]
    return models


def _coded_bits(table: NDArray[np.int64], models: NDArray[np.float64]) -> float:
    """sum_b sum_s c_bs log2(sum_s m_bs / m_bs): the bits of the bands under their models."""
    m = np.where(table > 0, models, 1.0)
    totals = models.sum(axis=1, keepdims=True)
    return float(np.sum(table * (np.log2(totals) - np.log2(m))))


def choose_model(codes: NDArray[np.int64], used: int) -> tuple[int, int, NDArray[np.int64], float]:
    """(mode, B, B x A table, estimated bytes of model and payload) of the smallest block.

    ``codes`` are symbol ranks 0..used-1. Static: the bands' entropy plus their tables;
    bands of B = 64, 32, ... nest, so one histogram of the finest split gives them all.
    Adaptive (streams of at least ``ADAPTIVE_MIN`` symbols): the bands' cost under their
    adaptive models plus the first band's table.
    """
    n = codes.size
    cost, nb, table = _static_search(_histograms(codes, used, _bands_upto(n, MAX_BANDS)))
    best: tuple[float, int, int, NDArray[np.int64]] = (cost, STATIC, nb, table)
    if n >= ADAPTIVE_MIN:
        top = _bands_upto(n, MAX_ADAPTIVE_BANDS, MIN_ADAPTIVE_BAND)
        table = _histograms(codes, used, top)
        b = top
        while b >= 2:
            cost = _coded_bits(table, adaptive_models(table)) / 8.0 + _row_bytes(table[:1])
            if cost < best[0]:
                best = (cost, ADAPTIVE, b, table)
            table = table[0::2] + table[1::2]
            b //= 2
    return best[1], best[2], best[3], best[0]


def _varint_len(v: int) -> int:
    return max(1, (int(v).bit_length() + 6) // 7)


def estimate_size(counts: NDArray[np.integer]) -> float:
    """Bytes of the block of symbols with histogram ``counts`` under the single-band static
    model: the symbol list, the table, and the zeroth-order bound in 32-bit words plus one
    for the coder's final state (the banded models :func:`choose_model` may pick can only
    be smaller by their estimate)."""
    return estimate_size_and_bound(counts)[0]


def estimate_size_and_bound(counts: NDArray[np.integer]) -> tuple[float, float]:
    """:func:`estimate_size`, and the zeroth-order bound sum c log2(n / c) in bits that it
    is built on (:func:`entropy_bits`, up to rounding), from one pass over the histogram."""
    if isinstance(counts, np.ndarray) and counts.size > _ESTIMATE_VECTOR_MIN:
        return _estimate_size_np(counts), entropy_bits(counts)
    if isinstance(counts, np.ndarray) and counts.size > _ESTIMATE_BOUND_VECTOR_MIN:
        return _estimate_np(counts)  # the loop's figures, both of them
    c = counts.tolist() if isinstance(counts, np.ndarray) else list(counts)
    log2 = math.log2
    used = n = xlx = table = 0
    head = gaps = 0
    prev = -1
    for i, v in enumerate(c):
        if v <= 0:
            continue
        if used:
            gaps += 1 if i - prev - 1 < 128 else _varint_len(i - prev - 1)
        else:
            head = _varint_len(i)
        prev = i
        used += 1
        n += v
        xlx += v * log2(v)
        table += 1 if v < 128 else (2 if v < 16384 else _varint_len(v))
    if used == 0:
        return 0.0, 0.0
    head += _varint_len(used) + gaps
    if used == 1:
        return float(head + 3), 0.0
    bits = n * log2(n) - xlx
    words = math.ceil(bits / 32.0) + 1
    size = float(head + 2 + _varint_len(used) + table + _varint_len(words) + 4 * words)
    return size, max(bits, 0.0)


#: Histograms longer than this are sized by :func:`_estimate_size_np` (measured: a loop over a
#: larger alphabet costs more in Python than the array operations; below, the loop wins).
_ESTIMATE_VECTOR_MIN = 1024
#: From this size to :data:`_ESTIMATE_VECTOR_MIN`, :func:`_estimate_np` gives both of the
#: loop's figures exactly (measured: past about 250 entries the loop costs more).
_ESTIMATE_BOUND_VECTOR_MIN = 256


def _varint_lens(v: NDArray[np.int64]) -> NDArray[np.int64]:
    """LEB128 length of each non-negative value (< 2**63), as :func:`_varint_len`."""
    out = np.ones(v.size, np.int64)
    for shift in range(7, 63, 7):
        above = v >= (1 << shift)
        if not above.any():
            break
        out += above
    return out


def _estimate_size_np(counts: NDArray[np.integer]) -> float:
    """:func:`estimate_size` by array operations: the same integer byte counts, and the same
    sum c log2 c, added in the same order (``np.add.accumulate`` adds left to right, as the
    loop does) from terms computed by ``math.log2`` as in the loop (exact: the tests compare)."""
    return _estimate_np(counts)[0]


def _estimate_np(counts: NDArray[np.integer]) -> tuple[float, float]:
    """:func:`_estimate_size_np`, and the loop's bound n log2 n - sum c log2 c (exactly)."""
    c = np.asarray(counts, dtype=np.int64).ravel()
    used_at = np.flatnonzero(c > 0)
    used = int(used_at.size)
    if used == 0:
        return 0.0, 0.0
    v = c[used_at]
    head = _varint_len(int(used_at[0])) + _varint_len(used)
    if used == 1:
        return float(head + 3), 0.0
    head += int(_varint_lens(np.diff(used_at) - 1).sum())
    table = int(_varint_lens(v).sum())
    n = int(v.sum())
    log2 = math.log2
    # the terms of the distinct counts only (a histogram repeats its small counts)
    distinct = np.flatnonzero(np.bincount(v))
    lut = np.zeros(int(distinct[-1]) + 1)
    lut[distinct] = [x * log2(x) for x in distinct.tolist()]
    terms = lut[v]
    xlx = float(np.add.accumulate(terms)[-1])
    bits = n * log2(n) - xlx
    words = math.ceil(bits / 32.0) + 1
    size = float(head + 2 + _varint_len(used) + table + _varint_len(words) + 4 * words)
    return size, max(bits, 0.0)


def best_band_count(codes: NDArray[np.int64], used: int) -> tuple[int, NDArray[np.int64]]:
    """The static mode's band count B with the smallest estimated size, and its table."""
    _, nb, table = _static_search(_histograms(codes, used, _bands_upto(codes.size, MAX_BANDS)))
    return nb, table


# ------------------------------------------------------------------------------- blocks


def _rows(table: NDArray[np.int64]) -> bytes:
    out: list[int] = []
    for row in table.tolist():
        t = len(row)
        while t and row[t - 1] == 0:
            t -= 1
        out.append(t)
        out.extend(row[:t])
    return _varints_py(out) if len(out) <= 4096 else varints(np.array(out))


def _model(model_mod, weights: NDArray[np.float64]):
    return model_mod.Categorical(weights, perfect=False)


@dataclass(frozen=True)
class Plan:
    """How :func:`rans_block` will code a stream: its symbols, model and estimated size."""

    values: NDArray[np.int64]  # the used symbols, increasing
    codes: NDArray[np.int64]  # each symbol's rank among them
    mode: int
    bands: int
    table: NDArray[np.int64]
    estimate: float  # bytes of the whole block (the payload from the model's cost)


def plan(symbols: NDArray[np.integer], bands: int | None = None, mode: int | None = None) -> Plan:
    """The model of :func:`rans_block` for ``symbols`` (chosen, or forced by ``bands``/``mode``)."""
    s = np.asarray(symbols, dtype=np.int64)
    if s.size == 0:
        raise CodecError("no symbols to code")
    if int(s.min()) < 0:
        raise CodecError("rANS symbols must be non-negative")
    present = np.bincount(s) if int(s.max()) < (1 << 20) else None
    if present is not None:
        values = np.flatnonzero(present)
        if values.size == present.size:  # every symbol 0..max is used: ranks are the symbols
            codes = s
        else:
            rank = np.zeros(present.size, np.int64)
            rank[values] = np.arange(values.size)
            codes = rank[s]
    else:
        values, codes = np.unique(s, return_inverse=True)
    used = int(values.size)
    if used == 1:
        return Plan(values, codes, STATIC, 1, np.zeros((1, 1), np.int64), 4.0)
    if bands is None and s.size < 2 * MIN_BAND:  # one band: no choice to make
        freq = present[values] if present is not None else np.bincount(codes)
        return Plan(values, codes, STATIC, 1, freq[None, :], estimate_size(freq))
    if bands is None:
        mode, nb, table, cost = choose_model(codes, used)
    else:
        nb, mode = int(bands), STATIC if mode is None else int(mode)
        table = _histograms(codes, used, nb)
        models = table.astype(np.float64) if mode == STATIC else adaptive_models(table)
        cost = _coded_bits(table, models) / 8.0
    head = _varint_len(used) + int(used) + 2 + _varint_len(nb) + 6
    return Plan(values, codes, int(mode), int(nb), table, head + cost)


def rans_block(
    symbols: NDArray[np.integer], bands: int | None = None, mode: int | None = None
) -> bytes:
    """rANS block of non-negative integer ``symbols`` (see the module docstring).

    ``bands`` and ``mode`` force the band count (a power of two) and the model mode; by
    default both come from :func:`choose_model`.
    """
    if bands is None and mode is None:
        s = np.asarray(symbols, dtype=np.int64)
        if 0 < s.size < 2 * MIN_BAND and int(s.min()) >= 0 and int(s.max()) < (1 << 20):
            return single_band_block(s, np.bincount(s))
    return encode_plan(plan(symbols, bands, mode))


def single_band_block(s: NDArray[np.int64], present: NDArray[np.int64]) -> bytes:
    """The block :func:`encode_plan` writes for a stream too short for bands (one static
    model: ``plan`` chooses B = 1 below 2 ``MIN_BAND`` symbols), in one function: the
    same bytes, without the plan's arrays (a short stream's time is mostly overhead).
    ``present`` is ``bincount(s)`` (trailing zero counts allowed)."""
    counts = present.tolist()
    values = [i for i, c in enumerate(counts) if c]
    used = len(values)
    gaps = [b - a - 1 for a, b in zip(values[:-1], values[1:], strict=True)]
    head = _varints_py([used, values[0], *gaps])
    if used == 1:
        return head + bytes([STATIC]) + b"\x01\x00"  # B = 1, W = 0
    freq = [counts[v] for v in values]
    if used == values[-1] + 1:  # every symbol 0..max is used: ranks are the symbols
        codes = s.astype(np.int32)
    else:
        rank = np.zeros(len(counts), np.int32)
        rank[values] = np.arange(used, dtype=np.int32)
        codes = rank[s]
    model_mod, stack = _constriction()
    coder = stack.AnsCoder()
    coder.encode_reverse(codes, _model(model_mod, np.array(freq, np.float64)))
    words = coder.get_compressed()
    return b"".join(
        [
            head,
            bytes([STATIC, 1]),  # mode, B = 1
            _varints_py([used, *freq, int(words.size)]),  # the row (t = A, no zero counts), W
            words.astype("<u4", copy=False).tobytes(),
        ]
    )


def encode_plan(p: Plan) -> bytes:
    """The block of a :class:`Plan`."""
    values, used = p.values, int(p.values.size)
    if used <= 128:
        v = values.tolist()
        head = _varints_py([used, v[0], *(b - a - 1 for a, b in zip(v[:-1], v[1:], strict=True))])
    else:
        head = varints(np.concatenate([[used, values[0]], np.diff(values) - 1]))
    if used == 1:
        return head + bytes([STATIC]) + varints(np.array([1, 0]))
    table, nb, mode = p.table, p.bands, p.mode
    models = table.astype(np.float64) if mode == STATIC else adaptive_models(table)
    model_mod, stack = _constriction()
    coder = stack.AnsCoder()
    edges = band_edges(p.codes.size, nb)
    c32 = p.codes.astype(np.int32)
    for b in range(nb - 1, -1, -1):  # a stack: the last band in is the first out
        coder.encode_reverse(c32[edges[b] : edges[b + 1]], _model(model_mod, models[b]))
    words = coder.get_compressed()
    return b"".join(
        [
            head,
            bytes([mode]),
            _varints_py([nb]),
            _rows(table if mode == STATIC else table[:1]),
            _varints_py([int(words.size)]),
            words.astype("<u4", copy=False).tobytes(),
        ]
    )


def read_rans_block(buf: memoryview, alphabet: int, count: int) -> NDArray[np.int64]:
    """The ``count`` symbols (each < ``alphabet``) of a block written by :func:`rans_block`.

    Every count and length is checked against ``count`` and the buffer before anything is
    allocated from it.
    """
    if count <= 0:
        raise CodecError(f"rANS block for {count} symbols")
    r = _Reader(buf)
    used = r.varint()
    if not 1 <= used <= min(alphabet, count):
        raise CodecError(f"rANS block uses {used} symbols (alphabet {alphabet}, {count} coded)")
    if used > len(buf):
        raise CodecError(f"truncated rANS block ({used} symbols listed in {len(buf)} bytes)")
    gaps = r.varints(used)
    last = sum(gaps) + used - 1
    if last >= alphabet:
        raise CodecError(f"rANS symbol {last} outside the alphabet 0..{alphabet - 1}")
    mode = r.byte()
    nb = r.varint()
    if used == 1:
        nwords = r.varint()
        if mode != STATIC or nb != 1 or nwords != 0 or r.off != len(buf):
            raise CodecError("malformed single-symbol rANS block")
        return np.full(count, gaps[0], np.int64)
    limit = MAX_BANDS if mode == STATIC else MAX_ADAPTIVE_BANDS
    if mode not in (STATIC, ADAPTIVE) or not 1 <= nb <= min(limit, count) or nb & (nb - 1):
        raise CodecError(f"implausible rANS model (mode {mode}, {nb} bands)")
    edges = [(b * count) // nb for b in range(nb + 1)]
    rows = []
    for b in range(nb if mode == STATIC else 1):
        t = r.varint()
        if not 0 <= t <= used or t > len(buf) - r.off:
            raise CodecError(f"rANS table row of {t} counts for {used} symbols")
        row = r.varints(t)
        if sum(row) != edges[b + 1] - edges[b]:
            raise CodecError("rANS band counts do not add up to the band length")
        rows.append(row + [0] * (used - t))
    nwords = r.varint()
    off = r.off
    if off + 4 * nwords != len(buf):
        raise CodecError(f"rANS payload of {nwords} words does not fill its section")
    words = np.frombuffer(buf, "<u4", count=nwords, offset=off).astype(np.uint32)
    model_mod, stack = _constriction()
    try:
        coder = stack.AnsCoder(words)  # refuses a payload that cannot end a stream
        if nb == 1:
            out = coder.decode(_model(model_mod, np.array(rows[0], np.float64)), count)
        else:
            out = np.empty(count, np.int32)
            hist = np.array(rows[0], np.float64)
            for b in range(nb):
                if mode == STATIC:
                    weights = np.array(rows[b], np.float64)
                else:
                    weights = hist if b == 0 else hist + ADAPTIVE_FLOOR
                band = coder.decode(_model(model_mod, weights), edges[b + 1] - edges[b])
                out[edges[b] : edges[b + 1]] = band
                if mode == ADAPTIVE and b > 0:
                    hist = hist * ADAPTIVE_DECAY + np.bincount(band, minlength=used)
    except (ValueError, RuntimeError) as exc:
        raise CodecError(f"corrupt rANS payload ({exc})") from None
    if not coder.is_empty():
        raise CodecError("rANS payload holds more than the header's symbols")
    if last == used - 1:  # the used symbols are 0..A-1: ranks are the symbols
        return out.astype(np.int64)
    values = np.cumsum(np.array(gaps, np.int64) + 1) - 1
    return values[out]
