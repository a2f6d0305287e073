"""``vibrotex device check`` and ``vibrotex emulator``: the display device and its stand-in.

Thin glue over :mod:`experiment.display.device_check` and :mod:`experiment.display.emulator` (imported inside
the handlers). See ``docs/wire-protocol.md``.
"""

from __future__ import annotations

import argparse
import sys

from experiment.errors import InputError
from experiment.fileio import dumps_json

#: Fewest samples per latency figure a device check accepts: with fewer, a p99 rests on a
#: handful of values (issue 4: "at least 1,000 of them").
MIN_SAMPLES = 1000


def _velocity_range(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return float(lo), float(hi)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI in mm/s, got {text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``device`` and ``emulator`` subcommands."""
    p = sub.add_parser(
        "device",
        help="talk to a display device (check: handshake, upload, timing; table: what is uploaded)",
        description="Commands for the texture display device (or the emulator).",
    )
    dsub = p.add_subparsers(dest="device_command", metavar="SUBCOMMAND", parser_class=type(p))
    dsub.required = True
    c = dsub.add_parser(
        "check",
        help="handshake, upload and verify a test table, measure latency and missed deadlines",
        description="Handshake with the device, upload a test table and verify it, then "
        "measure command round trips, position-to-output latency and missed refresh deadlines "
        "(from telemetry). Exit 0 if the p99 position-to-output latency is under 40 ms "
        "(Okamoto et al., IEEE ToH 2009) and at most --max-missed-fraction of the refreshes "
        "missed their deadline (the verdict of vibrotex run's preflight), 1 otherwise.",
    )
    c.add_argument(
        "--device",
        required=True,
        metavar="URL",
        help="device URL: /dev/ttyACM0, socket://127.0.0.1:PORT or loop://",
    )
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.add_argument(
        "--samples",
        type=int,
        default=1000,
        help="samples per latency figure (default and minimum 1000, enough for a p99)",
    )
    c.add_argument(
        "--timeout",
        type=float,
        default=0.1,
        help="reply timeout per attempt in seconds (default 0.1)",
    )
    c.add_argument("--retries", type=int, default=8, help="retransmissions per request (default 8)")
    c.add_argument(
        "--max-missed-fraction",
        type=float,
        default=0.01,
        metavar="F",
        help="largest fraction of refreshes that may miss their deadline, as a protocol's "
        "display.max_missed_fraction (default 0.01)",
    )
    c.add_argument(
        "--max-latency-ms",
        type=float,
        default=40.0,
        metavar="MS",
        help="the p99 position-to-output latency must be under this, as a protocol's "
        "display.max_latency_ms (default 40)",
    )
    c.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    c.set_defaults(func=run_check_cmd)

    t = dsub.add_parser(
        "table",
        help="show the display table of a texture for a scene: resolution, size vs raw",
        description="Resample a texture into the int16 table vibrotex would upload for a "
        "scene (refresh rate, hand velocity range, perceptual band) and report the "
        "derivation: dx = v_min / (8 min(band, refresh/2)) (four times the band's Nyquist "
        "rate, for the device's linear interpolation), samples, bytes against the raw "
        "profile, the interpolation's loss at the band edge, and the speed up to which no "
        "kept component aliases.",
    )
    t.add_argument(
        "texture",
        metavar="TEXTURE",
        help="a texture file (CSV/text, .npy) or synthetic:NAME[:SEED] (wood, sandpaper, leather)",
    )
    t.add_argument(
        "--dx",
        type=float,
        metavar="UM",
        help="sampling interval in um of a file that does not state it (no default)",
    )
    t.add_argument("--dx-um", dest="dx", type=float, help=argparse.SUPPRESS)
    t.add_argument(
        "--refresh-hz", type=float, default=3000.0, help="display refresh in Hz (default 3000)"
    )
    t.add_argument(
        "--velocity-range",
        type=_velocity_range,
        default=(10.0, 200.0),
        metavar="LO:HI",
        help="slowest and fastest hand velocity in mm/s (default 10:200)",
    )
    t.add_argument("--v-min", type=float, help=argparse.SUPPRESS)
    t.add_argument("--v-max", type=float, help=argparse.SUPPRESS)
    t.add_argument(
        "--band-hz", type=float, default=1000.0, help="perceptual band in Hz (default 1000)"
    )
    t.add_argument(
        "--alias-free",
        action="store_true",
        help="also drop components that alias at the fastest velocity",
    )
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(func=run_table)

    e = sub.add_parser(
        "emulator",
        help="run a device emulator on TCP or a pty (prints its URL first)",
        description="Run the reference device: it speaks the vibrotex wire protocol, renders "
        "the uploaded table by position at the refresh rate from a hand model, streams "
        "telemetry and can inject faults. The first line of stdout is the URL to pass to "
        "--device (socket://HOST:PORT, or the pty path with --pty). Stop it with Ctrl-C.",
    )
    where = e.add_mutually_exclusive_group()
    where.add_argument(
        "--listen",
        metavar="HOST:PORT",
        default="127.0.0.1:0",
        help="TCP address (port 0 picks a free port; default 127.0.0.1:0)",
    )
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal")
    e.add_argument("--refresh-hz", type=float, default=3000.0, help="refresh rate (default 3000)")
    e.add_argument(
        "--deadline-us",
        type=int,
        default=1000,
        help="output latency of the modelled DAC buffer, the deadline (default 1000)",
    )
    e.add_argument("--max-table", type=int, default=65536, help="samples per table (default 65536)")
    e.add_argument("--slots", type=int, default=8, help="table slots (default 8)")
    e.add_argument(
        "--velocity",
        type=float,
        default=50.0,
        metavar="MM_S",
        help="mean hand velocity of the hand model in mm/s (default 50)",
    )
    e.add_argument("--speed", dest="velocity", type=float, help=argparse.SUPPRESS)
    e.add_argument(
        "--velocity-sd",
        type=float,
        default=0.2,
        help="log-normal spread of the strokes' velocities (default 0.2)",
    )
    e.add_argument("--speed-sd", dest="velocity_sd", type=float, help=argparse.SUPPRESS)
    e.add_argument("--stroke-mm", type=float, default=40.0, help="stroke length, mm (default 40)")
    e.add_argument("--trajectory", metavar="CSV", help="scripted hand trajectory (t_s,x_mm)")
    e.add_argument("--record", metavar="FILE", help="log uploaded tables and rendered output")
    e.add_argument(
        "--drop-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="drop each frame (both ways) with probability P",
    )
    e.add_argument(
        "--corrupt-rate",
        type=float,
        default=0.0,
        metavar="P",
        help="flip a bit in each frame (both ways) with probability P",
    )
    e.add_argument(
        "--stall-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="freeze for MS ms once, --stall-after seconds into a connection",
    )
    e.add_argument(
        "--stall-after",
        type=float,
        default=1.0,
        metavar="SECONDS",
        help="when the stall starts (default 1.0)",
    )
    e.add_argument(
        "--disconnect-after",
        type=float,
        metavar="SECONDS",
        help="drop the connection SECONDS after its first frame",
    )
    e.add_argument("--seed", type=int, default=0, help="seed of fault injection and hand model")
    e.add_argument(
        "--no-time-signal",
        action="store_true",
        help="emulate a version-1 device without the time-signal mode (default: with it)",
    )
    e.add_argument(
        "--tick-ms", type=float, default=0.5, help="render batch period while playing (default 0.5)"
    )
    e.set_defaults(func=run_emulator)


def run_check_cmd(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex device check``."""
    from experiment.display.device_check import MAX_LATENCY_LIMIT_MS, run_check

    if not MIN_SAMPLES <= args.samples <= 1_000_000:
        raise InputError(
            f"--samples must be in {MIN_SAMPLES}..1000000 (a p99 needs at least "
            f"{MIN_SAMPLES} samples), got {args.samples}"
        )

    def say(msg: str) -> None:
        if not args.quiet:
            print(f"device check: {msg}", file=sys.stderr, flush=True)

    if not 0 <= args.max_missed_fraction <= 1:
        raise InputError(
            f"--max-missed-fraction must be between 0 and 1, got {args.max_missed_fraction}"
        )
    if not 0 < args.max_latency_ms <= MAX_LATENCY_LIMIT_MS:
        raise InputError(
            f"--max-latency-ms must be in (0, {MAX_LATENCY_LIMIT_MS:g}], got {args.max_latency_ms}"
        )
    result = run_check(
        args.device,
        samples=args.samples,
        progress=say,
        timeout=args.timeout,
        retries=args.retries,
        max_missed_fraction=args.max_missed_fraction,
        max_latency_ms=args.max_latency_ms,
    )
    r = result.as_dict()
    if args.json:
        print(dumps_json(r, indent=2))
    else:
        print(_render(r))
    return 0 if result.passed else 1


def _load_texture(spec: str, dx_um: float | None):
    from experiment.codec import textures

    if spec.startswith("synthetic:"):
        parts = spec.split(":")
        try:
            seed = int(parts[2]) if len(parts) > 2 else 0
        except ValueError:
            raise InputError(f"{spec}: the seed must be an integer") from None
        return textures.synthetic(parts[1], seed=seed)
    return textures.load(spec, dx_um=dx_um)


def run_table(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex device table``."""
    from experiment.display.table import make_table

    tex = _load_texture(args.texture, args.dx)
    v_min, v_max = args.velocity_range
    v_min = v_min if args.v_min is None else args.v_min  # the old --v-min/--v-max spellings
    v_max = v_max if args.v_max is None else args.v_max
    tab = make_table(
        tex,
        refresh_hz=args.refresh_hz,
        v_min_mm_s=v_min,
        v_max_mm_s=v_max,
        band_hz=args.band_hz,
        alias_free=args.alias_free,
    )
    info = {
        "texture": tex.name,
        "source": tex.source,
        "samples": tab.n,
        "dx_um": tab.dx_um,
        "um_per_count": tab.um_per_count,
        "bytes": tab.nbytes,
        "crc32": tab.crc32,
        **tab.meta,
    }
    if args.json:
        print(dumps_json(info, indent=2))
        return 0
    m = tab.meta
    print(
        f"{tex.name}: {m['source_samples']} samples at {m['source_dx_um']:g} um "
        f"({m['raw_bytes']} bytes as int16)\n"
        f"scene: refresh {m['refresh_hz']:g} Hz, v {m['v_min_mm_s']:g}-{m['v_max_mm_s']:g} mm/s, "
        f"band {m['band_hz']:g} Hz{', alias-free' if m['alias_free'] else ''}\n"
        f"kept up to {m['u_max_per_mm']:.4g} cycles/mm -> dx {tab.dx_um:.4g} um, {tab.n} samples, "
        f"{tab.nbytes} bytes = {100 * m['size_ratio']:.3g} % of the raw profile; "
        f"{m['band_components']} components, the band edge "
        f"{m['interpolation_loss_db']:.2f} dB down after linear interpolation\n"
        f"alias-free up to {m['alias_free_up_to_mm_s']:.4g} mm/s; the hand moves at most "
        f"{m['max_step_per_refresh_um']:.4g} um per refresh; {tab.um_per_count:.4g} um per count"
    )
    return 0


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def _render(r: dict) -> str:
    from experiment.display.device_check import missed_verdict

    caps, up = r["capabilities"], r["upload"]
    lines = [
        f"device {r['device']}: {caps['name']}, protocol {caps['protocol']}, "
        f"{caps['refresh_hz']:g} Hz, {caps['dac_bits']}-bit, table <= {caps['max_table']}",
        f"upload: {up['bytes']} bytes in {up['chunks']} chunks, {up['seconds'] * 1000:.1f} ms, "
        f"verified by {up['verified']}",
        "",
        "| figure | p50 ms | p99 ms | max ms | n |",
        "|---|---|---|---|---|",
    ]
    for key in ("command_rtt_ms", "position_to_output_ms"):
        s = r[key]
        lines.append(
            f"| {key} | {_fmt(s['p50'])} | {_fmt(s['p99'])} | {_fmt(s['max'])} | {s['n']} |"
        )
    lines += [
        "",
        f"missed deadlines: {r['missed_deadlines']} of {r['refreshes']} refreshes; "
        f"retries: {r['retries']}; telemetry lost: {r['telemetry_lost']}",
        f"p99 position-to-output {_fmt(r['position_to_output_ms']['p99'])} ms "
        f"(limit < {r['max_latency_ms']:g} ms; people notice about "
        f"{r['requirement_p99_ms']:g} ms); "
        + missed_verdict(r["missed_deadlines"], r["refreshes"], r["max_missed_fraction"])[1],
    ]
    if r["passed"]:
        lines.append("PASS")
    else:
        lines += [f"FAIL: {why}" for why in r["failed_because"]]
    return "\n".join(lines)


def _parse_listen(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise InputError(f"--listen must be HOST:PORT, got {text!r}")
    try:
        p = int(port)
    except ValueError:
        raise InputError(f"--listen port must be a number, got {port!r}") from None
    if not 0 <= p <= 65535:
        raise InputError(f"--listen port must be in 0..65535, got {p}")
    return host, p


def run_emulator(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex emulator``."""
    import signal
    import threading

    from experiment.display.emulator import (
        EmulatorConfig,
        EmulatorCore,
        Recorder,
        load_trajectory,
        serve_pty,
        serve_tcp,
    )

    cfg = EmulatorConfig(
        refresh_hz=args.refresh_hz,
        deadline_us=args.deadline_us,
        max_table=args.max_table,
        slots=args.slots,
        drop_rate=args.drop_rate,
        corrupt_rate=args.corrupt_rate,
        stall_ms=args.stall_ms,
        stall_after_s=args.stall_after,
        disconnect_after_s=args.disconnect_after,
        seed=args.seed,
        speed_mm_s=args.velocity,
        speed_sd=args.velocity_sd,
        stroke_mm=args.stroke_mm,
        trajectory=args.trajectory,
        tick_ms=args.tick_ms,
        time_signal=not args.no_time_signal,
    )
    hand = load_trajectory(args.trajectory) if args.trajectory else None
    recorder = Recorder(args.record, cfg) if args.record else None
    core = EmulatorCore(cfg, hand=hand, recorder=recorder)
    stop = threading.Event()

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def announce(url: str) -> None:
        print(url, flush=True)
        print(f"vibrotex emulator: serving on {url} (Ctrl-C stops)", file=sys.stderr, flush=True)

    try:
        if args.pty:
            serve_pty(core, announce=announce, stop=stop)
        else:
            host, port = _parse_listen(args.listen)
            serve_tcp(core, host, port, announce=announce, stop=stop)
    finally:
        if recorder:
            recorder.close()
    return 0
