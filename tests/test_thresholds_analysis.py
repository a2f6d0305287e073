"""``vibrotex thresholds``: fits, the curve file, the plot, bad input; closing the loop.

- the interval of the median against its closed-form coverage;
- a dataset of short simulated sessions (QUEST+ and a staircase): the fits against a second
  computation (the live estimate on disk; a direct fit of the rows), the curve file against its
  schema and the codec's loader, its provenance, ``--participant``, ``--json``, ``--plot``;
- bad files are named and left out; unusable input is one line and exit 2;
- rating sessions record their curves' digests, the simulated rater uses ``--observer-curve``,
  ``vibrotex analyze`` leaves threshold sessions out, and the preview's truncation counts agree
  with the encoder.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from analysis.thresholds import fit_dataset, load_threshold_sessions, median_interval
from experiment import schemas
from experiment.cli import main
from experiment.codec.threshold import curve_sha256, load_curve, parse_curve
from experiment.protocol.model import load_protocol
from experiment.psychophysics.fit import fit_threshold
from experiment.session.orchestrate import RunOptions, run_protocol

REPO = Path(__file__).resolve().parents[1]

PROTO = """\
format: vibrotex-protocol/1
task: threshold
study: {name: thr-fit}
stimulus: {frequencies_hz: [100, 250], duration_s: 0.1, ramp_s: 0.02}
procedure:
  method: METHOD
  trials_per_frequency: 25
  practice_trials: 1
