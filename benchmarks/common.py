"""Shared helpers of the vibrotex benchmarks: robust timing, tables, provenance, output.

Every ``benchmarks/bench_<area>.py`` may use these. The conventions a benchmark script follows
so that :mod:`benchmarks.run_all` can drive it:

* it runs as ``python -m benchmarks.bench_<area> [--quick] [--json] [--out FILE]`` from the
  repository root (use :func:`bench_parser` for the flags);
* it prints a markdown report (default) or exactly one JSON object (``--json``) on stdout,
  progress on stderr only, and exits 0 (a user error: one line on stderr, exit 2);
* ``--out FILE`` also writes the same text atomically (:func:`emit`);
* the JSON object carries ``"benchmark"`` (its area) and ``"provenance"``
  (:func:`provenance`).

Timing method (:func:`measure`): warm the function up, calibrate a batch of ``number`` calls
lasting at least ``min_batch_s``, time ``repeats`` batches with :func:`time.perf_counter` and
report the median and the minimum of the per-call times. The median resists the bursts of a
shared machine; the minimum is the best case. Quote speed as a ratio against a baseline timed
in the same run (:func:`ratio`), not in absolute seconds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

__all__ = [
    "REPO",
    "IN_CHECKOUT",
    "Timing",
    "measure",
    "Rounds",
    "interleaved",
    "ratio",
    "markdown_table",
    "fmt",
    "provenance",
    "jsonable",
    "emit",
    "check_out",
    "bench_main",
    "bench_parser",
    "shared_dir",
    "Progress",
]

#: Root of the source checkout (the folder that holds ``benchmarks/`` and ``experiment/``). An
#: installed wheel ships this package as ``experiment._benchmarks``; there the folder is the
#: installed ``experiment`` package and :data:`IN_CHECKOUT` is false.
REPO = Path(__file__).resolve().parents[1]

#: True when this file runs from a source checkout (a git work tree), not an installed copy.
IN_CHECKOUT = (REPO / ".git").exists() and (REPO / "pyproject.toml").is_file()


@dataclass(frozen=True)
class Timing:
    """Per-call time of a function: median and minimum over ``repeats`` batches of ``number``."""

    median_s: float
    min_s: float
    repeats: int
    number: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _calibrate(fn: Callable[[], object], min_batch_s: float, max_number: int) -> tuple[int, float]:
    """Smallest ``number`` (about) whose batch of calls lasts ``min_batch_s``; its per-call time."""
    number = 1
    clock = time.perf_counter
    while True:
        t0 = clock()
        for _ in range(number):
            fn()
        elapsed = clock() - t0
        if elapsed >= min_batch_s or number >= max_number:
            return number, elapsed / number
        # aim straight at the target (with margin) instead of doubling blindly
        guess = int(number * 1.2 * min_batch_s / elapsed) if elapsed > 0 else number * 10
        number = min(max_number, max(2 * number, guess))


def _batch(fn: Callable[[], object], number: int) -> float:
    clock = time.perf_counter
    t0 = clock()
    for _ in range(number):
        fn()
    return (clock() - t0) / number


def _check(repeats: int, warmup: int, min_batch_s: float) -> None:
    if repeats < 1 or warmup < 0 or min_batch_s < 0:
        raise ValueError("repeats >= 1, warmup >= 0 and min_batch_s >= 0 are required")


def measure(
    fn: Callable[[], object],
    *,
    repeats: int = 7,
    min_batch_s: float = 0.005,
    warmup: int = 2,
    max_number: int = 1 << 20,
) -> Timing:
    """Time ``fn()`` robustly; see the module docstring for the method.

    Parameters
    ----------
    fn : callable
        Called with no argument; its result is discarded.
    repeats : int
        Number of timed batches (the median is taken over them).
    min_batch_s : float
        Shortest duration of one batch; ``number`` grows until a batch lasts this long, so
        that the timer's resolution and call overhead do not dominate.
    warmup : int
        Untimed calls first (caches, lazy imports, branch predictors).
    max_number : int
        Upper bound of ``number`` (keeps a pathological no-op from looping for ever).
    """
    _check(repeats, warmup, min_batch_s)
    for _ in range(warmup):
        fn()
    number, first = _calibrate(fn, min_batch_s, max_number)
    per_call = [first] + [_batch(fn, number) for _ in range(repeats - 1)]
    return Timing(
        median_s=statistics.median(per_call), min_s=min(per_call), repeats=repeats, number=number
    )


def function_calls(fn: Callable[[], object]) -> int:
    """How many functions one call of ``fn()`` calls, as :func:`sys.setprofile` sees them:
    Python functions and C functions or methods (``np.flatnonzero``, ``arr.sum``, ``len``),
    ``fn`` itself not counted. Operators on arrays and calls of ufunc objects (``np.add``)
    run no profile event and are not among them.

    Unlike a time, the count does not depend on the machine's load: the same inputs through
    the same code give the same count, so it tracks the interpreter's share of the work
    (each call has a fixed cost, whatever it computes) from run to run.
    Warm ``fn`` up first where it fills caches on its first call.
    """
    n = 0

    def count(frame: Any, event: str, arg: Any) -> None:
        nonlocal n
        if event == "call" or event == "c_call":
            n += 1

    previous = sys.getprofile()
    sys.setprofile(count)
    try:
        fn()
    finally:
        sys.setprofile(previous)
    # the events of fn's own frame and of the setprofile call that ends the count
    return n - 2


@dataclass(frozen=True)
class Rounds:
    """Per-call times of several functions timed in interleaved rounds (:func:`interleaved`)."""

    samples: dict[str, list[float]]
    numbers: dict[str, int]

    def timing(self, name: str) -> Timing:
        """Median and minimum per-call time of ``name`` over the rounds."""
        s = self.samples[name]
        return Timing(statistics.median(s), min(s), len(s), self.numbers[name])

    def ratio(self, num: Sequence[str], den: Sequence[str]) -> tuple[float | None, float | None]:
        """Median over rounds of sum(num) / sum(den), and the same ratio of the minima."""
        rounds = len(next(iter(self.samples.values())))
        per_round = [
            ratio(sum(self.samples[n][r] for n in num), sum(self.samples[d][r] for d in den))
            for r in range(rounds)
        ]
        vals = [v for v in per_round if v is not None]
        best = ratio(sum(min(self.samples[n]) for n in num), sum(min(self.samples[d]) for d in den))
        return (statistics.median(vals) if vals else None), best


def interleaved(
    fns: Mapping[str, Callable[[], object]],
    *,
    repeats: int = 7,
    min_batch_s: float = 0.005,
    warmup: int = 2,
    max_number: int = 1 << 20,
) -> Rounds:
    """Time several functions in interleaved rounds: one batch of each per round.

    A ratio taken within a round (:meth:`Rounds.ratio`) compares functions that ran within
    milliseconds of each other, so a shared machine's load, which changes over seconds,
    cancels out of it far better than between separately timed functions.
    """
    _check(repeats, warmup, min_batch_s)
    numbers: dict[str, int] = {}
    samples: dict[str, list[float]] = {}
    for name, fn in fns.items():
        for _ in range(warmup):
            fn()
        numbers[name], first = _calibrate(fn, min_batch_s, max_number)
        samples[name] = []
    for _ in range(repeats):
        for name, fn in fns.items():
            samples[name].append(_batch(fn, numbers[name]))
    return Rounds(samples=samples, numbers=numbers)


def ratio(numerator: float, denominator: float) -> float | None:
    """``numerator / denominator``, or None when it is undefined (zero or non-finite)."""
    if denominator == 0 or not math.isfinite(numerator) or not math.isfinite(denominator):
        return None
    return numerator / denominator


def fmt(value: Any, spec: str = ".3g", *, scale: float = 1.0, none: str = "n/a") -> str:
    """Format a number for a table (``scale`` first); None, NaN and Inf become text."""
    if value is None:
        return none
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if math.isnan(value):
        return none
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return format(value * scale, spec)


def markdown_table(
    columns: Sequence[str], rows: Iterable[Sequence[Any]], *, align: str | None = None
) -> str:
    """A GitHub-flavoured markdown table; ``align`` has one of ``l``/``r`` per column."""
    cols = list(columns)
    body = [[str(c).replace("|", "\\|") for c in row] for row in rows]
    for i, row in enumerate(body):
        if len(row) != len(cols):
            raise ValueError(f"row {i} has {len(row)} cells for {len(cols)} columns")
    align = align or "l" + "r" * (len(cols) - 1)
    if len(align) != len(cols):
        raise ValueError("align needs one letter per column")
    widths = [max([len(c)] + [len(r[i]) for r in body]) for i, c in enumerate(cols)]

    def line(cells: Sequence[str]) -> str:
        out = []
        for cell, w, a in zip(cells, widths, align, strict=True):
            out.append(cell.rjust(w) if a == "r" else cell.ljust(w))
        return "| " + " | ".join(out) + " |"

    rule = (
        "|"
        + "|".join(
            ("-" * (w + 1) + ":") if a == "r" else ("-" * (w + 2))
            for w, a in zip(widths, align, strict=True)
        )
        + "|"
    )
    return "\n".join([line(cols), rule, *(line(r) for r in body)])


def _git(*args: str) -> str | None:
    if not IN_CHECKOUT:  # an installed copy: whatever repository surrounds it is not ours
        return None
    try:
        out = subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _version(module: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(module)
    except PackageNotFoundError:
        return None


def provenance(benchmark: str, argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Where and how a benchmark ran: versions, commit, machine, load, time (UTC), command."""
    from experiment import CODEC_VERSION, __version__

    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        load = None
    return {
        "benchmark": benchmark,
        "vibrotex": __version__,
        "codec_version": CODEC_VERSION,
        "git_commit": commit,
        "git_dirty": None if status is None else bool(status),
        "python": platform.python_version(),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "bitarray": _version("bitarray"),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": load,
        "thread_env": {
            k: os.environ.get(k)
            for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
        },
        "utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": " ".join(argv) if argv is not None else " ".join(sys.argv),
        "timer": "time.perf_counter; median and min of repeated batches",
    }


