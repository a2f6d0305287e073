"""The entropy stage: choose, per stream and by measured size, how the indices are coded.

A quantizer hands over the indices of the M stored components (``mask`` says which of the
K in-band components they are). Candidates, each a zero map plus a symbol section:

``plain``
    The zero map as it is (every component, or the truncation's survivors) and every
    stored index in the symbol section.
``fill``
    The dominant level leaves the symbol section: the zero map lists the other positions,
    and the unlisted ones take the header's ``fill`` level (or 0: the mid-tread zero, the
    perceptual dead zone). A non-zero fill needs every in-band component stored.
``fill2``
    The two dominant levels of a mid-rise grid (the paper's quantizer puts the near-zero
    components on the two levels either side of zero, 51 % and 47 % of them on the real
    recording) leave it: the zero map lists the others, and a selector of one bit per
    unlisted position says which of the two it takes (header ``fill`` and ``fill2``).

The symbol section of each is coded by canonical Huffman (:mod:`experiment.codec.huffman`;
its size is exact from the code lengths, so it is packed only when it wins), by rANS
(:mod:`experiment.codec.rans`; encoded to be measured) or by the fixed-length code
(ceil(log2 L) bits an index, exact by formula), the smallest winning. A forced ``fixed``,
``huffman`` or ``rans`` is honoured as asked (``fixed`` without the fill variants, as in the
paper).
The choice is recorded in the header: the coder (``entropy``), the zero-map encoding
(``zeromap``) and the fill levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from experiment.codec import huffman
from experiment.codec.streams import (
    ZeroMapMemo,
    fixed_block,
    huffman_block,
    huffman_block_lower_bound,
    huffman_block_size,
    zeromap_block,
    zeromap_plan,
)
from experiment.errors import CodecError

__all__ = ["CODERS", "Coded", "code_indices", "huffman_size", "stream_entropy_bits"]

#: Entropy coders a caller may ask for; ``auto`` chooses by measured size.
CODERS = ("auto", "huffman", "rans", "fixed")
#: The fill candidates are measured only when the dominant level(s) hold this share.
_FILL_SHARE = 0.5
_FILL2_SHARE = 0.8


@dataclass(frozen=True)
class Coded:
    """One candidate of the entropy stage, realised."""

    entropy: str  # "huffman", "rans" or "fixed"
    zkind: str
    zblock: bytes
    sym_block: bytes  # selector (fill2) + coded symbols
    mask: NDArray[np.bool_]  # positions of the K in-band components the zero map lists
    idx: NDArray[np.int64]  # the listed positions' indices, in order
    fill: int = 0  # 0, or level + 1
    fill2: int = 0  # 0, or level + 1
    selector: NDArray[np.bool_] | None = None  # fill2: True where an unlisted position is fill2

    @property
    def nbytes(self) -> int:
        return len(self.zblock) + len(self.sym_block)


def huffman_size(symbols: NDArray[np.int64], alphabet: int) -> tuple[int, huffman.HuffmanTable]:
    """Exact size in bytes of :func:`~experiment.codec.streams.huffman_block` and its table."""
    table = huffman.build_table(symbols)
    return huffman_size_of_counts(np.bincount(symbols), alphabet), table


def huffman_size_of_counts(counts: NDArray[np.int64], alphabet: int) -> int:
    """Exact size in bytes of the Huffman block of symbols with histogram ``counts``."""
    return huffman_block_size(counts, alphabet)


def fixed_size(n: int, alphabet: int) -> int:
    """Exact size in bytes of :func:`~experiment.codec.streams.fixed_block` of n indices."""
    return 1 + (n * max(1, math.ceil(math.log2(alphabet))) + 7) // 8


def stream_entropy_bits(
    idx: NDArray[np.int64],
    mask: NDArray[np.bool_],
    levels: int,
    counts: NDArray[np.int64] | None = None,
) -> float:
    """Zeroth-order bound K H0 (bits) of the K in-band quantizer outputs.

    The positions the quantizer did not store (truncated, or exact zeros of the log
    quantizer) count as one more symbol, so streams with and without a zero map compare.
    """
    k = mask.size
    counts = np.bincount(idx, minlength=levels) if counts is None else counts
    c = counts[counts > 0].astype(np.float64)
    unstored = k - idx.size
    if unstored:
        c = np.append(c, float(unstored))
    return float(k * math.log2(k) - np.sum(c * np.log2(c))) if k else 0.0


def _estimates(
    symbols: NDArray[np.int64], counts: NDArray[np.int64], alphabet: int, coder: str
) -> dict[str, tuple[float, Any]]:
    """Size in bytes of the symbol section by each allowed coder, and what realises it:
    exact for Huffman and fixed (from the histogram), the single-band model's cost for rANS
    (:func:`_refine` replaces it by the banded or adaptive models' where they may matter)."""
    n = symbols.size
    if n == 0:
        return {"huffman" if coder == "auto" else coder: (0.0, None)}
    out: dict[str, tuple[float, Any]] = {}
    if coder in ("auto", "fixed"):
        out["fixed"] = (float(fixed_size(n, alphabet)), None)
    h0_bits: float | None = None
    if coder in ("auto", "rans"):
        from experiment.codec import rans

        size, h0_bits = rans.estimate_size_and_bound(counts)
        out["rans"] = (size, None)
    if coder in ("auto", "huffman"):
        # Huffman spends at least one bit a symbol: size it exactly only when it may win,
        # or come close enough to the best for :func:`_symbols` to realise it as runner-up
        best = min((v[0] for v in out.values()), default=math.inf)
        if coder == "huffman" or (
            n / 8.0 < best
            and huffman_block_lower_bound(counts, n, alphabet, h0_bits) - best <= _margin(best)
        ):
            out["huffman"] = (float(huffman_size_of_counts(counts, alphabet)), None)
    return out


def _refine(symbols: NDArray[np.int64], est: dict[str, tuple[float, Any]]) -> None:
    """The rANS estimate of a long stream from its chosen (banded, adaptive) model."""
    from experiment.codec import rans

    if "rans" in est and symbols.size >= 2 * rans.MIN_BAND:
        p = rans.plan(symbols)
        est["rans"] = (min(p.estimate, est["rans"][0]), p)


#: A long stream's banded models are estimated when its single-band size is within this
#: factor of the best candidate's (static bands rarely save more; the adaptive models of
#: streams of ``rans.ADAPTIVE_MIN`` symbols or more are always estimated).
_REFINE_WITHIN = 1.25
#: A runner-up this close to the best estimate (bytes, or the factor) is coded and measured.
_CLOSE_BYTES = 8


#: A runner-up within this factor of the best estimate is realised and measured too.
_CLOSE = 1.02


def _margin(a: float) -> float:
    """How far above the best estimate ``a`` another counts as close (:func:`_close`)."""
    return max(_CLOSE_BYTES, (_CLOSE - 1.0) * a)


def _close(a: float, b: float) -> bool:
    """Estimates too close to choose between without coding both."""
    return b - a <= _margin(a)


def _realise(
    symbols: NDArray[np.int64],
    alphabet: int,
    coder: str,
    plan: Any = None,
    counts: NDArray[np.int64] | None = None,
) -> bytes:
    if symbols.size == 0:
        return b""
    if coder == "fixed":
        return fixed_block(symbols, alphabet)
    if coder == "huffman":
        return huffman_block(symbols, alphabet)
    from experiment.codec import rans

    if plan is not None:
        return rans.encode_plan(plan)
    if symbols.size < 2 * rans.MIN_BAND and counts is not None:
        return rans.single_band_block(symbols, counts)  # what rans_block codes, directly
    return rans.rans_block(symbols)


def _symbols(
    symbols: NDArray[np.int64],
    counts: NDArray[np.int64],
    alphabet: int,
    coder: str,
    est: dict[str, tuple[float, Any]] | None = None,
) -> tuple[str, bytes]:
    """The symbol section: the coder with the smallest size, realised. A runner-up whose
    estimate lies within 2 % (or 8 bytes) is realised too only where a size is an estimate
    (rANS): Huffman and fixed sizes are exact, so an exact runner-up is compared unbuilt."""
    est = _estimates(symbols, counts, alphabet, coder) if est is None else est
    ranked = sorted(est, key=lambda name: est[name][0])
    best = ranked[0]
    block = _realise(symbols, alphabet, best, est[best][1], counts)
    if len(ranked) > 1 and _close(est[best][0], est[ranked[1]][0]):
        second = ranked[1]
        if second in _EXACT and est[second][0] >= len(block):
            return best, block  # its exact size does not beat what was realised
        other = _realise(symbols, alphabet, second, est[second][1], counts)
        if len(other) < len(block):
            return second, other
    return best, block


#: Coders whose size :func:`_estimates` gives exactly (from the histogram).
_EXACT = frozenset({"fixed", "huffman"})


@dataclass(frozen=True)
class _Candidate:
    name: str
    mask: NDArray[np.bool_]
    symbols: NDArray[np.int64]
    counts: NDArray[np.int64]
    # streams.zeromap_plan: the zero map's kind, exact size and form; built for the winner only
    zplan: tuple

    @property
    def zkind(self) -> str:
        return self.zplan[0]

    @property
    def zsize(self) -> int:
        return self.zplan[1]

    fill: int = 0
    fill2: int = 0
    selector: NDArray[np.bool_] | None = None
    prefix: bytes = b""


def _fill(idx, mask, counts, level: int, zero_value: bool) -> _Candidate | None:
    """The ``fill`` candidate: the positions of ``level`` leave the stream for the map.

    The kept positions are gathered by their indices (``np.flatnonzero``), not by the
    boolean mask: the same elements, and on a scattered mask of 20,000 positions NumPy's
    boolean gather costs several times ``flatnonzero`` and an integer gather together.
    """
    if (not zero_value and not mask.all()) or level >= 65535:
        return None  # a non-zero fill would also fill the truncated positions
    keep = idx != level
    kept = np.flatnonzero(keep)
    if mask.all():  # the listed positions are the kept ones
        new_mask = keep
        plan = zeromap_plan(new_mask, kept)
    else:  # the stored positions less those of the dropped ones
        new_mask = np.zeros(mask.size, dtype=bool)
        new_mask[np.flatnonzero(mask)[kept]] = True
        plan = zeromap_plan(new_mask)
    rest = counts.copy()
    rest[level] = 0
    fill = 0 if zero_value else level + 1
    return _Candidate("fill", new_mask, idx[kept], rest, plan, fill=fill)


def _fill2(idx, mask, counts, first: int, second: int) -> _Candidate | None:
    """The ``fill2`` candidate: the two dominant levels leave the stream, a selector bit
    for each unlisted position says which (gathers by index, as :func:`_fill`)."""
    if not mask.all() or max(first, second) >= 65535:
        return None
    b = idx == second
    keep = ~((idx == first) | b)
    kept = np.flatnonzero(keep)
    selector = b[np.flatnonzero(~keep)]
    rest = counts.copy()
    rest[[first, second]] = 0
    return _Candidate(
        "fill2",
        keep,
        idx[kept],
        rest,
        zeromap_plan(keep, kept),
        fill=first + 1,
        fill2=second + 1,
        selector=selector,
        prefix=np.packbits(selector).tobytes(),
    )


def _fill2_loses(
    sized: list[list[Any]],
    counts: NDArray[np.int64],
    first: int,
    second: int,
    levels: int,
    coder: str,
) -> bool:
    """True if the ``fill2`` candidate cannot be chosen, known before it is built: under
    Huffman coding every candidate's size in ``sized`` is exact, and fill2's selector (one
    bit an unlisted position) and its symbols' lower bound already reach the smallest of
    them (which a tie leaves chosen: it comes first). Under another coder it is always
    built (rANS sizes are estimates)."""
    if coder != "huffman" or not sized:
        return False
    unlisted = int(counts[first] + counts[second])
    rest = counts.copy()
    rest[[first, second]] = 0
    m = int(counts.sum()) - unlisted
    bound = (unlisted + 7) // 8 + (huffman_block_lower_bound(rest, m, levels) if m else 0.0)
    return min(t[0] for t in sized) <= bound


def _lower_bound(c: _Candidate, alphabet: int) -> float:
    """Bytes a candidate costs at least: its zero map and selector, and its symbols at the
    zeroth-order bound."""
    from experiment.codec.rans import entropy_bits

    return c.zsize + len(c.prefix) + entropy_bits(c.counts) / 8.0


def size_floor(idx: NDArray[np.int64], levels: int, zero_level: int | None = None) -> float:
    """A lower bound on ``code_indices(idx, all True, levels, "auto", zero_level=...).nbytes``
    for a stream shorter than 2 ``rans.MIN_BAND`` (no banded models), without coding it.

    Per candidate (every index; and, where ``zero_level`` holds half of them, the others
    with a zero map counted as free), the least of the fixed-length size (exact), the
    Huffman block's lower bound
    (:func:`~experiment.codec.streams.huffman_block_lower_bound`) and the rANS block's: its
    estimate less 16 bytes (the block's symbol list and table are exact in the estimate;
    the payload, at least the symbols' information content sum -log2 q >= N H0 less the
    coder's 64-bit state, is at most three words below it). ``inf`` for a longer stream.
    """
    from experiment.codec import rans

    n = idx.size
    if not 0 < n < 2 * rans.MIN_BAND:
        return math.inf
    counts = np.bincount(idx, minlength=levels)
    sets = [counts]
    if (
        zero_level is not None
        and 0 <= zero_level < levels
        and counts[zero_level] >= _FILL_SHARE * n
    ):
        rest = counts.copy()
        rest[zero_level] = 0
        sets.append(rest)
    floor = math.inf
    for c in sets:
        m = int(c.sum())
        if m == 0:
            return 0.0
        est, h0 = rans.estimate_size_and_bound(c)
        huff = huffman_block_lower_bound(c, m, levels, h0)
        floor = min(floor, float(fixed_size(m, levels)), huff, est - 16.0)
    return floor


def code_indices(
    idx: NDArray[np.int64],
    mask: NDArray[np.bool_],
    levels: int,
    coder: str = "auto",
    *,
    zero_level: int | None = None,
    dominant_nonzero: bool = False,
    counts: NDArray[np.int64] | None = None,
    zeromaps: ZeroMapMemo | None = None,
) -> Coded:
    """Code the stored indices ``idx`` (at the True positions of ``mask``) and their map.

    Parameters
    ----------
    idx : ndarray of int64 in 0..levels-1
    mask : ndarray of bool, K positions
    levels : int
        Alphabet size L.
    coder : {"auto", "huffman", "rans", "fixed"}
    zero_level : int, optional
        The index whose value is exactly 0 (mid-tread zero, perceptual dead zone): it may
        fill the unlisted positions even under truncation.
    dominant_nonzero : bool
        The quantizer is mid-rise (the paper's): its dominant levels are not zero, and the
        ``fill`` and ``fill2`` candidates use them (only when every component is stored).
    counts : ndarray, optional
        ``bincount(idx, minlength=levels)``, when the caller has it.
    zeromaps : ZeroMapMemo, optional
        Where the zero map of ``mask`` (the ``plain`` candidate's) may already be, planned
        and coded (:class:`experiment.codec.streams.ZeroMapMemo`).

    Returns
    -------
    Coded
        The smallest candidate (see the module docstring). Every candidate's zero map is
        built; the symbol sections are sized from their histograms (exactly for Huffman and
        fixed) and only the best is coded, with the runner-up too when within 2 %.
    """
    if coder not in CODERS:
        raise CodecError(f"unknown entropy coder {coder!r} (choose from {', '.join(CODERS)})")
    if counts is None:
        counts = np.bincount(idx, minlength=levels)
    plan = zeromaps.plan(mask) if zeromaps is not None else zeromap_plan(mask)
    sized: list[list[Any]] = []  # [estimated bytes, candidate, its estimates]

    def add(c: _Candidate | None) -> None:
        if c is not None:
            est = _estimates(c.symbols, c.counts, levels, coder)
            sized.append([c.zsize + len(c.prefix) + min(v[0] for v in est.values()), c, est])

    add(_Candidate("plain", mask, idx, counts, plan))
    n = idx.size
    if coder != "fixed" and n:
        if zero_level is not None and 0 <= zero_level < levels:
            if counts[zero_level] >= _FILL_SHARE * n:
                add(_fill(idx, mask, counts, zero_level, zero_value=True))
        elif dominant_nonzero and n >= 2:
            first = int(np.argmax(counts))
            top = counts[first]
            rest = counts.copy()
            rest[first] = -1
            second = int(np.argmax(rest))
            if top >= _FILL_SHARE * n:
                add(_fill(idx, mask, counts, first, zero_value=False))
            if (
                top + counts[second] >= _FILL2_SHARE * n
                and counts[second] > 0
                and not _fill2_loses(sized, counts, first, second, levels, coder)
            ):
                add(_fill2(idx, mask, counts, first, second))
    least = min(t[0] for t in sized)  # the best estimate before refinement
    from experiment.codec.rans import ADAPTIVE_MIN

    for t in sized:
        # adaptive models (long streams) can save far more than static bands: always try them
        if t[0] <= _REFINE_WITHIN * least or t[1].symbols.size >= ADAPTIVE_MIN:
            _refine(t[1].symbols, t[2])
            t[0] = t[1].zsize + len(t[1].prefix) + min(v[0] for v in t[2].values())
    sized.sort(key=lambda t: t[0])
    best_total, best, best_est = sized[0]
    entropy, block = _symbols(best.symbols, best.counts, levels, coder, best_est)
    real = best.zsize + len(best.prefix) + len(block)
    for total, c, est in sized[1:]:
        if _lower_bound(c, levels) >= real or not _close(best_total, total):
            continue
        e2, b2 = _symbols(c.symbols, c.counts, levels, coder, est)
        r2 = c.zsize + len(c.prefix) + len(b2)
        if r2 < real:
            best, entropy, block, real = c, e2, b2, r2
    if zeromaps is not None and best.name == "plain":
        zkind, zblock = zeromaps.block(best.mask, best.zplan)
    else:
        zkind, zblock = zeromap_block(best.mask, best.zplan)
    if len(zblock) != best.zsize:  # pragma: no cover - a sizing bug
        raise CodecError("internal error: zero-map size estimate differs from its block")
    return Coded(
        entropy,
        zkind,
        zblock,
        best.prefix + block,
        best.mask,
        best.symbols,
        fill=best.fill,
        fill2=best.fill2,
        selector=best.selector,
    )


def read_indices(
    header, zbuf: memoryview, sbuf: memoryview
) -> tuple[NDArray[np.int64] | None, NDArray[np.int64], NDArray[np.bool_] | None]:
    """Inverse of :func:`code_indices` for a quantized file: the listed positions (None: all
    K), their M indices, and the fill2 selector of the unlisted positions (or None)."""
    from experiment.codec.streams import read_fixed_block, read_huffman_block, read_zeromap

    k, m = header.k, header.m
    pos = read_zeromap(header.zeromap, zbuf, k, m)
    selector = None
    if header.fill2:
        nsel = k - m
        nbytes = (nsel + 7) // 8
        if nsel == 0 or len(sbuf) < nbytes:
            raise CodecError("fill2 selector missing or truncated")
        bits = np.unpackbits(np.frombuffer(sbuf, np.uint8, count=nbytes))
        if bits[nsel:].any():
            raise CodecError("fill2 selector has bits set beyond its positions")
        selector = bits[:nsel].astype(bool)
        sbuf = sbuf[nbytes:]
    if m == 0:
        if len(sbuf):
            raise CodecError("symbol section present but no component is stored")
        return pos, np.zeros(0, np.int64), selector
    if header.entropy == "huffman":
        idx = read_huffman_block(sbuf, header.levels, m)
    elif header.entropy == "rans":
        from experiment.codec.rans import read_rans_block

        idx = read_rans_block(sbuf, header.levels, m)
    elif header.entropy == "fixed":
        idx = read_fixed_block(sbuf, header.levels, m)
    else:
        raise CodecError(f"entropy coder {header.entropy} for a quantized spectrum")
    return pos, idx, selector
