"""The architecture's lines, checked on the source (issue 11, section 2).

Every module of ``experiment/`` and ``analysis/`` is parsed with :mod:`ast` (nothing is
imported), and every ``import`` statement in it is resolved to the first-party module it
names, those inside functions and under ``if TYPE_CHECKING:`` included:

- the codec (``experiment/codec/``) imports nothing of the session, the display, the
  protocol, the command line, the demo or the analysis;
- the display imports nothing of the session, the protocol or the command line;
- the protocol imports nothing of the session, the display or the command line;
- the psychophysics (``experiment/psychophysics/``: procedures, psychometric functions, the
  simulated detector) is pure: it imports nothing of the session, display, protocol, codec,
  command line or analysis;
- the analysis only reads records: from ``experiment`` it imports the package root
  (``__version__``, ``CODEC_VERSION``), ``errors``, ``fileio``, ``schemas``, ``resources``,
  ``session.records`` and ``session.threshold_records``, and the pure psychophysics it refits
  thresholds with, and nothing else. The one exception: ``analysis/synthetic.py``
  writes planted test datasets, as a session would, through ``experiment.session.storage``.

A second check follows what importing a module runs (its module-level imports and the
``__init__`` of every package on the way, transitively), so that an eager re-export in a
package ``__init__`` cannot pull, say, the session runner into the analysis. Imports made
by name at run time (``importlib.import_module``) are not seen; the command line's
discovery of ``experiment/commands`` and ``vibrotex bench``'s import of the benchmarks package
(``experiment._benchmarks``, outside these lines) are the only such uses.

The sizes: at most 8 modules at the top of ``experiment/`` and none over 700 lines in
``experiment/`` or ``analysis/``.
"""

from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("experiment", "analysis")

#: Modules under a key may not import anything under these prefixes.
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "experiment.codec": (
        "experiment.session",
        "experiment.display",
        "experiment.protocol",
        "experiment.commands",
        "experiment.cli",
        "experiment.demo",
        "analysis",
    ),
    "experiment.display": ("experiment.session", "experiment.protocol", "experiment.commands"),
    "experiment.protocol": ("experiment.session", "experiment.display", "experiment.commands"),
    # the procedures and psychometric functions are pure: no files, devices or sessions
    "experiment.psychophysics": (
        "experiment.session",
        "experiment.display",
        "experiment.protocol",
        "experiment.codec",
        "experiment.commands",
        "experiment.cli",
        "experiment.demo",
        "analysis",
    ),
}
#: What the analysis may import from ``experiment`` (each exactly, not what lies below it).
ANALYSIS_MAY_IMPORT = frozenset(
    {
        "experiment",
        "experiment.errors",
        "experiment.fileio",
        "experiment.schemas",
        "experiment.resources",
        "experiment.session.records",
        # the bounded, safe YAML reader (column maps are read as protocols are)
        "experiment.protocol.yamlload",
        # the threshold task's records, and the pure procedures the fit rebuilds
        "experiment.session.threshold_records",
        "experiment.psychophysics",
        "experiment.psychophysics.fit",
        "experiment.psychophysics.psychometric",
        "experiment.psychophysics.questplus",
        "experiment.psychophysics.staircase",
        "experiment.psychophysics.tracks",
    }
)
#: The exception: analysis/synthetic.py writes planted test datasets through the storage.
ANALYSIS_EXCEPTIONS: dict[str, frozenset[str]] = {
    "analysis.synthetic": frozenset({"experiment.session.storage"}),
}
MAX_TOP_LEVEL_MODULES = 8
MAX_LINES = 700


# --------------------------------------------------------------------------- the checker


@dataclass(frozen=True)
class Import:
    """One import statement: ``importer`` (dotted) names ``target`` (dotted) at ``line``.

    ``runs_on_import`` is False inside a function or an ``if TYPE_CHECKING:`` block.
    """

    importer: str
    target: str
    line: int
    runs_on_import: bool


