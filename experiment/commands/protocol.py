"""``vibrotex protocol ...``: validate, template, preview and prepare study protocols.

* ``protocol validate FILE...``  every problem as ``FILE:LINE:COL: message``; exit 2 if any.
* ``protocol new [--from NAME|FILE] -o FILE``  a commented template that validates.
* ``protocol preview FILE --participant ID [--json]``  the full trial list of a session.
* ``protocol prepare FILE [--participant ID]``  encode and cache the stimuli; size table.
* ``protocol power FILE``  (from :mod:`analysis.power_cli`, when installed).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiment.errors import InputError
from experiment.fileio import atomic_write, dumps_json
from experiment.resources import protocol_dir, resolve_protocol, shipped_protocols


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``vibrotex protocol`` and its subcommands."""
    p = sub.add_parser(
        "protocol",
        help="validate, create, preview and prepare study protocols (YAML)",
        description="Study protocols: YAML files (data_schema/protocol.schema.json).",
    )
    ps = p.add_subparsers(dest="protocol_command", metavar="SUBCOMMAND", parser_class=type(p))
    ps.required = True

    v = ps.add_parser(
        "validate",
        help="check protocol files; print every problem",
        description="Check protocol files (or shipped protocols by name). Prints every "
        "problem as FILE:LINE:COL: message and exits 2 if there is any.",
    )
    v.add_argument(
        "files", nargs="+", metavar="FILE", help=f"a file, or a shipped protocol ({_names()})"
    )
    v.add_argument("-q", "--quiet", action="store_true", help="print problems only")
    add_allow_path(v)
    v.set_defaults(func=run_validate)

    n = ps.add_parser(
        "new",
        help="write a commented protocol template",
        description="Write a commented protocol template that validates.",
    )
    n.add_argument(
        "--from",
        dest="source",
        default="okamoto2013-wood",
        metavar="NAME|FILE",
        help=f"shipped protocol ({', '.join(shipped_names())}) or a file "
        "(default: okamoto2013-wood)",
    )
    n.add_argument("-o", "--output", required=True, metavar="FILE", help="protocol file to write")
    n.add_argument("--name", help="study name to write (default: from the output file name)")
    n.add_argument("--force", action="store_true", help="overwrite an existing file")
    n.set_defaults(func=run_new)

    pv = ps.add_parser(
        "preview",
        help="expand the trial list of one participant's session",
        description="Expand the full trial list of a session, with the "
        "stimuli, their data sizes and the estimated duration.",
    )
    pv.add_argument("file", metavar="FILE", help=f"a file, or a shipped protocol ({_names()})")
    pv.add_argument(
        "--participant", required=True, metavar="ID", help="participant id (letters and digits)"
    )
    pv.add_argument(
        "--session", type=int, default=1, metavar="N", help="session number (default 1)"
    )
    pv.add_argument("--json", action="store_true", help="print JSON (trials as trial records)")
    pv.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="stimulus cache (default: $VIBROTEX_CACHE or ~/.cache/vibrotex/stimuli)",
    )
    pv.add_argument(
        "--no-prepare",
        action="store_true",
        help="do not encode stimuli (threshold data sizes stay unknown)",
    )
    add_allow_path(pv)
    pv.set_defaults(func=run_preview)

    pr = ps.add_parser(
        "prepare",
        help="encode and cache the stimuli of a protocol",
        description="Encode every stimulus the protocol uses (or one "
        "participant's schedule uses) into the cache; print the size table.",
    )
    pr.add_argument("file", metavar="FILE", help=f"a file, or a shipped protocol ({_names()})")
    pr.add_argument(
        "--participant", metavar="ID", help="only what this participant's schedule uses"
    )
    pr.add_argument(
        "--session",
        type=int,
        default=1,
        metavar="N",
        help="session number of --participant's schedule (default 1)",
    )
    pr.add_argument(
        "--cache-dir",
        metavar="DIR",
        help="stimulus cache (default: $VIBROTEX_CACHE or ~/.cache/vibrotex/stimuli)",
    )
    pr.add_argument("--json", action="store_true", help="print JSON")
    add_allow_path(pr)
    pr.set_defaults(func=run_prepare)

    try:
        from analysis import power_cli
    except ImportError:
        pass
    else:
        power_cli.register(ps, _load_protocol)
        _accept_shipped_names(ps.choices["power"])


def add_allow_path(p: argparse.ArgumentParser) -> None:
    """The ``--allow-path DIR`` option (repeatable): where else a protocol may read files."""
    p.add_argument(
        "--allow-path",
        action="append",
        default=[],
        metavar="DIR",
        dest="allow_path",
        help="let the protocol read files (textures, curves) under DIR too; repeatable "
        "(default: only the protocol's own folder)",
    )


