"""``vibrotex textures``: list, make and inspect textures (issue 2, section 2)."""

from __future__ import annotations

import argparse

from experiment.fileio import dumps_json


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``textures list | make | info`` to the ``vibrotex`` command line."""
    p = sub.add_parser(
        "textures",
        help="synthetic and loaded textures (list, make, info)",
        description="Synthetic material-like textures and texture files.",
    )
    tsub = p.add_subparsers(dest="textures_command", metavar="ACTION", parser_class=type(p))
    tsub.required = True

    p_list = tsub.add_parser(
        "list",
        help="the synthetic textures: Rq, Ra, spacing",
        description="List the synthetic material-like textures with their roughness (Rq, Ra) "
        "and feature spacing.",
    )
    p_list.add_argument("--json", action="store_true", help="print one JSON object")
    p_list.set_defaults(func=_list)

    p_make = tsub.add_parser(
        "make",
        help="write a synthetic texture to .csv or .npy",
        description="Write a synthetic texture (a seeded height profile) to a .csv or .npy file.",
    )
    p_make.add_argument("name", metavar="NAME", help="wood | sandpaper | leather")
    p_make.add_argument(
        "-o", "--output", required=True, metavar="FILE", help="output file, .csv or .npy"
    )
    p_make.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p_make.add_argument(
        "--samples",
        type=int,
        default=20000,
        metavar="N",
        help="number of samples (default 20000: 10 mm at 0.5 um)",
    )
    p_make.add_argument(
        "--dx", type=float, default=0.5, metavar="UM", help="sampling interval in um (default 0.5)"
    )
    p_make.set_defaults(func=_make)

    p_info = tsub.add_parser(
        "info",
        help="load a texture file and summarise it",
        description="Load a texture file (checked) and print its samples, spacing, length, "
        "roughness and spectrum summary.",
    )
    p_info.add_argument("file", metavar="FILE", help=".csv, .txt, .npy or .wav")
    g = p_info.add_mutually_exclusive_group()
    g.add_argument(
        "--dx",
        type=float,
        metavar="UM",
        help="sampling interval in um of a profile that does not state it (no default)",
    )
    g.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="the file is a time signal sampled at HZ (no default: a height profile)",
    )
    p_info.add_argument("--json", action="store_true", help="print one JSON object")
    p_info.set_defaults(func=_info)


def _list(args: argparse.Namespace) -> int:
    from experiment.codec.textures import MATERIALS

    if args.json:
        out = {
            name: {
                "rq_um": m.rq_um,
                "ra_um": m.ra_um,
                "spacing_mm": m.spacing_mm,
                "peak_hz_at_50_mm_s": m.peak_frequency_hz,
                "description": m.description,
                "basis": m.basis,
            }
            for name, m in MATERIALS.items()
        }
        print(dumps_json(out, indent=2))
        return 0
    for name, m in MATERIALS.items():
        print(
            f"{name:<10} Rq {m.rq_um:5.1f} um  Ra {m.ra_um:5.1f} um  "
            f"spacing {m.spacing_mm:5.2f} mm ({m.peak_frequency_hz:3.0f} Hz at 50 mm/s)  "
            f"{m.description}"
        )
    return 0


def _make(args: argparse.Namespace) -> int:
    from experiment.codec.textures import roughness_ra, roughness_rq, save, synthetic

    tex = synthetic(args.name, args.seed, n=args.samples, dx_um=args.dx)
    path = save(tex, args.output)
    print(
        f"wrote {path}: {tex.name} seed {args.seed}, {tex.n} samples every {tex.dx_um:g} um "
        f"({tex.n * tex.dx / 1000:g} mm), Rq {roughness_rq(tex.values):.3f} um, "
        f"Ra {roughness_ra(tex.values):.3f} um"
    )
    return 0


def _info(args: argparse.Namespace) -> int:
    from experiment.codec.textures import load, roughness_ra, roughness_rq, spectral_centroid_per_mm

    tex = load(args.file, dx_um=args.dx, rate_hz=args.rate)
    info: dict = {
        "file": str(args.file),
        "name": tex.name,
        "kind": tex.kind,
        "samples": tex.n,
        "unit": tex.unit,
        "dx_um": tex.dx_um,
        "rate_hz": tex.rate_hz,
        "length_um": tex.length_um,
        "duration_s": tex.duration_s,
        "rms": roughness_rq(tex.values),
        "mean_abs": roughness_ra(tex.values),
        "min": float(tex.values.min()),
        "max": float(tex.values.max()),
    }
    if tex.kind == "profile" and tex.n > 1 and info["rms"] > 0:
        info["centroid_per_mm"] = spectral_centroid_per_mm(tex)
    if "provenance" in tex.meta:
        info["provenance"] = tex.meta["provenance"]
    if args.json:
        print(dumps_json(info, indent=2))
        return 0
    if tex.kind == "profile":
        line = (
            f"{tex.n} samples every {tex.dx:g} um ({tex.n * tex.dx / 1000:g} mm), "
            f"Rq {info['rms']:.4g} um, Ra {info['mean_abs']:.4g} um"
        )
        if "centroid_per_mm" in info:
            c = info["centroid_per_mm"]
            line += f", spectral centroid {c:.3g}/mm ({50 * c:.3g} Hz at 50 mm/s)"
    else:
        line = (
            f"{tex.n} samples at {tex.rate_hz:g} Hz ({tex.duration_s:g} s), "
            f"RMS {info['rms']:.4g} {tex.unit}, range [{info['min']:.4g}, "
            f"{info['max']:.4g}]"
        )
    print(f"{args.file}: {tex.name} ({tex.kind}) {line}")
    return 0
