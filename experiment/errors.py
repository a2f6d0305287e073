"""Typed, user-facing errors.

Every error a user can cause by bad input is a :class:`VibrotexError`. The command line
prints it as one line on stderr and exits with :attr:`VibrotexError.exit_code` (2); no
traceback is shown.
"""

from __future__ import annotations

from pathlib import Path


class VibrotexError(Exception):
    """Base class of errors that are reported to the user as one line."""

    exit_code = 2

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        self.path = None if path is None else str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class InputError(VibrotexError):
    """A file or argument the user gave is unreadable, malformed or out of range."""


class CalibrationError(InputError):
    """A display's calibration is too strong for a stimulus: ``setting`` (a URL option such
    as ``volts_per_um``) must be at most ``limit`` for it to fit."""

    def __init__(
        self, message: str, *, setting: str, limit: float, path: str | Path | None = None
    ) -> None:
        super().__init__(message, path=path)
        self.setting = setting
        self.limit = limit


class CodecError(VibrotexError):
    """A bitstream is corrupt, truncated or implausible, or parameters cannot be encoded."""


class ProtocolError(VibrotexError):
    """A protocol YAML file is invalid."""


class StorageError(VibrotexError):
    """A data directory cannot be written safely (for example, a session already exists)."""


class SessionStopped(StorageError):
    """A session's files could not be written during the session (a full disk, an I/O
    error, a removed drive): it stopped with every trial recorded so far on disk and can be
    resumed, so it exits 1 as an interrupted session does."""

    exit_code = 1
