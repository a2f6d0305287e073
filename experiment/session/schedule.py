"""The trial schedule: a pure function of the protocol, the participant id and the session.

:func:`build_schedule` expands a :class:`~experiment.protocol.model.Protocol` into the full list of
trials of one session, practice trials first, and nothing else influences the result: the
random numbers come from :class:`StableRandom`, seeded by SHA-256 of (study seed, participant
id, session). It never touches global random state, and it gives the same numbers on every
platform and every Python/NumPy version, so a crashed session can be resumed and a study
re-run exactly (PsychoPy's ``seed`` discipline, AxoPy's Design -> Block -> Trial layers).

Design rules (Okamoto & Yamada 2013 rated pairs of an uncompressed and a compressed texture;
controls pair the uncompressed texture with itself):

* every compressed condition appears ``design.repetitions`` times, every control
  ``controls.per_texture`` times;
* the two pair orders (``reference_first``, ``compressed_first``) are balanced exactly per
  condition. With an odd count the one extra presentation goes to the order given by
  :func:`surplus_order`: it alternates between consecutive conditions, between
  participants whose ids end in consecutive numbers (P01, P02 ...) and between a
  participant's consecutive sessions, so it is balanced across all three;
* ``repetition`` counts a condition's presentations in the order they are given (1 is the
  first presented), separately for the practice and the main trials;
* blocks: ``none`` (one shuffled block), ``repetition`` (repetition r of every condition in
  block r) or ``texture`` (one block per texture, in a random order); a break of
  ``design.break_s`` precedes every block but the first;
* ``design.no_repeat``: within a block the same condition never comes twice in a row; the
  order is drawn step by step among the choices that keep the rest feasible, each with a
  probability proportional to its remaining count;
* ``design.practice_trials`` practice trials (block 0) come first, drawn from the conditions
  without replacement while possible; with ``design.practice_anchors`` the first two are the
  ends of the scale, a control and the most compressed condition of one texture.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, TypeVar

from experiment.errors import ProtocolError
from experiment.protocol.model import Condition, Protocol
from experiment.session.records import PLANNED_COLUMNS

__all__ = [
    "StableRandom",
    "Trial",
    "build_schedule",
    "estimate_duration_s",
    "participant_number",
    "stable_seed",
    "surplus_order",
    "with_sizes",
]

REFERENCE_FIRST = "reference_first"
COMPRESSED_FIRST = "compressed_first"
T = TypeVar("T")


# --------------------------------------------------------------------------- random numbers


def stable_seed(*parts: object) -> bytes:
    """SHA-256 of the parts (as text, unit-separated): a stable, platform-free seed."""
    text = "\x1f".join(str(p) for p in parts)
    return hashlib.sha256(text.encode("utf-8")).digest()


class StableRandom:
    """A tiny deterministic generator: SHA-256 in counter mode.

    Unlike :mod:`random` and NumPy's ``Generator`` methods, its output is fixed by this code
    alone, so a schedule never changes with a library upgrade.

    Parameters
    ----------
    *parts : object
        Seed material, hashed with :func:`stable_seed`.
    """

    def __init__(self, *parts: object) -> None:
        self._key = stable_seed("vibrotex-schedule/1", *parts)
        self._counter = 0
        self._pool: list[int] = []

    def _u64(self) -> int:
        if not self._pool:
            block = hashlib.sha256(self._key + self._counter.to_bytes(8, "little")).digest()
            self._counter += 1
            self._pool = [int.from_bytes(block[i : i + 8], "little") for i in (24, 16, 8, 0)]
        return self._pool.pop()

    def below(self, n: int) -> int:
        """Uniform integer in ``[0, n)`` (rejection sampling, no modulo bias)."""
        if n <= 0:
            raise ValueError("n must be positive")
        limit = (1 << 64) - ((1 << 64) % n)
        while True:
            x = self._u64()
            if x < limit:
                return x % n

    def shuffle(self, items: list[T]) -> list[T]:
        """Shuffle ``items`` in place (Fisher-Yates) and return it."""
        for i in range(len(items) - 1, 0, -1):
            j = self.below(i + 1)
            items[i], items[j] = items[j], items[i]
        return items


# --------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class Trial:
    """One planned trial: a trial record (``data_schema/trial.schema.json``) without the
    response fields, plus what the runner needs (break before it, the two stimulus ids).

    ``data_size_ratio`` is None until sizes are known (:func:`with_sizes`), except for
    controls (1.0).
    """

    study: str
    subject: str
    session: int
    trial: int
    block: int
    texture: str
    method: str
    levels: int | None
    shift_db: float | None
    data_size_ratio: float | None
    pair_order: str
    is_control: bool
    is_practice: bool
    condition: str
    repetition: int
    stimulus_a: str
    stimulus_b: str
    quantizer: str | None
    reference_id: str = ""
    compressed_id: str = ""
    break_before_s: float = 0.0

    def record(self) -> dict[str, Any]:
        """The planned trial record: exactly the schema's non-response fields."""
        d = asdict(self)
        return {k: d[k] for k in PLANNED_COLUMNS}


