"""The checks behind :func:`~experiment.protocol.model.check_protocol`.

A protocol is checked in two passes, and every problem is collected as a
:class:`~experiment.protocol.model.Problem` (``FILE:LINE:COL: message``):

1. :func:`schema_problems`: the JSON Schema (``data_schema/protocol.schema.json``), each
   violation mapped back to its YAML mark and worded for a person ("did you mean" for
   misspelled keys and choices, a hint for exponents that YAML 1.1 reads as text);
2. :func:`semantic_problems`: what a schema cannot say, in named steps: texture files that
   exist and load as height profiles, condition textures and threshold curves that exist,
   a physically sensible display, finite numbers, an unambiguous rating scale, and a design
   that fits :data:`~experiment.protocol.model.MAX_TRIALS` and can honour ``no_repeat``.

:func:`apply_defaults` fills in the schema's defaults between the two passes.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import re
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from experiment import schemas
from experiment.fileio import quote_start
from experiment.protocol.keys import rating_key_problem
from experiment.protocol.model import (
    MAX_TRIALS,
    Condition,
    Problem,
    curve_names,
    expand_conditions,
    format_number,
)
from experiment.protocol.sandbox import confine, outside_message, url_problem, wav_trajectory
from experiment.protocol.yamlload import Loaded, Mark

__all__ = [
    "apply_defaults",
    "document_problems",
    "schema_problems",
    "semantic_problems",
]


# --------------------------------------------------------------------------- wording


def _dotted(path: tuple[Any, ...]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _short(value: Any) -> str:
    """A value of the protocol as quoted in a message: its first characters only (a file
    that is not a protocol, ``/etc/shadow`` say, is not echoed back)."""
    if isinstance(value, str):
        return quote_start(value, _QUOTE)
    text = json.dumps(value, default=repr)
    return text if len(text) <= _QUOTE else text[: _QUOTE - 3] + "..."


#: Most characters of a value from the file that a message quotes.
_QUOTE = 20


def _suggest(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


_JSON_TYPES = {
    dict: "a mapping",
    list: "a list",
    str: "a string",
    bool: "a boolean",
    int: "an integer",
    float: "a number",
    type(None): "null",
}


def _kind(value: Any) -> str:
    return _JSON_TYPES.get(type(value), type(value).__name__)


_EXPONENT_RE = re.compile(r"([-+]?)([0-9]+)(?:\.([0-9]*))?[eE]([-+]?)([0-9]+)")


def _exponent_hint(text: str) -> str:
    """Hint for a number in exponent form that YAML 1.1 (PyYAML) reads as text.

    YAML 1.1 floats need a dot and a signed exponent: ``1e-3`` and ``1.0e9`` are strings,
    ``1.0e-3`` and ``1.0e+9`` are numbers.
    """
    m = _EXPONENT_RE.fullmatch(text.strip())
    if not m:
        return ""
    fixed = f"{m[1]}{m[2]}.{m[3] or '0'}e{m[4] or '+'}{m[5]}"
    return f" (YAML reads an exponent without a dot and a sign as text; write {fixed})"


def _at(doc: Loaded, path: tuple[Any, ...], msg: str, *, key: bool = False) -> Problem:
    """A problem at the YAML node (or, with ``key``, the mapping key) of ``path``."""
    return Problem(doc.source, doc.mark(path, key=key), msg)


# --------------------------------------------------------------------------- schema


def document_problems(doc: Loaded) -> list[Problem]:
    """The one problem of a document that is not a mapping (nothing else can be checked)."""
    if isinstance(doc.data, dict):
        return []
    return [
        Problem(doc.source, Mark(1, 1), f"a protocol must be a YAML mapping, got {_kind(doc.data)}")
    ]


def _unique_key(value: Any) -> tuple[str, Any]:
    """What ``uniqueItems`` compares: numbers by value (16 = 16.0, 0 = -0.0; never a
    boolean), anything else by its JSON text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return ("number", value)
    return ("json", json.dumps(value, sort_keys=True))


