"""Trial records: one CSV row per presentation, as defined by ``data_schema/trial.schema.json``.

The schema is the one definition of the record (field names, types, ranges, column order);
this module only converts between the CSV text encoding and typed Python values:

* CSV: UTF-8, header row, columns in :data:`TRIAL_COLUMNS` order, the empty string for a
  missing value, lowercase ``true``/``false`` for booleans, floats written with Python's
  shortest round-trip ``repr``.
* Typed: ``int``/``float``/``bool``/``str`` values, ``None`` for missing ones.

A *planned* trial (what ``vibrotex protocol preview --json`` prints, and what
:func:`experiment.session.schedule.build_schedule` produces) is the record without the response
fields :data:`RESPONSE_FIELDS`.

Identity: ``trial`` is the trial's number in the schedule, fixed for the whole session; each
presentation of it is one row with its ``attempt`` (1, 2, ...) and ``status``. ``(trial,
attempt)`` is unique and at most one row per trial is ``completed``
(:func:`identity_errors`). ``plays`` and ``undos`` say how often the pair was presented in the
attempt and how many ratings were undone before the recorded one; ``speed_a_mm_s`` and
``speed_b_mm_s`` the participant's mean hand speed while each stimulus played
(:mod:`experiment.session.handspeed`). Version 1 of the format
(:data:`V1_COLUMNS`, before ``attempt`` and ``responder``) is read through
:func:`upgrade_v1_rows`, and versions 1 and 2 (:data:`V2_COLUMNS`, before ``plays``, ``undos``
and the speeds) through :func:`upgrade_v2_rows`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from experiment import schemas
from experiment.errors import InputError
from experiment.fileio import quote_start

_SCHEMA = schemas.load_schema("trial")

#: CSV column order of a trial record (from the schema's ``x-column-order``).
TRIAL_COLUMNS: tuple[str, ...] = tuple(_SCHEMA["x-column-order"])
#: Fields filled in by the session (absent from a planned trial).
RESPONSE_FIELDS: tuple[str, ...] = tuple(_SCHEMA["x-response-fields"])
#: Fields of a planned trial, in column order.
PLANNED_COLUMNS: tuple[str, ...] = tuple(c for c in TRIAL_COLUMNS if c not in RESPONSE_FIELDS)
#: Version of the trial format (the schema's ``x-version``).
TRIAL_FORMAT_VERSION: int = int(_SCHEMA["x-version"])
#: Who can answer a trial (the ``responder`` column).
RESPONDERS: tuple[str, ...] = tuple(_SCHEMA["properties"]["responder"]["enum"])
#: Outcomes of a presentation (the ``status`` column).
STATUSES: tuple[str, ...] = tuple(_SCHEMA["properties"]["status"]["enum"])
#: Columns added by version 2 of the format.
_ADDED_IN_V2 = ("attempt", "responder")
#: Columns added by version 3 of the format (appended at the end).
_ADDED_IN_V3 = ("plays", "undos", "speed_a_mm_s", "speed_b_mm_s")
#: The columns of version 2 of the format, in its order.
V2_COLUMNS: tuple[str, ...] = tuple(c for c in TRIAL_COLUMNS if c not in _ADDED_IN_V3)
#: The columns of version 1 of the format, in its order.
V1_COLUMNS: tuple[str, ...] = tuple(c for c in V2_COLUMNS if c not in _ADDED_IN_V2)

__all__ = [
    "TRIAL_ROWS",
    "RowFormat",
    "field_kinds",
    "PLANNED_COLUMNS",
    "RESPONDERS",
    "RESPONSE_FIELDS",
    "STATUSES",
    "TRIAL_COLUMNS",
    "TRIAL_FORMAT_VERSION",
    "V1_COLUMNS",
    "V2_COLUMNS",
    "format_row",
    "format_version",
    "identity_errors",
    "metadata_responders",
    "session_responder",
    "parse_row",
    "parse_value",
    "planned_errors",
    "presentation_record",
    "record_errors",
    "upgrade_v1_rows",
    "upgrade_v2_rows",
]


def field_kinds(prop: Mapping[str, Any]) -> set[str]:
    """The JSON type names a schema property allows (an enum's: string or null)."""
    if "type" in prop:
        t = prop["type"]
        return set(t) if isinstance(t, list) else {t}
    return {"null" if v is None else "string" for v in prop.get("enum", [])}


class RowFormat:
    """CSV cells <-> typed records of one row schema (trial rows here; threshold rows in
    :mod:`experiment.session.threshold_records`): the encoding of the module docstring.

    Parameters
    ----------
    name : str
        The schema's name in ``data_schema/`` (``trial``, ``threshold_trial``).
    what : str
        What a record is called in error messages (``trial``, ``threshold``).
    """

    def __init__(self, name: str, what: str) -> None:
        schema = schemas.load_schema(name)
        self.name, self.what = name, what
        self.columns: tuple[str, ...] = tuple(schema["x-column-order"])
        self.kinds = {c: field_kinds(schema["properties"][c]) for c in self.columns}

    def value(self, column: str, text: str) -> Any:
        """One cell of ``column`` as its typed value (:func:`parse_cell`)."""
        return parse_cell(self.kinds[column], text)

    def errors(self, record: Mapping[str, Any]) -> list[str]:
        """Every schema problem of a typed record (empty when valid)."""
        return schemas.errors(dict(record), self.name)

    def parse(self, row: Mapping[str, str | None], *, where: str = "") -> dict[str, Any]:
        """One CSV row (strings) as a typed, schema-valid record; an :class:`InputError`
        naming ``where`` and the first bad column otherwise."""
        prefix = f"{where}: " if where else ""
        missing = [c for c in self.columns if c not in row]
        if missing:
            raise InputError(f"{prefix}missing column(s): {', '.join(missing)}")
        out: dict[str, Any] = {}
        for name in self.columns:
            text = row[name]
            if text is None:  # short row from csv.DictReader
                raise InputError(f"{prefix}column {name!r} is missing from this row")
            try:
                out[name] = self.value(name, text)
            except ValueError as exc:
                raise InputError(f"{prefix}column {name!r}: {exc}") from None
        problems = self.errors(out)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise InputError(f"{prefix}{problems[0]}{more}")
        return out

    def cell(self, value: Any) -> str:
        """A typed value as its CSV text (floats by the shortest round-trip ``repr``)."""
        if value is None:
            return ""
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, int):
            return str(value)
        if isinstance(value, float):
            if not math.isfinite(value):
                raise InputError(
                    f"cannot write non-finite number {value!r} to a {self.what} record"
                )
            return repr(value)
        return str(value)

    def strings(self, record: Mapping[str, Any]) -> dict[str, str]:
        """A typed record's CSV strings in column order; missing fields become ``""`` and
        unknown ones raise :class:`InputError`."""
        unknown = sorted(set(record) - set(self.columns))
        if unknown:
            raise InputError(f"unknown {self.what} record field(s): {', '.join(unknown)}")
        return {c: self.cell(record.get(c)) for c in self.columns}


