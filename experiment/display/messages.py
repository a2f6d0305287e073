"""Messages of the vibrotex wire protocol (version 1): one dataclass per message type.

Each message knows its type code and packs its fields little-endian into a frame body
(:mod:`experiment.display.framing` adds sequence number, CRC and COBS). Host requests have types
0x01-0x3F; device messages 0x80-0xBF. Every request is answered by exactly one reply with
the same sequence number (``Ack`` unless stated); ``Nak``, ``Telemetry`` and ``FaultReport``
are unsolicited. The normative description is ``docs/wire-protocol.md``.

Extension 1, the time-signal mode (``docs/wire-protocol.md``, section 8), is backwards
compatible: a host that knows extensions sends ``Hello`` with a third field, ``extensions``
(the feature bits it understands); a device that knows them answers with ``Caps`` followed by
an extension block (``features``, ``signal_rate_hz``) and plays tables by time on
``PlaySignal``. A version-1 device answers the longer ``Hello`` with ``Ack(BAD_LENGTH)``, and the
host repeats the plain one; a version-1 host never sends it and never sees the block.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields
from enum import IntEnum
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from experiment.display.framing import FrameError

__all__ = [
    "PROTOCOL_VERSION",
    "FEATURE_TIME_SIGNAL",
    "KNOWN_FEATURES",
    "feature_names",
    "Status",
    "Fault",
    "State",
    "NakReason",
    "Message",
    "Hello",
    "Ping",
    "BeginUpload",
    "Chunk",
    "Commit",
    "Select",
    "Play",
    "Stop",
    "Heartbeat",
    "GetStatus",
    "TelemetryControl",
    "ClearFault",
    "ReadTable",
    "PlaySignal",
    "Ack",
    "Nak",
    "Caps",
    "StatusReport",
    "Telemetry",
    "FaultReport",
    "TableData",
    "TELEMETRY_DTYPE",
    "decode_message",
    "MESSAGE_TYPES",
]

PROTOCOL_VERSION = 1
#: Extension 1: tables played by time (``PlaySignal``), for threshold tasks.
FEATURE_TIME_SIGNAL = 1 << 0
#: Feature bits this vibrotex understands, by name.
KNOWN_FEATURES: dict[int, str] = {FEATURE_TIME_SIGNAL: "time_signal"}


def feature_names(bits: int) -> list[str]:
    """Names of the known feature bits set in ``bits`` (unknown bits are left out)."""
    return [name for bit, name in sorted(KNOWN_FEATURES.items()) if bits & bit]


class Status(IntEnum):
    """Result code of a request, carried by ``Ack.status``."""

    OK = 0
    BAD_SLOT = 1
    BAD_LENGTH = 2
    TOO_LARGE = 3
    CRC_MISMATCH = 4
    NO_TABLE = 5
    FAULT_ACTIVE = 6
    UNKNOWN_TYPE = 7
    BAD_STATE = 8
    BAD_VERSION = 9
    BAD_ARGUMENT = 10


class Fault(IntEnum):
    """Why the device made its output safe."""

    NONE = 0
    HEARTBEAT = 1
    TRAVEL = 2
    INTERNAL = 3
    LINK_LOST = 4


class State(IntEnum):
    """Device state."""

    IDLE = 0
    PLAYING = 1
    STOPPING = 2
    FAULT = 3


class NakReason(IntEnum):
    """Why the device rejected a frame it could not decode."""

    BAD_FRAME = 1
    UNKNOWN_TYPE = 2
    BAD_LENGTH = 3


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise FrameError(what)


@dataclass(frozen=True)
class Message:
    """Base class: a message with fixed little-endian fields given by ``FMT``."""

    TYPE: ClassVar[int] = -1
    FMT: ClassVar[str] = "<"

    def encode(self) -> bytes:
        """Pack the fields into a frame body."""
        return struct.pack(self.FMT, *self._values())

    def _values(self) -> tuple:
        return tuple(getattr(self, f.name) for f in fields(self))

    @classmethod
    def decode(cls, body: bytes) -> Message:
        """Unpack a frame body; raise :class:`FrameError` if its length is wrong."""
        size = struct.calcsize(cls.FMT)
        _check(len(body) == size, f"{cls.__name__}: body of {len(body)} bytes, expected {size}")
        return cls(*struct.unpack(cls.FMT, body))


# ---------------------------------------------------------------- host -> device requests


@dataclass(frozen=True)
class Hello(Message):
    """Start a session: protocol version and heartbeat timeout (ms, 0 = none). Reply: Caps.

    ``extensions`` (u32, optional): the feature bits the host understands. When it is given
    the body has 8 bytes instead of 4, and a device that knows extensions appends its
    extension block to ``Caps``.
    """

    TYPE: ClassVar[int] = 0x01
    FMT: ClassVar[str] = "<HH"
    version: int = PROTOCOL_VERSION
    heartbeat_ms: int = 1000
    extensions: int | None = None

    def encode(self) -> bytes:
        body = struct.pack("<HH", self.version, self.heartbeat_ms)
        return body if self.extensions is None else body + struct.pack("<I", self.extensions)

    @classmethod
    def decode(cls, body: bytes) -> Hello:
        _check(len(body) in (4, 8), f"Hello: body of {len(body)} bytes, expected 4 or 8")
        version, hb = struct.unpack_from("<HH", body)
        ext = struct.unpack_from("<I", body, 4)[0] if len(body) == 8 else None
        return cls(version, hb, ext)


@dataclass(frozen=True)
class Ping(Message):
    """Round-trip probe; the Ack's ``value`` echoes ``token``."""

    TYPE: ClassVar[int] = 0x02
    FMT: ClassVar[str] = "<I"
    token: int = 0


