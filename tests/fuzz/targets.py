"""Fuzz targets shared by the hypothesis harnesses (``tests/fuzz/test_*.py``, in the normal
test run) and the atheris harnesses (``tests/fuzz/atheris_*.py``, a longer optional run).

A target takes one input and returns normally when vibrotex handled it: decoded it, or
refused it with its one-line error type. Anything else escapes: a bug. Each target also
checks what a successful decode must satisfy (bounded output, strict JSON header).
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import struct
import tempfile
import zlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from experiment.codec.bitstream import MAX_EXPANSION, unpack
from experiment.codec.pipeline import decode
from experiment.errors import CodecError, ProtocolError

__all__ = ["decode_vtc", "examples", "load_protocol_text", "mutate", "resign", "protocol_base"]


def examples(default: int) -> int:
    """Examples per hypothesis harness: ``default`` in the normal test run, or
    ``$VIBROTEX_FUZZ_EXAMPLES`` for a long run (docs/how-to/fuzzing.md)."""
    return int(os.environ.get("VIBROTEX_FUZZ_EXAMPLES", default))


def decode_vtc(data: bytes) -> str:
    """Decode ``data`` as a ``.vtc`` file; ``"ok"`` or ``"refused"`` (a CodecError).

    A decoded file must stay within :data:`MAX_EXPANSION` samples per byte and be finite,
    and its header must print as strict JSON (what ``inspect --json`` does).
    """
    try:
        header, _, _ = unpack(data)
    except CodecError:
        return "refused"
    json.dumps(header.as_dict(), allow_nan=False)  # inspect --json never prints half
    try:
        dec = decode(data)
    except CodecError:
        return "refused"
    n = dec.texture.n
    assert n <= MAX_EXPANSION * len(data), (n, len(data))
    assert np.all(np.isfinite(dec.texture.values))
    return "ok"


@lru_cache(maxsize=1)
def protocol_base() -> Path:
    """A folder holding the texture file the seed protocols name (``own.csv``)."""
    d = Path(tempfile.mkdtemp(prefix="vibrotex-fuzz-"))
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    x = np.cumsum(np.random.default_rng(0).standard_normal(2000)) * 0.1
    (d / "own.csv").write_text("height_um\n" + "\n".join(repr(float(v)) for v in x) + "\n")
    return d


def load_protocol_text(text: str) -> str:
    """Load ``text`` as a protocol in :func:`protocol_base`; ``"ok"`` or ``"refused"``."""
    from experiment.protocol.model import loads_protocol

    try:
        proto = loads_protocol(text, source="fuzz.yaml", base_dir=protocol_base())
    except ProtocolError as exc:
        assert "\n" not in str(exc), str(exc)  # one line
        return "refused"
    for spec in proto.textures:  # nothing outside the sandbox was accepted
        if spec.file is not None:
            assert protocol_base().resolve() in spec.file.parents, spec.file
    return "ok"


def resign(body: bytes) -> bytes:
    """``body`` (a .vtc file without its CRC, or with a wrong one) with a valid CRC-32."""
    return body + struct.pack("<I", zlib.crc32(body))


def mutate(data: bytes, rng: np.random.Generator, n: int = 4) -> bytes:
    """Up to ``n`` random edits of a ``.vtc`` file's body (flip, set, insert, delete,
    truncate, overwrite with a boundary integer), re-signed so that they reach the parser."""
    body = bytearray(data[:-4])
    for _ in range(int(rng.integers(1, n + 1))):
        if not body:
            break
        op = int(rng.integers(0, 6))
        i = int(rng.integers(0, len(body)))
        if op == 0:
            body[i] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:
            body[i] = int(rng.integers(0, 256))
        elif op == 2:
            body[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
        elif op == 3:
            del body[i : i + int(rng.integers(1, 9))]
        elif op == 4:
            del body[i:]
        else:
            value = [0, 1, 0xFF, 0xFFFF, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 24][int(rng.integers(0, 7))]
            body[i : i + 4] = struct.pack("<I", value)
    return resign(bytes(body))
