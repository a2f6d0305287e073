"""``vibrotex demo``: the whole study, end to end, with no hardware.

1. Start the device emulator in its own process (``vibrotex emulator --listen 127.0.0.1:0``)
   and read its URL from the first line it prints.
2. Run ``protocols/demo.yaml`` for several simulated participants
   (:class:`experiment.session.observer.Observer`) through the real serial driver (over TCP), the real
   runner and the real storage, with the same preflight as ``vibrotex run``.
3. Analyse the Psych-DS dataset with ``vibrotex analyze`` (the analysis package's entry point)
   and write the significance table (Markdown, JSON) and the plot.
4. Print the table, the levels the observer model implies (to compare with what the analysis
   found), and where the data and plots are.

Presentation durations are multiplied by ``time_scale`` (0.25 by default) so that the demo
takes well under two minutes; the device still receives every select/play/stop.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import select
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from experiment.errors import VibrotexError
from experiment.resources import shipped_protocols

__all__ = [
    "DemoOptions",
    "compare_with_analysis",
    "demo_results",
    "implied_levels",
    "model_expectations",
    "run",
    "start_emulator",
]

_MARKER = ".vibrotex-demo"


@dataclass
class DemoOptions:
    """Options of ``vibrotex demo``."""

    participants: int = 8
    protocol: str | None = None
    out_dir: str = "out/demo"
    time_scale: float = 0.25
    emulator_args: tuple[str, ...] = ()
    results_json: str | None = None
    #: run the device check before every session (False: before the first one only)
    check_every_session: bool = True


def _emulator_command(extra: tuple[str, ...]) -> list[str]:
    """``vibrotex emulator`` if that subcommand exists, else the emulator module directly."""
    from experiment.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    if "emulator" in sub.choices:
        return [
            sys.executable,
            "-m",
            "experiment.cli",
            "emulator",
            "--listen",
            "127.0.0.1:0",
            *extra,
        ]
    code = (
        "from experiment.display.emulator import EmulatorCore, EmulatorConfig, serve_tcp\n"
        "serve_tcp(EmulatorCore(EmulatorConfig()), '127.0.0.1', 0, "
        "announce=lambda s: print(s, flush=True))\n"
    )
    return [sys.executable, "-c", code]


def start_emulator(
    extra: tuple[str, ...] = (), *, timeout_s: float = 15.0
) -> tuple[subprocess.Popen, str]:
    """Start the emulator in its own process; return it and its ``socket://`` URL."""
    cmd = _emulator_command(extra)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline().strip() if ready else ""
    if not line.startswith("socket://"):
        proc.kill()
        err = proc.stderr.read() if proc.stderr else ""
        raise VibrotexError(
            f"the emulator did not start (first line {line!r}; {err.strip()[-200:]!r})"
        )
    return proc, line


def _prepare_out(out: Path) -> Path:
    """Use ``out`` for a fresh demo: new, empty, or a previous demo's (whose files are replaced)."""
    if out.exists():
        if not out.is_dir():
            raise VibrotexError("exists and is not a directory", path=out)
        if any(out.iterdir()) and not (out / _MARKER).exists():
            raise VibrotexError(
                "is not empty and was not made by vibrotex demo; choose another --out", path=out
            )
        for name in ("dataset", "significance.md", "significance.json", "plots"):
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / _MARKER).write_text("made by vibrotex demo; its files are replaced on the next run\n")
    return out


def model_expectations(
    protocol_path: str | Path,
    cache_dir: str | Path | None = None,
    *,
    participants: int = 8,
    design: Any = None,
) -> list[dict[str, Any]]:
    """For each compressed condition: what the observer model expects the analysis to find.

    Rows ``{texture, method, condition, levels, shift_db, data_size_ratio, D, S, expected,
    control_expected, mean_difference, predicted_p, detectable}`` for ``participants``
    simulated participants and the protocol's design
    (:class:`experiment.session.detection.Design`): ``predicted_p`` is the one-sided paired
    t-test's expected p (:meth:`~experiment.session.observer.Observer.predicted_p`);
    :func:`implied_levels` applies the correction and the paper rule.
    """
    from experiment.protocol.model import load_protocol
    from experiment.session import stimuli as st
    from experiment.session.detection import Design
    from experiment.session.observer import Observer, felt

    proto = load_protocol(protocol_path)
    design = design or Design.from_protocol(proto, participants)
    prepared = st.prepare(proto, None, cache_dir)
    ids = st.stimulus_ids(proto)
    obs = Observer("model", seed=proto.seed)
    rows = []
    for cond in proto.conditions:
        if cond.is_control:
            continue
        ref, comp = ids[cond.id]
        a, b = prepared[ref].texture, prepared[comp].texture
        d = obs.difference(a, b)
        p = obs.predicted_p(a, b, design)
        rows.append(
            {
                "texture": cond.texture,
                "method": cond.method,
                "condition": cond.id,
                "levels": cond.levels,
                "shift_db": cond.shift_db,
                "data_size_ratio": prepared[comp].data_size_ratio,
                "D": d,
                "S": felt(d, obs.params),
                "expected": obs.expected(a, b),
                "control_expected": obs.expected(a, a),
                "mean_difference": obs.expected_difference(a, b, design),
                "predicted_p": p,
                "detectable": p < design.alpha,
            }
        )
    return rows


