"""Responses: the one narrow seam between the session runner and whoever answers.

The runner asks for the next key with :meth:`Responses.next_key` (a :class:`Prompt` saying
what is being asked and which keys mean what, and a timeout), and gets a :class:`Key` or
None. That is the whole interface, as httpx's ``BaseTransport.handle_request`` is its
"strict point of cut-off". Behind it:

* :class:`KeyboardResponses`: a plain terminal in cbreak mode (termios/tty), one key at a
  time without Enter; works over ssh and under tmux. The terminal is restored on close, on
  exceptions and on SIGTERM.
* :class:`SimulatedResponses`: a :class:`~experiment.session.observer.Observer` answers ratings;
  every other prompt gets its default key. An optional script injects keys (experimenter
  actions such as skip, pause, undo, abort) at given trials, for tests and dry runs.
* :class:`ScriptedResponses`: a fixed list of keys, for unit tests.

Keys are single characters, plus the names ``"enter"``, ``"space"``, ``"tab"``,
``"escape"`` and ``"backspace"``. The terminal's bytes become keys in :class:`KeyDecoder`:
UTF-8 and escape sequences are parsed across reads, and function, arrow and Alt keys are
dropped whole, so ``1`` then F1 (``ESC O P``) is ``1``, never ``1`` and ``P``. What a key does
is the prompt's business (a mapping from key names to actions, :attr:`Prompt.keys`); a
responder only produces key names.

Every responder says who it is in :attr:`kind` (``"keyboard"``, ``"simulated"`` or
``"scripted"``); the runner records it in the ``responder`` column of every row.
"""

from __future__ import annotations

import codecs
import os
import select
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

__all__ = [
    "Key",
    "Prompt",
    "Responses",
    "KeyDecoder",
    "KeyboardResponses",
    "SimulatedResponses",
    "ScriptedResponses",
    "normalize_key",
]


@dataclass(frozen=True)
class Prompt:
    """What the runner is waiting for.

    Attributes
    ----------
    phase : str
        What the runner is doing: ``"instructions"``, ``"present"``, ``"explore"``,
        ``"rating"``, ``"confirm"``, ``"break"``, ``"paused"`` or ``"fault"``.
    keys : mapping of str to str
        Key -> action, e.g. ``{"1": "rate:0", "S": "skip", "enter": "confirm"}``.
    trial : mapping or None
        The planned trial record, when a trial is running.
    stimuli : tuple or None
        The two textures of the pair in presentation order (A, B), when a trial is running.
    default : str or None
        The key a non-interactive responder should press.
    ends_at : float or None
        ``time.monotonic()`` at which the phase ends by itself (free exploration's time
        limit), or None.
    otherwise : str or None
        The action of any key not in ``keys`` (None: such a key gets a hint and is ignored).
    """

    phase: str
    keys: Mapping[str, str]
    trial: Mapping[str, Any] | None = None
    stimuli: tuple[Any, Any] | None = None
    default: str | None = None
    rating: int | None = None
    ends_at: float | None = None
    otherwise: str | None = None


@dataclass(frozen=True)
class Key:
    """A key press; ``rt_s`` is set by simulated responders (a modelled response time)."""

    key: str
    rt_s: float | None = None


