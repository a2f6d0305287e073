"""Detection thresholds from a dataset of threshold sessions, and the curve the codec uses.

``vibrotex thresholds DATA_DIR -o CURVE.csv`` reads every threshold session of a Psych-DS
dataset (``data/study-*_subject-*_session-*_task-threshold_data.csv``, rows of
``data_schema/threshold_trial.schema.json``, with their ``_session.json`` metadata), fits each
participant's threshold at each frequency, and writes a curve CSV that
:func:`experiment.codec.threshold.load_curve` reads (``data_schema/threshold_curve.schema.json``).

Per participant and frequency (the completed, non-practice trials of all their sessions):

* QUEST+ (Watson 2017): the track is rebuilt from the session's metadata (its grids and prior,
  :class:`~experiment.psychophysics.tracks.Track`) and the answers are replayed through it; the
  threshold is the **posterior mean** of t, its interval the equal-tailed 95 % credible
  interval of the marginal posterior.
* Staircase (Levitt 1971): the **maximum-likelihood** fit of the psychometric function to every
  trial (:func:`~experiment.psychophysics.fit.fit_threshold`: threshold and slope, and the
  false-alarm rate in yes/no, at the protocol's fixed lapse rate), its interval the 95 %
  profile-likelihood interval.

The threshold is the psychometric function's parameter t = 20 log10(alpha) in dB re 1 um of
peak displacement at the skin (for the Weibull, the level detected with probability 1 - 1/e
after correction for guessing: 81.6 % correct in 2IFC at zero lapse).

The group curve is, at each frequency, the **median** over participants; its interval is the
distribution-free interval of the median between order statistics (x_(k), x_(n+1-k)) with the
largest k whose coverage 1 - 2 P(Binomial(n, 1/2) <= k - 1) is at least 95 % (n >= 6), or
the range with its smaller coverage stated (n < 6). With one participant (or
``--participant``) the curve is that participant's thresholds and intervals.

Bad files are reported by name and left out, as in :mod:`analysis.load`; the curve's header
says which dataset, participants (and whether they were simulated), procedure, dates and
contactor it rests on.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from analysis.load import Problem
from experiment import schemas
from experiment.errors import InputError, VibrotexError
from experiment.fileio import loads_json, read_bounded
from experiment.psychophysics.fit import fit_threshold
from experiment.psychophysics.tracks import Track, TrackSpec
from experiment.session.threshold_records import THRESHOLD_COLUMNS, parse_threshold_row

__all__ = [
    "ThresholdSession",
    "TrackFit",
    "CurvePoint",
    "CurveResult",
    "load_threshold_sessions",
    "fit_participant",
    "median_interval",
    "fit_dataset",
    "curve_csv",
    "result_json",
]

MAX_FILE_BYTES = 64 * 1024 * 1024
MAX_METADATA_BYTES = 16 * 1024 * 1024
MAX_FILES = 100_000
LEVEL = 0.95
_NAME_RE = re.compile(
    r"^study-([A-Za-z0-9]+)_subject-([A-Za-z0-9]+)_session-([0-9]+)_task-threshold_data\.csv$"
)
_ESTIMATOR = {"questplus": "posterior mean", "staircase": "maximum likelihood"}
_METHOD_NAME = {"questplus": "QUEST+ (Watson 2017)", "staircase": "n-down 1-up staircase"}


@dataclass(frozen=True)
class ThresholdSession:
    """One threshold session: its typed rows and what its metadata says of the procedure."""

    path: str
    study: str
    subject: str
    session: int
    rows: tuple[dict[str, Any], ...]
    procedure: dict[str, Any] = field(compare=False)
    tracks: dict[float, TrackSpec] = field(compare=False)
    contactor: dict[str, Any] = field(compare=False)
    calibration: dict[str, Any] = field(compare=False)
    start_utc: str | None = None
    status: str | None = None
    simulated: bool = False


@dataclass(frozen=True)
class TrackFit:
    """One participant's fitted threshold at one frequency."""

    subject: str
    frequency_hz: float
    threshold_db: float
    ci_low_db: float
    ci_high_db: float
    estimator: str
    method: str
    paradigm: str
    n_trials: int
    n_catch: int
    sessions: tuple[int, ...]
    slope: float | None = None
    guess: float | None = None
    ci_open: bool = False