def implied_levels(
    rows: list[dict[str, Any]], alpha: float = 0.05, correction: str = "holm"
) -> dict[tuple[str, str], str]:
    """Texture x method -> the acceptable level the model implies, by the analysis's rule.

    The rows' predicted p's are adjusted over the levels of each texture x method with
    ``correction`` and the paper rule of :mod:`analysis.acceptable` is applied (the most
    compressed level with it and every milder level not significant). The label is the
    analysis's (``L = 14``, ``b0 = 4 dB``), or ``"none acceptable"``.
    """
    from analysis.acceptable import LevelEvidence, paper_rule
    from analysis.multicomp import adjust
    from analysis.summary import level_label

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["texture"], r["method"]), []).append(r)
    out: dict[tuple[str, str], str] = {}
    for key, rs in groups.items():
        adj = adjust([r["predicted_p"] for r in rs], correction)
        evidence = [
            LevelEvidence(
                r["condition"],
                level_label(r["method"], r["levels"], r["shift_db"]),
                r["levels"],
                r["shift_db"],
                r["data_size_ratio"],
                float(pa),
                float("nan"),
            )
            for r, pa in zip(rs, adj, strict=True)
        ]
        result = paper_rule(key[0], key[1], evidence, alpha)
        out[key] = result.label or "none acceptable"
    return out


def compare_with_analysis(
    protocol: str | Path, significance_json: str | Path, participants: int
) -> dict[str, Any]:
    """The model's implied levels next to the analysis's (paper rule), as data and text.

    Returns ``{"design", "rows", "families", "agree", "text"}``: ``families`` lists per
    texture x method the model's predicted p per level, its implied level and the
    analysis's; ``agree`` is True when they are the same for every family.
    """
    from experiment.protocol.model import load_protocol
    from experiment.session.detection import Design

    doc = json.loads(Path(significance_json).read_text(encoding="utf-8"))
    # the analysis's own test: one-sided unless its settings say otherwise (an analysis
    # without the "alternative" setting tested two-sided)
    alternative = doc.get("settings", {}).get("alternative", "two-sided")
    design = replace(
        Design.from_protocol(load_protocol(protocol), participants), alternative=alternative
    )
    model = model_expectations(protocol, participants=participants, design=design)
    implied = implied_levels(model, design.alpha, design.correction)
    found = doc.get("acceptable", [])
    paper = {
        (a["texture"], a["method"]): (a.get("label") or "none acceptable")
        for a in found
        if a.get("rule") == "paper"
    }
    families = []
    lines = [
        f"Observer model ({design.alternative} paired t-test at alpha = {design.alpha:g}, "
        f"{design.correction}, paper rule; n = {participants}) against the analysis (paper rule):",
        f"  {'texture':<9} {'method':<10} {'model implies':<16} {'analysis':<16} "
        "model's predicted p per level",
    ]
    for (tex, method), level in sorted(implied.items()):
        rs = sorted(
            (r for r in model if (r["texture"], r["method"]) == (tex, method)),
            key=lambda r: -r["data_size_ratio"],
        )
        ps = ", ".join(f"{r['condition'].rsplit('/', 1)[1]} {r['predicted_p']:.2g}" for r in rs)
        found_level = paper.get((tex, method), "?")
        families.append(
            {
                "texture": tex,
                "method": method,
                "levels": [
                    {k: r[k] for k in ("condition", "D", "S", "mean_difference", "predicted_p")}
                    for r in rs
                ],
                "model_implies": level,
                "analysis_finds": found_level,
            }
        )
        lines.append(f"  {tex:<9} {method:<10} {level:<16} {found_level:<16} {ps}")
    agree = all(f["model_implies"] == f["analysis_finds"] for f in families)
    lines.append(
        "  the model's levels and the analysis's agree"
        if agree
        else "  the model's levels and the analysis's DISAGREE (see the predicted p's)"
    )
    return {
        "design": {
            "participants": design.participants,
            "repetitions": design.repetitions,
            "controls": design.controls,
            "alpha": design.alpha,
            "correction": design.correction,
            "alternative": design.alternative,
        },
        "families": families,
        "agree": agree,
        "text": "\n".join(lines),
    }


