"""Issue 16, item 2: ratings exported by PsychoPy or jsPsych, read through a column map.

The exports are written here from planted records, in the shapes those programs write
(PsychoPy Builder: one CSV per participant, conditions-file columns, loop bookkeeping,
a trailing comma, non-trial rows, slider values 1.0..4.0; jsPsych: one CSV for everyone,
every value quoted, instruction rows, button index 0..3, rt in ms). Analysed through the
column map, they must give exactly what the same records give as a vibrotex dataset.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
from pathlib import Path

import pytest

from analysis.columns import column_map, parse_spec
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from experiment.cli import main
from experiment.errors import InputError

DESIGN = [
    PlantedMethod(
        "wood",
        "linear",
        (
            (16, None, 0.25, 0.0),
            (14, None, 0.238, 0.0),
            (12, None, 0.224, 0.9),
            (8, None, 0.1875, 1.5),
        ),
    ),
    PlantedMethod(
        "wood",
        "threshold",
        ((None, 0.0, 0.6, 0.0), (None, 4.0, 0.4, 1.2)),
    ),
]

PSYCHOPY_MAP = """\
# PsychoPy Builder export: the conditions file had texture, method, L, b0, size_ratio, order
columns:
  subject: participant
  session: session
  levels: L
  shift_db: b0
  data_size_ratio: size_ratio
  pair_order: order
  is_practice: practice
  rating: rating.response
values:
  rating: {"1": 0, "2": 1, "3": 2, "4": 3}
  method: {uncompressed: none}
  pair_order: {ref-first: reference_first, comp-first: compressed_first}
