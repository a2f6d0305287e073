"""The ``vibrotex`` command line.

Each module in :mod:`experiment.commands` contributes subcommands through a
``register(subparsers)`` function; this module only wires them together and turns
:class:`~experiment.errors.VibrotexError` into a one-line message and exit code 2. A command
group given without its subcommand (bare ``vibrotex``, ``vibrotex device``) prints its usage
and the list of its commands (:func:`_help_when_bare`).
Set ``VIBROTEX_DEBUG=1`` to see full tracebacks.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from experiment.errors import VibrotexError


class _VersionAction(argparse._VersionAction):
    """``--version``: the version is read from the package metadata only when asked for
    (:mod:`importlib.metadata` is slow to import; see :mod:`experiment`)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        from experiment import __version__

        print(f"vibrotex {__version__}")
        parser.exit(0)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors exit with code 2 and one line, like ours, and name a
    mistyped flag: argparse reports a missing required argument before an unknown one, so
    ``--particpant P01`` said only that ``--participant`` is required."""

    _argv: list[str] = []
    #: The innermost parser of the command line being parsed: the one whose flags a
    #: mistyped flag is compared with (the top-level parser reports the leftovers).
    _innermost: _Parser | None = None

    def parse_known_args(self, args=None, namespace=None):  # noqa: ANN001, ANN201
        self._argv = list(sys.argv[1:] if args is None else args)
        _Parser._innermost = self
        return super().parse_known_args(args, namespace)

    def error(self, message: str) -> None:  # type: ignore[override]
        where = _Parser._innermost or self
        unknown = where._unknown_flags()
        if unknown and message.startswith(("the following arguments are required", "unrecognized")):
            self.exit(2, f"{where.prog}: error: unrecognized argument {', '.join(unknown)}\n")
        self.exit(2, f"{self.prog}: error: {message}\n")

    def _unknown_flags(self) -> list[str]:
        """The long flags of the command line that this parser does not know (nor as an
        abbreviation), each with the closest known one."""
        import difflib

        known = [o for o in self._option_string_actions if o.startswith("--")]
        out = []
        for token in self._argv:
            if token == "--":
                break
            flag = token.split("=", 1)[0]
            if not flag.startswith("--") or flag in known:
                continue
            if any(o.startswith(flag) for o in known):  # an abbreviation argparse accepts
                continue
            close = difflib.get_close_matches(flag, known, n=1, cutoff=0.6)
            out.append(f"{flag} (did you mean {close[0]}?)" if close else flag)
        return out


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every registered subcommand."""
    parser = _Parser(
        prog="vibrotex",
        description="Psychophysics of compressed vibrotactile textures (Okamoto & Yamada, "
        "IEEE ToH 2013): codec, display driver, sessions, analysis.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(
        title="commands", dest="command", metavar="COMMAND", parser_class=_Parser
    )
    import experiment.commands as commands_pkg

    for name in _command_modules(commands_pkg.__path__):
        module = importlib.import_module(f"experiment.commands.{name}")
        module.register(sub)
    _help_when_bare(parser)
    return parser


def _command_modules(paths: Sequence[str]) -> list[str]:
    """Names of the command modules (``experiment/commands/*.py`` not starting with ``_``),
    sorted. A listing of the folder: :func:`pkgutil.iter_modules` would import
    :mod:`inspect`, a fifth of the start-up of ``vibrotex --help``."""
    names = set()
    for folder in paths:
        try:
            entries = os.listdir(folder)
        except OSError:  # pragma: no cover - a namespace portion that vanished
            continue
        for entry in entries:
            stem, dot, ext = entry.rpartition(".")
            if dot and ext == "py" and stem.isidentifier() and not stem.startswith("_"):
                names.add(stem)
    return sorted(names)


def _help_when_bare(parser: argparse.ArgumentParser) -> None:
    """Make every command group print its help (usage and commands) when given alone."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            action.required = False
            parser.set_defaults(func=lambda _args, p=parser: _print_help(p))
            for child in action.choices.values():
                _help_when_bare(child)


def _print_help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP (the terminal or the ssh connection closed), raised where the
    program is, as Ctrl-C raises :class:`KeyboardInterrupt`: every command then stops the
    way it stops on Ctrl-C (a session records its interruption, files are written whole or
    not at all, temporary files are removed)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _terminate(signum: int, frame: Any) -> None:
    # a second SIGTERM or SIGHUP (a hang-up signals the whole foreground group, and a shell
    # may forward it) must not land in the cleanup the first one started: ignored until the
    # command returns (_restore)
    for name in ("SIGTERM", "SIGHUP"):
        other = getattr(signal, name, None)
        if other is not None:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(other, signal.SIG_IGN)
    raise Terminated(signum)


def _say(text: str) -> None:
    """One line on stderr; nothing if stderr is gone (a closed terminal: EIO)."""
    with contextlib.suppress(OSError, ValueError):
        print(text, file=sys.stderr)


def _catch_termination() -> dict[int, Any]:
    """Turn SIGTERM and SIGHUP into :class:`Terminated` (a signal the process was told to
    ignore, as by ``nohup``, stays ignored); the previous handlers, to restore."""
    previous: dict[int, Any] = {}
    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is None or signal.getsignal(signum) is signal.SIG_IGN:
            continue
        try:
            previous[signum] = signal.signal(signum, _terminate)
        except (ValueError, OSError):  # pragma: no cover - not the main thread
            pass
    return previous


def _restore(previous: dict[int, Any]) -> None:
    for signum, handler in previous.items():
        with contextlib.suppress(ValueError, OSError, TypeError):
            signal.signal(signum, handler)


def _tolerant_output() -> None:
    """Output the locale's encoding cannot hold is never an error after the work is done:
    a result table holds "†", "±" and "ε", which a Latin-1 or ASCII locale cannot encode.
    Redirected to a file or a pipe, standard output is written in UTF-8 (what a Markdown,
    CSV or LaTeX reader expects; nothing is lost); on a terminal such characters show as
    ``?``. Standard error keeps Python's backslash escapes."""
    out = sys.stdout
    reconfigure = getattr(out, "reconfigure", None)
    encoding = str(getattr(out, "encoding", "") or "").lower().replace("_", "-")
    if reconfigure is None or encoding in ("utf-8", "utf8"):
        return
    with contextlib.suppress(ValueError, OSError, AttributeError):
        if out.isatty():
            reconfigure(errors="replace")
        else:
            reconfigure(encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit code."""
    _tolerant_output()
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = _catch_termination()
    try:
        rc = args.func(args)
    except Terminated as exc:
        name = signal.Signals(exc.signum).name
        _say(f"vibrotex: interrupted ({name})")
        return 128 + exc.signum
    except VibrotexError as exc:
        if os.environ.get("VIBROTEX_DEBUG"):
            raise
        _say(f"vibrotex: error: {exc}")
        return exc.exit_code
    except KeyboardInterrupt:
        _say("vibrotex: interrupted")
        return 130
    except BrokenPipeError:
        return 0
    except MemoryError:
        _say("vibrotex: error: out of memory (input too large?)")
        return 2
    except OSError as exc:  # the system refused a file operation no handler expected
        if os.environ.get("VIBROTEX_DEBUG"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        _say(f"vibrotex: error: {where}{exc.strerror or exc}")
        return 2
    finally:
        _restore(previous)
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