@dataclass(frozen=True)
class CurvePoint:
    """One row of the curve: threshold, interval, participants, the interval's coverage."""

    frequency_hz: float
    threshold_db: float
    ci_low_db: float
    ci_high_db: float
    n: int
    coverage: float | None


@dataclass(frozen=True)
class CurveResult:
    """What ``vibrotex thresholds`` computed."""

    dataset: str
    participants: tuple[str, ...]
    fits: tuple[TrackFit, ...]
    points: tuple[CurvePoint, ...]
    provenance: dict[str, str]
    ci: str
    problems: tuple[Problem, ...]
    simulated: bool
    sessions: int


# --------------------------------------------------------------------------- loading


def _read_rows(path: Path, problems: list[Problem]) -> list[dict[str, Any]]:
    """Typed rows of one file; raises InputError when the file is unusable."""
    # as the rating loader reads data files: no symbolic link, a regular file, bounded
    data = read_bounded(path, MAX_FILE_BYTES, follow_symlinks=False)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})") from None
    if text and not text.endswith("\n"):
        cut = text.rfind("\n")
        if cut < 0:
            raise InputError("torn header line (no complete line)")
        text = text[: cut + 1]
        problems.append(
            Problem(str(path), "torn last line (interrupted write?) ignored", "warning")
        )
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None:
            raise InputError("empty file (no header row)")
        missing = [c for c in THRESHOLD_COLUMNS if c not in header]
        if missing:
            raise InputError(f"line 1: missing column(s): {', '.join(missing)}")
        rows = []
        for fields in reader:
            if not fields:
                continue
            if len(fields) != len(header):
                raise InputError(
                    f"line {reader.line_num}: {len(fields)} fields, expected {len(header)}"
                )
            rows.append(
                parse_threshold_row(
                    dict(zip(header, fields, strict=True)), where=f"line {reader.line_num}"
                )
            )
    except csv.Error as exc:
        raise InputError(f"line {reader.line_num}: not valid CSV ({exc})") from None
    return rows


def _check_rows(path: Path, rows: list[dict[str, Any]]) -> tuple[str, str, int]:
    """One study/subject/session agreeing with the file name; (trial, attempt) unique; at most
    one completed row per trial."""
    keys = {(r["study"], r["subject"], r["session"]) for r in rows}
    if len(keys) != 1:
        raise InputError("rows name more than one study/subject/session")
    study, subject, session = next(iter(keys))
    m = _NAME_RE.match(path.name)
    if m and (m.group(2), int(m.group(3))) != (subject, session):
        raise InputError(
            f"rows say subject {subject!r}, session {session}; the file name says "
            f"subject {m.group(2)!r}, session {m.group(3)}"
        )
    seen: set[tuple[int, int]] = set()
    done: set[int] = set()
    for r in rows:
        key = (int(r["trial"]), int(r["attempt"]))
        if key in seen:
            raise InputError(f"trial {key[0]} attempt {key[1]} appears twice")
        seen.add(key)
        if r["status"] == "completed":
            if key[0] in done:
                raise InputError(f"trial {key[0]} is completed twice")
            done.add(key[0])
    return study, subject, session


