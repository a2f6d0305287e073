"""Trial files checked column by column, by checks compiled from ``trial.schema.json``.

``data_schema/trial.schema.json`` stays the one definition of a trial record. Validating
each of a large study's ~19,000 rows with :mod:`jsonschema` took 90 % of loading it; this
module reads the same schema once (:func:`compile_rules`) and applies it to whole columns:

1. **Parse.** Each column's text is factorised (:func:`pandas.factorize`: the distinct texts
   and, per row, the code of its text). Every distinct text is typed by
   :func:`experiment.session.records.parse_value`, the function that types a single row
   (:func:`~experiment.session.records.parse_row`), so both paths give the same values by
   construction; a text it refuses flags every row that holds it.
2. **Check.** Each property's keywords (``type``, ``enum``, ``const``, ``minimum``,
   ``maximum``, ``exclusiveMinimum``, ``exclusiveMaximum``, ``minLength``, ``maxLength``,
   ``pattern``; annotations such as ``description`` or ``format`` assert nothing, as in the
   validator, which runs without a format checker) become a :class:`ValueRule`, evaluated on
   the distinct values and carried to the rows by their codes, so every check is one gather
   per column. The record-level keywords compile too: ``required`` and
   ``additionalProperties`` against the columns, and each ``allOf`` entry of the form
   ``if {properties, required} then {...} else {...}`` (the rating is an integer exactly when
   the status is ``completed``) into a :class:`Conditional` evaluated row-wise on masks.
   A keyword this module does not know raises :class:`UnsupportedSchema` at compile time:
   the loader then validates every row with jsonschema (correct, slow), and a test keeps
   the shipped schema compilable.
3. **Consistency.** ``(trial, attempt)`` unique and at most one ``completed`` row per trial
   (:func:`identity_ok`), the rule of :func:`experiment.session.records.identity_errors`,
   on integer arrays.

A flagged row is then explained by the per-row path (:func:`analysis.load` calls
:func:`~experiment.session.records.parse_row` on it, whose message comes from jsonschema),
so the messages and the line numbers are the ones a row-by-row validation gives. The checks
are *sound* (a row they pass is a row jsonschema passes; the tests check it on random rows
against jsonschema), which is all the loader relies on: a row they flag in error is still
parsed and validated by the per-row path.
"""

from __future__ import annotations

import io
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
import pandas as pd

from experiment import schemas
from experiment.session.records import TRIAL_COLUMNS, parse_value

__all__ = [
    "UnsupportedSchema",
    "ValueRule",
    "Conditional",
    "TrialRules",
    "Column",
    "compile_rules",
    "trial_rules",
    "parse_columns",
    "parse_plain_csv",
    "join_columns",
    "bad_rows",
    "identity_ok",
    "identity_by_group",
    "frame",
    "frames_by_group",
    "check_table",
]

#: Keywords that assert nothing about a value (see the module docstring).
_ANNOTATIONS = frozenset(
    {"description", "title", "default", "examples", "format", "$comment", "deprecated"}
)
_VALUE_KEYS = frozenset(
    {
        "type",
        "enum",
        "const",
        "minimum",
        "maximum",
        "exclusiveMinimum",
        "exclusiveMaximum",
        "minLength",
        "maxLength",
        "pattern",
    }
)
_RECORD_KEYS = frozenset(
    {"$schema", "$id", "title", "description", "type", "properties", "required"}
    | {"additionalProperties", "allOf"}
)


class UnsupportedSchema(ValueError):
    """The schema uses a keyword or a form the column checks do not compile."""