def _load_protocol(
    path: str | Path, what: str = "protocol power", allow: Sequence[str] = ()
) -> Any:
    """:func:`experiment.protocol.load_protocol`, imported when a handler runs; a rating
    protocol only (``what`` names the command that needs one; ``allow``: ``--allow-path``)."""
    from experiment.protocol.model import load_protocol

    proto = load_protocol(path, allow=allow)
    if proto.task != "rating":
        raise InputError(
            f"{what}: {path} is a threshold task (task: threshold), not a rating study; its "
            "bursts are made during the session: run it with vibrotex run and fit it with "
            "vibrotex thresholds"
        )
    return proto


def _accept_shipped_names(parser: argparse.ArgumentParser) -> None:
    """Let a subcommand registered elsewhere (``protocol power``) take a shipped name too."""
    handler = parser.get_default("func")

    def resolved(args: argparse.Namespace) -> int:
        args.file = resolve_protocol(args.file)
        return handler(args)

    parser.set_defaults(func=resolved)


def shipped_names() -> list[str]:
    """Names of the shipped protocols."""
    return list(shipped_protocols())


def _names() -> str:
    return ", ".join(shipped_names())


# --------------------------------------------------------------------------- validate


def run_validate(args: argparse.Namespace) -> int:
    """Handler of ``protocol validate``."""
    from experiment.protocol.model import check_protocol
    from experiment.protocol.threshold import ThresholdProtocol

    bad = 0
    for f in args.files:
        proto, problems = check_protocol(resolve_protocol(f), allow=args.allow_path)
        for prob in problems:
            print(prob, file=sys.stderr)
        if problems:
            bad += 1
        elif not args.quiet and isinstance(proto, ThresholdProtocol):
            print(
                f"{f}: ok (threshold task: {len(proto.frequencies)} frequencies, "
                f"{proto.paradigm} {proto.method}, at most {proto.n_trials()} trials per session)"
            )
        elif not args.quiet and proto is not None:
            n_cond = sum(not c.is_control for c in proto.conditions)
            print(
                f"{f}: ok ({len(proto.textures)} texture(s), {n_cond} compressed "
                f"condition(s), {proto.n_trials()} trials per session)"
            )
    return 2 if bad else 0


# --------------------------------------------------------------------------- new


def _atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, text)


def template_text(source: str, name: str) -> str:
    """Text of a new protocol made from a shipped protocol (or a file), renamed ``name``."""
    import re

    path = protocol_dir() / f"{source}.yaml"
    if not path.is_file():
        path = Path(source)
        if not path.is_file():
            raise InputError(
                f"--from {source!r}: neither a shipped protocol ({', '.join(shipped_names())}) "
                "nor a file"
            )
    from experiment.fileio import read_bounded

    try:
        text = read_bounded(path, 1 << 20).decode("utf-8")
    except UnicodeDecodeError:
        raise InputError("--from: not UTF-8 text", path=path) from None
    header = (
        f"# New vibrotex protocol, made by 'vibrotex protocol new --from {source}'.\n"
        "# Edit it, then check it with: vibrotex protocol validate THIS_FILE\n"
        "# Every field is documented in the docs' protocol reference (reference/protocol) and\n"
        "# its JSON Schema (data_schema/protocol.schema.json in the vibrotex source).\n"
    )
    # the shipped file's comments name its path in the repository, which a wheel's user has not
    text = re.sub(r"(?m)^(#.*?)protocols/[\w.-]+\.yaml", r"\1THIS_FILE", text)
    text, count = re.subn(r"(?m)^(  name: ).*$", lambda m: f"{m.group(1)}{name}", text, count=1)
    if not count:
        raise InputError(f"--from {source!r}: no study name line to replace")
    return header + text


def run_new(args: argparse.Namespace) -> int:
    """Handler of ``protocol new``."""
    import re

    from experiment.protocol.model import loads_protocol

    out = Path(args.output)
    if out.exists() and not args.force:
        raise InputError("already exists (use --force to overwrite)", path=out)
    name = args.name or re.sub(r"[^A-Za-z0-9._-]", "-", out.stem).strip("-.") or "study"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", name):
        raise InputError(f"--name {name!r}: use letters, digits, '.', '_' and '-'")
    text = template_text(args.source, name)
    loads_protocol(text, source=str(out), base_dir=out.parent if str(out.parent) else ".")
    _atomic_write_text(out, text)
    print(f"wrote {out} (from {args.source}); check it with: vibrotex protocol validate {out}")
    return 0