def module_files(repo: Path = REPO) -> dict[str, Path]:
    """Dotted name -> file of every module of the first-party packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((repo / pkg).rglob("*.py")):
            parts = list(path.relative_to(repo).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _Collector(ast.NodeVisitor):
    def __init__(self, importer: str, is_package: bool, known: set[str]) -> None:
        self.importer = importer
        self.package = importer if is_package else importer.rpartition(".")[0]
        self.known = known
        self.deferred = 0  # inside a function or a TYPE_CHECKING block
        self.found: list[Import] = []

    def _add(self, target: str, node: ast.stmt) -> None:
        if target.split(".")[0] in PACKAGES:
            self.found.append(Import(self.importer, target, node.lineno, self.deferred == 0))

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.package.split(".")
            base = base[: len(base) - (node.level - 1)]
            module = ".".join(base + ([node.module] if node.module else []))
        else:
            module = node.module or ""
        for alias in node.names:
            sub = f"{module}.{alias.name}"
            self._add(sub if sub in self.known else module, node)

    def _deferred(self, node: ast.AST) -> None:
        self.deferred += 1
        self.generic_visit(node)
        self.deferred -= 1

    visit_FunctionDef = _deferred
    visit_AsyncFunctionDef = _deferred

    def visit_If(self, node: ast.If) -> None:
        if not _is_type_checking(node.test):
            self.generic_visit(node)
            return
        self.visit(node.test)
        self.deferred += 1
        for stmt in node.body:
            self.visit(stmt)
        self.deferred -= 1
        for stmt in node.orelse:
            self.visit(stmt)


def imports_of(source: str, importer: str, *, is_package: bool, known: set[str]) -> list[Import]:
    """The first-party imports of one module's source, resolved to dotted module names."""
    collector = _Collector(importer, is_package, known)
    collector.visit(ast.parse(source))
    return list(dict.fromkeys(collector.found))


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def rule_broken(importer: str, target: str) -> str | None:
    """The line that ``importer`` importing ``target`` crosses, or None."""
    for area, banned in FORBIDDEN.items():
        if _under(importer, area) and not _under(target, area):
            for prefix in banned:
                if _under(target, prefix):
                    return f"{area} imports nothing of {prefix}"
    if _under(importer, "analysis") and _under(target, "experiment"):
        allowed = ANALYSIS_MAY_IMPORT | ANALYSIS_EXCEPTIONS.get(importer, frozenset())
        if target not in allowed:
            return "the analysis only reads records (" + ", ".join(sorted(allowed)) + ")"
    return None


def direct_violations(imports: list[Import]) -> list[str]:
    """Every import statement that crosses a line, as ``importer:LINE -> target: rule``."""
    out = []
    for imp in imports:
        rule = rule_broken(imp.importer, imp.target)
        if rule:
            out.append(f"{imp.importer}:{imp.line} -> {imp.target}: {rule}")
    return out


def _with_parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def loaded_by(start: str, graph: dict[str, set[str]]) -> dict[str, str | None]:
    """Modules that importing ``start`` runs, each with the module that pulled it in."""
    parent: dict[str, str | None] = {start: None}
    queue = deque([start])
    while queue:
        mod = queue.popleft()
        for target in sorted(graph.get(mod, ())):
            for name in _with_parents(target):  # importing a.b.c runs a, a.b, a.b.c
                if name not in parent:
                    parent[name] = mod
                    queue.append(name)
    return parent


def _chain(name: str, parent: dict[str, str | None]) -> str:
    out = [name]
    while parent[out[-1]] is not None:
        out.append(parent[out[-1]])  # type: ignore[arg-type]
    return " -> ".join(reversed(out))


