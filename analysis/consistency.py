"""Consistency checks of a session's rows, for :mod:`analysis.load` (issue 10).

Small functions over one session's typed trial frame and its metadata, each raising
:class:`~experiment.errors.InputError` with one line (the loader names the file and leaves
it out):

* :func:`check_rows`: every row agrees with itself (its condition id is the one its
  texture, method, levels and shift make; a control pair is method ``none``) and no
  presentation is recorded twice;
* :func:`check_against_metadata`: the rows agree with the session metadata (study,
  participant, number of trials, the protocol's condition catalogue);
* :func:`check_one_study`: a dataset holds one study (participant P01 of two studies is two
  people);
* :func:`stimulus_clashes`: each condition was presented as one pair of stimuli in every
  session (a changed protocol, texture or codec gives the same condition id other stimuli);
* :func:`protocol_versions`: the versions of the protocol the sessions ran.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from experiment.errors import InputError

if TYPE_CHECKING:
    from analysis.load import SessionFile

__all__ = [
    "check_against_metadata",
    "check_one_study",
    "check_rows",
    "check_stimuli",
    "protocol_versions",
    "recorded_protocol_sha",
    "stimulus_clashes",
    "expected_condition",
    "flagged_sessions",
]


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


_COMBO = ["condition", "texture", "method", "levels", "shift_db"]


def _plain(value: Any) -> Any:
    """A frame cell as the record :func:`~experiment.session.records.parse_row` would give:
    NaN as None, numpy scalars as Python ones, a whole-number float level as an int."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _record(df: pd.DataFrame, pos: int) -> dict[str, Any]:
    """Row ``pos`` (by position) of a trial frame as a plain record."""
    return {k: _plain(v) for k, v in df.iloc[pos].items()}


def _combos(df: pd.DataFrame) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """The distinct (condition, texture, method, levels, shift) of the rows: each row's
    combination number and each combination's first record (a session holds a few dozen
    combinations, so the per-row checks run once per combination, not once per row).

    The records hold the :data:`_COMBO` columns only, read column by column (a row of the
    whole frame, ``df.iloc[pos]``, costs a cross-section of every column)."""
    codes = np.zeros(len(df), dtype=np.int64)
    for k in _COMBO:  # one code per combination, numbered in order of first appearance
        col = pd.factorize(df[k], use_na_sentinel=False)[0]
        codes = pd.factorize(codes * (int(col.max(initial=0)) + 1) + col)[0]
    firsts = np.unique(codes, return_index=True)[1]
    columns = {k: df[k].to_numpy(dtype=object)[firsts] for k in _COMBO}
    return codes, [{k: _plain(columns[k][j]) for k in _COMBO} for j in range(firsts.size)]


