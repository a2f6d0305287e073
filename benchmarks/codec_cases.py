"""The codec benchmark's cases: what is measured (issue 2, section 6).

:mod:`benchmarks.bench_codec` runs these and reports them (tables, JSON, summary).

Textures: the synthetic ``wood``, ``sandpaper`` and ``leather`` (seed 0; 20,000 samples, the
10 mm at 0.5 um of Okamoto & Yamada 2013, Sec. 4) and the real recording
``G1EpoxyRasterPlate_Movement_X_test1.txt`` (a 10 kHz time signal from the LMT Haptic Texture
Database, read from ``$VIBROTEX_SHARED/data`` or ``<repo>/../shared/data``; skipped with a
reason where absent).

Cases (:func:`case_specs`, :func:`build_cases`): a texture, a method and level, and a band.
``default`` is the codec's default band limit (components the display renders and the skin
feels, 1 kHz at 50 mm/s: K = 400 of 20,000 for a profile); ``full`` sets
``skin_limit_hz=None`` and keeps every component, as the paper did. :func:`case_record`
measures one with :func:`experiment.codec.pipeline.compress` (which also checks that decoding
is bit exact) and times encode, decode (to all N samples, as ``vibrotex decompress``), the
display's decode of a profile (the table of the case's scene straight from the in-band
spectrum, :func:`experiment.display.table.table_from_vtc`) and a bare DCT + IDCT in
interleaved rounds (:func:`benchmarks.common.interleaved`).

Baselines (:func:`baselines`), measured in the same run on the same signal: a bare
orthonormal ``scipy.fft.dct`` + ``scipy.fft.idct`` of all N samples, and zlib (level 9) and
lzma (preset 6) of the 16-bit original (:func:`int16_original`: the profile quantized to
int16 over its range, as the paper counts 2 bytes a sample).

Where the time goes: :func:`stage_breakdown` times the codec's stages alone (DCT,
quantization, Huffman table, Huffman coding, container, dequantization, inverse DCT).

The entropy-coder comparison is its own case set, :mod:`benchmarks.codec_entropy`.
"""

from __future__ import annotations

import fnmatch
import lzma
import math
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .common import Timing, function_calls, interleaved, measure, ratio, shared_dir

__all__ = [
    "BANDS",
    "LEVELS",
    "LOSSLESS_TIMING",
    "REAL_FILE",
    "REAL_RATE_HZ",
    "REAL_UNIT",
    "SHIFTS_DB",
    "STAGE_CASES",
    "SYNTHETIC",
    "TIMING",
    "BenchTexture",
    "Case",
    "Spec",
    "baselines",
    "build_cases",
    "case_record",
    "case_specs",
    "dct_idct_timing",
    "int16_original",
    "load_textures",
    "matches",
    "stage_breakdown",
    "stage_params",
]

#: Quantization levels of the paper (Okamoto & Yamada 2013, Table of data sizes).
LEVELS: tuple[int, ...] = (4, 6, 8, 10, 12, 14)
#: Threshold shifts b0 in dB.
SHIFTS_DB: tuple[float, ...] = (-10.0, -5.0, 0.0, 2.0, 4.0, 6.0, 10.0)
#: Truncation + linear quantization pairs (b0 dB, L), as the paper combined them.
COMBOS: tuple[tuple[float, int], ...] = ((0.0, 14), (4.0, 8))
#: Relative steps w of the perceptual quantizer (issue 13).
STEPS: tuple[float, ...] = (0.1, 0.3, 1.0)
SYNTHETIC: tuple[str, ...] = ("wood", "sandpaper", "leather")
REAL_FILE = "G1EpoxyRasterPlate_Movement_X_test1.txt"
REAL_RATE_HZ = 10_000.0
#: The recording is an acceleration; the file states no unit. Threshold methods need one to
#: convert it to displacement: m/s2 is taken here, as in the tests (an assumption).
REAL_UNIT = "m/s2"
BANDS = ("default", "full")

