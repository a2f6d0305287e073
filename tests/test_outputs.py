"""No command writes over what it reads or over a dataset's files (the wheel audit: compress,
decompress, analyze and thresholds did, with exit status 0)."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from experiment.cli import main
from experiment.errors import InputError
from experiment.outputs import check_outputs

REPO = Path(__file__).resolve().parents[1]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _refused(capsys, argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for needle in needles:
        assert needle in err, err
    return err


def test_compress_and_decompress_never_replace_their_input(tmp_path, capsys):
    tex = tmp_path / "w.csv"
    assert main(["textures", "make", "wood", "-o", str(tex)]) == 0
    before = _digest(tex)
    _refused(capsys, ["compress", str(tex), "-o", str(tex), "--levels", "14"], "is the input")
    # through another spelling of the same file, and a hard link to it
    other = tmp_path / "sub" / ".." / "w.csv"
    (tmp_path / "sub").mkdir()
    _refused(capsys, ["compress", str(tex), "-o", str(other), "--levels", "14"], "is the input")
    link = tmp_path / "link.csv"
    link.hardlink_to(tex)
    _refused(capsys, ["decompress", str(tex), "-o", str(link)], "is the input")
    assert _digest(tex) == before
    vtc = tmp_path / "w.vtc"
    assert main(["compress", str(tex), "-o", str(vtc), "--levels", "14"]) == 0
    capsys.readouterr()
    vbefore = _digest(vtc)
    _refused(capsys, ["decompress", str(vtc), "-o", str(vtc)], "must end in .csv or .npy")
    renamed = tmp_path / "w.vtc.csv"
    shutil.copy(vtc, renamed)
    _refused(capsys, ["decompress", str(renamed), "-o", str(renamed)], "is the input")
    assert _digest(vtc) == vbefore
    # a directory is named as one (it used to say "Device or resource busy")
    _refused(capsys, ["compress", str(tex), "-o", str(tmp_path)], "-o: is a directory")


def test_analyze_never_replaces_an_import_or_a_session_file(tmp_path, capsys):
    imported = tmp_path / "exp.csv"  # an export of another tool (checked before it is read)
    imported.write_text("subject_id,response\nS1,2\n")
    before = _digest(imported)
    argv = ["analyze", str(imported), "--columns", "subject=subject_id,rating=response"]
    _refused(capsys, [*argv, "--out", str(imported)], "--out: is the input")
    columns = tmp_path / "map.yaml"
    columns.write_text("subject: subject_id\n")
    _refused(
        capsys,
        ["analyze", str(imported), "--columns", str(columns), "--plot", str(columns)],
        "--plot file must end in",
    )
    _refused(
        capsys,
        ["analyze", str(imported), "--columns", str(columns), "--out", str(columns)],
        "--out: is the input",
    )
    assert _digest(imported) == before and columns.read_text() == "subject: subject_id\n"

    data = _dataset(tmp_path)
    rows = next((data / "data").glob("*_data.csv"))
    kept = _digest(rows)
    for flag in ("--out", "--plot"):
        target = rows if flag == "--out" else rows.with_suffix(".png")
        _refused(capsys, ["analyze", str(data), flag, str(target)], "file of the dataset")
    _refused(
        capsys,
        ["analyze", str(data), "--out", str(data / "dataset_description.json")],
        "file of the dataset",
    )
    _refused(
        capsys,
        ["thresholds", str(data), "-o", str(data / "data" / "curve.csv")],
        "file of the dataset",
    )
    assert _digest(rows) == kept
    # beside the dataset is fine
    assert main(["analyze", str(data), "--out", str(data / "results.md"), "-q"]) == 0


def test_an_interrupted_analysis_leaves_no_new_tables_beside_an_old_figure(
    tmp_path, capsys, monkeypatch
):
    """The figure is written before the tables: Ctrl-C while it is drawn (exit 130) leaves
    neither new file (the wheel audit: new tables, and the figure of an earlier analysis)."""
    import analysis.plots

    data = _dataset(tmp_path)
    out, fig = tmp_path / "results.md", tmp_path / "fig.png"

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.plots, "plot_study", interrupted)
    argv = ["analyze", str(data), "--out", str(out), "--plot", str(fig), "-q"]
    assert main(argv) == 130
    assert not out.exists() and not fig.exists()
    monkeypatch.undo()
    assert main(argv) == 0 and out.stat().st_size > 0 and fig.stat().st_size > 0


def _dataset(tmp_path: Path) -> Path:
    """A one-participant simulated session of the demo protocol."""
    data = tmp_path / "ds"
    run = [
        "run",
        str(REPO / "protocols" / "demo.yaml"),
        "--participant",
        "P01",
        "--responses",
        "simulated",
        "--time-scale",
        "0.01",
        "--no-device-check",
        "--data",
        str(data),
        "-q",
    ]
    assert main(run) == 0
    return data


def test_check_outputs_rules(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("x")
    check_outputs((("-o", a),))  # an existing file that nothing reads may be replaced
    check_outputs((("-o", b),), inputs=(a, "synthetic:wood", None))
    with pytest.raises(InputError, match="--out and --plot name the same file"):
        check_outputs((("--out", b), ("--plot", tmp_path / "." / "b.txt")))
    with pytest.raises(InputError, match="the folder does not exist"):
        check_outputs((("-o", tmp_path / "nope" / "x"),))
    with pytest.raises(InputError, match="is the input"):
        check_outputs((("-o", a),), inputs=(a,))
    ds = tmp_path / "ds"
    (ds / "data").mkdir(parents=True)
    (ds / "sub").mkdir()
    for bad in (
        ds / "data" / "anything.md",
        ds / "dataset_description.json",
        ds / "x_session.json",
        ds / "sub" / "y_journal.jsonl",
    ):
        with pytest.raises(InputError, match="file of the dataset"):
            check_outputs((("-o", bad),), datasets=(ds,))
    check_outputs((("-o", ds / "results.md"),), datasets=(ds,))


def test_a_failed_write_is_the_one_line_compress_prints(tmp_path, capsys, monkeypatch):
    """The note that the metrics are unavailable comes after the file is written: a write
    that fails prints its error alone (the wheel audit saw the note, then the error)."""
    import experiment.codec.metrics as metrics
    import experiment.fileio as fileio

    monkeypatch.setattr(
        metrics,
        "objective_quality",
        lambda *a, **k: metrics.Quality(None, None, "pip install 'vibrotex[metrics]'"),
    )
    out = tmp_path / "w.vtc"
    assert main(["compress", "synthetic:wood", "-o", str(out), "--levels", "14"]) == 0
    assert "no ST-SIM/SPQI" in capsys.readouterr().err

    def refuse(path, *a, **k):
        raise InputError("cannot write: No space left on device", path=path)

    monkeypatch.setattr(fileio, "atomic_write", refuse)
    _refused(capsys, ["compress", "synthetic:wood", "-o", str(out), "--levels", "14"], "No space")
