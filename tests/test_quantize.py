"""Quantizers: the paper's formula, the mid-tread variant and log quantization."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from experiment.codec.quantize import dequantize, max_error, quantize
from experiment.errors import CodecError

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
arrays = hnp.arrays(np.float64, st.integers(1, 200), elements=finite)


def paper_reference(c: list[float], levels: int) -> list[float]:
    """The paper's linear quantization written out scalar by scalar (independent of numpy)."""
    cmin, cmax = min(c), max(c)
    step = (cmax - cmin) / (levels - 1)
    if step == 0:
        return list(c)
    return [cmin + math.floor((v - cmin) / step + 0.5) * step for v in c]


@settings(max_examples=200, deadline=None)
@given(arrays, st.integers(2, 300))
def test_paper_linear_matches_the_formula_and_its_error_bound(c, levels):
    idx, qp = quantize(c, levels, "paper")
    q = dequantize(idx, qp)
    assert idx.min() >= 0 and idx.max() <= levels - 1
    np.testing.assert_allclose(
        q, paper_reference(c.tolist(), levels), rtol=0, atol=1e-9 * (1 + np.ptp(c))
    )
    bound, kind = max_error(qp)
    assert kind == "abs"
    # as for mid-tread: a spread below the smallest normal float has a step of 0 (below)
    slack = 1e-12 * np.abs(c).max() + np.finfo(np.float64).tiny
    assert np.all(np.abs(q - c) <= bound * (1 + 1e-9) + slack)


def test_paper_levels_hit_min_and_max():
    c = np.array([-2.0, -0.3, 0.1, 5.0])
    idx, qp = quantize(c, 4, "paper")
    assert qp.step == pytest.approx(7.0 / 3)
    assert idx.tolist() == [0, 1, 1, 3]
    assert dequantize(idx, qp)[[0, 3]].tolist() == [-2.0, pytest.approx(5.0)]


TINY = np.finfo(np.float64).tiny


@settings(max_examples=200, deadline=None)
@given(arrays, st.integers(3, 300))
def test_midtread_has_zero_as_a_level_and_bounded_error(c, levels):
    idx, qp = quantize(c, levels, "midtread")
    q = dequantize(idx, qp)
    assert idx.min() >= 0 and idx.max() <= levels - 1
    # A spread below the smallest normal float (e.g. [5e-324, 0]) has a step that underflows to 0
    # and is coded as a constant spectrum: its error is below TINY, not below step / 2.
    slack = 1e-12 * np.abs(c).max() + TINY
    assert np.all(np.abs(q - c) <= qp.step / 2 * (1 + 1e-9) + slack)
    if qp.step > 0 and c.min() <= 0 <= c.max():
        small = np.abs(c) < qp.step / 2 * (1 - 1e-9)
        assert np.all(q[small] == 0.0)  # exactly zero, not merely small


def test_midtread_needs_three_levels():
    with pytest.raises(CodecError, match="3 <= L"):
        quantize(np.array([1.0, -1.0]), 2, "midtread")


magnitudes = st.floats(1e-9, 1e6, allow_nan=False)
signed = st.builds(lambda m, s: m if s else -m, magnitudes, st.booleans())


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.float64, st.integers(1, 200), elements=signed), st.integers(2, 64))
def test_log_keeps_signs_and_bounds_the_log_error(c, levels):
    idx, qp = quantize(c, levels, "log")
    q = dequantize(idx, qp)
    assert np.all(np.sign(q) == np.sign(c))
    bound, kind = max_error(qp)
    assert kind == "log"
    assert np.all(np.abs(np.log(np.abs(q)) - np.log(np.abs(c))) <= bound * (1 + 1e-9) + 1e-9)
    # index order follows value order
    order = np.argsort(c, kind="stable")
    assert np.all(np.diff(idx[order]) >= 0)
    n_neg = int((c < 0).sum())
    expect_neg = 0 if n_neg == 0 else levels if n_neg == c.size else levels // 2
    assert qp.n_neg == expect_neg


def test_log_level_split_and_geometric_spacing():
    c = np.array([-8.0, -2.0, -1.0, 1.0, 10.0, 100.0])
    idx, qp = quantize(c, 6, "log")  # 3 levels for each sign
    q = dequantize(idx, qp)
    np.testing.assert_allclose(q, [-8.0, -np.sqrt(8.0), -1.0, 1.0, 10.0, 100.0], rtol=1e-12)
    assert qp.n_neg == 3
    assert idx.tolist() == [0, 1, 2, 3, 4, 5]


def test_log_refuses_exact_zeros():
    with pytest.raises(CodecError, match="zero"):
        quantize(np.array([0.0, 1.0]), 4, "log")