#: Timing settings: (repeats, min_batch_s) for the cases and for the baselines.
TIMING = {
    False: {"repeats": 9, "min_batch_s": 0.01, "warmup": 2},
    True: {"repeats": 5, "min_batch_s": 0.0015, "warmup": 1},
}
#: zlib/lzma take milliseconds a call: a few single calls suffice.
LOSSLESS_TIMING = {
    False: {"repeats": 5, "min_batch_s": 0.0, "warmup": 1},
    True: {"repeats": 3, "min_batch_s": 0.0, "warmup": 0},
}


@dataclass(frozen=True)
class Spec:
    """A method and level, without texture or band: ``name`` is e.g. ``linear/L14``."""

    name: str
    params: dict[str, Any]
    bands: tuple[str, ...]


@dataclass(frozen=True)
class Case:
    """One benchmark case: ``id`` is ``<texture>/<spec>@<band>``."""

    id: str
    texture: str
    spec: str
    band: str
    params: Any  # experiment.codec.pipeline.CodecParams


def _b0(b: float) -> str:
    return f"b0={b:+g}"


def case_specs(quick: bool = False) -> list[Spec]:
    """The methods and levels to run; ``quick`` keeps a representative subset."""
    both = BANDS
    levels = (4, 8, 14) if quick else LEVELS
    shifts = (0.0, 4.0) if quick else SHIFTS_DB
    combos = COMBOS[:1] if quick else COMBOS
    specs = [Spec("none", {"method": "none"}, both)]
    for q in ("paper", "midtread"):
        tag = "linear" if q == "paper" else "midtread"
        specs += [
            Spec(f"{tag}/L{L}", {"method": "linear", "levels": L, "quantizer": q}, both)
            for L in levels
        ]
    specs += [Spec(f"log/L{L}", {"method": "log", "levels": L}, both) for L in levels]
    specs += [
        Spec(f"threshold/{_b0(b)}", {"method": "threshold", "shift_db": b}, ("default",))
        for b in shifts
    ]
    specs += [
        Spec(
            f"threshold+linear/{_b0(b)}/L{L}",
            {"method": "threshold+linear", "shift_db": b, "levels": L},
            ("default",),
        )
        for b, L in combos
    ]
    specs.append(
        Spec("linear/L14/fixed", {"method": "linear", "levels": 14, "entropy": "fixed"}, both)
    )
    specs.append(
        Spec("linear/L14/huffman", {"method": "linear", "levels": 14, "entropy": "huffman"}, both)
    )
    steps = STEPS[1:2] if quick else STEPS
    specs += [Spec(f"perceptual/w={w:g}", {"method": "perceptual", "step": w}, both) for w in steps]
    return specs


def matches(case_id: str, patterns: Sequence[str] | None) -> bool:
    """True if ``case_id`` matches one of the shell ``patterns`` (every id if None)."""
    return patterns is None or any(fnmatch.fnmatchcase(case_id, p) for p in patterns)


def build_cases(
    textures: Sequence[str], quick: bool = False, patterns: Sequence[str] | None = None
) -> list[Case]:
    """Every (texture, spec, band) case whose id matches one of ``patterns`` (all if None)."""
    from experiment.codec.pipeline import CodecParams

    out = []
    for tex in textures:
        for spec in case_specs(quick):
            for band in spec.bands:
                cid = f"{tex}/{spec.name}@{band}"
                if not matches(cid, patterns):
                    continue
                extra = {"skin_limit_hz": None} if band == "full" else {}
                params = CodecParams(**spec.params, **extra)
                out.append(Case(cid, tex, spec.name, band, params))
    return out


# ---------------------------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------------------------


def int16_original(x: NDArray[np.float64]) -> tuple[NDArray[np.int16], float, float]:
    """The 16-bit original: ``x`` quantized to int16 over its range [min, max].

    Returns ``(q, lo, scale)`` with x ~ lo + (q + 32768) * scale; a constant signal gives
    q = -32768 everywhere and scale 0.
    """
    lo, hi = float(np.min(x)), float(np.max(x))
    scale = (hi - lo) / 65535.0
    if scale == 0.0 or not math.isfinite(scale):
        return np.full(x.size, -32768, np.int16), lo, 0.0
    q = np.clip(np.floor((x - lo) / scale + 0.5), 0, 65535) - 32768
    return q.astype(np.int16), lo, scale


