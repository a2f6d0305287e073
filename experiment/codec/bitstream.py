"""The ``.vtc`` bitstream: a self-describing, checksummed file of one encoded texture.

Layout (all integers little-endian; see ``docs/reference/vtc.md``)::

    offset size  field
    0      4     magic b"VTC\\x1a"
    4      1     format version (4 for the perceptual quantizer, whose side section v4
                 extends; 3 for the others, whose layout v4 leaves alone; versions 1 and 2,
                 without the fields marked v2 or v3, still decode)
    5      1     kind: 0 profile, 1 time signal
    6      1     method: 0 none, 1 linear, 2 log, 3 threshold, 4 threshold+linear, 5 threshold+log,
                 6 perceptual (v2)
    7      1     quantizer: 0 raw float64, 1 linear (paper), 2 linear (mid-tread), 3 log,
                 4 perceptual dead-zone mid-tread (v2)
    8      1     entropy coder of the symbol section: 0 raw, 1 canonical Huffman, 2 fixed
                 length, 3 rANS (v2), 4 geometric model a band (v4, perceptual)
    9      1     zero map: 0 none, 1 bitmap, 2 run lengths of the stored positions,
                 3 run lengths of the zeroed positions (both Huffman coded)
    10     2     fill: 0 = components the zero map leaves out are 0; f > 0 = they take the
                 value of quantization level f - 1 (the dominant level of a mid-rise grid)
    12     4     N, samples of the signal
    16     4     K, in-band components kept by the band limit (components k >= K are zero)
    20     4     M, stored (non-zero) components
    24     4     L, quantization levels (0 for raw)
    28     4     n_neg, levels given to negative values (log quantizer)
    32     8     spacing: dx in um (profile) or sampling rate in Hz (time signal)
    40     8*6   velocity, v_min, v_max (mm/s), shift b0 (dB, NaN if none),
                 skin limit (Hz, 0 = no band limit), display refresh rate (Hz)
    88     8*4   quantizer parameters base, step, base2, step2 (float64)
    120    2     fill2 (v2): 0, or f > 0: the zero map's unlisted positions take level fill - 1
                 or level fill2 - 1, as the selector at the start of the symbol section says
    122    1+n   length n and UTF-8 name of the threshold curve (informative) [v1: at 120]
    ...    1+u   length u and UTF-8 unit of the samples ("um" for height profiles)
    ...    1+8t  (v3) u8: bits 0-1 detrend (0 none, 1 mean, 2 linear), bit 2 set when a
                 log range follows; then the removed part's offset (float64, unless none)
                 and slope per sample (float64, linear only), exact: the decoder adds
                 (i - (N-1)/2) slope + offset to sample i; then the log range R in dB of the
                 log quantizer's floor (float64, informative)
    ...    4+Q   quantizer side section (v2): u32 length Q, then Q bytes (the perceptual
                 quantizer's envelope and step table, and from v4 its coded length K_c and
                 energy codes: :mod:`experiment.codec.perceptual`; empty for the others)
    ...    4+Z   zero-map section: u32 length Z, then Z bytes
    ...    4+S   symbol section: u32 length S, then S bytes
    ...    4     CRC-32 (zlib) of every byte before it

A run-length zero map starts with a byte: 1, then the marked positions as u32 (for at most
8 of them), or 0, then a Huffman block of the gaps between marked positions.
With fill2 the symbol section starts with the selector: one bit (MSB first, packed, padded to
a byte) for each position the zero map leaves out, 0 = fill, 1 = fill2; the coded symbols follow.
An rANS symbol section is the block of :mod:`experiment.codec.rans`.
A Huffman block (zero map or symbols) is: u8 symbol width w (1, 2 or 4 bytes), the table
(u8 longest code length m, m x u32 number of codes per length, symbols in canonical order as
w-byte integers), u64 payload length in bits, payload bytes. A fixed-length symbol section is
u8 bits per index b = max(1, ceil(log2 L)) followed by the indices packed MSB first.

:func:`unpack` checks every field against the file's size and against fixed limits
before anything is allocated from it: the method agrees with the quantizer and the entropy
coder, every float is finite and in range, and N is at most :data:`MAX_EXPANSION` samples a
byte of the file (:func:`check_expansion`; a decoder may raise the limit).
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, fields

from experiment.codec.detrend import DETRENDS
from experiment.codec.huffman import need
from experiment.codec.textures.model import UNIT_RE
from experiment.errors import CodecError

__all__ = [
    "Header",
    "MAGIC",
    "VERSION",
    "METHODS",
    "QUANTIZERS",
    "ENTROPY",
    "ZEROMAPS",
    "READABLE_VERSIONS",
    "pack",
    "unpack",
    "unpack_all",
    "MAX_EXPANSION",
    "MAX_SAMPLES",
    "check_expansion",
    "written_version",
]

MAGIC = b"VTC\x1a"
VERSION = 4
#: Versions this decoder reads (1: before fill2, the side section and the methods, quantizers
#: and coders marked v2; 2: before the removed-trend field; 3: before the perceptual side
#: section's K_c and energy codes).
READABLE_VERSIONS = (1, 2, 3, 4)
#: Files of the other quantizers, whose layout version 4 leaves as it was, are written as
#: version 3: their bytes stay those of the version 3 codec.
_UNCHANGED_SINCE_V3 = 3
METHODS = (
    "none",
    "linear",
    "log",
    "threshold",
    "threshold+linear",
    "threshold+log",
    "perceptual",
)
QUANTIZERS = ("raw", "paper", "midtread", "log", "perceptual")
ENTROPY = ("raw", "huffman", "fixed", "rans", "geometric")
#: Enumeration values a version-1 file may hold (method, quantizer, entropy coder).
_V1_LIMITS = (6, 4, 3)
ZEROMAPS = ("none", "bitmap", "runlength", "zeroruns")
KINDS = ("profile", "time")
#: Largest signal a decoder will reconstruct (2**24 samples = 128 MiB of float64).
MAX_SAMPLES = 1 << 24
#: Default bound on the output of a decoder: at most this many samples per byte of the
#: file (8 KiB of float64 a byte). A texture of 20,000 samples truncated to its mean is a
#: 166-byte file, 120 samples a byte; 2**17 samples truncated to the mean, 790 a byte.
MAX_EXPANSION = 1024
#: Which quantizers each method uses (a header that pairs them otherwise is refused).
_METHOD_QUANTIZERS = {
    "none": ("raw",),
    "threshold": ("raw",),
    "linear": ("paper", "midtread"),
    "threshold+linear": ("paper", "midtread"),
    "log": ("log",),
    "threshold+log": ("log",),
    "perceptual": ("perceptual",),
}

_FIXED = struct.Struct("<4sBBBBBBHIIIII7d4d")
#: Header fields stored as the 11 doubles of ``_FIXED``, in order.
_FLOAT_FIELDS = (
    "spacing",
    "velocity_mm_s",
    "v_min_mm_s",
    "v_max_mm_s",
    "shift_db",
    "skin_limit_hz",
    "refresh_hz",
    "base",
    "step",
    "base2",
    "step2",
)
_V2_EXTRA = struct.Struct("<H")


@dataclass(frozen=True)
class Header:
    """Every parameter of a ``.vtc`` file (see the module docstring for the layout)."""

    kind: str
    method: str
    quantizer: str
    entropy: str
    zeromap: str
    n: int
    k: int
    m: int
    levels: int
    n_neg: int
    spacing: float
    velocity_mm_s: float
    v_min_mm_s: float
    v_max_mm_s: float
    shift_db: float
    skin_limit_hz: float
    refresh_hz: float
    base: float
    step: float
    base2: float
    step2: float
    curve: str = ""
    unit: str = "um"
    fill: int = 0
    version: int = VERSION
    fill2: int = 0
    detrend: str = "none"
    offset: float = 0.0
    slope: float = 0.0
    log_range_db: float = math.nan

    def as_dict(self) -> dict:
        """JSON-able dict (NaN shift and log range become None)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        for key in ("shift_db", "log_range_db"):
            if isinstance(d[key], float) and math.isnan(d[key]):
                d[key] = None
        return d


