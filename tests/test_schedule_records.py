"""Trial records (experiment.session.records): the CSV encoding fixed in docs/CONTRACTS.md."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiment import schemas
from experiment.errors import InputError
from experiment.session.records import (
    PLANNED_COLUMNS,
    RESPONSE_FIELDS,
    TRIAL_COLUMNS,
    TRIAL_FORMAT_VERSION,
    V1_COLUMNS,
    V2_COLUMNS,
    format_row,
    format_version,
    parse_row,
    planned_errors,
    record_errors,
    upgrade_v1_rows,
    upgrade_v2_rows,
)

REPO = Path(__file__).resolve().parents[1]


def test_columns_match_the_contract_document():
    text = (REPO / "docs" / "CONTRACTS.md").read_text()
    block = text.split("One CSV row per presentation of a trial, in this column order:", 1)[
        1
    ].split("\n- ", 1)[0]
    names = tuple(n.strip() for n in block.replace("`", "").replace("\n", " ").split(","))
    assert names == TRIAL_COLUMNS
    schema = schemas.load_schema("trial")
    assert set(schema["required"]) == set(TRIAL_COLUMNS) == set(schema["properties"])
    assert PLANNED_COLUMNS + RESPONSE_FIELDS != TRIAL_COLUMNS  # order is the CSV order
    assert set(PLANNED_COLUMNS) | set(RESPONSE_FIELDS) == set(TRIAL_COLUMNS)


ids = st.from_regex(r"[0-9a-f]{16}", fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@st.composite
def records(draw):
    method = draw(
        st.sampled_from(["none", "linear", "log", "threshold", "threshold+linear", "threshold+log"])
    )
    tex = draw(st.sampled_from(["wood", "leather"]))
    levels = draw(st.integers(2, 64)) if method not in ("none", "threshold") else None
    shift = float(draw(st.integers(-10, 20))) if method.startswith("threshold") else None
    if method == "none":
        cond = f"{tex}/none"
    elif shift is None:
        cond = f"{tex}/{method}/L{levels}"
    elif levels is None:
        cond = f"{tex}/{method}/b{int(shift)}"
    else:
        cond = f"{tex}/{method}/b{int(shift)}-L{levels}"
    skipped = draw(st.booleans())
    counted = draw(st.booleans())  # False: plays and undos not recorded (read from format 2)
    plays = draw(st.integers(0 if skipped else 1, 9)) if counted else None
    undos = draw(st.integers(0, 9)) if counted else None
    speed = st.one_of(st.none(), st.floats(0, 2000, allow_nan=False))
    speeds = (draw(speed), draw(speed)) if counted else (None, None)
    return {
        "study": "s",
        "subject": draw(st.from_regex(r"P[0-9]{1,3}", fullmatch=True)),
        "session": draw(st.integers(1, 9)),
        "trial": draw(st.integers(1, 999)),
        "attempt": draw(st.integers(1, 9)),
        "block": draw(st.integers(0, 9)),
        "texture": tex,
        "method": method,
        "levels": levels,
        "shift_db": shift,
        "data_size_ratio": 1.0 if method == "none" else draw(st.floats(0, 1)),
        "pair_order": draw(st.sampled_from(["reference_first", "compressed_first"])),
        "is_control": method == "none",
        "is_practice": draw(st.booleans()),
        "rating": None if skipped else draw(st.integers(0, 3)),
        "rating_label": None if skipped else draw(st.sampled_from(["same", "different, ok"])),
        "rt_s": None if skipped else draw(st.floats(0, 100)),
        "onset_utc": "2026-12-13T16:00:00.123456+00:00",
        "status": draw(st.sampled_from(["skipped", "timeout", "fault", "aborted"]))
        if skipped
        else "completed",
        "responder": draw(st.sampled_from(["keyboard", "simulated", "scripted"])),
        "condition": cond,
        "repetition": draw(st.integers(1, 9)),
        "stimulus_a": draw(ids),
        "stimulus_b": draw(ids),
        "quantizer": "paper" if method.endswith("linear") else None,
        "plays": plays,
        "undos": undos,
        "speed_a_mm_s": speeds[0],
        "speed_b_mm_s": speeds[1],
    }


@settings(max_examples=150, deadline=None)
@given(records())
def test_csv_round_trip_is_exact(rec):
    assert record_errors(rec) == []
    row = format_row(rec)
    assert tuple(row) == TRIAL_COLUMNS
    assert all(isinstance(v, str) for v in row.values())
    # through a real CSV file
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=TRIAL_COLUMNS)
    w.writeheader()
    w.writerow(row)
    back = list(csv.DictReader(io.StringIO(buf.getvalue())))[0]
    assert parse_row(back) == rec


@settings(max_examples=100, deadline=None)
@given(records())
def test_a_row_of_an_earlier_format_reads_with_plays_and_undos_unknown(rec):
    row = format_row(rec)
    v2 = {c: row[c] for c in V2_COLUMNS}
    assert format_version(list(v2)) == 2
    (up,) = upgrade_v2_rows([v2])
    unknown = dict.fromkeys(("plays", "undos", "speed_a_mm_s", "speed_b_mm_s"))
    assert parse_row(up) == {**rec, **unknown}  # unknown, never 0
    v1 = {c: row[c] for c in V1_COLUMNS}
    assert format_version(list(v1)) == 1
    (up1,) = upgrade_v2_rows(upgrade_v1_rows([v1], rec["responder"]))
    assert parse_row(up1) == {**rec, "attempt": 1, **unknown}


def test_format_versions_of_headers():
    added = ("plays", "undos", "speed_a_mm_s", "speed_b_mm_s")
    assert TRIAL_FORMAT_VERSION == 3 and TRIAL_COLUMNS[-4:] == added
    assert V2_COLUMNS == TRIAL_COLUMNS[:-4]
    assert format_version(TRIAL_COLUMNS) == 3
    assert format_version(V2_COLUMNS) == 2 and format_version((*V2_COLUMNS, "extra")) == 2
    assert format_version(V1_COLUMNS) == 1
    assert format_version((*V2_COLUMNS, "plays")) is None  # half of format 3
    assert format_version((*V1_COLUMNS, "undos")) is None
    assert format_version((*V2_COLUMNS, "speed_a_mm_s", "speed_b_mm_s")) is None
    assert format_version((*V1_COLUMNS, "attempt")) is None
    assert format_version(V2_COLUMNS[1:]) is None


def test_encoding_rules():
    rec = {c: None for c in TRIAL_COLUMNS}
    rec.update(is_control=True, is_practice=False, levels=14, shift_db=4.0)
    row = format_row(rec)
    assert row["is_control"] == "true" and row["is_practice"] == "false"
    assert row["rating"] == "" and row["quantizer"] == ""
    assert row["levels"] == "14" and row["shift_db"] == "4.0"
    assert format_row({"trial": 3})["study"] == ""  # missing -> empty string


def _good_row() -> dict[str, str]:
    return {
        "study": "s",
        "subject": "P1",
        "session": "1",
        "trial": "1",
        "attempt": "1",
        "block": "1",
        "texture": "wood",
        "method": "linear",
        "levels": "14",
        "shift_db": "",
        "data_size_ratio": "0.238",
        "pair_order": "reference_first",
        "is_control": "false",
        "is_practice": "false",
        "rating": "2",
        "rating_label": "probably different",
        "rt_s": "1.5",
        "onset_utc": "2026-12-13T16:00:00+00:00",
        "status": "completed",
        "responder": "keyboard",
        "condition": "wood/linear/L14",
        "repetition": "1",
        "stimulus_a": "0" * 16,
        "stimulus_b": "1" * 16,
        "quantizer": "paper",
        "plays": "1",
        "undos": "0",
        "speed_a_mm_s": "48.5",
        "speed_b_mm_s": "",
    }


def test_parse_good_row_types():
    rec = parse_row(_good_row())
    assert rec["levels"] == 14 and rec["shift_db"] is None and rec["rating"] == 2
    assert rec["is_control"] is False and rec["rt_s"] == 1.5
    assert rec["speed_a_mm_s"] == 48.5 and rec["speed_b_mm_s"] is None


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("is_control", "True", "expected true or false"),
        ("rating", "4", "rating: 4 is greater than the maximum of 3"),
        ("rating", "two", "expected an integer"),
        ("rt_s", "nan", "expected a finite number"),
        ("method", "lin", "method: 'lin' is not one of"),
        ("pair_order", "a_first", "pair_order"),
        ("data_size_ratio", "1.5", "data_size_ratio"),
        ("stimulus_a", "xyz", "stimulus_a"),
        ("condition", "wood linear", "condition"),
        ("plays", "0", "plays: 0 is less than the minimum of 1"),
        ("plays", "-1", "plays: -1 is less than the minimum of 0"),
        ("undos", "-1", "undos: -1 is less than the minimum of 0"),
        ("undos", "1.5", "expected an integer"),
        ("speed_a_mm_s", "-0.5", "speed_a_mm_s: -0.5 is less than the minimum of 0"),
        ("speed_b_mm_s", "fast", "expected a number"),
        ("speed_b_mm_s", "inf", "expected a finite number"),
    ],
)
def test_parse_bad_values_name_the_column(column, value, message):
    row = _good_row()
    row[column] = value
    with pytest.raises(InputError, match=re.escape(message)) as exc:
        parse_row(row, where="data.csv:7")
    assert str(exc.value).startswith("data.csv:7: ")


def test_parse_missing_column_and_unknown_field():
    row = _good_row()
    del row["quantizer"]
    with pytest.raises(InputError, match="missing column"):
        parse_row(row)
    with pytest.raises(InputError, match="unknown trial record field"):
        format_row({"nope": 1})


def test_planned_trial_has_no_response_fields():
    rec = parse_row(_good_row())
    planned = {k: rec[k] for k in PLANNED_COLUMNS}
    assert planned_errors(planned) == []
    assert any("response field" in p for p in planned_errors(rec))
