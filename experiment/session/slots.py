"""The device's table slots: which stimulus is in which slot, and what the uploads cost.

A device holds a few display tables (its ``slots`` capability). :class:`Slots` keeps the
stimuli of the session in them, replacing the least recently used one when a stimulus that is
not on the device is needed, and adds up the upload reports (count, bytes, seconds, retries)
for the session's metadata.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Mapping
from typing import Any

from experiment.errors import CalibrationError

__all__ = ["Slots", "calibration_summary", "upload_summary"]


class Slots:
    """Stimulus id -> slot, least recently used replaced first; ``count`` slots (at least 2)."""

    def __init__(self, count: int) -> None:
        self.count = max(2, int(count))
        self._slots: OrderedDict[str, int] = OrderedDict()
        self.totals: dict[str, Any] = {"count": 0, "bytes": 0, "seconds": 0.0, "retries": 0}

    def slot_for(self, stim_id: str, upload: Callable[[int], Mapping[str, Any] | None]) -> int:
        """The slot that holds ``stim_id``; ``upload(slot)`` puts it there when it is not on
        the device (and returns the upload report, added to :attr:`totals`)."""
        if stim_id in self._slots:
            self._slots.move_to_end(stim_id)
            return self._slots[stim_id]
        if len(self._slots) < self.count:
            slot = len(self._slots)
        else:
            _, slot = self._slots.popitem(last=False)
        report = upload(slot) or {}
        self.totals["count"] += 1
        self.totals["bytes"] += int(report.get("bytes", 0) or 0)
        self.totals["seconds"] += float(report.get("seconds", 0.0) or 0.0)
        self.totals["retries"] += int(report.get("retries", 0) or 0)
        self._slots[stim_id] = slot
        return slot

    def clear(self) -> None:
        """Forget what the device held (after a reconnect every table is uploaded again)."""
        self._slots.clear()


def upload_summary(uploaded: int, total: int, slots: Slots, seconds: float) -> str:
    """The preflight's upload line: ``8 of 11 stimuli uploaded (6400 bytes, 0.01 s, 0
    retries); the other 3 are uploaded when needed (8 slots)``."""
    found = (
        f"{uploaded} of {total} stimuli uploaded ({slots.totals['bytes']} bytes, "
        f"{seconds:.2f} s, {slots.totals['retries']} retries)"
    )
    if total > uploaded:
        found += f"; the other {total - uploaded} are uploaded when needed ({slots.count} slots)"
    return found


def calibration_summary(refused: list[CalibrationError], checked: int) -> CalibrationError:
    """One error for every stimulus a display's calibration refused in the preflight: the
    strongest one's message (whose limit fits them all), and how many others there were, so
    that one change of the setting fits the whole session."""
    worst = min(refused, key=lambda e: e.limit)
    if len(refused) == 1:
        return worst
    return CalibrationError(
        f"{len(refused)} of {checked} stimuli are too strong for the display's calibration; "
        f"the strongest: {worst.message}",
        setting=worst.setting,
        limit=worst.limit,
        path=worst.path,
    )
