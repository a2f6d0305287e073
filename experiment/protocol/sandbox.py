"""Where a protocol may reach: its own folder, the roots allowed on the command line, the data.

A protocol file is data: it may come from a colleague, a repository or an e-mail. What it
names is therefore confined (issue 10):

* **Files** it reads (texture files, threshold curves, the trajectory of a ``wav://`` sink)
  resolve, symbolic links followed, inside the protocol's folder or a root allowed with
  ``--allow-path DIR`` (:func:`confine`). An absolute path or a ``..`` that leaves them is
  refused with ``FILE:LINE:COL``.
* **Devices** it names (:func:`url_problem`) are serial ports (``/dev/...``, ``COMn``),
  ``socket://HOST:PORT`` and ``loop://`` (the emulator), or a ``wav://`` sink. pyserial's
  other handlers (``spy://`` writes a log file where its ``file=`` option says, even when the
  port fails to open; ``alt://``, ``hwgrep://``, ``rfc2217://`` ...) are refused; a URL given
  on the command line (``--device``) is the experimenter's own choice and is not limited.
* **A ``wav://`` sink** of a protocol writes inside the session's data directory: its path
  is relative to it and may not leave it (:func:`wav_in_data_dir`).
"""

from __future__ import annotations

import os
import re
import urllib.parse
from collections.abc import Sequence
from pathlib import Path

__all__ = ["PROTOCOL_SCHEMES", "confine", "outside_message", "url_problem", "wav_in_data_dir"]

#: URL schemes a protocol may name (``wav`` only with a relative path, see the module).
PROTOCOL_SCHEMES = ("socket", "loop", "wav")
_SERIAL_RE = re.compile(r"^(/dev/[A-Za-z0-9_./+-]+|COM[0-9]{1,3}|\\\\\.\\COM[0-9]{1,3})$")


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def confine(name: str, base: Path, roots: Sequence[Path]) -> tuple[Path, bool]:
    """Resolve a file a protocol names against its folder ``base``.

    Returns the resolved path (symbolic links followed) and whether it lies inside ``base``
    or one of the allowed ``roots``.
    """
    p = Path(os.path.expanduser(name)) if name.startswith("~") else Path(name)
    resolved = (p if p.is_absolute() else base / p).resolve()
    allowed = [base.resolve(), *(Path(r).resolve() for r in roots)]
    return resolved, any(_inside(resolved, r) for r in allowed)


def outside_message(name: str, base: Path) -> str:
    """Why a named file is refused, and how to allow it."""
    return (
        f"{name!r} lies outside the protocol's folder ({base}); a protocol reads only files "
        "under its own folder (allow another folder with --allow-path DIR)"
    )


def url_problem(url: str) -> str | None:
    """Why a protocol may not name the display ``url`` (None when it may)."""
    text = url.strip()
    if "://" not in text:
        if _SERIAL_RE.match(text):
            return None
        return (
            f"{text!r} is not a serial port (/dev/..., COMn) or a URL; a protocol may name "
            "serial ports, socket://HOST:PORT, loop:// and wav://PATH"
        )
    scheme = text.split("://", 1)[0].lower()
    if scheme not in PROTOCOL_SCHEMES:
        return (
            f"{scheme}:// is not allowed in a protocol (it may name serial ports, "
            "socket://HOST:PORT, loop:// and wav://PATH); give it on the command line "
            "with --device if you mean it"
        )
    if scheme == "wav":
        return _wav_problem(text)
    if scheme == "loop" and "trajectory" in urllib.parse.parse_qs(text.partition("?")[2]):
        # the emulator would read that file from wherever it names, outside the protocol's
        # folder and the --allow-path roots
        return (
            "loop://?trajectory= reads a file the protocol's folder does not confine; give "
            "such an emulator on the command line with --device"
        )
    return None


def _wav_parts(url: str) -> tuple[str, dict[str, list[str]]]:
    rest = url.split("://", 1)[1]
    path, _, query = rest.partition("?")
    return urllib.parse.unquote(path), urllib.parse.parse_qs(query, keep_blank_values=True)


def _wav_problem(url: str) -> str | None:
    path, _ = _wav_parts(url)
    parts = Path(path).parts
    if not path:
        return None  # the sink reports a missing path itself
    if Path(path).is_absolute() or path.startswith("~") or ".." in parts:
        return (
            f"wav:// path {path!r} must be relative and stay inside the data directory "
            "(a protocol's sink writes only there; give another path with --device)"
        )
    return None


def wav_trajectory(url: str) -> str | None:
    """The ``trajectory=`` file of a ``wav://`` URL, or None (also for any other URL)."""
    if not url.strip().lower().startswith("wav://"):
        return None
    values = _wav_parts(url)[1].get("trajectory")
    return values[-1] if values else None


def wav_in_data_dir(url: str, data_dir: Path, trajectory: Path | None = None) -> str:
    """The ``wav://`` URL of a protocol with its path made absolute inside ``data_dir``.

    ``trajectory`` (already confined with :func:`confine`) replaces the query's file name.

    Raises
    ------
    ValueError
        If the path leaves the data directory (also through a symbolic link).
    """
    problem = _wav_problem(url)
    if problem:
        raise ValueError(problem)
    path, query = _wav_parts(url)
    root = Path(data_dir).resolve()
    target = (root / path).resolve()
    if not _inside(target, root) or target == root:
        raise ValueError(f"wav:// path {path!r} leaves the data directory {root}")
    if trajectory is not None:
        query["trajectory"] = [str(trajectory)]
    q = urllib.parse.urlencode([(k, v[-1]) for k, v in query.items()])
    return f"wav://{urllib.parse.quote(str(target), safe='/{}')}" + (f"?{q}" if q else "")
