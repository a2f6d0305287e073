"""Storage: a Psych-DS dataset written append-only, one fsynced trial at a time.

The layers, from the highest to the lowest (after AxoPy's ``storage.py``):

* :class:`Storage` is a dataset directory. It writes ``dataset_description.json`` once,
  names session files, tells whether a session is absent, incomplete or complete, and
  refuses to overwrite one.
* :class:`SessionWriter` is one session: the trial CSV (append-only, each row flushed and
  fsynced before the next trial starts), the JSON-lines journal beside it, and the session
  metadata JSON (rewritten atomically: temp file, fsync, :func:`os.replace`).

Layout (Psych-DS, psych-ds.github.io; see ``docs/CONTRACTS.md``)::

    DIR/dataset_description.json
    DIR/data/study-<study>_subject-<id>_session-<n>_data.csv
    DIR/data/study-<study>_subject-<id>_session-<n>_journal.jsonl
    DIR/data/study-<study>_subject-<id>_session-<n>_session.json

The rows' columns and their validation are a :class:`RowFormat`: the rating trials of
``data_schema/trial.schema.json`` by default (:data:`RATING_ROWS`). Another task's rows (the
threshold task's, :mod:`experiment.session.threshold_records`) carry the Psych-DS keyword
``task-<task>`` in their file names, ``..._session-<n>_task-threshold_data.csv``, so that the
two kinds of session never share a file name and each reader finds its own.

Crash safety: a ``kill -9`` at any moment loses at most the trial in progress. A row is
either entirely on disk (it ends in a newline) or torn; :func:`repair_torn_tail` cuts a torn
tail off on resume and says what it cut. Nothing here ever truncates a complete row.
"""

from __future__ import annotations

import csv
import glob
import io
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from experiment.errors import SessionStopped, StorageError, VibrotexError
from experiment.fileio import atomic_write, dumps_json, fsync_dir
from experiment.session.sessionfiles import (
    intact_length,
    open_session_file,
    read_journal,
    read_session_bytes,
    read_session_json,
    read_trials,
    repair_torn_tail,
    trial_rows,
)

__all__ = [
    "JOURNAL_EVENTS",
    "RATING_ROWS",
    "RowFormat",
    "SessionPaths",
    "SessionWriter",
    "Storage",
    "atomic_write_text",
    "file_label",
    "dataset_description",
    "format_trial_row",
    "open_session_file",
    "read_journal",
    "read_session_json",
    "read_trials",
    "repair_torn_tail",
    "utc_now",
]

from experiment.session.records import (
    TRIAL_COLUMNS,
    TRIAL_FORMAT_VERSION,
    format_row,
    format_version,
    record_errors,
)
from experiment.session.rowformat import RowFormat, csv_line

#: Event names a session journal may hold.
JOURNAL_EVENTS = frozenset(
    {
        "session_start",
        "preflight",
        "trial_started",
        "trial_done",
        "skipped",
        "undo",
        "replay",
        "pause",
        "unpause",
        "device_fault",
        "reconnected",
        "telemetry",
        "resume",
        "repair",
        "mixed_responders",
        "abort",
        "session_end",
    }
)

_LABEL_RE = re.compile(r"^[A-Za-z0-9]+$")
_SUBJECT_RE = re.compile(r"_subject-([A-Za-z0-9]+)_session-")
_MAX_SESSION = 10_000
#: Longest file-name label of a study or participant (file names stay far below 255 bytes).
MAX_LABEL = 64
#: Largest session file resume will read (a session of 100,000 trials is about 30 MB).
_MAX_SESSION_BYTES = 256 * 1024 * 1024


