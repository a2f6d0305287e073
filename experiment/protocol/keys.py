"""The keys of a session: the experimenter's, the prompts', and which a rating may use.

They are the session's (:mod:`experiment.session.plan` and its console use them), and here so
that the protocol's validation can refuse a rating key nobody can press before a session
starts (the protocol imports nothing of the session).
"""

from __future__ import annotations

__all__ = [
    "ABORT_CONFIRM_KEYS",
    "CONFIRM_KEYS",
    "CONTINUE_KEYS",
    "EXPERIMENTER_HELP",
    "EXPERIMENTER_KEYS",
    "EXPLORE_KEYS",
    "INSTRUCTION_FIELDS",
    "NAMED_KEYS",
    "RESERVED_KEYS",
    "rating_key_problem",
]

#: Experimenter keys and their actions (capitals, so that a participant does not hit them by
#: accident; ``?`` shows them).
EXPERIMENTER_KEYS: dict[str, str] = {
    "P": "pause",
    "R": "replay",
    "S": "skip",
    "Q": "abort",
    "?": "help",
}
#: The experimenter's keys as shown on the screen (at the start and on ``?``).
EXPERIMENTER_HELP = (
    "experimenter keys: P pause, R replay the pair, S skip the trial (it is repeated at the "
    "end), Q abort and save (asks to confirm), ? show these keys"
)
#: Confirming an abort: ``Q`` again or ``y``; any other key continues.
ABORT_CONFIRM_KEYS: dict[str, str] = {"Q": "abort", "y": "abort", "n": "continue"}
CONFIRM_KEYS: dict[str, str] = {"enter": "confirm", "u": "undo", "backspace": "undo"}
CONTINUE_KEYS: dict[str, str] = {"space": "continue", "enter": "continue"}
EXPLORE_KEYS: dict[str, str] = {"a": "show:A", "b": "show:B", "tab": "switch", "enter": "answer"}
#: The fields the participant's instructions may name (``rating.instructions``): the rating
#: keys and labels, and the scene's hand speed.
INSTRUCTION_FIELDS = ("scale", "speed")
#: What a key press can give besides one printable character
#: (:class:`experiment.session.responses.KeyDecoder`).
NAMED_KEYS = frozenset({"enter", "space", "tab", "escape", "backspace"})
#: The keys the session takes for itself, in every prompt.
RESERVED_KEYS = frozenset(EXPERIMENTER_KEYS) | frozenset(CONFIRM_KEYS) | frozenset(EXPLORE_KEYS)


def rating_key_problem(key: str) -> str | None:
    """Why ``key`` cannot give a rating, or None: a rating key is one printable character
    (not a space: the terminal's space is the key ``space``) or a key name the keyboard
    produces, and none of the session's own keys. ``"44"`` or ``"\r"`` would validate and
    then never match a key press, so that nobody could give that rating."""
    if key in RESERVED_KEYS:
        return (
            f"{key!r} is a session key (experimenter P R S Q ?; confirm enter, undo u "
            "backspace; explore a b tab)"
        )
    if key in NAMED_KEYS:
        return None
    if len(key) != 1 or not key.isprintable() or key == " ":
        names = ", ".join(sorted(NAMED_KEYS - RESERVED_KEYS))
        return f"{key!r} is not one key: give one printable character, or {names}"
    return None
