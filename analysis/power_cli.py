"""``vibrotex protocol power FILE``: participants needed for a protocol's paired t-tests.

Registered by :mod:`experiment.commands.protocol` calling :func:`register` with the
``protocol`` subparsers. Reads the protocol's ``analysis`` settings (alpha, correction)
and its conditions, and reports, for each target d_z, the participants needed at the
per-test alpha (for the protocol's ``analysis.alternative``: one-sided "greater" unless it says
"two-sided") and, when a correction is set, at the Bonferroni alpha / m over the largest
family (m = levels of one texture x method): Holm's first step uses alpha / m too, so
planning with it keeps the power of the most stringent comparison (a conservative plan).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis import DEFAULT_ALTERNATIVE, DZ_STANDARDISER
from experiment.errors import InputError
from experiment.fileio import dumps_json

__all__ = ["register", "plan", "family_sizes"]

#: Protocol files larger than this are refused (a protocol is a few kB).
MAX_PROTOCOL_BYTES = 1_000_000

#: Loads and checks a protocol file; returns an object with ``data`` (the document with
#: defaults) and ``conditions`` (each with ``texture`` and ``method``).
ProtocolLoader = Callable[[Path], Any]


def register(
    protocol_sub: argparse._SubParsersAction, load_protocol: ProtocolLoader | None = None
) -> None:
    """Add ``power`` to the ``vibrotex protocol`` subcommands.

    ``load_protocol`` checks the file as every protocol command does (the command line
    passes :func:`experiment.protocol.load_protocol`); without it the file is read as YAML.
    """
    p = protocol_sub.add_parser(
        "power",
        help="participants needed to detect a d_z with the protocol's tests",
        description="Sample size for the paired t-tests of a protocol (noncentral t, "
        "analysis.power), at the protocol's alpha, alternative and correction.",
    )
    p.add_argument("file", metavar="FILE", help="protocol YAML")
    p.add_argument(
        "--dz",
        type=float,
        nargs="+",
        default=[0.5, 0.8, 1.0],
        help=f"target effect sizes d_z = mean / {DZ_STANDARDISER} (default: 0.5 0.8 1.0)",
    )
    p.add_argument("--target-power", type=float, default=0.8, help="target power (default: 0.8)")
    p.add_argument("--power", dest="target_power", type=float, help=argparse.SUPPRESS)
    p.add_argument(
        "--alpha", type=float, help="significance level (default: the protocol's, else 0.05)"
    )
    p.add_argument(
        "--alternative",
        choices=("greater", "two-sided"),
        help="H1 of the tests (default: the protocol's analysis.alternative, else greater)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_power, load_protocol=load_protocol)


def _load(path: Path, load_protocol: ProtocolLoader | None) -> dict[str, Any]:
    """The protocol as a dict: checked by ``load_protocol`` if given, else read as safe YAML.

    With a loader (the command line passes :func:`experiment.protocol.load_protocol`; the
    analysis does not import the protocol package itself), the families come from the
    expanded conditions.
    """
    if not path.is_file():
        raise InputError("no such file", path=path)
    if path.stat().st_size > MAX_PROTOCOL_BYTES:
        raise InputError(f"protocol over {MAX_PROTOCOL_BYTES} bytes", path=path)
    if load_protocol is not None:
        proto = load_protocol(path)
        doc = dict(proto.data)
        if proto.conditions:  # expanded conditions: exact families per texture x method
            doc["_families"] = _count_families(proto.conditions)
        return doc
    import yaml

    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid YAML ({str(exc).splitlines()[0]})", path=path) from None
    except RecursionError:
        raise InputError("not valid YAML (nested too deeply)", path=path) from None
    if not isinstance(doc, dict):
        raise InputError("a protocol is a YAML mapping", path=path)
    return doc


def _count_families(conditions: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in conditions:
        method = getattr(c, "method", "none")
        if method != "none":
            key = f"{getattr(c, 'texture', '?')}/{method}"
            out[key] = out.get(key, 0) + 1
    return out


def family_sizes(protocol: dict[str, Any]) -> dict[str, int]:
    """Levels per texture x method (or per method), the family of the p adjustment."""
    if isinstance(protocol.get("_families"), dict):
        return dict(protocol["_families"])
    out: dict[str, int] = {}
    conds = protocol.get("conditions") or {}
    if not isinstance(conds, dict):
        return out
    for method, spec in conds.items():
        if not isinstance(spec, dict):
            continue
        n_l = len(spec.get("levels") or []) if isinstance(spec.get("levels"), list) else 0
        n_b = len(spec.get("shift_db") or []) if isinstance(spec.get("shift_db"), list) else 0
        out[str(method)] = max(n_l, 1) * max(n_b, 1) if (n_l or n_b) else 0
    return out


def plan(
    protocol: dict[str, Any],
    dzs: list[float],
    power: float,
    alpha: float | None = None,
    alternative: str | None = None,
) -> dict[str, Any]:
    """Sample-size plan as a JSON-able dict."""
    from analysis.power import achieved_power, participants_needed

    ana: dict[str, Any] = protocol["analysis"] if isinstance(protocol.get("analysis"), dict) else {}
    a = float(alpha if alpha is not None else ana.get("alpha", 0.05))
    alt = alternative or ana.get("alternative", DEFAULT_ALTERNATIVE)
    if alt not in ("greater", "two-sided"):
        raise InputError(f"analysis.alternative must be greater or two-sided, got {alt!r}")
    correction = ana.get("correction", "holm")
    fam = family_sizes(protocol)
    m = max(fam.values(), default=1) or 1
    rule = ana.get("rule", "paper")
    # The fixed-sequence rule tests every level at the full alpha (no division by m).
    a_fw = a / m if correction != "none" and m > 1 and rule != "sequence" else a
    rows = []
    for dz in dzs:
        n = participants_needed(dz, power, a, alt)
        n_fw = participants_needed(dz, power, a_fw, alt)
        rows.append(
            {
                "dz": dz,
                "power": power,
                "alpha": a,
                "n": n,
                "achieved_power": achieved_power(dz, n, a, alt),
                "alpha_family": a_fw,
                "n_family": n_fw,
            }
        )
    study: dict[str, Any] = protocol["study"] if isinstance(protocol.get("study"), dict) else {}
    return {
        "study": study.get("name"),
        "alpha": a,
        "alternative": alt,
        "correction": correction,
        "rule": rule,
        "family_sizes": fam,
        "largest_family": m,
        "rows": rows,
        "test": f"{_test_words(alt)} (noncentral t); d_z = mean / {DZ_STANDARDISER}",
    }


def _test_words(alternative: str) -> str:
    return (
        "two-sided paired t-test"
        if alternative == "two-sided"
        else "one-sided paired t-test (compressed rated more different)"
    )


def run_power(args: argparse.Namespace) -> int:
    """Handler of ``vibrotex protocol power``."""
    if args.alpha is not None and not 0 < args.alpha < 1:
        raise InputError(f"--alpha must be between 0 and 1, got {args.alpha}")
    for dz in args.dz:
        if not 0 < abs(dz) < 100:
            raise InputError(f"--dz must be a non-zero effect size, got {dz}")
    loader = getattr(args, "load_protocol", None)
    doc = plan(
        _load(Path(args.file), loader),
        list(args.dz),
        args.target_power,
        args.alpha,
        args.alternative,
    )
    if args.json:
        sys.stdout.write(dumps_json(doc, indent=2) + "\n")
        return 0
    fw = doc["correction"] != "none" and doc["largest_family"] > 1 and doc["rule"] != "sequence"
    print(
        f"{args.file}: {_test_words(doc['alternative'])}, alpha = {doc['alpha']:g}, "
        f"power = {args.target_power:g}"
    )
    head = f"{'d_z':>6}  {'n':>6}  {'power':>6}"
    if fw:
        head += f"  {'n (alpha/' + str(doc['largest_family']) + ')':>14}"
    print(head)
    for r in doc["rows"]:
        line = f"{r['dz']:>6g}  {r['n']:>6d}  {r['achieved_power']:>6.3f}"
        if fw:
            line += f"  {r['n_family']:>14d}"
        print(line)
    if fw:
        print(
            f"n (alpha/{doc['largest_family']}): with {doc['correction']} over the "
            f"{doc['largest_family']} levels of the largest texture x method family "
            "(conservative: Holm's first step)"
        )
    return 0
