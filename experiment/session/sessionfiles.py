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
from pathlib import Path
from typing import Any

from experiment.errors import StorageError
from experiment.fileio import loads_json
from experiment.session.records import TRIAL_COLUMNS

__all__ = ["open_session_file", "read_session_bytes", "read_session_json", "repair_torn_tail"]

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


def _cut_torn_tail(fd: int, path: Path, data: bytes, kind: str, n_fields: int) -> str | None:
    """Truncate the open file ``fd`` (holding ``data``) before its torn last line, if any."""
    if not data:
        return None
    cut = len(data)
    if not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
    else:
        start = data.rfind(b"\n", 0, len(data) - 1) + 1
        last = data[start:]
        if not _line_ok(last, kind, n_fields):
            cut = start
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