# --------------------------------------------------------------------------- preview


def _progress(stream: Any) -> Any:
    tty = stream.isatty()

    def report(done: int, total: int, sid: str) -> None:
        if tty:
            end = "\n" if done == total else ""
            print(f"\rpreparing stimuli: {done}/{total}", end=end, file=stream, flush=True)
        elif done == total:
            print(f"prepared {total} stimuli", file=stream)

    return report


def _prepared(proto: Any, trials: list[Any] | None, cache_dir: str | None) -> tuple[dict, Path]:
    from experiment.session import stimuli

    cache = Path(cache_dir) if cache_dir else stimuli.default_cache_dir()
    used = stimuli.used_conditions(trials) if trials is not None else None
    prepared = stimuli.prepare(proto, used, cache, progress=_progress(sys.stderr))
    return prepared, cache


def _fmt_pct(x: float | None) -> str:
    return "?" if x is None else f"{100 * x:.2f} %"


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _check_participant(pid: str) -> None:
    """Refuse an id that ``vibrotex run`` would refuse (Psych-DS file names), before work."""
    from experiment.session.storage import file_label

    file_label(pid, "participant")


def run_preview(args: argparse.Namespace) -> int:
    """Handler of ``protocol preview``."""
    from experiment.protocol.model import load_protocol
    from experiment.session.schedule import build_schedule, estimate_duration_s, with_sizes
    from experiment.session.stimuli import sizes

    proto = load_protocol(resolve_protocol(args.file), allow=args.allow_path)
    _check_participant(args.participant)
    if proto.task == "threshold":
        from experiment.commands._threshold_preview import preview_threshold

        return preview_threshold(proto, args.participant, args.session, args.json)
    trials = build_schedule(proto, args.participant, args.session)
    prepared: dict = {}
    cache = None
    if not args.no_prepare:
        prepared, cache = _prepared(proto, trials, args.cache_dir)
        trials = with_sizes(trials, sizes(prepared))
    total_s = estimate_duration_s(proto, trials)
    from experiment.session.truncation import truncation_table

    truncation = truncation_table(proto)
    if args.json:
        doc = preview_document(proto, trials, prepared, cache, total_s)
        doc["truncation"] = truncation
        print(dumps_json(doc, indent=1))
        return 0
    _print_preview(proto, trials, prepared, cache, total_s, truncation)
    return 0


def _print_truncation(rows: list[dict[str, Any]]) -> None:
    """For each texture and curve: the components above the curve + b0, for every b0."""
    if not rows:
        return
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["texture"], r["curve"]), []).append(r)
    print("threshold truncation: vibration components above the curve + b0, of those in band")
    for (tex, curve), rs in groups.items():
        cells = "  ".join(
            f"b0={r['shift_db']:g}: {r['kept']}/{r['in_band']}"
            for r in sorted(rs, key=lambda r: r["shift_db"])
        )
        print(f"  {tex} ({curve}): {cells}")
        note = next((r["note"] for r in rs if r.get("note")), None)
        if note:
            print(f"    note: {note}")


def preview_document(
    proto: Any, trials: list[Any], prepared: dict, cache: Path | None, total_s: float
) -> dict[str, Any]:
    """The ``preview --json`` object: provenance, blocks, stimuli, trials, duration."""
    from experiment import __version__

    blocks: dict[int, dict[str, Any]] = {}
    for t in trials:
        b = blocks.setdefault(
            t.block,
            {
                "block": t.block,
                "is_practice": t.is_practice,
                "trials": 0,
                "break_before_s": t.break_before_s,
            },
        )
        b["trials"] += 1
    stim: dict[str, dict[str, Any]] = {}
    for t in trials:
        c = proto.condition(t.condition)
        for sid, kw in ((t.reference_id, c.reference_codec), (t.compressed_id, c.codec)):
            s = prepared.get(sid)
            stim.setdefault(
                sid,
                {
                    "texture": t.texture,
                    "method": kw["method"],
                    "levels": kw["levels"],
                    "shift_db": kw["shift_db"],
                    "data_size_ratio": (1.0 if kw["method"] == "none" else t.data_size_ratio)
                    if s is None
                    else s.data_size_ratio,
                    "vtc_bytes": None if s is None else s.stats.get("compressed_bytes"),
                    "kept_components": None if s is None else s.stats.get("kept_components"),
                    "stsim": None if s is None else s.stats.get("stsim"),
                    "spqi": None if s is None else s.stats.get("spqi"),
                },
            )
    return {
        "format": "vibrotex-preview/1",
        "vibrotex_version": __version__,
        "protocol": str(proto.path),
        "protocol_sha256": proto.sha256,
        "study": proto.study,
        "participant": trials[0].subject if trials else None,
        "session": trials[0].session if trials else None,
        "seed": proto.seed,
        "n_trials": len(trials),
        "n_practice": sum(t.is_practice for t in trials),
        "blocks": list(blocks.values()),
        "stimuli": stim,
        "cache_dir": None if cache is None else str(cache),
        "trials": [t.record() for t in trials],
        "estimated_duration_s": total_s,
    }


