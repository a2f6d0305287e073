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

import numpy as np
from numpy.typing import NDArray

from experiment.codec import huffman
from experiment.codec.streams import fixed_block, huffman_block, zeromap_block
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
    width = 1 if alphabet <= 256 else 2 if alphabet <= 65536 else 4
    counts = np.bincount(symbols)
    lengths = np.zeros(counts.size, np.int64)
    lengths_of = table.lengths()
    lengths[list(lengths_of)] = list(lengths_of.values())
    nbits = int(np.dot(counts, lengths[: counts.size]))
    size = 1 + 1 + 4 * table.max_length + width * len(table.symbols) + 8 + (nbits + 7) // 8
    return size, table


def stream_entropy_bits(idx: NDArray[np.int64], mask: NDArray[np.bool_], levels: int) -> float:
    """Zeroth-order bound K H0 (bits) of the K in-band quantizer outputs.

    The positions the quantizer did not store (truncated, or exact zeros of the log
    quantizer) count as one more symbol, so streams with and without a zero map compare.
    """
    k = mask.size
    counts = np.bincount(idx, minlength=levels + 1)
    counts[levels] += k - int(np.count_nonzero(mask))
    c = counts[counts > 0].astype(np.float64)
    return float(k * math.log2(k) - np.sum(c * np.log2(c))) if k else 0.0


def _symbols(symbols: NDArray[np.int64], alphabet: int, coder: str) -> tuple[str, bytes]:
    """The symbol section of ``symbols`` with ``coder`` (``auto``: the smaller)."""
    if symbols.size == 0:
        return ("huffman" if coder == "auto" else coder), b""
    if coder == "fixed":
        return "fixed", fixed_block(symbols, alphabet)
    if coder == "huffman":
        return "huffman", huffman_block(symbols, alphabet)
    from experiment.codec.rans import rans_block

    rans = rans_block(symbols)
    if coder == "rans":
        return "rans", rans
    hsize, _ = huffman_size(symbols, alphabet)
    fsize = 1 + (symbols.size * max(1, math.ceil(math.log2(alphabet))) + 7) // 8
    if fsize < min(hsize, len(rans)):
        return "fixed", fixed_block(symbols, alphabet)
    if hsize < len(rans):
        return "huffman", huffman_block(symbols, alphabet)
    return "rans", rans


def _plain(idx, mask, levels, coder) -> Coded:
    zkind, zblock = zeromap_block(mask)
    entropy, block = _symbols(idx, levels, coder)
    return Coded(entropy, zkind, zblock, block, mask, idx)


def _listed(mask: NDArray[np.bool_], keep: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The zero map after dropping the stored positions where ``keep`` is False."""
    if mask.all():
        return keep
    out = mask.copy()
    out[np.flatnonzero(mask)[~keep]] = False
    return out


def _fill(idx, mask, levels, coder, level: int, zero_value: bool) -> Coded | None:
    if not zero_value and not mask.all():
        return None  # a non-zero fill would also fill the truncated positions
    if level >= 65535:
        return None
    keep = idx != level
    new_mask = _listed(mask, keep)
    zkind, zblock = zeromap_block(new_mask)
    entropy, block = _symbols(idx[keep], levels, coder)
    fill = 0 if zero_value else level + 1
    return Coded(entropy, zkind, zblock, block, new_mask, idx[keep], fill=fill)


def _fill2(idx, mask, levels, coder, first: int, second: int) -> Coded | None:
    if not mask.all() or max(first, second) >= 65535:
        return None
    a, b = idx == first, idx == second
    keep = ~(a | b)
    zkind, zblock = zeromap_block(keep)
    selector = b[~keep]
    entropy, block = _symbols(idx[keep], levels, coder)
    sel = np.packbits(selector).tobytes()
    return Coded(
        entropy,
        zkind,
        zblock,
        sel + block,
        keep,
        idx[keep],
        fill=first + 1,
        fill2=second + 1,
        selector=selector,
    )


def code_indices(
    idx: NDArray[np.int64],
    mask: NDArray[np.bool_],
    levels: int,
    coder: str = "auto",
    *,
    zero_level: int | None = None,
    dominant_nonzero: bool = False,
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

    Returns
    -------
    Coded
        The smallest candidate (see the module docstring).
    """
    if coder not in CODERS:
        raise CodecError(f"unknown entropy coder {coder!r} (choose from {', '.join(CODERS)})")
    best = _plain(idx, mask, levels, coder)
    if coder == "fixed" or idx.size == 0:
        return best
    counts = np.bincount(idx, minlength=levels)
    n = idx.size
    candidates: list[Coded | None] = []
    if zero_level is not None and 0 <= zero_level < levels:
        if counts[zero_level] >= _FILL_SHARE * n:
            candidates.append(_fill(idx, mask, levels, coder, zero_level, zero_value=True))
    elif dominant_nonzero and n >= 2:
        order = np.argsort(counts, kind="stable")[::-1]
        first, second = int(order[0]), int(order[1])
        if counts[first] >= _FILL_SHARE * n:
            candidates.append(_fill(idx, mask, levels, coder, first, zero_value=False))
        if counts[first] + counts[second] >= _FILL2_SHARE * n and counts[second] > 0:
            candidates.append(_fill2(idx, mask, levels, coder, first, second))
    for cand in candidates:
        if cand is not None and cand.nbytes < best.nbytes:
            best = cand
    return best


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