@runtime_checkable
class Responses(Protocol):
    """Anything that can answer the runner's prompts.

    ``kind`` says who answers (:data:`experiment.session.records.RESPONDERS`); a responder
    without one is recorded as ``"scripted"``, never as a person.
    """

    def next_key(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        """Return the next key, or None when ``timeout_s`` passes without one."""
        ...

    def close(self) -> None:
        """Release resources (restore the terminal). Idempotent."""
        ...


_NAMED = {
    "\r": "enter",
    "\n": "enter",
    " ": "space",
    "\t": "tab",
    "\x1b": "escape",
    "\x7f": "backspace",
    "\x08": "backspace",
}


def normalize_key(ch: str) -> str:
    """Map a raw character to the runner's key name (``"\\r"`` -> ``"enter"`` ...)."""
    return _NAMED.get(ch, ch)


#: How long a lone ESC waits for the rest of an escape sequence before it is the Escape key
#: (terminals send a sequence in one write; 50 ms is what most line editors wait).
ESC_TIMEOUT_S = 0.05
#: Longest escape sequence kept; anything longer is dropped (a malformed or hostile stream).
_MAX_SEQUENCE = 32


class KeyDecoder:
    """Terminal bytes to key names, across reads (the byte-level keyboard parser).

    * UTF-8 is decoded incrementally: a character split between reads waits for its rest;
      bytes that are not UTF-8 are dropped.
    * ``ESC`` starts an escape sequence: CSI (``ESC [`` parameters, a final byte ``@``..``~``:
      arrows, F5-F12, Home ...), SS3 (``ESC O`` and one character: F1-F4, arrows in
      application mode) or ``ESC`` and one character (Alt+key). Every sequence is dropped
      whole, even when it arrives over several reads: its bytes are never keys.
    * A lone ``ESC`` is the Escape key once :meth:`flush` says that nothing followed it.
    * Other control characters (apart from Enter, Tab, Backspace) are dropped.

    What the keys then do is the prompt's business (:attr:`Prompt.keys`).
    """

    def __init__(self) -> None:
        self._utf8 = codecs.getincrementaldecoder("utf-8")(errors="replace")
        self._state = "text"  # text | esc | csi | ss3
        self._length = 0

    @property
    def in_sequence(self) -> bool:
        """True while an escape sequence (or a lone ESC) waits for more bytes."""
        return self._state != "text"

    def feed(self, data: bytes) -> list[str]:
        """The keys that ``data`` completes."""
        out: list[str] = []
        for ch in self._utf8.decode(data):
            self._step(ch, out)
        return out

    def flush(self) -> list[str]:
        """Nothing more came: a lone ESC is the Escape key; a cut-off sequence is dropped."""
        out = ["escape"] if self._state == "esc" else []
        self._state, self._length = "text", 0
        return out

    def _step(self, ch: str, out: list[str]) -> None:
        state = self._state
        if state == "text":
            if ch == "\x1b":
                self._state, self._length = "esc", 1
            elif ch in _NAMED:
                out.append(_NAMED[ch])
            elif ch.isprintable() and ch != "\ufffd":
                out.append(ch)
            return
        self._length += 1
        if state == "esc":
            if ch == "\x1b":  # ESC ESC: the first was the Escape key
                out.append("escape")
                self._length = 1
            elif ch == "[":
                self._state = "csi"
            elif ch == "O":
                self._state = "ss3"
            else:  # Alt+key: dropped
                self._state = "text"
        elif state == "ss3":
            self._state = "text"
        elif state == "csi":
            code = ord(ch)
            if 0x40 <= code <= 0x7E or not 0x20 <= code <= 0x3F:
                self._state = "text"  # the final byte (or a malformed sequence) ends it
        if self._length > _MAX_SEQUENCE:
            self._state = "text"


class KeyboardResponses:
    """Keys from a terminal in cbreak mode (no Enter needed, no echo).

    Parameters
    ----------
    fd : int, optional
        File descriptor to read (standard input by default). When it is not a terminal,
        keys are read from it as plain bytes (useful with a pipe).
    """

    kind = "keyboard"

    def __init__(self, fd: int | None = None) -> None:
        self.fd = sys.stdin.fileno() if fd is None else fd
        self._saved: Any = None
        self._pending: deque[str] = deque()
        self._decoder = KeyDecoder()
        if os.isatty(self.fd):
            import termios
            import tty

            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd, termios.TCSANOW)

    def next_key(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        """Wait up to ``timeout_s`` for one key (:class:`KeyDecoder`: function and arrow keys
        are dropped whole, a lone ESC is Escape after :data:`ESC_TIMEOUT_S` of silence)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._pending:
            if self._decoder.in_sequence:
                wait: float | None = ESC_TIMEOUT_S
            elif deadline is None:
                wait = None
            else:
                wait = max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self.fd], [], [], wait)
            if not ready:
                if self._decoder.in_sequence:
                    self._pending.extend(self._decoder.flush())
                    continue
                return None
            data = os.read(self.fd, 64)
            if not data:  # end of input: treat as an abort request
                self._pending.extend(self._decoder.flush())
                self._pending.append("Q")
                break
            self._pending.extend(self._decoder.feed(data))
            if not self._pending and deadline is not None and time.monotonic() >= deadline:
                if not self._decoder.in_sequence:
                    return None
        return Key(self._pending.popleft())

    def close(self) -> None:
        """Restore the terminal settings."""
        if self._saved is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def __enter__(self) -> KeyboardResponses:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ScriptedResponses:
    """A patient typist: presses the listed keys in order, each when a prompt accepts it.

    A key the current prompt does not know waits for a prompt that does. When the script is
    used up, ``next_key`` returns None; after ``give_up`` such calls it raises
    :class:`RuntimeError`, so a test with a short script fails instead of hanging.
    """

    kind = "scripted"

    def __init__(self, keys: Iterable[str], *, give_up: int = 5000) -> None:
        self._keys = deque(keys)
        self._idle = 0
        self._give_up = give_up
        self.prompts: list[Prompt] = []

    def next_key(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        self.prompts.append(prompt)
        if self._keys and (self._keys[0] in prompt.keys or prompt.otherwise is not None):
            return Key(self._keys.popleft())
        self._idle += 1
        if not self._keys and self._idle > self._give_up:
            raise RuntimeError(f"script used up; the runner still waits at {prompt.phase!r}")
        return None

    def close(self) -> None:
        pass


@dataclass
class SimulatedResponses:
    """A simulated participant (and an optional scripted experimenter).

    Parameters
    ----------
    rate : callable
        ``rate(trial, stimuli) -> (rating, rt_s)``; usually
        ``lambda t, s: observer.rate(*s, trial=t["trial"], key=(t["stimulus_a"], t["stimulus_b"]))``.
    script : mapping, optional
        ``{(trial_number, phase): [keys...]}``: keys pressed first at that prompt (once each).
        Example: ``{(5, "rating"): ["S"]}`` skips trial 5 the first time it is rated.
    on_prompt : callable, optional
        Called with every prompt before answering (tests use it to inject faults).
    explore_polls : int
        In free exploration, let this many polls (one heartbeat period each) pass on each
        texture before switching or answering (when ``explore_s`` is None).
    explore_s : float or None
        In free exploration, dwell this many seconds on each texture (wall clock; ``vibrotex
        run`` passes 1 s times ``--time-scale``). With a time limit (``Prompt.ends_at``) the
        dwell is at most a third of the time left, so both textures are felt before it ends.
    """

    kind: ClassVar[str] = "simulated"
    rate: Callable[[Mapping[str, Any], tuple[Any, Any]], tuple[int, float]]
    script: dict[tuple[int, str], list[str]] = field(default_factory=dict)
    on_prompt: Callable[[Prompt], None] | None = None
    explore_polls: int = 2
    explore_s: float | None = None
    _explore_prompt: Prompt | None = field(default=None, repr=False)
    _explore_left: int = field(default=0, repr=False)
    _explore_since: float = field(default=0.0, repr=False)

    def next_key(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        if self.on_prompt is not None:
            self.on_prompt(prompt)
        trial_no = None if prompt.trial is None else int(prompt.trial["trial"])
        queued = self.script.get((trial_no, prompt.phase)) if trial_no is not None else None
        if queued:
            return Key(queued.pop(0))
        if prompt.phase == "rating":
            assert prompt.trial is not None and prompt.stimuli is not None
            rating, rt = self.rate(prompt.trial, prompt.stimuli)
            for key, action in prompt.keys.items():
                if action == f"rate:{rating}":
                    return Key(key, rt_s=rt)
            raise LookupError(f"no key for rating {rating} in {dict(prompt.keys)}")
        if prompt.phase in ("present",):
            return None  # let the presentation run its course
        if prompt.phase == "explore":
            # Free exploration: feel A for a while, then B, then answer.
            if self._explore_prompt is not prompt:
                self._explore_prompt, self._explore_left = prompt, self.explore_polls
                self._explore_since = time.monotonic()
            if self.explore_s is not None:
                return self._dwell(prompt, timeout_s)
            if self._explore_left > 0:
                self._explore_left -= 1
                return None
            return Key(prompt.default) if prompt.default else None
        return Key(prompt.default) if prompt.default else None

    def _dwell(self, prompt: Prompt, timeout_s: float | None) -> Key | None:
        """Feel the current texture for the dwell time (blocking at most ``timeout_s``)."""
        dwell = float(self.explore_s or 0.0)
        if prompt.ends_at is not None:
            dwell = min(dwell, max(0.0, (prompt.ends_at - self._explore_since) / 3.0))
        left = self._explore_since + dwell - time.monotonic()
        if left > 0:
            if timeout_s is not None and left > timeout_s:
                time.sleep(max(0.0, timeout_s))
                return None
            time.sleep(left)
        return Key(prompt.default) if prompt.default else None

    def close(self) -> None:
        pass