def pack(header: Header, zeromap: bytes, symbols: bytes, side: bytes = b"") -> bytes:
    """Serialise a header and its sections and append the CRC-32: version 4 for the
    perceptual quantizer (its side section's layout), version 3 for the others."""
    fixed = _FIXED.pack(
        MAGIC,
        written_version(header.quantizer),
        KINDS.index(header.kind),
        METHODS.index(header.method),
        QUANTIZERS.index(header.quantizer),
        ENTROPY.index(header.entropy),
        ZEROMAPS.index(header.zeromap),
        header.fill,
        header.n,
        header.k,
        header.m,
        header.levels,
        header.n_neg,
        header.spacing,
        header.velocity_mm_s,
        header.v_min_mm_s,
        header.v_max_mm_s,
        header.shift_db,
        header.skin_limit_hz,
        header.refresh_hz,
        header.base,
        header.step,
        header.base2,
        header.step2,
    )
    name = header.curve.encode("utf-8")[:255]
    unit = header.unit.encode("utf-8")[:255]
    body = b"".join(
        [
            fixed,
            _V2_EXTRA.pack(header.fill2),
            struct.pack("<B", len(name)),
            name,
            struct.pack("<B", len(unit)),
            unit,
            _pack_trend(header),
            struct.pack("<I", len(side)),
            side,
            struct.pack("<I", len(zeromap)),
            zeromap,
            struct.pack("<I", len(symbols)),
            symbols,
        ]
    )
    return body + struct.pack("<I", zlib.crc32(body))