def _schema_message(err: Any, where: str) -> str:
    """One line for a schema violation that is reported at the instance's own mark."""
    v = err.validator
    inst = err.instance
    if v == "enum":
        choices = [c for c in err.validator_value if isinstance(c, str)]
        hint = _suggest(inst, choices) if isinstance(inst, str) else ""
        allowed = ", ".join(str(c) for c in err.validator_value)
        return f"{where}: {_short(inst)} is not one of: {allowed}{hint}"
    if v == "const":
        return f"{where}: must be {err.validator_value!r}, got {_short(inst)}"
    if v == "type":
        want = err.validator_value
        wants = want if isinstance(want, list) else [want]
        msg = f"{where}: expected {' or '.join(wants)}, got {_kind(inst)} {_short(inst)}"
        if "number" in wants and isinstance(inst, str):
            msg += _exponent_hint(inst)
        return msg
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        word = {
            "minimum": ">=",
            "maximum": "<=",
            "exclusiveMinimum": ">",
            "exclusiveMaximum": "<",
        }[v]
        return f"{where}: {_short(inst)} must be {word} {err.validator_value}"
    if v in ("minItems", "maxItems"):
        word = "at least" if v == "minItems" else "at most"
        return f"{where}: needs {word} {err.validator_value} item(s), has {len(inst)}"
    if v == "uniqueItems":
        # equal as JSON Schema compares them: 16 and 16.0, 0 and -0.0 are one number
        seen: Counter[tuple[str, Any]] = Counter(_unique_key(i) for i in inst)
        dup = [json.dumps(i) for i in inst if seen.pop(_unique_key(i), 0) > 1]
        return f"{where}: repeated value(s) {', '.join(dup)}"
    if v == "pattern":
        return f"{where}: {_short(inst)} does not match {err.validator_value}"
    if v == "minProperties":
        return f"{where}: needs at least {err.validator_value} entry"
    return f"{where}: {err.message}"


def number_problems(doc: Loaded, schema: str = "protocol") -> list[Problem]:
    """Numbers the schema lets through but nothing can use: ``.nan`` and ``.inf`` anywhere
    (NaN passes every minimum and maximum; the input audit found it in a dozen fields, some
    failing only mid-session), and ``4.0`` where the schema asks for an integer (JSON
    Schema takes 1.0 for 1, and the codec then failed with a traceback)."""
    root = schemas.load_schema(schema)
    out: list[Problem] = []

    def walk(value: Any, node: Any, path: tuple[Any, ...]) -> None:
        node = _resolve(node, root) if isinstance(node, dict) else {}
        if isinstance(value, bool):
            return
        if isinstance(value, float):
            if not math.isfinite(value):
                out.append(_at(doc, path, f"{_dotted(path)}: {FINITE} {value}"))
            elif _integer_only(node) and value.is_integer():
                out.append(_at(doc, path, f"{_dotted(path)}: {INTEGER} {int(value)}"))
        elif isinstance(value, dict):
            props = node.get("properties", {}) if isinstance(node, dict) else {}
            for key, sub in value.items():
                walk(sub, props.get(key, {}), (*path, key))
        elif isinstance(value, list):
            items = node.get("items", {}) if isinstance(node, dict) else {}
            for i, sub in enumerate(value):
                walk(sub, items if isinstance(items, dict) else {}, (*path, i))

    walk(doc.data, root, ())
    return out


#: The words of a non-finite or non-integer number's problem (:func:`without_repeats` drops
#: the other problems at its place).
FINITE = "must be a finite number, got"
INTEGER = "must be an integer: write"


def _number_problem(p: Problem) -> bool:
    return FINITE in p.message or INTEGER in p.message


def _integer_only(node: dict[str, Any]) -> bool:
    kind = node.get("type")
    kinds = kind if isinstance(kind, list) else [kind]
    return "integer" in kinds and "number" not in kinds


def without_repeats(problems: list[Problem]) -> list[Problem]:
    """Sorted, and where a number is not finite or not an integer, that problem alone at its
    place (a schema's range check and a semantic check of the same NaN said it again)."""
    marks = {p.mark for p in problems if _number_problem(p)}
    return sorted({p for p in problems if p.mark not in marks or _number_problem(p)})