def utc_now() -> str:
    """Current time as ISO 8601 UTC with milliseconds, e.g. ``2026-01-02T03:04:05.678Z``."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def file_label(value: str, what: str) -> str:
    """Return ``value`` as a Psych-DS file-name value (letters and digits only).

    Psych-DS file names are ``keyword-value`` pairs joined by ``_``, so a value may hold
    neither ``-`` nor ``_``. A study name such as ``okamoto2013-wood`` becomes
    ``okamoto2013wood`` in file names (the CSV's ``study`` column keeps the full name);
    a participant id must already be letters and digits, because silently changing it
    could merge two participants.
    """
    shown = value if len(value or "") <= 40 else value[:40] + "..."
    if what == "study":
        label = re.sub(r"[^A-Za-z0-9]", "", value)
        if not label:
            raise StorageError(f"study name {shown!r} has no letters or digits for a file name")
        if len(label) > MAX_LABEL:
            raise StorageError(f"study name {shown!r} is longer than {MAX_LABEL} characters")
        return label
    if not _LABEL_RE.match(value or ""):
        raise StorageError(
            f"{what} id {shown!r} must be letters and digits only (Psych-DS file names), e.g. P01"
        )
    if len(value) > MAX_LABEL:
        raise StorageError(f"{what} id {shown!r} is longer than {MAX_LABEL} characters")
    return value


def _lock(fd: int, path: Path) -> None:
    """Hold an exclusive advisory lock on a session's CSV while it runs (freed at exit, even
    after kill -9), so that two processes can never append to one session."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise StorageError(
            "this session is open in another vibrotex process; finish or stop that one first",
            path=path,
        ) from None


