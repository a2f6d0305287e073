"""Opening a session's files safely: no symbolic links, regular files only, bounded reads.

A session CSV or journal replaced by a link must not make a resume read, repair or append to
the file it points to (issue 10), and a metadata file is read strictly. Every refusal is a
one-line :class:`~experiment.errors.StorageError` naming the file.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import Any

from experiment.errors import StorageError
from experiment.fileio import loads_json

__all__ = ["open_session_file", "read_session_bytes", "read_session_json"]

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
