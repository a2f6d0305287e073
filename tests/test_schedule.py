"""The schedule: determinism, balance, counts, constraints (hypothesis properties)."""

from __future__ import annotations

import hashlib
import itertools
import math
import random
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from experiment.errors import ProtocolError
from experiment.protocol.model import Protocol, load_protocol, loads_protocol
from experiment.session.records import planned_errors
from experiment.session.schedule import (
    StableRandom,
    _feasible,
    build_schedule,
    estimate_duration_s,
    stable_seed,
    surplus_order,
    trial_duration_s,
    with_sizes,
)

REPO = Path(__file__).resolve().parents[1]
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def fake_ids(proto: Protocol) -> dict[str, tuple[str, str]]:
    """Stimulus ids without encoding: one reference per texture, one id per variant."""

    def h(s: str) -> str:
        return hashlib.sha256(s.encode()).hexdigest()[:16]

    return {
        c.id: (h(c.texture), h(c.texture) if c.is_control else h(c.id)) for c in proto.conditions
    }


def schedule(proto: Protocol, pid: str, session: int = 1):
    ids = fake_ids(proto)
    sizes = {comp: 0.1 for _, comp in ids.values()}
    return build_schedule(proto, pid, session, stimulus_ids=ids, sizes=sizes)


@st.composite
def protocols(draw) -> Protocol:
    textures = draw(
        st.lists(
            st.sampled_from(["wood", "sandpaper", "leather"]), min_size=1, max_size=3, unique=True
        )
    )
    levels = st.lists(st.integers(2, 20), min_size=1, max_size=4, unique=True)
    shifts = st.lists(st.integers(-6, 12), min_size=1, max_size=3, unique=True)
    conditions = {}
    if draw(st.booleans()):
        conditions["linear"] = {"levels": draw(levels)}
    if draw(st.booleans()):
        conditions["log"] = {"levels": draw(levels), "textures": [textures[0]]}
    if draw(st.booleans()) or not conditions:
        conditions["threshold"] = {"shift_db": draw(shifts)}
    if draw(st.booleans()):
        conditions["threshold+linear"] = {"shift_db": draw(shifts), "levels": draw(levels)}
    doc = {
        "format": "vibrotex-protocol/1",
        "study": {"name": "prop"},
        "textures": [{"id": t, "synthetic": t, "seed": i} for i, t in enumerate(textures)],
        "conditions": conditions,
        "controls": {"per_texture": draw(st.one_of(st.none(), st.integers(1, 5)))},
        "design": {
            "repetitions": draw(st.integers(1, 5)),
            "blocks": draw(st.sampled_from(["none", "repetition", "texture"])),
            "no_repeat": draw(st.booleans()),
            "practice_trials": draw(st.integers(0, 4)),
            "break_s": draw(st.sampled_from([0, 5, 30])),
        },
        "_anchors": draw(st.booleans()),
        "randomisation": {"seed": draw(st.integers(0, 2**32))},
    }
    if doc.pop("_anchors") and doc["design"]["practice_trials"] >= 2:
        doc["design"]["practice_anchors"] = True
    try:
        return loads_protocol(yaml.safe_dump(doc))
    except ProtocolError as exc:  # only no_repeat can be infeasible here
        assert "no_repeat" in str(exc), str(exc)
        doc["design"]["no_repeat"] = False
        return loads_protocol(yaml.safe_dump(doc))


pids = st.from_regex(r"[A-Za-z][A-Za-z0-9_-]{0,10}", fullmatch=True)


@SETTINGS
@given(protocols(), pids, st.integers(1, 3))
def test_deterministic_and_pure(proto, pid, session):
    py_state = random.getstate()
    np_state = np.random.get_state()  # noqa: NPY002 - checking it stays untouched
    a = schedule(proto, pid, session)
    b = schedule(proto, pid, session)
    assert a == b
    assert random.getstate() == py_state  # never touches global state
    assert np.array_equal(np.random.get_state()[1], np_state[1])  # noqa: NPY002


@pytest.mark.slow
@SETTINGS
@given(protocols(), pids)
def test_counts_numbering_and_records(proto, pid):
    trials = schedule(proto, pid)
    main = [t for t in trials if not t.is_practice]
    counts = Counter(t.condition for t in main)
    assert counts == {c.id: c.count for c in proto.conditions if c.count > 0}
    for c in proto.conditions:  # repetitions 1..count, each once, in the order presented
        reps = [t.repetition for t in main if t.condition == c.id]
        assert reps == list(range(1, c.count + 1))
        practice = [t.repetition for t in trials if t.is_practice and t.condition == c.id]
        assert practice == list(range(1, len(practice) + 1))
    assert [t.trial for t in trials] == list(range(1, len(trials) + 1))
    assert len(trials) == proto.n_trials()
    n_p = int(proto.design["practice_trials"])
    assert all(t.is_practice and t.block == 0 for t in trials[:n_p])
    assert not any(t.is_practice for t in trials[n_p:])
    for t in trials:
        assert planned_errors(t.record()) == []
        first, second = (t.reference_id, t.compressed_id)
        if t.pair_order == "compressed_first":
            first, second = second, first
        assert (t.stimulus_a, t.stimulus_b) == (first, second)
        assert t.is_control == (t.method == "none") == (t.stimulus_a == t.stimulus_b)


