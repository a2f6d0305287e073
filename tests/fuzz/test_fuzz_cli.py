"""The command line driven with generated bad inputs (hypothesis): exit 2 and one line.

``inspect``, ``decompress``, ``compress``, ``textures info`` and ``protocol validate`` of a
generated file (or a FIFO, folder, link, missing or over-long name), and ``analyze`` of a
dataset whose data file is one. Every generated command line either succeeds (exit 0) or fails with exit 2 and exactly one
line on stderr (``protocol validate`` prints one line per problem, each ``FILE:LINE:COL``
or ``FILE: message``). An exception escaping :func:`experiment.cli.main` is a traceback the
user would have seen: the test fails with it.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment.cli import main
from fuzz.crafted import protocol_seeds, vtc_seeds
from fuzz.targets import examples, mutate, protocol_base

VTC = vtc_seeds()
PROTOCOLS = protocol_seeds()
_CSV = "x_um,height_um\n0,1.5\n0.5,2\n1.0,-1\n"
_ONE_LINE = re.compile(r"^vibrotex( [a-z]+)*: error: [^\n]+\n$")
_PROBLEM = re.compile(r"^\S.*?(:\d+:\d+)?: .+$")


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli-fuzz")
    os.mkfifo(d / "fifo")
    (d / "folder").mkdir()
    return d


def _content():
    rng_bytes = st.integers(0, 2**32 - 1).map(np.random.default_rng)
    return st.one_of(
        st.binary(max_size=300),
        st.tuples(st.sampled_from(VTC), rng_bytes).map(lambda t: mutate(t[0], t[1])),
        st.sampled_from(VTC),
        st.text(max_size=200).map(str.encode),
        st.tuples(st.integers(0, len(_CSV)), st.text(max_size=6)).map(
            lambda t: (_CSV[: t[0]] + t[1] + _CSV[t[0] :]).encode()
        ),
        st.sampled_from(PROTOCOLS).map(str.encode),
    )


_SPECIAL = st.sampled_from(["file", "file", "file", "fifo", "folder", "missing", "link", "long"])
_NUMBERS = st.sampled_from(["0", "-1", "nan", "inf", "1e999", "abc", "", "2", "1e9", "0.5"])


def _path(workdir: Path, kind: str, content: bytes, suffix: str) -> str:
    f = workdir / f"input{suffix}"
    f.write_bytes(content)
    if kind == "fifo":
        return str(workdir / "fifo")
    if kind == "folder":
        return str(workdir / "folder")
    if kind == "missing":
        return str(workdir / "nope" / f"x{suffix}")
    if kind == "long":
        return str(workdir / ("x" * 300 + suffix))
    if kind == "link":
        link = workdir / f"link{suffix}"
        link.unlink(missing_ok=True)
        link.symlink_to(f)
        return str(link)
    return str(f)


def _dataset(workdir: Path, kind: str, content: bytes) -> str:
    """A dataset folder whose one data file is ``content`` (or a FIFO, folder or link)."""
    data = workdir / "dataset" / "data"
    data.mkdir(parents=True, exist_ok=True)
    f = data / "study-fuzz_sub-P01_ses-1_data.csv"
    if f.is_dir() and not f.is_symlink():
        f.rmdir()
    elif f.exists() or f.is_symlink():
        f.unlink()
    if kind == "fifo":
        os.mkfifo(f)
    elif kind == "folder":
        f.mkdir()
    elif kind == "link":
        f.symlink_to(workdir / "input.csv")
    else:
        f.write_bytes(content)
    return str(workdir / "dataset")


def _argv(command: str, path: str, out: Path, number: str) -> list[str]:
    if command == "inspect":
        return ["inspect", path]
    if command == "inspect-json":
        return ["inspect", path, "--json"]
    if command == "decompress":
        # the lifted bound (1e9 samples a byte) lets a file of a few hundred bytes ask for
        # millions of samples: a second as .npy, a minute of float formatting as CSV (the CSV
        # writer has its own tests)
        name = "o.npy" if number == "1e9" else "o.csv"
        return ["decompress", path, "-o", str(out / name), "--max-expansion", number]
    if command == "compress":
        return ["compress", path, "-o", str(out / "o.vtc"), "--dx", "0.5", "--levels", number]
    if command == "textures-info":
        return ["textures", "info", path, "--dx", number]
    if command == "analyze":
        return ["analyze", path, "-q", "--format", "json"]
    return ["protocol", "validate", path]


_SUFFIX = {"protocol": ".yaml", "compress": ".csv", "textures-info": ".csv", "analyze": ".csv"}


@settings(
    max_examples=examples(150),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    command=st.sampled_from(
        [
            "inspect",
            "inspect-json",
            "decompress",
            "compress",
            "textures-info",
            "protocol",
            "analyze",
        ]
    ),
    kind=_SPECIAL,
    content=_content(),
    number=_NUMBERS,
)
def test_bad_inputs_exit_2_with_one_line(workdir, capsys, command, kind, content, number):
    path = _path(workdir, kind, content, _SUFFIX.get(command, ".vtc"))
    if command == "analyze":
        path = _dataset(workdir, kind, content)
    argv = _argv(command, path, protocol_base(), number)
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: a usage error
        rc = exc.code
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    assert rc in (0, 2), (argv, rc, cap.err)
    if command in ("inspect-json", "analyze") and rc == 0:
        json.loads(cap.out, parse_constant=lambda c: pytest.fail(f"{c} in strict JSON"))
    if rc == 0:
        return
    if command == "protocol" and not cap.err.startswith("vibrotex"):
        lines = cap.err.splitlines()
        assert lines and all(_PROBLEM.match(line) for line in lines), cap.err
    else:
        assert _ONE_LINE.match(cap.err) or cap.err.startswith("usage:"), (argv, cap.err)
