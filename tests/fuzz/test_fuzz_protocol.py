"""Fuzzing the protocol loader with hypothesis (bounded examples; the long run is atheris,
``tests/fuzz/atheris_protocol.py``). Every input loads or is refused with one line."""

from __future__ import annotations

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz.crafted import PROTOCOL, protocol_seeds
from fuzz.targets import examples, load_protocol_text

SEEDS = protocol_seeds()
FAST = settings(
    max_examples=examples(60), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def test_every_seed_is_handled_and_only_the_valid_one_loads():
    assert [load_protocol_text(s) for s in SEEDS] == ["ok"] + ["refused"] * (len(SEEDS) - 1)


@FAST
@given(st.sampled_from(SEEDS), st.lists(st.tuples(st.integers(0, 2000), st.text(max_size=8))))
def test_edited_seeds(seed, edits):
    text = seed
    for pos, new in edits[:6]:
        pos = min(pos, len(text))
        text = text[:pos] + new + text[pos + len(new) :]
    load_protocol_text(text)


_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["/etc/passwd", "../x.csv", "~/x", "wav:///tmp/x", "spy://x?file=/tmp/y"]),
)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=20,
)
_SECTIONS = ["display", "textures", "codec", "conditions", "design", "presentation", "rating"]


@FAST
@given(st.sampled_from(_SECTIONS), _VALUES)
def test_any_value_in_any_section(section, value):
    doc = yaml.safe_load(PROTOCOL.format(file="own.csv"))
    doc[section] = value
    load_protocol_text(yaml.safe_dump(doc))


@FAST
@given(st.sampled_from(_SECTIONS), st.text(max_size=12), _VALUES)
def test_any_key_inside_a_section(section, key, value):
    doc = yaml.safe_load(PROTOCOL.format(file="own.csv"))
    part = doc.setdefault(section, {})
    if isinstance(part, dict):
        part[key] = value
    else:
        part.append({key: value})
    load_protocol_text(yaml.safe_dump(doc))
