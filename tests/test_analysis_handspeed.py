"""The analysis and the hand speeds of trial format 3 (``speed_a_mm_s``, ``speed_b_mm_s``): a
note for each participant whose median speed over the analysed trials lies outside the
protocol's velocity range, the medians in ``provenance.hand_speed_mm_s``, nulls for formats 1
and 2, and no statistic changed (:mod:`analysis.handspeed`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_session_trial_events import DESIGN, _to_v2

from analysis.handspeed import median_speeds, velocity_range
from analysis.load import load_dataset
from analysis.provenance import provenance
from analysis.summary import summarize
from analysis.synthetic import planted_records, write_dataset

#: Each participant's hand: the speeds of A and B in their analysed trials (None: unknown).
HANDS = {"P01": (45.0, 55.0), "P02": (140.0, 160.0), "P03": (20.0, None), "P04": (None, None)}


def _dataset(root: Path, display: dict | None, *, speeds: bool = True) -> Path:
    recs = planted_records(DESIGN, participants=4, repetitions=2, seed=5)
    for subject, (a, b) in HANDS.items():
        for r in recs[subject]:
            if not speeds:
                continue
            if r["is_practice"]:  # not analysed: must not count
                r["speed_a_mm_s"], r["speed_b_mm_s"] = 999.0, 999.0
            else:
                r["speed_a_mm_s"], r["speed_b_mm_s"] = a, b
    write_dataset(root, recs, responder="keyboard")
    if display is not None:
        for meta in (root / "data").glob("*_session.json"):
            doc = json.loads(meta.read_text())
            doc["protocol"]["data"] = {"display": display}
            meta.write_text(json.dumps(doc))
    return root


def test_velocity_range_is_the_protocols_or_a_factor_of_two_around_its_velocity():
    def meta(display):
        return {"protocol": {"data": {"display": display}}}

    assert velocity_range(meta({"velocity_mm_s": 50.0, "velocity_range_mm_s": None})) == (
        25.0,
        100.0,
    )
    assert velocity_range(meta({"velocity_mm_s": 50, "velocity_range_mm_s": [30, 80]})) == (
        30.0,
        80.0,
    )
    assert velocity_range(meta({"velocity_mm_s": "fast"})) is None
    assert velocity_range({"protocol": {"file": "x"}}) is None and velocity_range({}) is None


def test_a_participant_outside_the_velocity_range_gets_a_note(tmp_path):
    ds = load_dataset(_dataset(tmp_path / "d", {"velocity_mm_s": 50.0}))
    medians = provenance(ds)["hand_speed_mm_s"]
    # P03: only A recorded, 20 mm/s; P04: nothing recorded; practice (999) never counts
    assert medians == {"P01": 50.0, "P02": 150.0, "P03": 20.0, "P04": None}
    notes = [n for n in ds.notes if "hand speed" in n]
    assert len(notes) == 2
    assert notes[0].startswith("P02: median hand speed 150.0 mm/s (over ")
    assert "outside the protocol's velocity range 25-100 mm/s" in notes[0]
    assert notes[1].startswith("P03: median hand speed 20.0 mm/s")
    assert all(n.endswith("analysed like the others") for n in notes)


def test_the_protocols_own_velocity_range_is_used_when_set(tmp_path):
    display = {"velocity_mm_s": 50.0, "velocity_range_mm_s": [100.0, 200.0]}
    ds = load_dataset(_dataset(tmp_path / "d", display))
    notes = [n for n in ds.notes if "hand speed" in n]
    assert [n.split(":")[0] for n in notes] == ["P01", "P03"]
    assert "100-200 mm/s" in notes[0]


def test_speeds_change_no_statistic(tmp_path):
    with_speeds = load_dataset(_dataset(tmp_path / "a", {"velocity_mm_s": 50.0}))
    without = load_dataset(_dataset(tmp_path / "b", {"velocity_mm_s": 50.0}, speeds=False))
    assert with_speeds.trials.equals(without.trials)
    assert summarize(with_speeds).rows() == summarize(without).rows()
    assert set(provenance(without)["hand_speed_mm_s"].values()) == {None}
    assert not any("hand speed" in n for n in without.notes)


@pytest.mark.parametrize("version", [2, 1])
def test_earlier_formats_have_no_speeds(tmp_path, version):
    root = _dataset(tmp_path / "d", {"velocity_mm_s": 50.0})
    for data in (root / "data").glob("*_data.csv"):
        _to_v2(data)
        if version == 1:
            import csv
            import io

            from experiment.session.records import V1_COLUMNS

            rows = list(csv.DictReader(io.StringIO(data.read_text())))
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=V1_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(r for r in rows if r["attempt"] == "1")
            data.write_text(buf.getvalue())
    ds = load_dataset(root)
    assert {s.format_version for s in ds.sessions} == {version}
    assert [s.hand_speeds for s in ds.sessions] == [()] * 4
    assert median_speeds(ds.sessions) == dict.fromkeys(HANDS)
    assert not any("hand speed" in n for n in ds.notes)
