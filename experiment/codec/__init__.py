"""The vibrotex codec: the lossy methods of Okamoto & Yamada (2013), then entropy coding.

Public face: :func:`encode`, :func:`decode`, :func:`evaluate` and :func:`compress` with
:class:`CodecParams` (and their results :class:`Encoded`, :class:`Decoded`, :class:`Report`,
:class:`CompressionStats`, :class:`ErrorStats`, the ``.vtc`` :class:`Header`), on a
:class:`Texture` (:mod:`experiment.codec.textures`: load, save, synthetic).

Modules, in pipeline order: ``textures`` (signals, files, synthetic materials), ``dct``,
``threshold`` (detection thresholds), ``quantize``, ``perceptual`` (the perceptual
quantizer), ``huffman``, ``rans``, ``streams`` (symbol blocks and the zero map), ``entropy``
(the choice of coder per stream), ``bitstream`` (the ``.vtc`` container), ``pipeline``
(encode, compress), ``decoder`` (decode), ``metrics`` (ST-SIM, SPQI), ``ratecontrol``
(``--target``).

The names above are imported on first use (PEP 562), so ``import experiment.codec.dct``
does not load the whole pipeline. The codec imports nothing of the display, the protocol or
the session.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # type checkers see the real objects; at run time they load on first use
    from experiment.codec.bitstream import Header
    from experiment.codec.pipeline import (
        CodecParams,
        CompressionStats,
        Decoded,
        Encoded,
        ErrorStats,
        Report,
        band_limit,
        compress,
        decode,
        encode,
        evaluate,
        paper_ratio,
    )
    from experiment.codec.textures import Texture

__all__ = [
    "CodecParams",
    "CompressionStats",
    "Decoded",
    "Encoded",
    "ErrorStats",
    "Header",
    "Report",
    "Texture",
    "band_limit",
    "compress",
    "decode",
    "encode",
    "evaluate",
    "paper_ratio",
]

#: Public name -> the submodule that defines it (everything else comes from the pipeline).
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(__all__, "pipeline"),
    "Header": "bitstream",
    "Texture": "textures",
}


def __getattr__(name: str) -> object:
    """Import a public name from its module on first access (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return list(__all__)