def schema_problems(doc: Loaded, schema: str = "protocol") -> list[Problem]:
    """Every violation of the protocol schema (``data_schema/<schema>.schema.json``), worded
    and placed at its YAML mark, and the numbers it lets through (:func:`number_problems`)."""
    out: list[Problem] = number_problems(doc, schema)
    if schemas.is_valid(doc.data, schema):  # the usual case, without importing jsonschema
        return out
    for err in schemas.validator(schema).iter_errors(doc.data):
        path = tuple(err.absolute_path)
        where = _dotted(path)
        inst = err.instance
        if err.validator == "additionalProperties" and isinstance(inst, dict):
            known = list(err.schema.get("properties", {}))
            for key in inst:
                if key in known:
                    continue
                section = f" in {where}" if path else ""
                msg = f"unknown key {_short(key)}{section}{_suggest(key, known)}"
                out.append(_at(doc, (*path, key), msg, key=True))
            continue
        if err.validator == "required":
            missing = err.message.split("'")[1] if "'" in err.message else err.message
            msg = (
                f"{where}: missing required key {missing!r}"
                if path
                else f"missing required section {missing!r}"
            )
            out.append(_at(doc, path, msg))
            continue
        out.append(_at(doc, path, _schema_message(err, where)))
    return out


# --------------------------------------------------------------------------- defaults


def _resolve(schema: dict[str, Any], root: dict[str, Any]) -> dict[str, Any]:
    ref = schema.get("$ref")
    if ref and ref.startswith("#/"):
        node: Any = root
        for part in ref[2:].split("/"):
            node = node[part]
        return _resolve(node, root)
    return schema


def apply_defaults(value: Any, schema: dict[str, Any], root: dict[str, Any]) -> Any:
    """Fill in the schema's ``default`` of every absent property, recursively (in place)."""
    schema = _resolve(schema, root)
    if isinstance(value, dict) and "properties" in schema:
        for key, sub in schema["properties"].items():
            sub_r = _resolve(sub, root)
            if key not in value and "default" in sub_r:
                value[key] = copy.deepcopy(sub_r["default"])
            if key in value:
                value[key] = apply_defaults(value[key], sub_r, root)
    elif isinstance(value, list) and isinstance(schema.get("items"), dict):
        return [apply_defaults(v, schema["items"], root) for v in value]
    return value


# --------------------------------------------------------------------------- semantics


def semantic_problems(
    doc: Loaded, data: dict[str, Any], base: Path, roots: tuple[Path, ...] = ()
) -> list[Problem]:
    """What the schema cannot check, on the document with defaults applied.

    Files are looked at only inside ``base`` (the protocol's folder) and ``roots``
    (:mod:`experiment.protocol.sandbox`). The design is checked only when everything else
    is sound, since it expands the conditions; a malformed structure raises here (the
    caller reports the schema's view).
    """
    out = [
        *_texture_problems(doc, data, base, roots),
        *_condition_problems(doc, data, base, roots),
        *_display_problems(doc, data, base, roots),
        *_rating_problems(doc, data),
    ]
    if not out:
        out = _design_problems(doc, data, base)
    return out


def _synthetic_names() -> tuple[str, ...]:
    from experiment.codec.textures import SYNTHETIC_NAMES

    return tuple(SYNTHETIC_NAMES)


def _texture_file_problem(path: Path, dx_um: float | None) -> str | None:
    """Load a texture file once; the loader's one-line message if it is unusable."""
    from experiment.codec import textures as tx
    from experiment.errors import VibrotexError

    try:
        tex = tx.load(path, dx_um=dx_um)
    except VibrotexError as exc:
        return getattr(exc, "message", str(exc))
    if tex.kind != "profile":
        return "a time signal; vibrotex protocols need height profiles (x_um,height_um)"
    import numpy as np

    peak = float(np.max(np.abs(tex.values))) if tex.n else 0.0
    if peak > MAX_HEIGHT_UM:
        # no surface profile; its spectra and the simulated participant's energies overflow
        return (
            f"heights reach {peak:.3g} um, more than the {MAX_HEIGHT_UM:g} um (a metre) of "
            "any surface profile: is the column in micrometres?"
        )
    return None


