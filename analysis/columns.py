"""Ratings from other software: map an export's columns onto the analysis's fields.

``vibrotex analyze PATH --columns SPEC`` analyses CSV files that PsychoPy, jsPsych or a
spreadsheet wrote, not vibrotex's Psych-DS sessions. ``SPEC`` is either a list of
``field=column`` pairs (``subject=participant,rating=slider.response``) or a YAML file
(``.yaml``/``.yml``)::

    columns:            # analysis field -> export column
      subject: participant
      rating: rating.response
      levels: L
    values:             # per field, export text -> analysis text
      rating: {"1": 0, "2": 1, "3": 2, "4": 3}
      method: {uncompressed: none}
    constants:          # fields the export lacks, one value for every row
      study: wood2026
    where:              # keep only rows whose export columns have these values
      trial_type: html-button-response

The fields (:data:`FIELDS`) are those of ``data_schema/trial.schema.json`` that the
analysis reads. ``subject``, ``texture``, ``method`` and ``rating`` are required; a field
neither mapped nor constant is taken from a column of the same name when there is one,
else filled in: ``study`` "imported", ``session`` 1, ``is_practice`` false, ``status``
"completed" when there is a rating and "skipped" otherwise, ``is_control`` true exactly
for ``method: none``, ``condition`` built from texture, method and level
(``wood/linear/L14``), ``data_size_ratio`` 1 for control pairs and ``log2(L)/16`` for
linear and log quantization (the paper's accounting; threshold rows must supply it).
``pair_order`` stays empty when absent (no order analysis then).

The mapping is applied row by row *before* validation: each mapped row is typed and
checked against the trial schema's rules for its fields (so a rating of 7 is refused as
it is in a vibrotex session). A value-map lookup tries the text as written, then without
a trailing ``.0`` (PsychoPy writes slider values as ``2.0``). Rows with neither a texture
nor a method (instructions, breaks) are not trials and are skipped; their number is
reported. One file may hold many participants (jsPsych) or one (PsychoPy); each
participant and session becomes one session of the dataset.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiment.errors import InputError, VibrotexError
from experiment.fileio import quote_start, read_bounded
from experiment.session.records import field_kinds

__all__ = [
    "FIELDS",
    "REQUIRED",
    "ColumnMap",
    "parse_spec",
    "load_map",
    "column_map",
    "map_rows",
    "load_export",
]

#: Analysis fields an import may supply (names of ``trial.schema.json``).
FIELDS = (
    "study",
    "subject",
    "session",
    "trial",
    "texture",
    "method",
    "levels",
    "shift_db",
    "data_size_ratio",
    "pair_order",
    "is_control",
    "is_practice",
    "rating",
    "status",
    "condition",
)
#: Fields every trial row must have after mapping.
REQUIRED = ("subject", "texture", "method", "rating")
#: Limits: a map file, an export file, the number of files.
MAX_MAP_BYTES = 64 * 1024
MAX_EXPORT_BYTES = 256 * 1024 * 1024
MAX_EXPORT_FILES = 100_000
_TRUE = {"true", "1", "yes", "y", "t"}
_FALSE = {"false", "0", "no", "n", "f"}


@dataclass(frozen=True)
class ColumnMap:
    """How to read an export (see the module docstring)."""

    columns: Mapping[str, str] = field(default_factory=dict)
    values: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    constants: Mapping[str, str] = field(default_factory=dict)
    where: Mapping[str, str] = field(default_factory=dict)


def _check_field(name: str, where: str) -> str:
    if name not in FIELDS:
        raise InputError(f"{where}: unknown field {name!r}; fields are {', '.join(FIELDS)}")
    return name


def parse_spec(spec: str) -> ColumnMap:
    """``"subject=participant,rating=response"`` -> :class:`ColumnMap`.

    Examples
    --------
    >>> parse_spec("subject=participant, rating=slider.response").columns["rating"]
    'slider.response'
    """
    columns: dict[str, str] = {}
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        target, eq, source = part.partition("=")
        target, source = target.strip(), source.strip()
        if not eq or not target or not source:
            raise InputError(f"--columns: expected field=column, got {part!r}")
        _check_field(target, "--columns")
        if target in columns:
            raise InputError(f"--columns: field {target!r} mapped twice")
        columns[target] = source
    if not columns:
        raise InputError("--columns: no field=column pair")
    return ColumnMap(columns=columns)


def _scalar_text(v: Any, where: str) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float | str):
        return str(v)
    raise InputError(f"{where}: expected a text or number, got {type(v).__name__}")


def _str_map(doc: Any, where: str, check_keys: bool) -> dict[str, str]:
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise InputError(f"{where}: expected a mapping")
    out = {}
    for k, v in doc.items():
        key = _scalar_text(k, where)
        if check_keys:
            _check_field(key, where)
        out[key] = _scalar_text(v, f"{where}.{key}")
    return out


def load_map(path: str | Path) -> ColumnMap:
    """Read a YAML column map (keys ``columns``, ``values``, ``constants``, ``where``)."""
    from experiment.protocol.yamlload import YamlError, loads_yaml_bytes, read_bytes

    p = Path(path)
    if not p.is_file():
        raise InputError("--columns: no such file", path=p)
    if p.stat().st_size > MAX_MAP_BYTES:
        raise InputError(f"--columns: map file over {MAX_MAP_BYTES} bytes", path=p)
    try:  # the protocols' reader: no duplicate key, tag, alias bomb or second document
        doc = loads_yaml_bytes(read_bytes(p), str(p)).data
    except YamlError as exc:  # FILE:LINE:COL: what
        raise InputError(f"--columns: not valid YAML: {exc.message}") from None
    if not isinstance(doc, dict):
        raise InputError("--columns: a column map is a YAML mapping", path=p)
    extra = sorted(set(doc) - {"columns", "values", "constants", "where"})
    if extra:
        raise InputError(f"--columns: unknown key(s) {', '.join(map(str, extra))}", path=p)
    values_doc = doc.get("values") or {}
    if not isinstance(values_doc, dict):
        raise InputError("--columns: values: expected a mapping", path=p)
    try:
        values = {
            _check_field(str(k), "values"): _str_map(v, f"values.{k}", False)
            for k, v in values_doc.items()
        }
        return ColumnMap(
            columns=_str_map(doc.get("columns"), "columns", True),
            values=values,
            constants=_str_map(doc.get("constants"), "constants", True),
            where=_str_map(doc.get("where"), "where", False),
        )
    except InputError as exc:
        if exc.path is not None:
            raise
        msg = exc.message if exc.message.startswith("--columns") else f"--columns: {exc.message}"
        raise InputError(msg, path=p) from None


def column_map(arg: str) -> ColumnMap:
    """``--columns`` argument: a YAML file (``.yaml``/``.yml``) or a ``field=column`` list."""
    if arg.lower().endswith((".yaml", ".yml")):
        return load_map(arg)
    return parse_spec(arg)


# -- typing and checking one mapped row -----------------------------------------------------
def _schema() -> dict[str, Any]:
    from experiment import schemas

    return schemas.load_schema("trial")


def _typed(name: str, text: str, prop: Mapping[str, Any]) -> Any:
    kinds = field_kinds(prop)
    nullable = "null" in kinds or name == "pair_order"
    missing = text == "" or (
        "string" not in kinds and text.lower() in ("null", "none", "nan", "na")
    )
    if missing:
        if nullable:
            return None
        raise ValueError("is empty")
    if "boolean" in kinds:
        low = text.lower()
        if low in _TRUE or low in _FALSE:
            return low in _TRUE
        raise ValueError(f"expected true or false, got {quote_start(text)}")
    if "integer" in kinds:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"expected an integer, got {quote_start(text)}") from None
        if not (math.isfinite(v) and v == int(v)):
            raise ValueError(f"expected an integer, got {quote_start(text)}")
        return int(v)
    if "number" in kinds:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"expected a number, got {quote_start(text)}") from None
        if not math.isfinite(v):
            raise ValueError(f"expected a finite number, got {quote_start(text)}")
        return v
    return text


def _lookup(values: Mapping[str, str] | None, text: str) -> str:
    if not values:
        return text
    if text in values:
        return values[text]
    if text.endswith(".0") and text[:-2] in values:
        return values[text[:-2]]
    return text


def _condition_id(rec: Mapping[str, Any]) -> str:
    t, m, L, b = rec["texture"], rec["method"], rec.get("levels"), rec.get("shift_db")
    if m == "none":
        return f"{t}/none"
    if m in ("linear", "log"):
        return f"{t}/{m}/L{L}"
    if m == "threshold":
        return f"{t}/threshold/b{b:g}"
    return f"{t}/{m}/b{b:g}-L{L}"


#: Fields :func:`_fill` gives a default (an export leaves their cell empty where it does not
#: apply: a data size for the threshold rows only, say).
_DEFAULTED = frozenset(
    {"study", "session", "is_practice", "status", "is_control", "pair_order", "quantizer"}
    | {"levels", "shift_db", "data_size_ratio"}
)


def _fill(rec: dict[str, Any], where: str) -> None:
    """Defaults and derived fields of one typed record (see the module docstring)."""
    m = rec["method"]
    rec.setdefault("study", "imported")
    rec.setdefault("session", 1)
    rec.setdefault("is_practice", False)
    rec.setdefault("status", "completed" if rec["rating"] is not None else "skipped")
    rec.setdefault("is_control", m == "none")
    rec.setdefault("pair_order", None)
    rec.setdefault("quantizer", None)
    for k in ("levels", "shift_db"):
        rec.setdefault(k, None)
    if rec["is_control"] != (m == "none"):
        raise InputError(f"{where}: is_control must be true exactly for method 'none'")
    if m in ("linear", "log", "threshold+linear", "threshold+log") and rec["levels"] is None:
        raise InputError(f"{where}: method {m!r} needs levels (map a column to 'levels')")
    if m.startswith("threshold") and rec["shift_db"] is None:
        raise InputError(f"{where}: method {m!r} needs shift_db (map a column to 'shift_db')")
    if "data_size_ratio" not in rec or rec["data_size_ratio"] is None:
        if m == "none":
            rec["data_size_ratio"] = 1.0
        elif m in ("linear", "log"):
            rec["data_size_ratio"] = math.log2(rec["levels"]) / 16.0
        else:
            raise InputError(f"{where}: method {m!r} needs data_size_ratio (map a column to it)")
    rec.setdefault("condition", _condition_id(rec))


def map_rows(
    header: list[str], rows: Any, cmap: ColumnMap, where: str
) -> tuple[list[dict[str, Any]], int]:
    """Typed, checked records of an export's rows, and the number of non-trial rows.

    Raises
    ------
    InputError
        Naming the line and field: a mapped column that the header lacks, a required
        field with no column, a value of the wrong type or out of the schema's range.
    """
    from jsonschema import Draft202012Validator

    schema = _schema()
    props = schema["properties"]
    names = set(header)
    dup = sorted({h for h in header if h and header.count(h) > 1})
    if dup:
        raise InputError(f"{where}: line 1: duplicated column(s): {', '.join(dup)}")
    for f, col in cmap.columns.items():
        if col not in names:
            raise InputError(f"{where}: line 1: no column {col!r} (mapped to {f!r})")
    for col in cmap.where:
        if col not in names:
            raise InputError(f"{where}: line 1: no column {col!r} (in 'where')")
    source = {
        f: cmap.columns.get(f, f if f in names else None) for f in FIELDS if f not in cmap.constants
    }
    missing = [f for f in REQUIRED if f not in cmap.constants and source.get(f) is None]
    if missing:
        raise InputError(
            f"{where}: line 1: no column for {', '.join(missing)} (map it with --columns)"
        )
    present = [f for f in FIELDS if f in cmap.constants or source.get(f) is not None]
    properties: dict[str, Any] = {f: props[f] for f in (*FIELDS, "quantizer")}
    properties["pair_order"] = {"enum": [*props["pair_order"]["enum"], None]}
    sub = {"type": "object", "properties": properties, "required": list(REQUIRED)}
    check = Draft202012Validator(sub)
    out: list[dict[str, Any]] = []
    skipped = 0
    counters: dict[tuple[Any, ...], int] = {}
    for lineno, row in rows:
        if any(row.get(c, "").strip() != v for c, v in cmap.where.items()):
            skipped += 1
            continue
        at = f"{where}: line {lineno}"
        raw = {}
        for f in present:
            text = cmap.constants[f] if f in cmap.constants else (row.get(source[f]) or "")
            raw[f] = _lookup(cmap.values.get(f), text.strip())
        if raw.get("texture", "") == "" and raw.get("method", "") == "":
            skipped += 1
            continue
        rec: dict[str, Any] = {}
        for f, text in raw.items():
            if text == "" and f in _DEFAULTED:
                continue  # an empty cell takes the field's default, as a missing column does
            try:
                rec[f] = _typed(f, text, props[f])
            except ValueError as exc:
                raise InputError(f"{at}: {f}: {exc}") from None
        _fill(rec, at)
        errs = sorted(check.iter_errors(rec), key=lambda e: list(e.path))
        if errs:
            e = errs[0]
            name = ".".join(map(str, e.path)) or "row"
            raise InputError(f"{at}: {name}: {e.message}")
        if "trial" not in rec:
            key = (rec["study"], rec["subject"], rec["session"])
            counters[key] = counters.get(key, 0) + 1
            rec["trial"] = counters[key]
        out.append(rec)
    return out, skipped


def _read_export(
    path: Path, cmap: ColumnMap, *, follow_symlinks: bool = False
) -> tuple[list[dict[str, Any]], int, str, int]:
    # a file inside the data folder is read as every data file is (issue 10): not through a
    # symbolic link, a regular file only, bounded; the one file named itself may be a link
    raw = read_bounded(path, MAX_EXPORT_BYTES, follow_symlinks=follow_symlinks)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})") from None
    delim = "\t" if path.suffix.lower() == ".tsv" else ","
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delim)
    try:
        header = next(reader, None)
        if header is None:
            raise InputError("empty file (no header row)")
        header = [h.strip() for h in header]

        def rows() -> Any:
            for fields in reader:
                if not any(f.strip() for f in fields):
                    continue
                yield reader.line_num, dict(zip(header, fields, strict=False))

        recs, skipped = map_rows(header, rows(), cmap, path.name)
    except csv.Error as exc:
        raise InputError(f"line {reader.line_num}: not valid CSV ({exc})") from None
    return recs, skipped, hashlib.sha256(raw).hexdigest(), reader.line_num - 1


def _export_files(root: Path) -> list[Path]:
    if not root.exists():
        raise InputError("no such file or directory", path=root)
    if root.is_file():
        return [root]
    files = sorted(  # links and FIFOs too, so that they are named and left out (_read_export)
        p
        for p in root.rglob("*")
        if (p.is_symlink() or not p.is_dir()) and p.suffix.lower() in (".csv", ".tsv")
    )
    if len(files) > MAX_EXPORT_FILES:
        raise InputError(f"{len(files)} files, over the limit of {MAX_EXPORT_FILES}", path=root)
    if not files:
        raise InputError("no .csv or .tsv file to import", path=root)
    return files


#: How a CSV table of ``vibrotex analyze`` begins (:func:`analysis.tables.render_csv`), and
#: the longest provenance line read to recognise one.
_OWN_OUTPUT = b"# provenance: "
_OWN_LINE_MAX = 1 << 20


def _own_output(path: Path) -> bool:
    """True for a regular file (not a link) that ``vibrotex analyze`` wrote: its first line
    is the provenance comment naming the tool. Such a file in an export folder (a table
    written beside the exports) is not someone's ratings."""
    import json

    try:
        if path.is_symlink() or not path.is_file():
            return False
        with open(path, "rb") as fh:
            if fh.read(len(_OWN_OUTPUT)) != _OWN_OUTPUT:
                return False
            rest = fh.readline(_OWN_LINE_MAX)  # the whole line: "tool" sorts late in it
        doc = json.loads(rest)
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and doc.get("tool") == "vibrotex analyze"