def jsonable(obj: Any) -> Any:
    """Copy ``obj`` with NaN/Inf floats as None, tuples as lists (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalar
        return jsonable(obj.item())
    return obj


def emit(result: dict[str, Any], report: str, *, as_json: bool, out: str | None) -> str:
    """Print the markdown ``report`` or the JSON of ``result``; also write it to ``out``.

    ``out`` is written atomically (temporary file + :func:`os.replace`). Returns the text.
    """
    from experiment.fileio import atomic_write

    text = json.dumps(jsonable(result), indent=2, allow_nan=False) if as_json else report
    text = text.rstrip("\n") + "\n"
    if out:
        atomic_write(out, text)
    sys.stdout.write(text)
    sys.stdout.flush()
    return text


def check_out(out: str | None) -> None:
    """Raise :class:`~experiment.errors.InputError` now if ``out`` cannot be written later."""
    from experiment.errors import InputError

    if not out:
        return
    p = Path(out)
    if p.is_dir():
        raise InputError("is a folder, not a file", path=p)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise InputError("cannot write: the folder does not exist", path=p)
    if not os.access(parent, os.W_OK):
        raise InputError("cannot write: permission denied", path=p)


def bench_main(
    main: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None
) -> int:
    """Run a benchmark's ``main`` as the ``vibrotex`` CLI does: a user error is one line on
    stderr and exit code 2, never a traceback."""
    from experiment.errors import VibrotexError

    try:
        return main(argv)
    except VibrotexError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def bench_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The flags every benchmark takes: ``--quick``, ``--json``, ``--out FILE``.

    ``--cases PATTERNS`` (hidden) restricts the run to case ids matching comma-separated
    shell patterns, for tests and for timing one case.
    """
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--quick", action="store_true", help="reduced case set and repeats (< 30 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--out", metavar="FILE", help="also write the output to FILE (atomically)")
    p.add_argument("--cases", metavar="PATTERNS", help=argparse.SUPPRESS)
    return p


def shared_dir() -> Path:
    """The shared folder of real recordings' parent: ``$VIBROTEX_SHARED``, else ``<repo>/../shared``
    in a source checkout and ``./shared`` for an installed copy."""
    env = os.environ.get("VIBROTEX_SHARED")
    if env:
        return Path(env)
    return REPO.parent / "shared" if IN_CHECKOUT else Path("shared")


class Progress:
    """A one-line progress display on stderr (only when stderr is a terminal, or forced)."""

    def __init__(self, total: int, *, enabled: bool | None = None, label: str = "") -> None:
        self.total = max(total, 1)
        self.done = 0
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self._t0 = time.perf_counter()

    def step(self, what: str) -> None:
        """Count one unit of work done, described by ``what``."""
        self.done += 1
        if self.enabled:
            elapsed = time.perf_counter() - self._t0
            sys.stderr.write(
                f"\r\x1b[K{self.label}[{self.done}/{self.total}] {elapsed:5.1f} s  {what}"
            )
            sys.stderr.flush()

    def close(self) -> None:
        """Finish the line."""
        if self.enabled:
            sys.stderr.write("\r\x1b[K")
            sys.stderr.flush()