def written_version(quantizer: str) -> int:
    """The version :func:`pack` writes for a quantizer: the oldest whose layout holds it."""
    return VERSION if quantizer == "perceptual" else _UNCHANGED_SINCE_V3


def _pack_trend(header: Header) -> bytes:
    """Version 3's trend field: flags, then offset, slope and log range as they apply."""
    code = DETRENDS.index(header.detrend)
    has_range = not math.isnan(header.log_range_db)
    values = [header.offset] if code >= 1 else []
    if code == 2:
        values.append(header.slope)
    if has_range:
        values.append(header.log_range_db)
    return struct.pack(f"<B{len(values)}d", code | (4 if has_range else 0), *values)


def _unpack_trend(buf: memoryview, off: int) -> tuple[dict, int]:
    """Read what :func:`_pack_trend` wrote at ``off``; return its fields and the new offset."""
    need(buf, off, 1)
    (flags,) = struct.unpack_from("<B", buf, off)
    off += 1
    if flags & ~0b111:
        raise CodecError(f"unknown trend flags {flags:#x}")
    code, has_range = flags & 3, bool(flags & 4)
    kind = _enum(DETRENDS, code, "detrend")
    count = min(code, 2) + has_range
    need(buf, off, 8 * count)
    values = list(struct.unpack_from(f"<{count}d", buf, off))
    off += 8 * count
    out = {
        "detrend": kind,
        "offset": values.pop(0) if code >= 1 else 0.0,
        "slope": values.pop(0) if code == 2 else 0.0,
        "log_range_db": values.pop(0) if has_range else math.nan,
    }
    return out, off


def _enum(table: tuple[str, ...], value: int, what: str) -> str:
    if value >= len(table):
        raise CodecError(f"unknown {what} code {value}")
    return table[value]


def unpack(data: bytes) -> tuple[Header, memoryview, memoryview]:
    """Parse and check a ``.vtc`` file; return its header, zero-map and symbol sections.

    Raises
    ------
    CodecError
        If the file is truncated, fails its CRC, or holds an implausible field.
    """
    header, zeromap, symbols, _ = unpack_all(data)
    return header, zeromap, symbols


