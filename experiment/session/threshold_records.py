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

from collections.abc import Mapping
from typing import Any

from experiment import schemas
from experiment.errors import StorageError
from experiment.session.records import RowFormat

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


_ROWS = RowFormat(_NAME, "threshold")


def threshold_record_errors(record: Mapping[str, Any]) -> list[str]:
    """Every schema problem of a typed threshold record (empty when valid)."""
    return _ROWS.errors(record)


def parse_threshold_row(row: Mapping[str, str], *, where: str = "") -> dict[str, Any]:
    """One CSV row (strings) as a typed, schema-valid threshold record.

    Raises
    ------
    InputError
        Naming the first bad column.
    """
    return _ROWS.parse(row, where=where)


def threshold_row_strings(record: Mapping[str, Any]) -> dict[str, str]:
    """A typed record's CSV strings in column order (unknown fields raise InputError)."""
    return _ROWS.strings(record)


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
