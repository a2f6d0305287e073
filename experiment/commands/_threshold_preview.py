"""``vibrotex protocol preview`` of a threshold protocol: its tracks and its plan.

An adaptive procedure chooses each level from the answers, so the preview lists what is fixed
in advance (the order of the frequencies, the catch trials, the 2IFC target intervals) and,
per frequency, the prior threshold, the first level and the levels the display can present.
"""

from __future__ import annotations

import json
import sys
from typing import Any

__all__ = ["preview_threshold"]


def _document(proto: Any, participant: str, session: int) -> dict[str, Any]:
    from experiment import __version__
    from experiment.psychophysics.tracks import Track
    from experiment.session.threshold_plan import estimate_duration_s, plan_trials, track_specs

    trials = plan_trials(proto, participant, session)
    tracks = []
    for f, spec in track_specs(proto).items():
        first = Track(proto.procedure, spec).next_level()
        tracks.append(
            {
                **spec.as_dict(),
                "gain_db": proto.gain_db(f),
                "first_level_db": first,
                "first_command_um": proto.command_um(f, first),
                "trials": sum(1 for t in trials if t.frequency_hz == f and not t.is_practice),
            }
        )
    return {
        "format": "vibrotex-preview/1",
        "task": "threshold",
        "vibrotex_version": __version__,
        "protocol": str(proto.path),
        "protocol_sha256": proto.sha256,
        "study": proto.study,
        "participant": participant,
        "session": session,
        "seed": proto.seed,
        "paradigm": proto.paradigm,
        "method": proto.method,
        "prior_curve": proto.prior_curve,
        "n_trials": len(trials),
        "n_practice": sum(t.is_practice for t in trials),
        "tracks": tracks,
        "trials": [t.record() for t in trials],
        "estimated_duration_s": estimate_duration_s(proto, len(trials)),
    }


def preview_threshold(proto: Any, participant: str, session: int, as_json: bool) -> int:
    """Print the preview (text or JSON); exit code 0."""
    doc = _document(proto, participant, session)
    if as_json:
        print(json.dumps(doc, indent=1))
        return 0
    out = sys.stdout
    p = proto.procedure
    print(
        f"study {proto.study}  participant {participant}  session {session}  seed {proto.seed}"
        f"  ({proto.path})",
        file=out,
    )
    print(
        f"threshold task: {proto.paradigm}, {proto.method}, {p['trials_per_frequency']} trials "
        f"per frequency ({p['interleave']}), {doc['n_practice']} practice, "
        f"{proto.n_catch()} catch trials per frequency; prior {proto.prior_curve} "
        f"{p['prior']['shift_db']:+g} dB",
        file=out,
    )
    print(
        f"{'Hz':>7} {'prior dB':>9} {'first dB':>9} {'first um':>10} {'max dB':>7} "
        f"{'gain dB':>8} {'trials':>7}",
        file=out,
    )
    for t in doc["tracks"]:
        print(
            f"{t['frequency_hz']:>7g} {t['prior_db']:>9.1f} {t['first_level_db']:>9.1f} "
            f"{t['first_command_um']:>10.4g} {t['max_level_db']:>7.1f} {t['gain_db']:>8.1f} "
            f"{t['trials']:>7}",
            file=out,
        )
    secs = doc["estimated_duration_s"]
    order = " ".join(f"{t['frequency_hz']:g}" for t in doc["trials"][:12])
    print(f"first trials (Hz): {order} ...", file=out)
    print(
        f"{doc['n_trials']} trials at most; estimated duration {secs / 60:.1f} min "
        "(breaks included)",
        file=out,
    )
    return 0