TRIAL_ROWS = RowFormat("trial", "trial")


def parse_cell(kinds: set[str], text: str) -> Any:
    """One CSV cell as the JSON type its schema property allows (``kinds``: its type names).

    A bad cell raises ValueError quoting at most its first characters (untrusted input).
    """
    if text == "":
        return None if "null" in kinds else ""
    if "boolean" in kinds:
        if text in ("true", "false"):
            return text == "true"
        raise ValueError(f"expected true or false, got {quote_start(text)}")
    if "integer" in kinds:
        try:
            return int(text)
        except ValueError:
            raise ValueError(f"expected an integer, got {quote_start(text)}") from None
    if "number" in kinds:
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"expected a number, got {quote_start(text)}") from None
        if not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {quote_start(text)}")
        return value
    return text


def parse_value(name: str, text: str) -> Any:
    """One CSV cell of column ``name`` as its typed value (what :func:`parse_row` does to
    each cell before validating the record); raises ValueError naming what was expected."""
    return TRIAL_ROWS.value(name, text)


def record_errors(record: Mapping[str, Any]) -> list[str]:
    """Return every schema problem of a typed trial record (empty when valid)."""
    return TRIAL_ROWS.errors(record)


def planned_errors(record: Mapping[str, Any]) -> list[str]:
    """Return every schema problem of a planned trial (a record without response fields)."""
    extra = [
        f"{k}: response field not allowed in a planned trial"
        for k in RESPONSE_FIELDS
        if k in record
    ]
    filled = dict(record)
    filled.update(
        attempt=1,
        rating=None,
        rating_label=None,
        rt_s=None,
        onset_utc=None,
        status="skipped",
        responder="scripted",
        plays=1,
        undos=0,
        speed_a_mm_s=None,
        speed_b_mm_s=None,
    )
    return extra + schemas.errors(filled, "trial")


