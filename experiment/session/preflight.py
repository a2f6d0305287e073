"""The display's part of a session's preflight, shared by ratings and thresholds.

``vibrotex run`` (:mod:`experiment.session.orchestrate`, :mod:`experiment.session.threshold_run`)
checks the display before any file is written: :func:`device_check` runs the latency and
deadline check of ``vibrotex device check`` (:mod:`experiment.display.device_check`) with the
protocol's limits, ``display.max_missed_fraction`` and ``display.max_latency_ms``;
:func:`open_checked` opens the display and :func:`handshake_check` states what answered.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from experiment.display.base import open_display
from experiment.display.device_check import (
    MAX_MISSED_FRACTION,
    REQUIREMENT_MS,
    missed_verdict,
    run_check,
)
from experiment.display.framing import DeviceError
from experiment.errors import VibrotexError
from experiment.session.plan import Check

__all__ = [
    "DRY_RUN_HINT",
    "changed_device",
    "device_check",
    "device_found",
    "device_mismatch",
    "handshake_check",
    "open_checked",
    "reconnect_checked",
]


#: Appended to a failed device check of ``vibrotex run``: the way past it for a dry run.
DRY_RUN_HINT = "for a dry run on the emulator, pass --no-device-check"


def device_check(url: str, display: Mapping[str, Any] | None = None) -> Check:
    """The latency and deadline check of ``vibrotex device check``, with its verdict under the
    protocol's ``display`` limits (``max_missed_fraction``, default 0.01; ``max_latency_ms``,
    default 40 ms: Okamoto, Konyo, Saga & Tadokoro 2009). A WAV sink is skipped: it renders
    offline and has no link or timing."""
    if url.strip().lower().startswith("wav://"):
        return Check(
            "device check",
            True,
            f"{url}: skipped, a WAV sink renders offline (no link or timing to check)",
        )
    limits = display or {}
    try:
        rep = run_check(
            url,
            max_missed_fraction=float(limits.get("max_missed_fraction", MAX_MISSED_FRACTION)),
            max_latency_ms=float(limits.get("max_latency_ms", REQUIREMENT_MS)),
        ).as_dict()
    except (DeviceError, OSError) as exc:
        return Check("device check", False, f"{url}: {type(exc).__name__}: {exc}")
    return Check("device check", bool(rep.get("passed")), device_found(url, rep))


def device_found(url: str, rep: Mapping[str, Any]) -> str:
    """What the device check found, and why it failed if it did."""
    pos = rep.get("position_to_output_ms", {})
    rtt = rep.get("command_rtt_ms", {})
    found = (
        f"{url}: command RTT p99 {rtt.get('p99', float('nan')):.2f} ms, position-to-output "
        f"p99 {pos.get('p99', float('nan')):.2f} ms over {pos.get('n', 0)} samples, "
        f"{rep.get('retries', 0)} retries"
    )
    reasons = list(rep.get("failed_because") or [])
    if reasons:
        return f"{found}; {'; '.join(reasons)}"
    _, missed = missed_verdict(
        int(rep.get("missed_deadlines", 0)),
        int(rep.get("refreshes", 0)),
        float(rep.get("max_missed_fraction", MAX_MISSED_FRACTION)),
    )
    return f"{found}; {missed}"


def open_checked(url: str) -> tuple[Any, dict[str, Any]]:
    """Open the display; returns it and its capabilities (the handshake). A device that does
    not answer is a one-line :class:`~experiment.errors.VibrotexError`."""
    try:
        display = open_display(url)
        caps = display.open()
    except (DeviceError, OSError) as exc:
        text = str(exc)  # the link's own message may name the display already
        said = (
            text
            if text.startswith("cannot open display")
            else f"cannot open the display {url}: {text}"
        )
        raise VibrotexError(said) from None
    return display, caps


def handshake_check(caps: Mapping[str, Any]) -> Check:
    """The preflight line of the handshake: what answered, its protocol, rate and slots."""
    return Check(
        "handshake",
        True,
        f"{caps.get('name', '?')} protocol "
        f"{caps.get('protocol', '?')}, {caps.get('refresh_hz', '?')} Hz, "
        f"{caps.get('slots', '?')} table slots",
    )


def device_mismatch(caps: Mapping[str, Any], refresh_hz: float | None = None) -> str | None:
    """Why the display that answered cannot run a rating session, or None: fewer than the two
    table slots a trial needs (the reference and its comparison), or a refresh rate other than
    the protocol's ``display.refresh_hz``, for which its tables are made (a WAV sink renders
    at its audio rate by design and is not compared)."""
    slots = caps.get("slots")
    if isinstance(slots, int) and slots < 2:
        return (
            f"this session needs 2 table slots (a reference and its comparison); the display "
            f"has {slots}"
        )
    rate = caps.get("refresh_hz")
    wav = str(caps.get("url", "")).lower().startswith("wav://")
    if refresh_hz is None or wav or not isinstance(rate, (int, float)):
        return None
    if abs(float(rate) - refresh_hz) > 1e-6 * refresh_hz:
        return (
            f"the display refreshes at {rate:g} Hz, and the protocol's tables are made for "
            f"{refresh_hz:g} Hz (display.refresh_hz): connect the display the protocol "
            f"describes, or set display.refresh_hz to {rate:g}"
        )
    return None


def changed_device(first: Mapping[str, Any], now: Mapping[str, Any]) -> str | None:
    """What differs between the display a session started with and the one that answered a
    reconnect (every capability of the handshake but the URL), or None."""
    for key in sorted(set(first) | set(now)):
        if key != "url" and first.get(key) != now.get(key):
            return (
                f"the display that answered is not the session's ({key}: {first.get(key)!r} "
                f"at the start, {now.get(key)!r} now); connect the session's display"
            )
    return None


def reconnect_checked(url: str, first: Mapping[str, Any]) -> Any:
    """A new, opened display of ``url`` for a reconnect, refused (closed, and a one-line
    :class:`~experiment.errors.VibrotexError`, which the runner counts as a failed reconnect)
    when it is not the display the session started with (:func:`changed_device`): a device
    that came back with fewer slots or a smaller table would fail at its next upload, and
    another rate or name would go into the session unrecorded."""
    display = open_display(url)
    caps = display.open()
    problem = changed_device(first, caps)
    if problem:
        display.close()
        raise VibrotexError(problem)
    return display
