"""``vibrotex compress``, ``decompress`` and ``inspect``: the codec on the command line."""

from __future__ import annotations

import argparse
import json
import math
import sys

#: A .vtc file is never larger than a raw float64 spectrum of MAX_SAMPLES plus headers.
_MAX_VTC_BYTES = 8 * (1 << 24) + (1 << 20)


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return v


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def _range(text: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected LO:HI in mm/s, got {text!r}")
    return (_float(lo), _float(hi))


def _band(text: str) -> float | None:
    return None if text.lower() == "none" else _float(text)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compress",
        help="compress a texture to a .vtc file",
        description="Compress a height profile or time signal with the methods of Okamoto & "
        "Yamada (2013), or the perceptual quantizer. --shift with --levels combines truncation "
        "and quantization; --target searches the method's parameter for a quality or size.",
    )
    p.add_argument(
        "input", metavar="IN", help="texture file (.csv, .txt, .npy, .wav) or synthetic:NAME[:SEED]"
    )
    p.add_argument(
        "-o", "--output", metavar="OUT.vtc", required=True, help="the .vtc file to write"
    )
    p.add_argument(
        "--method",
        choices=[
            "none",
            "linear",
            "log",
            "threshold",
            "threshold+linear",
            "threshold+log",
            "perceptual",
        ],
        help="lossy method (default: inferred from --levels/--shift/--step, else none); with "
        "--shift, linear/log become threshold+linear/log, and threshold with --levels becomes "
        "threshold+linear; perceptual: dead-zone steps shaped by the threshold curve and the "
        "signal's envelope (--step)",
    )
    p.add_argument("--levels", type=_int, metavar="L", help="quantization levels L (no default)")
    p.add_argument(
        "--shift", type=_float, metavar="DB", help="threshold shift b0 in dB (no default)"
    )
    p.add_argument(
        "--step",
        type=_float,
        metavar="W",
        help="relative step of the perceptual quantizer, a fraction of the signal's RMS "
        "(no default)",
    )
    p.add_argument(
        "--target",
        metavar="stsim:S|snr:DB|size:PCT",
        help="search the method's parameter (L, b0 or step): the smallest file with ST-SIM "
        ">= S or SNR >= DB, or the best quality within PCT %% of the 16-bit original "
        "(no default: the settings as given)",
    )
    p.add_argument(
        "--quantizer",
        choices=["paper", "midtread"],
        default="paper",
        help="linear quantizer: the paper's min..max grid (default) or mid-tread",
    )
    v = p.add_mutually_exclusive_group()
    v.add_argument(
        "--velocity",
        type=_float,
        metavar="MM_S",
        default=50.0,
        help="hand velocity for the spectra (default 50 mm/s, as the paper)",
    )
    v.add_argument(
        "--velocity-range",
        type=_range,
        metavar="LO:HI",
        help="velocity range of the scene (velocity-robust truncation)",
    )
    p.add_argument(
        "--band-hz",
        type=_band,
        metavar="HZ|none",
        default=1000.0,
        help="perceptual band (skin limit) in Hz (default 1000); 'none' keeps every component",
    )
    p.add_argument("--band-limit", dest="band_hz", type=_band, help=argparse.SUPPRESS)
    p.add_argument(
        "--refresh-hz",
        type=_float,
        metavar="HZ",
        default=3000.0,
        help="display refresh rate in Hz (default 3000)",
    )
    p.add_argument("--refresh", dest="refresh_hz", type=_float, help=argparse.SUPPRESS)
    p.add_argument(
        "--entropy",
        choices=["auto", "huffman", "rans", "fixed"],
        default="auto",
        help="entropy coder of the quantized symbols (default auto: the smallest of Huffman, "
        "rANS, fixed length and the fill variants, per stream)",
    )
    p.add_argument(
        "--curve",
        default="fingertip-default",
        metavar="NAME|CSV",
        help="detection-threshold curve (default fingertip-default)",
    )
    p.add_argument(
        "--detrend",
        choices=["mean", "linear", "none"],
        default="mean",
        help="removed before the DCT and stored exactly: the mean (default), a least-squares "
        "line, or nothing (the paper's pipeline, C_0 quantized); errors are on the rest",
    )
    p.add_argument(
        "--log-range",
        type=_float,
        metavar="DB",
        help="log quantizer: levels span at most DB below each sign's maximum, smaller values "
        "become zeros (default: down to the lowest shifted threshold for threshold+log, "
        "else 60 dB)",
    )
    p.add_argument(
        "--unit",
        choices=["um", "m/s2", "g", "m/s", "arb"],
        help="unit of a time signal's samples where the file states none (default arb); "
        "threshold methods convert m/s and m/s2 or g to displacement and refuse arb",
    )
    s = p.add_mutually_exclusive_group()
    s.add_argument(
        "--dx",
        type=_float,
        metavar="UM",
        help="sampling interval in um of a profile file that does not state it (no default)",
    )
    s.add_argument(
        "--rate",
        type=_float,
        metavar="HZ",
        help="the input is a time signal sampled at HZ (no default: a height profile)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_compress)

    d = sub.add_parser(
        "decompress",
        help="decode a .vtc file to a profile",
        description="Decode a .vtc file (checked: header, sizes, CRC) and write the decoded "
        "height profile as .csv or .npy.",
    )
    d.add_argument("input", metavar="IN.vtc", help="the .vtc file to decode")
    d.add_argument(
        "-o", "--output", metavar="OUT.(csv|npy)", required=True, help="profile file to write"
    )
    expansion = d.add_argument(
        "--max-expansion",
        type=_expansion,
        default=None,
        metavar="X",
        help="most output samples per byte of IN.vtc (default "
        "%(default_expansion)s; a texture truncated to its mean needs more when long)",
    )
    # read when the help is printed: building the parser of every command imports no codec
    expansion.default_expansion = _LazyDefault()
    d.set_defaults(func=_decompress)

    i = sub.add_parser(
        "inspect",
        help="print the header of a .vtc file",
        description="Print the header of a .vtc file: method, levels, shift, samples, "
        "spectrum size and the codec version that wrote it (the CRC and the header are "
        "checked; nothing is decoded).",
    )
    i.add_argument("input", metavar="IN.vtc", help="the .vtc file to read")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    i.set_defaults(func=_inspect)


class _LazyDefault:
    """:data:`experiment.codec.bitstream.MAX_EXPANSION` as text, imported when shown."""

    def __str__(self) -> str:
        return str(_default_expansion())


def _default_expansion() -> int:
    from experiment.codec.bitstream import MAX_EXPANSION

    return MAX_EXPANSION


def _expansion(text: str) -> float:
    v = _float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return v


def resolve_method(
    method: str | None, levels: int | None, shift: float | None, step: float | None = None
) -> str:
    """Combine --method with --levels/--shift/--step (truncation then quantization)."""
    if method is None and step is not None:
        return "perceptual"
    if method is None:
        if levels is not None and shift is not None:
            return "threshold+linear"
        if levels is not None:
            return "linear"
        return "threshold" if shift is not None else "none"
    if shift is not None and method in ("linear", "log"):
        return f"threshold+{method}"
    if levels is not None and method == "threshold":
        return "threshold+linear"
    return method


def asked_method(method: str | None, resolved: str, levels: int | None, shift: float | None) -> str:
    """The method as the user asked for it, for messages: ``--method threshold with --levels
    14 (that is threshold+linear)`` rather than the resolved name alone."""
    given = []
    if levels is not None:
        given.append(f"--levels {levels}")
    if shift is not None:
        given.append(f"--shift {shift:g}")
    if method is None:
        how = f" (from {' and '.join(given)})" if given else ""
        return f"method {resolved}{how}"
    if method == resolved:
        return f"--method {method}"
    return f"--method {method} with {' and '.join(given)} (that is {resolved})"


def _in_user_terms(message: str, asked: str, resolved: str) -> str:
    """A codec message that names ``method <resolved>`` restated as the user asked."""
    return message.replace(f"method {resolved}", asked, 1)


def load_input(
    spec: str,
    *,
    dx_um: float | None = None,
    rate_hz: float | None = None,
    unit: str | None = None,
):
    """Load IN: a texture file, or ``synthetic:NAME[:SEED]`` (a profile in um)."""
    from experiment.codec import textures
    from experiment.errors import InputError

    if spec.startswith("synthetic:"):
        name, _, seed = spec[len("synthetic:") :].partition(":")
        tex = textures.synthetic(name, seed=int(seed) if seed.isdigit() else 0)
    else:
        tex = textures.load(spec, dx_um=dx_um, rate_hz=rate_hz, unit=unit)
    if tex.kind == "profile" and unit not in (None, "um"):
        raise InputError(f"a height profile is in um; --unit {unit} is for time signals", path=spec)
    return tex


_SEARCH_START = {"levels": 2, "shift_db": 0.0, "step": 1.0}


def _compress(args: argparse.Namespace) -> int:
    from experiment.codec.pipeline import CodecParams, compress
    from experiment.codec.scene import curve_coverage_note
    from experiment.errors import CodecError
    from experiment.fileio import atomic_write
    from experiment.outputs import check_outputs

    check_outputs((("-o", args.output),), inputs=(args.input,))
    texture = load_input(args.input, dx_um=args.dx, rate_hz=args.rate, unit=args.unit)
    method = resolve_method(args.method, args.levels, args.shift, args.step)
    target = None
    if args.target is not None:
        from experiment.codec import ratecontrol

        target = ratecontrol.parse_target(args.target)
    try:
        fields = {
            "method": method,
            "levels": args.levels,
            "shift_db": args.shift,
            "step": args.step,
        }
        if target is not None:
            from experiment.codec import ratecontrol

            probe = CodecParams(**_searchable(fields), **_common(args))
            outcome = ratecontrol.search(texture, probe, target)
            params, report = outcome.params, outcome.report
        else:
            params = CodecParams(**fields, **_common(args))
            report = compress(texture, params)
    except CodecError as exc:
        asked = asked_method(args.method, method, args.levels, args.shift)
        raise CodecError(_in_user_terms(exc.message, asked, method), path=args.input) from None
    quality = _quality(texture, report, params)
    d = report.as_dict() | quality.as_dict()
    if target is not None:
        d["rate_control"] = outcome.as_dict(target)
    d["input"] = args.input
    d["output"] = args.output
    text = json.dumps(d, indent=2, allow_nan=False) if args.json else None  # before writing
    atomic_write(args.output, report.encoded.data)
    # notes after the file is written: a failed write is the one line a failure prints
    if quality.stsim is None:
        print(f"vibrotex compress: no ST-SIM/SPQI: {quality.reason}", file=sys.stderr)
    note = curve_coverage_note(texture, params)
    if note is not None:
        print(f"vibrotex compress: note: {note}", file=sys.stderr)
    if text is not None:
        print(text)
    else:
        _print_summary(args, texture, report, quality, d.get("rate_control"))
    return 0


def _common(args: argparse.Namespace) -> dict:
    """The CodecParams fields the command line sets besides the method's own."""
    return {
        "quantizer": args.quantizer,
        "velocity_mm_s": args.velocity,
        "velocity_range_mm_s": args.velocity_range,
        "skin_limit_hz": args.band_hz,
        "refresh_hz": args.refresh_hz,
        "entropy": args.entropy,
        "curve": args.curve,
        "detrend": args.detrend,
        "log_range_db": args.log_range,
    }


def _searchable(fields: dict) -> dict:
    """The method's fields with a placeholder for the one --target searches (so that the
    settings validate before the search replaces it)."""
    out = dict(fields)
    m = out["method"]
    if m == "perceptual" and out["step"] is None:
        out["step"] = _SEARCH_START["step"]
    if m in ("linear", "log") or (m.startswith("threshold+") and out["levels"] is None):
        out["levels"] = out["levels"] or 4
    if m.startswith("threshold") and out["shift_db"] is None:
        out["shift_db"] = _SEARCH_START["shift_db"]
    return out


def _quality(texture, report, params):
    """ST-SIM and SPQI of the decoded signal (None, with the reason, where unavailable)."""
    from experiment.codec.metrics import objective_quality

    return objective_quality(texture, report.decoded, params.velocity_mm_s)


def _print_summary(args, texture, report, quality, rate_control) -> None:
    s = report.encoded.stats
    e = report.errors
    pr = "n/a" if s.paper_ratio is None else f"{100 * s.paper_ratio:.1f} %"
    snr = "exact" if e.snr_db is None or math.isinf(e.snr_db) else f"{e.snr_db:.2f} dB"
    st = "n/a" if quality.stsim is None else f"{quality.stsim:.4f}"
    sp = "n/a" if quality.spqi is None else f"{quality.spqi:.4f}"
    tr = report.encoded.trend
    basis = {
        "none": "the whole signal, its mean included (--detrend none)",
        "mean": f"the AC part; the mean {tr.offset:.6g} {texture.unit} is stored exactly",
        "linear": f"the AC part; the line {tr.offset:.6g} {texture.unit} + "
        f"{tr.slope:.6g} {texture.unit}/sample is stored exactly",
    }[tr.kind]
    perc = (
        "no threshold for unit " + repr(texture.unit)
        if e.perceptual_error_components is None
        else f"{e.perceptual_error_components} error components above threshold"
    )
    print(
        f"{args.output}: {s.compressed_bytes} bytes = {100 * s.ratio:.2f} % of "
        f"{s.original_bytes} (16-bit original), {100 * s.ratio_in_band:.1f} % of the "
        f"in-band part; paper accounting {pr}; coder {s.entropy_coder}\n"
        f"components: {s.kept_components} in band of {s.total_components} "
        f"({s.dropped_components} above the display/skin limit dropped), "
        f"{s.nonzero_components} non-zero\n"
        f"error on {basis}: SNR {snr}, max |error| {e.max_abs_error:.4g} {texture.unit}, "
        f"{perc}; ST-SIM {st}, SPQI {sp}"
    )
    if rate_control is not None:
        print(
            f"target {rate_control['target']}: {rate_control['parameter']} = "
            f"{rate_control['value']:g} after {rate_control['evaluations']} settings"
        )


def _read_vtc_bytes(path: str) -> bytes:
    from experiment.fileio import read_bounded

    return read_bounded(path, _MAX_VTC_BYTES, follow_symlinks=False)  # a data file: no links


def _read_vtc(path: str, max_expansion: float | None = None):
    from experiment.codec.bitstream import MAX_EXPANSION
    from experiment.codec.pipeline import decode
    from experiment.errors import VibrotexError

    data = _read_vtc_bytes(path)
    limit = MAX_EXPANSION if max_expansion is None else max_expansion
    try:
        return decode(data, source=path, max_expansion=limit)
    except VibrotexError as exc:
        if exc.path:
            raise
        raise type(exc)(exc.message, path=path) from None


def _decompress(args: argparse.Namespace) -> int:
    from experiment.codec import textures
    from experiment.errors import InputError
    from experiment.outputs import check_outputs

    if not args.output.lower().endswith((".csv", ".npy")):
        raise InputError("output must end in .csv or .npy", path=args.output)
    check_outputs((("-o", args.output),), inputs=(args.input,))
    dec = _read_vtc(args.input, args.max_expansion)
    textures.save(dec.texture, args.output)
    print(f"{args.output}: {dec.texture.n} samples ({dec.header.method}, K={dec.header.k})")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from experiment.codec.bitstream import unpack
    from experiment.errors import CodecError

    data = _read_vtc_bytes(args.input)
    try:
        header, _, _ = unpack(data)  # the header only: nothing is decoded
    except CodecError as exc:
        raise CodecError(exc.message, path=args.input) from None
    h = header.as_dict()
    h["file"] = args.input
    if args.json:
        text = json.dumps(h, indent=2, allow_nan=False)  # whole, or not at all
        sys.stdout.write(text + "\n")
    else:
        for key, value in h.items():
            print(f"{key:>14}: {value}")
    return 0