def participant_number(participant_id: str) -> int | None:
    """The trailing number of a participant id (``"P07"`` -> 7), or None."""
    m = re.search(r"(\d+)$", participant_id)
    return int(m.group(1)) if m else None


def surplus_order(
    protocol: Protocol, participant_id: str, condition_index: int, session: int = 1
) -> str:
    """Pair order that gets the extra presentation when a condition's count is odd.

    ``reference_first`` when (participant number + condition index + session - 1) is even,
    else ``compressed_first``. Ids without a trailing number use one stable hash bit instead
    of the participant number. Consecutive conditions alternate, and so do consecutively
    numbered participants and a participant's consecutive sessions: the tie is broken
    evenly across conditions, participants and the sessions the analysis pools (session 1
    as before sessions were part of the rule).
    """
    num = participant_number(participant_id)
    if num is None:
        num = StableRandom(protocol.seed, participant_id, "surplus").below(2)
    parity = (num + condition_index + session - 1) % 2
    return REFERENCE_FIRST if parity == 0 else COMPRESSED_FIRST


def _feasible(counts: Mapping[str, int], last: str | None) -> bool:
    """Can these condition counts be ordered with no two equal neighbours, not starting
    with ``last``?"""
    total = sum(counts.values())
    if total == 0:
        return True
    if max(counts.values()) > (total + 1) // 2:
        return False
    return last is None or counts.get(last, 0) <= total // 2


def _order_no_repeat(
    items: list[tuple[str, T]], order: Sequence[str], rng: StableRandom, last: str | None
) -> list[tuple[str, T]]:
    """Order (condition, item) pairs so that no condition repeats; uniform among the
    choices that keep the rest feasible, weighted by remaining counts."""
    pools: dict[str, list[tuple[str, T]]] = {}
    for it in items:
        pools.setdefault(it[0], []).append(it)
    counts = {c: len(v) for c, v in pools.items()}
    if not _feasible(counts, last):
        last = None
    if not _feasible(counts, None):
        cid = max(counts, key=lambda c: counts[c])
        raise ProtocolError(
            f"design.no_repeat: impossible: {cid} occurs {counts[cid]} times in a block of "
            f"{sum(counts.values())} trials"
        )
    keys = [c for c in order if c in counts]
    out: list[tuple[str, T]] = []
    total = len(items)
    while len(out) < len(items):
        choices = _feasible_choices(counts, keys, last, total)
        pick = _weighted_pick(choices, [counts[c] for c in choices], rng)
        counts[pick] -= 1
        total -= 1
        out.append(pools[pick].pop())
        last = pick
    return out


def _feasible_choices(
    counts: Mapping[str, int], keys: Sequence[str], last: str | None, total: int
) -> list[str]:
    """The conditions (in ``keys`` order) that may come next: not ``last``, and leaving
    counts that can still be ordered without repeats (:func:`_feasible`, in O(1) each)."""
    m1, n1, m2 = _top_two(counts, keys)
    rest = total - 1
    choices = []
    for c in keys:
        v = counts[c]
        if v == 0 or c == last:
            continue
        new_max = m1 if (v != m1 or n1 > 1) else max(m1 - 1, m2)
        if new_max <= (rest + 1) // 2 and v - 1 <= rest // 2:
            choices.append(c)
    return choices


