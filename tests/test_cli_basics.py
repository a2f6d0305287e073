"""The command line's framework: version, usage errors, one-line errors."""

import subprocess
import sys

import pytest

from experiment import __version__
from experiment.cli import main


def test_version(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert __version__ in capsys.readouterr().out


def test_unknown_command_exits_2():
    proc = subprocess.run(
        [sys.executable, "-m", "experiment.cli", "no-such-command"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr


def test_a_mistyped_flag_is_named_with_the_closest_one(capsys):
    """argparse reports a missing required argument before an unknown one: ``--particpant``
    said only that ``--participant`` is required (the wheel audit)."""
    from experiment.cli import main

    with pytest.raises(SystemExit) as e:
        main(["protocol", "preview", "demo", "--particpant", "P01"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err == (
        "vibrotex protocol preview: error: unrecognized argument --particpant "
        "(did you mean --participant?)"
    )
    with pytest.raises(SystemExit):
        main(["compress", "synthetic:wood", "-o", "x.vtc", "--levls=4"])
    assert "compress: error: unrecognized argument --levls (did you mean --levels?)" in (
        capsys.readouterr().err
    )
    with pytest.raises(SystemExit):  # a missing argument alone is still said so
        main(["compress", "synthetic:wood"])
    assert "required: -o/--output" in capsys.readouterr().err
