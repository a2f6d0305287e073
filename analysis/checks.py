"""Checks of who answered and which presentation counts, for :mod:`analysis.load`.

Small functions over one session's records (a :class:`pandas.DataFrame` of typed trial
records) or over the loaded sessions (:class:`analysis.load.SessionFile`):

* :func:`completed_rows`: each trial by its completed row (or its last presentation);
* :func:`session_rows`: what the loader takes of each session (the rated rows, each trial's
  row, the skip counts, the responders, the practice flags), for many sessions at once;
* :func:`not_completed_counts` and :func:`skip_notes`: presentations that were skipped, timed
  out, faulted or aborted, counted per participant for the notes;
* :func:`trial_events` and :func:`trial_event_notes`: analysed trials whose pair was
  presented more than once or whose rating was undone and given again (``plays``, ``undos``,
  trial format 3), counted per participant for the notes;
* :func:`session_origin` and :func:`check_responders`: a session is ``people``, ``simulated``
  or ``mixed``, and a dataset may not mix them unless asked to;
* :func:`case_clashes`: participant ids that differ only in case;
* :func:`v1_notes`: what a trial-format-1 file could not record.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd

from experiment.errors import InputError

if TYPE_CHECKING:
    from analysis.load import SessionFile

__all__ = [
    "completed_rows",
    "completed_positions",
    "rated_rows",
    "not_completed_counts",
    "SessionRows",
    "session_rows",
    "skip_notes",
    "TrialEvents",
    "trial_events",
    "trial_event_notes",
    "session_origin",
    "check_responders",
    "case_clashes",
    "check_excluded",
    "planned_trials",
    "unfinished_notes",
    "v1_notes",
]


def completed_rows(df: pd.DataFrame) -> pd.DataFrame:
    """One row per trial of a session's records: its completed row, or (for a trial never
    completed) its last presentation; with a boolean column ``rated``. File order is kept.

    The rows pandas' stable sort by ``rated`` and ``groupby("trial").tail(1)`` would pick
    (:func:`completed_positions`)."""
    rated = rated_rows(df)
    return df.assign(rated=rated).iloc[completed_positions(df, rated)]


def rated_rows(df: pd.DataFrame) -> np.ndarray:
    """Which rows are rated presentations (status ``completed`` with a rating)."""
    status = df["status"].to_numpy(dtype=object)  # numpy's compare: no per-call string array
    return (status == "completed") & df["rating"].notna().to_numpy(bool)


def completed_positions(df: pd.DataFrame, rated: np.ndarray) -> np.ndarray:
    """Positions, ascending, of the row :func:`completed_rows` keeps of each trial: one
    sort of ``(trial, rated, position)`` and the last row of each trial."""
    if df.empty:
        return np.zeros(0, dtype=np.intp)
    codes = pd.factorize(df["trial"], use_na_sentinel=False)[0]
    order = np.lexsort((np.arange(codes.size), rated, codes))
    sorted_codes = codes[order]
    return np.sort(order[np.append(sorted_codes[1:] != sorted_codes[:-1], True)])


def not_completed_counts(df: pd.DataFrame) -> dict[str, int]:
    """Non-practice presentations that were not completed, by status (skipped, timeout ...)."""
    status = df["status"].to_numpy(dtype=object)
    mask = ~df["is_practice"].astype(bool).to_numpy() & (status != "completed")
    if not mask.any():
        return {}
    counts = Counter(str(v) for v in status[mask] if isinstance(v, str))
    return {k: counts[k] for k in sorted(counts)}


class SessionRows(NamedTuple):
    """What the loader takes of one session's frame (:func:`session_rows`)."""

    rated: np.ndarray  # rated_rows of the frame
    picked: np.ndarray  # completed_positions of the frame
    not_completed: dict[str, int]  # not_completed_counts of the frame
    responders: set[Any]  # the distinct values of its responder column
    practice: np.ndarray  # its is_practice column as booleans


