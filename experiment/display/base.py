"""The one narrow seam between the session runner and a texture display.

The runner sees only :class:`Display`. A serial device, the emulator (over TCP, a pty or
in-process) and the WAV sink all plug in behind it, named by a URL as pyserial names ports
(see ``docs/wire-protocol.md``):

============================  ===============================================================
URL                           Display
============================  ===============================================================
``/dev/ttyACM0``, ``COM3``    a device on a serial port (pyserial)
``socket://127.0.0.1:PORT``   a device or ``vibrotex emulator`` over TCP
``loop://?drop_rate=0.05``    an emulator core running in a thread of this process (tests)
``wav://out.wav?velocity=50`` render each ``play()`` to a WAV file (sound-card actuators)
============================  ===============================================================

``loop://`` here is *not* pyserial's byte loopback: it is an in-process device that speaks
the vibrotex wire protocol (query parameters configure the emulator, e.g. ``refresh_hz``,
``drop_rate``, ``corrupt_rate``, ``seed``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from experiment.errors import InputError

if TYPE_CHECKING:
    from experiment.display.table import DisplayTable

__all__ = ["Display", "SignalDisplay", "open_display", "signal_rate_hz"]


@runtime_checkable
class Display(Protocol):
    """What the runner needs from a texture display.

    Every method either completes or raises an
    :class:`experiment.display.serial_link.DeviceError`; after an error the output is zero.
    """

    def open(self) -> dict:
        """Connect and handshake; return the device's capabilities (JSON-able)."""
        ...

    def upload(self, slot: int, table: DisplayTable) -> dict:
        """Store ``table`` in ``slot``; return a report (bytes, seconds, retries ...)."""
        ...

    def select(self, slot: int) -> None:
        """Make ``slot`` the table that :meth:`play` renders."""
        ...

    def play(self) -> None:
        """Start rendering the selected table at the hand position."""
        ...

    def stop(self) -> None:
        """Ramp the output to zero and stop rendering."""
        ...

    def heartbeat(self) -> None:
        """Tell the device the host is alive (it ramps to zero after a silence)."""
        ...

    def close(self) -> None:
        """Make the output safe and release the connection. Idempotent."""
        ...

    @property
    def state(self) -> str:
        """``"closed"``, ``"idle"``, ``"playing"`` or ``"fault: <reason>"``."""
        ...


@runtime_checkable
class SignalDisplay(Display, Protocol):
    """A display with the time-signal mode (wire-protocol extension 1): it plays an uploaded
    :class:`~experiment.display.signal.SignalTable` by time, once, for threshold tasks.

    Its capabilities list ``"time_signal"`` in ``features`` and give ``signal_rate_hz``.
    """

    def play_signal(self) -> None:
        """Play the selected signal from its first sample; the output returns to zero after
        the last one by itself."""
        ...


def signal_rate_hz(capabilities: dict) -> int | None:
    """The sample rate of the time-signal mode announced in ``capabilities``, or None when the
    display has no time-signal mode (a version-1 device)."""
    if "time_signal" not in (capabilities.get("features") or ()):
        return None
    rate = capabilities.get("signal_rate_hz")
    return int(rate) if isinstance(rate, int) and rate > 0 else None


def open_display(url: str, **options: Any) -> Display:
    """Create (but do not open) the display named by ``url``.

    Parameters
    ----------
    url : str
        See the module docstring. Query parameters of ``loop://`` and ``wav://`` URLs are
        options; keyword ``options`` override them.
    **options
        Driver options, e.g. ``timeout`` (s), ``retries``, ``heartbeat_ms``.

    Returns
    -------
    Display
        Call :meth:`Display.open` to connect.
    """
    if not isinstance(url, str) or not url.strip():
        raise InputError("display URL is empty; use e.g. socket://127.0.0.1:PORT or loop://")
    url = url.strip()
    scheme = url.split("://", 1)[0].lower() if "://" in url else ""
    try:
        if scheme == "wav":
            from experiment.display.audio_sink import WavDisplay

            return WavDisplay.from_url(url, **options)
        from experiment.display.serial_link import SerialDisplay

        return SerialDisplay(url, **options)
    except TypeError as exc:  # an unknown or misspelt option
        raise InputError(f"display {url}: {exc}") from None