def transitive_violations(imports: list[Import]) -> list[str]:
    """Lines crossed by what importing a module runs (module-level imports, transitively)."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if imp.runs_on_import:
            graph.setdefault(imp.importer, set()).add(imp.target)
    importers = sorted({imp.importer for imp in imports} | set(graph))
    out = []
    for start in importers:
        parent = loaded_by(start, graph)
        for name in sorted(parent):
            if name == start or parent[name] == start:
                continue  # a direct import: direct_violations names its line
            rule = rule_broken(start, name)
            # the packages on the way to an allowed module run too (experiment.session)
            if rule and not any(_under(ok, name) for ok in _allowed_for(start)):
                out.append(f"{_chain(name, parent)}: {rule}")
    return out


def _allowed_for(importer: str) -> frozenset[str]:
    if _under(importer, "analysis"):
        return ANALYSIS_MAY_IMPORT | ANALYSIS_EXCEPTIONS.get(importer, frozenset())
    return frozenset()


def repo_imports(repo: Path = REPO) -> list[Import]:
    """The first-party imports of every module of ``experiment/`` and ``analysis/``."""
    files = module_files(repo)
    known = set(files)
    out: list[Import] = []
    for name, path in files.items():
        source = path.read_text(encoding="utf-8")
        out += imports_of(source, name, is_package=path.name == "__init__.py", known=known)
    return out


# --------------------------------------------------------------------------- the checker checks


KNOWN = {
    "experiment",
    "experiment.errors",
    "experiment.session",
    "experiment.session.runner",
    "experiment.session.records",
    "experiment.session.storage",
    "experiment.protocol",
    "experiment.protocol.model",
    "experiment.codec",
    "experiment.codec.dct",
    "experiment.codec.fake",
    "analysis",
    "analysis.fake",
    "analysis.synthetic",
}


def _violations(source: str, importer: str, is_package: bool = False) -> list[str]:
    return direct_violations(imports_of(source, importer, is_package=is_package, known=KNOWN))


def test_checker_flags_a_bad_import_anywhere_in_a_module() -> None:
    deep = (
        "import math\n\nclass A:\n    def f(self):\n        from experiment.session import runner\n"
    )
    (v,) = _violations(deep, "experiment.codec.fake")
    assert v.startswith("experiment.codec.fake:5 -> experiment.session.runner: ")
    assert _violations("from ..session.runner import run\n", "experiment.codec.fake")
    assert _violations("from .. import protocol\n", "experiment.codec.fake")
    assert _violations("import analysis.summary\n", "experiment.codec.fake")
    typing_only = (
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import experiment.protocol\n"
    )
    assert _violations(typing_only, "experiment.codec.fake")
    # what the codec may use
    assert not _violations(
        "from . import dct\nfrom experiment.errors import X\n", "experiment.codec.fake"
    )
    assert not _violations(
        "import numpy\nfrom experiment import __version__\n", "experiment.codec.fake"
    )


def test_checker_knows_what_the_analysis_may_read() -> None:
    ok = (
        "from experiment import __version__, CODEC_VERSION\n"
        "from experiment.session.records import parse_row\n"
        "def f():\n    from experiment import errors\n"
    )
    assert not _violations(ok, "analysis.fake")
    for bad in (
        "from experiment.protocol.model import load_protocol\n",
        "from experiment.protocol import load_protocol\n",
        "from experiment import session\n",
        "def f():\n    from experiment.session import storage\n",
    ):
        assert _violations(bad, "analysis.fake"), bad
    storage = "from experiment.session.storage import Storage\n"
    assert not _violations(storage, "analysis.synthetic")  # the stated exception, and only it
    assert _violations("from experiment.session.runner import X\n", "analysis.synthetic")


def test_checker_follows_what_an_import_runs() -> None:
    sources = {
        "analysis.fake": ("from experiment.session.records import parse_row\n", False),
        "experiment.session": ("from experiment.session import runner\n", True),
        "experiment.session.records": ("from experiment.errors import InputError\n", False),
        "experiment.session.runner": ("import experiment.protocol.model\n", False),
    }
    imports = [
        imp
        for name, (src, pkg) in sources.items()
        for imp in imports_of(src, name, is_package=pkg, known=KNOWN)
    ]
    assert not direct_violations(imports)
    found = [v for v in transitive_violations(imports) if v.startswith("analysis.fake")]
    chain = "analysis.fake -> experiment.session -> experiment.session.runner: "
    assert any(v.startswith(chain) for v in found), found
    # a lazy package __init__ breaks the chain
    sources["experiment.session"] = ("def __getattr__(n):\n    from . import runner\n", True)
    imports = [
        imp
        for name, (src, pkg) in sources.items()
        for imp in imports_of(src, name, is_package=pkg, known=KNOWN)
    ]
    assert not [v for v in transitive_violations(imports) if v.startswith("analysis.fake")]


# --------------------------------------------------------------------------- the repository


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return repo_imports()


def test_the_checker_sees_the_repository(imports: list[Import]) -> None:
    """The parse finds the imports that are known to be there (else it checks nothing)."""
    seen = {(i.importer, i.target, i.runs_on_import) for i in imports}
    assert ("analysis.load", "experiment.session.records", True) in seen
    assert ("analysis.load", "experiment.schemas", False) in seen  # inside a function
    assert ("experiment.session.schedule", "experiment.protocol.model", True) in seen
    assert ("experiment.cli", "experiment.commands", False) in seen
    assert {i.importer.split(".")[0] for i in imports} == set(PACKAGES)


def test_no_import_crosses_the_architecture(imports: list[Import]) -> None:
    violations = direct_violations(imports)
    assert not violations, "imports across the architecture's lines:\n" + "\n".join(violations)


def test_importing_a_module_runs_nothing_across_the_lines(imports: list[Import]) -> None:
    violations = transitive_violations(imports)
    assert not violations, "module-level import chains across the lines:\n" + "\n".join(violations)


def test_at_most_8_modules_at_the_top_of_experiment() -> None:
    top = sorted(p.name for p in (REPO / "experiment").glob("*.py"))
    assert 0 < len(top) <= MAX_TOP_LEVEL_MODULES, top


def _lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_no_module_over_700_lines() -> None:
    sizes = {
        str(p.relative_to(REPO)): _lines(p)
        for pkg in PACKAGES
        for p in sorted((REPO / pkg).rglob("*.py"))
    }
    assert sizes["experiment/__init__.py"] > 0  # the walk found the files
    over = {path: n for path, n in sizes.items() if n > MAX_LINES}
    assert not over, f"modules over {MAX_LINES} lines: {over}"