@SETTINGS
@given(protocols(), pids, st.integers(1, 4))
def test_pair_orders_balanced_exactly_per_condition(proto, pid, session):
    main = [t for t in schedule(proto, pid, session) if not t.is_practice]
    for idx, c in enumerate(proto.conditions):
        orders = Counter(t.pair_order for t in main if t.condition == c.id)
        ref, comp = orders["reference_first"], orders["compressed_first"]
        if c.count % 2 == 0:
            assert ref == comp
        else:
            extra = "reference_first" if ref > comp else "compressed_first"
            assert abs(ref - comp) == 1
            assert extra == surplus_order(proto, pid, idx, session)


@SETTINGS
@given(protocols(), pids, st.integers(1, 5))
def test_odd_counts_balance_across_consecutive_sessions(proto, pid, session):
    # the analysis pools a participant's sessions: two consecutive ones balance exactly
    pooled = [
        t for k in (session, session + 1) for t in schedule(proto, pid, k) if not t.is_practice
    ]
    for c in proto.conditions:
        orders = Counter(t.pair_order for t in pooled if t.condition == c.id)
        assert orders["reference_first"] == orders["compressed_first"]


@SETTINGS
@given(protocols(), st.integers(0, 10**6))
def test_odd_counts_balance_across_consecutive_participants(proto, n):
    a = [t for t in schedule(proto, f"P{2 * n}") if not t.is_practice]
    b = [t for t in schedule(proto, f"P{2 * n + 1}") if not t.is_practice]
    for c in proto.conditions:
        orders = Counter(t.pair_order for t in a + b if t.condition == c.id)
        assert orders["reference_first"] == orders["compressed_first"]


@SETTINGS
@given(protocols(), pids)
def test_blocks_breaks_and_no_repeat(proto, pid):
    trials = schedule(proto, pid)
    main = [t for t in trials if not t.is_practice]
    mode = proto.design["blocks"]
    blocks = [t.block for t in main]
    assert blocks == sorted(blocks)  # blocks are contiguous, in order
    n_blocks = len(set(blocks))
    if mode == "texture":
        assert n_blocks == len({t.texture for t in main})
        for b in set(blocks):
            assert len({t.texture for t in main if t.block == b}) == 1
    elif mode == "repetition":
        assert n_blocks <= proto.design["repetitions"]
        for c in proto.conditions:
            if c.count == proto.design["repetitions"]:  # repetition r sits in block r
                assert all(t.block == t.repetition for t in main if t.condition == c.id)
    else:
        assert n_blocks == (1 if main else 0)
    for prev, t in itertools.pairwise(trials):
        new_block = t.block != prev.block and not prev.is_practice
        assert (t.break_before_s > 0) == (new_block and proto.design["break_s"] > 0)
        if proto.design["no_repeat"] and t.block == prev.block and not t.is_practice:
            assert t.condition != prev.condition


@SETTINGS
@given(protocols())
def test_duration_estimate_closed_form(proto):
    trials = schedule(proto, "P1")
    p = proto.presentation
    per = 2 * p["stimulus_s"] + p["isi_s"] + p["expected_response_s"] + p["iti_s"]
    n_breaks = len({t.block for t in trials if not t.is_practice}) - 1
    expected = len(trials) * per + max(n_breaks, 0) * proto.design["break_s"]
    assert estimate_duration_s(proto, trials) == pytest.approx(expected)
    assert trial_duration_s(proto) == pytest.approx(per)


def test_participants_get_different_orders():
    proto = load_protocol(REPO / "protocols" / "okamoto2013-wood.yaml")
    orders = {tuple(t.condition for t in schedule(proto, f"P{i:02d}")) for i in range(12)}
    assert len(orders) == 12
    s2 = tuple(t.condition for t in schedule(proto, "P01", session=2))
    assert s2 != tuple(t.condition for t in schedule(proto, "P01"))


def test_study_seed_changes_the_order():
    text = (REPO / "protocols" / "demo.yaml").read_text()
    a = loads_protocol(text)
    b = loads_protocol(text.replace("  seed: 1\n\nanalysis", "  seed: 2\n\nanalysis"))
    assert b.seed == 2
    assert [t.condition for t in schedule(a, "P1")] != [t.condition for t in schedule(b, "P1")]


