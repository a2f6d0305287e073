"""Safe YAML loading that remembers where every value came from.

The file is parsed by PyYAML's *composer* (safe, no object construction), and this module
builds plain Python values from the node graph itself, so that:

* every value, and every mapping key, keeps its ``line:column`` mark, and errors found later
  (JSON Schema, semantic checks) can be reported as ``FILE:LINE:COL: message``;
* only the YAML core schema is accepted: ``str``, ``int``, ``float``, ``bool``, ``null``,
  sequences and mappings (timestamps are kept as the text written). Any other tag
  (``!!python/object``, ``!custom``, ``!!binary``, ``!!set`` ...) is an error;
* a duplicate mapping key is an error (PyYAML silently keeps the last one);
* alias expansion is bounded (:data:`MAX_ALIAS_NODES`), so a "billion laughs" file fails in
  milliseconds instead of exhausting memory; recursive aliases are refused;
* files larger than :data:`MAX_BYTES` are refused before parsing, and parsing stops as
  soon as a document has more than :data:`MAX_NODES` nodes.

Every problem raises :class:`YamlError`, whose text is ``FILE:LINE:COL: message``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from experiment.errors import ProtocolError
from experiment.fileio import quote_start

#: Largest YAML file accepted, in bytes (a protocol is a few kB).
MAX_BYTES = 1 << 20
#: Most nodes that may be produced by alias expansion in one document.
MAX_ALIAS_NODES = 10_000
#: Most nodes in one document, counted while parsing (so a huge document stops early)
#: and again after alias expansion. A protocol has a few hundred.
MAX_NODES = 50_000
#: Deepest nesting accepted.
MAX_DEPTH = 64
#: Longest integer literal accepted (a 64-bit number in binary with underscores is < 100).
_MAX_INT_CHARS = 100

_CORE = "tag:yaml.org,2002:"
_SCALAR_TAGS = {f"{_CORE}{t}" for t in ("str", "int", "float", "bool", "null", "timestamp")}

__all__ = [
    "Loaded",
    "Mark",
    "YamlError",
    "load_yaml",
    "loads_yaml",
    "loads_yaml_bytes",
    "read_bytes",
]

PathKey = tuple[str | int, ...]


@dataclass(frozen=True, order=True)
class Mark:
    """A 1-based ``line:column`` position in a file."""

    line: int
    column: int

    def __str__(self) -> str:
        return f"{self.line}:{self.column}"


class YamlError(ProtocolError):
    """A YAML file is unsafe or malformed; the message starts with ``FILE:LINE:COL:``."""

    def __init__(self, source: str, mark: Mark | None, message: str) -> None:
        self.source = source
        self.mark = mark
        self.detail = message
        where = f"{source}:{mark}" if mark else source
        ProtocolError.__init__(self, f"{where}: {message}")


@dataclass
class Loaded:
    """A parsed YAML document and the marks of its values.

    Attributes
    ----------
    data : Any
        Plain Python value (dicts, lists, scalars).
    source : str
        File name used in messages.
    value_marks : dict
        Path (tuple of keys and indices) -> mark of the value's node.
    key_marks : dict
        Path -> mark of the mapping key that introduced the value.
    """

    data: Any
    source: str
    value_marks: dict[PathKey, Mark] = field(default_factory=dict)
    key_marks: dict[PathKey, Mark] = field(default_factory=dict)

    def mark(self, path: PathKey, *, key: bool = False) -> Mark:
        """Mark of ``path`` (of its key if ``key``), else of its nearest known ancestor."""
        p = tuple(path)
        if key and p in self.key_marks:
            return self.key_marks[p]
        while p not in self.value_marks and p:
            p = p[:-1]
        return self.value_marks.get(p, Mark(1, 1))

    def where(self, path: PathKey, *, key: bool = False) -> str:
        """``FILE:LINE:COL`` of ``path``."""
        return f"{self.source}:{self.mark(path, key=key)}"


def _tag(tag: str) -> str:
    return "!!" + tag[len(_CORE) :] if tag.startswith(_CORE) else tag


def _mark(node: Node) -> Mark:
    return Mark(node.start_mark.line + 1, node.start_mark.column + 1)


class _Builder:
    """Turn a composed node graph into plain values, enforcing the limits."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.loaded = Loaded(data=None, source=source)
        self.seen: set[int] = set()
        self.nodes = 0
        self.alias_nodes = 0
        self._scalars = yaml.SafeLoader("")

    def fail(self, node: Node | None, message: str) -> YamlError:
        return YamlError(self.source, _mark(node) if node is not None else None, message)

    def build(self, node: Node, path: PathKey, stack: tuple[int, ...], aliased: bool) -> Any:
        self.nodes += 1
        if id(node) in self.seen and not aliased:
            aliased = True
        if aliased:
            self.alias_nodes += 1
            if self.alias_nodes > MAX_ALIAS_NODES:
                raise self.fail(
                    node,
                    f"alias expansion exceeds {MAX_ALIAS_NODES} nodes (refusing a "
                    "'billion laughs' document)",
                )
        if self.nodes > MAX_NODES:
            raise self.fail(node, f"document has more than {MAX_NODES} nodes")
        if len(stack) > MAX_DEPTH:
            raise self.fail(node, f"nesting deeper than {MAX_DEPTH} levels")
        if id(node) in stack:
            raise self.fail(node, "recursive alias (a node that contains itself)")
        self.seen.add(id(node))
        self.loaded.value_marks.setdefault(path, _mark(node))
        if isinstance(node, ScalarNode):
            return self.scalar(node)
        stack = (*stack, id(node))
        if isinstance(node, SequenceNode):
            if node.tag != f"{_CORE}seq":
                raise self.fail(node, f"tag {_tag(node.tag)} is not allowed (plain YAML only)")
            return [
                self.build(child, (*path, i), stack, aliased) for i, child in enumerate(node.value)
            ]
        if isinstance(node, MappingNode):
            if node.tag != f"{_CORE}map":
                raise self.fail(node, f"tag {_tag(node.tag)} is not allowed (plain YAML only)")
            out: dict[str, Any] = {}
            first: dict[Any, Mark] = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, ScalarNode):
                    raise self.fail(key_node, "mapping keys must be plain scalars")
                if key_node.tag == f"{_CORE}merge":
                    raise self.fail(key_node, "merge keys (<<) are not supported")
                key = self.scalar(key_node)
                if not isinstance(key, str | int | float | bool):
                    raise self.fail(key_node, f"mapping key {key!r} is not a string")
                key = str(key) if not isinstance(key, str) else key
                if key in first:
                    raise self.fail(
                        key_node, f"duplicate key {key!r} (first defined at line {first[key].line})"
                    )
                first[key] = _mark(key_node)
                child = (*path, key)
                self.loaded.key_marks.setdefault(child, _mark(key_node))
                out[key] = self.build(value_node, child, stack, aliased)
            return out
        raise self.fail(node, "unsupported YAML node")  # pragma: no cover

    def scalar(self, node: ScalarNode) -> Any:
        tag = node.tag
        if tag not in _SCALAR_TAGS:
            raise self.fail(node, f"tag {_tag(tag)} is not allowed (plain YAML only)")
        try:
            if tag.endswith(":str") or tag.endswith(":timestamp"):
                return str(node.value)
            if tag.endswith(":int"):
                if len(node.value) > _MAX_INT_CHARS:  # int() of it could take seconds
                    raise ValueError(f"more than {_MAX_INT_CHARS} characters")
                value = self._scalars.construct_yaml_int(node)
                if not _DECIMAL.match(node.value):
                    raise self.fail(
                        node,
                        f"integer {quote_start(node.value)} is not decimal: YAML 1.1 reads it "
                        f"as {value} (a leading 0 is octal, a colon base 60); write {value} if "
                        "that is meant",
                    )
                if not -(1 << 63) <= value < (1 << 64):
                    raise ValueError("out of range (more than 64 bits)")
                return value
            if tag.endswith(":float"):
                return self._scalars.construct_yaml_float(node)
            if tag.endswith(":bool"):
                return self._scalars.construct_yaml_bool(node)
            return None
        except (ValueError, yaml.YAMLError) as exc:
            what = str(exc).split(";")[0]
            raise self.fail(
                node, f"bad {tag.rsplit(':', 1)[-1]} value {quote_start(node.value)}: {what}"
            ) from None


