"""MkDocs hooks of the vibrotex site: the pages that are generated, never pasted.

A page asks for generated content with a marker on a line of its own::

    <!-- generated: NAME -->            or            <!-- generated: NAME ARGUMENT -->

and :func:`on_page_markdown` replaces the marker with the output of ``GENERATORS[NAME]``. An
unknown name, or a generator that fails, stops the build (so ``mkdocs build --strict`` in
``make test`` fails when a page and the code drift apart). The generators:

``cli``
    ``vibrotex --help`` and the help of every subcommand, from
    :func:`experiment.cli.build_parser` (argparse), at a fixed width of 100 columns.
``schema NAME``
    A table of every field of ``data_schema/NAME.schema.json``: type, default, constraints and
    description, read from the schema itself.
``trial-columns``
    The CSV columns of a trial record, in the order of ``x-column-order``.
``shipped-protocols``
    The shipped protocols: description, trials per session and the estimated duration of
    ``vibrotex protocol preview`` (for participant P01).
``observer-levels``
    The calibrated simulated participant on the paper's target levels (D, felt S, predicted
    p, power, agreement with the paper), computed at build time
    (:func:`experiment.session.calibration.target_probabilities`).
``observer-sensitivity``
    How the implied levels move with each parameter, from ``docs/observer-calibration.json``
    (``make observer-calibration``; ``tests/test_calibration.py`` checks it is current).
``materials``
    The parameters of the synthetic materials (:data:`experiment.codec.textures.MATERIALS`).
``benchmark AREA``
    ``docs/benchmarks/AREA.json`` (written by ``make bench``) rendered by that benchmark's own
    ``report_markdown``, the function that prints it on the command line.
``benchmark-plot AREA``
    The figure of ``docs/benchmarks/AREA.json``, drawn as inline SVG by that benchmark's own
    ``plot_svg`` (the rate-quality benchmark's ST-SIM against size).
``demo-results``
    ``docs/demo-results.json``, if present (issue 16 generates it); else a note saying how.
"""

from __future__ import annotations

import argparse
import json
import os
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent
REPO = DOCS.parent
MARKER = re.compile(r"^<!-- generated: ([a-z-]+)(?: ([A-Za-z0-9_.-]+))? -->$", re.M)