@dataclass(frozen=True)
class BeginUpload(Message):
    """Announce a table for ``slot``: samples, spacing, scale and CRC-32 of the int16 data."""

    TYPE: ClassVar[int] = 0x03
    FMT: ClassVar[str] = "<BIddI"
    slot: int = 0
    n_samples: int = 0
    dx_um: float = 1.0
    um_per_count: float = 1.0
    crc32: int = 0


@dataclass(frozen=True)
class Chunk(Message):
    """Heights ``data`` (int16) for samples ``offset .. offset+len-1`` of the table in ``slot``."""

    TYPE: ClassVar[int] = 0x04
    slot: int = 0
    offset: int = 0
    data: bytes = b""

    def encode(self) -> bytes:
        return struct.pack("<BI", self.slot, self.offset) + self.data

    @classmethod
    def decode(cls, body: bytes) -> Chunk:
        _check(len(body) >= 5 and (len(body) - 5) % 2 == 0, "Chunk: bad length")
        slot, offset = struct.unpack_from("<BI", body)
        return cls(slot, offset, bytes(body[5:]))

    @property
    def count(self) -> int:
        """Number of samples carried."""
        return len(self.data) // 2


@dataclass(frozen=True)
class Commit(Message):
    """Finish the upload to ``slot``: the device checks count and CRC-32 (Ack value = CRC)."""

    TYPE: ClassVar[int] = 0x05
    FMT: ClassVar[str] = "<B"
    slot: int = 0


@dataclass(frozen=True)
class Select(Message):
    """Make ``slot`` the table to render."""

    TYPE: ClassVar[int] = 0x06
    FMT: ClassVar[str] = "<B"
    slot: int = 0


@dataclass(frozen=True)
class Play(Message):
    """Start rendering the selected table."""

    TYPE: ClassVar[int] = 0x07
    FMT: ClassVar[str] = "<"


@dataclass(frozen=True)
class Stop(Message):
    """Ramp the output to zero over ``ramp_ms`` and go idle."""

    TYPE: ClassVar[int] = 0x08
    FMT: ClassVar[str] = "<H"
    ramp_ms: int = 20


@dataclass(frozen=True)
class Heartbeat(Message):
    """The host is alive (any valid frame also counts)."""

    TYPE: ClassVar[int] = 0x09
    FMT: ClassVar[str] = "<"


@dataclass(frozen=True)
class GetStatus(Message):
    """Ask for a StatusReport (the reply)."""

    TYPE: ClassVar[int] = 0x0A
    FMT: ClassVar[str] = "<"


