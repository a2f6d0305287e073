"""Trial files read and typed: the mechanics of :func:`analysis.load.load_dataset`.

:func:`read_rows` reads one data CSV into its header and rows (bounded size, UTF-8, a torn
last line dropped with a warning, every row as wide as the header). :func:`typed_frames`
types and validates the rows of many files at once: the files in formats 3 and 2 column by
column (:mod:`analysis.schema_columns`, checks compiled from ``data_schema/trial.schema.json``;
format 2's missing ``plays`` and ``undos`` as empty cells, null), a flagged file and a file in
format 1 row by row (:func:`~experiment.session.records.parse_row`, jsonschema's messages and
the file's line numbers; a file in format 1 or 2 upgraded first). Both paths give the same frames and the
same errors (``tests/test_fast_load.py``); :data:`_BATCH` False forces the row-by-row path.
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import schema_columns
from experiment.errors import InputError, VibrotexError
from experiment.fileio import read_bounded
from experiment.session.records import (
    TRIAL_COLUMNS,
    format_version,
    identity_errors,
    parse_row,
    upgrade_v1_rows,
    upgrade_v2_rows,
)

__all__ = ["MAX_FILE_BYTES", "Rows", "read_rows", "typed_frames"]

#: Refuse data files larger than this (a session of a few thousand trials is < 2 MB).
MAX_FILE_BYTES = 256 * 1024 * 1024


@dataclass
class Rows:
    """One data file read and split into CSV rows (:func:`read_rows`), before typing.

    A *plain* file (:func:`_plain_body`: no quote, carriage return, NUL or U+FEFF, every line
    exactly as wide as the header) keeps its data lines as bytes (``body``): splitting them
    on commas and newlines is the CSV, so :func:`typed_frames` parses them in C, and
    :attr:`rows` and :attr:`lines` (by :mod:`csv`, as for any other file) are made only when
    asked for.
    """

    header: list[str]
    digest: str
    version: int
    v1_responder: str | None
    warnings: list[str]  # messages about the file that do not leave it out
    count: int  # data rows
    body: bytes | None = None  # the data lines of a plain file (None: not plain)
    split: tuple[list[list[str]], list[int]] | None = None  # (rows, lines), once made

    @property
    def rows(self) -> list[list[str]]:
        """The data rows (lists of field texts, each as long as :attr:`header`)."""
        return self._split()[0]

    @property
    def lines(self) -> list[int]:
        """The physical line number of each row (the header is line 1)."""
        return self._split()[1]

    def _split(self) -> tuple[list[list[str]], list[int]]:
        if self.split is None:  # a plain file: its header is line 1, its rows one line each
            assert self.body is not None
            reader = csv.reader(io.StringIO(self.body.decode("utf-8"), newline=""))
            self.split = _data_rows(reader, len(self.header), first_line=1)
        return self.split


def read_rows(path: Path, v1_responder: str | None = None) -> Rows:
    """Read one data CSV into its header and rows; raise :class:`VibrotexError` if the file
    is bad as a file (a symbolic link or not a regular file, too large, not UTF-8, no header, columns missing or duplicated, a row
    with the wrong number of fields, not CSV).

    ``v1_responder`` is the session's responder (from its metadata), used for a file in
    format 1 (None: unknown, and such a file is refused).
    """
    warnings: list[str] = []
    try:  # no links, regular files only, never more than the limit read
        raw = read_bounded(path, MAX_FILE_BYTES, follow_symlinks=False)
    except InputError as exc:  # the caller names the file
        raise InputError(exc.message) from None
    digest = hashlib.sha256(raw).hexdigest()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})") from None
    if text and not text.endswith("\n"):
        cut = text.rfind("\n")
        if cut < 0:
            raise InputError("torn header line (no complete line)")
        text = text[: cut + 1]
        warnings.append("torn last line (interrupted write?) ignored")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
    except csv.Error as exc:
        raise InputError(f"line 1: not valid CSV ({exc})") from None
    if header is None:
        raise InputError("empty file (no header row)")
    version = format_version(header)
    if version is None:
        missing = [c for c in TRIAL_COLUMNS if c not in header]
        raise InputError(f"line 1: missing column(s): {', '.join(missing)}")
    dup = [c for c, k in Counter(header).items() if k > 1]
    if dup:
        raise InputError(f"line 1: duplicated column(s): {', '.join(dup)}")
    known = set(TRIAL_COLUMNS)
    extra = [c for c in header if c not in known]
    if extra:
        warnings.append(f"extra column(s) ignored: {', '.join(extra)}")
    responder = None
    if version == 1:
        responder = v1_responder
        if responder is None:
            raise InputError(
                "trial format 1 without session metadata: who answered is unknown "
                "(format 1 has no responder column)"
            )
    body = _plain_body(raw, text, len(header))
    if body is not None:
        return Rows(header, digest, version, responder, warnings, body.count(b"\n"), body)
    rows, lines = _data_rows(reader, len(header))
    return Rows(header, digest, version, responder, warnings, len(rows), split=(rows, lines))


def _data_rows(reader: Any, width: int, first_line: int = 0) -> tuple[list[list[str]], list[int]]:
    """The rest of ``reader``'s rows and their physical line numbers (plus ``first_line``:
    the lines read before the reader started); InputError at a row not ``width`` wide or
    not CSV."""
    lines: list[int] = []
    rows: list[list[str]] = []
    try:
        for fields in reader:
            if not fields:
                continue
            if len(fields) != width:
                line = reader.line_num + first_line
                raise InputError(f"line {line}: {len(fields)} fields, expected {width}")
            rows.append(fields)
            lines.append(reader.line_num + first_line)  # physical (a quoted field may span lines)
    except csv.Error as exc:
        raise InputError(f"line {reader.line_num + first_line}: not valid CSV ({exc})") from None
    return rows, lines


def _plain_body(raw: bytes, text: str, width: int) -> bytes | None:
    """The data lines of a file whose CSV is its text split on commas and newlines, as
    bytes; None when a rule of :mod:`csv` or of pandas' C reader could apply: a quote, a
    carriage return, a NUL or a U+FEFF (past a leading byte-order mark) anywhere, an empty
    line, a line longer than :func:`csv.field_size_limit`, or a data line without exactly
    ``width - 1`` commas. ``text`` is ``raw`` decoded (and cut after its last complete
    line); commas and newlines are single bytes in UTF-8, so their positions in ``raw`` are
    the text's lines."""
    if '"' in text or "\r" in text or "\x00" in text or "\ufeff" in text:
        return None  # (pandas' reader drops a byte-order mark that opens its input)
    data = np.frombuffer(raw, dtype=np.uint8)
    newlines = np.flatnonzero(data == 10)
    if newlines.size < 2:
        return None
    ends = newlines  # every line of the text ends in a newline (a torn tail was cut)
    lengths = np.diff(ends)  # of each data line, with its newline
    if lengths.min() < 2 or lengths.max() > csv.field_size_limit():
        return None
    commas = np.searchsorted(np.flatnonzero(data == 44), ends)
    if (np.diff(commas) != width - 1).any():
        return None
    return raw[int(ends[0]) + 1 : int(ends[-1]) + 1]