#: The integers a protocol may write: decimal, with ``_`` between digits allowed. YAML 1.1
#: also reads ``010`` (octal 8), ``1:30`` (base 60: 90), ``0x1f`` and ``0b11`` as integers,
#: which a person editing ``levels: [04, 010]`` never means.
_DECIMAL = re.compile(r"[-+]?(0|[1-9][0-9_]*)\Z")


class _TooManyNodes(Exception):
    """Raised by :class:`_CountingLoader`; carries the PyYAML mark where it stopped."""

    def __init__(self, mark: Any) -> None:
        super().__init__(mark)
        self.mark = mark


class _TooDeep(_TooManyNodes):
    """Raised by :class:`_CountingLoader` at a flow collection nested too deeply."""


class _CountingLoader(yaml.SafeLoader):
    """PyYAML's safe composer, stopping as soon as a document exceeds :data:`MAX_NODES`,
    and its scanner, stopping at a flow collection (``[``, ``{``) nested deeper than
    :data:`MAX_DEPTH`.

    Pure-Python parsing costs about 20 us per node, so without this a 1 MB list of
    numbers would take seconds to compose before :class:`_Builder` could refuse it; and the
    scanner's work per token grows with the flow nesting (it keeps a possible simple key
    per level), so ``[`` x 100,000 took 8 s to reach the composer's recursion limit.
    """

    _nodes = 0

    def fetch_flow_collection_start(self, TokenClass: Any) -> None:
        if self.flow_level >= MAX_DEPTH:
            raise _TooDeep(self.get_mark())
        super().fetch_flow_collection_start(TokenClass)

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._nodes += 1
        if self._nodes > MAX_NODES:
            raise _TooManyNodes(self.peek_event().start_mark)
        return super().compose_node(parent, index)


