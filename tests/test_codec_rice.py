"""Golomb-Rice zero maps (experiment.codec.rice; .vtc zero-map form 2, codec version 7).

Round trips against the definition, the size formula against the block, the parameter
against an exhaustive search, the cost against the binary entropy of a random map, and the
reader against hostile blocks (one-line CodecError, never an exception of numpy's)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec.rice import (
    MAX_RICE_PARAMETER,
    read_rice_block,
    rice_block,
    rice_parameter,
    rice_size,
)
from experiment.codec.streams import read_zeromap, zeromap_block
from experiment.errors import CodecError


def _reference_bits(gaps: list[int], r: int) -> str:
    """The code as a bit string, straight from the definition (one gap at a time)."""
    unary = "".join("1" * (g >> r) + "0" for g in gaps)
    rem = "".join(format(g & ((1 << r) - 1), f"0{r}b") if r else "" for g in gaps)
    pad = lambda b: b + "0" * (-len(b) % 8)  # noqa: E731
    return format(r, "08b") + pad(unary) + pad(rem)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 5000), min_size=1, max_size=300), st.integers(0, MAX_RICE_PARAMETER))
def test_block_is_the_definition_and_reads_back(gaps, r):
    g = np.array(gaps, dtype=np.int64)
    block = rice_block(g, r)
    bits = "".join(format(b, "08b") for b in block)
    assert bits == _reference_bits(gaps, r)
    assert len(block) == rice_size(g, r)
    np.testing.assert_array_equal(read_rice_block(block, len(gaps), 5001), g)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 3000), min_size=1, max_size=200))
def test_parameter_is_the_best_of_an_exhaustive_search_near_the_optimum(gaps):
    g = np.array(gaps, dtype=np.int64)
    r, size = rice_parameter(g)
    sizes = [rice_size(g, q) for q in range(0, 14)]
    assert size == rice_size(g, r)
    # the three candidates around the geometric optimum: within one byte a gap of the best
    assert size <= min(sizes) + g.size / 8 + 1


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 20_000), min_size=1, max_size=400))
def test_parameter_from_the_histogram_is_the_parameter_from_the_gaps(gaps):
    """The histogram's sums (the zero map's planner passes it) are the gaps' sums: the same
    parameter and size, checked against rice_size at every candidate."""
    g = np.array(gaps, dtype=np.int64)
    r, size = rice_parameter(g, np.bincount(g))
    assert (r, size) == rice_parameter(g)
    assert size == rice_size(g, r)


@pytest.mark.parametrize("p", [0.005, 0.02, 0.1, 0.3])
def test_random_maps_cost_near_their_binary_entropy(p):
    rng = np.random.default_rng(int(p * 1000))
    k = 200_000
    mask = rng.random(k) < p
    kind, block = zeromap_block(mask)
    assert kind == "runlength" and block[:1] == b"\x02"
    q = mask.mean()
    entropy_bytes = -(q * math.log2(q) + (1 - q) * math.log2(1 - q)) * k / 8
    assert len(block) <= 1.04 * entropy_bytes + 3  # Gallager & van Voorhis: ~3 % redundancy
    np.testing.assert_array_equal(
        read_zeromap(kind, memoryview(block), k, int(mask.sum())), np.flatnonzero(mask)
    )


def test_hostile_blocks_are_one_line_errors():
    good = rice_block(np.array([3, 0, 9]), 2)  # 6 remainder bits: 2 of padding
    cases = {
        "empty": b"",
        "parameter": bytes([MAX_RICE_PARAMETER + 1]) + good[1:],
        "truncated": good[:2],
        "too long": good + b"\x00",
        "unary padding": good[:1] + bytes([good[1] | 0x01]) + good[2:],
        "remainder padding": good[:-1] + bytes([good[-1] | 0x01]),
        "all ones": bytes([0]) + b"\xff" * 64,
    }
    for why, block in cases.items():
        with pytest.raises(CodecError) as err:
            read_rice_block(block, 3, 100)
        assert "\n" not in str(err.value), why
    with pytest.raises(CodecError, match="past K"):
        read_rice_block(good, 3, 9)  # a gap of 9 cannot fit K = 9
    with pytest.raises(CodecError, match="past K"):  # a unary run that no K allows
        read_rice_block(bytes([30]) + b"\xfe" + b"\x00" * 4, 1, 1 << 20)
