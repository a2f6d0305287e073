"""``vibrotex run`` (one participant session) and ``vibrotex demo`` (the main job)."""

from __future__ import annotations

import argparse
from pathlib import Path

from experiment.resources import resolve_protocol


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return n


#: A demo is a demonstration: 500 simulated sessions already take about 40 minutes here.
_MAX_DEMO_PARTICIPANTS = 500


def _participant_count(text: str) -> int:
    n = _positive_int(text)
    if n > _MAX_DEMO_PARTICIPANTS:
        raise argparse.ArgumentTypeError(f"at most {_MAX_DEMO_PARTICIPANTS} participants, got {n}")
    return n


def _scale(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 < x <= 10:
        raise argparse.ArgumentTypeError("--time-scale must be in (0, 10]")
    return x


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` and ``demo`` subcommands."""
    p = sub.add_parser(
        "run",
        help="run (or resume) one participant session of a protocol",
        description=(
            "Preflight (protocol, stimuli, device check, upload), then instructions, practice, "
            "trials and breaks. A threshold protocol (task: threshold) runs detection trials "
            "instead: sinusoid bursts, keys 1/2 (2IFC) or y/n (yes/no), levels by QUEST+ or a "
            "staircase. Every presentation is fsynced to DIR/data/ before the next "
            "starts, with its trial number in the schedule (the one on the screen), its attempt "
            "and who answered. Experimenter keys: P pause, R replay the pair, S skip (repeated "
            "at the end), Q abort and save (asks to confirm: Q or y), ? show the keys. "
            "Participant: rating keys of the protocol, Enter confirm, u undo. Keyboard mode needs "
            "a terminal."
        ),
    )
    p.add_argument(
        "protocol", metavar="PROTOCOL", help="protocol YAML file, or a shipped protocol by name"
    )
    p.add_argument(
        "--participant",
        required=True,
        metavar="ID",
        help="participant id (letters and digits; unique in the dataset ignoring case)",
    )
    p.add_argument(
        "--session", type=_positive_int, default=1, metavar="N", help="session number (default 1)"
    )
    p.add_argument(
        "--device", metavar="URL", help="display URL (default: the protocol's display.url)"
    )
    p.add_argument(
        "--responses",
        choices=("keyboard", "simulated"),
        default="keyboard",
        help="who answers: this terminal's keyboard, or the simulated participant "
        "(default keyboard); recorded on every row",
    )
    p.add_argument(
        "--data",
        default="vibrotex-data",
        metavar="DIR",
        help="Psych-DS dataset directory (default vibrotex-data)",
    )
    p.add_argument(
        "--resume", action="store_true", help="continue an incomplete session where it stopped"
    )
    p.add_argument(
        "--allow-mixed-responders",
        action="store_true",
        help="let --resume continue a session with another --responses than it started with "
        "(default: refuse; the session is then recorded as mixed)",
    )
    p.add_argument(
        "--time-scale",
        type=_scale,
        default=1.0,
        metavar="X",
        help="multiply presentation durations by X (default 1; dry runs; recorded in the metadata)",
    )
    p.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="stimulus cache (default $VIBROTEX_CACHE or ~/.cache/vibrotex/stimuli)",
    )
    p.add_argument(
        "--no-device-check",
        action="store_true",
        help="skip the device check (latency and missed deadlines) in the preflight",
    )
    p.add_argument(
        "--max-reconnects",
        type=_positive_int,
        default=None,
        metavar="N",
        help="give up after N failed reconnects (default: keep asking; simulated: 30)",
    )
    p.add_argument(
        "--observer-curve",
        metavar="CSV|NAME",
        help="with --responses simulated: the threshold curve the simulated participant's "
        "thresholds lie around (detection trials) and that its rating model uses "
        "(default: the threshold protocol's prior curve; fingertip-default for ratings)",
    )
    p.add_argument(
        "-q", "--quiet", action="store_true", help="no per-trial output (simulated runs)"
    )
    from experiment.commands.protocol import add_allow_path

    add_allow_path(p)
    p.set_defaults(func=run_session)

    d = sub.add_parser(
        "demo",
        help="emulator + simulated participants + analysis: the whole study in about a minute",
        description=(
            "Start the device emulator in its own process, run protocols/demo.yaml for several "
            "simulated participants through the real driver and storage, analyse the dataset "
            "and print the significance table and where the data and plots are."
        ),
    )
    d.add_argument(
        "--participants",
        type=_participant_count,
        default=8,
        metavar="N",
        help=f"simulated participants (default 8, at most {_MAX_DEMO_PARTICIPANTS})",
    )
    d.add_argument(
        "--protocol",
        default=None,
        metavar="FILE",
        help="protocol file or shipped name (default: the shipped demo)",
    )
    d.add_argument(
        "--out",
        default="out/demo",
        metavar="DIR",
        help="output directory (default out/demo); must be new or a previous demo's",
    )
    d.add_argument(
        "--time-scale",
        type=_scale,
        default=0.25,
        metavar="X",
        help="presentation time factor (default 0.25)",
    )
    d.add_argument(
        "--results-json",
        default=None,
        metavar="FILE",
        help="also write the tables and the model comparison for the documentation "
        "(make demo-results writes docs/demo-results.json)",
    )
    d.set_defaults(func=run_demo)


def _observer_curve(args: argparse.Namespace) -> str | None:
    """``--observer-curve``: only with simulated answers; checked before any work."""
    curve = args.observer_curve
    if curve is None:
        return None
    from experiment.codec.threshold import CURVE_NAMES, load_curve
    from experiment.errors import InputError

    if args.responses != "simulated":
        raise InputError("--observer-curve needs --responses simulated")
    load_curve(curve)  # a one-line error now rather than after the preflight
    return curve if curve in CURVE_NAMES else str(Path(curve).resolve())


def run_session(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex run``."""
    from experiment.session.orchestrate import RunOptions, run_protocol

    max_rc = args.max_reconnects
    if max_rc is None and args.responses == "simulated":
        max_rc = 30
    opts = RunOptions(
        protocol=resolve_protocol(args.protocol),
        participant=args.participant,
        session=args.session,
        device=args.device,
        responses=args.responses,
        data_dir=args.data,
        resume=args.resume,
        time_scale=args.time_scale,
        cache_dir=args.cache_dir,
        device_check=not args.no_device_check,
        max_reconnects=max_rc,
        verbose=not args.quiet,
        allow_mixed_responders=args.allow_mixed_responders,
        observer_curve=_observer_curve(args),
        allow_paths=tuple(args.allow_path),
    )
    # SIGTERM and SIGHUP arrive as KeyboardInterrupt (experiment.cli.main): the session
    # records its interruption as on Ctrl-C
    result = run_protocol(opts)
    return 0 if result.status == "completed" else 1


def run_demo(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex demo``."""
    from experiment.demo import DemoOptions, run

    return run(
        DemoOptions(
            participants=args.participants,
            protocol=None if args.protocol is None else resolve_protocol(args.protocol),
            out_dir=args.out,
            time_scale=args.time_scale,
            results_json=args.results_json,
        )
    )
