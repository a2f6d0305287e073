"""What the entropy stage skips must not change what it chooses.

The zero map's planner (:func:`experiment.codec.streams.zeromap_plan`) and the candidate
search (:func:`experiment.codec.entropy.code_indices`) leave out what a lower bound shows
cannot win. Each test compares against a second computation that sizes everything: the
zero map by building every form, the candidates with the pruning switched off.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.codec import entropy
from experiment.codec.rice import rice_block, rice_parameter, run_lengths
from experiment.codec.streams import (
    huffman_block,
    huffman_block_lower_bound,
    zeromap_block,
    zeromap_plan,
)


def _reference_plan(mask: np.ndarray) -> tuple[str, int, str]:
    """The smallest zero map by building every form (the rule of the planner's docstring:
    a bitmap, then per kind a short position list, else Rice, else Huffman, each taken
    only when strictly smaller), without any lower bound."""
    if mask.all():
        return "none", 0, ""
    k = mask.size
    best = ("bitmap", (k + 7) // 8, "")
    m = int(np.count_nonzero(mask))
    for kind, count in (("runlength", m), ("zeroruns", k - m)):
        if count == 0:
            continue
        marked = np.flatnonzero(mask if kind == "runlength" else ~mask)
        if count <= 8 and 1 + 4 * count < best[1]:
            best = (kind, 1 + 4 * count, "list")
            continue
        gaps = np.diff(marked, prepend=-1) - 1
        rice = 1 + len(rice_block(gaps, rice_parameter(gaps)[0]))
        if rice < best[1]:
            best = (kind, rice, "rice")
        huff = 1 + len(huffman_block(gaps, k))
        if huff < best[1]:
            best = (kind, huff, "huffman")
    return best


@st.composite
def masks(draw):
    k = draw(st.integers(1, 3000))
    p = draw(st.sampled_from([0.0005, 0.01, 0.1, 0.5, 0.9, 0.99, 0.9995]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    if draw(st.booleans()):  # clustered: runs of random lengths
        lengths = rng.geometric(min(0.5, 5.0 / k) if k > 10 else 0.5, size=k)
        values = np.resize([True, False], lengths.size)
        return np.repeat(values, lengths)[:k].copy()
    return rng.random(k) < p


@settings(max_examples=120, deadline=None)
@given(masks())
def test_zeromap_plan_is_the_smallest_form_built(mask):
    kind, size, form = zeromap_plan(mask)[:3]
    assert (kind, size, form) == _reference_plan(mask)
    assert len(zeromap_block(mask)[1]) == size


@settings(max_examples=80, deadline=None)
@given(masks())
def test_zeromap_plan_given_the_positions_is_the_same_plan(mask):
    """The caller's positions change nothing; the Rice parameter the plan carries is the
    one that sizes the block (:func:`rice_parameter` of the marked positions' gaps)."""
    plan = zeromap_plan(mask)
    given = zeromap_plan(mask, np.flatnonzero(mask))
    assert given[:3] == plan[:3] and given[4] == plan[4]
    assert (given[3] is None) == (plan[3] is None)
    if plan[3] is not None:
        assert np.array_equal(given[3], plan[3])
    if plan[2] == "rice":
        r, size = rice_parameter(run_lengths(plan[3]))
        assert plan[4] == r and plan[1] == 1 + size
    else:
        assert plan[4] == -1


@settings(max_examples=120, deadline=None)
@given(
    st.lists(st.integers(1, 500), min_size=1, max_size=40),
    st.sampled_from([64, 300, 70_000]),
)
def test_huffman_lower_bound_never_exceeds_the_block(freqs, alphabet):
    symbols = np.repeat(np.arange(len(freqs)), freqs)
    counts = np.bincount(symbols)
    bound = huffman_block_lower_bound(counts, symbols.size, max(alphabet, len(freqs)))
    assert bound <= len(huffman_block(symbols, max(alphabet, len(freqs))))


def _coded(idx, levels, coder):
    c = entropy.code_indices(idx, np.ones(idx.size, bool), levels, coder, dominant_nonzero=True)
    return (c.entropy, c.zkind, c.zblock, c.sym_block, c.fill, c.fill2)


@st.composite
def two_level_streams(draw):
    """Paper-quantizer-like indices: two dominant levels either side of zero, the rest
    spread over the others, in runs or at random."""
    n = draw(st.integers(1024, 6000))
    levels = draw(st.integers(3, 16))
    first = draw(st.integers(0, levels - 2))
    share1 = draw(st.floats(0.4, 0.999))
    share2 = draw(st.floats(0.0, 1.0 - share1))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    u = rng.random(n)
    idx = rng.integers(0, levels, n)
    idx[u < share1 + share2] = first + 1
    idx[u < share1] = first
    return idx.astype(np.int64), levels


@settings(max_examples=80, deadline=None)
@given(two_level_streams())
def test_skipping_fill2_changes_no_choice(case):
    idx, levels = case
    pruned = _coded(idx, levels, "huffman")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(entropy, "_fill2_loses", lambda *a, **k: False)
        full = _coded(idx, levels, "huffman")
    assert pruned == full


def test_fill2_is_skipped_where_it_loses_and_built_where_it_wins():
    rng = np.random.default_rng(3)
    n, levels = 20_000, 14
    calls = []
    real = entropy._fill2_loses

    def spy(*a, **k):
        calls.append(real(*a, **k))
        return calls[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(entropy, "_fill2_loses", spy)
        # one level holds 99 %: fill codes the rest in a few bytes, fill2's selector alone
        # is 2.5 kB
        idx = np.where(rng.random(n) < 0.99, 6, rng.integers(0, levels, n))
        assert _coded(idx, levels, "huffman")[4] == 7  # fill, level 6
        # 51 % and 47 % on two levels: the selector is what wins
        u = rng.random(n)
        idx = np.where(u < 0.51, 6, np.where(u < 0.98, 7, rng.integers(0, levels, n)))
        assert _coded(idx, levels, "huffman")[5] == 8  # fill2, level 7
        # under auto (rANS sizes are estimates) nothing is skipped
        idx = np.where(rng.random(n) < 0.99, 6, rng.integers(0, levels, n))
        _coded(idx, levels, "auto")
    assert calls == [True, False, False]