@dataclass(frozen=True)
class ValueRule:
    """What one property's subschema asks of a value (None: no such keyword)."""

    types: tuple[str, ...] | None = None
    enum: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None
    min_length: int | None = None
    max_length: int | None = None
    pattern: str | None = None

    def accepts(self, value: Any) -> bool:
        """Whether one typed value satisfies every keyword (JSON Schema semantics: numeric
        keywords apply to numbers only, string keywords to strings only)."""
        if self.types is not None and not any(schemas.json_is_type(value, t) for t in self.types):
            return False
        if self.enum is not None and not any(schemas.json_equal(value, e) for e in self.enum):
            return False
        if isinstance(value, int | float) and not isinstance(value, bool):
            if self.minimum is not None and not value >= self.minimum:
                return False
            if self.maximum is not None and not value <= self.maximum:
                return False
            if self.exclusive_minimum is not None and not value > self.exclusive_minimum:
                return False
            if self.exclusive_maximum is not None and not value < self.exclusive_maximum:
                return False
        elif isinstance(value, str):
            if self.min_length is not None and len(value) < self.min_length:
                return False
            if self.max_length is not None and len(value) > self.max_length:
                return False
            if self.pattern is not None and not _regex(self.pattern).search(value):
                return False
        return True

    def accepts_all(self, values: Sequence[Any]) -> np.ndarray:
        """:meth:`accepts` of each value, as a boolean array: vectorised over the values'
        JSON kinds, numeric bounds and string lengths; enum membership and patterns per
        value. Values outside null, booleans, numbers and strings take :meth:`accepts`."""
        n = len(values)
        kind = np.fromiter((_KIND.get(type(v), _OTHER) for v in values), dtype=np.int8, count=n)
        if (kind == _OTHER).any():
            return np.fromiter((self.accepts(v) for v in values), dtype=bool, count=n)
        ok = np.ones(n, dtype=bool)
        if self.types is not None:
            ok &= self._type_ok(values, kind)
        if self.enum is not None:
            keys = _enum_keys(self.enum)
            if keys is None:
                ok &= np.fromiter(
                    (any(schemas.json_equal(v, e) for e in self.enum) for v in values), bool, n
                )
            else:
                ok &= np.fromiter(
                    (_key(v, k) in keys for v, k in zip(values, kind, strict=True)), bool, n
                )
        numeric = (kind == _INT) | (kind == _FLOAT)
        if numeric.any() and self._has_bounds():
            idx = np.flatnonzero(numeric)
            ints = [values[i] for i in idx.tolist() if kind[i] == _INT]
            if ints and max(abs(v) for v in ints) > 2**53:  # beyond exact float64 compare
                ok[idx] &= np.fromiter(
                    (self.accepts(values[i]) for i in idx.tolist()), np.bool_, idx.size
                )
            else:
                ok[idx] &= self._bounds_ok(np.array([values[i] for i in idx.tolist()], dtype=float))
        text = kind == _STR
        if text.any() and (self.min_length, self.max_length, self.pattern) != (None,) * 3:
            idx = np.flatnonzero(text)
            if self.min_length is not None or self.max_length is not None:
                lengths = np.fromiter((len(values[i]) for i in idx.tolist()), np.int64, idx.size)
                if self.min_length is not None:
                    ok[idx] &= lengths >= self.min_length
                if self.max_length is not None:
                    ok[idx] &= lengths <= self.max_length
            if self.pattern is not None:
                search = _regex(self.pattern).search
                ok[idx] &= np.fromiter(
                    (search(values[i]) is not None for i in idx.tolist()), np.bool_, idx.size
                )
        return ok

    def _type_ok(self, values: Sequence[Any], kind: np.ndarray) -> np.ndarray:
        allowed = {c for t in self.types or () for c in _TYPE_KINDS.get(t, ())}
        ok = np.isin(kind, sorted(allowed))
        if "integer" in (self.types or ()) and "number" not in (self.types or ()):
            floats = np.flatnonzero(kind == _FLOAT)  # 2.0 is an integer in JSON Schema
            ok[floats] = [float(values[i]).is_integer() for i in floats.tolist()]
        return ok

    def _has_bounds(self) -> bool:
        return any(
            b is not None
            for b in (self.minimum, self.maximum, self.exclusive_minimum, self.exclusive_maximum)
        )

    def _bounds_ok(self, x: np.ndarray) -> np.ndarray:
        ok = np.ones(x.size, dtype=bool)
        with np.errstate(invalid="ignore"):
            if self.minimum is not None:
                ok &= x >= self.minimum
            if self.maximum is not None:
                ok &= x <= self.maximum
            if self.exclusive_minimum is not None:
                ok &= x > self.exclusive_minimum
            if self.exclusive_maximum is not None:
                ok &= x < self.exclusive_maximum
        return ok


#: JSON kind codes of typed values (a bool is not a number; other types take the slow path).
_NULL, _BOOL, _INT, _FLOAT, _STR, _OTHER = range(6)
_KIND = {type(None): _NULL, bool: _BOOL, int: _INT, float: _FLOAT, str: _STR}
_TYPE_KINDS = {
    "null": (_NULL,),
    "boolean": (_BOOL,),
    "integer": (_INT,),
    "number": (_INT, _FLOAT),
    "string": (_STR,),
}


