"""Consistency checks of a session's rows, for :mod:`analysis.load` (issue 10).

Small functions over one session's typed trial records and its metadata, each raising
:class:`~experiment.errors.InputError` with one line (the loader names the file and leaves
it out):

* :func:`check_rows`: every row agrees with itself (its condition id is the one its
  texture, method, levels and shift make; a control pair is method ``none``) and no
  presentation is recorded twice;
* :func:`check_against_metadata`: the rows agree with the session metadata (study,
  participant, number of trials, the protocol's condition catalogue);
* :func:`check_one_study`: a dataset holds one study (participant P01 of two studies is two
  people).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from experiment.errors import InputError

if TYPE_CHECKING:
    from analysis.load import SessionFile

__all__ = ["check_against_metadata", "check_one_study", "check_rows", "expected_condition"]


def expected_condition(rec: Mapping[str, Any]) -> str:
    """The condition id a row's texture, method, levels and shift make (the format of
    ``trial.schema.json``: ``wood/none``, ``wood/linear/L14``, ``wood/threshold/b4``,
    ``wood/threshold+log/b4-L14``)."""
    tex, method, levels, shift = rec["texture"], rec["method"], rec["levels"], rec["shift_db"]
    b = None if shift is None else (str(int(shift)) if float(shift).is_integer() else repr(shift))
    if method == "none":
        return f"{tex}/none"
    if method in ("linear", "log"):
        return f"{tex}/{method}/L{levels}"
    if method == "threshold":
        return f"{tex}/threshold/b{b}"
    return f"{tex}/{method}/b{b}-L{levels}"


def check_rows(records: Sequence[Mapping[str, Any]]) -> None:
    """Every row agrees with itself, and no presentation is recorded twice.

    A row's condition id must be the one its texture, method, levels and shift make, and a
    control pair (``is_control``) is method ``none``; among the completed non-practice rows,
    a (condition, repetition) occurs once (a copied row renumbered as another trial is
    still the same presentation).
    """
    seen: dict[tuple[str, int], int] = {}
    for rec in records:
        want = expected_condition(rec)
        if rec["condition"] != want:
            raise InputError(
                f"trial {rec['trial']}: condition {rec['condition']!r} contradicts the row's "
                f"texture, method, levels and shift ({want!r})"
            )
        if rec["is_control"] != (rec["method"] == "none"):
            raise InputError(f"trial {rec['trial']}: is_control contradicts method")
        if rec["is_practice"] or rec["status"] != "completed":
            continue
        key = (rec["condition"], rec["repetition"])
        if key in seen:
            raise InputError(
                f"trial {rec['trial']}: the same presentation as trial {seen[key]} "
                f"({key[0]}, repetition {key[1]}); a row is duplicated"
            )
        seen[key] = rec["trial"]


def check_against_metadata(records: Sequence[Mapping[str, Any]], meta: Mapping[str, Any]) -> None:
    """Rows agree with the session metadata: its study and participant, its number of
    trials, and the protocol's conditions (``conditions``: id, texture, method, levels,
    shift_db, count), where the metadata records them."""
    for key in ("study", "subject", "session"):
        if key in meta and records and records[0][key] != meta[key]:
            raise InputError(
                f"rows say {key} {records[0][key]!r}, the session metadata {meta[key]!r}"
            )
    n_trials = meta.get("n_trials")
    if isinstance(n_trials, int) and not isinstance(n_trials, bool):
        over = [r["trial"] for r in records if r["trial"] > n_trials]
        if over:
            raise InputError(f"trial {over[0]} beyond the session's {n_trials} trials")
    catalogue = meta.get("conditions")
    if not isinstance(catalogue, list):
        return
    by_id = {c.get("id"): c for c in catalogue if isinstance(c, dict)}
    for rec in records:
        c = by_id.get(rec["condition"])
        if c is None:
            raise InputError(
                f"trial {rec['trial']}: condition {rec['condition']!r} is not in the "
                "session's protocol"
            )
        for name in ("texture", "method", "levels", "shift_db"):
            if name in c and c[name] != rec[name]:
                raise InputError(
                    f"trial {rec['trial']}: {name} {rec[name]!r} differs from the "
                    f"protocol's {c[name]!r} for {rec['condition']}"
                )
        count = c.get("count")
        if isinstance(count, int) and not rec["is_practice"] and rec["repetition"] > count:
            raise InputError(
                f"trial {rec['trial']}: repetition {rec['repetition']} of {rec['condition']}, "
                f"which the protocol presents {count} time(s)"
            )


def check_one_study(sessions: Sequence[SessionFile]) -> None:
    """Refuse a dataset whose files belong to more than one study."""
    studies = Counter(s.study for s in sessions)
    if len(studies) > 1:
        shown = ", ".join(f"{s!r} ({n} file(s))" for s, n in studies.most_common())
        raise InputError(
            f"the dataset mixes studies {shown}; analyse one with --study NAME "
            "(participant ids of different studies are different people)"
        )
