"""Canonical Huffman coding: optimality, length accounting, round trips, hostile tables."""

import heapq
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import huffman
from experiment.errors import CodecError

symbol_lists = st.lists(st.integers(0, 40), min_size=1, max_size=400)


def reference_huffman_cost(freqs: list[int]) -> int:
    """Total bits of an optimal prefix code, by the textbook heap merge (independent code)."""
    if len(freqs) == 1:
        return freqs[0]  # a lone symbol still costs one bit
    heap = list(freqs)
    heapq.heapify(heap)
    cost = 0
    while len(heap) > 1:
        a, b = heapq.heappop(heap), heapq.heappop(heap)
        cost += a + b
        heapq.heappush(heap, a + b)
    return cost


@settings(max_examples=200, deadline=None)
@given(symbol_lists)
def test_round_trip_and_length_accounting(symbols):
    s = np.array(symbols)
    table = huffman.build_table(s)
    bits = huffman.encode(s, table)
    assert len(bits) == int(huffman.code_lengths(s, table).sum())
    np.testing.assert_array_equal(huffman.decode(bits, table, s.size), s)


@settings(max_examples=200, deadline=None)
@given(symbol_lists)
def test_optimal_and_within_one_bit_of_entropy(symbols):
    s = np.array(symbols)
    table = huffman.build_table(s)
    n_bits = len(huffman.encode(s, table))
    _, freqs = np.unique(s, return_counts=True)
    assert n_bits == reference_huffman_cost(freqs.tolist())
    h = huffman.entropy_bits(s)
    assert h * s.size - 1e-9 <= n_bits <= (h + 1) * s.size + 1e-9


def test_canonical_codes_are_consecutive():
    table = huffman.build_table(np.array([0] * 8 + [1] * 4 + [2] * 2 + [3, 4]))
    book = huffman._codebook(table)
    assert book[0].to01() == "0"
    assert sorted(v.to01() for v in book.values()) == ["0", "10", "110", "1110", "1111"]


def test_table_serialisation_round_trip():
    table = huffman.build_table(np.array([5, 5, 5, 9, 300, 300]))
    raw = table.to_bytes(2)
    back, end = huffman.HuffmanTable.from_bytes(memoryview(raw), 0, 2, 301)
    assert back == table and end == len(raw)


def _table_bytes(max_len: int, counts: list[int], symbols: list[int]) -> memoryview:
    return memoryview(
        struct.pack("<B", max_len)
        + struct.pack(f"<{max_len}I", *counts)
        + np.array(symbols, "<u1").tobytes()
    )


@pytest.mark.parametrize(
    "buf,match",
    [
        (_table_bytes(1, [3], [0, 1, 2]), "Kraft"),
        (_table_bytes(2, [1, 2], [0, 1, 1]), "repeats"),
        (_table_bytes(1, [2], [0, 9]), "outside the alphabet"),
        (_table_bytes(1, [2], [0]), "truncated"),
        (memoryview(struct.pack("<B", 200)), "implausible"),
        (_table_bytes(2, [0, 4000000000], []), "symbols for an alphabet"),
    ],
)
def test_hostile_tables_are_rejected(buf, match):
    with pytest.raises(CodecError, match=match):
        huffman.HuffmanTable.from_bytes(buf, 0, 1, 4)


def test_decode_count_mismatch():
    s = np.array([1, 2, 2, 3])
    table = huffman.build_table(s)
    bits = huffman.encode(s, table)
    with pytest.raises(CodecError, match="symbols"):
        huffman.decode(bits, table, 5)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5000), st.integers(1, 300), st.integers(0, 2**31 - 1))
def test_numpy_word_packer_equals_bitarray_encoder(n, alphabet, seed):
    from bitarray import bitarray

    rng = np.random.default_rng(seed)
    s = np.minimum(rng.geometric(0.3, size=n) - 1, alphabet - 1)  # skewed: long codes too
    table = huffman.build_table(s)
    raw, nbits = huffman._encode_words(s, table)
    ref = bitarray(endian="big")
    ref.encode(huffman._codebook(table), s.tolist())
    assert nbits == len(ref) and raw == ref.tobytes()


@settings(max_examples=80, deadline=None)
@given(st.integers(16, 6000), st.integers(2, 9), st.floats(0.05, 0.95), st.integers(0, 2**31 - 1))
def test_grouped_word_packer_equals_bitarray_encoder(n, alphabet, p, seed):
    """Small alphabets, where runs of 2-4 symbols are packed as one code (:func:`_group`),
    with every remainder N mod g and, for skewed streams, codes long enough that a group
    approaches 64 bits."""
    from bitarray import bitarray

    rng = np.random.default_rng(seed)
    s = np.minimum(rng.geometric(p, size=n) - 1, alphabet - 1)
    table = huffman.build_table(s)
    cd, ln = huffman._group(s, table)
    assert int(ln.sum()) == sum(table.lengths()[int(v)] for v in s)
    assert int(ln.max()) <= 64
    raw, nbits = huffman._encode_words(s, table)
    ref = bitarray(endian="big")
    ref.encode(huffman._codebook(table), s.tolist())
    assert nbits == len(ref) and raw == ref.tobytes()


def test_group_size_follows_the_table_bound():
    """Four symbols a group for a tiny alphabet, none for a wide one."""
    s = np.tile(np.arange(3), 2000)
    table = huffman.build_table(s)
    cd, _ = huffman._group(s, table)
    assert cd.size == 1500  # 6000 symbols in groups of 4
    wide = np.arange(600).repeat(3)
    cd, _ = huffman._group(wide, huffman.build_table(wide))
    assert cd.size == wide.size


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 10**6), min_size=1, max_size=60), st.booleans())
def test_cost_of_matches_the_heap_code_lengths(freq, few_values):
    """The two-queue cost and longest code against the heap's code lengths (with many ties
    when ``few_values``: the tie-break must agree)."""
    if few_values:
        freq = [1 + f % 4 for f in freq]
    lengths = huffman.code_lengths_of(freq)
    assert lengths == _heap_code_lengths(freq)
    cost = sum(f * n for f, n in zip(freq, lengths, strict=True))
    assert huffman.cost_of(freq) == (cost, max(lengths))
    assert cost == reference_huffman_cost(freq)


def _heap_code_lengths(freq: list[int]) -> list[int]:
    """Code lengths by a heap of (weight, node id), leaves 0..n-1, merged nodes numbered in
    creation order (the reference for the codec's two-queue merge, tie-break included)."""
    n = len(freq)
    if n == 1:
        return [1]
    heap = [(f, i) for i, f in enumerate(freq)]
    heapq.heapify(heap)
    parent = [0] * (2 * n - 1)
    node = n
    while len(heap) > 1:
        fa, a = heapq.heappop(heap)
        fb, b = heapq.heappop(heap)
        parent[a] = parent[b] = node
        heapq.heappush(heap, (fa + fb, node))
        node += 1
    depth = [0] * (2 * n - 1)
    for i in range(2 * n - 3, -1, -1):
        depth[i] = depth[parent[i]] + 1
    return depth[:n]
