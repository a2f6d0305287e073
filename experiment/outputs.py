"""The checks every command runs on the files it is told to write, before any work.

A command's output flag (``-o``, ``--out``, ``--plot``) replaces whatever file it names, as
Unix tools do. What it must never replace is what the same command reads, or a dataset's
session files: ``vibrotex compress w.csv -o w.csv`` used to swap the texture for its
``.vtc`` bytes, and ``vibrotex analyze DIR --out DIR/data/..._data.csv`` a participant's
ratings for the results table, both with exit status 0. :func:`check_outputs` refuses them
with one line naming the flag, as it refuses a missing folder or a directory.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

from experiment.errors import InputError

__all__ = ["check_outputs"]

#: The names of a dataset's own files (Psych-DS, :mod:`experiment.session.storage`).
_DATASET_SUFFIXES = ("_data.csv", "_journal.jsonl", "_session.json")
_DATASET_FILES = ("dataset_description.json",)


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file: by inode when both exist (links, ``..``, case
    folding), else by resolved path."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _dataset_file(out: Path, dataset: Path) -> bool:
    """Whether ``out`` is one of the dataset's files, or anything in its ``data/`` folder."""
    root = dataset.resolve()
    if not _inside(out, root):
        return False
    return (
        _inside(out, root / "data")
        or out.name in _DATASET_FILES
        or out.name.endswith(_DATASET_SUFFIXES)
    )


def check_outputs(
    outputs: Sequence[tuple[str, str | os.PathLike[str] | None]],
    *,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    datasets: Iterable[str | os.PathLike[str] | None] = (),
) -> None:
    """Refuse, before any work, an output that cannot or must not be written.

    Parameters
    ----------
    outputs : sequence of (flag, path or None)
        The command's output flags and what they name (None: not given).
    inputs : iterable of path
        The files the command reads (missing ones and non-paths such as
        ``synthetic:wood`` are skipped).
    datasets : iterable of path
        Dataset folders the command reads: no output may be one of their session files or
        lie in their ``data/`` folder.

    Raises
    ------
    InputError
        One line naming the flag and the file: its folder does not exist, it is a directory,
        two outputs name one file, it is an input, or it is a dataset's file.
    """
    named = [(flag, Path(p)) for flag, p in outputs if p]
    sources = [Path(p) for p in inputs if p and Path(p).exists()]
    folders = [Path(d) for d in datasets if d and Path(d).is_dir()]
    for i, (flag, path) in enumerate(named):
        if path.is_dir():
            raise InputError(f"{flag}: is a directory", path=path)
        if not path.resolve().parent.is_dir():
            raise InputError(f"{flag}: cannot write: the folder does not exist", path=path)
        for other_flag, other in named[:i]:
            if _same_file(path, other):
                raise InputError(f"{other_flag} and {flag} name the same file", path=other)
        for src in sources:
            if src.is_file() and _same_file(path, src):
                raise InputError(
                    f"{flag}: is the input {src}: write the output to another file", path=path
                )
        resolved = path.resolve()
        for d in folders:
            if _dataset_file(resolved, d):
                raise InputError(
                    f"{flag}: is a file of the dataset {d}, which vibrotex never overwrites: "
                    "write the output outside its data folder",
                    path=path,
                )