def _key(value: Any, kind: int) -> tuple[int, Any]:
    """A hashable key with JSON equality: numbers share a tag (1 == 1.0), bools do not."""
    return (_INT if kind == _FLOAT else int(kind), value)


@cache
def _enum_keys(enum: tuple[Any, ...]) -> frozenset[tuple[int, Any]] | None:
    kinds = [_KIND.get(type(e), _OTHER) for e in enum]
    if _OTHER in kinds:
        return None
    return frozenset(_key(e, k) for e, k in zip(enum, kinds, strict=True))


@cache
def _regex(pattern: str) -> re.Pattern[str]:
    return re.compile(pattern)


@dataclass(frozen=True)
class Conditional:
    """``if`` the row's ``when`` columns satisfy their rules ``then`` these rules hold, else
    ``otherwise`` do (each a column -> :class:`ValueRule` map; ``required`` of a branch is
    checked against the columns at compile time)."""

    when: Mapping[str, ValueRule]
    then: Mapping[str, ValueRule]
    otherwise: Mapping[str, ValueRule]


@dataclass(frozen=True)
class TrialRules:
    """The compiled schema: per-column rules, row-wise conditionals, and whether every
    record fails whatever its values (a required field that no column supplies, or a column
    that ``additionalProperties: false`` forbids)."""

    columns: Mapping[str, ValueRule]
    conditionals: tuple[Conditional, ...] = ()
    always_invalid: bool = False
    reasons: tuple[str, ...] = field(default=(), compare=False)


def _value_rule(node: Any, where: str) -> ValueRule:
    if not isinstance(node, Mapping):
        raise UnsupportedSchema(f"{where}: not an object")
    unknown = [k for k in node if k not in _VALUE_KEYS | _ANNOTATIONS and not k.startswith("x-")]
    if unknown:
        raise UnsupportedSchema(f"{where}: keyword(s) {', '.join(map(repr, unknown))}")
    types = node.get("type")
    if isinstance(types, str):
        types = (types,)
    elif types is not None:
        types = tuple(types)
    known_types = {"null", "boolean", "integer", "number", "string", "array", "object"}
    if types is not None and not set(types) <= known_types:
        raise UnsupportedSchema(f"{where}: type {types!r}")
    enum = tuple(node["enum"]) if "enum" in node else None
    if "const" in node:
        enum = (
            (node["const"],)
            if enum is None
            else tuple(e for e in enum if schemas.json_equal(e, node["const"]))
        )
    return ValueRule(
        types=types,
        enum=enum,
        minimum=node.get("minimum"),
        maximum=node.get("maximum"),
        exclusive_minimum=node.get("exclusiveMinimum"),
        exclusive_maximum=node.get("exclusiveMaximum"),
        min_length=node.get("minLength"),
        max_length=node.get("maxLength"),
        pattern=node.get("pattern"),
    )


def _branch(node: Any, columns: Sequence[str], where: str) -> tuple[dict[str, ValueRule], bool]:
    """A branch of ``if``/``then``/``else``: ``properties`` (and ``required``) only. Returns
    its rules and whether its ``required`` can never be met (a name without a column)."""
    if not isinstance(node, Mapping):
        raise UnsupportedSchema(f"{where}: not an object")
    unknown = [k for k in node if k not in ("properties", "required")]
    if unknown:
        raise UnsupportedSchema(f"{where}: keyword(s) {', '.join(map(repr, unknown))}")
    rules = {}
    for name, sub in node.get("properties", {}).items():
        if name not in columns:
            continue  # a property no record has: never applies
        rules[name] = _value_rule(sub, f"{where}.properties.{name}")
    impossible = any(r not in columns for r in node.get("required", ()))
    return rules, impossible


