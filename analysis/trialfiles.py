"""Trial files read and typed: the mechanics of :func:`analysis.load.load_dataset`.

:func:`read_rows` reads one data CSV into its header and rows (bounded size, UTF-8, a torn
last line dropped with a warning, every row as wide as the header). :func:`typed_frames`
types and validates the rows of many files at once: the files in format 2 column by column
(:mod:`analysis.schema_columns`, checks compiled from ``data_schema/trial.schema.json``), a
flagged file and a file in format 1 row by row (:func:`~experiment.session.records.parse_row`,
jsonschema's messages and the file's line numbers). Both paths give the same frames and the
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
from experiment.session.records import (
    TRIAL_COLUMNS,
    format_version,
    identity_errors,
    parse_row,
    upgrade_v1_rows,
)

__all__ = ["MAX_FILE_BYTES", "Rows", "read_rows", "typed_frames"]

#: Refuse data files larger than this (a session of a few thousand trials is < 2 MB).
MAX_FILE_BYTES = 256 * 1024 * 1024


@dataclass
class Rows:
    """One data file read and split into CSV rows (:func:`read_rows`), before typing."""

    header: list[str]
    rows: list[list[str]]
    lines: list[int]
    digest: str
    version: int
    v1_responder: str | None
    warnings: list[str]  # messages about the file that do not leave it out


def read_rows(path: Path, v1_responder: str | None = None) -> Rows:
    """Read one data CSV into its header and rows; raise :class:`VibrotexError` if the file
    is bad as a file (too large, not UTF-8, no header, columns missing or duplicated, a row
    with the wrong number of fields, not CSV).

    ``v1_responder`` is the session's responder (from its metadata), used for a file in
    format 1 (None: unknown, and such a file is refused).
    """
    warnings: list[str] = []
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise InputError(f"file is {size} bytes, over the {MAX_FILE_BYTES}-byte limit")
    raw = path.read_bytes()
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
    lines: list[int] = []
    rows: list[list[str]] = []
    width = len(header)
    try:
        for fields in reader:
            if not fields:
                continue
            if len(fields) != width:
                raise InputError(f"line {reader.line_num}: {len(fields)} fields, expected {width}")
            rows.append(fields)
            lines.append(reader.line_num)  # physical line (a quoted field may span lines)
    except csv.Error as exc:
        raise InputError(f"line {reader.line_num}: not valid CSV ({exc})") from None
    return Rows(header, rows, lines, digest, version, responder, warnings)


def _parse_records(rows: Rows) -> list[dict[str, Any]]:
    """Typed records of the rows, one row at a time (each validated by jsonschema through
    :func:`~experiment.session.records.parse_row`); a format-1 file is upgraded first; the
    rows' identity is checked (:func:`_check_row_identity`). Raises at the first bad row."""
    dicts = [dict(zip(rows.header, fields, strict=True)) for fields in rows.rows]
    if rows.v1_responder is not None:
        dicts = _upgrade_v1(dicts, rows.v1_responder)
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
        parse_row(dict(zip(rows.header, rows.rows[i], strict=True)), where=f"line {rows.lines[i]}")
    return _records_frame(_parse_records(rows))


def _explain_identity(rows: Rows, part: pd.DataFrame) -> pd.DataFrame:
    """A file whose typed rows break the identity rule: its message (and line) from
    :func:`~experiment.session.records.identity_errors`."""
    _check_row_identity(part[["trial", "attempt", "status"]].to_dict("records"), rows.lines)
    return part


def typed_frames(files: dict[int, Rows]) -> dict[int, pd.DataFrame | VibrotexError]:
    """Every file's typed trial frame (or the error that leaves it out), the files in
    format 2 checked together, column by column (:mod:`analysis.schema_columns`); a file in
    format 1, and every file when the schema does not compile, row by row."""
    out: dict[int, pd.DataFrame | VibrotexError] = {}
    rules = schema_columns.trial_rules()
    batch = {i: r for i, r in files.items() if r.version != 1 and r.rows}
    if batch and rules is not None and _BATCH:
        ids = list(batch)
        in_order = [_in_order(batch[i]) for i in ids]
        sizes = np.array([len(r) for r in in_order])
        starts = np.concatenate([[0], np.cumsum(sizes)])
        cols = schema_columns.parse_columns(
            list(TRIAL_COLUMNS), [row for rs in in_order for row in rs]
        )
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
    return out


#: Check format-2 files column by column (False: row by row, the reference the tests use).
_BATCH = True


def _row_by_row(rows: Rows) -> pd.DataFrame:
    """The typed frame of one file by the row-by-row path (the definition)."""
    return _records_frame(_parse_records(rows))


def _in_order(rows: Rows) -> list[list[str]]:
    """The rows with their fields in :data:`TRIAL_COLUMNS` order (extra columns dropped)."""
    if rows.header == list(TRIAL_COLUMNS):
        return rows.rows
    pick = [rows.header.index(c) for c in TRIAL_COLUMNS]
    return [[fields[j] for j in pick] for fields in rows.rows]


def _guard(make: Callable[[], pd.DataFrame]) -> pd.DataFrame | VibrotexError:
    try:
        return make()
    except VibrotexError as exc:
        return exc


def _upgrade_v1(rows: list[dict[str, str]], responder: str) -> list[dict[str, str]]:
    """Format-1 rows as format 2 (:func:`experiment.session.records.upgrade_v1_rows`)."""
    return upgrade_v1_rows(rows, responder)


def _check_row_identity(records: list[dict[str, Any]], lines: list[int]) -> None:
    """``(trial, attempt)`` unique and at most one completed row per trial, or InputError."""
    problems = identity_errors(records, [f"line {n}" for n in lines])
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(problems[0] + more)