def _top_two(counts: Mapping[str, int], keys: Sequence[str]) -> tuple[int, int, int]:
    """(largest count, how many conditions have it, largest smaller count)."""
    m1 = n1 = m2 = 0
    for c in keys:
        v = counts[c]
        if v > m1:
            m1, n1, m2 = v, 1, m1
        elif v == m1:
            n1 += 1
        elif v > m2:
            m2 = v
    return m1, n1, m2


def _weighted_pick(choices: Sequence[str], weights: Sequence[int], rng: StableRandom) -> str:
    """One of ``choices`` with probability proportional to its weight (one draw of ``rng``)."""
    r = rng.below(sum(weights))
    for cand, w in zip(choices, weights, strict=True):
        if r < w:
            return cand
        r -= w
    return choices[-1]


def _closed_form_ratio(cond: Condition) -> float | None:
    """Paper accounting where it needs no encoding: 1 for controls, log2(L)/16 for L levels."""
    if cond.is_control:
        return 1.0
    if cond.method in ("linear", "log"):
        return math.log2(int(cond.levels or 2)) / 16.0
    return None


#: A planned presentation: (condition id, (repetition, pair order)).
_Item = tuple[str, tuple[int, str]]


def build_schedule(
    protocol: Protocol,
    participant_id: str,
    session: int = 1,
    *,
    stimulus_ids: Mapping[str, tuple[str, str]] | None = None,
    sizes: Mapping[str, float] | None = None,
) -> list[Trial]:
    """Expand a protocol into the trials of one session.

    The steps, each drawing from one :class:`StableRandom` in this order: the pair orders of
    every condition (:func:`_instances`), the blocks (:func:`_blocks`), the practice trials
    (:func:`_practice`) and the order within each block (:func:`_sequence`); then the trial
    records (:func:`_trials`).

    Parameters
    ----------
    protocol : Protocol
    participant_id : str
        Non-empty; the same id always gives the same schedule.
    session : int
        Session number (1-based); part of the seed material.
    stimulus_ids : mapping, optional
        Condition id -> (reference id, compressed id). Default:
        :func:`experiment.session.stimuli.stimulus_ids` (content hashes; loads the textures once).
    sizes : mapping, optional
        Stimulus id -> data-size ratio (paper accounting), e.g. from
        :func:`experiment.session.stimuli.prepare`. Without it, ratios known in closed form are
        filled (controls 1, quantization log2(L)/16) and threshold methods get None.

    Returns
    -------
    list of Trial
        Practice trials (block 0) first, then blocks 1..B; ``trial`` numbers 1..n.
    """
    _check_session_ids(participant_id, session)
    if stimulus_ids is None:
        from experiment.session.stimuli import stimulus_ids as _ids

        stimulus_ids = _ids(protocol)
    rng = StableRandom(protocol.seed, participant_id, session)
    instances = _instances(protocol, participant_id, rng, session)
    blocks = _blocks(protocol, instances, rng)
    practice = _practice(protocol.conditions, protocol.design, rng)
    sequence = _sequence(practice, blocks, protocol, rng)
    return _trials(protocol, participant_id, session, sequence, stimulus_ids, sizes)


def _check_session_ids(participant_id: str, session: int) -> None:
    """Refuse participant ids and session numbers that cannot name files or seed a schedule."""
    if not isinstance(participant_id, str) or not participant_id.strip():
        raise ProtocolError("participant id must be a non-empty string")
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", participant_id):
        raise ProtocolError(
            f"participant id {participant_id!r}: use letters, digits, '-' and '_' (at most 64)"
        )
    if not isinstance(session, int) or session < 1:
        raise ProtocolError(f"session must be a positive integer, got {session!r}")


