"""Safe file I/O shared by every writer in vibrotex: nothing is ever left half-written."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from functools import cache
from pathlib import Path
from typing import BinaryIO

from experiment.errors import InputError

__all__ = ["atomic_write", "fsync_dir", "read_bounded", "sync_filesystem", "write_batch"]


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: Read once: os.umask can only be read by setting it, which is not thread-safe.
_UMASK = _read_umask()


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """fsync a directory so that a newly created or renamed entry in it survives a crash."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write(
    path: str | os.PathLike[str],
    data: bytes | str | Callable[[BinaryIO], object],
    *,
    make_parents: bool = False,
    durable: bool = False,
    fsync: bool = True,
) -> Path:
    """Write ``path`` atomically: a temporary file in the same folder, fsync, :func:`os.replace`.

    A crash leaves either the old file or the new one, never half of one, and a failed write
    leaves no temporary file behind.

    Parameters
    ----------
    data : bytes, str or callable
        The content (``str`` is written as UTF-8, newlines untranslated), or a function that
        writes it to the binary file object it is given.
    make_parents : bool
        Create missing parent folders instead of refusing.
    durable : bool
        Also fsync the folder, so that the new name itself survives a power cut.
    fsync : bool
        fsync the file before renaming it (default). False for a writer that makes a batch
        durable at once (:func:`write_batch`) and can tell a torn file when it reads it back.

    Raises
    ------
    InputError
        One line naming the file when it cannot be written.
    """
    import tempfile  # here, not at the top: most commands never write a file

    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if make_parents:
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create folder: {exc.strerror}", path=parent) from None
    elif not parent.is_dir():
        raise InputError("cannot write: the folder does not exist", path=p)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", path=p) from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual file mode
        with os.fdopen(fd, "wb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write: {exc.strerror or exc}", path=p) from None
        raise
    if durable:
        fsync_dir(parent)
    return p


def read_bounded(path: str | os.PathLike[str], limit: int) -> bytes:
    """Read a whole file, refusing one larger than ``limit`` bytes before reading it."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > limit:
            raise InputError(f"file is {size} bytes; the limit is {limit}", path=p)
        return p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", path=p) from None
    except IsADirectoryError:
        raise InputError("is a folder, not a file", path=p) from None
    except PermissionError:
        raise InputError("permission denied", path=p) from None


def sync_filesystem(path: str | os.PathLike[str]) -> bool:
    """Flush to disk everything written to the filesystem that holds ``path``: one
    ``syncfs(2)`` on Linux, else :func:`os.sync` (every filesystem). Returns False where
    neither exists (Windows): the caller must fsync file by file."""
    fn = _syncfs()
    if fn is not None:
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:  # pragma: no cover - a vanished folder: nothing of ours to flush
            return True
        try:
            if fn(fd) == 0:
                return True
        finally:
            os.close(fd)
    if hasattr(os, "sync"):  # pragma: no cover - non-Linux POSIX, or syncfs refused
        os.sync()
        return True
    return False  # pragma: no cover - Windows


@cache
def _syncfs() -> Callable[[int], int] | None:
    """libc's ``syncfs``, looked up on first use (ctypes is not imported at start-up)."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return None
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError):  # pragma: no cover - a libc without syncfs
        return None
    fn.argtypes = [ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


def write_batch(files: Sequence[tuple[str | os.PathLike[str], bytes]]) -> list[Path]:
    """Write several files, each atomically (temporary name, :func:`os.replace`), in the
    given order, and make them durable together: one filesystem sync for the batch
    (:func:`sync_filesystem`) instead of one fsync per file.

    Until that sync, a crash can leave a renamed file whose content did not reach the
    disk: use it only for files a reader verifies (the stimulus cache records each file's
    SHA-256 in its ``.json``, written last, and rebuilds an entry that does not match).

    Raises
    ------
    InputError
        One line naming the first file that cannot be written; the files written before it
        stay (each whole or absent).
    """
    can_sync = _syncfs() is not None or hasattr(os, "sync")
    out = [atomic_write(p, data, make_parents=True, fsync=not can_sync) for p, data in files]
    if out and can_sync:
        sync_filesystem(out[0].parent)
    return out