presentation: {isi_s: 0.05, iti_s: 0.0}
randomisation: {seed: 5}
"""


def _session(proto: Path, data: Path, pid: str, **kw) -> None:
    opts = RunOptions(
        protocol=str(proto),
        participant=pid,
        responses="simulated",
        data_dir=str(data),
        time_scale=0.005,
        device_check=False,
        verbose=False,
        **kw,
    )
    assert run_protocol(opts).status == "completed"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("thr")
    out = {}
    for method in ("questplus", "staircase"):
        p = root / f"{method}.yaml"
        p.write_text(PROTO.replace("METHOD", method))
        data = root / f"data-{method}"
        for pid in ("A1", "A2", "A3"):
            _session(p, data, pid)
        out[method] = data
    return out


# --------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("n, k", [(6, 1), (8, 1), (9, 2), (10, 2), (20, 6)])
def test_median_interval_coverage_in_closed_form(n: int, k: int) -> None:
    from math import comb

    x = np.arange(n, dtype=float)[::-1] * 1.5
    lo, hi, cov = median_interval(x)
    want = 1 - 2 * sum(comb(n, j) for j in range(k)) / 2**n
    assert cov == pytest.approx(want) and cov >= 0.95
    assert (lo, hi) == (sorted(x)[k - 1], sorted(x)[n - k])
    if k + 1 <= n // 2:  # one step narrower would cover less than 95 %
        assert 1 - 2 * sum(comb(n, j) for j in range(k + 1)) / 2**n < 0.95


def test_median_interval_of_few_values_states_its_coverage() -> None:
    lo, hi, cov = median_interval([3.0, 1.0, 2.0])
    assert (lo, hi) == (1.0, 3.0) and cov == pytest.approx(0.75)


# --------------------------------------------------------------------------- fits


def test_questplus_fit_is_the_posterior_the_session_saw(dataset) -> None:
    res = fit_dataset(dataset["questplus"])
    assert res.participants == ("A1", "A2", "A3") and res.simulated
    rows = []
    for f in sorted((dataset["questplus"] / "data").glob("*_data.csv")):
        import csv

        rows += list(csv.DictReader(f.open()))
    for fit in res.fits:
        mine = [
            r
            for r in rows
            if r["subject"] == fit.subject
            and float(r["frequency_hz"]) == fit.frequency_hz
            and r["is_practice"] == "false"
            and r["status"] == "completed"
        ]
        assert fit.n_trials == len(mine) == 25
        assert fit.threshold_db == pytest.approx(float(mine[-1]["estimate_db"]), abs=1e-9)
        assert fit.ci_low_db < fit.threshold_db < fit.ci_high_db
        assert fit.estimator == "posterior mean"


def test_staircase_fit_is_the_ml_fit_of_the_rows(dataset) -> None:
    res = fit_dataset(dataset["staircase"], participant="A2")
    assert res.participants == ("A2",)
    import csv

    (f,) = (dataset["staircase"] / "data").glob("*subject-A2_*_data.csv")
    rows = [r for r in csv.DictReader(f.open()) if r["is_practice"] == "false"]
    for fit in res.fits:
        mine = [r for r in rows if float(r["frequency_hz"]) == fit.frequency_hz]
        direct = fit_threshold(
            [float(r["level_db"]) for r in mine],
            [1.0 if r["correct"] == "true" else 0.0 for r in mine],
            guess=0.5,
            lapse=0.02,
        )
        assert fit.threshold_db == pytest.approx(direct.threshold_db)
        assert fit.estimator == "maximum likelihood"
    # one participant: the curve is theirs, with their intervals
    assert [p.threshold_db for p in res.points] == [t.threshold_db for t in res.fits]


def test_curve_file_loads_validates_and_states_its_provenance(dataset, tmp_path, capsys) -> None:
    out, png = tmp_path / "curve.csv", tmp_path / "curve.png"
    rc = main(["thresholds", str(dataset["questplus"]), "-o", str(out), "--plot", str(png)])
    assert rc == 0 and png.stat().st_size > 10_000
    # the figure says where it came from (v1: only matplotlib's own "Software")
    from PIL import Image

    info = Image.open(png).info
    assert info["Source"] == str(dataset["questplus"]) and info["Title"].startswith("vibrotex")
    assert info["Software"].startswith("vibrotex ") and info["Creation Time"].endswith("Z")
    prov = fit_dataset(dataset["questplus"]).provenance
    assert prov and set(prov) <= set(info)  # the curve file's provenance lines
    assert all(info[k] == str(v) for k, v in prov.items() if k != "date")  # (date: when fitted)
    said = capsys.readouterr()
    assert "group" in said.out
    # the curve stops at 250 Hz, below the codec's 1 kHz band edge: said, and in the file
    assert "note: the curve ends at 250 Hz, below the codec's band edge of 1000 Hz" in said.err
    text = out.read_text()
    assert "# range: measured 100-250 Hz; the codec holds the end thresholds beyond it" in text
    curve = load_curve(out)  # what the codec reads
    assert list(curve.frequency_hz) == [100.0, 250.0]
    # the group value is the median of the participants' fits
    res = fit_dataset(dataset["questplus"])
    for f, t in zip(curve.frequency_hz, curve.threshold_db, strict=True):
        fits = [x.threshold_db for x in res.fits if x.frequency_hz == f]
        assert t == pytest.approx(float(np.median(fits)), abs=1e-3)
    doc = {"source": curve.source, "points": [], "comments": []}
    assert schemas.errors(doc | {"points": curve.as_dict()["points"]}, "threshold_curve") == []
    parsed_text = text.splitlines()
    for key in ("dataset", "participants", "procedure", "date", "contactor"):
        assert any(line.startswith(f"# {key}: ") for line in parsed_text), key
    assert "SIMULATED" in text and "frequency_hz,threshold_db_re_1um,ci_low_db,ci_high_db,n" in text
    parse_curve(text)  # and through the parser with its schema, provenance included
    rc = main(["thresholds", str(dataset["questplus"]), "-o", str(out), "--json", "-q"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc["format"] == "vibrotex-thresholds/1" and len(doc["fits"]) == 6
    assert doc["curve"][0]["n"] == 3 and doc["curve"][0]["coverage"] == pytest.approx(0.75)
    # and the codec truncates under it
    vtc = tmp_path / "wood.vtc"
    rc = main(["compress", "synthetic:wood", "-o", str(vtc), "--shift", "0", "--curve", str(out)])
    assert rc == 0 and vtc.stat().st_size > 0
    err = capsys.readouterr().err  # and says where the curve is held beyond its end
    assert "note: the curve" in err and "ends at 250 Hz but the band reaches 1000 Hz" in err


def test_curve_coverage_note_names_the_band_above_the_curve(tmp_path) -> None:
    """The note appears exactly when a curve-using method's band (its top component at the
    fastest velocity) lies above the curve's last knot."""
    from experiment.codec.pipeline import CodecParams
    from experiment.codec.scene import curve_coverage_note
    from experiment.codec.textures import synthetic

    lab = tmp_path / "lab.csv"
    lab.write_text("# source: test\nfrequency_hz,threshold_db_re_1um\n20,-2\n250,-20\n500,-11\n")
    tex = synthetic("wood")

    def note(**kw):
        return curve_coverage_note(tex, CodecParams(**({"curve": str(lab)} | kw)))

    assert "ends at 500 Hz but the band reaches 1000 Hz" in note(method="threshold", shift_db=0)
    assert "ends at 500 Hz" in note(method="perceptual", step=0.3)
    assert note(method="threshold", shift_db=0, skin_limit_hz=450.0) is None
    assert note(method="linear", levels=8) is None  # no curve in use
    assert note(method="threshold", shift_db=0, curve="fingertip-default") is None  # to 5 kHz
    # every component kept (the paper's comparison): the display renders up to refresh / 2
    assert "band reaches 1500 Hz" in note(method="threshold", shift_db=0, skin_limit_hz=None)
    assert (
        note(method="threshold", shift_db=0, skin_limit_hz=None, curve="fingertip-default") is None
    )
    # with a velocity range the band's top is felt at the fastest velocity
    ranged = note(method="threshold", shift_db=0, skin_limit_hz=450.0, velocity_range_mm_s=(40, 60))
    assert ranged is not None and "band reaches 675 Hz" in ranged