@dataclass(frozen=True)
class TelemetryControl(Message):
    """Stream one telemetry record every ``decimation`` refreshes (0 = off)."""

    TYPE: ClassVar[int] = 0x0B
    FMT: ClassVar[str] = "<H"
    decimation: int = 0


@dataclass(frozen=True)
class ClearFault(Message):
    """Acknowledge a fault and return to idle."""

    TYPE: ClassVar[int] = 0x0C
    FMT: ClassVar[str] = "<"


@dataclass(frozen=True)
class ReadTable(Message):
    """Read back ``count`` samples from ``offset`` of ``slot``. Reply: TableData."""

    TYPE: ClassVar[int] = 0x0D
    FMT: ClassVar[str] = "<BIH"
    slot: int = 0
    offset: int = 0
    count: int = 0


@dataclass(frozen=True)
class PlaySignal(Message):
    """Extension 1: play the selected table by time, once (one sample every refresh_hz /
    signal_rate_hz refreshes), then output zero and go idle."""

    TYPE: ClassVar[int] = 0x0E
    FMT: ClassVar[str] = "<"


# ---------------------------------------------------------------- device -> host


@dataclass(frozen=True)
class Ack(Message):
    """Reply to a request: the request's type, a Status and a 32-bit value."""

    TYPE: ClassVar[int] = 0x80
    FMT: ClassVar[str] = "<BBI"
    request_type: int = 0
    status: int = Status.OK
    value: int = 0


@dataclass(frozen=True)
class Nak(Message):
    """Unsolicited: a frame arrived garbled (the host retransmits its pending request)."""

    TYPE: ClassVar[int] = 0x81
    FMT: ClassVar[str] = "<B"
    reason: int = NakReason.BAD_FRAME


@dataclass(frozen=True)
class Caps(Message):
    """Reply to Hello: what the device can do."""

    TYPE: ClassVar[int] = 0x82
    FMT: ClassVar[str] = "<HdBdIHBHI"
    version: int = PROTOCOL_VERSION
    refresh_hz: float = 3000.0
    dac_bits: int = 16
    travel_um: float = 80000.0
    max_table: int = 65536
    max_chunk: int = 512
    slots: int = 8
    heartbeat_ms: int = 1000
    deadline_us: int = 1000
    name: str = "vibrotex-emulator"
    features: int | None = None
    signal_rate_hz: int = 0

    #: The extension block after the name: features u32, signal_rate_hz u32.
    EXT_FMT: ClassVar[str] = "<II"
    #: The fields after the numbers of ``FMT``: the name and the extension block.
    NOT_IN_FMT: ClassVar[tuple[str, ...]] = ("name", "features", "signal_rate_hz")

    def encode(self) -> bytes:
        vals = self._values()
        name = self.name.encode("utf-8")[:64]
        body = struct.pack(self.FMT, *vals[: -len(self.NOT_IN_FMT)]) + bytes((len(name),)) + name
        if self.features is not None:
            body += struct.pack(self.EXT_FMT, self.features, self.signal_rate_hz)
        return body

    @classmethod
    def decode(cls, body: bytes) -> Caps:
        size = struct.calcsize(cls.FMT)
        _check(len(body) >= size + 1, "Caps: body too short")
        vals = struct.unpack_from(cls.FMT, body)
        n = body[size]
        end = size + 1 + n
        ext = struct.calcsize(cls.EXT_FMT)
        # Without the extension block the name ends the body; with it, 8 bytes follow (later
        # extensions may append more, which this host ignores).
        _check(len(body) == end or len(body) >= end + ext, "Caps: bad name length")
        try:
            name = body[size + 1 : end].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise FrameError("Caps: name is not UTF-8") from exc
        fixed = (f.name for f in fields(cls) if f.name not in cls.NOT_IN_FMT)
        numbers = dict(zip(fixed, vals, strict=True))
        if len(body) == end:
            return cls(**numbers, name=name)
        features, rate = struct.unpack_from(cls.EXT_FMT, body, end)
        return cls(**numbers, name=name, features=features, signal_rate_hz=rate)


