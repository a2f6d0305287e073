"""JSON Schemas from ``data_schema/``: the one definition of every file format.

The schemas live as plain ``*.schema.json`` files (draft 2020-12) at the top of the
repository; code validates against them at run time instead of restating them.

Two validators read the same schema:

* :func:`is_valid` answers "valid?" quickly, without importing :mod:`jsonschema`: it walks
  the schema's keywords over the document (:func:`fast_valid`). It is *conservative*: it
  says True only when every keyword it meets is one it knows and holds; an unknown keyword,
  a remote ``$ref`` or a value outside JSON's types makes it say False ("not sure").
* :func:`errors` and :func:`validate` report problems with :mod:`jsonschema`'s
  :class:`~jsonschema.Draft202012Validator`, which is imported only when :func:`is_valid`
  did not say True: the messages come from the reference implementation, and a valid
  document (the usual case: every shipped protocol, every session a run wrote) never pays
  for importing it. The tests check on random documents that :func:`is_valid` never
  accepts what jsonschema rejects.

``format`` is an annotation here, as in the validator (no format checker is passed to it).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from experiment.errors import InputError
from experiment.resources import schema_dir

if TYPE_CHECKING:  # pragma: no cover
    from jsonschema import Draft202012Validator

__all__ = [
    "SCHEMA_DIR",
    "load_schema",
    "validator",
    "is_valid",
    "fast_valid",
    "json_is_type",
    "json_equal",
    "errors",
    "validate",
]

#: Directory that holds the schemas (top-level ``data_schema/``, shipped in the wheel).
SCHEMA_DIR = schema_dir()


@cache
def load_schema(name: str) -> dict[str, Any]:
    """Return the parsed schema ``data_schema/<name>.schema.json``."""
    path = SCHEMA_DIR / f"{name}.schema.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:  # pragma: no cover - packaging error
        raise InputError(f"schema {name!r} not found in {SCHEMA_DIR}") from exc


@cache
def validator(name: str) -> Draft202012Validator:
    """Return a cached validator for schema ``name`` (imports :mod:`jsonschema`)."""
    from jsonschema import Draft202012Validator

    schema = load_schema(name)
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


# --------------------------------------------------------------------------- fast check

#: Keywords that never make a document invalid (annotations, and ``format`` without a
#: format checker); ``x-...`` extension keys are skipped as well.
_ANNOTATIONS = frozenset(
    {
        "$schema",
        "$id",
        "$comment",
        "$defs",
        "definitions",
        "title",
        "description",
        "default",
        "examples",
        "deprecated",
        "readOnly",
        "writeOnly",
        "format",
        "contentMediaType",
        "contentEncoding",
    }
)


class _Unsure(Exception):
    """The fast check met something it does not decide; jsonschema must."""


def json_is_type(value: Any, kind: str) -> bool:
    """JSON Schema's type of a Python value (draft 2020-12: 1.0 is an integer, a bool is not
    a number); a kind it does not know is "not sure" (:class:`_Unsure`)."""
    if kind == "null":
        return value is None
    if kind == "boolean":
        return isinstance(value, bool)
    if kind == "string":
        return isinstance(value, str)
    if kind == "object":
        return isinstance(value, dict)
    if kind == "array":
        return isinstance(value, list)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if kind == "number":
        return True
    if kind == "integer":
        return isinstance(value, int) or value.is_integer()
    raise _Unsure(kind)


def json_equal(a: Any, b: Any) -> bool:
    """JSON equality (as jsonschema's): ``true`` is not ``1``, ``1`` is ``1.0``."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, dict) or isinstance(b, dict):
        return (
            isinstance(a, dict)
            and isinstance(b, dict)
            and a.keys() == b.keys()
            and all(json_equal(a[k], b[k]) for k in a)
        )
    if isinstance(a, list | tuple) or isinstance(b, list | tuple):
        return (
            isinstance(a, list | tuple)
            and isinstance(b, list | tuple)
            and len(a) == len(b)
            and all(json_equal(x, y) for x, y in zip(a, b, strict=True))
        )
    return bool(a == b)


def _resolve(ref: str, root: Mapping[str, Any]) -> Any:
    if not ref.startswith("#"):
        raise _Unsure(ref)
    node: Any = root
    for part in ref[1:].split("/")[1:]:
        part = part.replace("~1", "/").replace("~0", "~")
        if not isinstance(node, Mapping) or part not in node:
            raise _Unsure(ref)
        node = node[part]
    return node


@cache
def _pattern(text: str) -> re.Pattern[str]:
    return re.compile(text)


def _number_ok(value: float, schema: Mapping[str, Any]) -> bool:
    if "minimum" in schema and not value >= schema["minimum"]:
        return False
    if "maximum" in schema and not value <= schema["maximum"]:
        return False
    if "exclusiveMinimum" in schema and not value > schema["exclusiveMinimum"]:
        return False
    if "exclusiveMaximum" in schema and not value < schema["exclusiveMaximum"]:
        return False
    if "multipleOf" in schema:
        raise _Unsure("multipleOf")  # float semantics: leave it to jsonschema
    return True


_NUMBER_KEYS = frozenset({"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"})
_STRING_KEYS = frozenset({"minLength", "maxLength", "pattern"})
_ARRAY_KEYS = frozenset({"items", "minItems", "maxItems", "uniqueItems"})
_OBJECT_KEYS = frozenset(
    {
        "properties",
        "required",
        "additionalProperties",
        "propertyNames",
        "minProperties",
        "maxProperties",
    }
)
_LOGIC_KEYS = frozenset({"$ref", "allOf", "anyOf", "oneOf", "not", "if", "then", "else"})
_KNOWN = (
    _ANNOTATIONS
    | _NUMBER_KEYS
    | _STRING_KEYS
    | _ARRAY_KEYS
    | _OBJECT_KEYS
    | _LOGIC_KEYS
    | {"type", "enum", "const", "multipleOf"}
)


def _valid(value: Any, schema: Any, root: Mapping[str, Any]) -> bool:
    """True if ``value`` is valid against ``schema``; raises :class:`_Unsure` when it cannot
    decide. Every keyword present is checked (draft 2020-12: ``$ref`` applies beside the
    others)."""
    if schema is True:
        return True
    if schema is False:
        return False
    if not isinstance(schema, Mapping):
        raise _Unsure("schema")
    for key in schema:
        if key not in _KNOWN and not key.startswith("x-"):
            raise _Unsure(key)
    if "$ref" in schema and not _valid(value, _resolve(schema["$ref"], root), root):
        return False
    kinds = schema.get("type")
    if kinds is not None:
        kinds = [kinds] if isinstance(kinds, str) else kinds
        if not any(json_is_type(value, k) for k in kinds):
            return False
    if "enum" in schema and not any(json_equal(value, e) for e in schema["enum"]):
        return False
    if "const" in schema and not json_equal(value, schema["const"]):
        return False
    if isinstance(value, bool) or value is None:
        pass
    elif isinstance(value, int | float):
        if not _number_ok(value, schema):
            return False
    elif isinstance(value, str):
        if "minLength" in schema and len(value) < schema["minLength"]:
            return False
        if "maxLength" in schema and len(value) > schema["maxLength"]:
            return False
        if "pattern" in schema and not _pattern(schema["pattern"]).search(value):
            return False
    elif isinstance(value, list):
        if not _array_ok(value, schema, root):
            return False
    elif isinstance(value, dict):
        if not _object_ok(value, schema, root):
            return False
    else:
        raise _Unsure(type(value).__name__)  # not a JSON value (a YAML date, a tuple ...)
    return _logic_ok(value, schema, root)


def _array_ok(value: list[Any], schema: Mapping[str, Any], root: Mapping[str, Any]) -> bool:
    if "minItems" in schema and len(value) < schema["minItems"]:
        return False
    if "maxItems" in schema and len(value) > schema["maxItems"]:
        return False
    items = schema.get("items")
    if items is not None:
        if isinstance(items, list):
            raise _Unsure("items as a list")
        if not all(_valid(v, items, root) for v in value):
            return False
    if schema.get("uniqueItems"):
        for i in range(len(value)):
            if any(json_equal(value[i], value[j]) for j in range(i)):
                return False
    return True


def _object_ok(value: dict[str, Any], schema: Mapping[str, Any], root: Mapping[str, Any]) -> bool:
    if any(not isinstance(k, str) for k in value):
        raise _Unsure("non-string key")
    if any(k not in value for k in schema.get("required", ())):
        return False
    if "minProperties" in schema and len(value) < schema["minProperties"]:
        return False
    if "maxProperties" in schema and len(value) > schema["maxProperties"]:
        return False
    props = schema.get("properties", {})
    for k, v in value.items():
        if k in props:
            if not _valid(v, props[k], root):
                return False
        elif "additionalProperties" in schema:
            if not _valid(v, schema["additionalProperties"], root):
                return False
    names = schema.get("propertyNames")
    return names is None or all(_valid(k, names, root) for k in value)


def _logic_ok(value: Any, schema: Mapping[str, Any], root: Mapping[str, Any]) -> bool:
    if "allOf" in schema and not all(_valid(value, s, root) for s in schema["allOf"]):
        return False
    if "anyOf" in schema and not any(_valid(value, s, root) for s in schema["anyOf"]):
        return False
    if "oneOf" in schema and sum(_valid(value, s, root) for s in schema["oneOf"]) != 1:
        return False
    if "not" in schema and _valid(value, schema["not"], root):
        return False
    if "if" in schema:
        branch = "then" if _valid(value, schema["if"], root) else "else"
        if branch in schema and not _valid(value, schema[branch], root):
            return False
    return True


def fast_valid(instance: Any, schema: Mapping[str, Any]) -> bool:
    """True when ``instance`` is certainly valid against ``schema`` (draft 2020-12 subset);
    False when it is invalid *or* the check cannot decide (see the module docstring)."""
    try:
        return _valid(instance, schema, schema)
    except (_Unsure, RecursionError, re.error, TypeError, ValueError, OverflowError):
        return False


def is_valid(instance: Any, name: str) -> bool:
    """:func:`fast_valid` against schema ``name``: True means valid, False "ask
    :func:`errors`"."""
    return fast_valid(instance, load_schema(name))


def errors(instance: Any, name: str) -> list[str]:
    """Return every validation problem of ``instance`` against schema ``name``.

    Each problem is ``"<json path>: <message>"``; the list is empty when valid. A document
    that :func:`is_valid` accepts costs no import of :mod:`jsonschema`.
    """
    if is_valid(instance, name):
        return []
    out = []
    for err in sorted(validator(name).iter_errors(instance), key=lambda e: list(e.absolute_path)):
        where = "/".join(str(p) for p in err.absolute_path) or "(root)"
        out.append(f"{where}: {err.message}")
    return out


def validate(instance: Any, name: str, *, path: str | Path | None = None) -> None:
    """Raise :class:`InputError` naming the first problem if ``instance`` is invalid."""
    problems = errors(instance, name)
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InputError(f"invalid {name}: {problems[0]}{more}", path=path)