def test_bad_files_are_named_and_left_out(dataset, tmp_path, capsys) -> None:
    import shutil

    data = tmp_path / "ds"
    shutil.copytree(dataset["questplus"], data)
    (victim,) = (data / "data").glob("*subject-A3_*_data.csv")
    victim.write_text(victim.read_text().replace(",2ifc,", ",3ifc,", 1))
    rc = main(["thresholds", str(data), "-o", str(tmp_path / "c.csv")])
    err = capsys.readouterr().err
    assert rc == 0 and victim.name in err and "3ifc" in err
    assert fit_dataset(data).participants == ("A1", "A2")


@pytest.mark.parametrize(
    "args, message",
    [
        (["nowhere", "-o", "c.csv"], "no such directory"),
        (["DATA", "-o", "c.txt"], "must end in .csv"),
        (["DATA", "-o", "c.csv", "--participant", "Z9"], "no threshold session of participant"),
        (["DATA", "-o", "c.csv", "--plot", "c.pdf"], "must end in .png or .svg"),
        (["EMPTY", "-o", "c.csv"], "no usable threshold session"),
    ],
)
def test_unusable_input_is_one_line_exit_2(dataset, tmp_path, capsys, args, message) -> None:
    (tmp_path / "empty" / "data").mkdir(parents=True)
    subst = {"DATA": str(dataset["staircase"]), "EMPTY": str(tmp_path / "empty")}
    args = [subst.get(a, a) for a in args]
    args = [str(tmp_path / a) if a.startswith("c.") else a for a in args]
    assert main(["thresholds", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "c.csv").exists()


# --------------------------------------------------------------------------- the loop


@pytest.mark.slow
def test_rating_session_records_its_curves_and_the_rater_uses_the_observer_curve(tmp_path):
    demo = REPO / "protocols" / "demo.yaml"
    mine = tmp_path / "mine.csv"
    mine.write_text(
        "# source: a test curve, 10 dB above the default\n"
        "frequency_hz,threshold_db_re_1um\n10,21.73\n250,-10\n1000,2\n"
    )
    opts = RunOptions(
        protocol=str(demo),
        participant="R1",
        responses="simulated",
        data_dir=str(tmp_path / "ds"),
        time_scale=0.02,
        device_check=False,
        verbose=False,
        observer_curve=str(mine),
        cache_dir=str(tmp_path / "cache"),
    )
    assert run_protocol(opts).status == "completed"
    (meta_path,) = (tmp_path / "ds" / "data").glob("*_session.json")
    meta = json.loads(meta_path.read_text())
    assert schemas.errors(meta, "session") == []
    obs = [c for c in meta["curves"] if c["role"] == "observer"]
    assert obs == [
        {
            "role": "observer",
            "name": str(mine),
            "sha256": curve_sha256(mine),
            "source": obs[0]["source"],
        }
    ]
    assert meta["responses"]["observer"]["params"]["curve"] == str(mine)
    proto = load_protocol(demo)
    codec_curves = {c.codec["curve"] for c in proto.conditions if c.method.startswith("threshold")}
    assert {c["name"] for c in meta["curves"] if c["role"] == "codec"} == codec_curves
    # a threshold session in the same dataset is left out of the rating analysis, by name
    p = tmp_path / "thr.yaml"
    p.write_text(PROTO.replace("METHOD", "questplus").replace("25", "5"))
    _session(p, tmp_path / "ds", "R1")
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "experiment.cli", "analyze", str(tmp_path / "ds")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "threshold-task session, not a rating session: left out" in proc.stderr
    assert "1 bad file(s) left out" not in proc.stderr  # a warning, not a bad file
    # and the count says which kind it counts (the wheel audit: "0 file(s) left out" under
    # the warning that a file was left out read as a contradiction)
    assert "; 0 bad file(s) left out" in proc.stderr


def test_preview_counts_the_components_the_encoder_keeps(capsys) -> None:
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.session.truncation import truncation_table

    proto = load_protocol(REPO / "protocols" / "okamoto2013-wood.yaml")
    rows = truncation_table(proto)
    assert [r["shift_db"] for r in rows] == [0, 2, 4, 6, 8, 10]
    tex = proto.load_texture("wood")
    for r in rows:
        cond = next(
            c for c in proto.conditions if c.method == "threshold" and c.shift_db == r["shift_db"]
        )
        spec = encode(tex, CodecParams(**cond.codec)).spectrum
        assert r["kept"] == int(np.count_nonzero(spec[1:])) and r["in_band"] == spec.size - 1
    kept = [r["kept"] for r in rows]
    assert kept == sorted(kept, reverse=True) and not math.isnan(kept[0])
    assert (
        main(["protocol", "preview", "okamoto2013-wood", "--participant", "P1", "--no-prepare"])
        == 0
    )
    out = capsys.readouterr().out
    assert "threshold truncation" in out and f"b0=0: {kept[0]}/{rows[0]['in_band']}" in out


def test_preview_notes_a_curve_that_stops_below_the_band(tmp_path, capsys) -> None:
    """A lab curve measured to 500 Hz under the default 1 kHz band: the preview says where it
    is held constant (the scientific audit: 5-14 dB too low a threshold up there)."""
    (tmp_path / "lab.csv").write_text(
        "# source: test\nfrequency_hz,threshold_db_re_1um\n20,-2\n250,-20\n500,-11\n"
    )
    (tmp_path / "p.yaml").write_text(
        "format: vibrotex-protocol/1\nstudy: {name: mini}\n"
        "textures:\n  - {id: wood, synthetic: wood, seed: 1}\n"
        "codec: {curve: lab.csv}\nconditions:\n  threshold: {shift_db: [0, 4]}\n"
        "randomisation: {seed: 3}\n"
    )
    args = ["protocol", "preview", str(tmp_path / "p.yaml"), "--participant", "P1"]
    assert main([*args, "--no-prepare"]) == 0
    out = capsys.readouterr().out
    assert "note: the curve" in out and "ends at 500 Hz but the band reaches 1000 Hz" in out
    assert main([*args, "--no-prepare", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["truncation"]
    assert len(rows) == 2 and all("ends at 500 Hz" in r["note"] for r in rows)


@pytest.mark.parametrize("damage", ["data link", "metadata link", "metadata deep", "metadata fifo"])
def test_hostile_threshold_files_are_named_and_left_out(dataset, tmp_path, damage) -> None:
    """As the rating loader (issue 10): no symbolic link is followed in a data folder, no FIFO
    is read, and metadata nested deep enough to recurse out is one line, not a traceback."""
    import os
    import shutil

    data = tmp_path / "ds"
    shutil.copytree(dataset["questplus"], data)
    (victim,) = (data / "data").glob("*subject-A3_*_data.csv")
    meta = victim.with_name(victim.name.replace("_data.csv", "_session.json"))
    elsewhere = tmp_path / "elsewhere"
    if damage == "data link":
        shutil.move(victim, elsewhere)
        victim.symlink_to(elsewhere)
        why = "symbolic link"
    elif damage == "metadata link":
        shutil.move(meta, elsewhere)
        meta.symlink_to(elsewhere)
        why = "symbolic link"
    elif damage == "metadata deep":
        meta.write_text("[" * 200_000)
        why = "nested too deeply"
    else:
        meta.unlink()
        os.mkfifo(meta)
        why = "not a regular file"
    sessions, problems = load_threshold_sessions(data)
    assert sorted(s.subject for s in sessions) == ["A1", "A2"]
    (p,) = problems
    assert p.path == str(victim) and why in p.reason and "\n" not in p.reason
    if damage.startswith("metadata"):
        assert meta.name in p.reason