def _instances(
    protocol: Protocol, participant_id: str, rng: StableRandom, session: int = 1
) -> list[_Item]:
    """Every presentation of every condition, its pair orders balanced exactly (the odd one
    out by :func:`surplus_order`) and shuffled; numbered 1..count (the blocks of
    ``blocks: repetition`` follow these numbers; the records number the presentations again
    in the order they are given, :func:`_trials`)."""
    instances: list[_Item] = []
    for idx, c in enumerate(protocol.conditions):
        half = c.count // 2
        orders = [REFERENCE_FIRST] * half + [COMPRESSED_FIRST] * half
        if c.count % 2:
            orders.append(surplus_order(protocol, participant_id, idx, session))
        rng.shuffle(orders)
        instances += [(c.id, (r + 1, o)) for r, o in enumerate(orders)]
    return instances


def _blocks(protocol: Protocol, instances: list[_Item], rng: StableRandom) -> list[list[_Item]]:
    """Split the presentations into blocks (``design.blocks``); empty blocks are dropped."""
    by_id = {c.id: c for c in protocol.conditions}
    mode = protocol.design["blocks"]
    blocks: list[list[_Item]]
    if mode == "texture":
        tex_order = rng.shuffle([t.id for t in protocol.textures])
        blocks = [[it for it in instances if by_id[it[0]].texture == t] for t in tex_order]
    elif mode == "repetition":
        n_blocks = int(protocol.design["repetitions"])
        blocks = [[] for _ in range(n_blocks)]
        for it in instances:
            c = by_id[it[0]]
            blocks[(it[1][0] - 1) * n_blocks // c.count].append(it)
    else:
        blocks = [list(instances)]
    return [b for b in blocks if b]


def _practice(
    conditions: Sequence[Condition], design: Mapping[str, Any], rng: StableRandom
) -> list[_Item]:
    """``design.practice_trials`` practice presentations: distinct conditions while possible
    (no condition twice in a row across rounds), alternating pair orders; with
    ``design.practice_anchors`` the first two are the ends of the scale (:func:`_anchors`)."""
    order = [c.id for c in conditions]
    n_practice = int(design["practice_trials"])
    practice: list[_Item] = []
    seen: dict[str, int] = {}
    first_order = rng.below(2)
    anchors = _anchors(conditions, rng) if design.get("practice_anchors") else []
    while len(practice) < n_practice:
        pool = anchors if anchors else rng.shuffle(list(order))
        if not anchors and practice and len(practice) <= 2 and design.get("practice_anchors"):
            # the round after the anchors: the other conditions first (distinct while possible)
            used = {cid for cid, _ in practice}
            pool = [c for c in pool if c not in used] + [c for c in pool if c in used]
        anchors = []
        if practice and len(pool) > 1 and pool[0] == practice[-1][0]:
            pool.append(pool.pop(0))
        for cid in pool[: n_practice - len(practice)]:
            seen[cid] = seen.get(cid, 0) + 1
            o = REFERENCE_FIRST if (len(practice) + first_order) % 2 == 0 else COMPRESSED_FIRST
            practice.append((cid, (seen[cid], o)))
    return practice


def _anchors(conditions: Sequence[Condition], rng: StableRandom) -> list[str]:
    """The two ends of the scale for the practice, in a random order: the control of a
    texture drawn at random among those with a control, and that texture's most compressed
    condition (the smallest data size in closed form, log2(L)/16; a threshold method,
    whose size needs encoding, by its largest b0). Empty if no texture has both."""
    textures = sorted({c.texture for c in conditions if c.is_control})
    choices = [t for t in textures if any(c.texture == t and not c.is_control for c in conditions)]
    if not choices:
        return []
    tex = choices[rng.below(len(choices))]
    control = next(c.id for c in conditions if c.texture == tex and c.is_control)
    compressed = [c for c in conditions if c.texture == tex and not c.is_control]

    def severity(c: Condition) -> tuple[float, float]:
        ratio = _closed_form_ratio(c)
        return (ratio if ratio is not None else 1.0, -float(c.shift_db or 0.0))

    strongest = min(compressed, key=severity).id
    return rng.shuffle([control, strongest])


def _sequence(
    practice: list[_Item], blocks: list[list[_Item]], protocol: Protocol, rng: StableRandom
) -> list[tuple[int, _Item]]:
    """(block, presentation) in session order: practice as block 0, then each block shuffled
    (or ordered without repeats, also across a block boundary, with ``design.no_repeat``)."""
    order = [c.id for c in protocol.conditions]
    sequence: list[tuple[int, _Item]] = [(0, it) for it in practice]
    last: str | None = practice[-1][0] if practice else None
    for b, items in enumerate(blocks, start=1):
        if protocol.design["no_repeat"]:
            ordered = _order_no_repeat(items, order, rng, last)
        else:
            ordered = rng.shuffle(list(items))
        sequence += [(b, it) for it in ordered]
        last = ordered[-1][0]
    return sequence


def _trials(
    protocol: Protocol,
    participant_id: str,
    session: int,
    sequence: Sequence[tuple[int, _Item]],
    stimulus_ids: Mapping[str, tuple[str, str]],
    sizes: Mapping[str, float] | None,
) -> list[Trial]:
    """The trial records, numbered 1..n: each pair in its order (A, B), the data-size ratio
    where known, ``design.break_s`` before every block but the first, and ``repetition``
    counting each condition's presentations in the order they are given (the practice and
    the main trials each from 1)."""
    by_id = {c.id: c for c in protocol.conditions}
    trials: list[Trial] = []
    prev_block = 0
    given: dict[tuple[bool, str], int] = {}
    for n, (b, (cid, (_, pair_order))) in enumerate(sequence, start=1):
        c = by_id[cid]
        rep = given[b == 0, cid] = given.get((b == 0, cid), 0) + 1
        ref, comp = stimulus_ids[cid]
        a, bb = (ref, comp) if pair_order == REFERENCE_FIRST else (comp, ref)
        ratio = sizes.get(comp) if sizes is not None else None
        if ratio is None:
            ratio = _closed_form_ratio(c)
        brk = float(protocol.design["break_s"]) if b > 1 and b != prev_block else 0.0
        prev_block = b
        trials.append(
            Trial(
                study=protocol.study,
                subject=participant_id,
                session=session,
                trial=n,
                block=b,
                texture=c.texture,
                method=c.method,
                levels=c.levels,
                shift_db=c.shift_db,
                data_size_ratio=ratio,
                pair_order=pair_order,
                is_control=c.is_control,
                is_practice=b == 0,
                condition=cid,
                repetition=rep,
                stimulus_a=a,
                stimulus_b=bb,
                quantizer=c.quantizer,
                reference_id=ref,
                compressed_id=comp,
                break_before_s=brk,
            )
        )
    return trials


def with_sizes(trials: Sequence[Trial], sizes: Mapping[str, float]) -> list[Trial]:
    """Fill ``data_size_ratio`` from stimulus id -> ratio (paper accounting)."""
    out = []
    for t in trials:
        r = sizes.get(t.compressed_id)
        out.append(replace(t, data_size_ratio=float(r)) if r is not None else t)
    return out


def trial_duration_s(protocol: Protocol) -> float:
    """Expected duration of one trial.

    Sequential: 2 stimulus_s + isi_s + expected_response_s + iti_s. Free exploration:
    expected_response_s (capped by time_limit_s) + iti_s.
    """
    p = protocol.presentation
    if p["mode"] == "free":
        explore = float(p["expected_response_s"])
        if p["time_limit_s"] is not None:
            explore = min(explore, float(p["time_limit_s"]))
        return explore + float(p["iti_s"])
    return (
        2 * float(p["stimulus_s"])
        + float(p["isi_s"])
        + float(p["expected_response_s"])
        + float(p["iti_s"])
    )


def estimate_duration_s(protocol: Protocol, trials: Sequence[Trial]) -> float:
    """Estimated session duration: every trial (:func:`trial_duration_s`) plus breaks.

    Device uploads and instructions are not counted.
    """
    return len(trials) * trial_duration_s(protocol) + sum(t.break_before_s for t in trials)