def session_rows(rows: pd.DataFrame, sizes: Sequence[int]) -> list[SessionRows]:
    """:func:`rated_rows`, :func:`completed_positions`, :func:`not_completed_counts`, the
    responders and the practice flags of each of the non-empty session frames whose
    concatenation, in order, is ``rows`` (``sizes``: their lengths), from whole columns: one sort of
    ``(session, trial, rated, position)`` picks every session's trials (the trial codes
    number the whole dataset's values, so equal values within a session share a code, as
    each session's own codes would have it), then the columns are cut per session."""
    bounds = np.concatenate([[0], np.cumsum(np.asarray(sizes, dtype=np.intp))])
    owner = np.repeat(np.arange(len(sizes)), sizes)
    rated = rated_rows(rows)
    trial = pd.factorize(rows["trial"], use_na_sentinel=False)[0]
    order = np.lexsort((np.arange(trial.size), rated, trial, owner))
    last = np.ones(order.size, dtype=bool)  # the last row of each (session, trial)
    last[:-1] = (trial[order][1:] != trial[order][:-1]) | (owner[order][1:] != owner[order][:-1])
    picked = np.sort(order[last])
    cut = np.searchsorted(picked, bounds)
    status = rows["status"].to_numpy(dtype=object)
    practice = rows["is_practice"].astype(bool).to_numpy()
    skipped = np.flatnonzero(~practice & (status != "completed"))
    counts: list[Counter[str]] = [Counter() for _ in sizes]
    for k, v in zip(owner[skipped].tolist(), status[skipped].tolist(), strict=True):
        if isinstance(v, str):
            counts[k][v] += 1
    responders = rows["responder"].to_numpy(dtype=object)
    return [
        SessionRows(
            rated[a:b],
            picked[cut[k] : cut[k + 1]] - a,
            {s: counts[k][s] for s in sorted(counts[k])},
            set(pd.unique(responders[a:b])),
            practice[a:b],
        )
        for k, (a, b) in enumerate(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
    ]


def skip_notes(sessions: Sequence[SessionFile]) -> list[str]:
    """Per participant, the presentations that were not completed and the trials that never
    were (one note each; nothing for a participant who completed every presentation)."""
    by: dict[str, Counter[str]] = {}
    never: Counter[str] = Counter()
    for s in sessions:
        by.setdefault(s.subject, Counter()).update(s.not_completed)
        never[s.subject] += s.never_completed
    out = []
    for subject in sorted(by):
        counts = by[subject]
        n = sum(counts.values())
        if not n:
            continue
        parts = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        tail = (
            f"{never[subject]} trial(s) never completed, left out"
            if never[subject]
            else "each of those trials was completed later and is analysed by that row"
        )
        out.append(f"{subject}: {n} presentation(s) not completed ({parts}); {tail}")
    return out


class TrialEvents(NamedTuple):
    """What the rows of a session's analysed trials say happened before each rating."""

    replayed: int  # trials whose pair was presented more than once in the rated attempt
    rerated: int  # trials with a rating undone before the confirmed one
    undone: int  # the ratings undone before the confirmed ones, in all


def trial_events(df: pd.DataFrame, positions: np.ndarray) -> TrialEvents:
    """:class:`TrialEvents` of the rows at ``positions`` of a session's frame (its analysed
    trials' completed rows); a null ``plays`` or ``undos`` (not recorded) counts as nothing."""
    plays = pd.to_numeric(df["plays"], errors="coerce").to_numpy(dtype=float)[positions]
    undos = pd.to_numeric(df["undos"], errors="coerce").to_numpy(dtype=float)[positions]
    return TrialEvents(int((plays > 1).sum()), int((undos > 0).sum()), int(np.nansum(undos)))


def trial_event_notes(sessions: Sequence[SessionFile]) -> list[str]:
    """Per participant, the analysed trials that were replayed or re-rated (one note each;
    nothing for a participant with neither), then one note naming the sessions whose trial
    format (1 or 2) did not record them. The trials are analysed like the others."""
    by: dict[str, list[int]] = {}
    for s in sessions:
        if s.events is not None:
            counts = by.setdefault(s.subject, [0, 0, 0])
            for k, v in enumerate(s.events):
                counts[k] += v
    out = []
    for subject in sorted(by):
        replayed, rerated, undone = by[subject]
        if replayed or rerated:
            out.append(
                f"{subject}: {replayed} analysed trial(s) presented more than once before the "
                f"rating (plays > 1: replayed, or restarted after a pause), {rerated} re-rated "
                f"({undone} rating(s) undone before the confirmed one); analysed like the others"
            )
    old = [s for s in sessions if s.events is None]
    if old:
        names = [s.label() for s in old]
        shown = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        formats = " and ".join(sorted({str(s.format_version) for s in old}))
        out.append(
            f"{shown}: trial format {formats} does not record replays or undone ratings in its "
            "rows (plays and undos unknown)"
        )
    return out


def planned_trials(doc: Mapping[str, Any]) -> int | None:
    """The number of trials a session's metadata plans (``n_trials``), or None."""
    n = doc.get("n_trials")
    return n if isinstance(n, int) and not isinstance(n, bool) and n >= 0 else None


def unfinished_notes(sessions: Sequence[SessionFile]) -> list[str]:
    """One note for each session that completed fewer trials than it planned (interrupted,
    aborted, still running): its trials are analysed, and the note says how many it has, so
    a reader can judge a participant whose means rest on part of the design."""
    out = []
    for s in sessions:
        if s.planned_trials is not None and s.completed_trials < s.planned_trials:
            status = f", session status {s.status}" if s.status else ""
            out.append(
                f"{s.label()}: {s.completed_trials} of its {s.planned_trials} trials completed"
                f"{status}; the trials it has are analysed (--exclude {s.subject} leaves the "
                "participant out)"
            )
    return out


def check_excluded(exclude: Iterable[str], found: Iterable[str]) -> None:
    """Refuse ``--exclude`` ids that no data file has (a typo would exclude nobody)."""
    missing = sorted(set(exclude) - set(found))
    if missing:
        raise InputError(f"--exclude {', '.join(missing)}: no such participant in the dataset")


def session_origin(responders: Iterable[str]) -> str:
    """``people`` (keyboard answers only), ``simulated`` (no keyboard answer) or ``mixed``."""
    kinds = set(responders)
    if kinds and kinds <= {"keyboard"}:
        return "people"
    return "mixed" if "keyboard" in kinds else "simulated"


def _origin_label(s: SessionFile) -> str:
    """``P02 session 1 (simulated)``, or with the responders where they say more than the
    origin: ``P03 session 1 (mixed: keyboard+simulated)``."""
    who = "+".join(s.responders)
    return f"{s.label()} ({s.origin}{f': {who}' if who and who != s.origin else ''})"


def check_responders(
    sessions: Sequence[SessionFile], include_simulated: bool = False
) -> tuple[str, tuple[str, ...]]:
    """The dataset's origin and its simulated or mixed sessions; refuse a mixture.

    A dataset of people's sessions is ``people``; of simulated sessions only, ``simulated``.
    Simulated or mixed sessions beside people's (or any mixed session) are refused with
    :class:`InputError` naming them, unless ``include_simulated``: then the origin is
    ``mixed`` and they are returned to be named in the outputs.
    """
    sims = tuple(_origin_label(s) for s in sessions if s.origin != "people")
    people = sum(1 for s in sessions if s.origin == "people")
    mixed = any(s.origin == "mixed" for s in sessions)
    if not sims:
        return "people", ()
    if not people and not mixed:
        return "simulated", sims
    if not include_simulated:
        shown = ", ".join(sims[:3]) + (f" and {len(sims) - 3} more" if len(sims) > 3 else "")
        raise InputError(
            f"the dataset mixes {len(sims)} simulated or mixed session(s) ({shown}) with "
            f"{people} session(s) answered by people; analyse them apart, or pass "
            "--include-simulated to analyse them together (the outputs then name them)"
        )
    return "mixed", sims


def case_clashes(sessions: Sequence[SessionFile]) -> list[str]:
    """Participant ids that differ only in case (``P01`` and ``p01``): one warning each, since
    on a file system that ignores case their files are one and the same."""
    by: dict[str, set[str]] = {}
    for s in sessions:
        by.setdefault(s.subject.casefold(), set()).add(s.subject)
    return [
        f"participant ids {' and '.join(sorted(ids))} differ only in case; they are analysed "
        "as different participants"
        for ids in by.values()
        if len(ids) > 1
    ]


def v1_notes(meta: Mapping[str, Any], responder: str) -> list[str]:
    """What a format-1 file could not record, as warnings."""
    out = [
        f"trial format 1: attempts taken from the file order, responder {responder!r} from "
        "the session metadata"
    ]
    resumes = meta.get("resumes") or []
    if resumes and responder == "keyboard":
        out.append(
            f"trial format 1 session resumed {len(resumes)} time(s): who answered after a "
            "resume was not recorded"
        )
    return out