#: The largest height a protocol's texture file may hold (um).
MAX_HEIGHT_UM = 1e6


def _texture_problems(
    doc: Loaded, data: dict[str, Any], base: Path, roots: tuple[Path, ...]
) -> list[Problem]:
    """Unique ids; exactly one of file or synthetic; files that exist and load; known names."""
    out: list[Problem] = []
    seen: dict[str, int] = {}
    synth = _synthetic_names()
    for i, t in enumerate(data["textures"]):
        p = ("textures", i)
        if t["id"] in seen:
            out.append(
                _at(
                    doc,
                    (*p, "id"),
                    f"textures[{i}].id: duplicate texture id {t['id']!r} "
                    f"(also textures[{seen[t['id']]}])",
                )
            )
        seen.setdefault(t["id"], i)
        has_file, has_syn = "file" in t, "synthetic" in t
        if has_file == has_syn:
            out.append(_at(doc, p, f"textures[{i}]: give exactly one of 'file' or 'synthetic'"))
        elif has_file:
            out += _texture_file_problems(doc, i, t, base, roots)
        elif t["synthetic"] not in synth:
            out.append(
                _at(
                    doc,
                    (*p, "synthetic"),
                    f"textures[{i}].synthetic: unknown synthetic texture {t['synthetic']!r} "
                    f"(known: {', '.join(synth)}){_suggest(t['synthetic'], list(synth))}",
                )
            )
        if has_syn and not has_file and "dx_um" in t:
            out.append(
                _at(
                    doc,
                    (*p, "dx_um"),
                    f"textures[{i}].dx_um: 'dx_um' applies to texture files only",
                    key=True,
                )
            )
    return out


def _texture_file_problems(
    doc: Loaded, i: int, t: dict[str, Any], base: Path, roots: tuple[Path, ...]
) -> list[Problem]:
    """Texture ``i`` names a file: inside the sandbox, existing, loading as a height profile,
    and without a seed."""
    out: list[Problem] = []
    p = ("textures", i)
    fp, inside = confine(t["file"], base, roots)
    if not inside:
        msg = f"textures[{i}].file: {outside_message(t['file'], base)}"
        out.append(_at(doc, (*p, "file"), msg))
    elif not fp.is_file():
        what = "not a regular file" if fp.exists() or fp.is_symlink() else "no such file"
        msg = f"textures[{i}].file: {what} {t['file']!r} (in {fp.parent})"
        out.append(_at(doc, (*p, "file"), msg))
    else:
        problem = _texture_file_problem(fp, t.get("dx_um"))
        if problem:
            out.append(_at(doc, (*p, "file"), f"textures[{i}].file: {problem}"))
    if "seed" in doc.data["textures"][i]:
        msg = f"textures[{i}].seed: 'seed' applies to synthetic textures only"
        out.append(_at(doc, (*p, "seed"), msg, key=True))
    return out


def _condition_problems(
    doc: Loaded, data: dict[str, Any], base: Path, roots: tuple[Path, ...]
) -> list[Problem]:
    """Conditions name existing textures and usable threshold curves, and midtread levels
    the quantizer takes."""
    out: list[Problem] = []
    tex_ids = list(dict.fromkeys(t["id"] for t in data["textures"]))
    for method, entry in data["conditions"].items():
        p = ("conditions", method)
        for j, tid in enumerate(entry.get("textures", [])):
            if tid not in tex_ids:
                out.append(
                    _at(
                        doc,
                        (*p, "textures", j),
                        f"conditions.{method}.textures[{j}]: no texture {tid!r}"
                        f"{_suggest(tid, tex_ids)}",
                    )
                )
        if "curve" in entry:
            out += _curve_problem(doc, (*p, "curve"), entry["curve"], base, roots)
        quantizer = entry.get("quantizer", data["codec"]["quantizer"])
        if method.endswith("linear") and quantizer == "midtread":
            for j, lv in enumerate(entry.get("levels", [])):
                if isinstance(lv, int | float) and lv < 3:  # one level aligns the grid on 0
                    msg = f"conditions.{method}.levels[{j}]: the midtread quantizer needs L >= 3"
                    out.append(_at(doc, (*p, "levels", j), msg))
    if any(m.startswith("threshold") and "curve" not in e for m, e in data["conditions"].items()):
        out += _curve_problem(doc, ("codec", "curve"), data["codec"]["curve"], base, roots)
    return out