def _parse_records(rows: Rows) -> list[dict[str, Any]]:
    """Typed records of the rows, one row at a time (each validated by jsonschema through
    :func:`~experiment.session.records.parse_row`); a format-1 file is upgraded first; the
    rows' identity is checked (:func:`_check_row_identity`). Raises at the first bad row."""
    dicts = [dict(zip(rows.header, fields, strict=True)) for fields in rows.rows]
    if rows.v1_responder is not None:
        dicts = _upgrade_v1(dicts, rows.v1_responder)
    if rows.version < 3:
        dicts = upgrade_v2_rows(dicts)
    records = [
        parse_row(row, where=f"line {lineno}")
        for row, lineno in zip(dicts, rows.lines, strict=True)
    ]
    _check_row_identity(records, rows.lines)
    return records


def _records_frame(records: list[dict[str, Any]]) -> pd.DataFrame:
    return pd.DataFrame.from_records(records, columns=list(TRIAL_COLUMNS))


def _explain(rows: Rows, flagged: np.ndarray) -> pd.DataFrame:
    """A file whose rows the column checks flagged: the first flagged row that jsonschema
    rejects raises, with its line. Should the checks have flagged only valid rows, the file
    is parsed row by row (the definition) and its frame returned."""
    for i in np.flatnonzero(flagged):
        row = dict(zip(rows.header, rows.rows[i], strict=True))
        if rows.version < 3:  # format 2 (format 1 is never checked by columns)
            row = upgrade_v2_rows([row])[0]
        parse_row(row, where=f"line {rows.lines[i]}")
    return _records_frame(_parse_records(rows))


