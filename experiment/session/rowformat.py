"""What kind of rows a session file holds: their columns, their validation, their task keyword.

:class:`RowFormat` lets one :class:`~experiment.session.storage.Storage` write and read the rows
of a rating session (``data_schema/trial.schema.json``, the default) or of another task (the
threshold task's, ``data_schema/threshold_trial.schema.json``), with the same append-only,
fsynced, crash-repairable files.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["RowFormat", "csv_line"]


def csv_line(row: Mapping[str, str], columns: tuple[str, ...]) -> str:
    """One CSV line (``csv`` module quoting, newline-terminated) of ``row`` in column order."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([row[c] for c in columns])
    return buf.getvalue()


@dataclass(frozen=True)
class RowFormat:
    """The rows of one kind of session: their CSV columns, the function that validates a typed
    record and returns its strings (raising :class:`~experiment.errors.StorageError`), and the
    Psych-DS ``task`` keyword of their file names (None: the rating study's files, which have
    none)."""

    columns: tuple[str, ...]
    format_row: Callable[[Mapping[str, Any]], dict[str, str]]
    task: str | None = None

    def line(self, row: Mapping[str, str]) -> str:
        """One CSV line of ``row`` (strings), in column order."""
        return csv_line(row, self.columns)

    def header(self) -> str:
        """The header line."""
        return csv_line({c: c for c in self.columns}, self.columns)
