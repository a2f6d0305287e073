"""A keyboard session in a real terminal (tmux), driven as an experimenter would drive it.

:func:`run_scenario` starts a shell in a tmux pane, types ``vibrotex run`` there and answers
what the screen shows, with the keys of issue 9: an unknown key and ``?`` at the
instructions, ratings with ``Enter``, an undo (``u``), a skip (``S``), a replay (``R``), a
trial left to time out, an abort that is not confirmed (``Q`` then ``n``) and one that is
(``Q`` then ``y``), a resume refused for another responder, a resume, a ``kill -9`` in the
middle of a trial, a second resume to the end, and ``vibrotex analyze --strict``.

``tests/test_keyboard_tmux.py`` runs it and checks the data against the screen; the same run
writes the transcript of the experimenter's guide (``docs/tutorial/keyboard-session.md``)::

    .venv/bin/python tests/tmux_session.py docs/tutorial/keyboard-session.md

The page holds a real transcript; the test compares it with a fresh run after
:func:`normalise` (which masks the clock and the measured figures), so the page cannot drift
from what vibrotex prints.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: The demo protocol as it was before issue 16 enlarged it (23 trials): byte for byte, so that
#: the transcript's protocol digest stays the page's. The scenario's trial numbers, counts and
#: transcript are this protocol's, not the shipped demo's.
DEMO = ROOT / "tests" / "data" / "keyboard" / "demo-v1.yaml"
PROMPT = "How different were the two textures?"
CONFIRM = "Enter = confirm, u = undo"
BEGIN = "<!-- transcript: begin (tests/tmux_session.py writes it) -->"
END = "<!-- transcript: end -->"
#: The protocol of the scenario: that demo protocol with a response timeout, in seconds.
TIMEOUT_S = 6
RUN = "vibrotex run timed.yaml --participant T01 --device loop:// --data ds --cache-dir cache"


class Tmux:
    """One tmux server (its own socket) with one pane running an interactive shell."""

    def __init__(self, workdir: Path, path: str) -> None:
        self.sock = f"vibrotex-test-{uuid.uuid4().hex[:8]}"
        self.rc = workdir / ".rc"
        self.rc.write_text("")
        shell = (
            f"env -i HOME={workdir} HISTFILE=/dev/null TERM=screen PATH={path} LANG=C.UTF-8 "
            f"PS1='$ ' PROMPT_COMMAND='echo $? >> {self.rc}' bash --norc --noprofile -i"
        )
        self("-f", "/dev/null", "new-session", "-d", "-s", "vt", "-x", "220", "-y", "50")
        self("respawn-pane", "-k", "-t", "vt", "-c", str(workdir), shell)

    def __call__(self, *args: str) -> str:
        out = subprocess.run(
            ["tmux", "-L", self.sock, *args], capture_output=True, text=True, timeout=20
        )
        return out.stdout

    def screen(self) -> str:
        return self("capture-pane", "-p", "-J", "-S", "-", "-t", "vt")

    def keys(self, *keys: str) -> None:
        self("send-keys", "-t", "vt", *keys)

    def type(self, line: str) -> None:
        self("send-keys", "-t", "vt", "-l", line)
        self("send-keys", "-t", "vt", "Enter")

    def shell_pid(self) -> int:
        return int(self("display-message", "-p", "-t", "vt", "#{pane_pid}").strip())

    def kill(self) -> None:
        self("kill-server")


@dataclass
class Scenario:
    """What happened: the screen, the ratings confirmed (trial on the screen, key), the exit
    status of each command typed, and where the data are."""

    screen: str = ""
    confirmed: list[tuple[int, str]] = field(default_factory=list)
    exits: list[int] = field(default_factory=list)
    workdir: Path = Path()


class _Driver:
    def __init__(self, tmux: Tmux, timeout_s: float) -> None:
        self.t = tmux
        self.timeout_s = timeout_s
        self.screen = ""

    def expect(self, text: str, n: int = 1) -> str:
        """Wait until ``text`` is on the screen ``n`` times; return the screen."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            self.screen = self.t.screen()
            if self.screen.count(text) >= n:
                return self.screen
            time.sleep(0.05)
        raise TimeoutError(f"{text!r} x{n} not on the screen:\n{self.screen[-3000:]}")

    def done(self, commands: int) -> list[int]:
        """Wait until ``commands`` commands have ended; their exit statuses."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            codes = [int(x) for x in self.t.rc.read_text().split()][1:]  # [0]: the first prompt
            if len(codes) >= commands:
                return codes
            time.sleep(0.05)
        raise TimeoutError(f"{commands} command(s) did not end:\n{self.t.screen()[-3000:]}")

    def trial_on_screen(self) -> int:
        """The trial number of the last status line."""
        return int(re.findall(r"^\[trial (\d+)", self.screen, re.M)[-1])


def write_protocol(workdir: Path) -> Path:
    """``timed.yaml``: the earlier demo protocol (:data:`DEMO`) with ``response_timeout_s``."""
    text = DEMO.read_text(encoding="utf-8")
    text = text.replace("presentation:\n", f"presentation:\n  response_timeout_s: {TIMEOUT_S}\n", 1)
    path = workdir / "timed.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def run_scenario(workdir: Path, *, timeout_s: float = 90.0) -> Scenario:
    """Run the whole scenario in ``workdir`` (see the module docstring)."""
    bindir = Path(sys.executable).parent
    if not (bindir / "vibrotex").exists():
        raise FileNotFoundError(f"no vibrotex script beside {sys.executable}")
    write_protocol(workdir)
    tmux = Tmux(workdir, f"{bindir}:/usr/bin:/bin")
    d = _Driver(tmux, timeout_s)
    out = Scenario(workdir=workdir)
    n = 0  # rating prompts seen so far

    def rate(key: str, *, confirm: str = "Enter") -> None:
        nonlocal n
        n += 1
        d.expect(PROMPT, n)
        trial = d.trial_on_screen()
        tmux.keys(key)
        d.expect(CONFIRM, d.screen.count(CONFIRM) + 1)
        tmux.keys(confirm)
        if confirm == "Enter":
            out.confirmed.append((trial, key))

    def at_prompt(key: str) -> None:
        nonlocal n
        n += 1
        d.expect(PROMPT, n)
        tmux.keys(key)

    try:
        d.expect("$ ")
        # 1. a new session: keys at the instructions, ratings, undo, skip, replay, timeout,
        #    an abort not confirmed, then one confirmed
        tmux.type(RUN)
        d.expect("Press Space to begin.")
        tmux.keys("x")
        d.expect("key 'x' does nothing now")
        tmux.keys("?")
        d.expect("now: Space = continue")
        tmux.keys("Space")
        rate("2")  # trial 1 (practice)
        rate("3", confirm="u")  # trial 2: undone ...
        at_prompt("S")  # ... and skipped
        at_prompt("R")  # trial 3: replayed
        d.expect("replaying the pair")
        rate("1")
        n += 1  # trial 4: nobody answers
        d.expect(PROMPT, n)
        d.expect("not answered in time")
        at_prompt("Q")  # trial 5: abort? no
        d.expect("Abort the session?")
        tmux.keys("n")
        d.expect("not aborted")
        rate("4")
        rate("2")  # trial 6
        at_prompt("Q")  # trial 7: abort? yes
        d.expect("Abort the session?", 2)
        tmux.keys("y")
        out.exits = d.done(1)
        # 2. another responder may not continue a keyboard session
        tmux.type(f"{RUN} --resume --responses simulated")
        out.exits = d.done(2)
        # 3. resume; kill -9 in the middle of a trial
        tmux.type(f"{RUN} --resume")
        d.expect("Press Space to begin.", 2)
        tmux.keys("Space")
        rate("3")
        rate("1")
        n += 1
        d.expect(PROMPT, n)
        pids = subprocess.run(
            ["pgrep", "-P", str(tmux.shell_pid())], capture_output=True, text=True
        ).stdout.split()
        for pid in pids:
            os.kill(int(pid), signal.SIGKILL)
        out.exits = d.done(3)
        # 4. resume again, to the end
        tmux.type(f"{RUN} --resume")
        d.expect("Press Space to begin.", 3)
        tmux.keys("Space")
        keys = "1234"
        while "Session complete" not in d.screen:
            deadline = time.monotonic() + timeout_s
            while d.screen.count(PROMPT) <= n and "Session complete" not in d.screen:
                if time.monotonic() > deadline:
                    raise TimeoutError(d.screen[-3000:])
                time.sleep(0.05)
                d.screen = tmux.screen()
            if "Session complete" in d.screen:
                break
            rate(keys[len(out.confirmed) % 4])
            d.screen = tmux.screen()
        out.exits = d.done(4)
        # 5. the analysis of the dataset
        tmux.type("vibrotex analyze ds --strict --out results.json")
        out.exits = d.done(5)
        out.screen = tmux.screen()
    finally:
        tmux.kill()
    return out


#: (pattern, replacement) pairs that mask what differs from run to run.
_MASKS = (
    (r"elapsed \d+:\d\d(:\d\d)?", "elapsed …"),
    (r"remaining ~\d+:\d\d(:\d\d)?", "remaining ~…"),
    (r"(\[ok\] device check: loop://:).*", r"\1 …"),
    (r"\d+ bytes, [\d.]+ s, \d+ retries", "… bytes, … s, … retries"),
    (r"sha256 [0-9a-f]{12}", "sha256 …"),
    (r"^\$\s*$", ""),
)


def normalise(text: str) -> str:
    """The transcript with the clock, the measured figures and digests masked."""
    lines = []
    for line in text.rstrip().splitlines():
        for pattern, repl in _MASKS:
            line = re.sub(pattern, repl, line)
        lines.append(line.rstrip())
    return "\n".join(lines).strip()


def page_transcript(page: Path) -> str:
    """The transcript between the markers of a docs page (inside its ```text fence)."""
    text = page.read_text(encoding="utf-8")
    block = text.split(BEGIN, 1)[1].split(END, 1)[0]
    return block.strip().removeprefix("```text").removesuffix("```").strip()


def write_page(page: Path, screen: str) -> None:
    """Put ``screen`` between the markers of ``page``."""
    text = page.read_text(encoding="utf-8")
    head, rest = text.split(BEGIN, 1)
    tail = rest.split(END, 1)[1]
    body = "\n".join(line.rstrip() for line in screen.rstrip().splitlines())
    page.write_text(f"{head}{BEGIN}\n```text\n{body}\n```\n{END}{tail}", encoding="utf-8")


def main(argv: list[str]) -> int:
    if len(argv) != 1 or shutil.which("tmux") is None:
        print("usage: python tests/tmux_session.py PAGE.md   (needs tmux)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as d:
        result = run_scenario(Path(d))
    write_page(Path(argv[0]), result.screen)
    print(f"wrote the transcript into {argv[0]} (exit statuses {result.exits})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