def load_export(
    root: str | Path,
    cmap: ColumnMap,
    *,
    overrides: dict[str, Any] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    exclude: Sequence[str] = (),
) -> Any:
    """Load exported ratings (a file or a folder of ``.csv``/``.tsv``) as a :class:`Dataset`.

    A bad file is reported by name with the reason and left out, as
    :func:`analysis.load.load_dataset` does; settings are the defaults and ``overrides``;
    the participants of ``exclude`` are left out (an id no row has is an error).
    """
    from analysis.checks import check_excluded
    from analysis.load import Dataset, Problem, SessionFile, condition_catalogue, resolve_settings

    root = Path(root)
    problems: list[Problem] = []
    frames, sessions = [], []
    seen: dict[tuple[str, str, int], str] = {}
    left_out: set[str] = set()
    excl_practice = excl_skipped = 0
    files = _export_files(root)
    for i, path in enumerate(files, start=1):
        if path != root and _own_output(path):
            problems.append(Problem(str(path), "an output of vibrotex analyze; skipped", "warning"))
            if progress:
                progress(i, len(files), path.name)
            continue
        try:
            recs, non_trials, digest, rows = _read_export(path, cmap, follow_symlinks=path == root)
        except VibrotexError as exc:
            problems.append(Problem(str(path), exc.message))
            continue
        except OSError as exc:
            problems.append(Problem(str(path), f"cannot read ({exc.strerror})"))
            continue
        finally:
            if progress:
                progress(i, len(files), path.name)
        if non_trials:
            problems.append(Problem(str(path), f"{non_trials} non-trial row(s) skipped", "warning"))
        groups: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
        for r in recs:
            groups.setdefault((r["study"], r["subject"], r["session"]), []).append(r)
        for key, group in groups.items():
            if key[1] in exclude:
                left_out.add(key[1])
                problems.append(Problem(str(path), f"{key[1]} left out (--exclude)", "warning"))
                continue
            if key in seen:
                problems.append(
                    Problem(
                        str(path),
                        f"study {key[0]!r}, subject {key[1]!r}, session {key[2]} is also in "
                        f"{seen[key]}; these rows are left out",
                    )
                )
                continue
            seen[key] = path.name
            df, n_practice, n_skipped = _session_frame(group, path.name)
            excl_practice += n_practice
            excl_skipped += n_skipped
            frames.append(df)
            sessions.append(
                SessionFile(
                    str(path),
                    key[0],
                    key[1],
                    key[2],
                    rows,
                    int(df["rated"].sum()),
                    digest,
                    None,
                    None,
                )
            )
    check_excluded(exclude, left_out)
    if not frames:
        why = f"; first problem: {problems[0]}" if problems else ""
        raise InputError(f"no usable ratings in {root}{why}")
    conditions, trials = condition_catalogue(frames, problems)
    settings = resolve_settings([], overrides, problems)
    return Dataset(
        str(root),
        trials,
        conditions,
        tuple(sessions),
        tuple(problems),
        settings,
        excl_practice,
        excl_skipped,
        excluded_subjects=tuple(sorted(left_out)),
    )


def _session_frame(records: list[dict[str, Any]], name: str) -> tuple[Any, int, int]:
    """One imported session as the frame :func:`analysis.load.condition_catalogue` takes
    (practice trials dropped, ``rated`` marking the rated ones) and the practice and
    unrated counts."""
    import pandas as pd

    from analysis.load import _KEEP

    df = pd.DataFrame.from_records(records, columns=[*_KEEP, "is_practice", "status"])
    practice = df["is_practice"].astype(bool)
    unrated = (df["status"] != "completed") | df["rating"].isna()
    df = df.loc[~practice, [*_KEEP, "status"]].copy()
    df["rated"] = ~unrated[~practice]
    df["file"] = name
    return df, int(practice.sum()), int((~practice & unrated).sum())
