"""Speed around the codec: the goals of issue 14, each against a baseline timed in the same run.

1. **Stimulus preparation** of each shipped protocol, against ``stimuli x bare DCT + IDCT``
   (orthonormal :func:`scipy.fft.dct` and :func:`scipy.fft.idct` of each stimulus's
   texture, the baseline of the codec benchmark): a cold
   :func:`experiment.session.stimuli.prepare` into an empty cache (goal: at or under 5x) and
   a warm one, every entry found and checked (goal: at or under 1x).
2. **Analysis** of the study of :mod:`benchmarks.bench_analysis` (30 participants x 60
   conditions x 10 repetitions, 18,990 rows): :func:`analysis.load.load_dataset` +
   :func:`analysis.summary.summarize` in this process (goal: at or under 1 s; quoted beside
   ``pandas.read_csv`` of the same files), and ``vibrotex analyze DIR --format json`` as a
   fresh process against a plain script, also a fresh process, that reads the same CSVs with
   pandas, takes participant means and runs :func:`scipy.stats.ttest_rel` per condition
   (:data:`PLAIN_SCRIPT`; goal: at or under 1.5x).
3. **Start-up**: ``vibrotex --help`` and ``vibrotex protocol validate FILE`` (the shipped
   wood protocol) as fresh processes against ``python -c "import numpy"`` (goal: at or under
   2x each).

Functions whose ratio is quoted run in interleaved rounds (:func:`benchmarks.common.interleaved`,
or one process of each per round), and each ratio is the median over the rounds of the
ratio within a round, so the load of the shared machine cancels out as far as it can.
``--quick`` takes fewer rounds (the same study and protocols); ``--cases PARTS`` runs
only the named parts (comma-separated shell patterns over ``startup``, ``stimuli``,
``analysis``), for timing one while working on it. Run
``python -m benchmarks.bench_speed [--quick] [--json] [--out FILE] [--cases PARTS]``.
"""

from __future__ import annotations

import fnmatch
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from itertools import count
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .common import (  # noqa: E402
    IN_CHECKOUT,
    REPO,
    bench_parser,
    emit,
    fmt,
    interleaved,
    markdown_table,
    provenance,
    ratio,
)

#: Goal of each measured figure (issue 14): ratio (or seconds) at or under this.
GOALS = {
    "prepare_cold_vs_dct": 5.0,
    "prepare_warm_vs_dct": 1.0,
    "load_summarize_s": 1.0,
    "analyze_vs_plain_script": 1.5,
    "help_vs_import_numpy": 2.0,
    "validate_vs_import_numpy": 2.0,
}

#: The plain analysis the issue compares ``vibrotex analyze`` with (run as ``python -c``, the
#: dataset folder as its argument): pandas reads the same CSVs, participant means per
#: condition and per texture's control pairs, :func:`scipy.stats.ttest_rel` per condition,
#: one-sided (compressed rated more different), as ``vibrotex analyze`` tests by default.
PLAIN_SCRIPT = """\
import glob, json, sys
import pandas as pd
from scipy import stats
files = sorted(glob.glob(sys.argv[1] + "/data/*_data.csv"))
df = pd.concat([pd.read_csv(f) for f in files], ignore_index=True)
df = df[(df["status"] == "completed") & ~df["is_practice"].astype(bool)]
means = df.groupby(["condition", "subject"])["rating"].mean()
ref = df[df["is_control"].astype(bool)].groupby(["texture", "subject"])["rating"].mean()
out = {}
for c, t in df.loc[~df["is_control"].astype(bool), ["condition", "texture"]].drop_duplicates(
).itertuples(index=False):
    x, y = means[c].align(ref[t], join="inner")
    r = stats.ttest_rel(x, y, alternative="greater")
    out[c] = [float(r.statistic), float(r.pvalue)]
json.dump(out, sys.stdout)
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    if IN_CHECKOUT:  # the checkout importable in the child, as run_all does
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    return env


def vibrotex_command() -> list[str]:
    """The ``vibrotex`` console script beside this interpreter, else ``python -m experiment.cli``."""
    script = Path(sys.executable).with_name("vibrotex")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "experiment.cli"]


def _process(argv: Sequence[str], env: dict[str, str]) -> float:
    """Run ``argv`` to completion (stdout discarded); its wall time in seconds."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        list(argv), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, check=False
    )
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (proc.stderr.decode(errors="replace").strip().splitlines() or ["?"])[-1]
        raise RuntimeError(f"{' '.join(argv[:4])} ... exited {proc.returncode}: {last}")
    return elapsed


