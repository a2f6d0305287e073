"""vibrotex: psychophysics of compressed vibrotactile textures.

Implements Okamoto, S. and Yamada, Y., "Lossy Data Compression of Vibrotactile
Material-Like Textures", IEEE Transactions on Haptics 6(1):69-80, 2013.

Data flows one way: protocol -> stimuli -> schedule -> session -> records -> analysis.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("vibrotex")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    __version__ = "0.0.0+unknown"

#: Version of the codec's numerical definition and .vtc layout. Bump it whenever encoded output or
#: decoded values could change; stimulus caches are keyed by it.
CODEC_VERSION = "4"

__all__ = ["CODEC_VERSION", "__version__"]