def _curve_problem(
    doc: Loaded, path: tuple[Any, ...], curve: str, base: Path, roots: tuple[Path, ...]
) -> list[Problem]:
    """A threshold curve is a known name or a curve file (inside the sandbox) that loads."""
    names = curve_names()
    if names is not None and curve in names:
        return []
    fp, inside = confine(curve, base, roots)
    if not inside:
        return [_at(doc, path, f"{_dotted(path)}: {outside_message(curve, base)}")]
    if fp.is_file():
        from experiment.codec.threshold import load_curve
        from experiment.errors import VibrotexError

        try:
            load_curve(fp)
        except VibrotexError as exc:
            msg = getattr(exc, "message", str(exc))
            return [_at(doc, path, f"{_dotted(path)}: {curve}: {msg}")]
        return []
    known = f" (known curves: {', '.join(names)})" if names else ""
    hint = _suggest(curve, list(names)) if names else ""
    return [
        _at(
            doc,
            path,
            f"{_dotted(path)}: {curve!r} is neither a known curve nor a file{known}{hint}",
        )
    ]


def _display_problems(
    doc: Loaded, data: dict[str, Any], base: Path, roots: tuple[Path, ...]
) -> list[Problem]:
    """A device a protocol may name (:func:`~experiment.protocol.sandbox.url_problem`) and a
    physically sensible display: finite values, v_min < v_max, v inside the range."""
    out: list[Problem] = []
    disp = data["display"]
    problem = url_problem(str(disp["url"]))
    if problem:
        out.append(_at(doc, ("display", "url"), f"display.url: {problem}"))
    elif (traj := wav_trajectory(str(disp["url"]))) is not None:
        if not confine(traj, base, roots)[1]:
            msg = f"display.url: trajectory {outside_message(traj, base)}"
            out.append(_at(doc, ("display", "url"), msg))
    vr = disp["velocity_range_mm_s"]
    if vr is not None:
        lo, hi = (float(vr[0]), float(vr[1]))
        lo_s, hi_s = format_number(lo), format_number(hi)
        if not lo < hi:
            out.append(
                _at(
                    doc,
                    ("display", "velocity_range_mm_s"),
                    f"display.velocity_range_mm_s: v_min {lo_s} must be below v_max {hi_s}",
                )
            )
        elif not lo <= float(disp["velocity_mm_s"]) <= hi:
            out.append(
                _at(
                    doc,
                    ("display", "velocity_mm_s"),
                    f"display.velocity_mm_s: {format_number(disp['velocity_mm_s'])} mm/s is "
                    f"outside velocity_range_mm_s [{lo_s}, {hi_s}]",
                )
            )
    return out


def _instructions_problem(text: str) -> str | None:
    """Why ``rating.instructions`` cannot be shown (a field other than ``{scale}`` or
    ``{speed}``, a format spec, an unpaired brace), or None."""
    import string

    from experiment.protocol.keys import INSTRUCTION_FIELDS

    try:
        fields = [f for _, f, spec, conv in string.Formatter().parse(text) if f is not None]
        specs = [(spec, conv) for _, f, spec, conv in string.Formatter().parse(text) if f]
    except ValueError as exc:  # "Single '}' encountered", "unmatched '{'"
        return f"{exc} (write {{{{ and }}}} for a literal brace)"
    for name in fields:
        if name not in INSTRUCTION_FIELDS:
            shown = f"{{{name}}}" if name else "{}"
            known = " and ".join(f"{{{f}}}" for f in INSTRUCTION_FIELDS)
            return f"unknown field {shown}: only {known} are filled in (write {{{{ for a brace)"
    if any(spec or conv for spec, conv in specs):
        return "a field takes no format (write {scale} or {speed})"
    return None


