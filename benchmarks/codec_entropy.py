"""The codec benchmark's entropy-coder comparison: bitarray against vectorised NumPy encoders.

bitarray's C encoder (:func:`bitarray_encode`), a gather of padded code rows compressed with a
boolean mask and ``np.packbits`` (:func:`numpy_encode_mask`, written here), and the word packer
(:func:`numpy_encode_words`, codes added into 64-bit words with ``np.add.reduceat``), on 400 and
20,000 quantization indices; decoding with bitarray's ``canonical_decode`` and ``decodetree``.
:mod:`experiment.codec.huffman` uses bitarray below 1,024 symbols and the word packer above,
as this comparison measured; its packer first joins runs of up to four symbols into one code
where the code table allows (``codec``: :func:`experiment.codec.huffman.encode` itself). All encoders must give the same bytes (checked on every run).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .common import interleaved

__all__ = [
    "ENTROPY_SIZES",
    "bitarray_encode",
    "canonical_codes",
    "decodetree_decode",
    "entropy_comparison",
    "numpy_encode_mask",
    "numpy_encode_words",
]

#: Symbol counts of the entropy-coder comparison (the default band's K = 400, and N).
ENTROPY_SIZES: tuple[int, ...] = (400, 20_000)


def canonical_codes(table: Any) -> tuple[NDArray[np.uint64], NDArray[np.int64]]:
    """Canonical code value and length of every symbol 0..max(symbol) of ``table``.

    Canonical Huffman (as DEFLATE, RFC 1951 Sec. 3.2.2): codes of length l are consecutive
    integers starting at first(l) = (first(l-1) + count(l-1)) << 1, in symbol-table order.
    Derived here independently of :mod:`experiment.codec.huffman` and :mod:`bitarray`.
    """
    count = np.asarray(table.count, np.int64)
    syms = np.asarray(table.symbols, np.int64)
    length_of = np.repeat(np.arange(count.size), count)
    first = np.zeros(count.size, np.int64)
    code = 0
    for length in range(1, count.size):  # one step per code length (<= 48), not per symbol
        first[length] = code
        code = (code + int(count[length])) << 1
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    alphabet = int(syms.max()) + 1
    codes = np.zeros(alphabet, np.uint64)
    lengths = np.zeros(alphabet, np.int64)
    codes[syms] = (first[length_of] + np.arange(syms.size) - start[length_of]).astype(np.uint64)
    lengths[syms] = length_of
    return codes, lengths


def numpy_encode_mask(symbols: NDArray[np.integer], table: Any) -> tuple[bytes, int]:
    """Huffman-encode by gathering each symbol's padded row of code bits and masking.

    Row s of a (alphabet x max length) uint8 table holds the bits of the code of s, MSB
    first; a boolean mask of the same shape marks the bits in use. ``rows[symbols][mask]``
    is the bit stream, packed by ``np.packbits``. Returns (bytes, number of bits).
    """
    codes, lengths = canonical_codes(table)
    maxlen = int(lengths.max())
    j = np.arange(maxlen)
    shift = lengths[:, None] - 1 - j
    rows = ((codes[:, None] >> np.maximum(shift, 0).astype(np.uint64)) & np.uint64(1)).astype(
        np.uint8
    )
    used = shift >= 0
    s = np.asarray(symbols, np.int64)
    bits = rows[s][used[s]]
    return np.packbits(bits).tobytes(), int(bits.size)


def numpy_encode_words(symbols: NDArray[np.integer], table: Any) -> tuple[bytes, int]:
    """The library's NumPy word packer (:func:`experiment.codec.huffman._encode_words`), which
    :func:`experiment.codec.huffman.encode` uses above ``_WORDS_ABOVE`` symbols."""
    from experiment.codec import huffman

    return huffman._encode_words(np.asarray(symbols, np.int64), table)


def bitarray_encode(symbols: NDArray[np.integer], table: Any) -> Any:
    """bitarray's C encoder with the canonical code book (the library's small-input path)."""
    from bitarray import bitarray

    out = bitarray(endian="big")
    from experiment.codec import huffman

    out.encode(huffman._codebook(table), np.asarray(symbols).tolist())
    return out


def decodetree_decode(bits: Any, table: Any) -> NDArray[np.int64]:
    """Decode with bitarray's C ``decodetree`` built from the canonical code book.

    The alternative to :func:`bitarray.util.canonical_decode` measured here (it includes
    building the tree, as a decoder would for every file).
    """
    from bitarray import bitarray, decodetree

    codes, lengths = canonical_codes(table)
    book = {int(s): bitarray(format(int(codes[s]), f"0{int(lengths[s])}b")) for s in table.symbols}
    return np.array(list(bits.decode(decodetree(book))), dtype=np.int64)


def entropy_comparison(
    texture: Any, sizes: Sequence[int], timing: dict[str, Any], levels: int = 14
) -> list[dict[str, Any]]:
    """Time bitarray Huffman against the NumPy encoders on the first n DCT components.

    The symbols are the paper-quantizer indices (L = ``levels``) of the first n orthonormal DCT
    components of ``texture`` (n = 400 is the default band of a 20,000-sample profile). Every
    encoder's bytes are checked equal to bitarray's, and the bit count equal to the sum of
    the code lengths.
    """
    from experiment.codec import dct as dctmod
    from experiment.codec import huffman
    from experiment.codec.quantize import quantize

    c = dctmod.dct(texture.values)
    rows = []
    for n in sizes:
        if n > c.size:
            continue
        idx, _ = quantize(c[:n], levels, "paper")
        table = huffman.build_table(idx)
        ref = bitarray_encode(idx, table)
        ref_bytes = ref.tobytes()
        total = int(huffman.code_lengths(idx, table).sum())
        codec = huffman.encode(idx, table)
        checks = {
            "numpy_mask": numpy_encode_mask(idx, table),
            "numpy_words": numpy_encode_words(idx, table),
            "codec": (codec.tobytes(), len(codec)),
        }
        for name, (data, nbits) in checks.items():
            if data != ref_bytes or nbits != len(ref):
                raise RuntimeError(f"self-check failed: {name} encoder differs from bitarray")
        if len(ref) != total:  # pragma: no cover - a Huffman bug
            raise RuntimeError("self-check failed: bit count != sum of code lengths")
        if not np.array_equal(huffman.decode(ref, table, n), idx):  # pragma: no cover
            raise RuntimeError("self-check failed: bitarray decode is not exact")
        if not np.array_equal(decodetree_decode(ref, table), idx):  # pragma: no cover
            raise RuntimeError("self-check failed: decodetree decode is not exact")
        enc = interleaved(
            {
                "build_table": lambda i=idx: huffman.build_table(i),
                "bitarray": lambda i=idx, t=table: bitarray_encode(i, t),
                "numpy_mask": lambda i=idx, t=table: numpy_encode_mask(i, t),
                "numpy_words": lambda i=idx, t=table: numpy_encode_words(i, t),
                "codec": lambda i=idx, t=table: huffman.encode(i, t),
                "canonical_decode": lambda r=ref, t=table, m=n: huffman.decode(r, t, m),
                "decodetree": lambda r=ref, t=table: decodetree_decode(r, t),
            },
            **timing,
        )
        t_build, t_ba, t_mask, t_words, t_codec, t_dec, t_tree = (
            enc.timing(k)
            for k in (
                "build_table",
                "bitarray",
                "numpy_mask",
                "numpy_words",
                "codec",
                "canonical_decode",
                "decodetree",
            )
        )
        rows.append(
            {
                "id": f"entropy/{n}",
                "texture": texture.name,
                "symbols": n,
                "levels": levels,
                "bits": len(ref),
                "bits_per_symbol": len(ref) / n,
                "entropy_bits_per_symbol": huffman.entropy_bits(idx),
                "bit_exact": True,
                "build_table_s": t_build.median_s,
                "bitarray_encode_s": t_ba.median_s,
                "bitarray_encode_min_s": t_ba.min_s,
                "numpy_mask_encode_s": t_mask.median_s,
                "numpy_mask_encode_min_s": t_mask.min_s,
                "numpy_words_encode_s": t_words.median_s,
                "numpy_words_encode_min_s": t_words.min_s,
                "codec_encode_s": t_codec.median_s,
                "codec_encode_min_s": t_codec.min_s,
                "bitarray_decode_s": t_dec.median_s,
                "bitarray_decodetree_decode_s": t_tree.median_s,
                "decodetree_vs_canonical_decode": enc.ratio(["decodetree"], ["canonical_decode"])[
                    0
                ],
                "numpy_mask_vs_bitarray": enc.ratio(["numpy_mask"], ["bitarray"])[0],
                "numpy_words_vs_bitarray": enc.ratio(["numpy_words"], ["bitarray"])[0],
                "codec_vs_bitarray": enc.ratio(["codec"], ["bitarray"])[0],
            }
        )
    return rows