def _first(mask: np.ndarray) -> int | None:
    """Position of the first True, or None."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def check_rows(df: pd.DataFrame) -> None:
    """Every row agrees with itself, and no presentation is recorded twice.

    A row's condition id must be the one its texture, method, levels and shift make, and a
    control pair (``is_control``) is method ``none``; among the completed non-practice rows,
    a (condition, repetition) occurs once (a copied row renumbered as another trial is
    still the same presentation). The checks run on whole columns; the first row they flag
    is explained (its trial and what it contradicts).
    """
    if df.empty:
        return
    codes, combos = _combos(df)
    combo_ok = np.array([c["condition"] == expected_condition(c) for c in combos])
    bad_id = ~combo_ok[codes]
    bad_control = df["is_control"].to_numpy(bool) != (df["method"] == "none").to_numpy()
    pos = _first(bad_id | bad_control)
    if pos is not None:
        rec = _record(df, pos)
        if bad_id[pos]:
            raise InputError(
                f"trial {rec['trial']}: condition {rec['condition']!r} contradicts the row's "
                f"texture, method, levels and shift ({expected_condition(rec)!r})"
            )
        raise InputError(f"trial {rec['trial']}: is_control contradicts method")
    counted = ~df["is_practice"].to_numpy(bool) & (df["status"] == "completed").to_numpy()
    sub = df.loc[counted, ["condition", "repetition", "trial"]]
    dup = sub.duplicated(["condition", "repetition"], keep="first").to_numpy()
    pos = _first(dup)
    if pos is not None:
        cond, rep, trial = (_plain(v) for v in sub.iloc[pos])
        same = (sub["condition"] == cond).to_numpy() & (sub["repetition"] == rep).to_numpy()
        earlier = _plain(sub["trial"].iloc[_first(same)])
        raise InputError(
            f"trial {trial}: the same presentation as trial {earlier} "
            f"({cond}, repetition {rep}); a row is duplicated"
        )


#: The columns :func:`check_rows` reads.
_ROW_CHECK_COLUMNS = [*_COMBO, "is_control", "is_practice", "status", "repetition"]


def flagged_sessions(
    frames: Mapping[Any, pd.DataFrame], together: pd.DataFrame | None = None
) -> set[Any]:
    """The keys of the frames :func:`check_rows` may reject, found for all of them at once
    (``together``: the non-empty frames already concatenated in order, if the caller has it).

    The same checks as :func:`check_rows` on the concatenation of the frames (the
    combinations of the whole dataset checked once, the duplicate presentations keyed by
    frame as well), so that the loader calls :func:`check_rows`, for its message, only
    for the sessions flagged here; every frame :func:`check_rows` rejects is flagged
    (``tests/test_fast_load.py``). Should the columns not combine, every frame is flagged.
    """
    keys = [k for k, f in frames.items() if not f.empty]
    if not keys:
        return set()
    try:
        sizes = np.array([len(frames[k]) for k in keys])
        owner = np.repeat(np.arange(len(keys)), sizes)
        if any(c not in frames[k].columns for k in keys for c in _ROW_CHECK_COLUMNS):
            raise KeyError("a frame without a checked column")
        # the whole frames, then the columns (no copy of the columns per frame)
        if together is None:
            together = pd.concat([frames[k] for k in keys], ignore_index=True)
        rows = together[_ROW_CHECK_COLUMNS]
        codes, combos = _combos(rows)
        combo_ok = np.array([c["condition"] == expected_condition(c) for c in combos])
        bad = ~combo_ok[codes]
        bad |= rows["is_control"].to_numpy(bool) != (rows["method"] == "none").to_numpy()
        counted = ~rows["is_practice"].to_numpy(bool) & (rows["status"] == "completed").to_numpy()
        presented = pd.DataFrame(
            {
                "owner": owner[counted],
                "condition": rows["condition"].to_numpy(dtype=object)[counted],
                "repetition": rows["repetition"].to_numpy(dtype=object)[counted],
            }
        )
        bad[np.flatnonzero(counted)[presented.duplicated().to_numpy()]] = True
    except (TypeError, ValueError, KeyError):  # pragma: no cover - then check every frame
        return set(keys)
    return {keys[j] for j in np.unique(owner[bad]).tolist()}


def check_against_metadata(df: pd.DataFrame, meta: Mapping[str, Any]) -> None:
    """Rows agree with the session metadata: its study and participant, its number of
    trials, and the protocol's conditions (``conditions``: id, texture, method, levels,
    shift_db, count), where the metadata records them. Checked column-wise (once per
    distinct condition); the first row that disagrees is named."""
    if df.empty:
        return
    for key in ("study", "subject", "session"):
        first = _plain(df[key].iloc[0])
        if key in meta and first != meta[key]:
            raise InputError(f"rows say {key} {first!r}, the session metadata {meta[key]!r}")
    n_trials = meta.get("n_trials")
    if isinstance(n_trials, int) and not isinstance(n_trials, bool):
        pos = _first((df["trial"] > n_trials).to_numpy())
        if pos is not None:
            over = _plain(df["trial"].iloc[pos])
            raise InputError(f"trial {over} beyond the session's {n_trials} trials")
    catalogue = meta.get("conditions")
    if not isinstance(catalogue, list):
        return
    by_id = {c.get("id"): c for c in catalogue if isinstance(c, dict)}
    codes, combos = _combos(df)
    why = [_against(rec, by_id.get(rec["condition"])) for rec in combos]
    pos = _first(np.array([w is not None for w in why])[codes])
    if pos is not None:
        raise InputError(f"trial {_plain(df['trial'].iloc[pos])}: {why[codes[pos]]}")
    counts = {
        k: c["count"]
        for k, c in by_id.items()
        if isinstance(c.get("count"), int) and not isinstance(c.get("count"), bool)
    }
    if counts:
        limit = df["condition"].map(counts).to_numpy(float, na_value=np.inf)
        over = ~df["is_practice"].to_numpy(bool) & (df["repetition"].to_numpy() > limit)
        pos = _first(over)
        if pos is not None:
            rec = _record(df, pos)
            raise InputError(
                f"trial {rec['trial']}: repetition {rec['repetition']} of {rec['condition']}, "
                f"which the protocol presents {counts[rec['condition']]} time(s)"
            )


def _against(rec: Mapping[str, Any], c: Mapping[str, Any] | None) -> str | None:
    """Why a row's condition disagrees with its catalogue entry ``c`` (None: it agrees)."""
    if c is None:
        return f"condition {rec['condition']!r} is not in the session's protocol"
    for name in ("texture", "method", "levels", "shift_db"):
        if name in c and c[name] != rec[name]:
            return (
                f"{name} {rec[name]!r} differs from the protocol's {c[name]!r} "
                f"for {rec['condition']}"
            )
    return None


def check_one_study(sessions: Sequence[SessionFile]) -> None:
    """Refuse a dataset whose files belong to more than one study."""
    studies = Counter(s.study for s in sessions)
    if len(studies) > 1:
        shown = ", ".join(f"{s!r} ({n} file(s))" for s, n in studies.most_common())
        raise InputError(
            f"the dataset mixes studies {shown}; analyse one with --study NAME "
            "(participant ids of different studies are different people)"
        )


