"""Threshold accuracy benchmark: error of the fitted thresholds against trials per frequency.

Simulated participants (:class:`experiment.psychophysics.observer.DetectionObserver`, 2IFC,
Weibull slope 3, lapse 0.02) have known thresholds around a known curve (the shipped
``fingertip-default`` shifted by +4 dB, as the prior of ``protocols/thresholds.yaml``; each
participant offset by N(0, 3 dB) plus N(0, 1.5 dB) per frequency). Each participant runs one
track per frequency of ``protocols/thresholds.yaml`` with its procedure section as shipped
(QUEST+) and with ``method: staircase`` (3-down 1-up, 4 dB steps halved at reversals to 1 dB,
starting 10 dB above the prior). After N trials the threshold is estimated as ``vibrotex
thresholds`` does (QUEST+: posterior mean; staircase: maximum-likelihood fit of the
psychometric function to the N trials), and the error is estimate - the participant's true
threshold, in dB.

The tracks are simulated without the display (the procedures, the observer and the fit are
the same code as in a session; the session's display path is tested in
``tests/test_threshold_task.py``). A track of N trials is the first N trials of the longest
track (neither procedure looks ahead at N), so each track is run once. Reported per method and
N over all participants x frequencies: bias (mean error), RMS error, the 90th percentile of
|error| and the share within +/-2 dB; and the fewest trials per frequency at which the RMS
error is at most 2 dB. Deterministic (seeded); ``--quick`` runs 12 participants and fewer N.
Run ``python -m benchmarks.bench_thresholds [--quick] [--json]``.
"""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .common import (  # noqa: E402
    REPO,
    Progress,
    bench_parser,
    emit,
    fmt,
    markdown_table,
    provenance,
)

#: RMS error (dB) that counts as accurate enough: the +/-2 dB of the issue.
TARGET_RMS_DB = 2.0
TRIALS = (10, 20, 30, 40, 60, 80)
TRIALS_QUICK = (10, 20, 40)
PARTICIPANTS = 50
PARTICIPANTS_QUICK = 12
SEED = 2013


def _tracks(proto: Any, method: str) -> tuple[dict[str, Any], dict[float, Any]]:
    from experiment.session.threshold_plan import track_specs

    proc = copy.deepcopy(proto.procedure)
    proc["method"] = method
    return proc, track_specs(proto)


def _run_track(proc: dict, spec: Any, obs: Any, n_max: int, checkpoints: tuple[int, ...]) -> dict:
    """One simulated track; the estimate after each checkpoint's number of trials."""
    from experiment.psychophysics.fit import fit_threshold
    from experiment.psychophysics.tracks import Track

    track = Track(dict(proc, trials_per_frequency=n_max), spec)
    levels, answers, out = [], [], {}
    for i in range(1, n_max + 1):
        level = track.next_level()
        interval, _ = obs.answer_2ifc(spec.frequency_hz, level, target=1, trial=i)
        correct = interval == 1
        track.update(level, correct)
        levels.append(level)
        answers.append(1.0 if correct else 0.0)
        if i in checkpoints:
            if track.quest is not None:
                out[i] = track.quest.mean("threshold_db")
            else:
                out[i] = fit_threshold(
                    levels,
                    answers,
                    guess=0.5,
                    lapse=float(proc["psychometric"]["lapse"]),
                    family=str(proc["psychometric"]["family"]),
                ).threshold_db
    return out


def _summary(errors: list[float]) -> dict[str, float]:
    import numpy as np

    e = np.asarray(errors)
    return {
        "bias_db": float(e.mean()),
        "rms_db": float(math.sqrt(float((e**2).mean()))),
        "p90_abs_db": float(np.percentile(np.abs(e), 90)),
        "within_2db": float(np.mean(np.abs(e) <= 2.0)),
        "tracks": int(e.size),
    }


