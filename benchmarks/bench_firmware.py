"""Benchmark of the device firmware's core (``firmware/``): memory, stack and one rendering step.

Usage: ``python -m benchmarks.bench_firmware [--quick] [--json] [--out FILE]`` (or through
``make bench``); see :mod:`benchmarks.common` for the conventions.

It builds the core in a temporary folder (``make -C firmware size bench``) and reports, for the
default capabilities (``firmware/core/vt_config.h``):

* **flash**: ``text + data`` of the core's three objects at ``-Os`` (``size``);
* **static RAM**: ``sizeof(vt_device)`` (the ``.bss`` of ``bench/size_probe.c``, one device as a
  board declares it) plus the core's own ``data + bss`` (none);
* **worst-case stack**: the deepest call chain from each entry point, summing gcc's
  ``-fstack-usage`` frames along ``-fcallgraph-info`` edges; calls through the port's function
  pointers and into the C library (memcpy, 64-bit division helpers) are listed, not counted;
* **one rendering step**: ``vt_refresh`` + ``vt_refresh_done`` (the refresh interrupt's work),
  median and minimum ns per refresh on this computer over batches of refreshes, and that time as a
  fraction of the 333 us refresh period, for four cases (playing, playing with telemetry at
  every refresh, in a stop ramp, idle).

The host build's figures are the ones the issue asks for; when ``arm-none-eabi-gcc`` is on PATH,
flash, RAM and stack are also given for the RP2040 (Cortex-M0+, ``-mcpu=cortex-m0plus
-mthumb``), the board of ``firmware/board/rp2040``. Its rendering time needs the board.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

if __package__ in (None, ""):  # pragma: no cover - run as a plain script (PEP 366)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    __package__ = "benchmarks"
    import benchmarks  # noqa: F401  (the parent of the relative imports below)

from .common import (  # noqa: E402
    REPO,
    bench_main,
    bench_parser,
    check_out,
    emit,
    fmt,
    markdown_table,
    provenance,
)

FIRMWARE = REPO / "firmware"
CORE = ("vt_crc", "vt_cobs", "vt_device")
MAIN_ENTRIES = ("vt_init", "vt_rx", "vt_link_lost", "vt_poll")
ISR_ENTRIES = ("vt_refresh", "vt_refresh_done", "vt_refresh_skip")
TARGETS = {
    "host": {"cross": "", "flags": ""},
    "rp2040": {"cross": "arm-none-eabi-", "flags": "-mcpu=cortex-m0plus -mthumb"},
}


def _make(build: Path, *args: str) -> str:
    proc = subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"make {' '.join(args)} failed: {proc.stderr.strip()[-300:]}")
    return proc.stdout


def parse_size(text: str) -> dict[str, dict[str, int]]:
    """Berkeley ``size`` output: object stem -> {text, data, bss}."""
    out = {}
    for line in text.splitlines()[1:]:
        cells = line.split()
        if len(cells) >= 6 and cells[0].isdigit():
            out[Path(cells[5]).stem] = {
                "text": int(cells[0]),
                "data": int(cells[1]),
                "bss": int(cells[2]),
            }
    return out


_NODE = re.compile(r'node: \{ title: "([^"]+)" label: "([^"]*)"')
_EDGE = re.compile(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"')
_BYTES = re.compile(r"\\n(\d+) bytes \(([a-z,]+)\)")


def parse_callgraph(texts: list[str]) -> tuple[dict[str, int], dict[str, set[str]], set[str]]:
    """Frames (bytes) and call edges from gcc's ``.ci`` files; the dynamic frames' names."""
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    dynamic: set[str] = set()
    for text in texts:
        for title, label in _NODE.findall(text):
            m = _BYTES.search(label)
            if m:
                frames[title] = int(m.group(1))
                if m.group(2) != "static":
                    dynamic.add(title)
        for src, dst in _EDGE.findall(text):
            calls.setdefault(src, set()).add(dst)
    return frames, calls, dynamic


def worst_stack(entry: str, frames: dict, calls: dict) -> tuple[int, list[str], set[str]]:
    """Deepest stack from ``entry``: (bytes, the chain, callees without a known frame)."""
    unknown: set[str] = set()
    memo: dict[str, tuple[int, list[str]]] = {}

    def walk(fn: str, path: tuple[str, ...]) -> tuple[int, list[str]]:
        if fn in path:
            raise RuntimeError(f"recursion through {fn}: no static bound")
        if fn in memo:
            return memo[fn]
        if fn not in frames:
            unknown.add(fn.rsplit(":", 1)[-1])
            return 0, []
        best, chain = 0, []
        for callee in sorted(calls.get(fn, ())):
            depth, sub = walk(callee, (*path, fn))
            if depth > best:
                best, chain = depth, sub
        memo[fn] = (frames[fn] + best, [fn.rsplit(":", 1)[-1], *chain])
        return memo[fn]

    depth, chain = walk(entry, ())
    return depth, chain, unknown


def memory(build: Path, target: str, defs: str = "") -> dict:
    """Flash, static RAM and worst-case stack of the core for one target (``defs``: other
    compile-time options, e.g. ``-DVT_NO_TIME_SIGNAL``)."""
    t = TARGETS[target]
    size_dir = build / f"size-{target}{'-variant' if defs else ''}"
    args = ["size", f"SIZE_DIR={size_dir}", f"DEFS={defs}"]
    if t["cross"]:
        args += [f"CROSS={t['cross']}", f"TARGET_FLAGS={t['flags']}"]
    sizes = parse_size(_make(build, *args))
    flash = sum(sizes[o]["text"] + sizes[o]["data"] for o in CORE)
    own_ram = sum(sizes[o]["data"] + sizes[o]["bss"] for o in CORE)
    device = sizes["size_probe"]["bss"]
    frames, calls, dynamic = parse_callgraph(
        [(size_dir / f"{o}.ci").read_text() for o in CORE if (size_dir / f"{o}.ci").exists()]
    )
    stacks = {}
    outside: set[str] = set()
    for entry in MAIN_ENTRIES + ISR_ENTRIES:
        depth, chain, unknown = worst_stack(entry, frames, calls)
        stacks[entry] = {"bytes": depth, "chain": chain}
        outside |= unknown
    main = max(stacks[e]["bytes"] for e in MAIN_ENTRIES)
    isr = max(stacks[e]["bytes"] for e in ISR_ENTRIES)
    return {
        "target": target,
        "compiler": f"{t['cross']}gcc -Os {t['flags']}".replace("  ", " ").strip(),
        "flash_bytes": flash,
        "objects": sizes,
        "static_ram_bytes": device + own_ram,
        "sizeof_vt_device": device,
        "core_data_bss_bytes": own_ram,
        "stack_bytes": {"main_loop": main, "refresh_interrupt": isr, "sum": main + isr},
        "stack_by_entry": stacks,
        "stack_not_counted": sorted(outside),
        "dynamic_frames": sorted(dynamic),
    }


def timing(build: Path, quick: bool) -> dict:
    """ns per rendering step on this computer (bench/bench_refresh.c)."""
    _make(build, "bench")
    n, batches = (30000, 3) if quick else (150000, 9)
    proc = subprocess.run(
        [str(build / "bench_refresh"), str(n), str(batches)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"bench_refresh failed: {proc.stderr.strip()}")
    res = json.loads(proc.stdout)
    for case in res["cases"].values():
        case["median_fraction_of_period"] = case["median_ns"] / res["period_ns"]
        case["min_fraction_of_period"] = case["min_ns"] / res["period_ns"]
    return res


def run(quick: bool = False) -> dict:
    """Build, measure, and return the JSON result."""
    if not (FIRMWARE / "core" / "vt_device.c").is_file():
        return {"benchmark": "firmware", "skipped": "no firmware/ sources (run from a checkout)"}
    if shutil.which("make") is None or shutil.which("gcc") is None:
        return {"benchmark": "firmware", "skipped": "needs make and gcc on PATH"}
    with tempfile.TemporaryDirectory(prefix="vibrotex-fw-bench-") as tmp:
        build = Path(tmp)
        targets = ["host"] + (["rp2040"] if shutil.which("arm-none-eabi-gcc") else [])
        print(f"bench_firmware: sizes for {', '.join(targets)} ...", file=sys.stderr, flush=True)
        mem = {t: memory(build, t) for t in targets}
        v1 = {t: memory(build, t, "-DVT_NO_TIME_SIGNAL") for t in targets}
        ext1 = {
            t: {
                "flash_bytes": mem[t]["flash_bytes"] - v1[t]["flash_bytes"],
                "static_ram_bytes": mem[t]["static_ram_bytes"] - v1[t]["static_ram_bytes"],
                "stack_refresh_interrupt_bytes": mem[t]["stack_bytes"]["refresh_interrupt"]
                - v1[t]["stack_bytes"]["refresh_interrupt"],
            }
            for t in targets
        }
        print("bench_firmware: timing the rendering step ...", file=sys.stderr, flush=True)
        tim = timing(build, quick)
        caps = subprocess.run(
            ["make", "-s", "-C", str(FIRMWARE), f"BUILD={build}", "all"],
            capture_output=True,
            text=True,
            timeout=600,
        )
        caps_json = {}
        if caps.returncode == 0:
            out = subprocess.run(
                [str(build / "vibrotex-device"), "--caps"], capture_output=True, text=True
            )
            caps_json = json.loads(out.stdout)
    return {
        "benchmark": "firmware",
        "capabilities": caps_json,
        "memory": mem,
        # what wire-protocol extension 1 (the time-signal mode) adds: the default build
        # against one with -DVT_NO_TIME_SIGNAL
        "extension_1": ext1,
        "rendering_step": tim,
        "skipped_targets": [] if "rp2040" in mem else ["rp2040: arm-none-eabi-gcc not on PATH"],
    }


def report_markdown(res: dict) -> str:
    """The markdown tables of a result (also the docs page, from docs/benchmarks/firmware.json)."""
    if "skipped" in res:
        return f"# Firmware core\n\nSkipped: {res['skipped']}.\n"
    caps = res.get("capabilities", {})
    lines = [
        "# Firmware core (firmware/core, default capabilities)",
        "",
        f"{caps.get('slots')} slots of {caps.get('max_table')} samples, chunks of "
        f"{caps.get('max_chunk')}, {caps.get('refresh_hz')} Hz, telemetry ring "
        f"{caps.get('telemetry_ring')} records.",
        "",
    ]
    rows = []
    for t, m in res["memory"].items():
        s = m["stack_bytes"]
        rows.append(
            [
                t,
                m["compiler"],
                m["flash_bytes"],
                m["static_ram_bytes"],
                s["main_loop"],
                s["refresh_interrupt"],
            ]
        )
    lines.append(
        markdown_table(
            [
                "target",
                "compiler",
                "flash B",
                "static RAM B",
                "stack main loop B",
                "stack refresh irq B",
            ],
            rows,
            align="llrrrr",
        )
    )
    not_counted = sorted({n for m in res["memory"].values() for n in m["stack_not_counted"]})
    lines += [
        "",
        "Static RAM is one `vt_device` (tables: (slots + 1) x max_table x 2 bytes, plus the "
        "receive buffer, the reply cache and the telemetry ring); the core has no other "
        "static data. Stack: the deepest chain of gcc frames from the entry points; not "
        f"counted: {', '.join(not_counted) or 'nothing'} (the port's callbacks are the "
        "board's; the library helpers use a few words).",
        "",
    ]
    if res.get("extension_1"):
        rows = [
            [t, e["flash_bytes"], e["static_ram_bytes"], e["stack_refresh_interrupt_bytes"]]
            for t, e in res["extension_1"].items()
        ]
        lines += [
            "What wire-protocol extension 1 (the time-signal mode) adds: the default build "
            "against one with `-DVT_NO_TIME_SIGNAL`:",
            "",
            markdown_table(
                ["target", "flash B", "static RAM B", "stack refresh irq B"], rows, align="lrrr"
            ),
            "",
        ]
    tim = res["rendering_step"]
    rows = [
        [
            name,
            fmt(c["median_ns"], ".0f"),
            fmt(c["min_ns"], ".0f"),
            fmt(c["median_fraction_of_period"] * 100, ".3f"),
        ]
        for name, c in tim["cases"].items()
    ]
    lines.append(
        f"One rendering step on this computer (vt_refresh + vt_refresh_done; "
        f"{tim['batches']} batches of {tim['refreshes_per_batch']} refreshes):"
    )
    lines.append("")
    lines.append(
        markdown_table(
            ["case", "median ns", "min ns", "% of the refresh period"], rows, align="lrrr"
        )
    )
    if res.get("skipped_targets"):
        lines += ["", f"Skipped: {'; '.join(res['skipped_targets'])}."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """Command line."""
    args = bench_parser("bench_firmware", __doc__.splitlines()[0]).parse_args(argv)
    check_out(args.out)
    res = run(quick=args.quick)
    cmd = ["python -m benchmarks.bench_firmware", *(sys.argv[1:] if argv is None else argv)]
    res["provenance"] = provenance("firmware", cmd)
    emit(res, report_markdown(res), as_json=args.json, out=args.out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(bench_main(main))
