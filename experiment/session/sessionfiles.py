"""Opening a session's files safely: no symbolic links, regular files only, bounded reads.

A session CSV or journal replaced by a link must not make a resume read, repair (cut a torn
last line, :func:`repair_torn_tail`) or append to the file it points to (issue 10), and a
metadata file is read strictly. Every refusal is a
one-line :class:`~experiment.errors.StorageError` naming the file.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import stat
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from experiment.errors import StorageError
from experiment.fileio import loads_json
from experiment.session.records import TRIAL_COLUMNS, TRIAL_FORMAT_VERSION, format_version

__all__ = [
    "intact_length",
    "open_session_file",
    "read_journal",
    "read_session_bytes",
    "read_session_json",
    "read_trials",
    "repair_torn_tail",
    "trial_rows",
]

#: Largest session metadata file read back (it is a few kB; the protocol copy included).
MAX_META_BYTES = 16 * 1024 * 1024


def open_session_file(path: Path, flags: int, mode: int = 0o644) -> int:
    """Open a session file without following a symbolic link; regular files only.

    A session CSV or journal replaced by a link must not make a resume read, repair or
    append to the file it points to (``O_NOFOLLOW``, then :func:`os.fstat` of the
    descriptor). Every refusal is a one-line :class:`StorageError` naming the file.
    """
    flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise StorageError("is a symbolic link; refusing to follow it", path=path) from None
        what = "write" if flags & (os.O_WRONLY | os.O_RDWR) else "read"
        raise StorageError(f"cannot {what}: {exc.strerror or exc}", path=path) from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise StorageError("not a regular file; refusing to use it", path=path)
    return fd


def read_session_bytes(path: Path, limit: int = 256 * 1024 * 1024) -> bytes:
    """The bytes of a session file (no links, regular files only, at most ``limit``)."""
    fd = open_session_file(path, os.O_RDONLY)
    try:
        size = os.fstat(fd).st_size
        if size > limit:
            raise StorageError(f"{size} bytes is far more than a session writes", path=path)
        with os.fdopen(os.dup(fd), "rb") as fh:
            return fh.read(limit + 1)
    finally:
        os.close(fd)


def read_session_json(path: Path) -> Any:
    """A session JSON file (metadata), strictly parsed (:func:`experiment.fileio.loads_json`)."""
    raw = read_session_bytes(path, MAX_META_BYTES)
    try:
        return loads_json(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise StorageError(f"not valid JSON ({exc})", path=path) from None


def repair_torn_tail(path: Path, *, kind: str = "csv", n_fields: int | None = None) -> str | None:
    """Cut a torn last line (a partial write cut short by a crash) off ``path``.

    A complete line ends in ``\\n``; bytes after the last newline are a torn write. For
    ``kind="jsonl"`` a last line that does not parse as JSON also counts as torn; for
    ``kind="csv"`` one with the wrong number of fields (``n_fields``, default the rating
    trial's) does. Returns a description of what was removed, or None when the file was intact.
    Only the tail is ever removed.
    """
    path = Path(path)
    fd = open_session_file(path, os.O_RDWR)
    try:
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read()
        return _cut_torn_tail(fd, path, data, kind, n_fields or len(TRIAL_COLUMNS))
    finally:
        os.close(fd)


def intact_length(data: bytes, kind: str = "csv", n_fields: int | None = None) -> int:
    """The length of ``data`` (a session file's bytes) without its torn last line: what
    :func:`repair_torn_tail` keeps, computed without touching the file."""
    if not data:
        return 0
    if not data.endswith(b"\n"):
        return data.rfind(b"\n") + 1
    start = data.rfind(b"\n", 0, len(data) - 1) + 1
    if not _line_ok(data[start:], kind, n_fields or len(TRIAL_COLUMNS)):
        return start
    return len(data)


def _cut_torn_tail(fd: int, path: Path, data: bytes, kind: str, n_fields: int) -> str | None:
    """Truncate the open file ``fd`` (holding ``data``) before its torn last line, if any."""
    cut = intact_length(data, kind, n_fields)
    if cut == len(data):
        return None
    torn = data[cut:]
    try:
        os.ftruncate(fd, cut)
        os.fsync(fd)
    except OSError as exc:
        raise StorageError(f"cannot repair: {exc.strerror or exc}", path=path) from None
    preview = torn[:60].decode("utf-8", "replace")
    return f"removed a torn last line of {len(torn)} bytes from {path.name}: {preview!r}"


def _line_ok(line: bytes, kind: str, n_fields: int) -> bool:
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        return False
    if kind == "jsonl":
        try:
            return isinstance(json.loads(text), dict)
        except (ValueError, RecursionError):  # "[[[[..." deep enough to recurse out
            return False
    fields = next(csv.reader([text.rstrip("\n")]), [])
    return len(fields) == n_fields


def read_trials(path: Path, columns: tuple[str, ...] = TRIAL_COLUMNS) -> list[dict[str, str]]:
    """Read a trial CSV as a list of string dicts; the header must match ``columns`` (default
    :data:`TRIAL_COLUMNS`)."""
    path = Path(path)
    fd = open_session_file(path, os.O_RDONLY)
    with open(fd, encoding="utf-8", newline="") as fh:
        return trial_rows(fh, path, columns)


def trial_rows(lines: Iterable[str], path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    """The rows of a trial CSV's ``lines`` as string dicts (:func:`read_trials`)."""
    reader = csv.reader(lines)
    header = next(reader, None)
    if header is None:
        return []
    if tuple(header) != columns:
        version = format_version(header)
        if columns == TRIAL_COLUMNS and version is not None and version != TRIAL_FORMAT_VERSION:
            raise StorageError(
                f"written in trial format {version}; this vibrotex writes format "
                f"{TRIAL_FORMAT_VERSION} and cannot append to it",
                path=path,
            )
        raise StorageError("header does not match the trial columns", path=path)
    rows = []
    for lineno, fields in enumerate(reader, start=2):
        if len(fields) != len(columns):
            raise StorageError(
                f"line {lineno}: {len(fields)} fields, expected {len(columns)}",
                path=path,
            )
        rows.append(dict(zip(columns, fields, strict=True)))
    return rows


def read_journal(path: Path) -> list[dict[str, Any]]:
    """Read a JSON-lines journal (a torn last line is skipped, not an error)."""
    out = []
    lines = read_session_bytes(Path(path)).decode("utf-8", "replace").split("\n")
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            out.append(loads_json(line))
        except ValueError as exc:
            if i == len(lines):
                break
            raise StorageError(f"line {i}: not JSON ({exc})", path=path) from exc
    return out