def process_rounds(
    commands: dict[str, Sequence[str]], rounds: int, warmup: int = 1
) -> dict[str, list[float]]:
    """Wall times of fresh processes, one of each command per round (interleaved)."""
    env = _env()
    for argv in commands.values():
        for _ in range(warmup):  # page cache, .pyc files
            _process(argv, env)
    out: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(rounds):
        for name, argv in commands.items():
            out[name].append(_process(argv, env))
    return out


def round_ratio(samples: dict[str, list[float]], num: str, den: str) -> float | None:
    """Median over rounds of ``num / den`` within each round."""
    vals = [ratio(a, b) for a, b in zip(samples[num], samples[den], strict=True)]
    kept = [v for v in vals if v is not None]
    return statistics.median(kept) if kept else None


def _goal(key: str, value: float | None, what: str, baseline: str) -> dict[str, Any]:
    target = GOALS[key]
    return {
        "goal": key,
        "what": what,
        "baseline": baseline,
        "value": value,
        "target": target,
        "met": value is not None and value <= target,
    }


# --------------------------------------------------------------------------- stimuli
def stimuli_part(rounds: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Cold and warm :func:`prepare` of every shipped protocol against its bare transforms."""
    from scipy import fft as sfft

    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols
    from experiment.session.stimuli import prepare, stimulus_ids

    rows, goals = [], []
    for name, path in shipped_protocols().items():
        proto = load_protocol(path)
        if proto.task != "rating":  # a threshold task prepares nothing
            continue
        ids = stimulus_ids(proto)  # synthesises the textures once, before timing
        jobs = {}
        for c in proto.conditions:
            ref, comp = ids[c.id]
            jobs[ref] = c.texture
            jobs[comp] = c.texture
        signals = [proto.load_texture(t).values for t in jobs.values()]

        def bare(signals: list[Any] = signals) -> None:
            for x in signals:
                sfft.idct(sfft.dct(x, type=2, norm="ortho"), type=2, norm="ortho")

        with tempfile.TemporaryDirectory(prefix="vibrotex-bench-speed-") as tmp:
            fresh = count()
            warm_dir = Path(tmp) / "warm"
            prepare(proto, None, warm_dir)

            def cold(proto: Any = proto, tmp: str = tmp, fresh: Any = fresh) -> None:
                prepare(proto, None, Path(tmp) / f"cold{next(fresh)}")

            def warm(proto: Any = proto, d: Path = warm_dir) -> None:
                prepare(proto, None, d)

            r = interleaved(
                {"bare": bare, "cold": cold, "warm": warm},
                repeats=rounds,
                warmup=1,
                min_batch_s=0.02,
                max_number=64,
            )
        cold_ratio = r.ratio(["cold"], ["bare"])[0]
        warm_ratio = r.ratio(["warm"], ["bare"])[0]
        rows.append(
            {
                "protocol": name,
                "stimuli": len(jobs),
                "samples": int(signals[0].size) if signals else 0,
                "bare_dct_idct_s": r.timing("bare").median_s,
                "cold_s": r.timing("cold").median_s,
                "warm_s": r.timing("warm").median_s,
                "cold_vs_dct": cold_ratio,
                "warm_vs_dct": warm_ratio,
                "cold_vs_dct_best": r.ratio(["cold"], ["bare"])[1],
                "warm_vs_dct_best": r.ratio(["warm"], ["bare"])[1],
            }
        )
        base = f"{len(jobs)} stimuli x bare DCT + IDCT"
        goals.append(_goal("prepare_cold_vs_dct", cold_ratio, f"{name}: cold prepare", base))
        goals.append(_goal("prepare_warm_vs_dct", warm_ratio, f"{name}: warm prepare", base))
    return rows, goals


# --------------------------------------------------------------------------- analysis
def analysis_part(rounds: int, vibrotex: list[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The large study: load + summarize in process, and analyze against the plain script
    (two fresh processes of seconds a round), ``rounds`` rounds each: the medians of an
    absolute goal and of a ratio near its target want them (with 3 rounds the ratio moved
    between 1.15 and 1.50 in quiet runs)."""
    import pandas as pd

    from analysis.load import load_dataset
    from analysis.summary import summarize

    from .bench_analysis import write_study

    with tempfile.TemporaryDirectory(prefix="vibrotex-bench-speed-") as tmp:
        root = Path(tmp) / "ds"
        rows = write_study(root, 30, 10)
        files = sorted((root / "data").glob("*_data.csv"))
        r = interleaved(
            {
                "read_csv": lambda: [pd.read_csv(f) for f in files],
                "load_summarize": lambda: summarize(load_dataset(root)),
            },
            repeats=rounds,
            warmup=1,
            min_batch_s=0.0,
            max_number=1,
        )
        procs = process_rounds(
            {
                "plain_script": [sys.executable, "-c", PLAIN_SCRIPT, str(root)],
                "analyze": [*vibrotex, "analyze", str(root), "--format", "json", "-q"],
            },
            rounds,
        )
    in_process = r.timing("load_summarize").median_s
    vs_script = round_ratio(procs, "analyze", "plain_script")
    part = {
        "trial_rows": rows,
        "files": len(files),
        "read_csv_s": r.timing("read_csv").median_s,
        "load_summarize_s": in_process,
        "load_summarize_min_s": r.timing("load_summarize").min_s,
        "load_summarize_vs_read_csv": r.ratio(["load_summarize"], ["read_csv"])[0],
        "plain_script_s": statistics.median(procs["plain_script"]),
        "analyze_s": statistics.median(procs["analyze"]),
        "analyze_vs_plain_script": vs_script,
    }
    goals = [
        _goal(
            "load_summarize_s",
            in_process,
            f"load + summarize of {rows} rows, in process (seconds)",
            "1 s (absolute, as the issue sets it)",
        ),
        _goal(
            "analyze_vs_plain_script",
            vs_script,
            "vibrotex analyze DIR --format json, fresh process",
            "plain pandas + scipy script, fresh process",
        ),
    ]
    return part, goals


# --------------------------------------------------------------------------- start-up
def startup_part(rounds: int, vibrotex: list[str]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``vibrotex --help`` and ``protocol validate`` against ``python -c "import numpy"``."""
    from experiment.resources import shipped_protocols

    wood = str(shipped_protocols()["okamoto2013-wood"])
    procs = process_rounds(
        {
            "import_numpy": [sys.executable, "-c", "import numpy"],
            "help": [*vibrotex, "--help"],
            "validate": [*vibrotex, "protocol", "validate", wood],
        },
        rounds,
    )
    part = {name: statistics.median(times) for name, times in procs.items()}
    part["help_vs_import_numpy"] = round_ratio(procs, "help", "import_numpy")
    part["validate_vs_import_numpy"] = round_ratio(procs, "validate", "import_numpy")
    base = 'python -c "import numpy", fresh process'
    goals = [
        _goal("help_vs_import_numpy", part["help_vs_import_numpy"], "vibrotex --help", base),
        _goal(
            "validate_vs_import_numpy",
            part["validate_vs_import_numpy"],
            "vibrotex protocol validate okamoto2013-wood.yaml",
            base,
        ),
    ]
    return part, goals


#: The parts of the benchmark, in the order they run (``--cases`` picks some of them).
PARTS = ("startup", "stimuli", "analysis")


def run(
    quick: bool,
    progress: Callable[[str], None] | None = None,
    parts: Sequence[str] = PARTS,
) -> dict[str, Any]:
    """The ``parts`` (every one by default); the result object (``goals``: one entry per
    measured goal; a part not run is None, or no rows for ``stimuli``)."""
    rounds = 3 if quick else 7
    say = progress or (lambda _msg: None)
    vibrotex = vibrotex_command()
    startup: dict[str, Any] | None = None
    analysis: dict[str, Any] | None = None
    stim: list[dict[str, Any]] = []
    g1: list[dict[str, Any]] = []
    g2: list[dict[str, Any]] = []
    g3: list[dict[str, Any]] = []
    if "startup" in parts:
        say("start-up")
        startup, g3 = startup_part(rounds, vibrotex)
    if "stimuli" in parts:
        say("stimuli")
        stim, g1 = stimuli_part(rounds)
    if "analysis" in parts:
        say("analysis")
        analysis, g2 = analysis_part(rounds, vibrotex)
    goals = g1 + g2 + g3
    return {
        "benchmark": "speed",
        "provenance": provenance("speed"),
        "rounds": rounds,
        "vibrotex_command": " ".join(Path(a).name if i == 0 else a for i, a in enumerate(vibrotex)),
        "stimuli": stim,
        "analysis": analysis,
        "startup": startup,
        "goals": goals,
        "all_met": all(g["met"] for g in goals),
    }


def _value(g: dict[str, Any]) -> str:
    if g["value"] is None:
        return "n/a"
    unit = " s" if g["goal"].endswith("_s") else " x"
    return f"{g['value']:.2f}{unit}"


def report_markdown(r: dict[str, Any]) -> str:
    """The markdown report of a result object (also of one read back from its JSON)."""
    goals = [
        [
            g["what"],
            g["baseline"],
            _value(g),
            f"<= {g['target']:g}{' s' if g['goal'].endswith('_s') else ' x'}",
            "met" if g["met"] else "**not met**",
        ]
        for g in r["goals"]
    ]
    stim = [
        [
            p["protocol"],
            p["stimuli"],
            fmt(p["bare_dct_idct_s"]),
            fmt(p["cold_s"]),
            fmt(p["warm_s"]),
            fmt(p["cold_vs_dct"], ".2f"),
            fmt(p["warm_vs_dct"], ".2f"),
        ]
        for p in r["stimuli"]
    ]
    a, s = r["analysis"], r["startup"]
    met = sum(g["met"] for g in r["goals"])
    head = (
        "# Speed benchmark (issue 14)\n\n"
        f"{met} of {len(r['goals'])} goals met; ratios are medians over {r['rounds']} "
        "interleaved rounds of the ratio within a round.\n\n"
        + markdown_table(["measured", "against", "value", "goal", ""], goals, align="llrrl")
    )
    if a is None or s is None or not r["stimuli"]:  # a run of some parts only (--cases)
        return head + "\n\n" + "\n".join(_part_lines(r)) + "\n"
    return (
        head
        + "\n\n## Stimulus preparation (seconds)\n\n"
        + markdown_table(
            [
                "protocol",
                "stimuli",
                "bare DCT + IDCT",
                "cold prepare",
                "warm prepare",
                "cold / DCT",
                "warm / DCT",
            ],
            stim,
            align="lrrrrrr",
        )
        + f"\n\n## Analysis\n\n{a['trial_rows']} trial rows in {a['files']} files: "
        f"pandas.read_csv {fmt(a['read_csv_s'])} s, load + summarize {fmt(a['load_summarize_s'])}"
        f" s ({fmt(a['load_summarize_vs_read_csv'], '.1f')} x read_csv); fresh processes: "
        f"plain script {fmt(a['plain_script_s'])} s, `vibrotex analyze --format json` "
        f"{fmt(a['analyze_s'])} s.\n\n## Start-up\n\nFresh processes (`{r['vibrotex_command']}`): "
        f'`python -c "import numpy"` {fmt(s["import_numpy"])} s, `--help` {fmt(s["help"])} s, '
        f"`protocol validate` {fmt(s['validate'])} s.\n"
    )


def _part_lines(r: dict[str, Any]) -> list[str]:
    """One line of figures per part that ran (the report of a ``--cases`` run)."""
    out = [
        f"- stimuli, {p['protocol']}: cold {fmt(p['cold_s'])} s, warm {fmt(p['warm_s'])} s"
        for p in r["stimuli"]
    ]
    if r["analysis"] is not None:
        a = r["analysis"]
        out.append(
            f"- analysis: read_csv {fmt(a['read_csv_s'])} s, load + summarize "
            f"{fmt(a['load_summarize_s'])} s (best {fmt(a['load_summarize_min_s'])} s), "
            f"plain script {fmt(a['plain_script_s'])} s, analyze {fmt(a['analyze_s'])} s"
        )
    if r["startup"] is not None:
        out.append("- start-up: " + ", ".join(f"{k} {fmt(v)}" for k, v in r["startup"].items()))
    return out


def _parts(patterns: str | None) -> tuple[str, ...]:
    """The parts whose names match one of the comma-separated shell ``patterns`` (all
    without ``--cases``); ValueError for a pattern that matches none."""
    if patterns is None:
        return PARTS
    wanted = [p.strip() for p in patterns.split(",") if p.strip()]
    bad = [w for w in wanted if not any(fnmatch.fnmatchcase(name, w) for name in PARTS)]
    if bad or not wanted:
        raise ValueError(f"--cases {patterns!r}: the parts are {', '.join(PARTS)}")
    return tuple(n for n in PARTS if any(fnmatch.fnmatchcase(n, w) for w in wanted))


def main(argv: list[str] | None = None) -> int:
    parser = bench_parser("bench_speed", __doc__.splitlines()[0])
    args = parser.parse_args(argv)
    try:
        parts = _parts(args.cases)
    except ValueError as exc:
        parser.error(str(exc))  # one line, exit 2

    def say(msg: str) -> None:
        if sys.stderr.isatty():
            print(f"bench_speed: {msg} ...", file=sys.stderr, flush=True)

    r = run(args.quick, say, parts)
    emit(r, report_markdown(r), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