def presentation_record(
    trial: Mapping[str, Any],
    attempt: int,
    status: str,
    onset_utc: str | None,
    responder: str,
    *,
    plays: int | None = None,
    undos: int | None = None,
    speeds: tuple[float | None, float | None] = (None, None),
) -> dict[str, Any]:
    """The typed record of one presentation of a planned trial, without a rating (the runner
    adds ``rating``, ``rating_label`` and ``rt_s`` to a completed one).

    ``plays`` and ``undos`` are the attempt's presentations of the pair and undone ratings
    (None: not recorded, as in the files of formats 1 and 2); ``speeds`` the participant's
    mean hand speed while A and while B played (mm/s; None: no telemetry, too few records,
    :func:`experiment.session.handspeed.mean_speed_mm_s`).
    """
    rec = dict(trial)
    rec.update(
        attempt=attempt,
        rating=None,
        rating_label=None,
        rt_s=None,
        onset_utc=onset_utc,
        status=status,
        responder=responder,
        plays=plays,
        undos=undos,
        speed_a_mm_s=speeds[0],
        speed_b_mm_s=speeds[1],
    )
    return rec


def format_version(header: Sequence[str]) -> int | None:
    """The trial format version a CSV header is written in: 3 (current), 2, 1, or None.

    A header holding every current column is version 3 (extra columns are the caller's
    business); one with every version-2 column and none of the columns version 3 added
    (``plays``, ``undos``, ``speed_a_mm_s``, ``speed_b_mm_s``) is version 2; one with every
    version-1 column and none of ``attempt``, ``responder`` and the version-3 columns is
    version 1. (Version 3 was released with the speeds: no file holds only some of them.)
    """
    cols = set(header)
    if cols >= set(TRIAL_COLUMNS):
        return TRIAL_FORMAT_VERSION
    if cols & set(_ADDED_IN_V3):
        return None  # some of the version-3 columns, not all
    if cols >= set(V2_COLUMNS):
        return 2
    if cols >= set(V1_COLUMNS) and not cols & set(_ADDED_IN_V2):
        return 1
    return None


def upgrade_v1_rows(rows: Iterable[Mapping[str, str]], responder: str) -> list[dict[str, str]]:
    """Version-1 CSV rows (strings) as version-2 rows: ``attempt`` and ``responder`` added.

    Version 1 numbered every presentation of a trial by the trial's schedule number, so the
    attempt is the row's rank among the rows of its trial, in file order. Version 1 did not
    record who answered: ``responder`` is the session's (from its metadata), the same for
    every row.
    """
    if responder not in RESPONDERS:
        raise ValueError(f"responder must be one of {', '.join(RESPONDERS)}, got {responder!r}")
    seen: dict[str, int] = {}
    out = []
    for row in rows:
        new = dict(row)
        key = str(row.get("trial", ""))
        seen[key] = seen.get(key, 0) + 1
        new["attempt"] = str(seen[key])
        new["responder"] = responder
        out.append(new)
    return out