def _rating_problems(doc: Loaded, data: dict[str, Any]) -> list[Problem]:
    """No two rating points share a value, a key or a label (the first clash of each),
    every key is one a participant can press (:func:`experiment.protocol.keys.rating_key_problem`),
    and the instructions name only the fields that are filled in."""
    out: list[Problem] = []
    text = data["rating"].get("instructions")
    if isinstance(text, str):
        why = _instructions_problem(text)
        if why:
            out.append(_at(doc, ("rating", "instructions"), f"rating.instructions: {why}"))
    points = data["rating"]["points"]
    for j, pt in enumerate(points):
        why = rating_key_problem(str(pt["key"]))
        if why:
            out.append(_at(doc, ("rating", "points", j, "key"), f"rating.points[{j}].key: {why}"))
    for what in ("value", "key", "label"):
        counts = Counter(str(pt[what]) for pt in points)
        for j, pt in enumerate(points):
            if counts[str(pt[what])] > 1:
                out.append(
                    _at(
                        doc,
                        ("rating", "points", j, what),
                        f"rating.points[{j}].{what}: {pt[what]!r} is used by more than one point",
                    )
                )
                break
    return out


def _design_problems(doc: Loaded, data: dict[str, Any], base: Path) -> list[Problem]:
    """The session fits MAX_TRIALS, compresses something, and can honour ``no_repeat``."""
    out: list[Problem] = []
    conds = expand_conditions(data, base)
    n = sum(c.count for c in conds) + int(data["design"]["practice_trials"])
    if n > MAX_TRIALS:
        msg = f"design.repetitions: {n} trials per session (more than {MAX_TRIALS})"
        out.append(_at(doc, ("design", "repetitions"), msg))
    if not any(not c.is_control for c in conds):
        msg = "conditions: no compressed condition applies to any texture"
        out.append(_at(doc, ("conditions",), msg))
    if data["design"].get("practice_anchors"):
        if int(data["design"]["practice_trials"]) < 2:
            msg = "design.practice_anchors: needs practice_trials >= 2 (the two ends of the scale)"
            out.append(_at(doc, ("design", "practice_anchors"), msg))
        elif not any(c.is_control and c.count > 0 for c in conds):
            msg = "design.practice_anchors: needs a control pair (controls.per_texture >= 1)"
            out.append(_at(doc, ("design", "practice_anchors"), msg))
    if data["design"]["no_repeat"] and not out:
        out += _no_repeat_problems(doc, _block_contents(data, conds))
    return out


def _block_contents(data: dict[str, Any], conditions: list[Condition]) -> list[Counter[str]]:
    """Condition counts of each block, as :mod:`experiment.session.schedule` builds them."""
    mode = data["design"]["blocks"]
    if mode == "texture":
        blocks: dict[str, Counter[str]] = {}
        for c in conditions:
            blocks.setdefault(c.texture, Counter())[c.id] += c.count
        return list(blocks.values())
    if mode == "repetition":
        n_blocks = int(data["design"]["repetitions"])
        out: list[Counter[str]] = [Counter() for _ in range(n_blocks)]
        for c in conditions:
            for i in range(c.count):
                out[i * n_blocks // c.count][c.id] += 1
        return out
    total: Counter[str] = Counter()
    for c in conditions:
        total[c.id] += c.count
    return [total]


def _no_repeat_problems(doc: Loaded, blocks: Iterable[Counter[str]]) -> list[Problem]:
    """The first block in which one condition fills more than every other trial.

    No two neighbours can share a condition only if its count is at most ceil(n / 2).
    """
    for b, counter in enumerate(blocks, start=1):
        total = sum(counter.values())
        cid, most = counter.most_common(1)[0]
        if most > (total + 1) // 2:
            msg = (
                f"design.no_repeat: impossible in block {b}: {cid} occurs {most} times "
                f"in {total} trials"
            )
            return [_at(doc, ("design", "no_repeat"), msg)]
    return []
