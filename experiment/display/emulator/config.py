"""The emulator's device parameters and fault injection, checked on construction."""

from __future__ import annotations

from dataclasses import dataclass

from experiment.display import messages as m
from experiment.errors import InputError

__all__ = ["EmulatorConfig"]


@dataclass
class EmulatorConfig:
    """Device parameters and fault injection of an emulator.

    The device's own defaults are those of the ``Caps`` reply (:class:`messages.Caps`), which
    follow the seed paper's display: 3.0 kHz refresh, an 80 mm guide. ``time_signal`` makes it
    a device with extension 1 (tables played by time at one sample per refresh, so the refresh
    rate must then be a whole number of hertz); ``time_signal=False`` emulates a device of
    version 1 without extensions.
    """

    refresh_hz: float = m.Caps.refresh_hz
    dac_bits: int = m.Caps.dac_bits
    travel_um: float = m.Caps.travel_um
    max_table: int = m.Caps.max_table
    max_chunk: int = m.Caps.max_chunk
    slots: int = m.Caps.slots
    deadline_us: int = m.Caps.deadline_us
    name: str = m.Caps.name
    drop_rate: float = 0.0
    corrupt_rate: float = 0.0
    stall_ms: float = 0.0
    stall_after_s: float = 1.0
    disconnect_after_s: float | None = None
    seed: int = 0
    speed_mm_s: float = 50.0
    speed_sd: float = 0.2
    stroke_mm: float = 40.0
    trajectory: str | None = None
    tick_ms: float = 0.5
    idle_tick_ms: float = 20.0
    time_signal: bool = True

    def __post_init__(self) -> None:
        checks = [
            ("refresh_hz", 1.0 <= self.refresh_hz <= 100000.0),
            ("dac_bits", 1 <= self.dac_bits <= 32),
            ("max_table", 1 <= self.max_table <= 1 << 24),
            ("max_chunk", 1 <= self.max_chunk <= 1000),
            ("slots", 1 <= self.slots <= 255),
            ("deadline_us", 1 <= self.deadline_us <= 1_000_000),
            ("drop_rate", 0.0 <= self.drop_rate < 1.0),
            ("corrupt_rate", 0.0 <= self.corrupt_rate < 1.0),
            ("stall_ms", 0.0 <= self.stall_ms <= 3_600_000),
            ("speed_mm_s", 0.0 < self.speed_mm_s <= 10000.0),
            ("speed_sd", 0.0 <= self.speed_sd <= 2.0),
            ("stroke_mm", 0.0 < self.stroke_mm * 1000.0 <= self.travel_um),
            ("tick_ms", 0.05 <= self.tick_ms <= 1000.0),
        ]
        for name, ok in checks:
            if not ok:
                raise InputError(f"emulator: {name} = {getattr(self, name)!r} is out of range")
        if self.time_signal and not float(self.refresh_hz).is_integer():
            raise InputError(
                "emulator: the time-signal mode needs a whole-number refresh_hz "
                f"(got {self.refresh_hz!r}); set time_signal=0 or round it"
            )
        if self.disconnect_after_s is not None and not self.disconnect_after_s > 0:
            raise InputError("emulator: disconnect_after must be positive")