def compile_rules(schema: Mapping[str, Any], columns: Sequence[str]) -> TrialRules:
    """Compile a record schema into column checks for records with exactly ``columns``.

    Raises
    ------
    UnsupportedSchema
        For any keyword or form listed as unsupported in the module docstring.
    """
    unknown = [k for k in schema if k not in _RECORD_KEYS and not k.startswith("x-")]
    if unknown:
        raise UnsupportedSchema(f"record keyword(s) {', '.join(map(repr, unknown))}")
    if schema.get("type", "object") != "object":
        raise UnsupportedSchema("the record is not an object")
    props = schema.get("properties", {})
    rules = {c: _value_rule(props[c], f"properties.{c}") for c in columns if c in props}
    reasons = []
    missing = [r for r in schema.get("required", ()) if r not in columns]
    if missing:
        reasons.append(f"required field(s) without a column: {', '.join(missing)}")
    extra = schema.get("additionalProperties", True)
    if extra is False:
        forbidden = [c for c in columns if c not in props]
        if forbidden:
            reasons.append(f"column(s) not allowed: {', '.join(forbidden)}")
    elif extra is not True:
        raise UnsupportedSchema("additionalProperties other than true or false")
    conditionals = []
    for i, entry in enumerate(schema.get("allOf", ())):
        where = f"allOf[{i}]"
        if not isinstance(entry, Mapping) or "if" not in entry:
            raise UnsupportedSchema(f"{where}: only if/then/else entries compile")
        if any(k not in ("if", "then", "else") for k in entry):
            raise UnsupportedSchema(f"{where}: keywords beside if/then/else")
        when, never = _branch(entry["if"], columns, f"{where}.if")
        if never:
            when = {"__never__": ValueRule(types=())}  # an unmeetable `if`: always `else`
        then, then_never = _branch(entry.get("then", {}), columns, f"{where}.then")
        other, other_never = _branch(entry.get("else", {}), columns, f"{where}.else")
        if then_never:
            then = {"__never__": ValueRule(types=())}
        if other_never:
            other = {"__never__": ValueRule(types=())}
        conditionals.append(Conditional(when, then, other))
    return TrialRules(rules, tuple(conditionals), bool(reasons), tuple(reasons))


@cache
def trial_rules() -> TrialRules | None:
    """The compiled ``trial.schema.json`` for :data:`TRIAL_COLUMNS`; None when it does not
    compile (the loader then validates row by row)."""
    try:
        return compile_rules(schemas.load_schema("trial"), TRIAL_COLUMNS)
    except UnsupportedSchema:
        return None


@dataclass(frozen=True)
class Column:
    """One column: the distinct typed values and each row's index into them. ``bad`` flags
    the distinct texts :func:`~experiment.session.records.parse_value` refused (their value
    is None)."""

    codes: np.ndarray
    values: list[Any]
    bad: np.ndarray

    def rows(self, per_value: np.ndarray) -> np.ndarray:
        """A per-distinct-value boolean array carried to the rows."""
        return per_value[self.codes]


def _parse_column(name: str, texts: Sequence[str] | np.ndarray) -> Column:
    codes, uniques = pd.factorize(np.asarray(texts, dtype=object), sort=False)
    values: list[Any] = []
    bad = np.zeros(len(uniques), dtype=bool)
    for i, text in enumerate(uniques):
        try:
            values.append(parse_value(name, text))
        except ValueError:
            values.append(None)
            bad[i] = True
    return Column(np.asarray(codes, dtype=np.intp), values, bad)


def parse_columns(header: Sequence[str], rows: Sequence[Sequence[str]]) -> dict[str, Column]:
    """Factorise and type every trial column of ``rows`` (lists of strings, each as long as
    ``header``, which holds every :data:`TRIAL_COLUMNS` name)."""
    index = {name: i for i, name in enumerate(header)}
    if not rows:
        return {c: _parse_column(c, ()) for c in TRIAL_COLUMNS}
    # one 2-D object array (a C loop over the rows), its columns taken as contiguous copies
    table = np.array(rows, dtype=object)
    if table.shape != (len(rows), len(header)):  # pragma: no cover - read_rows checks widths
        raise ValueError("rows of unequal width")
    return {c: _parse_column(c, np.ascontiguousarray(table[:, index[c]])) for c in TRIAL_COLUMNS}


def parse_plain_csv(body: bytes) -> dict[str, Column]:
    """:func:`parse_columns` of data lines in :data:`TRIAL_COLUMNS` order that need no CSV
    quoting rules (each line its fields joined by commas, every line as wide as the header:
    :func:`analysis.trialfiles.read_rows` decides), tokenised in C by
    :func:`pandas.read_csv` as text (``dtype=object``, no NA parsing: each field's text as
    written, equal texts one object)."""
    if not body:
        return parse_columns(TRIAL_COLUMNS, ())
    table = pd.read_csv(
        io.BytesIO(body),
        header=None,
        names=list(TRIAL_COLUMNS),
        dtype=object,
        na_filter=False,
        engine="c",
        low_memory=False,
        encoding="utf-8",
    )
    return {c: _parse_column(c, table[c].to_numpy(dtype=object)) for c in TRIAL_COLUMNS}


