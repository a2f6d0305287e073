"""Issue 10: the analysis refuses mixed studies and rows that contradict themselves or their
protocol, and reads metadata strictly."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
from pathlib import Path

import pytest

from analysis.load import load_dataset
from experiment.cli import main
from experiment.errors import InputError
from experiment.session.orchestrate import RunOptions, run_protocol
from experiment.session.storage import Storage

PROTO = """\
format: vibrotex-protocol/1
study: {{name: {name}}}
display: {{url: "loop://"}}
textures:
  - {{id: wood, synthetic: wood}}
conditions:
  linear: {{levels: [4, 8]}}
design: {{repetitions: 2, practice_trials: 0}}
presentation: {{stimulus_s: 0.05, isi_s: 0.02, iti_s: 0.0}}
randomisation: {{seed: 3}}
"""


def record(tmp_path: Path, study: str, participants=("P01", "P02", "P03"), extra: str = "") -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    p = tmp_path / f"{study}.yaml"
    p.write_text(PROTO.format(name=study) + extra)
    for pid in participants:
        opts = RunOptions(
            protocol=str(p),
            participant=pid,
            responses="simulated",
            data_dir=str(tmp_path / "data"),
            time_scale=0.02,
            cache_dir=str(tmp_path / "cache"),
            device_check=False,
            verbose=False,
        )
        assert run_protocol(opts, out=io.StringIO()).status == "completed"
    return tmp_path / "data"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return record(tmp_path_factory.mktemp("ds"), "alpha")


def edit_rows(path: Path, change) -> None:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0])
    rows = change(rows)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fields, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def copy_dataset(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def first_file(ds: Path) -> Path:
    return Storage(ds).paths("alpha", "P01", 1).data


def test_a_session_of_another_study_is_not_merged(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "mixed")
    record(tmp_path / "other", "beta", participants=("P01",))
    for f in (tmp_path / "other" / "data" / "data").iterdir():
        (ds / "data" / f.name).write_bytes(f.read_bytes())
    with pytest.raises(InputError, match="mixes studies 'alpha' .3 file.s.., 'beta' .1 file"):
        load_dataset(ds)  # v1: P01 of both studies counted as one person
    one = load_dataset(ds, study="alpha")
    assert {s.study for s in one.sessions} == {"alpha"} and len(one.sessions) == 3
    assert any("'beta', not 'alpha'" in p.reason for p in one.problems)
    assert len(load_dataset(ds, study="beta").sessions) == 1


def test_analyze_takes_study(tmp_path, dataset, capsys):
    ds = copy_dataset(dataset, tmp_path / "mixed")
    record(tmp_path / "other", "beta", participants=("P01",))
    for f in (tmp_path / "other" / "data" / "data").iterdir():
        (ds / "data" / f.name).write_bytes(f.read_bytes())
    assert main(["analyze", str(ds), "-q"]) == 2
    assert "mixes studies" in capsys.readouterr().err
    assert main(["analyze", str(ds), "-q", "--study", "alpha", "--format", "json"]) == 0


def test_a_condition_presented_as_other_stimuli_is_not_pooled(tmp_path, dataset, capsys):
    # a second version of study alpha (the codec's band changed): the same condition ids
    # name other stimuli; v1 averaged them into one level with a data size of neither
    ds = copy_dataset(dataset, tmp_path / "versions")
    other = tmp_path / "v2"
    record(other, "alpha", ("P04",), extra="codec: {skin_limit_hz: 500.0}\n")
    for f in (other / "data" / "data").iterdir():
        (ds / "data" / f.name).write_bytes(f.read_bytes())
    with pytest.raises(InputError, match=r"condition wood/\S+ was presented as 2 different "):
        load_dataset(ds)
    assert main(["analyze", str(ds), "-q", "--include-simulated"]) == 2
    err = capsys.readouterr().err
    assert "--pool-stimuli" in err and err.count("\n") == 1 and "Traceback" not in err
    assert "in 1 session(s) (P04 session 1)" in err  # the sessions to split off, by name
    pooled = load_dataset(ds, include_simulated=True, pool_stimuli=True)
    reasons = [p.reason for p in pooled.problems]
    clashes = [r for r in reasons if "different stimuli" in r]
    assert len(clashes) == 3  # wood/linear/L4, L8 and the control
    assert any(r.startswith("the sessions ran 2 versions of the protocol") for r in reasons)
    assert len(pooled.sessions) == 4
    # one version alone: no clash, no version warning
    alone = load_dataset(dataset, include_simulated=True)
    assert not [p for p in alone.problems if "stimuli" in p.reason or "versions" in p.reason]


def test_an_unfinished_session_is_named_and_can_be_left_out(tmp_path, dataset, capsys):
    # P02 stopped after a third of its trials: v1 analysed it as fully as the others and
    # said nothing (the 2/3 it never reached were counted nowhere)
    ds = copy_dataset(dataset, tmp_path / "unfinished")
    path = Storage(ds).paths("alpha", "P02", 1).data
    kept = []
    edit_rows(path, lambda rows: kept.extend(rows[: len(rows) // 3]) or kept)
    loaded = load_dataset(ds, include_simulated=True)
    (note,) = [n for n in loaded.notes if n.startswith("P02 session 1:")]
    planned = json.loads(Storage(ds).paths("alpha", "P02", 1).meta.read_text())
    n = planned["n_trials"]
    assert note.startswith(f"P02 session 1: {len(kept)} of its {n} trials completed")
    assert "--exclude P02" in note
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["analyze", str(ds), "-q", "--format", "json", "--include-simulated"]) == 0
    out = json.loads(buf.getvalue())
    assert out["provenance"]["unfinished_sessions"] == [
        {"session": "P02 session 1", "status": "completed", "planned_trials": n,
         "completed_trials": len(kept)}
    ]  # fmt: skip
    left = load_dataset(ds, include_simulated=True, exclude=("P02",))
    assert {s.subject for s in left.sessions} == {"P01", "P03"}
    assert left.excluded_subjects == ("P02",) and not left.notes
    assert any("P02 left out (--exclude)" in p.reason for p in left.problems)
    with pytest.raises(InputError, match=r"^--exclude P9: no such participant"):
        load_dataset(ds, include_simulated=True, exclude=("P02", "P9"))
    assert main(["analyze", str(ds), "-q", "--exclude", "P9"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def _rejected(ds: Path, match: str) -> None:
    loaded = load_dataset(ds)
    bad = [p for p in loaded.problems if p.severity == "error"]
    assert len(bad) == 1 and match in bad[0].reason, loaded.problems
    assert bad[0].path == str(first_file(ds))
    assert len(loaded.sessions) == 2


def test_a_condition_not_in_the_protocol_is_refused(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "l999")

    def l999(rows):
        r = next(r for r in rows if r["condition"] == "wood/linear/L4")
        r["condition"], r["levels"] = "wood/linear/L999", "999"
        return rows

    edit_rows(first_file(ds), l999)
    _rejected(ds, "'wood/linear/L999' is not in the session's protocol")  # v1: analysed


def test_a_row_whose_levels_contradict_its_condition_is_refused(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "levels")

    def contradict(rows):
        next(r for r in rows if r["condition"] == "wood/linear/L4")["levels"] = "8"
        return rows

    edit_rows(first_file(ds), contradict)
    _rejected(ds, "contradicts the row's texture, method, levels and shift")


def test_a_row_whose_texture_contradicts_its_condition_is_refused(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "texture")

    def contradict(rows):
        rows[0]["texture"] = "leather"
        return rows

    edit_rows(first_file(ds), contradict)
    _rejected(ds, "contradicts")


def test_a_duplicated_row_renumbered_is_refused(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "dup")

    def duplicate(rows):
        copy = dict(next(r for r in rows if r["status"] == "completed"))
        copy["trial"] = "500"
        return [*rows, copy]

    edit_rows(first_file(ds), duplicate)
    _rejected(ds, "trial 500")  # v1: analysed as one more rating


def test_a_deeply_nested_metadata_file_is_a_warning(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "nested")
    Storage(ds).paths("alpha", "P01", 1).meta.write_text("[" * 100_000)
    loaded = load_dataset(ds)  # v1: RecursionError
    assert any("nested too deeply" in p.reason for p in loaded.problems)
    assert len(loaded.sessions) == 3


def test_a_data_file_that_is_a_link_is_refused(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "link")
    f = first_file(ds)
    real = tmp_path / "elsewhere.csv"
    f.rename(real)
    f.symlink_to(real)  # analysis.trialfiles reads with O_NOFOLLOW
    _rejected(ds, "symbolic link")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda f, tmp: os.mkfifo(f), "not a regular file"),
        (lambda f, tmp: f.symlink_to(tmp / "nowhere.csv"), "symbolic link"),
        (lambda f, tmp: f.symlink_to("/dev/zero"), "symbolic link"),
        (lambda f, tmp: f.mkdir(), "is a directory"),
    ],
    ids=["fifo", "dangling-link", "link-to-a-device", "folder"],
)
def test_a_data_file_that_cannot_be_read_is_reported_never_dropped(
    tmp_path, dataset, capsys, make, match
):
    """Each is a participant's session in the dataset's listing: it is left out with its
    name and reason (fatal under --strict), never silently (issue 10's rule)."""
    ds = copy_dataset(dataset, tmp_path / "odd")
    f = first_file(ds)
    f.unlink()
    make(f, tmp_path)
    _rejected(ds, match)
    assert main(["analyze", str(ds), "-q", "--strict"]) == 2
    err = capsys.readouterr().err
    assert f.name in err and match in err and "Traceback" not in err


def test_the_flagged_row_is_the_one_explained(tmp_path, dataset):
    ds = copy_dataset(dataset, tmp_path / "late")
    picked = {}

    def contradict(rows):
        r = [r for r in rows if r["condition"] == "wood/linear/L4"][-1]  # the last such row
        r["levels"] = "8"
        picked["trial"] = r["trial"]
        return rows

    edit_rows(first_file(ds), contradict)
    _rejected(ds, f"trial {picked['trial']}: condition 'wood/linear/L4' contradicts")


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [("--alpha", "2", "between 0 and 1"), ("--margin", "inf", "scale points in (0, 3]")],
)
def test_a_bad_setting_names_its_flag(dataset, capsys, flag, value, says):
    assert main(["analyze", str(dataset), "-q", flag, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"vibrotex: error: {flag}: ") and says in err[0]
