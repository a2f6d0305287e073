"""Checks shared by the file loaders: the file itself, profile or time signal, the sampling.

Every problem is an :class:`~experiment.errors.InputError` of one line that names the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures.model import (
    MAX_FILE_BYTES,
    MAX_LINE_BYTES,
    SPACING_TOLERANCE,
    Texture,
)
from experiment.errors import InputError
from experiment.fileio import open_regular

__all__ = [
    "choose_unit",
    "check_file",
    "check_line_lengths",
    "interval_from_axis",
    "make_texture",
    "rate_from_axis",
    "resolve_kind",
    "texture_name",
]


def check_file(p: Path) -> None:
    """Refuse a path that is missing, a symbolic link, not a regular file (a FIFO, a device,
    a folder), empty or over :data:`MAX_FILE_BYTES` (:func:`experiment.fileio.open_regular`)."""
    fd = open_regular(p, follow_symlinks=False)
    try:
        st = os.fstat(fd)
    finally:
        os.close(fd)
    if st.st_size == 0:
        raise InputError("empty file", path=p)
    if st.st_size > MAX_FILE_BYTES:
        raise InputError(
            f"file is {st.st_size / 2**20:.0f} MiB; the limit is {MAX_FILE_BYTES // 2**20} MiB",
            path=p,
        )


def check_line_lengths(p: Path, limit: int = MAX_LINE_BYTES) -> None:
    """Refuse a text file with a line longer than ``limit`` bytes, before it is parsed.

    The file is scanned in 1 MiB blocks for newlines (NumPy, no per-line Python objects), so
    the check itself needs a bounded amount of memory whatever the file holds.
    """
    block_size = 1 << 20
    run = 0  # length of the line in progress, carried across blocks
    lineno = 1
    try:
        with open(p, "rb") as fh:
            while block := fh.read(block_size):
                nl = np.flatnonzero(np.frombuffer(block, np.uint8) == 10)
                if nl.size == 0:
                    run += len(block)
                else:
                    lengths = np.diff(nl, prepend=-1) - 1
                    lengths[0] += run
                    worst = int(np.argmax(lengths))
                    if lengths[worst] > limit:
                        run = int(lengths[worst])
                        lineno += worst
                        break
                    lineno += nl.size
                    run = len(block) - int(nl[-1]) - 1
                if run > limit:
                    break
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=p) from None
    if run > limit:
        raise InputError(f"line {lineno} is longer than {limit} bytes; not a texture file", path=p)


def make_texture(p: Path, **kwargs: object) -> Texture:
    """Build a Texture, re-raising its validation errors with the file's path."""
    try:
        return Texture(**kwargs)  # type: ignore[arg-type]
    except InputError as exc:
        raise InputError(exc.message, path=p) from None


def resolve_kind(
    p: Path,
    declared: str | None,
    *,
    dx_um: float | None,
    rate_hz: float | None,
    what: str,
) -> str:
    """Decide profile vs time from the file (``declared``) and the caller's dx/rate."""
    if declared == "profile" and rate_hz is not None:
        raise InputError(f"{what} holds a height profile, but rate_hz was given", path=p)
    if declared == "time" and dx_um is not None:
        raise InputError(f"{what} holds a time signal, but dx_um was given", path=p)
    if declared is not None:
        return declared
    if rate_hz is not None:
        return "time"
    if dx_um is not None:
        return "profile"
    raise InputError(
        f"{what} does not state its sampling: give dx_um (--dx) for a height profile "
        "or rate_hz (--rate) for a time signal",
        path=p,
    )


def interval_from_axis(
    p: Path,
    axis: NDArray[np.float64],
    *,
    given: float | None,
    stated: float | None,
    column: str,
    lines: NDArray[np.int64] | None,
) -> float:
    """The sampling interval of a uniform axis column (x in um or t in s), checked.

    ``given`` (the caller's) wins over ``stated`` (the provenance line); both must agree with
    the column within :data:`SPACING_TOLERANCE` of the interval.
    """
    n = axis.size
    where = (lambda i: f"line {int(lines[i])}") if lines is not None else (lambda i: f"row {i}")
    if not np.all(np.isfinite(axis)):
        i = int(np.flatnonzero(~np.isfinite(axis))[0])
        raise InputError(f"{where(i)}: {column} is {float(axis[i])!r}", path=p)
    if n < 2:
        choice = given if given is not None else stated
        if choice is None:
            raise InputError(
                f"one sample: the interval cannot be read from the {column} column; "
                "give it explicitly",
                path=p,
            )
        return choice
    est = (axis[-1] - axis[0]) / (n - 1)
    if not est > 0:
        raise InputError(
            f"{column} must increase (first {float(axis[0])!r}, last {float(axis[-1])!r})", path=p
        )
    choice = given if given is not None else (stated if stated is not None else est)
    dev = np.abs(axis - (axis[0] + np.arange(n) * choice))
    worst = int(np.argmax(dev))
    if dev[worst] > SPACING_TOLERANCE * choice:
        if choice == est:
            raise InputError(
                f"{column} is not uniformly spaced: {where(worst)} has {float(axis[worst])!r}, "
                f"expected {float(axis[0] + worst * est)!r} for a uniform interval of {est:.6g}",
                path=p,
            )
        src = "given" if given is not None else "stated in the provenance line"
        raise InputError(
            f"{column} column (interval {est:.6g}) disagrees with the interval {choice!r} {src}",
            path=p,
        )
    return float(choice)


def rate_from_axis(
    p: Path,
    axis: NDArray[np.float64],
    *,
    given: float | None,
    stated: float | None,
    lines: NDArray[np.int64] | None,
) -> float:
    """The sampling rate (Hz) of a time column ``t_s``, checked by :func:`interval_from_axis`.

    ``given`` (the caller's rate) wins over ``stated`` (the provenance line's); without
    either, the rate is one over the column's interval.
    """
    given_dt = None if given is None else 1.0 / given
    stated_dt = None if stated is None else 1.0 / stated
    dt = interval_from_axis(p, axis, given=given_dt, stated=stated_dt, column="t_s", lines=lines)
    return given if given is not None else (stated if stated is not None else 1.0 / dt)


def texture_name(name: str | None, prov: dict[str, str] | None, p: Path) -> str:
    """The caller's name, else the provenance line's, else the file stem."""
    if name is not None:
        return name
    if prov and prov.get("name"):
        return prov["name"]
    return p.stem


def choose_unit(p: Path, given: str | None, stated: str | None) -> str:
    """A time signal's unit: the caller's (``--unit``), else the file's, else ``"arb"``.

    A unit given and a different one stated by the file is refused: which one is right
    cannot be told, and a wrong one would scale every threshold comparison.
    """
    if given is not None and stated is not None and given != stated:
        raise InputError(f"the file states unit {stated!r}, but {given!r} was given", path=p)
    return given or stated or "arb"
