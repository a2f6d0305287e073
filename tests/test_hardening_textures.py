"""Issue 10: texture files as untrusted input (memory, quoting, links, non-regular files)."""

from __future__ import annotations

import os
import tracemalloc

import numpy as np
import pytest

from experiment.codec.textures import load
from experiment.errors import InputError

#: A refused text file costs at most this many bytes per byte of it, plus SLACK.
PEAK_PER_BYTE = 4
SLACK = 2 << 20


def test_a_line_of_a_million_digits_is_refused_in_bounded_memory(tmp_path):
    p = tmp_path / "long.csv"
    p.write_text("height_um\n" + "7" * 1_000_000 + "\n")  # v1: 566 MB, 540 x the file
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="line 2 is longer than") as e:
            load(p, dx_um=0.5)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= PEAK_PER_BYTE * p.stat().st_size + SLACK
    assert len(str(e.value)) < 200


def test_long_lines_are_found_across_read_blocks(tmp_path):
    from experiment.codec.textures.checks import check_line_lengths

    p = tmp_path / "x.txt"
    p.write_bytes(b"1\n" * ((1 << 19) - 3) + b"2" * 5000 + b"\n3\n")  # the line spans blocks
    check_line_lengths(p, limit=5000)
    with pytest.raises(InputError, match=f"line {(1 << 19) - 2} is longer than 4999"):
        check_line_lengths(p, limit=4999)
    p.write_bytes(b"9" * 10_000)  # no newline at all
    with pytest.raises(InputError, match="line 1 is longer"):
        check_line_lengths(p, limit=8192)


def test_the_content_of_a_file_that_fails_to_parse_is_not_echoed(tmp_path):
    secret = "root:$6$saltsalt$5f4dcc3b5aa765d61d8327deb882cf99:19000:0:99999:7:::"
    p = tmp_path / "shadow"
    p.write_text(secret + "\n1\n2\n")
    with pytest.raises(InputError, match="unrecognised header") as e:
        load(p, dx_um=0.5)
    assert secret[20:40] not in str(e.value)  # at most the first few characters are quoted
    p.write_text("height_um\n1\n" + secret + "\n")
    with pytest.raises(InputError, match="line 3") as e:
        load(p, dx_um=0.5)
    assert secret[20:40] not in str(e.value)


def test_a_texture_behind_a_symbolic_link_is_refused(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("height_um\n1\n2\n3\n")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    assert np.array_equal(load(real, dx_um=1).values, [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="symbolic link"):
        load(link, dx_um=1)


def test_a_fifo_texture_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match="not a regular file"):
        load(fifo, dx_um=1)
