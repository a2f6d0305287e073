"""Fuzzing the ``.vtc`` decoder with hypothesis (bounded examples; the long run is atheris,
``tests/fuzz/atheris_vtc.py``). Every input is decoded or refused with a CodecError."""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment.codec import bitstream
from fuzz.crafted import base_header, vtc_seeds
from fuzz.targets import decode_vtc, examples, mutate, resign

SEEDS = vtc_seeds()
FAST = settings(
    max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def test_every_seed_is_handled():
    outcomes = [decode_vtc(s) for s in SEEDS]
    assert outcomes.count("ok") >= 7  # the valid encodings decode
    assert "refused" in outcomes


@FAST
@given(st.binary(max_size=400))
def test_random_bytes(data):
    decode_vtc(data)
    decode_vtc(bitstream.MAGIC + data)
    decode_vtc(resign(bitstream.MAGIC + data))


@FAST
@given(st.sampled_from(range(len(SEEDS))), st.integers(0, 2**32 - 1))
def test_mutated_seeds_with_a_valid_crc(i, seed):
    decode_vtc(mutate(SEEDS[i], np.random.default_rng(seed)))


_FIELDS = st.fixed_dictionaries(
    {
        "kind": st.sampled_from(bitstream.KINDS),
        "method": st.sampled_from(bitstream.METHODS),
        "quantizer": st.sampled_from(bitstream.QUANTIZERS),
        "entropy": st.sampled_from(bitstream.ENTROPY),
        "zeromap": st.sampled_from(bitstream.ZEROMAPS),
        "n": st.integers(1, 1 << 26),
        "k": st.integers(0, 1 << 26),
        "m": st.integers(0, 1 << 26),
        "levels": st.integers(0, 70000),
        "n_neg": st.integers(0, 70000),
        "fill": st.integers(0, 65535),
        "velocity_mm_s": st.floats(allow_nan=True, allow_infinity=True),
        "shift_db": st.floats(allow_nan=True, allow_infinity=True),
        "base": st.floats(allow_nan=True, allow_infinity=True),
        "step": st.floats(allow_nan=True, allow_infinity=True),
    }
)


@FAST
@given(_FIELDS, st.binary(max_size=64), st.binary(max_size=256))
def test_structured_headers_with_arbitrary_sections(fields, zmap, symbols):
    """Every header field at every value (encoded by the writer itself), with any sections."""
    try:
        data = bitstream.pack(base_header(**fields), zmap, symbols)
    except (struct.error, ValueError):
        return  # the writer cannot even encode the value (out of the field's range)
    decode_vtc(data)