def _print_preview(
    proto: Any,
    trials: list[Any],
    prepared: dict,
    cache: Path | None,
    total_s: float,
    truncation: list[dict[str, Any]] | None = None,
) -> None:
    out = sys.stdout
    print(
        f"study {proto.study}  participant {trials[0].subject}  session {trials[0].session}"
        f"  seed {proto.seed}  ({proto.path})",
        file=out,
    )
    print(
        f"{'trial':>5} {'block':>5}  {'condition':<28} {'order':<16} "
        f"{'A':<16} {'B':<16} {'size':>9}",
        file=out,
    )
    for t in trials:
        if t.break_before_s:
            print(f"{'':>5} {'':>5}  -- break {t.break_before_s:g} s --", file=out)
        blk = "P" if t.is_practice else str(t.block)
        print(
            f"{t.trial:>5} {blk:>5}  {t.condition:<28} {t.pair_order:<16} "
            f"{t.stimulus_a:<16} {t.stimulus_b:<16} {_fmt_pct(t.data_size_ratio):>9}",
            file=out,
        )
    _print_truncation(truncation or [])
    n_p = sum(t.is_practice for t in trials)
    n_blocks = len({t.block for t in trials if not t.is_practice})
    print(
        f"{len(trials)} trials ({n_p} practice) in {n_blocks} block(s); "
        f"{len({t.stimulus_a for t in trials} | {t.stimulus_b for t in trials})} stimuli"
        + (f" in cache {cache}" if cache else ""),
        file=out,
    )
    print(
        f"estimated duration: {_hms(total_s)} ({total_s / 60:.1f} min, breaks included)", file=out
    )


# --------------------------------------------------------------------------- prepare


def run_prepare(args: argparse.Namespace) -> int:
    """Handler of ``protocol prepare``."""
    from experiment.session.schedule import build_schedule

    proto = _load_protocol(resolve_protocol(args.file), "protocol prepare", args.allow_path)
    if args.participant:
        _check_participant(args.participant)
    trials = build_schedule(proto, args.participant, args.session) if args.participant else None
    prepared, cache = _prepared(proto, trials, args.cache_dir)
    rows = sorted(
        prepared.values(),
        key=lambda s: (
            s.texture_id,
            not s.is_reference,
            s.params["method"],
            s.params["levels"] or 0,
            s.params["shift_db"] or 0.0,
        ),
    )
    if args.json:
        print(
            dumps_json(
                {
                    "cache_dir": str(cache),
                    "stimuli": [
                        {
                            "id": s.id,
                            "texture": s.texture_id,
                            **{k: s.params[k] for k in ("method", "levels", "shift_db")},
                            "data_size_ratio": s.data_size_ratio,
                            "vtc_bytes": s.stats.get("compressed_bytes"),
                            "stsim": s.stats.get("stsim"),
                            "spqi": s.stats.get("spqi"),
                            "computed": s.computed,
                            "vtc": str(s.vtc_path),
                        }
                        for s in rows
                    ],
                },
                indent=1,
            )
        )
        return 0
    print(
        f"{'stimulus':<16}  {'texture':<10} {'method':<17} {'L':>3} {'b0 dB':>6} "
        f"{'paper size':>10} {'.vtc bytes':>10}  status"
    )
    for s in rows:
        lv = s.params["levels"]
        b0 = s.params["shift_db"]
        print(
            f"{s.id:<16}  {s.texture_id:<10} {s.params['method']:<17} "
            f"{'' if lv is None else lv:>3} {'' if b0 is None else f'{b0:g}':>6} "
            f"{_fmt_pct(s.data_size_ratio):>10} {s.stats.get('compressed_bytes', '?'):>10}  "
            f"{'encoded' if s.computed else 'cached'}"
        )
    n_new = sum(s.computed for s in rows)
    print(
        f"{len(rows)} stimuli ({n_new} encoded now, {len(rows) - n_new} from the cache) in {cache}"
    )
    return 0