def _lossless(
    name: str,
    raw: bytes,
    comp: Callable[[bytes], bytes],
    decomp: Callable[[bytes], bytes],
    timing: dict[str, Any],
) -> dict[str, Any]:
    packed = comp(raw)
    if decomp(packed) != raw:  # pragma: no cover - a broken library
        raise RuntimeError(f"{name} round trip is not lossless")
    tc = measure(lambda: comp(raw), **timing)
    td = measure(lambda: decomp(packed), **timing)
    return {
        "bytes": len(packed),
        "ratio": len(packed) / len(raw),
        "compress_s": tc.median_s,
        "compress_min_s": tc.min_s,
        "decompress_s": td.median_s,
        "decompress_min_s": td.min_s,
    }


def dct_idct_timing(x: NDArray[np.float64], timing: dict[str, Any]) -> Timing:
    """Time a bare orthonormal scipy DCT-II + inverse DCT of all of ``x``."""
    from scipy import fft as sfft

    def both() -> None:
        sfft.idct(sfft.dct(x, type=2, norm="ortho"), type=2, norm="ortho")

    return measure(both, **timing)


def baselines(
    x: NDArray[np.float64],
    timing: dict[str, Any],
    lossless_timing: dict[str, Any] | None = None,
) -> dict:
    """Bare DCT + IDCT, DCT and IDCT alone, and zlib/lzma of the 16-bit original of ``x``."""
    from scipy import fft as sfft

    x = np.ascontiguousarray(x, dtype=np.float64)
    c = sfft.dct(x, type=2, norm="ortho")
    both = dct_idct_timing(x, timing)
    fwd = measure(lambda: sfft.dct(x, type=2, norm="ortho"), **timing)
    inv = measure(lambda: sfft.idct(c, type=2, norm="ortho"), **timing)
    q, lo, scale = int16_original(x)
    xq = lo + (q.astype(np.float64) + 32768.0) * scale
    err = float(np.sum((x - xq) ** 2))  # not np.dot: BLAS threads would spin
    sig = float(np.sum(x * x))
    out: dict[str, Any] = {
        "n": int(x.size),
        "original_bytes": 2 * int(x.size),
        "dct_idct_s": both.median_s,
        "dct_idct_min_s": both.min_s,
        "dct_s": fwd.median_s,
        "idct_s": inv.median_s,
        "timing": {"repeats": both.repeats, "number": both.number},
        "int16": {
            "scale_per_count": scale,
            "snr_db": (10 * math.log10(sig / err)) if err > 0 and sig > 0 else None,
        },
    }
    lt = timing if lossless_timing is None else lossless_timing
    raw = q.astype("<i2").tobytes()
    out["zlib"] = _lossless("zlib", raw, lambda b: zlib.compress(b, 9), zlib.decompress, lt) | {
        "level": 9
    }
    out["lzma"] = _lossless(
        "lzma", raw, lambda b: lzma.compress(b, preset=6), lzma.decompress, lt
    ) | {"preset": 6}
    return out


# ---------------------------------------------------------------------------------------------
# Where the time goes
# ---------------------------------------------------------------------------------------------

#: Stage breakdowns: (spec, band) on wood; the quick run keeps the first two.
STAGE_CASES: tuple[tuple[str, str], ...] = (
    ("linear/L14", "default"),
    ("linear/L14", "full"),
    ("log/L14", "full"),
)
_STAGES = (
    "dct",
    "quantize",
    "build_table",
    "huffman_encode",
    "encode",
    "unpack",
    "huffman_decode",
    "dequantize",
    "idct",
    "decode",
    "dct_idct",
)


