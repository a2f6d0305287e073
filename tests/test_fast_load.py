"""Column-wise trial validation (issue 14 item 2) against the row-by-row definition.

The column checks are compiled from ``trial.schema.json`` (:mod:`analysis.schema_columns`);
the reference is :func:`experiment.session.records.parse_row`, which types a row and asks
jsonschema. On damaged cells the two must flag the same rows, and a whole load must give
the same frames and the same problems either way.
"""

from __future__ import annotations

import csv
import io

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import analysis.trialfiles as load_mod
from analysis import schema_columns
from analysis.load import load_dataset
from analysis.synthetic import PlantedMethod, planted_records, write_dataset
from experiment.errors import InputError
from experiment.session.records import TRIAL_COLUMNS, parse_row

DESIGN = [PlantedMethod("wood", "linear", ((16, None, 0.25, 0.0), (12, None, 0.224, 1.2)))]

#: Cell texts that probe types, bounds, enums, patterns and int()/float() corner cases.
TRICKY = [
    "",
    "0",
    "1",
    "2",
    "3",
    "4",
    "-1",
    "+2",
    " 1",
    "1_0",
    "007",
    "1.0",
    "2.5",
    "-0.0",
    "1e3",
    "nan",
    "inf",
    "true",
    "false",
    "True",
    "x",
    "completed",
    "skipped",
    "timeout",
    "none",
    "linear",
    "log",
    "paper",
    "midtread",
    "keyboard",
    "simulated",
    "reference_first",
    "wood/none",
    "wood/linear/L12",
    "a b/none",
    "0123456789abcdef",
    "0123456789ABCDEF",
    "9" * 30,
    "0.5",
    "1.5",
]


def _base_csv(tmp_path_factory) -> str:
    root = tmp_path_factory.mktemp("base")
    write_dataset(root, planted_records(DESIGN, seed=3, participants=1, repetitions=2))
    return next((root / "data").glob("*_data.csv")).read_text()


@pytest.fixture(scope="module")
def base_csv(tmp_path_factory):
    return _base_csv(tmp_path_factory)


def test_shipped_schema_compiles_to_column_checks():
    rules = schema_columns.trial_rules()
    assert rules is not None and not rules.always_invalid
    assert set(rules.columns) == set(TRIAL_COLUMNS)
    assert len(rules.conditionals) == 1


def test_unknown_keyword_does_not_compile():
    schema = {"type": "object", "properties": {"a": {"type": "integer", "multipleOf": 2}}}
    with pytest.raises(schema_columns.UnsupportedSchema):
        schema_columns.compile_rules(schema, ["a"])


def _mutate(text: str, data) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader(io.StringIO(text)))
    header, body = rows[0], rows[1:]
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(body) - 1))
        j = data.draw(st.integers(0, len(header) - 1))
        body[i][j] = data.draw(st.sampled_from(TRICKY))
    return header, body


def _row_ok(header, fields) -> bool:
    try:
        parse_row(dict(zip(header, fields, strict=True)))
    except InputError:
        return False
    return True


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_column_checks_flag_exactly_the_rows_jsonschema_rejects(base_csv, data):
    header, body = _mutate(base_csv, data)
    cols = schema_columns.parse_columns(header, body)
    flagged = schema_columns.bad_rows(schema_columns.trial_rules(), cols, len(body))
    expected = np.array([not _row_ok(header, r) for r in body])
    assert (flagged == expected).all()
    if not flagged.any():  # the typed frame equals the records typed row by row
        frame = schema_columns.frame(cols)
        ref = pd.DataFrame.from_records(
            [parse_row(dict(zip(header, r, strict=True))) for r in body],
            columns=list(TRIAL_COLUMNS),
        )
        pd.testing.assert_frame_equal(frame, ref)


def _study(tmp_path, base_csv, data) -> None:
    write_dataset(tmp_path, planted_records(DESIGN, seed=5, participants=4, repetitions=2))
    files = sorted((tmp_path / "data").glob("*_data.csv"))
    for f in data.draw(st.lists(st.sampled_from(files), max_size=3, unique=True)):
        header, body = _mutate(f.read_text(), data)
        kind = data.draw(st.sampled_from(["cells", "duplicate row", "columns reordered", "big"]))
        if kind == "duplicate row":
            body.append(list(body[data.draw(st.integers(0, len(body) - 1))]))
        elif kind == "big":  # valid by the schema (no maximum) but beyond int64
            body[data.draw(st.integers(0, len(body) - 1))][header.index("attempt")] = "9" * 30
        elif kind == "columns reordered":
            order = data.draw(st.permutations(range(len(header))))
            header = [header[k] for k in order]
            body = [[r[k] for k in order] for r in body]
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerows([header, *body])
        f.write_text(out.getvalue())


def _load(root, batch: bool, monkeypatch):
    monkeypatch.setattr(load_mod, "_BATCH", batch)
    try:
        return load_dataset(root)
    except InputError as exc:
        return str(exc)


@settings(
    max_examples=25,
    deadline=None,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],  # a load per example: no long shrink
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_load_column_wise_equals_row_by_row(tmp_path_factory, base_csv, monkeypatch, data):
    root = tmp_path_factory.mktemp("study")
    _study(root, base_csv, data)
    fast = _load(root, True, monkeypatch)
    slow = _load(root, False, monkeypatch)
    if isinstance(slow, str):
        assert fast == slow
        return
    assert not isinstance(fast, str)
    assert fast.problems == slow.problems
    assert fast.sessions == slow.sessions
    pd.testing.assert_frame_equal(fast.trials, slow.trials)
    pd.testing.assert_frame_equal(fast.conditions, slow.conditions)
