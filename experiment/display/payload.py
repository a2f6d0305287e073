"""The upload payload of a display table or a time signal: int16 samples on the wire.

Both kinds of upload (:class:`experiment.display.table.DisplayTable`, heights by position;
:class:`experiment.display.signal.SignalTable`, samples in time) send their samples as
little-endian int16 and finish with a CRC-32 of those bytes (docs/wire-protocol.md).
"""

from __future__ import annotations

import zlib

import numpy as np
from numpy.typing import NDArray

__all__ = ["Int16Payload"]


class Int16Payload:
    """``nbytes``, ``to_bytes`` and ``crc32`` of an int16 ``heights`` array (a mixin)."""

    heights: NDArray[np.int16]

    @property
    def nbytes(self) -> int:
        """Size of the samples on the wire (int16, little-endian)."""
        return 2 * int(self.heights.size)

    def to_bytes(self) -> bytes:
        """Samples as little-endian int16 bytes (the upload payload)."""
        return self.heights.astype("<i2").tobytes()

    @property
    def crc32(self) -> int:
        """CRC-32 (zlib/IEEE 802.3) of :meth:`to_bytes`, used for the upload's final check."""
        return zlib.crc32(self.to_bytes()) & 0xFFFFFFFF
