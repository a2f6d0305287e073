"""Crafted hostile inputs: the reproductions of issue 10, shared by tests and fuzz seeds.

Each builder returns the bytes of a file that broke v1 (what it did is in the docstring).
The ``.vtc`` files are well formed apart from the one field under attack (valid CRC, valid
layout), so that they reach the code they target. :func:`vtc_seeds` and
:func:`protocol_seeds` give them all, with a few valid files, as the corpus of the fuzz
harnesses in this folder.
"""

from __future__ import annotations

import struct
from dataclasses import replace

import numpy as np

from experiment.codec import bitstream
from experiment.codec.bitstream import Header, pack

__all__ = [
    "base_header",
    "fixed_many_symbols",
    "huffman_long_payload",
    "huge_n_header",
    "method_quantizer_mismatch",
    "nan_velocity",
    "overflowing_base",
    "overflowing_spectrum",
    "protocol_seeds",
    "vtc_seeds",
]


def base_header(**changes: object) -> Header:
    """A plausible header (linear method, L = 2, paper quantizer, Huffman, no zero map)."""
    h = Header(
        kind="profile",
        method="linear",
        quantizer="paper",
        entropy="huffman",
        zeromap="none",
        n=1,
        k=1,
        m=1,
        levels=2,
        n_neg=0,
        spacing=0.5,
        velocity_mm_s=50.0,
        v_min_mm_s=50.0,
        v_max_mm_s=50.0,
        shift_db=float("nan"),
        skin_limit_hz=1000.0,
        refresh_hz=3000.0,
        base=-1.0,
        step=2.0,
        base2=0.0,
        step2=0.0,
    )
    return replace(h, **changes)  # type: ignore[arg-type]


def _one_symbol_table() -> bytes:
    """Huffman table of one symbol (0) with a 1-bit code, as ``streams.huffman_block``."""
    return struct.pack("<BB", 1, 1) + struct.pack("<I", 1) + bytes([0])


def huffman_long_payload(payload_bytes: int = 8 << 20) -> bytes:
    """M = 1 with ``payload_bytes`` of Huffman payload (v1: every symbol decoded, 8 MB of
    payload took 10.6 s and 1.08 GB before the count was compared with M)."""
    block = _one_symbol_table() + struct.pack("<Q", 8 * payload_bytes) + bytes(payload_bytes)
    return pack(base_header(), b"", block)


def huge_n_header(n: int = 1 << 24) -> bytes:
    """A ~150-byte file that declares N = 2**24 samples (v1: ``decode`` 569 MB, ``inspect``
    583 MB, ``decompress`` wrote 268 MB): the mean only, raw, in a position-list zero map."""
    h = base_header(
        method="none",
        quantizer="raw",
        entropy="raw",
        zeromap="runlength",
        n=n,
        k=n,
        m=1,
        levels=0,
        base=0.0,
        step=0.0,
    )
    zmap = b"\x01" + struct.pack("<I", 0)
    return pack(h, zmap, struct.pack("<d", 1.0))