def unpack_all(data: bytes) -> tuple[Header, memoryview, memoryview, memoryview]:
    """:func:`unpack`, and the quantizer side section (empty in version 1 files)."""
    buf = memoryview(data)
    if len(buf) < 4 or bytes(buf[:4]) != MAGIC:
        raise CodecError("not a .vtc file (bad magic number)")
    if len(buf) < _FIXED.size + 2 + 8 + 4:
        raise CodecError(f"truncated: {len(buf)} bytes is shorter than any .vtc header")
    (crc,) = struct.unpack_from("<I", buf, len(buf) - 4)
    if zlib.crc32(buf[:-4]) != crc:
        raise CodecError("CRC-32 mismatch: the file is corrupt or truncated")
    f = _FIXED.unpack_from(buf, 0)
    version = f[1]
    if version not in READABLE_VERSIONS:
        raise CodecError(
            f"unsupported .vtc version {version} (this vibrotex reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))})"
        )
    if version == 1 and any(v >= lim for v, lim in zip(f[3:6], _V1_LIMITS, strict=True)):
        raise CodecError("version 1 file with a method, quantizer or coder of version 2")
    kind = _enum(KINDS, f[2], "kind")
    method = _enum(METHODS, f[3], "method")
    quantizer = _enum(QUANTIZERS, f[4], "quantizer")
    entropy = _enum(ENTROPY, f[5], "entropy coder")
    zeromap = _enum(ZEROMAPS, f[6], "zero map")
    fill = f[7]
    n, k, m, levels, n_neg = f[8:13]
    floats = f[13:]
    off = _FIXED.size
    fill2 = 0
    if version >= 2:
        need(buf, off, _V2_EXTRA.size)
        (fill2,) = _V2_EXTRA.unpack_from(buf, off)
        off += _V2_EXTRA.size
    strings = []
    for what in ("curve name", "unit"):
        need(buf, off, 1)
        (length,) = struct.unpack_from("<B", buf, off)
        off += 1
        need(buf, off, length)
        try:
            strings.append(bytes(buf[off : off + length]).decode("utf-8"))
        except UnicodeDecodeError:
            raise CodecError(f"{what} is not UTF-8") from None
        off += length
    curve, unit = strings
    trend: dict = {}
    if version >= 3:
        trend, off = _unpack_trend(buf, off)
    h = Header(
        kind,
        method,
        quantizer,
        entropy,
        zeromap,
        n,
        k,
        m,
        levels,
        n_neg,
        **dict(zip(_FLOAT_FIELDS, floats, strict=True)),
        curve=curve,
        unit=unit,
        fill=fill,
        version=version,
        fill2=fill2,
        **trend,
    )
    _check(h)
    names = ("quantizer side", "zero map", "symbol") if version >= 2 else ("zero map", "symbol")
    # a version 1 file has no side section
    sections: list[memoryview] = [] if version >= 2 else [buf[off:off]]
    for what in names:
        need(buf, off, 4)
        (size,) = struct.unpack_from("<I", buf, off)
        off += 4
        if off + size > len(buf) - 4:
            raise CodecError(f"truncated: {what} section of {size} bytes overruns the file")
        sections.append(buf[off : off + size])
        off += size
    if off != len(buf) - 4:
        raise CodecError(f"{len(buf) - 4 - off} unexpected bytes before the CRC")
    side_sec, zeromap_sec, symbol_sec = sections
    if len(side_sec) and h.quantizer != "perceptual":
        raise CodecError(f"quantizer side section present for the {h.quantizer} quantizer")
    return h, zeromap_sec, symbol_sec, side_sec


def check_expansion(h: Header, nbytes: int, max_expansion: float | None = MAX_EXPANSION) -> None:
    """Refuse a header whose N exceeds ``max_expansion`` samples per byte of the file.

    A few bytes of header can declare 2**24 samples; this bounds what decoding allocates by
    the size of its input (None lifts the bound, for files this process has just encoded).
    """
    if max_expansion is not None and h.n > max_expansion * nbytes:
        raise CodecError(
            f"N={h.n} samples from a {nbytes}-byte file is more than {max_expansion:g} samples "
            "per byte (raise the limit with --max-expansion if the file is genuine)"
        )


