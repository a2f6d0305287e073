"""Benchmark of the display driver against the emulator, per transport.

Usage: ``python -m benchmarks.bench_device [--quick] [--json] [--out FILE]`` (or
``python benchmarks/bench_device.py ...``); see :mod:`benchmarks.common` for the conventions.

For each transport (in-process ``loop://``, TCP and a pty to a ``vibrotex emulator``
process, and TCP with 5 % drops and 5 % corruption) it reports the figures of
``vibrotex device check`` (command round trip, position-to-output latency p50/p99/max,
missed deadlines, retries) and the upload time of one stimulus: the scene-sized table
(8,000 samples, 16 kB) and the raw 20,000-sample profile (40 kB). Over TCP it also times the
upload of every stimulus of each shipped protocol (``protocols/*.yaml``), per protocol. It also measures what
*streaming* from the host would cost: the time from a position sample on the device to the
moment a host reply to that sample's telemetry reaches the device, plus the device's output
buffer. The requirement is p99 < 40 ms (Okamoto et al., IEEE ToH 2009); the design goal
1 ms.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from experiment.codec.textures import Texture  # noqa: E402
from experiment.display import messages as m  # noqa: E402
from experiment.display.device_check import run_check, summarize_ms  # noqa: E402
from experiment.display.serial_link import SerialDisplay  # noqa: E402
from experiment.display.table import DisplayTable, make_table  # noqa: E402

from .common import bench_main, bench_parser, check_out, emit, provenance  # noqa: E402


def start_emulator(*args: str) -> tuple[str, subprocess.Popen]:
    p = subprocess.Popen(
        [sys.executable, "-m", "experiment.cli", "emulator", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    ready, _, _ = select.select([p.stdout], [], [], 20)
    if not ready:
        p.kill()
        raise RuntimeError("emulator did not start")
    return p.stdout.readline().strip(), p


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        v = fh.read().rsplit(")", 1)[1].split()
    return (int(v[11]) + int(v[12])) / os.sysconf("SC_CLK_TCK")


def tables() -> dict[str, DisplayTable]:
    rng = np.random.default_rng(0)
    tex = Texture(np.cumsum(rng.standard_normal(20000)) * 0.01, dx_um=0.5, name="walk")
    scene = make_table(tex, v_min_mm_s=10, v_max_mm_s=200)
    raw = DisplayTable(
        np.rint(tex.values / np.abs(tex.values).max() * 32000).astype(np.int16),
        0.5,
        1e-4,
        name="raw",
        meta={"raw_bytes": 40000},
    )
    return {"scene 8000 smp": scene, "raw 20000 smp": raw}


def streaming_latency(url: str, n: int) -> dict:
    """Position sample -> host sees it -> host command reaches the device (+ output buffer)."""
    d = SerialDisplay(url)
    caps = d.open()
    try:
        d.upload(0, tables()["scene 8000 smp"])
        d.select(0)
        d.set_telemetry(30)  # 100 Hz of records
        d.play()
        lat = []
        fs, buf = caps["refresh_hz"], caps["deadline_us"] / 1e6
        end = time.monotonic() + 30
        while len(lat) < n and time.monotonic() < end:
            d.link.pump(0.0)  # one read: returns as soon as bytes arrive
            rec = d.link.take_telemetry()
            if not rec.size:
                continue
            k = int(rec["index"][-1])
            st = d.link.request(m.GetStatus())
            if isinstance(st, m.StatusReport):
                t_dev = st.uptime_us / 1e6
                k_full = k + ((int(t_dev * fs) - k) >> 32 << 32)  # undo u32 wrap
                lat.append(t_dev - k_full / fs + buf)
        d.set_telemetry(0)
        d.stop()
    finally:
        d.close()
    return summarize_ms(np.asarray(lat))


def upload_times(url: str, repeats: int) -> dict:
    d = SerialDisplay(url)
    d.open()
    out = {}
    try:
        for name, tab in tables().items():
            secs = [d.upload(0, tab)["seconds"] for _ in range(repeats)]
            out[name] = float(np.median(secs) * 1000.0)
    finally:
        d.close()
    return out


def protocol_upload_times(url: str, repeats: int) -> list[dict]:
    """Upload every stimulus of each shipped protocol once, as a session's preflight does.

    The tables come from :func:`experiment.session.stimuli.prepare` (the default stimulus cache), so
    they have the sizes a real session uploads. Slots are reused round-robin, as the runner does
    when a protocol has more stimuli than the device has slots. Reports the median over
    ``repeats`` of the total time, with the stimulus count and bytes.
    """
    from experiment.protocol.model import load_protocol
    from experiment.resources import shipped_protocols
    from experiment.session import stimuli as st

    d = SerialDisplay(url)
    caps = d.open()
    slots = max(1, int(caps["slots"]))
    out = []
    try:
        for path in shipped_protocols().values():
            proto = load_protocol(path)
            if proto.task != "rating":  # a threshold task's bursts are made in the session
                continue
            tabs = [s.table for s in st.prepare(proto, None, None).values()]
            secs = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                for i, tab in enumerate(tabs):
                    d.upload(i % slots, tab)
                secs.append(time.perf_counter() - t0)
            out.append(
                {
                    "protocol": path.stem,
                    "stimuli": len(tabs),
                    "bytes": int(sum(t.nbytes for t in tabs)),
                    "ms": float(np.median(secs) * 1000.0),
                }
            )
    finally:
        d.close()
    return out


def bench(quick: bool) -> list[dict]:
    samples = 300 if quick else 2000
    rows = []
    configs = [
        ("loop://", None, ()),
        ("tcp", "tcp", ()),
        ("pty", "pty", ()),
        ("tcp 5% drop + 5% corrupt", "tcp", ("--drop-rate", "0.05", "--corrupt-rate", "0.05")),
    ]
    for label, kind, extra in configs:
        proc = None
        if kind is None:
            url = "loop://"
        else:
            where = ("--pty",) if kind == "pty" else ("--listen", "127.0.0.1:0")
            url, proc = start_emulator(*where, *extra)
        print(f"bench: {label} ...", file=sys.stderr, flush=True)
        try:
            c0 = cpu_seconds(proc.pid) if proc else 0.0
            t0 = time.monotonic()
            r = run_check(url, samples=samples).as_dict()
            elapsed = time.monotonic() - t0
            cpu = (cpu_seconds(proc.pid) - c0) / elapsed * 100 if proc else None
            up = upload_times(url, 3 if quick else 10)
            stream = streaming_latency(url, 50 if quick else 300) if not extra else None
        finally:
            if proc:
                proc.terminate()
                proc.wait(5)
        rows.append(
            {
                "transport": label,
                "command_rtt_ms": r["command_rtt_ms"],
                "position_to_output_ms": r["position_to_output_ms"],
                "missed_deadlines": r["missed_deadlines"],
                "refreshes": r["refreshes"],
                "retries": r["retries"],
                "upload_ms": up,
                "streaming_ms": stream,
                "emulator_cpu_percent": cpu,
                "passed": r["passed"],
            }
        )
    return rows


def markdown(rows: list[dict]) -> str:
    def f(x):
        return "-" if x is None else f"{x:.2f}"

    out = [
        "| transport | RTT p50/p99/max ms | pos->out p50/p99/max ms | missed | retries "
        "| upload scene / raw table ms | streaming p50/p99 ms | emulator CPU % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, b, s, u = (
            r["command_rtt_ms"],
            r["position_to_output_ms"],
            r["streaming_ms"],
            r["upload_ms"],
        )
        out.append(
            f"| {r['transport']} | {f(a['p50'])} / {f(a['p99'])} / {f(a['max'])} "
            f"| {f(b['p50'])} / {f(b['p99'])} / {f(b['max'])} "
            f"| {r['missed_deadlines']} / {r['refreshes']} | {r['retries']} "
            f"| {f(_scene_upload(u))} / {f(u['raw 20000 smp'])} "
            f"| {f(s['p50']) if s else '-'} / {f(s['p99']) if s else '-'} "
            f"| {f(r['emulator_cpu_percent'])} |"
        )
    return "\n".join(out)


def _scene_upload(upload_ms: dict) -> float | None:
    """The scene table's upload time (its key names its size, which follows the table's grid)."""
    return next((v for k, v in upload_ms.items() if k.startswith("scene ")), None)


def report_markdown(result: dict) -> str:
    """The markdown report of a result object (also of one read back from its JSON)."""
    per_protocol = result["upload_per_protocol"]
    return (
        "## bench_device: display driver against the emulator\n\n"
        + markdown(result["results"])
        + "\n\nUpload of every stimulus of a protocol (TCP, median):\n\n"
        + "| protocol | stimuli | bytes | ms |\n|---|---|---|---|\n"
        + "\n".join(
            f"| {p['protocol']} | {p['stimuli']} | {p['bytes']} | {p['ms']:.2f} |"
            for p in per_protocol
        )
    )


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    args = bench_parser("bench_device", __doc__.splitlines()[0]).parse_args(argv)
    check_out(args.out)
    rows = bench(args.quick)
    print("bench: upload per protocol (tcp) ...", file=sys.stderr, flush=True)
    url, proc = start_emulator("--listen", "127.0.0.1:0")
    try:
        per_protocol = protocol_upload_times(url, 3 if args.quick else 10)
    finally:
        proc.terminate()
        proc.wait(5)
    result = {
        "benchmark": "device",
        "provenance": provenance("device", argv),
        "requirement_p99_ms": 40.0,
        "design_goal_ms": 1.0,
        "results": rows,
        "upload_per_protocol": per_protocol,
    }
    emit(result, report_markdown(result), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(bench_main(main))
