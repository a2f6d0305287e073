"""Threshold trial records: one CSV row per presentation, as ``data_schema/threshold_trial.schema.json``.

The rows of a detection-threshold session (``task: threshold`` protocols) have a schema of their
own; the encoding is the rating trials' (:mod:`experiment.session.records`): UTF-8, header row,
columns in :data:`THRESHOLD_COLUMNS` order, the empty string for a missing value, lowercase
``true``/``false``, floats as Python's shortest round-trip ``repr``. Identity is the same too:
a trial keeps its number in the plan, each presentation is a row with its ``attempt``, and at
most one row per trial is ``completed``. The files are
``data/study-<study>_subject-<id>_session-<n>_task-threshold_data.csv``
(:data:`THRESHOLD_ROWS` for :class:`~experiment.session.storage.Storage`).

This module is what the analysis (:mod:`analysis.thresholds`) reads the rows with.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from experiment import schemas
from experiment.errors import InputError, StorageError
from experiment.session.records import parse_cell

__all__ = [
    "THRESHOLD_COLUMNS",
    "THRESHOLD_RESPONSE_FIELDS",
    "THRESHOLD_TASK",
    "format_threshold_row",
    "parse_threshold_row",
    "threshold_record_errors",
    "threshold_row_strings",
]

_NAME = "threshold_trial"
_SCHEMA = schemas.load_schema(_NAME)

#: CSV column order (the schema's ``x-column-order``).
THRESHOLD_COLUMNS: tuple[str, ...] = tuple(_SCHEMA["x-column-order"])
#: Fields filled in when the trial is presented (absent from a planned trial).
THRESHOLD_RESPONSE_FIELDS: tuple[str, ...] = tuple(_SCHEMA["x-response-fields"])
#: The Psych-DS ``task`` keyword of threshold session files.
THRESHOLD_TASK = "threshold"


def _types(name: str) -> set[str]:
    prop = _SCHEMA["properties"][name]
    if "type" in prop:
        t = prop["type"]
        return set(t) if isinstance(t, list) else {t}
    return {"null" if v is None else "string" for v in prop.get("enum", [])}


_FIELD_TYPES: dict[str, set[str]] = {c: _types(c) for c in THRESHOLD_COLUMNS}


def _parse_value(name: str, text: str) -> Any:
    return parse_cell(_FIELD_TYPES[name], text)


def _format_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InputError(f"cannot write non-finite number {value!r} to a threshold record")
        return repr(value)
    return str(value)


def threshold_record_errors(record: Mapping[str, Any]) -> list[str]:
    """Every schema problem of a typed threshold record (empty when valid)."""
    return schemas.errors(dict(record), _NAME)


def parse_threshold_row(row: Mapping[str, str], *, where: str = "") -> dict[str, Any]:
    """One CSV row (strings) as a typed, schema-valid threshold record.

    Raises
    ------
    InputError
        Naming the first bad column.
    """
    prefix = f"{where}: " if where else ""
    missing = [c for c in THRESHOLD_COLUMNS if c not in row]
    if missing:
        raise InputError(f"{prefix}missing column(s): {', '.join(missing)}")
    out: dict[str, Any] = {}
    for name in THRESHOLD_COLUMNS:
        text = row[name]
        if text is None:
            raise InputError(f"{prefix}column {name!r} is missing from this row")
        try:
            out[name] = _parse_value(name, text)
        except ValueError as exc:
            raise InputError(f"{prefix}column {name!r}: {exc}") from None
    problems = threshold_record_errors(out)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(f"{prefix}{problems[0]}{more}")
    return out


def threshold_row_strings(record: Mapping[str, Any]) -> dict[str, str]:
    """A typed record's CSV strings in column order (unknown fields raise InputError)."""
    unknown = sorted(set(record) - set(THRESHOLD_COLUMNS))
    if unknown:
        raise InputError(f"unknown threshold record field(s): {', '.join(unknown)}")
    return {c: _format_value(record.get(c)) for c in THRESHOLD_COLUMNS}


def format_threshold_row(record: Mapping[str, Any]) -> dict[str, str]:
    """Validate a typed record and return its CSV strings (the storage's row formatter).

    Raises :class:`StorageError` for a record the schema rejects or a value with a line
    break (nothing is written).
    """
    full = {c: record.get(c) for c in THRESHOLD_COLUMNS}
    problems = threshold_record_errors(full)
    if problems:
        raise StorageError(f"refusing to write an invalid threshold record: {problems[0]}")
    row = threshold_row_strings(full)
    for key, text in row.items():
        if "\n" in text or "\r" in text:
            raise StorageError(f"threshold field {key!r} contains a line break: {text!r}")
    return row
