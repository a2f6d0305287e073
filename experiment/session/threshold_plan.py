"""The plan of a threshold session: which frequency each trial tests, a pure function.

Adaptive procedures choose each *level* from the answers so far, so a threshold session cannot
be listed in full in advance; everything else can, and is: the order of the frequencies'
trials (interleaved at random, or blocked), the catch trials of yes/no and the target interval
of each 2IFC trial. :func:`plan_trials` draws them from ``numpy.random.default_rng([seed,
crc32(participant), session, 12])``, never from global state, so the same protocol,
participant and session give the same plan on every run and on resume.

:func:`track_specs` gives each frequency's :class:`~experiment.psychophysics.tracks.TrackSpec`:
the prior threshold (the prior curve at f plus its shift) and the levels the display can
present there (``procedure.min_level_db`` up to its largest amplitude under the calibration).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiment.protocol.threshold import ThresholdProtocol
from experiment.psychophysics.tracks import TrackSpec

__all__ = [
    "ThresholdTrial",
    "plan_trials",
    "track_specs",
    "practice_level_db",
    "estimate_duration_s",
    "EXPECTED_ANSWER_S",
]

#: Assumed answer time of a detection trial (s), for the duration estimate only.
EXPECTED_ANSWER_S = 1.0

_SALT = 12


@dataclass(frozen=True)
class ThresholdTrial:
    """One planned trial: its number, block, frequency, and what is fixed in advance."""

    study: str
    subject: str
    session: int
    trial: int
    block: int
    frequency_hz: float
    is_practice: bool
    is_catch: bool
    paradigm: str
    method: str
    target_interval: int | None
    gain_db: float

    def record(self) -> dict[str, Any]:
        """The planned part of a threshold record (``threshold_trial.schema.json``)."""
        return {
            "study": self.study,
            "subject": self.subject,
            "session": self.session,
            "trial": self.trial,
            "block": self.block,
            "frequency_hz": self.frequency_hz,
            "is_practice": self.is_practice,
            "is_catch": self.is_catch,
            "paradigm": self.paradigm,
            "method": self.method,
            "target_interval": self.target_interval,
            "gain_db": self.gain_db,
        }


def _rng(proto: ThresholdProtocol, participant: str, session: int) -> np.random.Generator:
    key = zlib.crc32(participant.encode("utf-8"))
    return np.random.default_rng([proto.seed & 0xFFFFFFFF, key, int(session), _SALT])


def plan_trials(
    proto: ThresholdProtocol, participant: str, session: int = 1
) -> list[ThresholdTrial]:
    """Every trial of a session in order: practice first, then the frequencies' trials.

    A staircase that meets its reversal rule early leaves its later trials unused (the runner
    passes over them); the plan itself never changes.
    """
    rng = _rng(proto, participant, session)
    freqs = list(proto.frequencies)
    p = proto.procedure
    per = [False] * int(p["trials_per_frequency"]) + [True] * proto.n_catch()
    items: list[tuple[int, float, bool, bool]] = []  # (block, frequency, practice, catch)
    n_prac = int(p["practice_trials"])
    order = rng.permutation(len(freqs))
    for i in range(n_prac):
        items.append((0, freqs[int(order[i % len(freqs)])], True, False))
    if p["interleave"] == "blocked":
        for b, j in enumerate(rng.permutation(len(freqs)), start=1):
            for catch in rng.permutation(per):
                items.append((b, freqs[int(j)], False, bool(catch)))
    else:
        pool = [(1, f, False, bool(c)) for f in freqs for c in per]
        items += [pool[int(i)] for i in rng.permutation(len(pool))]
    out = []
    for n, (block, f, practice, catch) in enumerate(items, start=1):
        target = int(rng.integers(1, 3)) if proto.paradigm == "2ifc" else None
        out.append(
            ThresholdTrial(
                study=proto.study,
                subject=participant,
                session=int(session),
                trial=n,
                block=block,
                frequency_hz=f,
                is_practice=practice,
                is_catch=catch,
                paradigm=proto.paradigm,
                method=proto.method,
                target_interval=target,
                gain_db=proto.gain_db(f),
            )
        )
    return out


def track_specs(proto: ThresholdProtocol) -> dict[float, TrackSpec]:
    """Each frequency's track: prior threshold and presentable levels."""
    from experiment.codec.threshold import load_curve

    curve = load_curve(proto.prior_curve)
    shift = float(proto.procedure["prior"]["shift_db"])
    lo = float(proto.procedure["min_level_db"])
    return {
        f: TrackSpec(f, float(curve.at(f)) + shift, lo, proto.max_level_db(f))
        for f in proto.frequencies
    }


def practice_level_db(proto: ThresholdProtocol, spec: TrackSpec) -> float:
    """The level of a practice trial: the prior plus ``practice_above_db``, within the display."""
    up = spec.prior_db + float(proto.procedure["practice_above_db"])
    return max(spec.min_level_db, min(up, spec.max_level_db))


def estimate_duration_s(proto: ThresholdProtocol, n_trials: int) -> float:
    """Estimated session time: per trial the intervals (two and the pause in 2IFC), an
    assumed answer time and the pause between trials, plus the breaks at full length."""
    d = float(proto.stimulus["duration_s"])
    pres = proto.presentation
    present = 2 * d + float(pres["isi_s"]) if proto.paradigm == "2ifc" else d
    per = present + EXPECTED_ANSWER_S + float(pres["iti_s"])
    every = proto.design["break_every"]
    breaks = (max(0, n_trials - 1) // int(every)) * float(proto.design["break_s"]) if every else 0
    return n_trials * per + breaks