def _clear_stub(p: SessionPaths) -> bool:
    """Remove the remains of a session that was killed while it was being created.

    A kill -9 between creating the CSV and writing the metadata (a few milliseconds) leaves
    a CSV with at most its header, and no metadata. Nothing of a participant's is in it, so
    it is removed (under the session lock, so that a process still creating it is never
    disturbed) and the session can start. Anything else is left alone. Returns True when the
    session is absent afterwards.
    """
    if p.meta.exists() or not p.data.exists():
        return False
    fd = open_session_file(p.data, os.O_RDONLY)
    try:
        _lock(fd, p.data)
        if read_session_bytes(p.data).count(b"\n") > 1:  # a trial row: real data, never removed
            return False
        p.data.unlink()
        p.journal.unlink(missing_ok=True)
    finally:
        os.close(fd)
    fsync_dir(p.data.parent)
    return True


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically and durably (:func:`experiment.fileio.atomic_write`)."""
    atomic_write(path, text, durable=True)


def format_trial_row(record: Mapping[str, Any]) -> dict[str, str]:
    """Validate a typed trial record against ``trial.schema.json`` and return its CSV strings.

    Raises :class:`StorageError` for a record the schema rejects (nothing is written), or one
    with a line break in a value (every row is one line, which makes torn rows detectable).
    """
    full = {c: record.get(c) for c in TRIAL_COLUMNS}
    problems = record_errors(full)
    if problems:
        raise StorageError(f"refusing to write an invalid trial record: {problems[0]}")
    row = format_row(full)
    for key, text in row.items():
        if "\n" in text or "\r" in text:
            raise StorageError(f"trial field {key!r} contains a line break: {text!r}")
    return row


def _csv_line(row: Mapping[str, str], columns: tuple[str, ...] = TRIAL_COLUMNS) -> str:
    return csv_line(row, columns)


#: The rows of a dissimilarity-rating session (``data_schema/trial.schema.json``).
RATING_ROWS = RowFormat(TRIAL_COLUMNS, format_trial_row)


def dataset_description(name: str, description: str = "") -> dict[str, Any]:
    """A Psych-DS ``dataset_description.json``: a schema.org Dataset with ``variableMeasured``.

    ``variableMeasured`` lists every trial column (``data_schema/trial.schema.json``).
    """
    from experiment import __version__

    return {
        "@context": "https://schema.org/",
        "@type": "Dataset",
        "name": name,
        "description": description
        or f"Dissimilarity ratings of compressed vibrotactile textures ({name}), recorded with "
        "vibrotex (Okamoto & Yamada, IEEE ToH 6(1), 2013, made into software).",
        "variableMeasured": list(TRIAL_COLUMNS),
        "creator": {"@type": "SoftwareApplication", "name": "vibrotex", "version": __version__},
        "dateCreated": utc_now(),
    }


@dataclass(frozen=True)
class SessionPaths:
    """The three files of one session."""

    data: Path
    journal: Path
    meta: Path

    @property
    def stem(self) -> str:
        """``study-<study>_subject-<id>_session-<n>``."""
        return self.data.name.removesuffix("_data.csv")


class SessionWriter:
    """One session's files, append-only. Create through :class:`Storage`.

    Every :meth:`append_trial` and :meth:`journal` call writes one complete line, flushes
    it and fsyncs the file before returning, so the next trial starts only after the last one
    is on disk. ``rows`` is the kind of row the CSV holds (:data:`RATING_ROWS` by default).
    """

    def __init__(
        self,
        paths: SessionPaths,
        metadata: dict[str, Any],
        *,
        new: bool,
        csv_fd: int | None = None,
        rows: RowFormat = RATING_ROWS,
    ) -> None:
        self.paths = paths
        self.rows = rows
        self.metadata = dict(metadata)
        flags = os.O_WRONLY | os.O_APPEND | (os.O_CREAT | os.O_EXCL if new else 0)
        if csv_fd is None:
            fd = open_session_file(paths.data, flags)
            try:
                _lock(fd, paths.data)
            except BaseException:
                os.close(fd)
                raise
        else:  # already opened (append mode) and locked by the caller
            fd = csv_fd
        self._csv = os.fdopen(fd, "w", encoding="utf-8", newline="")
        self._jsonl = os.fdopen(
            open_session_file(paths.journal, flags), "w", encoding="utf-8", newline=""
        )
        self._resumable = not new  # a session being created has nothing to resume yet
        if new:
            self._write_line(self._csv, rows.header())
            self.write_metadata()
            fsync_dir(paths.data.parent)
        self._resumable = True

    def _write_line(self, fh: io.TextIOBase, line: str) -> None:
        try:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        except OSError as exc:  # disk full, I/O error, removed drive: stop with what is saved
            which = self.paths.data if fh is self._csv else self.paths.journal
            if not self._resumable:  # the session's files are being created
                raise StorageError(
                    f"cannot write: {exc.strerror or exc}; the session was not created. Fix "
                    "the cause, then run it again",
                    path=which,
                ) from None
            raise SessionStopped(
                f"cannot write: {exc.strerror or exc}; every trial recorded so far is on disk. "
                "Fix the cause, then continue with --resume (a torn last line is repaired)",
                path=which,
            ) from None

    def append_trial(self, record: Mapping[str, Any]) -> dict[str, str]:
        """Append one trial record (flushed and fsynced); return the strings written."""
        row = self.rows.format_row(record)
        self._write_line(self._csv, self.rows.line(row))
        return row

    def journal(self, event: str, **fields: Any) -> None:
        """Append one journal event ``{"t": <utc>, "event": event, ...}`` (fsynced)."""
        if event not in JOURNAL_EVENTS:
            raise ValueError(f"unknown journal event {event!r}")
        entry = {"t": utc_now(), "event": event, **fields}
        self._write_line(self._jsonl, dumps_json(entry, default=str) + "\n")

    def write_metadata(self, **updates: Any) -> None:
        """Merge ``updates`` into the session metadata and rewrite it atomically."""
        self.metadata.update(updates)
        try:
            text = json.dumps(self.metadata, indent=2, default=str, allow_nan=False) + "\n"
        except ValueError:
            raise StorageError(
                "refusing to write NaN or Infinity into the session metadata (strict JSON)",
                path=self.paths.meta,
            ) from None
        try:
            atomic_write_text(self.paths.meta, text)
        except VibrotexError as exc:  # disk full, I/O error: the old metadata stays whole
            if not self._resumable:
                raise
            raise SessionStopped(
                f"{exc.message}; every trial recorded so far is on disk. Fix the cause, then "
                "continue with --resume",
                path=self.paths.meta,
            ) from None

    def close(self) -> None:
        """Close the files (every line is already on disk)."""
        for fh in (self._csv, self._jsonl):
            if not fh.closed:
                try:
                    fh.close()
                except OSError:  # a write already failed and was reported; fds are released
                    pass

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Storage:
    """A Psych-DS dataset directory that never overwrites a session.

    Parameters
    ----------
    root : path
        The dataset directory ``DIR``; created when missing.
    rows : RowFormat
        The kind of session this storage writes and reads (:data:`RATING_ROWS` by default);
        its ``task`` keyword goes into the file names.
    """

    def __init__(self, root: str | os.PathLike[str], *, rows: RowFormat = RATING_ROWS) -> None:
        self.root = Path(root)
        self.data_dir = self.root / "data"
        self.rows = rows

    # -- dataset -------------------------------------------------------------------
    def ensure_dataset(self, description: Mapping[str, Any]) -> Path:
        """Create ``DIR/data/`` and write ``dataset_description.json`` if it is missing.

        An existing description is left alone (another study may share the dataset) but for
        ``variableMeasured``, which is merged so it lists every column of every task's rows
        (a threshold study and a rating study in one dataset): rewritten atomically when it
        gains a column.
        """
        try:
            self.data_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(
                f"cannot create data directory: {exc.strerror}", path=self.root
            ) from None
        fsync_dir(self.root)
        path = self.root / "dataset_description.json"
        if path.exists():
            current = read_session_json(path)
            if not isinstance(current, dict):
                raise StorageError("expected a JSON object", path=path)
            have = current.get("variableMeasured")
            have = list(have) if isinstance(have, list) else []
            new = [v for v in description.get("variableMeasured", []) if v not in have]
            if new:
                current["variableMeasured"] = have + new
                atomic_write_text(path, json.dumps(current, indent=2) + "\n")
            return path
        atomic_write_text(path, json.dumps(dict(description), indent=2) + "\n")
        return path

    # -- sessions ------------------------------------------------------------------
    def paths(self, study: str, subject: str, session: int) -> SessionPaths:
        """File paths of one session (validating the file-name values)."""
        if not isinstance(session, int) or not 1 <= session <= _MAX_SESSION:
            raise StorageError(f"session number must be 1..{_MAX_SESSION}, got {session!r}")
        stem = (
            f"study-{file_label(study, 'study')}_subject-{file_label(subject, 'participant')}"
            f"_session-{session}"
        )
        if self.rows.task is not None:
            stem += f"_task-{file_label(self.rows.task, 'task')}"
        d = self.data_dir
        return SessionPaths(
            d / f"{stem}_data.csv", d / f"{stem}_journal.jsonl", d / f"{stem}_session.json"
        )

    def status(self, study: str, subject: str, session: int) -> str:
        """``"absent"``, ``"complete"`` or ``"incomplete"`` for one session."""
        p = self.paths(study, subject, session)
        try:
            if not (p.data.exists() or p.journal.exists() or p.meta.exists()):
                return "absent"
        except OSError as exc:  # a path too long, a folder we may not enter ...
            raise StorageError(
                f"cannot look for the session: {exc.strerror}", path=p.data
            ) from None
        try:
            meta = read_session_json(p.meta)
        except StorageError:
            return "incomplete"
        ok = isinstance(meta, dict) and meta.get("status") == "completed"
        return "complete" if ok else "incomplete"

    def read_metadata(self, study: str, subject: str, session: int) -> dict[str, Any] | None:
        """A session's metadata, or None when it is missing or not a JSON object (read
        strictly and without following a link, :func:`read_session_json`)."""
        p = self.paths(study, subject, session)
        try:
            meta = read_session_json(p.meta)
        except StorageError:
            return None
        return meta if isinstance(meta, dict) else None

    def subjects(self) -> set[str]:
        """Every participant id with a session file in the dataset (any study)."""
        if not self.data_dir.is_dir():
            return set()
        out = set()
        for path in self.data_dir.glob("study-*_subject-*_session-*_*"):
            m = _SUBJECT_RE.search(path.name)
            if m:
                out.add(m.group(1))
        return out

    def participant_clash(self, subject: str) -> str | None:
        """An existing participant id that equals ``subject`` ignoring case but is spelled
        otherwise (``P01`` for ``p01``), or None. On a file system that ignores case their
        files would be one and the same."""
        folded = subject.casefold()
        others = sorted(s for s in self.subjects() if s.casefold() == folded and s != subject)
        return others[0] if others else None

    def ensure_current_format(self, study: str, subject: str, session: int) -> None:
        """Refuse to append to a session CSV written in another trial format (read only its
        header; nothing is repaired or written)."""
        p = self.paths(study, subject, session)
        try:
            fd = open_session_file(p.data, os.O_RDONLY)  # never through a link
            with open(fd, encoding="utf-8", newline="") as fh:
                header = next(csv.reader([fh.readline()]), [])
        except (StorageError, OSError, UnicodeDecodeError, csv.Error):
            return  # missing or unreadable: open_for_resume says what is wrong
        if not header or tuple(header) == self.rows.columns or self.rows is not RATING_ROWS:
            return  # another task's rows have one format (read_trials checks the header)
        version = format_version(header)
        if version is not None and version != TRIAL_FORMAT_VERSION:
            nxt = self.next_free_session(study, subject)
            raise StorageError(
                f"session {session} of participant {subject} was recorded in trial format "
                f"{version} (an earlier vibrotex); this version writes format "
                f"{TRIAL_FORMAT_VERSION} and cannot continue it. The analysis still reads it; "
                f"start a new session with --session {nxt}",
                path=p.data,
            )

    def incomplete_sessions(self, study: str, subject: str) -> list[int]:
        """The numbers of this participant's sessions of ``study`` (of this storage's task)
        that were started and not completed, in order."""
        stem = self.paths(study, subject, 1).data.name.split("_session-", 1)[0]
        found: set[int] = set()
        if self.data_dir.is_dir():
            for path in self.data_dir.glob(f"{glob.escape(stem)}_session-*"):
                m = re.match(r"_session-([1-9][0-9]{0,5})_", path.name[len(stem) :])
                if m and int(m.group(1)) <= _MAX_SESSION:
                    found.add(int(m.group(1)))
        return sorted(n for n in found if self.status(study, subject, n) == "incomplete")

    def _next_step(self, study: str, subject: str, done: int) -> str:
        """What to run instead of session ``done``, which is complete: resume the latest
        incomplete session of the participant if there is one, else start the next."""
        nxt = self.next_free_session(study, subject)
        pending = [n for n in self.incomplete_sessions(study, subject) if n != done]
        if pending:
            k = pending[-1]
            return (
                f"session {k} is incomplete: resume it with --session {k} --resume, "
                f"or start a new session with --session {nxt}"
            )
        return f"start a new session with --session {nxt}"

    def next_free_session(self, study: str, subject: str) -> int:
        """The smallest session number with no files for this study and participant."""
        for n in range(1, _MAX_SESSION + 1):
            if self.status(study, subject, n) == "absent":
                return n
        raise StorageError("no free session number")  # pragma: no cover

    def ensure_new(self, study: str, subject: str, session: int) -> None:
        """Refuse a session that exists, saying how to resume it or start the next one.

        The remains of a session killed while it was being created (no metadata, no trial)
        are cleared instead (:func:`_clear_stub`).

        A participant id that differs from an existing one only in case (``p01`` beside
        ``P01``) is refused too.

        Raises
        ------
        StorageError
            The session exists, or the id clashes with another in case.
        """
        p = self.paths(study, subject, session)
        other = self.participant_clash(subject)
        if other is not None:
            raise StorageError(
                f"participant id {subject} differs from the existing {other} only in case; ids "
                f"are compared ignoring case (a file system that ignores case would mix their "
                f"files): use {other} for that participant, or another id"
            )
        state = self.status(study, subject, session)
        if state != "absent" and _clear_stub(p):
            state = "absent"
        if state == "incomplete":  # being run right now is not "resume it"
            self.ensure_idle(study, subject, session)
        if state != "absent":
            nxt = self.next_free_session(study, subject)
            how = (
                f"resume it with --resume, or start a new session with --session {nxt}"
                if state == "incomplete"
                else f"it is complete; {self._next_step(study, subject, session)}"
            )
            if p.meta.is_symlink():  # unreadable, so "incomplete"; a resume would be refused
                how = (
                    "its metadata file is a symbolic link, which vibrotex never follows: "
                    f"restore the session's own file, or start a new session with --session {nxt}"
                )
            raise StorageError(
                f"session {session} of participant {subject} already exists "
                f"({state}, {p.data}); refusing to overwrite: {how}"
            )

    def ensure_idle(self, study: str, subject: str, session: int) -> None:
        """Refuse early when another process holds the session (before any device work).

        Takes and releases the session lock; :meth:`open_for_resume` takes it for good.
        """
        p = self.paths(study, subject, session)
        if not p.data.exists():
            return
        fd = open_session_file(p.data, os.O_RDONLY)
        try:
            _lock(fd, p.data)
        finally:
            os.close(fd)  # closing the descriptor releases the probe's lock

    def create_session(
        self, study: str, subject: str, session: int, metadata: Mapping[str, Any]
    ) -> SessionWriter:
        """Start a new session; refuse if any of its files exists (:meth:`ensure_new`)."""
        self.ensure_new(study, subject, session)
        p = self.paths(study, subject, session)
        self.data_dir.mkdir(parents=True, exist_ok=True)
        try:
            return SessionWriter(p, dict(metadata), new=True, rows=self.rows)
        except FileExistsError as exc:  # a race with another process
            raise StorageError(f"session file appeared while creating it: {exc.filename}") from None

    def rows_on_disk(self, study: str, subject: str, session: int) -> list[dict[str, str]]:
        """The trial rows of a session as :meth:`open_for_resume` will find them (a torn
        last line left out, as its repair cuts it), read without changing anything: for the
        checks a resume makes before it touches the device or a file."""
        p = self.paths(study, subject, session)
        if not p.data.exists():
            return []
        data = read_session_bytes(p.data, _MAX_SESSION_BYTES)
        data = data[: intact_length(data, "csv", len(self.rows.columns))]
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StorageError(f"not UTF-8 text (byte {exc.start})", path=p.data) from None
        return trial_rows(io.StringIO(text, newline=""), p.data, self.rows.columns)

    def open_for_resume(
        self, study: str, subject: str, session: int
    ) -> tuple[SessionWriter, list[dict[str, str]], list[str]]:
        """Reopen an incomplete session for appending.

        Repairs torn last lines of the CSV and journal first. Returns the writer, the trial
        rows already on disk, and notes on what was repaired.
        """
        p = self.paths(study, subject, session)
        state = self.status(study, subject, session)
        if state == "absent":
            raise StorageError(
                f"session {session} of participant {subject} does not exist; "
                "nothing to resume (run without --resume to start it)"
            )
        if state == "complete":
            raise StorageError(
                f"session {session} of participant {subject} is already complete; "
                f"{self._next_step(study, subject, session)}"
            )
        if not p.meta.exists():
            n_rows = p.data.read_bytes().count(b"\n") - 1 if p.data.exists() else 0
            if n_rows <= 0:
                raise StorageError(
                    f"session {session} of participant {subject} was stopped while it was being "
                    "created and recorded nothing; run without --resume to start it again",
                    path=p.data,
                )
            nxt = self.next_free_session(study, subject)
            raise StorageError(
                f"session metadata is missing ({n_rows if n_rows > 0 else 'no'} trial rows on "
                "disk), so what was run cannot be stated; the session cannot be resumed. "
                f"Start session {nxt} with --session {nxt}",
                path=p.meta,
            )
        meta = read_session_json(p.meta)
        if not isinstance(meta, dict):
            raise StorageError("session metadata is not a JSON object", path=p.meta)
        self.ensure_current_format(study, subject, session)  # before any repair
        for f in (p.data, p.journal):
            if f.exists() and f.stat().st_size > _MAX_SESSION_BYTES:
                raise StorageError(
                    f"{f.stat().st_size} bytes is far more than a session writes; "
                    "refusing to resume from it",
                    path=f,
                )
        # Lock first: never repair a file another process is still writing.
        fd = open_session_file(p.data, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        try:
            _lock(fd, p.data)
            notes = []
            for path, kind in ((p.data, "csv"), (p.journal, "jsonl")):
                if path.exists():
                    note = repair_torn_tail(path, kind=kind, n_fields=len(self.rows.columns))
                    if note:
                        notes.append(note)
            if p.data.stat().st_size == 0:  # no header (or a torn one, cut off above)
                os.write(fd, self.rows.header().encode("utf-8"))
                os.fsync(fd)
                notes.append(f"rewrote the header of {p.data.name}")
            rows = read_trials(p.data, self.rows.columns)
        except BaseException:
            os.close(fd)
            raise
        writer = SessionWriter(p, meta, new=False, csv_fd=fd, rows=self.rows)
        return writer, rows, notes

    def sessions(self) -> Iterable[SessionPaths]:
        """Every session in the dataset (by its data CSV)."""
        if not self.data_dir.is_dir():
            return []
        out = []
        task = self.rows.task
        pattern = "study-*_subject-*_session-*" + (f"_task-{task}" if task else "") + "_data.csv"
        for data in sorted(self.data_dir.glob(pattern)):
            if task is None and "_task-" in data.name:
                continue  # another task's session
            stem = data.name.removesuffix("_data.csv")
            out.append(
                SessionPaths(
                    data,
                    data.with_name(f"{stem}_journal.jsonl"),
                    data.with_name(f"{stem}_session.json"),
                )
            )
        return out
