"""How fast the participants moved, for the notes and the provenance of ``vibrotex analyze``.

The stimuli's spectra are computed for one hand velocity (the protocol's
``display.velocity_mm_s``; Okamoto & Yamada, IEEE ToH 6(1), 2013, assume 50 mm/s and name the
hand velocity as their limitation). Trial format 3 records the participant's mean hand speed
while each stimulus played (``speed_a_mm_s``, ``speed_b_mm_s``,
:mod:`experiment.session.handspeed`); formats 1 and 2 did not (null, unknown).

* :func:`session_speeds`: the recorded speeds of a session's analysed trials (both stimuli);
* :func:`velocity_range`: the range of hand speeds a session's protocol was made for:
  ``display.velocity_range_mm_s`` when the protocol sets it (the range the codec keeps the
  stimuli valid for: velocity-robust truncation and band limit), else 0.5x to 2x
  ``display.velocity_mm_s`` (:data:`DEFAULT_FACTOR`: a factor of two moves every spatial
  frequency of the texture by an octave in time, beyond which the curve a stimulus was
  truncated at is no longer the one the participant feels);
* :func:`median_speeds` (the provenance's ``hand_speed_mm_s``) and :func:`hand_speed_notes`
  (a note for each participant whose median lies outside the range).

Nothing here changes a statistic: trials are analysed whatever the speed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from analysis.load import SessionFile

__all__ = [
    "DEFAULT_FACTOR",
    "SPEED_COLUMNS",
    "hand_speed_notes",
    "median_speeds",
    "session_speeds",
    "velocity_range",
]

#: The trial columns of the hand speeds (mm/s).
SPEED_COLUMNS = ("speed_a_mm_s", "speed_b_mm_s")
#: Without ``display.velocity_range_mm_s``: speeds within this factor of the protocol's
#: velocity (either way) are the ones its stimuli were made for.
DEFAULT_FACTOR = 2.0


def session_speeds(df: pd.DataFrame, positions: np.ndarray) -> tuple[float, ...]:
    """The recorded hand speeds (mm/s; A's and B's, nulls left out) of the rows at
    ``positions`` of a session's typed frame (its analysed trials' completed rows); empty
    for a frame without the columns (trial formats 1 and 2)."""
    if not all(c in df.columns for c in SPEED_COLUMNS):
        return ()
    values = [
        pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=float)[positions]
        for c in SPEED_COLUMNS
    ]
    both = np.concatenate(values) if values else np.zeros(0)
    return tuple(float(v) for v in both[np.isfinite(both)])


def _positive(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) and value > 0 else None


def velocity_range(meta: Mapping[str, Any]) -> tuple[float, float] | None:
    """The hand speeds (mm/s, low and high) a session's protocol was made for, from the
    protocol its metadata records (``protocol.data.display``): ``velocity_range_mm_s`` when
    set, else ``velocity_mm_s`` / :data:`DEFAULT_FACTOR` to ``velocity_mm_s`` *
    :data:`DEFAULT_FACTOR`; None when the metadata records neither."""
    proto = meta.get("protocol")
    data = proto.get("data") if isinstance(proto, Mapping) else None
    display = data.get("display") if isinstance(data, Mapping) else None
    if not isinstance(display, Mapping):
        return None
    span = display.get("velocity_range_mm_s")
    if isinstance(span, Sequence) and not isinstance(span, str) and len(span) == 2:
        lo, hi = (_positive(v) for v in span)
        if lo is not None and hi is not None and lo <= hi:
            return (lo, hi)
    v = _positive(display.get("velocity_mm_s"))
    return None if v is None else (v / DEFAULT_FACTOR, v * DEFAULT_FACTOR)


def _by_subject(sessions: Sequence[SessionFile]) -> dict[str, list[SessionFile]]:
    by: dict[str, list[SessionFile]] = {}
    for s in sessions:
        by.setdefault(s.subject, []).append(s)
    return by


def median_speeds(sessions: Sequence[SessionFile]) -> dict[str, float | None]:
    """Each participant's median hand speed (mm/s, to 0.01) over the recorded speeds of
    their analysed trials (every stimulus one value), None where none was recorded."""
    out: dict[str, float | None] = {}
    for subject, mine in sorted(_by_subject(sessions).items()):
        speeds = [v for s in mine for v in s.hand_speeds]
        out[subject] = round(float(np.median(speeds)), 2) if speeds else None
    return out


def hand_speed_notes(sessions: Sequence[SessionFile]) -> list[str]:
    """A note for each participant whose median hand speed (:func:`median_speeds`) lies
    outside the velocity range of their sessions' protocols (:func:`velocity_range`; the
    widest, should the sessions' protocols differ)."""
    medians = median_speeds(sessions)
    out = []
    for subject, mine in sorted(_by_subject(sessions).items()):
        median = medians[subject]
        ranges = [s.velocity_range for s in mine if s.velocity_range is not None]
        if median is None or not ranges:
            continue
        lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
        if lo <= median <= hi:
            continue
        n = sum(len(s.hand_speeds) for s in mine)
        out.append(
            f"{subject}: median hand speed {median:.1f} mm/s (over {n} stimulus presentations "
            f"of the analysed trials) is outside the protocol's velocity range "
            f"{lo:g}-{hi:g} mm/s that the stimuli were computed for; analysed like the others"
        )
    return out
