"""Safe file I/O shared by every writer in vibrotex: nothing is ever left half-written."""

from __future__ import annotations

import errno
import itertools
import json
import math
import os
import stat
import sys
from collections.abc import Callable, Sequence
from functools import cache
from pathlib import Path
from typing import Any, BinaryIO

from experiment.errors import InputError

__all__ = [
    "atomic_write",
    "dumps_json",
    "fsync_dir",
    "loads_json",
    "open_regular",
    "quote_start",
    "read_bounded",
    "sync_filesystem",
    "write_batch",
]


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


def _why(exc: OSError) -> str:
    """A short reason for an OSError (its strerror, else its text)."""
    if exc.errno == errno.ELOOP:
        return "is a symbolic link; data files are opened without following links"
    return exc.strerror or str(exc)


def open_regular(
    path: str | os.PathLike[str], *, follow_symlinks: bool = True, writable: bool = False
) -> int:
    """Open ``path`` and return its descriptor, refusing anything but a regular file.

    The file is opened with ``O_NONBLOCK`` (a FIFO or a terminal cannot make the open hang)
    and checked with :func:`os.fstat` on the descriptor itself, so what is checked is what
    is read: FIFOs, sockets, devices (``/dev/zero``) and folders are refused. With
    ``follow_symlinks=False`` the last component may not be a symbolic link (``O_NOFOLLOW``),
    so that a data file replaced by a link cannot make vibrotex read or write elsewhere.

    Raises
    ------
    InputError
        One line naming the file: missing, a link, not a regular file, unreadable.
    """
    name = os.fspath(path)
    flags = (os.O_RDWR if writable else os.O_RDONLY) | os.O_NONBLOCK
    flags |= getattr(os, "O_CLOEXEC", 0)
    if not follow_symlinks:
        flags |= getattr(os, "O_NOFOLLOW", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise InputError("no such file", path=name) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a regular file", path=name) from None
    except OSError as exc:
        raise InputError(f"cannot open: {_why(exc)}", path=name) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            if stat.S_ISDIR(st.st_mode):
                raise InputError("is a directory, not a regular file", path=name)
            raise InputError(
                "not a regular file (FIFOs, devices and sockets are refused)", path=name
            )
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_bounded(
    path: str | os.PathLike[str], limit: int, *, follow_symlinks: bool = True
) -> bytes:
    """Read a whole regular file, refusing one larger than ``limit`` bytes before reading it.

    At most ``limit + 1`` bytes are ever read, so a file that grows while it is read (or
    lies about its size) cannot make this allocate more. A file that does not change is
    read in one block, so the peak memory is the file itself, not the file and its pieces.
    See :func:`open_regular`.
    """
    name = os.fspath(path)
    fd = open_regular(path, follow_symlinks=follow_symlinks)
    try:
        size = os.fstat(fd).st_size
        if size > limit:
            raise InputError(f"file is {size} bytes, larger than the limit of {limit}", path=name)
        chunks: list[bytes] = []
        left = limit + 1
        while left > 0:
            try:
                block = os.read(fd, min(left, size + 1 if not chunks else 1 << 16))
            except OSError as exc:
                raise InputError(f"cannot read: {_why(exc)}", path=name) from None
            if not block:
                break
            chunks.append(block)
            left -= len(block)
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > limit:
        raise InputError(f"file is larger than the limit of {limit} bytes", path=name)
    return data


def loads_json(text: str | bytes) -> Any:
    """Parse JSON strictly: no NaN or Infinity, and no nesting deep enough to recurse out.

    Raises
    ------
    ValueError
        For malformed JSON, non-finite numbers (``NaN``, ``Infinity``) and documents nested
        so deeply (``[`` x 100,000) that the parser would raise RecursionError, each with a
        one-line reason (a :class:`json.JSONDecodeError` is a ValueError too).
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8")

    def constant(name: str) -> Any:
        raise ValueError(f"JSON holds {name}, which strict JSON does not allow")

    try:
        return json.loads(text, parse_constant=constant)
    except RecursionError:
        raise ValueError("JSON nested too deeply to read") from None


def strict_json(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float replaced by None (JSON ``null``)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    return obj


def dumps_json(obj: Any, **kwargs: Any) -> str:
    """JSON text that is strictly valid (RFC 8259): a number that is NaN or infinite, which
    no JSON reader accepts, is written as ``null``. Keyword arguments go to
    :func:`json.dumps`."""
    return json.dumps(strict_json(obj), allow_nan=False, **kwargs)


def quote_start(text: str | bytes, n: int = 20) -> str:
    """``repr`` of the first ``n`` characters of a value from a file, ``...`` if cut.

    Error messages quote what they could not parse, but never more than this: a file that
    fails to parse is not echoed back (it may hold something nobody should see in a log).
    """
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if len(text) <= n:
        return repr(text)
    return repr(text[:n]) + "..."


def sync_filesystem(path: str | os.PathLike[str]) -> bool:
    """Flush to disk everything written to the filesystem that holds ``path``: one
    ``syncfs(2)`` on Linux, else :func:`os.sync` (every filesystem). Returns False where
    neither exists (Windows): the caller must fsync file by file."""
    fn = _syncfs()
    if fn is not None:
        try:
            # the folder itself, never what a link or a FIFO in its place points to
            flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0)
            fd = os.open(path, flags | getattr(os, "O_NOFOLLOW", 0))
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
    if not can_sync:  # pragma: no cover - Windows: an fsync per file
        return [atomic_write(p, data, make_parents=True) for p, data in files]
    paths = [Path(p) for p, _ in files]
    for parent in dict.fromkeys(p.parent if str(p.parent) else Path(".") for p in paths):
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create folder: {exc.strerror}", path=parent) from None
    out = [_replace_unsynced(p, data) for p, (_, data) in zip(paths, files, strict=True)]
    if out:
        sync_filesystem(out[0].parent)
    return out


#: Numbers the temporary names of :func:`_replace_unsynced` within this process.
_TMP_SEQ = itertools.count()


def _replace_unsynced(path: Path, data: bytes) -> Path:
    """:func:`atomic_write` without the fsync, in four system calls (open, write, close,
    rename): a temporary name of this process (``O_EXCL``: never an existing file, never
    through a link), the usual file mode (0o666 less the umask), then :func:`os.replace`.
    A name left by a crashed process of the same id falls back to :func:`atomic_write`."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{next(_TMP_SEQ)}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(tmp, flags | getattr(os, "O_NOFOLLOW", 0), 0o666)
    except FileExistsError:
        return atomic_write(path, data, make_parents=True, fsync=False)
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", path=path) from None
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.close(fd)
        fd = -1
        os.replace(tmp, path)
    except BaseException as exc:
        if fd >= 0:
            os.close(fd)
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise InputError(f"cannot write: {exc.strerror or exc}", path=path) from None
        raise
    return path
