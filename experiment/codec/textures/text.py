"""The CSV/text loader: heights or samples, one per line, with an optional header.

Formats (a ``#`` line may precede the data anywhere; blank lines are skipped):
``x_um,height_um`` (a profile, dx from the x column), ``height_um`` or no header (one column,
the sampling given by the caller or the provenance line), ``t_s,value_<unit>`` (a time signal,
the rate from the t column). See :func:`experiment.codec.textures.load`.

Two parsers read the same files: a fast one (``numpy.loadtxt``, no line numbers) and a slow
one that keeps line numbers, so every error names its line.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from experiment.codec.textures.checks import (
    check_line_lengths,
    choose_unit,
    interval_from_axis,
    make_texture,
    rate_from_axis,
    resolve_kind,
    texture_name,
)
from experiment.codec.textures.model import MAX_SAMPLES, UNIT_RE, Texture
from experiment.codec.textures.provenance import parse_provenance, prov_float
from experiment.errors import InputError
from experiment.fileio import quote_start

__all__ = ["load_text"]


@dataclass
class _Table:
    """A parsed text file: provenance, header and the numbers (with their line numbers)."""

    prov: dict[str, str] | None
    header: list[str] | None
    header_line: int
    ncol: int
    data: NDArray[np.float64]
    lines: NDArray[np.int64] | None  # None from the fast path (no line numbers kept)


def load_text(
    p: Path,
    *,
    dx_um: float | None,
    rate_hz: float | None,
    name: str | None,
    unit: str | None,
) -> Texture:
    check_line_lengths(p)
    table = _parse_text_fast(p)
    if table is None:
        table = _parse_text_slow(p)
    try:
        return _table_texture(p, table, dx_um=dx_um, rate_hz=rate_hz, name=name, unit=unit)
    except InputError:
        if table.lines is not None:
            raise
    # the fast path found a problem: parse again, keeping line numbers for the message
    return _table_texture(
        p, _parse_text_slow(p), dx_um=dx_um, rate_hz=rate_hz, name=name, unit=unit
    )


def _strip_comment(raw: str) -> tuple[str, bool]:
    """(content, is_comment_line): ``#`` starts a comment anywhere on a line."""
    content, hashmark, _ = raw.partition("#")
    content = content.strip()
    return content, bool(hashmark) and not content


def _first_line(line: str) -> tuple[str | None, list[str], list[str] | None]:
    """Delimiter, tokens and header (None if the line is numeric) of the first data line."""
    delimiter = "," if "," in line else None
    tokens = _split(line, delimiter)
    if all(_is_number(t) for t in tokens):
        return delimiter, tokens, None
    return delimiter, tokens, [t.strip().strip('"').strip("'").strip() for t in tokens]


def _parse_text_fast(p: Path) -> _Table | None:
    """Read the head of the file in Python and the numbers with ``numpy.loadtxt`` (C speed).

    Returns None whenever anything is unusual (undecodable text, ragged rows, bad tokens,
    NaN/Inf, a long comment block), so :func:`_parse_text_slow` can say exactly where.
    """
    try:
        with open(p, "rb") as fh:
            head = fh.read(65536).decode("utf-8-sig", errors="strict")
    except (UnicodeDecodeError, OSError):
        return None
    prov = None
    comments = 0
    all_lines = head.splitlines()
    for lineno, raw in enumerate(all_lines[:-1], start=1):  # the last may be cut short
        line, is_comment = _strip_comment(raw)
        if is_comment:
            comments += 1
            if comments == 1:
                prov = parse_provenance(raw.strip())
            continue
        if not line:
            continue
        delimiter, tokens, header = _first_line(line)
        skip = lineno if header is not None else lineno - 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # numpy's note on blank lines and max_rows
                data = np.loadtxt(
                    p,
                    dtype=np.float64,
                    comments="#",
                    delimiter=delimiter,
                    skiprows=skip,
                    max_rows=MAX_SAMPLES + 1,
                    ndmin=2,
                    encoding="utf-8-sig",
                )
        except (ValueError, UnicodeDecodeError, OSError):
            return None
        if data.shape[0] == 0 or data.shape[0] > MAX_SAMPLES or data.shape[1] != len(tokens):
            return None
        if not np.all(np.isfinite(data)):
            return None
        return _Table(prov, header, lineno if header is not None else 0, len(tokens), data, None)
    return None