"""


@pytest.fixture(scope="module")
def records():
    return planted_records(DESIGN, participants=10, repetitions=4, base=0.8, seed=21)


def _json(*argv: str) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["analyze", *argv, "--format", "json", "-q"]) == 0
    return json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def reference(records, tmp_path_factory):
    root = tmp_path_factory.mktemp("psychds") / "ds"
    write_dataset(root, records)
    return _json(str(root))


def _psychopy(records, folder: Path) -> None:
    folder.mkdir(parents=True)
    head = [
        "texture",
        "method",
        "L",
        "b0",
        "size_ratio",
        "order",
        "practice",
        "trials.thisRepN",
        "trials.thisTrialN",
        "trials.thisN",
        "trials.thisIndex",
        "rating.response",
        "rating.rt",
        "participant",
        "session",
        "date",
        "expName",
        "psychopyVersion",
        "frameRate",
        "",  # PsychoPy ends every line with a comma
    ]
    for subj, recs in records.items():
        info = [subj, "001", "2026-01-01_10h00.00.000", "vibrotex", "2024.2.4", "60.0", ""]
        with open(folder / f"{subj}_vibrotex_2026-01-01_10h00.00.000.csv", "w", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(head)
            w.writerow([""] * 13 + info)  # the instructions routine: not a trial
            for i, r in enumerate(recs):
                rating = "" if r["rating"] is None else f"{r['rating'] + 1}.0"
                w.writerow(
                    [
                        r["texture"],
                        "uncompressed" if r["method"] == "none" else r["method"],
                        "" if r["levels"] is None else r["levels"],
                        "" if r["shift_db"] is None else r["shift_db"],
                        r["data_size_ratio"],
                        "ref-first" if r["pair_order"] == "reference_first" else "comp-first",
                        int(r["is_practice"]),
                        0,
                        i,
                        i,
                        i,
                        rating,
                        "" if r["rating"] is None else 1.234,
                        *info,
                    ]
                )
            w.writerow([""] * 13 + info)  # the goodbye routine


def _jspsych(records, path: Path) -> None:
    head = [
        "rt",
        "stimulus",
        "response",
        "trial_type",
        "trial_index",
        "time_elapsed",
        "internal_node_id",
        "subject_id",
        "task",
        "texture",
        "method",
        "levels",
        "shift_db",
        "data_size_ratio",
        "pair_order",
        "is_practice",
    ]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, quoting=csv.QUOTE_ALL, lineterminator="\r\n")
        w.writerow(head)
        for subj, recs in records.items():
            welcome = ["2310", "<p>Welcome</p>", "space", "html-keyboard-response", "0", "2310"]
            w.writerow([*welcome, "0.0-0.0", subj, "instructions"] + [""] * 7)
            for i, r in enumerate(recs, start=1):
                w.writerow(
                    [
                        "" if r["rating"] is None else "1480",
                        "<p>Rate the pair</p>",
                        "" if r["rating"] is None else str(r["rating"]),
                        "html-button-response",
                        str(i),
                        str(2310 + 1500 * i),
                        f"0.0-1.0-{i}.0",
                        subj,
                        "rating",
                        r["texture"],
                        r["method"],
                        "" if r["levels"] is None else str(r["levels"]),
                        "" if r["shift_db"] is None else str(r["shift_db"]),
                        repr(r["data_size_ratio"]),
                        r["pair_order"],
                        "true" if r["is_practice"] else "false",
                    ]
                )


_SAME = ("n", "mean", "mean_diff", "t", "p", "p_adjusted", "p_two_sided", "dz", "wilcoxon_p")


def _acceptable(doc: dict) -> dict:
    return {(a["texture"], a["method"], a["rule"]): a["condition"] for a in doc["acceptable"]}


def _order(doc: dict) -> list:
    return [(e["scope"], e["n"], e["mean"]) for e in doc["order_effects"]]


def _same_results(got: dict, want: dict) -> None:
    rows_g = {r["condition"]: r for r in got["rows"]}
    rows_w = {r["condition"]: r for r in want["rows"]}
    assert rows_g.keys() == rows_w.keys()
    for c, w in rows_w.items():
        for k in _SAME:
            assert rows_g[c][k] == pytest.approx(w[k], rel=1e-12, abs=1e-15), (c, k)
    assert _acceptable(got) == _acceptable(want)
    assert _order(got) == _order(want)
    assert got["provenance"]["excluded"] == {**want["provenance"]["excluded"]}


@pytest.mark.slow
def test_psychopy_export_through_a_yaml_map(records, reference, tmp_path):
    _psychopy(records, tmp_path / "data")
    (tmp_path / "map.yaml").write_text(PSYCHOPY_MAP)
    got = _json(str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"))
    _same_results(got, reference)
    warn = [p for p in got["problems"] if p["severity"] == "warning"]
    assert len(warn) == len(records) and all("2 non-trial row(s)" in p["reason"] for p in warn)
    # a table written beside the exports is skipped when the folder is analysed again
    # (v1 read it as an export: "no column 'participant'", a bad file, exit 2 with --strict)
    table = tmp_path / "data" / "results.csv"
    argv = ["analyze", str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"), "-q"]
    assert main([*argv, "--out", str(table)]) == 0
    again = _json(str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"), "--strict")
    _same_results(again, reference)
    skipped = [p for p in again["problems"] if p["path"] == str(table)]
    assert [p["reason"] for p in skipped] == ["an output of vibrotex analyze; skipped"]


@pytest.mark.slow
def test_jspsych_export_through_a_spec(records, reference, tmp_path):
    _jspsych(records, tmp_path / "experiment_data.csv")
    got = _json(
        str(tmp_path / "experiment_data.csv"), "--columns", "subject=subject_id,rating=response"
    )
    _same_results(got, reference)
    assert len(got["provenance"]["files"]) == len(records)  # one file, one session each
    # the file analysed is named (v1 recorded its path relative to itself: ".")
    assert {f["path"] for f in got["provenance"]["files"]} == {"experiment_data.csv"}
    # --exclude leaves a participant out of an export too, and the outputs say so
    less = _json(
        str(tmp_path / "experiment_data.csv"),
        "--columns",
        "subject=subject_id,rating=response",
        "--exclude",
        "P01",
    )
    assert less["provenance"]["excluded"]["participants"] == ["P01"]
    assert len(less["provenance"]["files"]) == len(records) - 1
    assert all(r["raters"] <= len(records) - 1 for r in less["rows"])


@pytest.mark.slow
def test_an_empty_cell_takes_the_documented_default(records, reference, tmp_path):
    """An export fills the data size only where it must (the threshold rows): an empty
    cell of a reference or linear/log row is 1 or log2(L)/16, as a missing column is."""
    _jspsych(records, tmp_path / "experiment_data.csv")
    with open(tmp_path / "experiment_data.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    col = rows[0].index("data_size_ratio")
    method, levels = rows[0].index("method"), rows[0].index("levels")
    blanked = 0
    for r in rows[1:]:
        if r[method] == "none" or r[method] in ("linear", "log"):
            want = 1.0 if r[method] == "none" else math.log2(int(r[levels])) / 16.0
            if float(r[col]) == want:
                r[col], blanked = "", blanked + 1
    assert blanked > 0
    with open(tmp_path / "experiment_data.csv", "w", newline="") as fh:
        csv.writer(fh, quoting=csv.QUOTE_ALL, lineterminator="\r\n").writerows(rows)
    got = _json(
        str(tmp_path / "experiment_data.csv"), "--columns", "subject=subject_id,rating=response"
    )
    _same_results(got, reference)


@pytest.mark.slow
def test_jspsych_where_filter(records, tmp_path):
    _jspsych(records, tmp_path / "d.csv")
    (tmp_path / "m.yml").write_text(
        "columns: {subject: subject_id, rating: response}\nwhere: {trial_type: html-button-response}\n"
    )
    doc = _json(str(tmp_path / "d.csv"), "--columns", str(tmp_path / "m.yml"))
    assert any("non-trial" in p["reason"] for p in doc["problems"])


@pytest.mark.slow
def test_bad_rows_leave_the_file_out_with_its_line(records, tmp_path, capsys):
    _psychopy(records, tmp_path / "data")
    bad = sorted((tmp_path / "data").glob("P03_*.csv"))[0]
    text = bad.read_text().splitlines()
    fields = next(csv.reader([text[5]]))
    fields[11] = "5.0"  # rating.response: a fifth tick, mapped to nothing
    text[5] = ",".join(fields)
    bad.write_text("\n".join(text) + "\n")
    (tmp_path / "map.yaml").write_text(PSYCHOPY_MAP)
    doc = _json(str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"))
    err = [p for p in doc["problems"] if p["severity"] == "error"]
    assert len(err) == 1 and "P03" in err[0]["path"]
    assert "line 6: rating" in err[0]["reason"] and "maximum of 3" in err[0]["reason"]
    assert len(doc["provenance"]["files"]) == len(records) - 1
    rc = main(
        [
            "analyze",
            str(tmp_path / "data"),
            "--columns",
            str(tmp_path / "map.yaml"),
            "-q",
            "--strict",
        ]
    )
    assert rc == 2 and capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("subject=participant,colour=x", "unknown field 'colour'"),
        ("subject", "expected field=column"),
        ("subject=a,subject=b", "mapped twice"),
    ],
)
def test_bad_specs_are_one_line_errors(spec, message, tmp_path, capsys):
    with pytest.raises(InputError, match=message):
        parse_spec(spec)
    (tmp_path / "x.csv").write_text("participant,rating\nP1,1\n")
    assert main(["analyze", str(tmp_path / "x.csv"), "--columns", spec]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_missing_columns_and_bad_maps(tmp_path, capsys):
    (tmp_path / "x.csv").write_text("participant,response\nP1,1\n")
    assert (
        main(
            ["analyze", str(tmp_path / "x.csv"), "--columns", "subject=participant,rating=response"]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "no column for texture, method" in err and err.count("\n") == 1
    (tmp_path / "m.yaml").write_text("columns: {subject: participant}\nextra: 1\n")
    with pytest.raises(InputError, match="unknown key"):
        column_map(str(tmp_path / "m.yaml"))
    (tmp_path / "m2.yaml").write_text("columns: [1, 2]\n")
    with pytest.raises(InputError, match="expected a mapping") as exc:
        column_map(str(tmp_path / "m2.yaml"))
    assert exc.value.path == str(tmp_path / "m2.yaml")  # the error names the map file
    (tmp_path / "m3.yaml").write_text("columns: {subject: !!python/object:os.system ls}\n")
    with pytest.raises(InputError, match="not valid YAML"):  # safe loading only
        column_map(str(tmp_path / "m3.yaml"))


def test_threshold_rows_need_their_data_size(tmp_path, capsys):
    (tmp_path / "x.csv").write_text(
        "participant,texture,method,b0,response\nP1,wood,none,,0\nP1,wood,threshold,4,2\n"
    )
    assert (
        main(
            [
                "analyze",
                str(tmp_path / "x.csv"),
                "-q",
                "--columns",
                "subject=participant,rating=response,shift_db=b0",
            ]
        )
        == 2
    )
    assert "needs data_size_ratio" in capsys.readouterr().err


def test_a_bad_value_is_quoted_only_by_its_start(records, tmp_path):
    """Issue 10's rule for every data file: a value that fails to parse is quoted by its
    first 20 characters, never echoed in full (the --columns reader quoted it whole)."""
    _psychopy(records, tmp_path / "data")
    bad = sorted((tmp_path / "data").glob("P03_*.csv"))[0]
    text = bad.read_text().splitlines()
    fields = next(csv.reader([text[5]]))
    fields[11] = "secret" * 50  # rating.response: not a number, 300 characters
    text[5] = ",".join(fields)
    bad.write_text("\n".join(text) + "\n")
    (tmp_path / "map.yaml").write_text(PSYCHOPY_MAP)
    doc = _json(str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"))
    (err,) = [p for p in doc["problems"] if p["severity"] == "error"]
    assert "expected an integer, got " + repr(("secret" * 50)[:20]) + "..." in err["reason"]
    assert "secret" * 5 not in err["reason"]


def test_a_map_with_a_key_twice_is_refused_at_its_line(tmp_path):
    """The last of two keys would win silently (another column's ratings analysed)."""
    m = tmp_path / "dup.yaml"
    m.write_text("columns:\n  subject: participant\n  rating: rating\n  rating: rating_raw\n")
    with pytest.raises(InputError, match=r"dup\.yaml:4:3: duplicate key 'rating'") as exc:
        column_map(str(m))
    assert "\n" not in exc.value.message


def test_a_map_nested_too_deeply_is_one_line(tmp_path):
    (tmp_path / "deep.yaml").write_text("[" * 50_000)
    with pytest.raises(InputError, match="not valid YAML") as exc:
        column_map(str(tmp_path / "deep.yaml"))
    assert "\n" not in exc.value.message


@pytest.mark.slow
def test_a_linked_or_fifo_export_in_the_folder_is_named_and_left_out(records, tmp_path):
    """Files inside a data folder are read as every data file is (issue 10): a symbolic link is
    not followed, a FIFO is not read (no hang); the rest of the folder is analysed."""
    import os
    import shutil

    _psychopy(records, tmp_path / "data")
    (tmp_path / "map.yaml").write_text(PSYCHOPY_MAP)
    first, second = sorted((tmp_path / "data").glob("*.csv"))[:2]
    shutil.move(first, tmp_path / "elsewhere.csv")
    first.symlink_to(tmp_path / "elsewhere.csv")
    second.unlink()
    os.mkfifo(second)
    got = _json(str(tmp_path / "data"), "--columns", str(tmp_path / "map.yaml"))
    errors = {p["path"]: p["reason"] for p in got["problems"] if p["severity"] == "error"}
    assert "symbolic link" in errors[str(first)]
    assert "not a regular file" in errors.get(str(second), ""), got["problems"]
    assert set(errors) == {str(first), str(second)}  # the other files are analysed
    assert max(r["raters"] for r in got["rows"]) == len(records) - 2


def test_a_power_protocol_nested_too_deeply_is_one_line(tmp_path):
    """The power command's plain-YAML path (no protocol loader) refuses it in one line."""
    from analysis.power_cli import _load

    (tmp_path / "deep.yaml").write_text("[" * 50_000)
    with pytest.raises(InputError, match="nested too deeply") as exc:
        _load(tmp_path / "deep.yaml", None)
    assert "\n" not in exc.value.message


def test_own_tables_are_recognised_whatever_the_length_of_their_first_line(tmp_path):
    # the review: only 4 kB were read and "tool" sorts after "command" in the line
    from analysis.columns import _own_output

    prov = {"command": ["vibrotex", "analyze", *(["--x"] * 3000)], "tool": "vibrotex analyze"}
    mine = tmp_path / "long.csv"
    mine.write_text("# provenance: " + json.dumps(prov, sort_keys=True) + "\nrow\n")
    assert len(mine.read_text().splitlines()[0]) > 4096 and _own_output(mine)
    other = tmp_path / "other.csv"
    other.write_text("# provenance: " + json.dumps({**prov, "tool": "someone else"}) + "\n")
    assert not _own_output(other)
    (tmp_path / "plain.csv").write_text("participant,response\nP01,1\n")
    assert not _own_output(tmp_path / "plain.csv")
