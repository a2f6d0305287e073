"""Load a Psych-DS dataset of trial records for analysis.

Layout (``docs/CONTRACTS.md``)::

    DIR/dataset_description.json
    DIR/data/study-<study>_subject-<id>_session-<n>_data.csv     (trial.schema.json rows)
    DIR/data/study-<study>_subject-<id>_session-<n>_session.json (``analysis`` settings)

Every data file is checked on its own: CSV shape, each row typed and validated against
``data_schema/trial.schema.json`` (column by column, all files at once, by checks compiled
from the schema; a row they flag, and a file in format 1, through
:func:`experiment.session.records.parse_row`, whose message and line are reported:
:mod:`analysis.trialfiles`), consistency with its file name, the identity of its rows
(``(trial, attempt)`` unique, at most one ``completed`` row per trial:
:func:`experiment.session.records.identity_errors`), and duplication of a whole session by
another file; each row agrees with itself and with the protocol its session metadata records,
and a dataset holds one study unless one is chosen (:mod:`analysis.consistency`). A bad file
is reported by name with the reason (:class:`Problem`) and left out;
the rest is still analysed. A torn last line (a session that crashed mid-write) is dropped with
a warning, as :func:`experiment.session.storage.repair_torn_tail` would on resume. Files in
trial format 1 (no ``attempt`` or ``responder`` column) are read with the attempts from the
file order and the responder from the session metadata (:func:`analysis.trialfiles.read_rows`).

Each trial is analysed by its completed row (:func:`analysis.checks.completed_rows`); presentations that were
skipped, timed out, faulted or aborted are counted per participant in the notes
(:func:`analysis.checks.skip_notes`), and so are the analysed trials whose pair was presented more
than once or whose rating was undone and given again (``plays``, ``undos``; unknown in formats
1 and 2: :func:`analysis.checks.trial_event_notes`), and the participants whose median hand speed
lies outside the protocol's velocity range (``speed_a_mm_s``, ``speed_b_mm_s``:
:func:`analysis.handspeed.hand_speed_notes`). Practice trials and trials never completed are excluded from
:attr:`Dataset.trials`; the catalogue of conditions (:attr:`Dataset.conditions`) keeps every
non-practice condition, so a level nobody rated is still reported.

Who answered: a session is ``people`` (every row from the keyboard), ``simulated`` (none) or
``mixed`` (:func:`analysis.checks.session_origin`). A dataset that mixes simulated or mixed sessions with
people's is refused unless ``include_simulated`` (:func:`analysis.checks.check_responders`); a dataset of
simulated sessions only is analysed and marked as simulated (:attr:`Dataset.origin`).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.checks import (
    TrialEvents,
    case_clashes,
    check_excluded,
    check_responders,
    planned_trials,
    session_origin,
    session_rows,
    skip_notes,
    trial_event_notes,
    trial_events,
    unfinished_notes,
    v1_notes,
)
from analysis.consistency import (
    check_against_metadata,
    check_one_study,
    check_rows,
    check_stimuli,
    flagged_sessions,
    protocol_versions,
    recorded_protocol_sha,
)
from analysis.handspeed import hand_speed_notes, session_speeds, velocity_range
from analysis.settings import (  # re-exported: the loaders' settings live there
    Settings,
    check_setting,
    resolve_settings,
)
from analysis.trialfiles import Rows, read_rows, typed_frames
from experiment.errors import InputError, VibrotexError
from experiment.fileio import loads_json, read_bounded
from experiment.session.records import TRIAL_FORMAT_VERSION, metadata_responders, session_responder

__all__ = [
    "Problem",
    "SessionFile",
    "Settings",
    "Dataset",
    "load_dataset",
    "resolve_settings",
    "check_setting",
    "grouped",
    "condition_catalogue",
]

#: Ignore session metadata files larger than this (they are a few kB).
MAX_METADATA_BYTES = 16 * 1024 * 1024
#: Refuse more data files than this in one dataset.
MAX_FILES = 100_000

_NAME_RE = re.compile(r"^study-([A-Za-z0-9]+)_subject-([A-Za-z0-9]+)_session-([0-9]+)_data\.csv$")

#: Columns kept for analysis (the rest of the record is provenance).
_KEEP = (
    "subject",
    "session",
    "texture",
    "method",
    "levels",
    "shift_db",
    "data_size_ratio",
    "is_control",
    "condition",
    "rating",
    "quantizer",
    "pair_order",
)


@dataclass(frozen=True)
class Problem:
    """A file-level problem. ``severity`` is ``"error"`` (file left out) or ``"warning"``."""

    path: str
    reason: str
    severity: str = "error"

    def __str__(self) -> str:
        return f"{self.path}: {self.severity}: {self.reason}"


@dataclass(frozen=True)
class SessionFile:
    """One data file that was loaded."""

    path: str
    study: str
    subject: str
    session: int
    rows: int
    analysed: int
    sha256: str
    metadata: str | None
    status: str | None
    responders: tuple[str, ...] = ()
    origin: str = "people"
    not_completed: dict[str, int] = field(default_factory=dict)
    never_completed: int = 0
    format_version: int = TRIAL_FORMAT_VERSION
    #: the session's number of trials (its metadata's ``n_trials``, practice included), and
    #: how many of them it completed; None where no metadata says
    planned_trials: int | None = None
    completed_trials: int = 0
    #: what the rows of its analysed trials say of replays and undone ratings (None: trial
    #: format 1 or 2, which did not record them: unknown)
    events: TrialEvents | None = None
    #: the hand speeds (mm/s) its analysed trials recorded, both stimuli (empty: none, or
    #: trial format 1 or 2), and the range its protocol was made for (None: not recorded)
    hand_speeds: tuple[float, ...] = ()
    velocity_range: tuple[float, float] | None = None

    def label(self) -> str:
        """``P03 session 1``."""
        return f"{self.subject} session {self.session}"


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset: analysable trials, the condition catalogue, files and problems."""

    root: str
    trials: pd.DataFrame
    conditions: pd.DataFrame
    sessions: tuple[SessionFile, ...]
    problems: tuple[Problem, ...]
    settings: Settings
    excluded_practice: int
    excluded_skipped: int
    origin: str = "people"
    simulated_sessions: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    excluded_subjects: tuple[str, ...] = ()  # left out by ``exclude`` (``--exclude``)

    @property
    def simulated(self) -> bool:
        """True when any analysed answer came from a simulated or scripted responder."""
        return self.origin != "people"

    def origin_text(self) -> str | None:
        """The line every output carries when the data are not all people's (else None)."""
        if self.origin == "simulated":
            return (
                "SIMULATED DATA: every session was answered by the simulated participant "
                "(or a script), not by people"
            )
        if self.origin == "mixed":
            shown = ", ".join(self.simulated_sessions[:5])
            more = len(self.simulated_sessions) - 5
            return (
                "INCLUDES SIMULATED DATA (--include-simulated): simulated or mixed sessions "
                f"{shown}{f' and {more} more' if more > 0 else ''} are analysed with people's"
            )
        return None