@pytest.mark.parametrize("kind", ["paper", "midtread", "log"])
def test_constant_input_is_reproduced_exactly(kind):
    c = np.full(10, -3.25)
    idx, qp = quantize(c, 14, kind)
    np.testing.assert_array_equal(dequantize(idx, qp), c)


@pytest.mark.parametrize("levels", [1, 0, 65537])
def test_levels_out_of_range(levels):
    with pytest.raises(CodecError, match="L"):
        quantize(np.array([0.0, 1.0]), levels, "paper")


def test_65536_levels_is_nearly_lossless():
    c = np.random.default_rng(0).normal(size=5000)
    idx, qp = quantize(c, 65536, "paper")
    assert idx.max() == 65535
    assert np.abs(dequantize(idx, qp) - c).max() <= np.ptp(c) / 65535 / 2 * (1 + 1e-9)


def test_nan_is_refused():
    with pytest.raises(CodecError, match="NaN"):
        quantize(np.array([0.0, np.nan]), 4, "paper")


def _log_reference(c: np.ndarray, levels: int) -> list[int]:
    """Log indices by the module docstring's definition, one value at a time (pure Python:
    each sign's grid, then round-half-up and clip), against the branch-free quantizer."""
    negs = [math.log(-v) for v in c if v < 0]
    poss = [math.log(v) for v in c if v > 0]
    n_neg = levels if not poss else (0 if not negs else levels // 2)
    n_pos = levels - n_neg

    def grid(side, n):
        lo, hi = min(side), max(side)
        if n == 1 or hi == lo:
            return 0.5 * (lo + hi), hi - lo, True
        return lo, (hi - lo) / (n - 1), False

    out = []
    for v in c:
        side, n = (negs, n_neg) if v < 0 else (poss, n_pos)
        base, step, single = grid(side, n)
        j = 0 if single or step == 0 else math.floor((math.log(abs(v)) - base) / step + 0.5)
        j = min(max(j, 0), n - 1)
        out.append(n_neg - 1 - j if v < 0 else n_neg + j)
    return out


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.floats(-1e6, 1e6, allow_nan=False).filter(lambda v: abs(v) > 1e-12),
        min_size=1,
        max_size=60,
    ),
    st.integers(2, 64),
)
def test_branch_free_log_quantizer_matches_the_definition(values, levels):
    c = np.array(values)
    idx, qp = quantize(c, levels, "log")
    assert idx.tolist() == _log_reference(c, levels)


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 300), st.integers(0, 2**32 - 1))
def test_log_table_dequantization_is_bit_identical_to_the_formula(levels, seed):
    """Dequantization by table lookup gives the elementwise closed formula bit for bit."""
    rng = np.random.default_rng(seed)
    c = rng.standard_cauchy(500)
    idx, qp = quantize(c, levels, "log")
    i = idx.astype(np.float64)
    with np.errstate(over="ignore"):
        neg = -np.exp(qp.base + (qp.n_neg - 1 - i) * qp.step)
        pos = np.exp(qp.base2 + (i - qp.n_neg) * qp.step2)
    formula = np.where(idx < qp.n_neg, neg, pos)
    assert dequantize(idx, qp).tobytes() == formula.tobytes()


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=0, max_size=60),
    st.sampled_from([0.0, 6.0, 20.0, 60.0, 120.0, 1e4]),
)
def test_log_range_mask_matches_its_definition(values, range_db):
    """|C| >= max_s |C| 10^(-R/20) over the values of C's sign; zeros never (one at a time)."""
    from experiment.codec.quantize import within_log_range

    ratio = 10.0 ** (-range_db / 20.0)
    tops = {
        s: max((abs(v) for v in values if (v > 0) == s and v != 0), default=0.0)
        for s in (True, False)
    }
    expect = [v != 0 and abs(v) >= tops[v > 0] * ratio for v in values]
    assert within_log_range(np.array(values, dtype=np.float64), range_db).tolist() == expect


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 64), st.integers(0, 2**32 - 1), st.sampled_from([1025, 3000]))
def test_long_spectra_take_the_branch_free_path_with_the_same_indices(levels, seed, n):
    """Above the short-spectrum limit the branch-free quantizer runs: the definition again,
    and the short path's indices and parameters on the same values."""
    from experiment.codec.quantize import _log_short

    rng = np.random.default_rng(seed)
    c = rng.standard_cauchy(n) * 10.0 ** rng.uniform(-3, 3)
    c = c[c != 0.0]
    idx, qp = quantize(c, levels, "log")
    assert idx.tolist() == _log_reference(c, levels)
    short_idx, short_qp = _log_short(c, levels)
    assert short_idx.tolist() == idx.tolist() and short_qp == qp