def join_columns(parts: Sequence[Mapping[str, Column]]) -> dict[str, Column]:
    """The columns of consecutive row blocks as one (a value may be listed more than once)."""
    if len(parts) == 1:
        return dict(parts[0])
    out = {}
    for c in TRIAL_COLUMNS:
        cols = [p[c] for p in parts]
        offsets = np.cumsum([0] + [len(col.values) for col in cols[:-1]])
        out[c] = Column(
            np.concatenate([col.codes + off for col, off in zip(cols, offsets, strict=True)]),
            [v for col in cols for v in col.values],
            np.concatenate([col.bad for col in cols]),
        )
    return out


def _satisfied(rules: Mapping[str, ValueRule], cols: Mapping[str, Column], n: int) -> np.ndarray:
    ok = np.ones(n, dtype=bool)
    for name, rule in rules.items():
        if name == "__never__":
            return np.zeros(n, dtype=bool)
        col = cols[name]
        ok &= col.rows(rule.accepts_all(col.values))
    return ok


def bad_rows(rules: TrialRules, cols: Mapping[str, Column], n: int) -> np.ndarray:
    """Rows that fail to parse or break the compiled schema (boolean array of ``n``)."""
    if rules.always_invalid:
        return np.ones(n, dtype=bool)
    bad = np.zeros(n, dtype=bool)
    for name, col in cols.items():
        per_value = col.bad.copy()
        rule = rules.columns.get(name)
        if rule is not None:
            per_value |= ~rule.accepts_all(col.values)
        if per_value.any():
            bad |= col.rows(per_value)
    for cond in rules.conditionals:
        when = _satisfied(cond.when, cols, n)
        bad |= when & ~_satisfied(cond.then, cols, n)
        bad |= ~when & ~_satisfied(cond.otherwise, cols, n)
    return bad


def _values(col: Column, keep: np.ndarray | None = None) -> pd.Series:
    """The column's typed values, one per row (of the rows ``keep`` selects), with the dtype
    pandas infers from Python values: the same as :meth:`pandas.DataFrame.from_records` of
    the typed records, since that dtype depends only on which kinds of value occur; it is
    inferred on the distinct values the rows use, then gathered."""
    codes = col.codes if keep is None else col.codes[keep]
    # the distinct values used, ascending, and each row's rank among them: np.unique's
    # (used, inverse) by a count and a lookup table instead of a sort
    used = np.flatnonzero(np.bincount(codes, minlength=len(col.values)))
    if used.size < len(col.values):
        rank = np.zeros(len(col.values), dtype=np.intp)
        rank[used] = np.arange(used.size)
        codes = rank[codes]
    objects = np.empty(used.size, dtype=object)
    objects[:] = [col.values[j] for j in used]
    distinct = pd.Series(objects).infer_objects()
    return pd.Series(distinct.array.take(codes.reshape(-1)), copy=False)


#: Kinds of typed value whose mix decides the dtype pandas infers for a column (ints split
#: by range: int64, uint64 only, and beyond, which stay Python objects).
_K_NULL, _K_BOOL, _K_I64, _K_U64, _K_BIG, _K_FLOAT, _K_STR, _K_OTHER = range(8)


def _value_kind(v: Any) -> int:
    if v is None:
        return _K_NULL
    if isinstance(v, bool):
        return _K_BOOL
    if isinstance(v, int):
        if -(2**63) <= v < 2**63:
            return _K_I64
        return _K_U64 if 0 <= v < 2**64 else _K_BIG
    if isinstance(v, float):
        return _K_FLOAT
    return _K_STR if isinstance(v, str) else _K_OTHER


def frames_by_group(
    cols: Mapping[str, Column], group: np.ndarray, wanted: np.ndarray
) -> list[pd.DataFrame | None]:
    """The typed frame of each wanted group of rows (``group[i]``: the file of row ``i``,
    ascending), each with the dtypes it would have alone (a column all null in one file is
    ``object`` there, as in :meth:`pandas.DataFrame.from_records` of its records).

    One frame of all wanted rows is built and sliced; a column whose mix of value kinds in a
    group differs from the mix over all of them is inferred again for that group alone.
    """
    groups = wanted.size
    if not wanted.any():
        return [None] * groups
    keep = wanted[group]
    table = frame(cols, keep)
    kept_group = group[keep]
    starts = np.concatenate([[0], np.cumsum(np.bincount(kept_group, minlength=groups))])
    redo: dict[int, list[str]] = {}
    every = bool(keep.all())
    width = _K_OTHER + 1
    for name in TRIAL_COLUMNS:
        col = cols[name]
        kinds = np.array([_value_kind(v) for v in col.values], dtype=np.intp)
        # which kinds of value each group holds: one count of (group, kind) pairs
        pairs = kept_group * width + kinds[col.codes if every else col.codes[keep]]
        present = (np.bincount(pairs, minlength=groups * width) > 0).reshape(groups, width)
        overall = present.any(axis=0)
        for differs in np.flatnonzero(wanted & (present != overall).any(axis=1)).tolist():
            redo.setdefault(differs, []).append(name)
    out: list[pd.DataFrame | None] = []
    for g in range(groups):
        if not wanted[g]:
            out.append(None)
            continue
        part = table.iloc[starts[g] : starts[g + 1]]
        part.index = pd.RangeIndex(starts[g + 1] - starts[g])  # as reset_index(drop=True)
        if g in redo:
            part = part.assign(**{c: _values(cols[c], group == g) for c in redo[g]})
        out.append(part)
    return out