def grouped(problems: Sequence[Problem], show: int = 3) -> list[str]:
    """One line per problem, the same reason in many files collapsed after ``show`` of them."""
    by: dict[tuple[str, str], list[str]] = {}
    for p in problems:
        by.setdefault((p.severity, p.reason), []).append(p.path)
    out = []
    for (sev, reason), paths in by.items():
        for path in paths[:show]:
            out.append(f"{sev}: {path}: {reason}")
        if len(paths) > show:
            out.append(f"{sev}: ... and {len(paths) - show} more file(s): {reason}")
    return out


def _study_label(study: str) -> str:
    """File-name form of a study name (as :func:`experiment.session.storage.file_label`)."""
    return re.sub(r"[^A-Za-z0-9]", "", study)


try:
    from experiment.session.records import TRIAL_COLUMNS, parse_row
except ImportError:  # pragma: no cover - only before experiment.session.records lands
    TRIAL_COLUMNS = ()
    parse_row = None  # type: ignore[assignment]


def _check_identity(path: Path, df: pd.DataFrame) -> tuple[str, str, int]:
    """Every row must name the same study/subject/session, agreeing with the file name."""
    cols = [df[c].to_numpy() for c in ("study", "subject", "session")]
    if all(bool((c == c[0]).all()) for c in cols):  # the usual case, without a drop_duplicates
        keys = {(str(cols[0][0]), str(cols[1][0]), int(cols[2][0]))}
    else:
        keys = {
            (str(st), str(sj), int(se))
            for st, sj, se in df[["study", "subject", "session"]]
            .drop_duplicates()
            .itertuples(index=False)
        }
    if len(keys) > 1:
        shown = ", ".join(f"{s}/{p}/{n}" for s, p, n in sorted(keys)[:3])
        raise InputError(f"rows name more than one study/subject/session ({shown})")
    study, subject, session = next(iter(keys))
    m = _NAME_RE.match(path.name)
    if m:
        want = (m.group(1), m.group(2), int(m.group(3)))
        got = (_study_label(study), subject, session)
        if want != got:
            raise InputError(
                f"rows say study {study!r}, subject {subject!r}, session {session} "
                f"but the file name says study {want[0]!r}, subject {want[1]!r}, "
                f"session {want[2]}"
            )
    return study, subject, session