def loads_yaml(text: str, source: str = "<string>") -> Loaded:
    """Parse one YAML document from ``text`` safely; see the module docstring.

    Raises
    ------
    YamlError
        ``FILE:LINE:COL: message`` for syntax errors, forbidden tags, duplicate keys,
        excessive alias expansion, recursion or depth, and for more than one document.
    """
    if len(text) > MAX_BYTES:
        raise YamlError(source, None, f"file is larger than {MAX_BYTES} bytes")
    try:
        docs: Iterator[Node] = yaml.compose_all(text, Loader=_CountingLoader)
        nodes = []
        for node in docs:
            nodes.append(node)
            if len(nodes) > 1:
                raise YamlError(source, _mark(node), "more than one YAML document in the file")
    except _TooManyNodes as exc:
        where: Mark | None = Mark(exc.mark.line + 1, exc.mark.column + 1)
        what = (
            f"nesting deeper than {MAX_DEPTH} levels"
            if isinstance(exc, _TooDeep)
            else f"document has more than {MAX_NODES} nodes"
        )
        raise YamlError(source, where, what) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = Mark(mark.line + 1, mark.column + 1) if mark else None
        problem = exc.problem or exc.context or "malformed YAML"
        context = f" ({exc.context})" if exc.context and exc.problem else ""
        raise YamlError(source, where, f"YAML syntax error: {problem}{context}") from None
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow
        pos = min(max(int(exc.position), 0), len(text))
        where = Mark(text.count("\n", 0, pos) + 1, pos - (text.rfind("\n", 0, pos) + 1) + 1)
        what = f"character {exc.character!r}" if isinstance(exc.character, str) else "a byte"
        raise YamlError(source, where, f"{what} is not allowed in YAML text") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise YamlError(source, None, f"YAML error: {first}") from None
    except RecursionError:
        raise YamlError(source, None, f"nesting deeper than {MAX_DEPTH} levels") from None
    builder = _Builder(source)
    if not nodes:
        builder.loaded.data = None
        return builder.loaded
    try:
        builder.loaded.data = builder.build(nodes[0], (), (), False)
    except RecursionError:
        raise YamlError(source, None, f"nesting deeper than {MAX_DEPTH} levels") from None
    return builder.loaded


def read_bytes(path: str | Path, *, source: str | None = None) -> bytes:
    """Read a regular file of at most :data:`MAX_BYTES` bytes, or raise :class:`YamlError`.

    FIFOs, devices and folders are refused without blocking
    (:func:`experiment.fileio.read_bounded`).
    """
    from experiment.errors import InputError
    from experiment.fileio import read_bounded

    name = source if source is not None else str(path)
    try:
        return read_bounded(path, MAX_BYTES)
    except InputError as exc:
        hint = _did_you_mean(Path(path)) if exc.message == "no such file" else ""
        raise YamlError(name, None, exc.message + hint) from None


def _did_you_mean(path: Path) -> str:
    """``; did you mean 'mystudy.yaml'?`` for a missing file with a YAML file of a close name
    beside it (a typo, or the name without its suffix), else ``""``."""
    import difflib

    try:
        folder = path.parent if str(path.parent) else Path(".")
        names = sorted(
            p.name for p in folder.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file()
        )[:1000]
    except OSError:
        return ""
    close = [n for n in names if Path(n).stem == path.name] or difflib.get_close_matches(
        path.name, names, n=1, cutoff=0.6
    )
    if not close:
        return ""
    shown = close[0] if str(path.parent) in ("", ".") else str(folder / close[0])
    return f"; did you mean {shown!r}?"


def loads_yaml_bytes(raw: bytes, source: str) -> Loaded:
    """Decode UTF-8 (a BOM is allowed) and parse; see :func:`loads_yaml`."""
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise YamlError(source, Mark(line, 1), "file is not valid UTF-8 text") from None
    return loads_yaml(text, source)


def load_yaml(path: str | Path, *, source: str | None = None) -> Loaded:
    """Read and parse a YAML file safely (see :func:`loads_yaml`).

    Parameters
    ----------
    path : str or Path
        File to read; refused if larger than :data:`MAX_BYTES` or not UTF-8.
    source : str, optional
        Name used in messages (default: ``path`` as given).
    """
    name = source if source is not None else str(path)
    return loads_yaml_bytes(read_bytes(path, source=name), name)
