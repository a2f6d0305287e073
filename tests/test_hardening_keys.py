"""Issue 10: the keyboard's bytes are parsed, not taken one character at a time.

A function key is an escape sequence (F1 = ``ESC O P``, F2 = ``ESC O Q``, F5 = ``ESC [ 1 5 ~``);
v1 took the letters of a sequence that arrived after another key in the same read as keys,
so ``1`` then F1 paused the session and F2 would have aborted it.
"""

from __future__ import annotations

import os
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment.session.responses import KeyboardResponses, Prompt

PROMPT = Prompt("rating", {"1": "rate:0", "P": "pause", "Q": "abort"})
SEQUENCES = [
    b"\x1bOP",  # F1
    b"\x1bOQ",  # F2
    b"\x1bOR",  # F3
    b"\x1b[A",  # up
    b"\x1b[1;5D",  # Ctrl+left
    b"\x1b[15~",  # F5
    b"\x1b[24~",  # F12
    b"\x1bp",  # Alt+p
    b"\x1bQ",  # Alt+Shift+q
]


def keys_from(*writes: bytes, gap_s: float = 0.0) -> list[str]:
    """Keys a KeyboardResponses reads from a pipe fed ``writes`` (``gap_s`` apart)."""
    r, w = os.pipe()

    def feed():
        for chunk in writes:
            os.write(w, chunk)
            time.sleep(gap_s)

    t = threading.Thread(target=feed)
    t.start()
    kb = KeyboardResponses(fd=r)
    out = []
    try:
        while (k := kb.next_key(PROMPT, 0.3 + gap_s)) is not None:
            out.append(k.key)
    finally:
        t.join()
        kb.close()
        os.close(r)
        os.close(w)
    return out


@pytest.mark.parametrize("seq", SEQUENCES[:2], ids=["F1", "F2"])
def test_a_key_then_a_function_key_in_one_read_is_the_key_only(seq):
    assert keys_from(b"1" + seq) == ["1"]  # v1: 1, escape, O, P (pause) or Q (abort)


def test_a_sequence_split_across_reads_is_dropped_whole():
    assert keys_from(b"\x1b[", b"A", gap_s=0.01) == []  # v1: "A"
    assert keys_from(b"2\x1b", b"O", b"Q3", gap_s=0.01) == ["2", "3"]


def test_a_lone_escape_is_the_escape_key():
    assert keys_from(b"\x1b") == ["escape"]
    assert keys_from(b"\x1b\x1bOP") == ["escape"]


def test_utf8_split_across_reads():
    assert keys_from("é".encode()[:1], "é".encode()[1:], gap_s=0.01) == ["é"]  # v1: two U+FFFD


def test_control_characters_and_invalid_bytes_are_not_keys():
    assert keys_from(b"\x00\x10\xff1\r") == ["1", "enter"]


@settings(max_examples=200, deadline=None)
@given(
    parts=st.lists(
        st.one_of(
            st.sampled_from(SEQUENCES),
            st.text(st.characters(categories=["L", "N"]), min_size=1, max_size=3).map(str.encode),
        ),
        max_size=12,
    ),
    cuts=st.lists(st.integers(0, 200), max_size=8),
)
def test_any_split_of_keys_and_sequences_gives_the_keys(parts, cuts):
    from experiment.session.responses import KeyDecoder

    stream = b"".join(parts)
    want = [ch for p in parts if not p.startswith(b"\x1b") for ch in p.decode()]
    d = KeyDecoder()
    got: list[str] = []
    last = 0
    for c in sorted(set(min(c, len(stream)) for c in cuts)):
        got += d.feed(stream[last:c])
        last = c
    got += d.feed(stream[last:]) + d.flush()
    assert got == want