def fixed_many_symbols(m: int = 1 << 24, levels: int = 65536) -> bytes:
    """A fixed-length stream of M indices (v1: an M x b int64 bit matrix, 2.55 GB for
    M = 2**24 at b = 16). Every index is 0."""
    b = max(1, int(np.ceil(np.log2(levels))))
    h = base_header(entropy="fixed", n=m, k=m, m=m, levels=levels, step=1.0 / levels)
    return pack(h, b"", bytes([b]) + bytes((m * b + 7) // 8))


def nan_velocity() -> bytes:
    """A header whose velocity is NaN (v1: ``inspect --json`` printed half a document)."""
    return pack(base_header(velocity_mm_s=float("nan")), b"", _one_symbol_table() + _bits1())


def method_quantizer_mismatch() -> bytes:
    """Method ``none`` with the paper's quantizer (v1 decoded it)."""
    return pack(base_header(method="none"), b"", _one_symbol_table() + _bits1())


def overflowing_spectrum(n: int = 64) -> bytes:
    """A raw spectrum of huge but finite components whose inverse DCT overflows (v1 raised
    InputError from the Texture without naming the file)."""
    h = base_header(method="none", quantizer="raw", entropy="raw", n=n, k=n, m=n, levels=0)
    h = replace(h, base=0.0, step=0.0)
    return pack(h, b"", np.full(n, 1.7e308, "<f8").tobytes())


def overflowing_base(n: int = 64) -> bytes:
    """A linear quantizer whose base is huge but finite, every index 0: each dequantized
    component is finite, their inverse DCT overflows (v1: ``decode`` raised InputError from
    the Texture, and the command line did not name the file)."""
    h = base_header(n=n, k=n, m=n, base=1.7e308, step=1.0)
    payload = struct.pack("<Q", n) + bytes((n + 7) // 8)
    return pack(h, b"", _one_symbol_table() + payload)


def _bits1() -> bytes:
    """Payload of one 1-bit symbol: bit count 1, one byte."""
    return struct.pack("<Q", 1) + b"\x00"


def vtc_seeds() -> list[bytes]:
    """Seed corpus for the ``.vtc`` fuzzers: every crafted file (scaled down) and valid ones."""
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.codec.textures import Texture

    rng = np.random.default_rng(0)
    tex = Texture(np.cumsum(rng.standard_normal(512)) * 0.1, dx_um=0.5, name="walk")
    valid = [
        encode(tex, CodecParams(**kw)).data
        for kw in (
            {},
            {"method": "linear", "levels": 14},
            {"method": "linear", "levels": 14, "quantizer": "midtread"},
            {"method": "log", "levels": 12},
            {"method": "threshold", "shift_db": 0.0},
            {"method": "threshold+linear", "shift_db": 0.0, "levels": 8, "entropy": "fixed"},
            {"method": "linear", "levels": 8, "skin_limit_hz": None},
        )
    ]
    return valid + [
        huffman_long_payload(4096),
        huge_n_header(),
        fixed_many_symbols(4096),
        nan_velocity(),
        method_quantizer_mismatch(),
        overflowing_spectrum(),
        overflowing_base(),
        bitstream.MAGIC,
    ]


#: A protocol that validates, with a texture file beside it (``{file}`` is replaced).
PROTOCOL = """\
format: vibrotex-protocol/1
study: {{name: fuzz, version: "1"}}
display: {{url: "loop://", refresh_hz: 3000}}
textures:
  - {{id: wood, synthetic: wood}}
  - {{id: own, file: "{file}", dx_um: 0.5}}
codec: {{curve: fingertip-default}}
conditions:
  linear: {{levels: [4, 8]}}
  threshold: {{shift_db: [0, 6]}}
design: {{repetitions: 1}}
rating:
  points:
    - {{value: 0, label: same, key: "1"}}
    - {{value: 1, label: probably same, key: "2"}}
    - {{value: 2, label: probably different, key: "3"}}
    - {{value: 3, label: different, key: "4"}}
randomisation: {{seed: 1}}
"""


def protocol_seeds() -> list[str]:
    """Seed corpus for the protocol fuzzers: a valid protocol and the hostile variants."""
    ok = PROTOCOL.format(file="own.csv")
    return [
        ok,
        ok.replace('"loop://"', '"wav:///tmp/victim.txt"'),
        ok.replace('"loop://"', '"spy:///dev/null?file=/tmp/victim"'),
        ok.replace('"own.csv"', '"/etc/passwd"'),
        ok.replace('"own.csv"', '"../../outside.csv"'),
        ok.replace("seed: 1", "seed: 0x" + "f" * 3700),
        ok.replace("seed: 1", "seed: " + "9" * 5000),
        "[" * 100_000,
        "a: &a [*a]",
        "x: !!python/object:os.system ls",
    ]
