"""Issue 10: session files, resume and provenance against a hostile file system."""

from __future__ import annotations

import errno
import io
import os
from pathlib import Path

import numpy as np
import pytest

from experiment.cli import main
from experiment.session.orchestrate import RunOptions, run_protocol
from experiment.session.storage import Storage

PROTO = """\
format: vibrotex-protocol/1
study: {name: resume}
display: {url: "loop://"}
textures:
  - {id: own, file: own.csv, dx_um: 0.5}
conditions:
  linear: {levels: [4, 8]}
design: {repetitions: 1, practice_trials: 0}
presentation: {stimulus_s: 0.05, isi_s: 0.02, iti_s: 0.0}
randomisation: {seed: 3}
"""


def texture_lines(seed: int = 0) -> list[str]:
    x = np.cumsum(np.random.default_rng(seed).standard_normal(3000)) * 0.1
    return ["height_um", *(repr(float(v)) for v in x)]


@pytest.fixture
def study(tmp_path):
    folder = tmp_path / "proto"
    folder.mkdir()
    (folder / "own.csv").write_text("\n".join(texture_lines()) + "\n")
    p = folder / "p.yaml"
    p.write_text(PROTO)
    return p


def options(p: Path, tmp_path: Path, **kw) -> RunOptions:
    return RunOptions(
        protocol=str(p),
        participant="P01",
        responses="simulated",
        data_dir=str(tmp_path / "data"),
        time_scale=0.02,
        cache_dir=str(tmp_path / "cache"),
        device_check=False,
        verbose=False,
        **kw,
    )


def aborted_session(p: Path, tmp_path: Path, at_trial: int) -> Storage:
    """A session stopped with Q at the rating of ``at_trial`` (rows before it on disk)."""
    opts = options(p, tmp_path, script={(at_trial, "rating"): ["Q"]})
    result = run_protocol(opts, out=io.StringIO())
    assert result.status == "aborted"
    return Storage(tmp_path / "data")


def resume_cli(p: Path, tmp_path: Path, capsys, *extra: str) -> tuple[int, str]:
    argv = [
        "run",
        str(p),
        "--participant",
        "P01",
        "--responses",
        "simulated",
        "--data",
        str(tmp_path / "data"),
        "--cache-dir",
        str(tmp_path / "cache"),
        "--no-device-check",
        "--time-scale",
        "0.02",
        "--quiet",
        "--resume",
        *extra,
    ]
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("which", ["data", "journal"])
def test_resume_never_follows_a_session_file_replaced_by_a_link(study, tmp_path, capsys, which):
    storage = aborted_session(study, tmp_path, at_trial=3)
    paths = storage.paths("resume", "P01", 1)
    f = getattr(paths, which)
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"line one\nline two without a newline")
    f.unlink()
    f.symlink_to(victim)
    rc, err = resume_cli(study, tmp_path, capsys)  # v1: the torn-line repair cut the victim
    assert rc == 2 and err.count("\n") == 1 and "symbolic link" in err, err
    assert victim.read_bytes() == b"line one\nline two without a newline"


def test_a_read_only_data_directory_on_resume_is_one_line(study, tmp_path, capsys, monkeypatch):
    aborted_session(study, tmp_path, at_trial=3)
    data = str(tmp_path / "data")
    real_open = os.open

    def read_only(path, flags, *args, **kw):
        if str(path).startswith(data) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, flags, *args, **kw)

    monkeypatch.setattr(os, "open", read_only)
    rc, err = resume_cli(study, tmp_path, capsys)  # v1: an OSError traceback
    assert rc == 2 and err.count("\n") == 1 and "Read-only file system" in err, err


def test_a_texture_edited_before_resume_is_refused_by_name(study, tmp_path, capsys):
    storage = aborted_session(study, tmp_path, at_trial=1)  # killed before any row
    own = study.parent / "own.csv"
    own.write_text("\n".join(texture_lines(seed=1)) + "\n")  # other samples
    rc, err = resume_cli(study, tmp_path, capsys)  # v1: resumed with the new texture
    assert rc == 2 and err.count("\n") == 1
    assert "texture 'own'" in err and "changed since the session started" in err
    assert storage.status("resume", "P01", 1) == "incomplete"


def test_a_texture_whose_file_changed_but_not_its_samples_is_refused(study, tmp_path, capsys):
    storage = aborted_session(study, tmp_path, at_trial=3)
    rows_before = storage.paths("resume", "P01", 1).data.read_bytes()
    own = study.parent / "own.csv"
    own.write_text("# edited\n" + own.read_text())  # same samples, other bytes
    rc, err = resume_cli(study, tmp_path, capsys)  # v1: resumed; the metadata kept the old hash
    assert rc == 2 and "texture 'own'" in err and "changed" in err
    assert storage.paths("resume", "P01", 1).data.read_bytes() == rows_before


def test_a_curve_file_edited_before_resume_is_refused(tmp_path, capsys):
    folder = tmp_path / "proto"
    folder.mkdir()
    curve = folder / "curve.csv"
    curve.write_text("# source: test\nfrequency_hz,threshold_db_re_1um\n10,0\n1000,-20\n")
    text = PROTO.replace("own, file: own.csv, dx_um: 0.5", "own, synthetic: wood")
    text = text.replace("linear: {levels: [4, 8]}", "threshold: {shift_db: [0, 6]}")
    p = folder / "p.yaml"
    p.write_text(text + "codec: {curve: curve.csv}\n")
    aborted_session(p, tmp_path, at_trial=1)
    curve.write_text(curve.read_text().replace("1000,-20", "1000,-25"))
    rc, err = resume_cli(p, tmp_path, capsys)
    assert rc == 2 and "threshold curve" in err and "changed" in err, err


def test_a_deeply_nested_metadata_file_is_one_line(study, tmp_path, capsys):
    storage = aborted_session(study, tmp_path, at_trial=2)
    storage.paths("resume", "P01", 1).meta.write_text("[" * 100_000)
    rc, err = resume_cli(study, tmp_path, capsys)  # v1: RecursionError traceback
    assert rc == 2 and err.count("\n") == 1, err


@pytest.mark.parametrize("where", ["participant", "data"])
def test_names_over_255_characters_are_one_line(study, tmp_path, capsys, where):
    long = "P" * 300
    argv = ["run", str(study), "--responses", "simulated", "--no-device-check", "--quiet"]
    argv += ["--cache-dir", str(tmp_path / "cache"), "--time-scale", "0.02"]
    if where == "participant":
        argv += ["--participant", long, "--data", str(tmp_path / "data")]
    else:
        argv += ["--participant", "P01", "--data", str(tmp_path / long)]
    rc = main(argv)  # v1: ENAMETOOLONG traceback
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and len(err) < 600, err
