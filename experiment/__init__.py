"""vibrotex: psychophysics of compressed vibrotactile textures.

Implements Okamoto, S. and Yamada, Y., "Lossy Data Compression of Vibrotactile
Material-Like Textures", IEEE Transactions on Haptics 6(1):69-80, 2013.

Data flows one way: protocol -> stimuli -> schedule -> session -> records -> analysis.

``__version__`` is read from the installed metadata on first use (:func:`__getattr__`, PEP
562): :mod:`importlib.metadata` costs more to import than most commands take to run, and
``vibrotex --help`` or ``vibrotex protocol validate`` never need it.
"""

from typing import Any

#: Version of the codec's numerical definition and .vtc layout. Bump it whenever encoded output or
#: decoded values could change; stimulus caches are keyed by it.
CODEC_VERSION = "7"

__all__ = ["CODEC_VERSION", "__version__"]


def _read_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("vibrotex")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:
    """``experiment.__version__``, read once from the package metadata."""
    if name == "__version__":
        value = _read_version()
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