def stage_breakdown(texture: Any, params: Any, timing: dict[str, Any]) -> dict[str, Any]:
    """Time the codec's stages one by one (public functions of its modules), interleaved.

    Encode: DCT of N samples, quantization of the K in-band components, Huffman table,
    Huffman encoding; decode: container parsing (CRC included), Huffman decoding,
    dequantization, inverse DCT to N samples. ``*_other`` is the whole minus its stages
    (band limit, zero map, serialisation, dataclasses, Python overhead).
    """
    from bitarray import bitarray
    from scipy import fft as sfft

    from experiment.codec import dct as dctmod
    from experiment.codec import huffman
    from experiment.codec.bitstream import unpack
    from experiment.codec.pipeline import band_limit, decode, encode
    from experiment.codec.quantize import dequantize, quantize

    x = texture.values
    n = texture.n
    k = band_limit(texture, params)
    c = dctmod.dct(x)[:k]
    kind = params.quantizer_kind
    values = c[c != 0.0] if kind == "log" else c
    idx, qp = quantize(values, params.levels, kind)
    table = huffman.build_table(idx)
    bits = huffman.encode(idx, table)
    packed = bits.tobytes()
    nbits = len(bits)

    def huff_decode() -> object:
        b = bitarray(endian="big")
        b.frombytes(packed)
        del b[nbits:]
        return huffman.decode(b, table, idx.size)

    data = encode(texture, params).data
    spectrum = np.zeros(k)
    fns = {
        "dct": lambda: dctmod.dct(x),
        "quantize": lambda: quantize(values, params.levels, kind),
        "build_table": lambda: huffman.build_table(idx),
        "huffman_encode": lambda: huffman.encode(idx, table),
        "encode": lambda: encode(texture, params),
        "unpack": lambda: unpack(data),
        "huffman_decode": huff_decode,
        "dequantize": lambda: dequantize(idx, qp),
        "idct": lambda: dctmod.idct(spectrum, n=n),
        "decode": lambda: decode(data),
        "dct_idct": lambda: sfft.idct(sfft.dct(x, type=2, norm="ortho"), type=2, norm="ortho"),
    }
    rounds = interleaved(fns, **timing)
    t = {name: rounds.timing(name).median_s for name in _STAGES}
    enc_parts = ("dct", "quantize", "build_table", "huffman_encode")
    dec_parts = ("unpack", "huffman_decode", "dequantize", "idct")
    t["encode_other"] = t["encode"] - sum(t[p] for p in enc_parts)
    t["decode_other"] = t["decode"] - sum(t[p] for p in dec_parts)
    return {
        "texture": texture.name,
        "kept_components": k,
        "stored_components": int(values.size),
        "seconds": t,
        "vs_dct_idct": {name: ratio(v, t["dct_idct"]) for name, v in t.items()},
        "encode_decode_vs_dct": rounds.ratio(("encode", "decode"), ("dct_idct",))[0],
    }


def stage_params(spec: str, band: str) -> Any:
    """The :class:`~experiment.codec.pipeline.CodecParams` of a stage breakdown on wood."""
    from experiment.codec.pipeline import CodecParams

    method, level = spec.split("/L")
    return CodecParams(
        method="linear" if method == "linear" else method,
        levels=int(level),
        skin_limit_hz=None if band == "full" else 1000.0,
    )


# ---------------------------------------------------------------------------------------------
# Cases
# ---------------------------------------------------------------------------------------------


@dataclass
class BenchTexture:
    """A texture under test: its name, the loaded texture, its source, its baselines."""

    name: str
    texture: Any
    source: str
    baseline: dict = field(default_factory=dict)


def load_textures(names: Sequence[str], skipped: list[dict]) -> list[BenchTexture]:
    """The synthetic textures (seed 0) and the real recording; an absent one is skipped."""
    from experiment.codec import textures

    out = []
    for name in names:
        if name in SYNTHETIC:
            out.append(BenchTexture(name, textures.synthetic(name, 0), f"synthetic:{name}:seed=0"))
            continue
        path = shared_dir() / "data" / REAL_FILE
        if not path.is_file():
            reason = f"real recording not found at {path} (set VIBROTEX_SHARED)"
            skipped.append({"texture": name, "reason": reason})
            print(f"bench_codec: skipping {name}: {reason}", file=sys.stderr)
            continue
        tex = textures.load(path, rate_hz=REAL_RATE_HZ, name=name, unit=REAL_UNIT)
        out.append(BenchTexture(name, tex, str(path)))
    return out