def stimulus_clashes(rows: pd.DataFrame) -> list[str]:
    """One line for each condition whose trials presented more than one pair of stimuli.

    ``rows`` holds ``condition``, ``stimulus_a``, ``stimulus_b``, ``data_size_ratio`` and
    ``file`` (a session's file name) of the analysed trials. A pair is the unordered
    (``stimulus_a``, ``stimulus_b``): the reference and the compressed stimulus, whichever
    came first. Stimulus ids are content hashes of the texture, the codec parameters and the
    codec and display-table versions (:func:`experiment.session.stimuli.stimulus_id`), so
    two pairs under one condition id are sessions run with a changed protocol, texture or
    vibrotex: pooling them would average different stimuli into one level.
    """
    if rows.empty:
        return []
    # the unordered pair as one integer from the ids' codes (no string per row: the check
    # runs on every dataset, 19,000 rows in the benchmark); texts only for a clash
    codes, ids = pd.factorize(
        np.concatenate([rows["stimulus_a"].to_numpy(), rows["stimulus_b"].to_numpy()])
    )
    ca, cb = codes[: len(rows)].astype(np.int64), codes[len(rows) :].astype(np.int64)
    key = np.minimum(ca, cb) * (len(ids) + 1) + np.maximum(ca, cb)
    conds = rows["condition"].to_numpy()
    n_pairs = pd.Series(key).groupby(conds, sort=True).nunique()
    out = []
    for cond in n_pairs.index[n_pairs.to_numpy() > 1]:
        at = conds == cond
        lo, hi = np.minimum(ca[at], cb[at]), np.maximum(ca[at], cb[at])
        sub = rows.loc[at]
        label = (
            sub["subject"].astype(str) + " session " + sub["session"].astype(str)
            if "subject" in sub and "session" in sub
            else sub["file"].astype(str)
        )
        sub = pd.DataFrame(
            {
                "pair": [f"{ids[i]}+{ids[j]}" for i, j in zip(lo, hi, strict=True)],
                "file": sub["file"].to_numpy(),
                "label": label.to_numpy(),
                "ratio": pd.to_numeric(sub["data_size_ratio"], errors="coerce").to_numpy(),
            }
        )
        per = sub.groupby("pair", sort=False).agg(
            sessions=("file", "nunique"), ratio=("ratio", "mean"), labels=("label", _first_three)
        )
        per = per.sort_values("sessions", ascending=False, kind="stable")
        shown = "; ".join(
            f"{_short_pair(str(k))} in {int(r.sessions)} session(s) ({r.labels}), {_pct(r.ratio)}"
            for k, r in per.iterrows()
        )
        out.append(f"condition {cond} was presented as {len(per)} different stimuli ({shown})")
    return out


def _first_three(labels: pd.Series) -> str:
    """Up to three distinct session labels, then how many more."""
    seen = list(dict.fromkeys(labels))
    more = f" and {len(seen) - 3} more" if len(seen) > 3 else ""
    return ", ".join(seen[:3]) + more


def _short_pair(pair: str) -> str:
    """``"29844183...+e154626e..."`` of a pair key: each id's first 8 hex digits."""
    return "+".join(f"{p[:8]}..." for p in pair.split("+"))


def _pct(ratio: float) -> str:
    """A data-size ratio as a percentage, or "size unknown"."""
    return f"{100.0 * ratio:.1f} %" if math.isfinite(ratio) else "size unknown"


def protocol_versions(labelled: Sequence[tuple[str, str | None]]) -> str | None:
    """A warning naming the versions of the protocol that the sessions ran, if more than one.

    ``labelled``: (session label, the SHA-256 of the protocol file its metadata records, or
    None where the metadata has none). A dataset of one protocol version gives None.
    """
    by_sha: dict[str, list[str]] = {}
    for label, sha in labelled:
        if sha:
            by_sha.setdefault(sha, []).append(label)
    if len(by_sha) < 2:
        return None
    ranked = sorted(by_sha.items(), key=lambda kv: -len(kv[1]))
    shown = "; ".join(
        f"sha256 {sha[:8]}... in {len(labels)} session(s)"
        + (f" ({', '.join(labels)})" if len(labels) <= 3 else "")
        for sha, labels in ranked
    )
    return f"the sessions ran {len(by_sha)} versions of the protocol: {shown}"


def check_stimuli(kept: pd.DataFrame, pool: bool) -> list[str]:
    """Refuse a condition presented as different stimuli in different sessions
    (:func:`stimulus_clashes`); with ``pool``, one warning for each instead."""
    clashes = stimulus_clashes(kept)
    if clashes and not pool:
        more = f" (and {len(clashes) - 1} more condition(s))" if len(clashes) > 1 else ""
        raise InputError(
            f"{clashes[0]}{more}: the protocol, a texture or vibrotex changed between "
            "sessions; analyse each version as its own dataset, or pass --pool-stimuli "
            "to pool them as one condition"
        )
    return [f"{why}; pooled (--pool-stimuli)" for why in clashes]


def recorded_protocol_sha(doc: Mapping[str, Any]) -> str | None:
    """The SHA-256 of the protocol file a session's metadata records, or None."""
    proto = doc.get("protocol")
    sha = proto.get("sha256") if isinstance(proto, dict) else None
    return sha if isinstance(sha, str) and sha else None