def identity_ok(cols: Mapping[str, Column]) -> bool:
    """``(trial, attempt)`` unique and at most one ``completed`` row per trial."""
    n = cols["trial"].codes.size
    return bool(identity_by_group(cols, np.zeros(n, dtype=np.intp), 1)[0])


def identity_by_group(cols: Mapping[str, Column], group: np.ndarray, groups: int) -> np.ndarray:
    """:func:`identity_ok` of each group of rows (``group[i]``: the file of row ``i``), as a
    boolean array of ``groups``. A group with a row whose trial or attempt is not an integer
    is reported as not ok: the per-row path, which the loader then runs on it, decides."""
    ok = np.ones(groups, dtype=bool)
    if group.size == 0:
        return ok
    trial, trial_ok = _int_ids(cols["trial"])
    attempt, attempt_ok = _int_ids(cols["attempt"])
    ok[np.unique(group[~(trial_ok & attempt_ok)])] = False
    status = cols["status"]
    done = np.array([v == "completed" for v in status.values], dtype=bool)[status.codes]
    for keys in (np.stack([group, trial, attempt], axis=1), np.stack([group, trial], axis=1)[done]):
        if keys.size == 0:
            continue
        order = np.lexsort(keys.T[::-1])
        ordered = keys[order]
        same = np.all(ordered[1:] == ordered[:-1], axis=1)
        ok[ordered[1:][same, 0]] = False
    return ok


def _int_ids(col: Column) -> tuple[np.ndarray, np.ndarray]:
    """Per row: an id equal for equal integer values (``"1"`` and ``"01"`` both parse to 1;
    Python ints, so no size limit), and whether the value is an integer at all."""
    ids: dict[int, int] = {}
    per_value = np.empty(len(col.values), dtype=np.int64)
    is_int = np.empty(len(col.values), dtype=bool)
    for j, v in enumerate(col.values):
        is_int[j] = isinstance(v, int) and not isinstance(v, bool)
        per_value[j] = ids.setdefault(v, len(ids)) if is_int[j] else -1
    return per_value[col.codes], is_int[col.codes]


def frame(cols: Mapping[str, Column], keep: np.ndarray | None = None) -> pd.DataFrame:
    """The typed records (of the rows ``keep`` selects) as a DataFrame, columns in
    :data:`TRIAL_COLUMNS` order."""
    return pd.DataFrame(
        {c: _values(cols[c], keep) for c in TRIAL_COLUMNS}, columns=list(TRIAL_COLUMNS)
    )


def check_table(
    header: Sequence[str], rows: Sequence[Sequence[str]]
) -> tuple[pd.DataFrame | None, np.ndarray, bool]:
    """Parse and check a trial table in one go.

    Returns
    -------
    (frame, flagged, identity) :
        ``frame`` is the typed table when no row is flagged and the identity holds, else
        None; ``flagged`` the boolean array of rows to explain by the per-row path;
        ``identity`` whether ``(trial, attempt)`` and the completed rows are consistent
        (only meaningful when nothing is flagged).

    Raises
    ------
    UnsupportedSchema
        When the shipped schema does not compile (:func:`trial_rules` is None).
    """
    rules = trial_rules()
    if rules is None:
        raise UnsupportedSchema("trial.schema.json does not compile to column checks")
    n = len(rows)
    cols = parse_columns(header, rows)
    flagged = bad_rows(rules, cols, n)
    if flagged.any():
        return None, flagged, True
    if not identity_ok(cols):
        return None, flagged, False
    return frame(cols), flagged, True