def run(quick: bool, *, progress: bool | None = None) -> dict[str, Any]:
    """Simulate every participant, frequency and method; the result object."""
    from experiment.codec.threshold import load_curve
    from experiment.protocol.model import load_protocol
    from experiment.psychophysics.observer import DetectionObserver, DetectionParams

    proto = load_protocol(REPO / "protocols" / "thresholds.yaml")
    checkpoints = TRIALS_QUICK if quick else TRIALS
    n_part = PARTICIPANTS_QUICK if quick else PARTICIPANTS
    curve = load_curve(proto.prior_curve)
    shift = float(proto.procedure["prior"]["shift_db"])
    methods = ("questplus", "staircase")
    bar = Progress(len(methods) * n_part, enabled=progress, label="bench_thresholds")
    rows = []
    for method in methods:
        proc, specs = _tracks(proto, method)
        errors: dict[int, list[float]] = {n: [] for n in checkpoints}
        for i in range(n_part):
            obs = DetectionObserver(f"S{i + 1:02d}", SEED, lambda f: float(curve.at(f)) + shift)
            for f, spec in specs.items():
                est = _run_track(proc, spec, obs, max(checkpoints), checkpoints)
                truth = obs.own_threshold_db(f)
                for n in checkpoints:
                    errors[n].append(est[n] - truth)
            bar.step(f"{method} {i + 1}/{n_part}")
        for n in checkpoints:
            rows.append({"method": method, "trials": n, **_summary(errors[n])})
    bar.close()
    need = {
        m: next(
            (r["trials"] for r in rows if r["method"] == m and r["rms_db"] <= TARGET_RMS_DB), None
        )
        for m in methods
    }
    return {
        "benchmark": "thresholds",
        "provenance": provenance("thresholds"),
        "quick": quick,
        "settings": {
            "protocol": "protocols/thresholds.yaml",
            "participants": n_part,
            "frequencies_hz": list(proto.frequencies),
            "curve": f"{proto.prior_curve} {shift:+g} dB",
            "observer": DetectionParams().as_dict(),
            "paradigm": proto.paradigm,
            "seed": SEED,
            "trials": list(checkpoints),
            "target_rms_db": TARGET_RMS_DB,
        },
        "results": rows,
        "trials_for_target": need,
    }


def _need_text(n: int | None, trials: list[int]) -> str:
    return f"{n} trials per frequency" if n is not None else f"more than {max(trials)} trials"


def report_markdown(r: dict[str, Any]) -> str:
    """The markdown report (also of a result read back from its JSON)."""
    s = r["settings"]
    head = (
        f"# Threshold accuracy benchmark\n\n{s['participants']} simulated participants x "
        f"{len(s['frequencies_hz'])} frequencies ({', '.join(f'{f:g}' for f in s['frequencies_hz'])}"
        f" Hz), {s['paradigm']}, thresholds around {s['curve']} (participant offsets "
        f"sd {s['observer']['offset_sd_db']:g} dB + {s['observer']['frequency_sd_db']:g} dB per "
        f"frequency; Weibull slope {s['observer']['slope']:g}, lapse {s['observer']['lapse']:g})."
        " Error = estimate - the participant's true threshold (dB).\n"
    )
    rows = [
        [
            "QUEST+ (posterior mean)" if x["method"] == "questplus" else "staircase (ML fit)",
            x["trials"],
            fmt(x["bias_db"], "+.2f"),
            fmt(x["rms_db"], ".2f"),
            fmt(x["p90_abs_db"], ".2f"),
            fmt(100 * x["within_2db"], ".0f"),
        ]
        for x in r["results"]
    ]
    table = markdown_table(
        ["method", "trials / frequency", "bias dB", "RMS dB", "90 % |err| dB", "% within ±2 dB"],
        rows,
    )
    need = r["trials_for_target"]
    target = s["target_rms_db"]
    tail = (
        f"\n\nFor an RMS error of at most ±{target:g} dB, QUEST+ needs "
        f"{_need_text(need['questplus'], s['trials'])} and the staircase "
        f"{_need_text(need['staircase'], s['trials'])} (of the trial counts tried).\n"
    )
    return head + "\n" + table + tail


def main(argv: list[str] | None = None) -> int:
    args = bench_parser("bench_thresholds", __doc__.splitlines()[0]).parse_args(argv)
    r = run(args.quick)
    emit(r, report_markdown(r), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