def _parse_text_slow(p: Path) -> _Table:
    """Parse line by line, keeping line numbers, and raise on the first bad line."""
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not a UTF-8 text file (byte {exc.start}); expected CSV/text, .npy or .wav", path=p
        ) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=p) from None

    prov: dict[str, str] | None = None
    comments = 0
    header: list[str] | None = None
    header_line = 0
    delimiter: str | None = None
    ncol = 0
    rows: list[list[str]] = []
    linenos: list[int] = []
    first = True
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line, is_comment = _strip_comment(raw)
        if is_comment:
            comments += 1
            if comments == 1:
                prov = parse_provenance(raw.strip())
            continue
        if not line:
            continue
        if first:
            first = False
            delimiter, tokens, header = _first_line(line)
            ncol = len(tokens)
            if header is not None:
                header_line = lineno
                continue
        tokens = _split(line, delimiter)
        if len(tokens) != ncol:
            raise InputError(
                f"line {lineno}: expected {ncol} column(s), found {len(tokens)}", path=p
            )
        rows.append(tokens)
        linenos.append(lineno)
        if len(rows) > MAX_SAMPLES:
            raise InputError(f"more than {MAX_SAMPLES} samples; the limit is {MAX_SAMPLES}", path=p)
    del text
    if not rows:
        raise InputError("no data rows" if header or comments else "no samples", path=p)

    data = _parse_numbers(p, rows, linenos, ncol)
    del rows
    lines = np.asarray(linenos, dtype=np.int64)
    bad = ~np.isfinite(data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(
            f"line {int(lines[i])}: {float(data[i, j])!r} is not allowed (NaN and Inf are refused)",
            path=p,
        )
    return _Table(prov, header, header_line, ncol, data, lines)


@dataclass(frozen=True)
class _Columns:
    """What the header (or its absence) says of a table's columns."""

    declared: str | None  # "profile", "time" or None (not stated)
    unit: str | None  # the unit of a time signal named in the header
    values: NDArray[np.float64]  # the last column
    axis: NDArray[np.float64] | None  # the x or t column, when there is one
    what: str  # how error messages name the layout


def _columns(p: Path, table: _Table) -> _Columns:
    """Read the layout of a table: a bare column, or the columns its header names."""
    prov, header, ncol, data = table.prov, table.header, table.ncol, table.data
    if header is None:
        if ncol != 1:
            raise InputError(
                f"{ncol} columns without a header; add a header line 'x_um,height_um' "
                "(profile) or 't_s,value_<unit>' (time signal)",
                path=p,
            )
        declared = prov.get("kind") if prov else None
        if declared not in (None, "profile", "time"):
            raise InputError(f"provenance line: unknown kind {quote_start(declared)}", path=p)
        values = np.ascontiguousarray(data[:, 0])
        return _Columns(declared, None, values, None, "a bare column of values")
    declared, file_unit = _header_kind(p, header, table.header_line)
    values = np.ascontiguousarray(data[:, -1])
    axis = data[:, 0] if ncol == 2 else None
    return _Columns(declared, file_unit, values, axis, f"header {quote_start(','.join(header))}")


def _table_texture(
    p: Path,
    table: _Table,
    *,
    dx_um: float | None,
    rate_hz: float | None,
    name: str | None,
    unit: str | None,
) -> Texture:
    """Turn a parsed table into a Texture, checking the sampling information."""
    prov, lines = table.prov, table.lines
    cols = _columns(p, table)
    kind = resolve_kind(p, cols.declared, dx_um=dx_um, rate_hz=rate_hz, what=cols.what)
    if prov and prov.get("kind") not in (None, kind):
        raise InputError(
            f"provenance line says kind={prov['kind']} but the data is a {kind}", path=p
        )
    meta: dict = {"path": str(p), "format": "csv"}
    if prov:
        meta["provenance"] = prov
    common = {"values": cols.values, "name": texture_name(name, prov, p), "source": str(p)}
    if kind == "profile":
        stated = prov_float(prov, "dx_um", p)
        dx: float | None
        if cols.axis is not None:
            dx = interval_from_axis(
                p, cols.axis, given=dx_um, stated=stated, column="x_um", lines=lines
            )
            meta["x0_um"] = float(cols.axis[0])
        else:
            dx = dx_um if dx_um is not None else stated
            if dx is None:
                raise InputError(
                    f"{cols.what} needs a sampling interval: give dx_um (--dx)", path=p
                )
        return make_texture(p, kind="profile", dx_um=float(dx), unit="um", meta=meta, **common)
    stated = prov_float(prov, "rate_hz", p)
    rate: float | None
    if cols.axis is not None:
        rate = rate_from_axis(p, cols.axis, given=rate_hz, stated=stated, lines=lines)
        meta["t0_s"] = float(cols.axis[0])
    else:
        rate = rate_hz if rate_hz is not None else stated
        if rate is None:
            raise InputError(f"{cols.what} needs a sampling rate: give rate_hz (--rate)", path=p)
    the_unit = choose_unit(p, unit, cols.unit or (prov.get("unit") if prov else None))
    return make_texture(p, kind="time", rate_hz=float(rate), unit=the_unit, meta=meta, **common)


#: The characters of a number in a texture file: ASCII decimal notation, and the letters of
#: inf, infinity and nan (refused later, by name). Python's float() also takes ``1_000``, other
#: scripts' digits (``٤`` is 4) and numpy a trailing NUL: none of them is a measurement's.
_NUMBER_CHARS = frozenset("0123456789+-.eEiInNfFtTyYaA")


def _parse_numbers(p: Path, rows: list[list[str]], linenos: list[int], ncol: int) -> NDArray:
    """Tokens to a float64 array (C-speed via numpy); on failure, name the first bad line."""
    try:
        if set("".join(map("".join, rows))) <= _NUMBER_CHARS:
            return np.array(rows, dtype=np.str_).astype(np.float64).reshape(len(rows), ncol)
    except ValueError:
        pass
    for tokens, lineno in zip(rows, linenos, strict=True):
        for tok in tokens:
            try:
                if not set(tok) <= _NUMBER_CHARS:
                    raise ValueError(tok)
                float(tok)
            except ValueError:
                raise InputError(
                    f"line {lineno}: {quote_start(tok)} is not a number", path=p
                ) from None
    raise InputError("could not parse the numbers", path=p)  # pragma: no cover


def _split(line: str, delimiter: str | None) -> list[str]:
    return [t.strip() for t in line.split(delimiter)]


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _header_kind(p: Path, header: list[str], lineno: int) -> tuple[str, str | None]:
    """Map a CSV header to (kind, unit or None); names match case-insensitively."""
    lower = [h.lower() for h in header]
    if lower == ["x_um", "height_um"] or lower == ["height_um"]:
        return "profile", "um"
    last = header[-1]
    if (lower[:-1] in ([], ["t_s"])) and (lower[-1] == "value" or lower[-1].startswith("value_")):
        unit = last[len("value_") :] if lower[-1].startswith("value_") else None
        if unit is not None and not UNIT_RE.match(unit):
            raise InputError(
                f"line {lineno}: unit {quote_start(unit)} in the header is not valid", path=p
            )
        return "time", unit
    raise InputError(
        f"line {lineno}: unrecognised header {quote_start(','.join(header))}; expected "
        "'x_um,height_um', "
        "'height_um', 't_s,value_<unit>', 'value_<unit>' or no header",
        path=p,
    )