def demo_results(
    significance_md: str | Path, comparison: dict[str, Any], participants: int, protocol: str
) -> dict[str, Any]:
    """What the documentation shows of a demo run (``docs/demo-results.json``).

    ``markdown`` is the significance tables of the run (without the provenance comment,
    which holds the time and the paths) and the model comparison; ``comparison`` the data.
    Nothing in it depends on the time, the machine's speed or the output folder, so a test
    can run the demo again and require the same text.
    """
    text = Path(significance_md).read_text(encoding="utf-8")
    body = [ln for ln in text.splitlines() if not ln.startswith("<!-- provenance:")]
    body = [("##" + ln) if ln.startswith("#") else ln for ln in body]  # below the page title
    name = Path(protocol).stem
    md = [
        f"`vibrotex demo --participants {participants}` (protocol `{name}`, simulated "
        "participants, the emulator over TCP), then `vibrotex analyze`:",
        "",
        *body,
        "",
        "### The observer model against the analysis",
        "",
        "```",
        comparison["text"],
        "```",
        "",
    ]
    return {
        "format": "vibrotex-demo-results/1",
        "participants": participants,
        "protocol": name,
        "comparison": {k: v for k, v in comparison.items() if k != "text"},
        "markdown": "\n".join(md),
    }


def run(opts: DemoOptions, *, out_stream: Any = None) -> int:
    """Run the demo; return the exit code."""
    from experiment.session.orchestrate import RunOptions, run_protocol

    say_to = out_stream or sys.stdout

    def say(text: str = "", end: str = "\n") -> None:
        say_to.write(text + end)
        say_to.flush()

    tty = bool(getattr(say_to, "isatty", lambda: False)())
    t0 = time.monotonic()
    protocol = opts.protocol or str(shipped_protocols()["demo"])
    out = _prepare_out(Path(opts.out_dir))
    data_dir = out / "dataset"
    say(f"vibrotex demo: {opts.participants} simulated participants, protocol {protocol}")
    say("[1/4] starting the device emulator in its own process ...")
    proc, url = start_emulator(opts.emulator_args)
    say(f"      emulator pid {proc.pid} at {url}")
    try:
        say(f"[2/4] running sessions through the driver and storage into {data_dir}")
        for i in range(1, opts.participants + 1):
            pid = f"P{i:02d}"
            t_p = time.monotonic()

            def progress(done: int, total: int, pid: str = pid) -> None:
                if tty:
                    say(f"\r      {pid}: trial {done}/{total}", end="")

            sink = io.StringIO()
            ropts = RunOptions(
                protocol=protocol,
                participant=pid,
                session=1,
                device=url,
                responses="simulated",
                data_dir=str(data_dir),
                time_scale=opts.time_scale,
                device_check=opts.check_every_session or i == 1,
                max_reconnects=30,
                verbose=(i == 1),
                on_trial=progress,
            )
            result = run_protocol(ropts, out=sink)
            if i == 1:
                for line in sink.getvalue().splitlines():
                    if line.startswith(("preflight", "  [")):
                        say("      " + line)
            msg = (
                f"      {pid}: {result.status}, {result.completed} trials, "
                f"{result.uploads.get('count', 0)} uploads, {time.monotonic() - t_p:.1f} s"
            )
            say(("\r" if tty else "") + msg + ("\x1b[K" if tty else ""))
            if result.status != "completed":
                raise VibrotexError(f"session of {pid} did not complete ({result.status})")
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()
            proc.wait()
    say("[3/4] analysing the dataset (vibrotex analyze) ...")
    from experiment.cli import main as cli_main

    table_md = out / "significance.md"
    table_json = out / "significance.json"
    plots = out / "plots"
    plots.mkdir(exist_ok=True)
    plot_png = plots / "dissimilarity.png"
    rc = cli_main(
        [
            "analyze",
            str(data_dir),
            "--format",
            "markdown",
            "--out",
            str(table_md),
            "--plot",
            str(plot_png),
            "--quiet",
        ]
    )
    if rc != 0:
        raise VibrotexError(f"the analysis failed (exit {rc})")
    rc = cli_main(
        ["analyze", str(data_dir), "--format", "json", "--out", str(table_json), "--quiet"]
    )
    if rc != 0:
        raise VibrotexError(f"the JSON analysis failed (exit {rc})")
    say("[4/4] results")
    say()
    say(table_md.read_text(encoding="utf-8").rstrip())
    say()
    try:
        comparison = compare_with_analysis(protocol, table_json, opts.participants)
        say(comparison["text"])
        (out / "model-comparison.json").write_text(
            json.dumps(comparison, indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
        if opts.results_json:
            doc = demo_results(table_md, comparison, opts.participants, protocol)
            from experiment.fileio import atomic_write

            atomic_write(opts.results_json, (json.dumps(doc, indent=2) + "\n").encode())
            say(f"results for the documentation: {opts.results_json}")
    except Exception as exc:  # noqa: BLE001 - the comparison is a bonus, not the demo
        say(f"  (model comparison unavailable: {exc})")
    say()
    pngs = sorted(str(p) for p in plots.glob("*") if p.suffix.lower() in (".png", ".svg"))
    say(
        f"data:   {data_dir}{os.sep}  (Psych-DS: dataset_description.json, data/*_data.csv, "
        "*_journal.jsonl, *_session.json)"
    )
    say(f"tables: {table_md}, {table_json}")
    say(f"plots:  {', '.join(pngs) if pngs else plots}")
    say(f"done in {time.monotonic() - t0:.1f} s")
    return 0