def _display_decoder(texture: Any, params: Any, data: bytes) -> Any:
    """The display's decoder for a profile: the table of the scene, straight from the file's
    spectrum (:func:`experiment.display.table.table_from_vtc`, as stimulus preparation does);
    None for a time signal."""
    if texture.kind != "profile":
        return None
    from experiment.display.table import table_from_vtc

    v_min, v_max = params.velocities
    band = params.skin_limit_hz if params.skin_limit_hz is not None else 1000.0
    scene = {"refresh_hz": params.refresh_hz, "v_min_mm_s": v_min, "v_max_mm_s": v_max}
    return lambda: table_from_vtc(data, band_hz=band, **scene)


def case_record(case: Case, tex: BenchTexture, timing: dict[str, Any]) -> dict[str, Any]:
    """Measure one case: sizes and errors of :func:`~experiment.codec.pipeline.compress`,
    and encode, decode and the bare DCT + IDCT timed in interleaved rounds."""
    from scipy import fft as sfft

    from experiment.codec.pipeline import compress, decode, encode

    texture = tex.texture
    x = texture.values
    report = compress(texture, case.params, quality=True)  # also checks decode is bit exact
    data = report.encoded.data
    fns = {
        "dct_idct": lambda: sfft.idct(sfft.dct(x, type=2, norm="ortho"), type=2, norm="ortho"),
        "encode": lambda: encode(texture, case.params),
        "decode": lambda: decode(data),
    }
    display = _display_decoder(texture, case.params, data)
    if display is not None:
        fns["display"] = display
    rounds = interleaved(fns, **timing)
    t_enc, t_dec, t_base = (rounds.timing(k) for k in ("encode", "decode", "dct_idct"))
    vs_dct, vs_dct_min = rounds.ratio(("encode", "decode"), ("dct_idct",))
    disp: dict[str, Any] = {"display_decode_s": None, "encode_display_vs_dct": None}
    if display is not None:
        disp["display_decode_s"] = rounds.timing("display").median_s
        disp["encode_display_vs_dct"] = rounds.ratio(("encode", "display"), ("dct_idct",))[0]
        disp["display_samples"] = display().n
        disp["display_calls"] = function_calls(display)
    # what the interpreter dispatches: unlike a time, a count the machine's load cannot move
    calls = {f"{k}_calls": function_calls(fns[k]) for k in ("encode", "decode", "dct_idct")}
    s = report.encoded.stats.as_dict()
    e = report.errors.as_dict()
    p = case.params
    return {
        "id": case.id,
        "texture": case.texture,
        "kind": texture.kind,
        "n": texture.n,
        "spec": case.spec,
        "band": case.band,
        "method": p.method,
        "quantizer": p.quantizer_kind,
        "levels": p.levels,
        "shift_db": p.shift_db,
        "entropy": report.encoded.header.entropy,
        "skin_limit_hz": p.skin_limit_hz,
        "encode_s": t_enc.median_s,
        "encode_min_s": t_enc.min_s,
        "decode_s": t_dec.median_s,
        "decode_min_s": t_dec.min_s,
        "dct_idct_s": t_base.median_s,
        "encode_decode_vs_dct": vs_dct,
        "encode_decode_vs_dct_min": vs_dct_min,
        **disp,
        **calls,
        "timing": {"rounds": t_enc.repeats, "numbers": rounds.numbers, "interleaved": True},
        **s,
        "zero_components": s["kept_components"] - s["nonzero_components"],
        **e,
        "stsim": report.quality.stsim,
        "spqi": report.quality.spqi,
        "step": p.step,
        "alphabet": report.encoded.header.levels,
    }