# --------------------------------------------------------------------------- command line


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def _walk(
    parser: argparse.ArgumentParser, words: tuple[str, ...]
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    yield words, parser
    for name, sub in _subparsers(parser):
        yield from _walk(sub, (*words, name))


def cli_reference(_: str | None = None) -> str:
    """Every command's ``--help``, one section per command, in the order argparse lists them."""
    from experiment.cli import build_parser

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal's width: make it fixed
    try:
        parser = build_parser()
        out = []
        for words, sub in _walk(parser, ("vibrotex",)):
            level = "#" * min(len(words) + 1, 4)
            out.append(
                f"{level} `{' '.join(words)}`\n\n```text\n{sub.format_help().rstrip()}\n```\n"
            )
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return "\n".join(out)


# --------------------------------------------------------------------------- schemas


def _load_schema(name: str) -> dict[str, Any]:
    from experiment.resources import schema_dir

    path = schema_dir() / f"{name}.schema.json"
    return json.loads(path.read_text(encoding="utf-8"))


def _deref(node: dict[str, Any], root: dict[str, Any]) -> dict[str, Any]:
    """``node`` with a local ``$ref`` resolved (its own keys win, as in draft 2020-12)."""
    while "$ref" in node:
        ref = node["$ref"]
        if not ref.startswith("#/"):
            raise ValueError(f"only local $ref are supported, not {ref!r}")
        target: Any = root
        for part in ref[2:].split("/"):
            target = target[part]
        node = {**target, **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _type(node: dict[str, Any], root: dict[str, Any]) -> str:
    node = _deref(node, root)
    if "const" in node:
        return f'"{node["const"]}"'
    if "enum" in node:
        return " | ".join(json.dumps(v) for v in node["enum"])
    if "anyOf" in node or "oneOf" in node:
        return " or ".join(_type(n, root) for n in node.get("anyOf", node.get("oneOf", [])))
    t = node.get("type", "any")
    return " or ".join(t) if isinstance(t, list) else t


_BOUNDS = (
    ("minimum", ">="),
    ("exclusiveMinimum", ">"),
    ("maximum", "<="),
    ("exclusiveMaximum", "<"),
    ("minLength", "length >="),
    ("maxLength", "length <="),
    ("minItems", "items >="),
    ("maxItems", "items <="),
    ("pattern", "matches"),
    ("format", "format"),
)


def _constraints(node: dict[str, Any], root: dict[str, Any], prefix: str = "") -> list[str]:
    node = _deref(node, root)
    out = []
    for key, word in _BOUNDS:
        if key in node and not (prefix and key in ("minItems", "maxItems")):
            value = node[key]
            shown = f"`{value}`" if key == "pattern" else value
            out.append(f"{prefix}{word} {shown}")
    if node.get("uniqueItems"):
        out.append(f"{prefix}unique")
    items = node.get("items")
    if isinstance(items, dict) and not _is_object(items, root):
        out += _constraints(items, root, "each ")
    return out


def _is_object(node: dict[str, Any], root: dict[str, Any]) -> bool:
    node = _deref(node, root)
    return "properties" in node


def _default(node: dict[str, Any]) -> str:
    if "default" not in node:
        return ""
    text = json.dumps(node["default"], ensure_ascii=False)
    if text in ("{}", "[]") and isinstance(node["default"], dict | list):
        return ""  # an empty container: its fields say what it holds
    return f"`{text}`" if len(text) <= 40 else "see the schema"


def _rows(
    node: dict[str, Any], root: dict[str, Any], path: str, required: bool
) -> Iterator[list[str]]:
    node = _deref(node, root)
    if path:
        desc = node.get("description", "").replace("\n", " ")
        cons = _constraints(node, root)
        if cons:
            desc = f"{desc} ({', '.join(cons)})".strip()
        default = "required" if required else _default(node)
        yield [f"`{path}`", _type(node, root), default, desc]
    props = node.get("properties", {})
    needed = set(node.get("required", []))
    for key, sub in props.items():
        yield from _rows(sub, root, f"{path}.{key}" if path else key, key in needed)
    items = node.get("items")
    if isinstance(items, dict) and _is_object(items, root):
        yield from _rows_items(items, root, f"{path}[]")


def _rows_items(node: dict[str, Any], root: dict[str, Any], path: str) -> Iterator[list[str]]:
    node = _deref(node, root)
    needed = set(node.get("required", []))
    for key, sub in node.get("properties", {}).items():
        yield from _rows(sub, root, f"{path}.{key}", key in needed)


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(lines)


def schema_reference(name: str | None) -> str:
    """Every field of ``data_schema/NAME.schema.json`` as a table."""
    if not name:
        raise ValueError("the schema generator needs a schema name")
    schema = _load_schema(name)
    rows = list(_rows(schema, schema, "", False))
    intro = schema.get("description", "")
    title = schema.get("title", name)
    head = f"**{title}** (`data_schema/{name}.schema.json`, JSON Schema draft 2020-12). {intro}"
    return head.strip() + "\n\n" + _table(["field", "type", "default", "meaning"], rows) + "\n"


def trial_columns(_: str | None = None) -> str:
    """The CSV columns of a trial record, in file order."""
    schema = _load_schema("trial")
    props = schema["properties"]
    rows = []
    for col in schema["x-column-order"]:
        node = props[col]
        rows.append([f"`{col}`", _type(node, schema), node.get("description", "")])
    return _table(["column", "type", "meaning"], rows) + "\n"


# --------------------------------------------------------------------------- protocols


def shipped_protocols(_: str | None = None) -> str:
    """The shipped protocols with their size and estimated duration."""
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols as shipped
    from experiment.session.schedule import build_schedule, estimate_duration_s

    rows = []
    for name, path in shipped().items():
        proto = load_protocol(path)
        if proto.task == "threshold":
            from experiment.session import threshold_plan

            seconds = threshold_plan.estimate_duration_s(proto, proto.n_trials())
        else:
            seconds = estimate_duration_s(proto, build_schedule(proto, "P01"))
        minutes = f"{seconds / 60:.0f} min" if seconds >= 90 else f"{seconds:.0f} s"
        desc = " ".join(str(proto.data["study"].get("description", "")).split())
        rows.append([f"`{name}`", desc, str(proto.n_trials()), minutes])
    head = ["name", "what", "trials / session", "est. duration"]
    return _table(head, rows) + "\n"


# --------------------------------------------------------------------------- textures


def materials(_: str | None = None) -> str:
    """The synthetic materials' model parameters (not measurements)."""
    from experiment.codec.textures import MATERIALS

    rows = []
    for m in MATERIALS.values():
        spacings = ", ".join(f"{p.spacing_mm:g} mm" for p in m.peaks)
        rows.append(
            [
                m.name,
                f"{m.rq_um:g}",
                f"{m.ra_um:.1f}",
                spacings,
                f"{m.peak_frequency_hz:.0f} Hz",
                f"{m.hurst:g}",
                m.description,
            ]
        )
    head = ["material", "Rq (µm)", "Ra (µm)", "spacings", "main peak at 50 mm/s", "H", "model"]
    return _table(head, rows) + "\n"


def observer_levels(_: str | None = None) -> str:
    """The calibrated observer on the paper's target levels, computed at build time."""
    from experiment.session import calibration

    return calibration.levels_markdown(calibration.target_probabilities())


def observer_sensitivity(_: str | None = None) -> str:
    """``docs/observer-calibration.json`` (``make observer-calibration``): the sensitivity."""
    path = DOCS / "observer-calibration.json"
    if not path.is_file():
        return (
            '!!! note "Not generated yet"\n    Run `make observer-calibration` and commit '
            "`docs/observer-calibration.json`.\n"
        )
    from experiment.session import calibration

    doc = json.loads(path.read_text(encoding="utf-8"))
    return calibration.sensitivity_markdown(doc["sensitivity"], doc["paper"])


# --------------------------------------------------------------------------- benchmarks


def _benchmark_result(area: str | None, what: str) -> tuple[Any, dict] | str:
    """The benchmark module of ``area`` and its ``docs/benchmarks/AREA.json``, or the note
    that says how to measure it (``what``: the generator's name, for the error)."""
    if not area:
        raise ValueError(f"the {what} generator needs an area (codec, device, ratequality, ...)")
    path = DOCS / "benchmarks" / f"{area}.json"
    if not path.is_file():
        return (
            f'!!! note "Not measured yet"\n    `docs/benchmarks/{area}.json` is not in this '
            "checkout. Run `make bench` and commit the JSON files it writes.\n"
        )
    from experiment.commands.bench import load_benchmark

    return load_benchmark(area), json.loads(path.read_text(encoding="utf-8"))


def benchmark(area: str | None) -> str:
    """``docs/benchmarks/AREA.json`` rendered by the benchmark's own ``report_markdown``."""
    found = _benchmark_result(area, "benchmark")
    if isinstance(found, str):
        return found
    module, result = found
    text = module.report_markdown(result)
    text = re.sub(r"^#{1,2} ", "### ", text, flags=re.M)  # the page owns the top headings
    prov = result.get("provenance", {})
    when = (
        f"Measured {prov.get('utc', '?')} at commit `{str(prov.get('git_commit'))[:10]}`"
        f"{' (dirty tree)' if prov.get('git_dirty') else ''}, vibrotex {prov.get('vibrotex')}, "
        f"{prov.get('cpu_count')} CPUs, load average {prov.get('load_average')}"
        f"{', quick run' if result.get('quick') else ''}: `{prov.get('command', '')}`."
    )
    commit = str(prov.get("git_commit"))[:10]
    if commit in text:  # the report states its own provenance
        when = f"Command: `{prov.get('command', '')}`."
    return f"{when}\n\n{text.strip()}\n"


def benchmark_plot(area: str | None) -> str:
    """``docs/benchmarks/AREA.json`` drawn by the benchmark's own ``plot_svg``, inline."""
    found = _benchmark_result(area, "benchmark-plot")
    if isinstance(found, str):
        return found
    module, result = found
    return f'<div class="vibrotex-figure" markdown="0">\n{module.plot_svg(result)}\n</div>\n'


def demo_results(_: str | None = None) -> str:
    """``docs/demo-results.json`` if it exists (issue 16), else how it will be made."""
    path = DOCS / "demo-results.json"
    if not path.is_file():
        return (
            '!!! note "Generated page, not yet generated"\n'
            "    This page shows the results of `make demo` once `docs/demo-results.json` is "
            "generated by a command (issue 16). No result is quoted here by hand.\n"
        )
    result = json.loads(path.read_text(encoding="utf-8"))
    if isinstance(result, dict) and isinstance(result.get("markdown"), str):
        return result["markdown"]
    return "```json\n" + json.dumps(result, indent=2, ensure_ascii=False) + "\n```\n"


GENERATORS: dict[str, Callable[[str | None], str]] = {
    "cli": cli_reference,
    "schema": schema_reference,
    "trial-columns": trial_columns,
    "shipped-protocols": shipped_protocols,
    "materials": materials,
    "observer-levels": observer_levels,
    "observer-sensitivity": observer_sensitivity,
    "benchmark": benchmark,
    "benchmark-plot": benchmark_plot,
    "demo-results": demo_results,
}


def render(markdown: str, where: str = "") -> str:
    """Replace every marker in ``markdown`` with its generated text."""

    def one(m: re.Match[str]) -> str:
        name, arg = m.group(1), m.group(2)
        if name not in GENERATORS:
            raise ValueError(f"{where}: unknown generated content {name!r}")
        return GENERATORS[name](arg).rstrip("\n")

    return MARKER.sub(one, markdown)


def on_page_markdown(markdown: str, page: Any, **_: Any) -> str:
    """MkDocs hook: fill in the generated content of a page."""
    return render(markdown, page.file.src_uri)