def _check(h: Header) -> None:
    """Reject implausible headers before anything is allocated from them."""
    _check_method(h)
    _check_floats(h)
    if not 1 <= h.n <= MAX_SAMPLES:
        raise CodecError(f"implausible sample count N={h.n} (limit {MAX_SAMPLES})")
    if not 1 <= h.k <= h.n:
        raise CodecError(f"implausible band limit K={h.k} for N={h.n}")
    if h.m > h.k:
        raise CodecError(f"header stores M={h.m} components of only K={h.k}")
    if h.quantizer == "raw":
        if h.levels != 0 or h.entropy != "raw":
            raise CodecError("raw spectrum with quantization levels or an entropy coder")
    else:
        if not 2 <= h.levels <= 65536:
            raise CodecError(f"implausible number of levels L={h.levels}")
        if h.entropy == "raw":
            raise CodecError("quantized spectrum without an entropy coder")
    if h.n_neg > max(h.levels, 0):
        raise CodecError(f"n_neg={h.n_neg} exceeds L={h.levels}")
    if h.fill and (h.quantizer in ("raw", "log") or h.fill > h.levels):
        raise CodecError(f"fill level {h.fill - 1} is not a level of this {h.quantizer} quantizer")
    if h.fill2 and (not h.fill or h.fill2 == h.fill or h.fill2 > h.levels):
        raise CodecError(f"second fill level {h.fill2 - 1} without a distinct first fill level")
    # a version 4 perceptual file codes K_c <= K components (its side section says K_c)
    coded_prefix = h.quantizer == "perceptual" and h.version >= 4
    if h.entropy == "geometric" and not (coded_prefix and h.zeromap == "none" and not h.fill):
        raise CodecError("the geometric coder codes only a version 4 perceptual stream, whole")
    if h.zeromap == "none" and h.m != h.k and not coded_prefix:
        raise CodecError(f"no zero map but M={h.m} != K={h.k}")
    if not (math.isfinite(h.spacing) and h.spacing > 0):
        raise CodecError(f"implausible sample spacing {h.spacing!r}")
    for name in ("base", "step", "base2", "step2"):
        if not math.isfinite(getattr(h, name)):
            raise CodecError(f"quantizer parameter {name} is not finite")
    if h.step < 0 or h.step2 < 0:
        raise CodecError("negative quantizer step")
    if not UNIT_RE.match(h.unit) or (h.kind == "profile" and h.unit != "um"):
        raise CodecError(f"implausible unit {h.unit!r} for a {h.kind}")
    _check_trend(h)


def _check_trend(h: Header) -> None:
    """The removed part must be finite and match its kind; the log range NaN or >= 0."""
    if not (math.isfinite(h.offset) and math.isfinite(h.slope)):
        raise CodecError("the removed trend is not finite")
    if (h.detrend == "none" and (h.offset or h.slope)) or (h.detrend == "mean" and h.slope):
        raise CodecError(f"removed trend does not match detrend {h.detrend}")
    if not (math.isnan(h.log_range_db) or h.log_range_db >= 0):
        raise CodecError(f"implausible log range {h.log_range_db!r} dB")


def _check_method(h: Header) -> None:
    """The method, quantizer and shift of a header agree (as :func:`pack` writes them)."""
    if h.quantizer not in _METHOD_QUANTIZERS[h.method]:
        raise CodecError(f"method {h.method} does not use the {h.quantizer} quantizer")
    threshold = h.method.startswith("threshold")
    if threshold and not math.isfinite(h.shift_db):
        raise CodecError(f"method {h.method} needs a finite shift b0, got {h.shift_db!r}")
    if not threshold and not math.isnan(h.shift_db):
        raise CodecError(f"method {h.method} has no shift, but the header holds {h.shift_db!r}")


def _check_floats(h: Header) -> None:
    """Velocities, rates and limits are finite and in range."""
    for name in ("velocity_mm_s", "v_min_mm_s", "v_max_mm_s", "refresh_hz"):
        value = getattr(h, name)
        if not (math.isfinite(value) and value > 0):
            raise CodecError(f"implausible {name} {value!r} (must be finite and positive)")
    if not h.v_min_mm_s <= h.v_max_mm_s:
        raise CodecError(f"velocity range {h.v_min_mm_s!r}..{h.v_max_mm_s!r} is reversed")
    if not (math.isfinite(h.skin_limit_hz) and h.skin_limit_hz >= 0):
        raise CodecError(f"implausible skin limit {h.skin_limit_hz!r} Hz")
