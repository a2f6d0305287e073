"""Protocols: the YAML description of a study, checked before a participant sits down.

A protocol file (format ``vibrotex-protocol/1``, schema ``data_schema/protocol.schema.json``)
states the study, the display, the textures, the compression conditions of Okamoto and
Yamada (IEEE ToH 6(1):69-80, 2013: linear and log quantization with L levels, truncation
below a detection-threshold curve shifted by b0 dB, and their combinations), the control
pairs, the design (repetitions, blocks, breaks, practice), the presentation, the four-point
rating scale, the study seed and the analysis settings.

:func:`check_protocol` collects *every* problem as ``FILE:LINE:COL: message`` (schema
violations mapped back to YAML marks, "did you mean" for misspelled keys, missing files,
impossible values); :func:`load_protocol` returns a :class:`Protocol` or raises
:class:`~experiment.errors.ProtocolError`. This module holds the data model and the loading;
the checks themselves live in :mod:`experiment.protocol.checks`. A document with
``task: threshold`` is a detection-threshold task instead, checked against its own schema and
loaded as a :class:`~experiment.protocol.threshold.ThresholdProtocol`
(:mod:`experiment.protocol.threshold`).
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from experiment import schemas
from experiment.errors import ProtocolError
from experiment.protocol.yamlload import (
    Loaded,
    Mark,
    YamlError,
    loads_yaml,
    loads_yaml_bytes,
    read_bytes,
)

#: Compression methods in the order conditions are listed (``none`` = control pair).
METHODS = ("linear", "log", "threshold", "threshold+linear", "threshold+log")
#: Largest number of trials a session may have (bounds every allocation downstream).
MAX_TRIALS = 5000
#: Format marker of protocol files.
FORMAT = "vibrotex-protocol/1"

__all__ = [
    "FORMAT",
    "METHODS",
    "Condition",
    "Problem",
    "Protocol",
    "TextureSpec",
    "check_protocol",
    "condition_id",
    "expand_conditions",
    "load_protocol",
    "loads_protocol",
    "protocol_task",
]


# --------------------------------------------------------------------------- data classes


@dataclass(frozen=True, order=True)
class Problem:
    """One problem in a protocol file, printed as ``FILE:LINE:COL: message``."""

    source: str
    mark: Mark
    message: str

    def __str__(self) -> str:
        return f"{self.source}:{self.mark}: {self.message}"


@dataclass(frozen=True)
class TextureSpec:
    """A texture named by the protocol: a file, or a synthetic texture by name and seed."""

    id: str
    file: Path | None = None
    synthetic: str | None = None
    seed: int = 0
    dx_um: float | None = None

    @property
    def source(self) -> str:
        """Human-readable origin: the file path or ``synthetic:NAME:seed=N``."""
        if self.file is not None:
            return str(self.file)
        return f"synthetic:{self.synthetic}:seed={self.seed}"


@dataclass(frozen=True)
class Condition:
    """One stimulus pair type: a texture's reference against one compressed variant.

    A control condition (``method == "none"``) pairs the reference with itself.
    ``count`` is the number of presentations per session; ``codec`` holds the keyword
    arguments of :class:`experiment.codec.pipeline.CodecParams` for the compressed stimulus, and
    ``reference_codec`` those of the reference (method ``none``: band-limited float64).
    """

    id: str
    texture: str
    method: str
    levels: int | None
    shift_db: float | None
    quantizer: str | None
    count: int
    codec: dict[str, Any] = field(hash=False, compare=False)
    reference_codec: dict[str, Any] = field(hash=False, compare=False)

    @property
    def is_control(self) -> bool:
        """True for a control pair (uncompressed with uncompressed)."""
        return self.method == "none"


def format_number(x: float) -> str:
    """``4`` for 4.0, ``2.5`` for 2.5: numbers as they read in ids and messages."""
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def condition_id(texture: str, method: str, levels: int | None, shift_db: float | None) -> str:
    """Stable condition id, e.g. ``wood/linear/L14``, ``wood/threshold/b4``, ``wood/none``.

    Combined methods read ``wood/threshold+log/b4-L14``.
    """
    if method == "none":
        return f"{texture}/none"
    if method in ("linear", "log"):
        return f"{texture}/{method}/L{levels}"
    if method == "threshold":
        return f"{texture}/threshold/b{format_number(shift_db)}"  # type: ignore[arg-type]
    return f"{texture}/{method}/b{format_number(shift_db)}-L{levels}"  # type: ignore[arg-type]


class Sections:
    """Views of a validated protocol document's sections, shared by rating and threshold
    protocols (a mixin over a dataclass with ``data``, the document with defaults)."""

    data: dict[str, Any]

    @property
    def study(self) -> str:
        """Study name."""
        return str(self.data["study"]["name"])

    @property
    def seed(self) -> int:
        """Study seed."""
        return int(self.data["randomisation"]["seed"])

    @property
    def display(self) -> dict[str, Any]:
        """``display`` section (url, refresh rate, contactor, velocities, preflight limits)."""
        return self.data["display"]

    @property
    def design(self) -> dict[str, Any]:
        """``design`` section."""
        return self.data["design"]

    @property
    def presentation(self) -> dict[str, Any]:
        """``presentation`` section."""
        return self.data["presentation"]


@dataclass(frozen=True)
class Protocol(Sections):
    """A validated protocol, with schema defaults applied.

    Attributes
    ----------
    path : Path or None
        The YAML file (None when parsed from a string).
    sha256 : str
        SHA-256 of the file's bytes (provenance for session metadata).
    data : dict
        The whole document with defaults filled in (JSON-able).
    textures : tuple of TextureSpec
    conditions : tuple of Condition
        Controls and compressed conditions, grouped by texture in protocol order.
    roots : tuple of Path
        Where the protocol may read files: its folder and the roots allowed with
        ``--allow-path`` (:mod:`experiment.protocol.sandbox`).
    """

    path: Path | None
    sha256: str
    data: dict[str, Any] = field(hash=False, compare=False)
    textures: tuple[TextureSpec, ...] = ()
    conditions: tuple[Condition, ...] = ()
    roots: tuple[Path, ...] = ()

    # Convenience views of the document -----------------------------------------------
    @property
    def task(self) -> str:
        """``"rating"`` (threshold protocols load as
        :class:`~experiment.protocol.threshold.ThresholdProtocol`)."""
        return str(self.data.get("task", "rating"))

    @property
    def rating_points(self) -> list[dict[str, Any]]:
        """The four rating points, each ``{value, label, key}``, sorted by value."""
        return sorted(self.data["rating"]["points"], key=lambda p: p["value"])

    @property
    def key_map(self) -> dict[str, int]:
        """Response key -> rating value."""
        return {str(p["key"]): int(p["value"]) for p in self.data["rating"]["points"]}

    @property
    def labels(self) -> dict[int, str]:
        """Rating value -> label."""
        return {int(p["value"]): str(p["label"]) for p in self.data["rating"]["points"]}

    @property
    def analysis(self) -> dict[str, Any]:
        """``analysis`` section (alpha, correction, equivalence_margin)."""
        return self.data["analysis"]

    def texture_spec(self, texture_id: str) -> TextureSpec:
        """The :class:`TextureSpec` with this id."""
        for t in self.textures:
            if t.id == texture_id:
                return t
        raise ProtocolError(f"no texture {texture_id!r} in the protocol")

    def condition(self, condition: str) -> Condition:
        """The :class:`Condition` with this id."""
        for c in self.conditions:
            if c.id == condition:
                return c
        raise ProtocolError(f"no condition {condition!r} in the protocol")

    @cached_property
    def _textures_cache(self) -> dict[str, Any]:
        return {}

    def load_texture(self, texture_id: str) -> Any:
        """Load (once) and return the :class:`~experiment.codec.textures.Texture` of an id."""
        cache = self._textures_cache
        if texture_id not in cache:
            cache[texture_id] = _load_texture(self.texture_spec(texture_id))
        return cache[texture_id]

    def n_trials(self) -> int:
        """Trials per session, practice included."""
        return sum(c.count for c in self.conditions) + int(self.design["practice_trials"])


# --------------------------------------------------------------------------- textures


def _load_texture(spec: TextureSpec) -> Any:
    """Load a texture with :mod:`experiment.codec.textures` (file loader or synthetic maker)."""
    from experiment.codec import textures as tx

    if spec.file is not None:
        return tx.load(spec.file, dx_um=spec.dx_um, name=spec.id)
    return tx.synthetic(str(spec.synthetic), seed=spec.seed)


def curve_names() -> tuple[str, ...] | None:
    """Names of the threshold curves shipped with the codec."""
    try:
        from experiment.codec.threshold import CURVE_NAMES
    except ImportError:  # pragma: no cover
        return None
    return tuple(CURVE_NAMES)


# --------------------------------------------------------------------------- conditions


def _codec_kwargs(
    data: dict[str, Any],
    method: str,
    levels: int | None,
    shift_db: float | None,
    quantizer: str | None,
    curve: str | None,
) -> dict[str, Any]:
    """Keyword arguments of ``CodecParams``; irrelevant fields are left at their defaults."""
    disp = data["display"]
    codec = data["codec"]
    vr = disp["velocity_range_mm_s"]
    kwargs = {
        "method": method,
        "levels": levels
        if method in ("linear", "log", "threshold+linear", "threshold+log")
        else None,
        "shift_db": float(shift_db)
        if shift_db is not None and method.startswith("threshold")
        else None,
        "quantizer": (quantizer or codec["quantizer"]) if method.endswith("linear") else "paper",
        "velocity_mm_s": float(disp["velocity_mm_s"]),
        "velocity_range_mm_s": None if vr is None else (float(vr[0]), float(vr[1])),
        "skin_limit_hz": None if codec["skin_limit_hz"] is None else float(codec["skin_limit_hz"]),
        "refresh_hz": float(disp["refresh_hz"]),
        "entropy": codec["entropy"],
        "curve": (curve or codec["curve"])
        if method.startswith("threshold")
        else "fingertip-default",
    }
    # only where the protocol sets it and a log quantizer uses it: every other stimulus keeps
    # its id (the ids hash these keyword arguments)
    if method.endswith("log") and codec.get("log_range_db") is not None:
        kwargs["log_range_db"] = float(codec["log_range_db"])
    return kwargs


def _resolve_curve(curve: str, base: Path) -> str:
    names = curve_names() or ()
    if curve in names:
        return curve
    p = Path(curve)
    return str((p if p.is_absolute() else base / p).resolve())


def expand_conditions(data: dict[str, Any], base: Path) -> list[Condition]:
    """The conditions of a checked document: per texture its control, then each method's
    shifts b0 x levels L, with the codec settings of every stimulus."""
    tex_ids = [t["id"] for t in data["textures"]]
    reps = int(data["design"]["repetitions"])
    n_ctrl = data["controls"]["per_texture"]
    n_ctrl = reps if n_ctrl is None else int(n_ctrl)
    out: list[Condition] = []
    for tex in tex_ids:
        ref = _codec_kwargs(data, "none", None, None, None, None)
        if n_ctrl > 0:
            out.append(
                Condition(
                    condition_id(tex, "none", None, None),
                    tex,
                    "none",
                    None,
                    None,
                    None,
                    n_ctrl,
                    dict(ref),
                    ref,
                )
            )
        for method in METHODS:
            entry = data["conditions"].get(method)
            if entry is None or tex not in entry.get("textures", tex_ids):
                continue
            curve = entry.get("curve")
            curve = None if curve is None else _resolve_curve(curve, base)
            if curve is None and method.startswith("threshold"):
                curve = _resolve_curve(data["codec"]["curve"], base)
            levels_list = entry.get("levels", [None])
            shifts = entry.get("shift_db", [None])
            for shift in shifts:
                for lv in levels_list:
                    q = (
                        entry.get("quantizer", data["codec"]["quantizer"])
                        if method.endswith("linear")
                        else None
                    )
                    kw = _codec_kwargs(data, method, lv, shift, q, curve)
                    out.append(
                        Condition(
                            condition_id(tex, method, lv, None if shift is None else float(shift)),
                            tex,
                            method,
                            lv,
                            None if shift is None else float(shift),
                            q,
                            reps,
                            kw,
                            ref,
                        )
                    )
    return out


# --------------------------------------------------------------------------- entry points


def _texture_specs(data: dict[str, Any], base: Path) -> tuple[TextureSpec, ...]:
    """The textures of a checked document, file paths resolved against ``base``."""
    specs = []
    for t in data["textures"]:
        f = t.get("file")
        fp = None if f is None else (Path(f) if Path(f).is_absolute() else base / f).resolve()
        specs.append(
            TextureSpec(t["id"], fp, t.get("synthetic"), int(t.get("seed", 0)), t.get("dx_um"))
        )
    return tuple(specs)


def _check(
    doc: Loaded, raw: bytes, path: Path | None, base: Path, allow: Sequence[str | Path] = ()
) -> tuple[Protocol | None, list[Problem]]:
    # The checks build on this module's data model (Problem, Condition), so they are
    # imported where they run; nothing in this module is needed to import them.
    from experiment.protocol import checks

    roots = tuple(Path(r).resolve() for r in allow)
    problems = checks.document_problems(doc)
    if problems:
        return None, problems
    if doc.data.get("task") == "threshold":  # a detection task: its own schema and model
        from experiment.protocol.threshold import check_threshold

        return check_threshold(doc, raw, path, base, roots)  # type: ignore[return-value]
    problems = checks.schema_problems(doc)
    root = schemas.load_schema("protocol")
    data = checks.apply_defaults(copy.deepcopy(doc.data), root, root)
    if problems:
        # Report what the semantic checks can still see; a malformed structure they
        # trip over is already reported by the schema.
        try:
            problems += checks.semantic_problems(doc, data, base, roots)
        except Exception:  # noqa: BLE001
            pass
        return None, checks.without_repeats(problems)
    problems = checks.semantic_problems(doc, data, base, roots)
    if problems:
        return None, checks.without_repeats(problems)
    conditions = expand_conditions(data, base)
    digest = hashlib.sha256(raw).hexdigest()
    specs = _texture_specs(data, base)
    return Protocol(path, digest, data, specs, tuple(conditions), (base, *roots)), []


def check_protocol(
    path: str | Path, *, allow: Sequence[str | Path] = ()
) -> tuple[Protocol | None, list[Problem]]:
    """Load and check a protocol file, collecting every problem.

    ``allow`` lists folders besides the protocol's own from which it may read files
    (``--allow-path``; see :mod:`experiment.protocol.sandbox`).

    Returns
    -------
    protocol : Protocol or None
        None when there is any problem.
    problems : list of Problem
        Sorted by position; empty when the protocol is valid.
    """
    p = Path(path)
    try:
        raw = read_bytes(p, source=str(path))
        doc = loads_yaml_bytes(raw, str(path))
    except YamlError as exc:
        return None, [Problem(exc.source, exc.mark or Mark(1, 1), exc.detail)]
    return _check(doc, raw, p, p.resolve().parent, allow)


def protocol_task(path: str | Path) -> str:
    """The ``task`` of a protocol file: ``"threshold"``, or ``"rating"`` for anything else
    (a file that does not parse is a rating protocol here; :func:`load_protocol` says why)."""
    try:
        doc = loads_yaml_bytes(read_bytes(Path(path), source=str(path)), str(path))
    except YamlError:
        return "rating"
    if isinstance(doc.data, dict) and doc.data.get("task") == "threshold":
        return "threshold"
    return "rating"


def _raise(problems: list[Problem], hint: str) -> None:
    more = f" (and {len(problems) - 1} more problem(s); {hint})" if len(problems) > 1 else ""
    raise ProtocolError(f"{problems[0]}{more}")


def load_protocol(path: str | Path, *, allow: Sequence[str | Path] = ()) -> Protocol:
    """Load a protocol file; the runner's entry point (``allow``: see :func:`check_protocol`).

    Raises
    ------
    ProtocolError
        With the first ``FILE:LINE:COL: message`` and the number of further problems.
    """
    proto, problems = check_protocol(path, allow=allow)
    if problems or proto is None:
        _raise(problems, f"run 'vibrotex protocol validate {path}'")
    assert proto is not None
    return proto


def loads_protocol(
    text: str,
    *,
    source: str = "<string>",
    base_dir: str | Path = ".",
    allow: Sequence[str | Path] = (),
) -> Protocol:
    """Parse a protocol from YAML text (files are resolved against, and confined to,
    ``base_dir`` and the ``allow`` roots)."""
    try:
        doc = loads_yaml(text, source)
    except YamlError as exc:
        raise ProtocolError(str(exc)) from None
    proto, problems = _check(doc, text.encode("utf-8"), None, Path(base_dir).resolve(), allow)
    if problems or proto is None:
        _raise(problems, "see vibrotex protocol validate")
    assert proto is not None
    return proto