def _metadata_doc(meta: Path) -> dict[str, Any] | None:
    """A session metadata JSON object, or None (missing, too large, unreadable); quiet:
    :func:`_read_metadata` reports the problems."""
    try:
        doc = _read_json(meta)
    except (VibrotexError, UnicodeDecodeError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _read_json(path: Path) -> Any:
    """A metadata JSON file: no links, regular files only, bounded, strict (no NaN, no
    nesting that would recurse out)."""
    return loads_json(read_bounded(path, MAX_METADATA_BYTES, follow_symlinks=False))


def _read_metadata(
    meta: Path, problems: list[Problem], doc: dict[str, Any] | None = None
) -> tuple[dict[str, Any], str | None]:
    """Analysis settings and status of a metadata JSON (warnings); ``doc`` as read, or None."""
    if doc is None:
        if not meta.exists():
            problems.append(
                Problem(str(meta), "no session metadata; default analysis settings", "warning")
            )
            return {}, None
        try:
            doc = _read_json(meta)
        except (VibrotexError, UnicodeDecodeError, ValueError) as exc:
            why = exc.message if isinstance(exc, VibrotexError) else str(exc)
            problems.append(
                Problem(str(meta), f"unreadable session metadata ({why}); ignored", "warning")
            )
            return {}, None
        if not isinstance(doc, dict):
            problems.append(
                Problem(str(meta), "session metadata is not a JSON object; ignored", "warning")
            )
            return {}, None
    from experiment import schemas

    if (schemas.SCHEMA_DIR / "session.schema.json").exists():
        errs = schemas.errors(doc, "session")
        if errs:
            problems.append(Problem(str(meta), f"session metadata: {errs[0]}", "warning"))
    status = doc.get("status") if isinstance(doc.get("status"), str) else None
    ana = doc.get("analysis")
    if ana is None:
        return {}, status
    if not isinstance(ana, dict):
        problems.append(Problem(str(meta), "key 'analysis' is not an object; ignored", "warning"))
        return {}, status
    out: dict[str, Any] = {}
    for key, value in ana.items():
        try:
            out[key] = check_setting(key, value)
        except InputError as exc:
            problems.append(Problem(str(meta), f"analysis.{key}: {exc}; ignored", "warning"))
    return out, status


def _check_description(desc: Path, problems: list[Problem]) -> None:
    """Validate ``dataset_description.json`` (a warning: the data can still be analysed)."""
    from experiment import schemas

    try:
        doc = _read_json(desc)
    except (VibrotexError, UnicodeDecodeError, ValueError) as exc:
        why = exc.message if isinstance(exc, VibrotexError) else str(exc)
        problems.append(Problem(str(desc), f"unreadable ({why})", "warning"))
        return
    if (schemas.SCHEMA_DIR / "dataset_description.schema.json").exists():
        errs = schemas.errors(doc, "dataset_description")
        if errs:
            problems.append(
                Problem(str(desc), f"not a valid Psych-DS description: {errs[0]}", "warning")
            )


def _find_data_files(root: Path, problems: list[Problem]) -> list[Path]:
    if not root.exists():
        raise InputError("no such directory", path=root)
    if not root.is_dir():
        raise InputError("not a directory (expected a Psych-DS dataset)", path=root)
    data = root / "data"
    if not data.is_dir():
        raise InputError("not a Psych-DS dataset: no data/ folder", path=root)
    desc = root / "dataset_description.json"
    if not desc.exists():
        problems.append(Problem(str(desc), "missing (Psych-DS needs it)", "warning"))
    else:
        _check_description(desc, problems)
    files = sorted(data.rglob("*_data.csv"))  # links, FIFOs, folders too: the reader names them
    if len(files) > MAX_FILES:
        raise InputError(f"{len(files)} data files, over the limit of {MAX_FILES}", path=data)
    files = _without_other_tasks(files, problems)
    for p in files:
        if not _NAME_RE.match(p.name):
            problems.append(
                Problem(
                    str(p),
                    "file name is not study-<study>_subject-<id>_session-<n>_data.csv",
                    "warning",
                )
            )
    return files


_TASK_RE = re.compile(r"_task-([A-Za-z0-9]+)_data\.csv$")


def _without_other_tasks(files: list[Path], problems: list[Problem]) -> list[Path]:
    """Leave out the sessions of another task (``..._task-threshold_data.csv``: detection
    thresholds, fitted by ``vibrotex thresholds``), with a warning naming them."""
    out = []
    for p in files:
        m = _TASK_RE.search(p.name)
        if m is None:
            out.append(p)
            continue
        problems.append(
            Problem(
                str(p),
                f"a {m.group(1)}-task session, not a rating session: left out "
                f"(fit thresholds with vibrotex thresholds)",
                "warning",
            )
        )
    return out


def load_dataset(
    root: str | Path,
    *,
    overrides: dict[str, Any] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    include_simulated: bool = False,
    study: str | None = None,
    pool_stimuli: bool = False,
    exclude: Sequence[str] = (),
) -> Dataset:
    """Load and validate every session of a Psych-DS dataset directory.

    Parameters
    ----------
    root : path
        The dataset directory (holding ``data/``).
    overrides : dict, optional
        CLI values for the keys of :data:`SETTING_KEYS` (None = not set).
    progress : callable, optional
        Called as ``progress(i, n, file_name)`` after each file.
    include_simulated : bool
        Analyse simulated or mixed sessions together with people's (:func:`analysis.checks.check_responders`).
    study : str, optional
        Analyse this study only (files of other studies are left out with a warning).
        Without it, a dataset holding more than one study is refused
        (:func:`analysis.consistency.check_one_study`).
    pool_stimuli : bool
        Analyse a condition that sessions presented as different stimuli (a protocol,
        texture or vibrotex changed between them) as one condition, with a warning; without
        it such a dataset is refused (:func:`analysis.consistency.stimulus_clashes`).
    exclude : sequence of str
        Participant ids to leave out (a warning for each file; an id no file has is an
        error: a mistyped exclusion is not silently ignored).

    Raises
    ------
    InputError
        The directory is not a dataset, no file in it could be used, it mixes simulated
        and people's sessions without ``include_simulated``, it mixes studies and
        ``study`` is not given, or a condition was presented as different stimuli and
        ``pool_stimuli`` is not given.
    """
    if parse_row is None:  # pragma: no cover
        raise InputError("experiment.session.records is not available")
    root = Path(root)
    problems: list[Problem] = []
    files = _find_data_files(root, problems)
    sessions: list[SessionFile] = []
    per_session_settings: list[tuple[str, dict[str, Any]]] = []
    parts: list[tuple[pd.DataFrame, np.ndarray, np.ndarray, str]] = []
    by_key: dict[tuple[str, str, int], str] = {}
    by_hash: dict[str, str] = {}
    excl_practice = excl_skipped = 0
    protocol_sha: dict[str, str | None] = {}  # session file -> its protocol's SHA-256
    left_out: set[str] = set()  # participants of ``exclude`` found (and left out)
    docs: list[tuple[Path, dict[str, Any], dict[str, Any] | None]] = []
    read: dict[int, Rows] = {}
    unread: dict[int, tuple[Problem, bool]] = {}  # the problem, and whether to count progress
    for i, path in enumerate(files):
        meta_path = path.with_name(path.name.removesuffix("_data.csv") + "_session.json")
        meta_doc = _metadata_doc(meta_path)  # None: missing or unusable (named later)
        doc = meta_doc or {}
        docs.append((meta_path, doc, meta_doc))
        try:
            read[i] = read_rows(path, session_responder(doc))
        except VibrotexError as exc:
            unread[i] = (Problem(str(path), exc.message), True)
        except OSError as exc:
            unread[i] = (Problem(str(path), f"cannot read ({exc.strerror})"), False)
    typed = typed_frames(read)
    # the row checks over every typed file at once; check_rows explains a flagged one
    frames = {i: f for i, f in typed.items() if isinstance(f, pd.DataFrame) and not f.empty}
    together = pd.concat(frames.values(), ignore_index=True) if frames else None
    flagged = flagged_sessions(frames, together)
    sizes = [len(f) for f in frames.values()]
    taken = dict(zip(frames, session_rows(together, sizes), strict=True)) if frames else {}
    for i, path in enumerate(files):
        meta_path, doc, meta_doc = docs[i]
        if i in unread:
            problem, counted = unread[i]
            problems.append(problem)
            if progress and counted:
                progress(i + 1, len(files), path.name)
            continue
        rows = read[i]
        problems.extend(Problem(str(path), why, "warning") for why in rows.warnings)
        digest, version = rows.digest, rows.version
        try:
            result = typed[i]
            if isinstance(result, VibrotexError):
                raise result
            df = result
            if digest in by_hash:
                raise InputError(f"duplicate: identical to {by_hash[digest]}")
            if df.empty:
                problems.append(Problem(str(path), "no trials", "warning"))
                by_hash[digest] = path.name
                continue
            key = _check_identity(path, df)
            if study is not None and key[0] != study:
                problems.append(
                    Problem(str(path), f"study {key[0]!r}, not {study!r}; left out", "warning")
                )
                if progress:
                    progress(i + 1, len(files), path.name)
                continue
            if key[1] in exclude:
                left_out.add(key[1])
                problems.append(Problem(str(path), f"{key[1]} left out (--exclude)", "warning"))
                if progress:
                    progress(i + 1, len(files), path.name)
                continue
            if i in flagged:
                check_rows(df)
            check_against_metadata(df, doc)
            if key in by_key:
                raise InputError(
                    f"duplicate: study {key[0]!r}, subject {key[1]!r}, "
                    f"session {key[2]} is also in {by_key[key]}"
                )
        except VibrotexError as exc:
            problems.append(Problem(str(path), exc.message))
            if progress:
                progress(i + 1, len(files), path.name)
            continue
        by_key[key] = path.name
        by_hash[digest] = path.name
        if version == 1:
            reasons = v1_notes(doc, str(df["responder"].iloc[0]))
            problems.extend(Problem(str(path), why, "warning") for why in reasons)
        session_settings, status = _read_metadata(meta_path, problems, meta_doc)
        protocol_sha[str(path)] = recorded_protocol_sha(doc)
        per_session_settings.append((path.name, session_settings))
        n_rows = len(df)
        responders = taken[i].responders | metadata_responders(doc)
        not_done = taken[i].not_completed
        # each trial by its completed row (checks.completed_rows), as positions (found for
        # every session at once, checks.session_rows); the rows are taken after the loop
        rated_all, picked = taken[i].rated, taken[i].picked
        practice = taken[i].practice[picked]
        rated = rated_all[picked]
        never = int((~practice & ~rated).sum())
        analysed = picked[~practice][rated[~practice]]
        events = trial_events(df, analysed) if version >= 3 else None
        excl_practice += int(practice.sum())
        excl_skipped += never
        parts.append((df, picked[~practice], rated[~practice], path.name))
        if status is not None and status != "completed":
            problems.append(
                Problem(
                    str(path),
                    f"session status is {status!r}; its completed trials are analysed",
                    "warning",
                )
            )
        sessions.append(
            SessionFile(
                str(path),
                key[0],
                key[1],
                key[2],
                n_rows,
                int(rated[~practice].sum()),
                digest,
                str(meta_path) if meta_path.exists() else None,
                status,
                tuple(sorted(responders)),
                session_origin(responders),
                not_done,
                never,
                version,
                planned_trials(doc),
                int(rated.sum()),
                events,
                session_speeds(df, analysed),
                velocity_range(doc),
            )
        )
        if progress:
            progress(i + 1, len(files), path.name)
    check_one_study(sessions)
    check_excluded(exclude, left_out)
    if not parts:
        why = f"; {len(problems)} problem(s), first: {problems[0]}" if problems else ""
        raise InputError(f"no usable session data under {root / 'data'}{why}")
    origin, simulated = check_responders(sessions, include_simulated)
    problems.extend(Problem("(dataset)", why, "warning") for why in case_clashes(sessions))
    every = len(parts) == len(frames) and all(
        p[0] is f for p, f in zip(parts, frames.values(), strict=True)
    )  # every typed frame analysed, in order: `together` is their concatenation
    kept = _kept_rows(parts, together if every else None, extra=_STIMULI)
    problems.extend(Problem("(dataset)", w, "warning") for w in check_stimuli(kept, pool_stimuli))
    versions = protocol_versions([(s.label(), protocol_sha.get(s.path)) for s in sessions])
    if versions:
        problems.append(Problem("(dataset)", versions, "warning"))
    conditions, trials = condition_catalogue([kept.drop(columns=list(_STIMULI))], problems)
    settings = resolve_settings(per_session_settings, overrides, problems)
    return Dataset(
        str(root),
        trials,
        conditions,
        tuple(sessions),
        tuple(problems),
        settings,
        excl_practice,
        excl_skipped,
        origin,
        simulated,
        tuple(
            skip_notes(sessions)
            + trial_event_notes(sessions)
            + hand_speed_notes(sessions)
            + unfinished_notes(sessions)
        ),
        tuple(sorted(left_out)),
    )


#: The trial columns of the stimuli presented (checked by :func:`analysis.consistency.check_stimuli`).
_STIMULI = ("stimulus_a", "stimulus_b")


def _kept_rows(
    parts: Sequence[tuple[pd.DataFrame, np.ndarray, np.ndarray, str]],
    together: pd.DataFrame | None = None,
    extra: Sequence[str] = (),
) -> pd.DataFrame:
    """The analysed rows of every session in one frame: :data:`_KEEP`, ``extra`` and
    ``status`` of the rows at each session's positions, ``rated`` and ``file``, as the
    sessions' frames concatenated (one concatenation of the whole frames, then the columns:
    the same frame as concatenating the columns of each, without a copy per session; and one
    take). ``together``: that concatenation, if the caller has it."""
    cols = [*_KEEP, *extra, "status"]
    if together is None:
        together = pd.concat([df for df, _, _, _ in parts], ignore_index=True)
    allrows = together[cols]
    offsets = np.cumsum([0] + [len(df) for df, _, _, _ in parts[:-1]])
    take = np.concatenate([pos + off for (_, pos, _, _), off in zip(parts, offsets, strict=True)])
    out = allrows.iloc[take].reset_index(drop=True)
    out["rated"] = np.concatenate([rated for _, _, rated, _ in parts]).astype(bool)
    out["file"] = np.repeat([name for *_, name in parts], [pos.size for _, pos, _, _ in parts])
    return out


def condition_catalogue(
    frames: list[pd.DataFrame], problems: list[Problem]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The condition catalogue and the rated trials of the sessions' frames.

    Each frame holds :data:`_KEEP`, ``status``, ``rated`` and ``file`` for one session's
    non-practice trials. A condition whose data size varies across trials is a warning.
    """
    allrows = pd.concat(frames, ignore_index=True)
    conditions = (
        allrows.groupby("condition", sort=True)
        .agg(
            texture=("texture", "first"),
            method=("method", "first"),
            levels=("levels", "first"),
            shift_db=("shift_db", "first"),
            data_size_ratio=("data_size_ratio", "mean"),
            ratio_max=("data_size_ratio", "max"),
            ratio_min=("data_size_ratio", "min"),
            trials=("rated", "size"),
            rated=("rated", "sum"),
        )
        .reset_index()
    )
    # max - min by the grouped max and min (not a Python function per condition)
    spread = (conditions.pop("ratio_max") - conditions.pop("ratio_min")).astype(float)
    conditions.insert(conditions.columns.get_loc("trials"), "ratio_spread", spread)
    for c in conditions.itertuples():
        if c.ratio_spread > 1e-9:
            problems.append(
                Problem(
                    "(dataset)",
                    f"condition {c.condition}: data_size_ratio "
                    f"varies by {c.ratio_spread:.3g} across trials; using the "
                    "mean",
                    "warning",
                )
            )
    trials = allrows.loc[allrows["rated"]].drop(columns=["rated", "status"]).reset_index(drop=True)
    trials["rating"] = trials["rating"].astype(float)
    return conditions, trials