def _explain_identity(rows: Rows, part: pd.DataFrame) -> pd.DataFrame:
    """A file whose typed rows break the identity rule: its message (and line) from
    :func:`~experiment.session.records.identity_errors`."""
    _check_row_identity(part[["trial", "attempt", "status"]].to_dict("records"), rows.lines)
    return part


def typed_frames(files: dict[int, Rows]) -> dict[int, pd.DataFrame | VibrotexError]:
    """Every file's typed trial frame (or the error that leaves it out), the files in
    formats 3 and 2 checked together, column by column (:mod:`analysis.schema_columns`); a file in
    format 1, and every file when the schema does not compile, row by row."""
    out: dict[int, pd.DataFrame | VibrotexError] = {}
    rules = schema_columns.trial_rules()
    batch = {i: r for i, r in files.items() if r.version != 1 and r.count}
    if batch and rules is not None and _BATCH:
        # plain files in TRIAL_COLUMNS order first, tokenised together in C; the rest by csv
        plain = [i for i, r in batch.items() if r.body is not None and r.header == _COLUMNS]
        ids = plain + sorted(set(batch) - set(plain))
        sizes = np.array([batch[i].count for i in ids])
        starts = np.concatenate([[0], np.cumsum(sizes)])
        blocks = []
        if plain:
            blocks.append(schema_columns.parse_plain_csv(b"".join(_bodies(batch, plain))))
        if len(plain) < len(ids):
            rest = [row for i in ids[len(plain) :] for row in _in_order(batch[i])]
            blocks.append(schema_columns.parse_columns(_COLUMNS, rest))
        cols = schema_columns.join_columns(blocks)
        flagged = schema_columns.bad_rows(rules, cols, int(starts[-1]))
        owner = np.repeat(np.arange(len(ids)), sizes)
        bad = np.bincount(owner[flagged], minlength=len(ids)) > 0
        identity = schema_columns.identity_by_group(cols, owner, len(ids))
        parts = schema_columns.frames_by_group(cols, owner, ~bad)
        for k, i in enumerate(ids):
            part = parts[k]
            if part is None:
                mask = flagged[starts[k] : starts[k + 1]]
                out[i] = _guard(partial(_explain, batch[i], mask))
            elif identity[k]:
                out[i] = part
            else:
                out[i] = _guard(partial(_explain_identity, batch[i], part))
    for i, r in files.items():
        if i not in out:
            out[i] = _guard(partial(_row_by_row, r))
    return {i: out[i] for i in files}


_COLUMNS = list(TRIAL_COLUMNS)


def _bodies(files: dict[int, Rows], ids: list[int]) -> list[bytes]:
    return [files[i].body or b"" for i in ids]


#: Check files of formats 3 and 2 column by column (False: row by row, the reference the tests use).
_BATCH = True


def _row_by_row(rows: Rows) -> pd.DataFrame:
    """The typed frame of one file by the row-by-row path (the definition)."""
    return _records_frame(_parse_records(rows))


def _in_order(rows: Rows) -> list[list[str]]:
    """The rows with their fields in :data:`TRIAL_COLUMNS` order (extra columns dropped; a
    column the file's format does not have, format 2's ``plays`` and ``undos``, empty)."""
    if rows.header == list(TRIAL_COLUMNS):
        return rows.rows
    pick = [rows.header.index(c) if c in rows.header else None for c in TRIAL_COLUMNS]
    return [["" if j is None else fields[j] for j in pick] for fields in rows.rows]


def _guard(make: Callable[[], pd.DataFrame]) -> pd.DataFrame | VibrotexError:
    try:
        return make()
    except VibrotexError as exc:
        return exc


def _upgrade_v1(rows: list[dict[str, str]], responder: str) -> list[dict[str, str]]:
    """Format-1 rows as format 2 (:func:`experiment.session.records.upgrade_v1_rows`); then
    :func:`~experiment.session.records.upgrade_v2_rows` makes them format 3."""
    return upgrade_v1_rows(rows, responder)


def _check_row_identity(records: list[dict[str, Any]], lines: list[int]) -> None:
    """``(trial, attempt)`` unique and at most one completed row per trial, or InputError."""
    problems = identity_errors(records, [f"line {n}" for n in lines])
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(problems[0] + more)