def _read_meta(path: Path) -> dict[str, Any]:
    meta = path.with_name(path.name.removesuffix("_data.csv") + "_session.json")
    if not os.path.lexists(meta):  # a link or a FIFO in its place: refused below, by name
        raise InputError(f"no session metadata ({meta.name}): the procedure is unknown")
    try:
        raw = read_bounded(meta, MAX_METADATA_BYTES, follow_symlinks=False)
    except InputError as exc:
        raise InputError(f"{meta.name}: {exc.message}") from None
    try:
        doc = loads_json(raw)  # strict, and no nesting deep enough to recurse out
    except (UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{meta.name}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("task") != "threshold":
        raise InputError(f"{meta.name}: not the metadata of a threshold session")
    errs = schemas.errors(doc, "session")
    data = (doc.get("protocol") or {}).get("data")
    errs += schemas.errors(data, "threshold_protocol") if isinstance(data, dict) else ["no data"]
    if errs:
        raise InputError(f"{meta.name}: {errs[0]}")
    return doc


def _session(path: Path, problems: list[Problem]) -> ThresholdSession | None:
    rows = _read_rows(path, problems)
    if not rows:
        problems.append(Problem(str(path), "no trials", "warning"))
        return None
    study, subject, session = _check_rows(path, rows)
    meta = _read_meta(path)
    th = meta["threshold"]
    tracks = {}
    for d in th["tracks"]:
        spec = TrackSpec.from_dict(d)
        tracks[spec.frequency_hz] = spec
    responder = {r["responder"] for r in rows}
    kind = (meta.get("responses") or {}).get("kind")
    return ThresholdSession(
        path=str(path),
        study=study,
        subject=subject,
        session=session,
        rows=tuple(rows),
        procedure=meta["protocol"]["data"]["procedure"],
        tracks=tracks,
        contactor=dict(th["contactor"]),
        calibration=dict(th["calibration"]),
        start_utc=meta.get("start_utc"),
        status=meta.get("status"),
        simulated=kind == "simulated" or responder != {"keyboard"},
    )


def load_threshold_sessions(root: str | Path) -> tuple[list[ThresholdSession], list[Problem]]:
    """Every threshold session of a dataset, and the problems of the files left out."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("no such directory (expected a Psych-DS dataset)", path=root)
    data = root / "data"
    if not data.is_dir():
        raise InputError("not a Psych-DS dataset: no data/ folder", path=root)
    files = sorted(p for p in data.rglob("*_task-threshold_data.csv") if p.is_file())
    if len(files) > MAX_FILES:
        raise InputError(f"{len(files)} data files, over the limit of {MAX_FILES}", path=data)
    problems: list[Problem] = []
    sessions = []
    for p in files:
        try:
            s = _session(p, problems)
        except VibrotexError as exc:
            problems.append(Problem(str(p), exc.message))
            continue
        except OSError as exc:
            problems.append(Problem(str(p), f"cannot read ({exc.strerror})"))
            continue
        if s is not None:
            sessions.append(s)
    return sessions, problems


# --------------------------------------------------------------------------- fitting


def _outcome(r: dict[str, Any]) -> bool:
    return bool(r["correct"]) if r["paradigm"] == "2ifc" else r["response"] == "yes"


def fit_participant(sessions: Sequence[ThresholdSession]) -> list[TrackFit]:
    """Fit one participant's thresholds at every frequency, pooling their sessions.

    Raises
    ------
    InputError
        The sessions disagree on the procedure (each track must be one procedure).
    """
    first = sessions[0]
    for s in sessions[1:]:
        if s.procedure != first.procedure or s.tracks != first.tracks:
            raise InputError(
                f"participant {first.subject}: sessions {first.session} and {s.session} used "
                "different procedures; fit them apart (one dataset per procedure)"
            )
    proc = first.procedure
    out = []
    for f, spec in sorted(first.tracks.items()):
        rows = [
            r
            for s in sorted(sessions, key=lambda s: s.session)
            for r in s.rows
            if r["status"] == "completed" and not r["is_practice"] and r["frequency_hz"] == f
        ]
        stim = [r for r in rows if not r["is_catch"]]
        if not stim:
            continue
        out.append(_fit_track(first.subject, proc, spec, rows, [s.session for s in sessions]))
    return out


def _fit_track(
    subject: str,
    proc: dict[str, Any],
    spec: TrackSpec,
    rows: list[dict[str, Any]],
    sessions: list[int],
) -> TrackFit:
    method, paradigm = str(proc["method"]), str(proc["paradigm"])
    n_catch = sum(1 for r in rows if r["is_catch"])
    common: dict[str, Any] = {
        "subject": subject,
        "frequency_hz": spec.frequency_hz,
        "estimator": _ESTIMATOR[method],
        "method": method,
        "paradigm": paradigm,
        "n_trials": len(rows) - n_catch,
        "n_catch": n_catch,
        "sessions": tuple(sorted(sessions)),
    }
    if method == "questplus":
        track = Track(proc, spec)
        assert track.quest is not None
        for r in rows:
            track.quest.update(-math.inf if r["is_catch"] else float(r["level_db"]), _outcome(r))
        lo, hi = track.quest.interval("threshold_db", LEVEL)
        q = track.quest
        return TrackFit(
            threshold_db=q.mean("threshold_db"),
            ci_low_db=lo,
            ci_high_db=hi,
            slope=q.mean("slope"),
            guess=q.mean("guess"),
            **common,
        )
    x = [-math.inf if r["is_catch"] else float(r["level_db"]) for r in rows]
    k = [1.0 if _outcome(r) else 0.0 for r in rows]
    fit = fit_threshold(
        x,
        k,
        guess=0.5 if paradigm == "2ifc" else None,
        lapse=float(proc["psychometric"]["lapse"]),
        family=str(proc["psychometric"]["family"]),
        level=LEVEL,
    )
    return TrackFit(
        threshold_db=fit.threshold_db,
        ci_low_db=fit.ci_low_db,
        ci_high_db=fit.ci_high_db,
        slope=fit.slope,
        guess=fit.guess,
        ci_open=fit.ci_open,
        **common,
    )


def median_interval(values: Sequence[float], level: float = LEVEL) -> tuple[float, float, float]:
    """Distribution-free interval of the median: ``(low, high, coverage)``.

    Notes
    -----
    For the order statistics x_(k) <= x_(n+1-k) of n values, P(x_(k) <= median <= x_(n+1-k))
    = 1 - 2 P(B <= k - 1), B ~ Binomial(n, 1/2), whatever the distribution. The largest k with
    coverage >= ``level`` is used; when even k = 1 (the range) covers less, the range is
    returned with its coverage.
    """
    x = np.sort(np.asarray(values, dtype=np.float64))
    n = x.size
    if n == 0:
        raise InputError("median interval of no values")
    best = 1
    for k in range(1, n // 2 + 1):
        if 1.0 - 2.0 * stats.binom.cdf(k - 1, n, 0.5) >= level:
            best = k
    cov = 1.0 - 2.0 * float(stats.binom.cdf(best - 1, n, 0.5))
    return float(x[best - 1]), float(x[n - best]), max(0.0, cov)


def _points(fits: Sequence[TrackFit]) -> tuple[list[CurvePoint], str]:
    by_f: dict[float, list[TrackFit]] = {}
    for t in fits:
        by_f.setdefault(t.frequency_hz, []).append(t)
    subjects = {t.subject for t in fits}
    points = []
    for f in sorted(by_f):
        fs = by_f[f]
        if len(subjects) == 1:
            t = fs[0]
            points.append(CurvePoint(f, t.threshold_db, t.ci_low_db, t.ci_high_db, 1, None))
            continue
        vals = [t.threshold_db for t in fs]
        lo, hi, cov = median_interval(vals)
        points.append(CurvePoint(f, float(np.median(vals)), lo, hi, len(fs), cov))
    if len(subjects) == 1:
        kind = {t.estimator for t in fits}
        ci = (
            f"{int(LEVEL * 100)} % credible interval of the posterior"
            if kind == {"posterior mean"}
            else f"{int(LEVEL * 100)} % interval of the fit (profile likelihood)"
        )
    else:
        covs = sorted({round(100 * p.coverage, 1) for p in points if p.coverage is not None})
        ci = (
            "distribution-free interval of the median over participants (order statistics), "
            f"coverage {', '.join(f'{c:g}' for c in covs)} %"
        )
    return points, ci


def fit_dataset(root: str | Path, participant: str | None = None) -> CurveResult:
    """Load a dataset, fit every participant (or one), and make the curve.

    Raises
    ------
    InputError
        No usable threshold session, an unknown ``participant``, or nothing fitted.
    """
    sessions, problems = load_threshold_sessions(root)
    if participant is not None:
        sessions = [s for s in sessions if s.subject == participant]
        if not sessions:
            raise InputError(f"no threshold session of participant {participant!r}", path=root)
    if not sessions:
        why = f"; first problem: {problems[0]}" if problems else ""
        raise InputError(f"no usable threshold session{why}", path=root)
    by_subject: dict[str, list[ThresholdSession]] = {}
    for s in sessions:
        by_subject.setdefault(s.subject, []).append(s)
    fits: list[TrackFit] = []
    for subject in sorted(by_subject):
        try:
            fits += fit_participant(by_subject[subject])
        except InputError as exc:
            problems.append(Problem(by_subject[subject][0].path, exc.message))
    if not fits:
        raise InputError("no threshold could be fitted (no completed trials)", path=root)
    used = sorted({t.subject for t in fits})
    used_sessions = [s for s in sessions if s.subject in used]
    points, ci = _points(fits)
    simulated = any(s.simulated for s in used_sessions)
    return CurveResult(
        dataset=str(Path(root).resolve()),
        participants=tuple(used),
        fits=tuple(fits),
        points=tuple(points),
        provenance=_provenance(root, used, used_sessions, simulated),
        ci=ci,
        problems=tuple(problems),
        simulated=simulated,
        sessions=len(used_sessions),
    )


def _provenance(
    root: str | Path, used: list[str], sessions: list[ThresholdSession], simulated: bool
) -> dict[str, str]:
    proc = sessions[0].procedure
    psy = proc["psychometric"]
    starts = sorted(s.start_utc for s in sessions if s.start_utc)
    now = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    con = sessions[0].contactor
    cal = sessions[0].calibration
    who = ", ".join(used)
    if simulated:
        who += " (SIMULATED: answers of vibrotex's simulated participant, not of people)"
    return {
        "dataset": f"{Path(root).resolve()} ({len(sessions)} threshold session(s))",
        "participants": who,
        "procedure": (
            f"{proc['paradigm']}, {_METHOD_NAME[proc['method']]}, "
            f"{proc['trials_per_frequency']} trials per frequency; threshold = the "
            f"{psy['family']} function's alpha ({_ESTIMATOR[proc['method']]}), lapse "
            f"{psy['lapse']:g}; curve = "
            + ("that participant's thresholds" if len(used) == 1 else "median over participants")
        ),
        "date": (
            f"sessions {starts[0]} to {starts[-1]}; fitted {now}" if starts else f"fitted {now}"
        ),
        "contactor": (
            f"{float(con['diameter_mm']):g} mm diameter ({float(con['area_cm2']):.2f} cm^2)"
        ),
        "calibration": (f"{cal.get('source', '?')}; {len(cal.get('gain_db') or [])} gain row(s)"),
    }


# --------------------------------------------------------------------------- output


def curve_csv(result: CurveResult) -> str:
    """The curve file: ``# source:`` and provenance comments, header, one row per frequency."""
    prov = result.provenance
    count = len(result.participants)
    who = "1 participant" if count == 1 else f"{count} participants"
    lines = [
        f"# source: vibrotex thresholds: detection thresholds measured on this lab's display, "
        f"{who}{' (simulated)' if result.simulated else ''}",
        *(f"# {k}: {v}" for k, v in prov.items()),
        f"# ci: {result.ci}",
        *(
            [
                f"# range: measured {result.points[0].frequency_hz:g}-"
                f"{result.points[-1].frequency_hz:g} Hz; the codec holds the end thresholds "
                "beyond it"
            ]
            if result.points
            else []
        ),
        "# units: frequency_hz in Hz; threshold_db_re_1um = 20 log10(peak displacement / 1 um) "
        "at the skin; n = participants",
        "frequency_hz,threshold_db_re_1um,ci_low_db,ci_high_db,n",
    ]
    for p in result.points:
        lines.append(
            f"{p.frequency_hz!r},{round(p.threshold_db, 3)!r},{round(p.ci_low_db, 3)!r},"
            f"{round(p.ci_high_db, 3)!r},{p.n}"
        )
    return "\n".join(lines) + "\n"


def result_json(result: CurveResult, output: str | None = None) -> dict[str, Any]:
    """The ``--json`` object: provenance, every fit, the curve, the problems."""
    return {
        "format": "vibrotex-thresholds/1",
        "dataset": result.dataset,
        "participants": list(result.participants),
        "sessions": result.sessions,
        "simulated": result.simulated,
        "provenance": result.provenance,
        "ci": result.ci,
        "fits": [asdict(t) for t in result.fits],
        "curve": [asdict(p) for p in result.points],
        "problems": [str(p) for p in result.problems],
        "output": output,
    }
