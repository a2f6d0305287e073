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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiment.errors import VibrotexError
from experiment.resources import shipped_protocols

__all__ = ["DemoOptions", "run", "start_emulator", "model_expectations"]

_MARKER = ".vibrotex-demo"


@dataclass
class DemoOptions:
    """Options of ``vibrotex demo``."""

    participants: int = 8
    protocol: str | None = None
    out_dir: str = "out/demo"
    time_scale: float = 0.25
    emulator_args: tuple[str, ...] = ()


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
    protocol_path: str | Path, cache_dir: str | Path | None = None
) -> list[dict[str, Any]]:
    """For each compressed condition: the observer's D, expected rating and detectability.

    Rows ``{texture, method, level, condition, data_size_ratio, D, expected, control_expected,
    detectable}``; ``implied_acceptable`` rows per texture x method come from
    :meth:`experiment.session.observer.Observer.implied_acceptable`.
    """
    from experiment.protocol.model import load_protocol
    from experiment.session import stimuli as st
    from experiment.session.observer import Observer

    proto = load_protocol(protocol_path)
    prepared = st.prepare(proto, None, cache_dir)
    ids = st.stimulus_ids(proto)
    obs = Observer("model", seed=proto.seed)
    rows = []
    for cond in proto.conditions:
        if cond.is_control:
            continue
        ref, comp = ids[cond.id]
        a, b = prepared[ref].texture, prepared[comp].texture
        rows.append(
            {
                "texture": cond.texture,
                "method": cond.method,
                "condition": cond.id,
                "levels": cond.levels,
                "shift_db": cond.shift_db,
                "data_size_ratio": prepared[comp].data_size_ratio,
                "D": obs.difference(a, b),
                "expected": obs.expected(a, b),
                "control_expected": obs.expected(a, a),
                "detectable": obs.detectable(a, b),
            }
        )
    return rows


def _implied(rows: list[dict[str, Any]]) -> dict[tuple[str, str], str]:
    """Texture x method -> the most compressed level with every gentler one undetectable."""
    out: dict[tuple[str, str], str] = {}
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["texture"], r["method"]), []).append(r)
    for key, rs in groups.items():
        rs.sort(key=lambda r: -r["data_size_ratio"])  # least compressed first
        best = "none acceptable"
        for r in rs:
            if r["detectable"]:
                break
            best = r["condition"].split("/", 1)[1]
        out[key] = best
    return out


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
                device_check=True,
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
        model = model_expectations(protocol)
        implied = _implied(model)
        found = json.loads(table_json.read_text(encoding="utf-8")).get("acceptable", [])
        paper = {
            (a["texture"], a["method"]): (a.get("label") or "none acceptable")
            for a in found
            if a.get("rule") == "paper"
        }
        say("Observer model (D in JNDs; detectable at D >= 1) against the analysis (paper rule):")
        say(
            f"  {'texture':<9} {'method':<17} {'model D per level':<34} {'model implies':<16} analysis"
        )
        for (tex, method), level in sorted(implied.items()):
            ds = ", ".join(
                f"{r['condition'].rsplit('/', 1)[1]} {r['D']:.1f}"
                for r in sorted(model, key=lambda r: -r["data_size_ratio"])
                if (r["texture"], r["method"]) == (tex, method)
            )
            short = level.rsplit("/", 1)[-1]
            say(f"  {tex:<9} {method:<17} {ds:<34} {short:<16} {paper.get((tex, method), '?')}")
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