def test_default_stimulus_ids_are_content_hashes():
    proto = load_protocol(REPO / "protocols" / "demo.yaml")
    trials = build_schedule(proto, "P01")
    from experiment.session.stimuli import stimulus_ids

    ids = stimulus_ids(proto)
    for t in trials:
        assert (t.reference_id, t.compressed_id) == ids[t.condition]
    # linear sizes known in closed form (paper: log2(L)/16), threshold ones after prepare
    for t in trials:
        if t.method == "linear":
            assert t.data_size_ratio == pytest.approx(np.log2(t.levels) / 16)
        if t.method == "threshold":
            assert t.data_size_ratio is None
    filled = with_sizes(trials, {t.compressed_id: 0.01 for t in trials if t.method == "threshold"})
    assert all(t.data_size_ratio == 0.01 for t in filled if t.method == "threshold")


@pytest.mark.parametrize("pid", ["", "a b", "x" * 65, "../etc", "P/1"])
def test_bad_participant_ids(pid):
    proto = load_protocol(REPO / "protocols" / "demo.yaml")
    with pytest.raises(ProtocolError, match="participant id"):
        schedule(proto, pid)


# --------------------------------------------------------------------------- generator


def test_stable_random_matches_an_independent_implementation():
    rng = StableRandom(7, "P01", 1)
    key = hashlib.sha256("\x1f".join(["vibrotex-schedule/1", "7", "P01", "1"]).encode()).digest()
    assert key == stable_seed("vibrotex-schedule/1", 7, "P01", 1)
    words = []
    for counter in range(3):
        block = hashlib.sha256(key + counter.to_bytes(8, "little")).digest()
        words += [int.from_bytes(block[i : i + 8], "little") for i in range(0, 32, 8)]
    assert [rng._u64() for _ in range(12)] == words


def test_stable_random_below_is_uniform():
    rng = StableRandom("uniformity")
    draws = [rng.below(6) for _ in range(30000)]
    counts = np.bincount(draws, minlength=6)
    assert stats.chisquare(counts).pvalue > 1e-4
    assert set(draws) == set(range(6))


@given(st.lists(st.integers(), max_size=30), st.text(max_size=5))
def test_shuffle_is_a_permutation(items, seed):
    assert sorted(StableRandom(seed).shuffle(list(items))) == sorted(items)


def _arrangeable(counts: tuple[int, ...], last: int) -> bool:
    """Independent check by exhaustive search: is there an order with no equal neighbours
    whose first item is not ``last``?"""
    if sum(counts) == 0:
        return True
    for i, n in enumerate(counts):
        if n and i != last:
            rest = counts[:i] + (n - 1,) + counts[i + 1 :]
            if _arrangeable(rest, i):
                return True
    return False


@given(st.lists(st.integers(0, 5), min_size=1, max_size=4), st.integers(-1, 3))
def test_feasibility_rule_matches_exhaustive_search(counts, last_idx):
    keys = [f"c{i}" for i in range(len(counts))]
    cnt = dict(zip(keys, counts, strict=True))
    last = keys[last_idx] if 0 <= last_idx < len(keys) else None
    assert _feasible(cnt, last) == _arrangeable(tuple(counts), last_idx)


@SETTINGS
@given(protocols(), pids)
def test_anchored_practice_starts_with_the_ends_of_the_scale(proto, pid):
    """The design audit: with random practice 22 % of participants met an identical pair
    before the test trials; ``practice_anchors`` shows both ends first."""
    trials = schedule(proto, pid)
    practice = [t for t in trials if t.is_practice]
    assert len(practice) == int(proto.design["practice_trials"])
    if not proto.design.get("practice_anchors"):
        return
    first, second = practice[:2]
    tex = first.texture
    assert second.texture == tex and first.is_control != second.is_control
    strong = second if first.is_control else first
    compressed = [c for c in proto.conditions if c.texture == tex and not c.is_control]

    def size(c):  # an independent reading: quantization by L, truncation by its b0
        if c.method in ("linear", "log"):
            return (math.log2(c.levels) / 16, 0.0)
        return (1.0, -float(c.shift_db))

    assert size(proto.condition(strong.condition)) == min(size(c) for c in compressed)
    assert {first.pair_order, second.pair_order} == {"reference_first", "compressed_first"}
    # distinct conditions while possible (the review: the round after the anchors repeated
    # one of them in 27 of 300 schedules)
    ids = [t.condition for t in practice]
    assert len(set(ids)) == min(len(ids), len(proto.conditions))


def test_practice_anchors_need_two_practice_trials():
    doc = yaml.safe_load((REPO / "protocols" / "demo.yaml").read_text())
    doc["design"]["practice_trials"] = 1
    doc["design"]["practice_anchors"] = True
    with pytest.raises(ProtocolError, match="design.practice_anchors: needs practice_trials >= 2"):
        loads_protocol(yaml.safe_dump(doc), base_dir=REPO / "protocols")
    doc["design"]["practice_trials"] = 2
    proto = loads_protocol(yaml.safe_dump(doc), base_dir=REPO / "protocols")
    firsts = Counter(
        frozenset(t.condition for t in schedule(proto, f"P{i:02d}")[:2]) for i in range(40)
    )
    assert all(any(c.endswith("/none") for c in pair) for pair in firsts)  # always a control