@dataclass(frozen=True)
class StatusReport(Message):
    """Reply to GetStatus: state, selected slot (255 = none), fault, counters."""

    TYPE: ClassVar[int] = 0x83
    FMT: ClassVar[str] = "<BBBiqQIIh"
    state: int = State.IDLE
    slot: int = 255
    fault: int = Fault.NONE
    position_nm: int = 0
    uptime_us: int = 0
    refreshes: int = 0
    missed: int = 0
    bad_frames: int = 0
    output: int = 0


#: One telemetry record: refresh index (low 32 bits), position (nm), output (counts),
#: latency from the position sample to the output (us), flags (bit 0: missed deadline).
TELEMETRY_DTYPE = np.dtype(
    [("index", "<u4"), ("pos_nm", "<i4"), ("out", "<i2"), ("latency_us", "<u2"), ("flags", "u1")]
)


@dataclass(frozen=True, eq=False)
class Telemetry(Message):
    """Unsolicited: a batch of records (:data:`TELEMETRY_DTYPE`, 13 bytes each)."""

    TYPE: ClassVar[int] = 0x84
    records: NDArray = field(default_factory=lambda: np.zeros(0, TELEMETRY_DTYPE))

    def encode(self) -> bytes:
        rec = np.asarray(self.records, dtype=TELEMETRY_DTYPE)
        return struct.pack("<H", rec.size) + rec.tobytes()

    @classmethod
    def decode(cls, body: bytes) -> Telemetry:
        _check(len(body) >= 2, "Telemetry: body too short")
        (n,) = struct.unpack_from("<H", body)
        _check(len(body) == 2 + n * TELEMETRY_DTYPE.itemsize, "Telemetry: bad length")
        return cls(np.frombuffer(body, dtype=TELEMETRY_DTYPE, count=n, offset=2).copy())

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Telemetry) and self.encode() == other.encode()


@dataclass(frozen=True)
class FaultReport(Message):
    """Unsolicited: the device made its output safe because of ``fault``."""

    TYPE: ClassVar[int] = 0x85
    fault: int = Fault.NONE
    detail: str = ""

    def encode(self) -> bytes:
        return bytes((self.fault,)) + self.detail.encode("utf-8")[:200]

    @classmethod
    def decode(cls, body: bytes) -> FaultReport:
        _check(len(body) >= 1, "FaultReport: empty body")
        return cls(body[0], body[1:].decode("utf-8", errors="replace"))


@dataclass(frozen=True)
class TableData(Message):
    """Reply to ReadTable: ``data`` (int16) from ``offset`` of ``slot``."""

    TYPE: ClassVar[int] = 0x86
    slot: int = 0
    offset: int = 0
    data: bytes = b""

    def encode(self) -> bytes:
        return struct.pack("<BI", self.slot, self.offset) + self.data

    @classmethod
    def decode(cls, body: bytes) -> TableData:
        _check(len(body) >= 5 and (len(body) - 5) % 2 == 0, "TableData: bad length")
        slot, offset = struct.unpack_from("<BI", body)
        return cls(slot, offset, bytes(body[5:]))


MESSAGE_TYPES: dict[int, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        Hello,
        Ping,
        BeginUpload,
        Chunk,
        Commit,
        Select,
        Play,
        Stop,
        Heartbeat,
        GetStatus,
        TelemetryControl,
        ClearFault,
        ReadTable,
        PlaySignal,
        Ack,
        Nak,
        Caps,
        StatusReport,
        Telemetry,
        FaultReport,
        TableData,
    )
}


def decode_message(msg_type: int, body: bytes) -> Message:
    """Decode the body of a frame of type ``msg_type``; raise FrameError if unknown/bad."""
    cls = MESSAGE_TYPES.get(msg_type)
    if cls is None:
        raise FrameError(f"unknown message type {msg_type:#04x}")
    try:
        return cls.decode(body)
    except struct.error as exc:  # pragma: no cover - lengths are checked first
        raise FrameError(f"{cls.__name__}: {exc}") from exc