def upgrade_v2_rows(rows: Iterable[Mapping[str, str]]) -> list[dict[str, str]]:
    """Version-2 CSV rows (strings; version-1 rows after :func:`upgrade_v1_rows`) as
    version-3 rows: ``plays``, ``undos``, ``speed_a_mm_s`` and ``speed_b_mm_s`` added, empty
    (null: not recorded).

    Versions 1 and 2 journalled replays and undone ratings but did not put them in the row,
    so they are unknown here, never 0; they did not measure the hand speed.
    """
    return [{**row, **dict.fromkeys(_ADDED_IN_V3, "")} for row in rows]


def identity_errors(
    records: Iterable[Mapping[str, Any]], where: Sequence[str] | None = None
) -> list[str]:
    """Problems with the identity of a session's rows (typed records, in file order).

    ``(trial, attempt)`` must be unique and at most one row per trial may be ``completed``.
    Each problem names the row by ``where[i]`` (default ``"row <i+1>"``) and the one it clashes
    with.
    """
    problems = []
    seen: dict[tuple[int, int], str] = {}
    done: dict[int, str] = {}
    for i, rec in enumerate(records):
        at = where[i] if where is not None else f"row {i + 1}"
        key = (int(rec["trial"]), int(rec["attempt"]))
        if key in seen:
            problems.append(f"{at}: trial {key[0]} attempt {key[1]} is already on {seen[key]}")
        seen.setdefault(key, at)
        if rec["status"] == "completed":
            if key[0] in done:
                problems.append(
                    f"{at}: trial {key[0]} is completed a second time (first on {done[key[0]]})"
                )
            done.setdefault(key[0], at)
    return problems


def session_responder(meta: Mapping[str, Any]) -> str | None:
    """Who answers a session, from its metadata: the responder of the process that started it
    (``responses.kind`` in sessions written before ``processes`` existed), or None."""
    for proc in meta.get("processes") or ():
        if isinstance(proc, Mapping) and proc.get("role") == "start" and proc.get("responder"):
            return str(proc["responder"])
    responses = meta.get("responses")
    kind = responses.get("kind") if isinstance(responses, Mapping) else None
    return None if kind is None else str(kind)


def metadata_responders(meta: Mapping[str, Any]) -> set[str]:
    """Every responder a session's metadata names: the start's, each process's, and those of
    a session marked mixed (``responses.responders``)."""
    out = set()
    first = session_responder(meta)
    if first is not None:
        out.add(first)
    for proc in meta.get("processes") or ():
        if isinstance(proc, Mapping) and isinstance(proc.get("responder"), str):
            out.add(proc["responder"])
    responses = meta.get("responses")
    if isinstance(responses, Mapping):
        out.update(str(r) for r in responses.get("responders") or () if isinstance(r, str))
    return out


def parse_row(row: Mapping[str, str], *, where: str = "") -> dict[str, Any]:
    """Turn one CSV row (``str`` values) into a typed, schema-valid trial record.

    Parameters
    ----------
    row : mapping of str to str
        A row as read by :class:`csv.DictReader`.
    where : str
        Location used in error messages (``"data.csv:12"``).

    Raises
    ------
    InputError
        Naming the first bad column, when a column is missing or a value is malformed
        or violates ``trial.schema.json``.
    """
    return TRIAL_ROWS.parse(row, where=where)


def format_row(record: Mapping[str, Any]) -> dict[str, str]:
    """Turn a typed trial record into CSV strings, in :data:`TRIAL_COLUMNS` order.

    Missing fields (for example the response fields of a planned trial) become ``""``.
    Keys outside the schema raise :class:`InputError`.
    """
    return TRIAL_ROWS.strings(record)
