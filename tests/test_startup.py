"""Start-up (issue 14 item 3): light commands import no heavy module, and the quick schema
check that spares them :mod:`jsonschema` never accepts what jsonschema rejects."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiment import schemas
from experiment.protocol.yamlload import load_yaml
from experiment.resources import shipped_protocols

HEAVY = ("pandas", "statsmodels", "matplotlib", "jsonschema", "scipy")

_PROBE = """
import json, sys
from experiment.cli import main
try:
    rc = main(sys.argv[1:])
except SystemExit as exc:
    rc = exc.code
mods = sorted({{m.split(".")[0] for m in sys.modules}} & {heavy!r})
print("MODULES " + json.dumps([mods, rc]), file=sys.stderr)
"""


def _imported(*argv: str) -> tuple[list[str], int]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE.format(heavy=set(HEAVY)), *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("MODULES ")][-1]
    mods, rc = json.loads(line.removeprefix("MODULES "))
    return mods, int(rc)


@pytest.mark.parametrize(
    "argv",
    [
        ("--help",),
        ("protocol", "--help"),
        ("protocol", "validate", "okamoto2013-wood"),
        ("protocol", "validate", "demo"),
        ("protocol", "validate", "thresholds"),
    ],
)
def test_light_commands_import_no_heavy_module(argv):
    args = list(argv)
    if args[:2] == ["protocol", "validate"]:
        args[2] = str(shipped_protocols()[args[2]])
    mods, rc = _imported(*args)
    assert rc == 0
    assert mods == []


def test_version_is_read_when_asked(capsys):
    import experiment
    from experiment.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"vibrotex {experiment.__version__}"


def test_invalid_protocol_still_gets_jsonschema_messages(tmp_path):
    src = shipped_protocols()["demo"].read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(src + "\nnot_a_key: 1\n")
    mods, rc = _imported("protocol", "validate", str(bad))
    assert rc != 0 and "jsonschema" in mods


# -- the quick check is sound: True only for documents jsonschema accepts -------------------
def _json_values():
    leaf = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-5, 100),
        st.floats(-10, 1e4, allow_nan=False),
        st.sampled_from(["", "x", "linear", "log", "wood", "paper", "2", "none", "threshold"]),
    )
    return st.recursive(
        leaf,
        lambda kids: st.one_of(
            st.lists(kids, max_size=3), st.dictionaries(st.sampled_from(["a", "b"]), kids)
        ),
        max_leaves=6,
    )


def _leaves(doc, path=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _leaves(v, (*path, i))
    yield path


def _set(doc, path, value):
    if not path:
        return value
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return doc


_DOCS = {name: load_yaml(p).data for name, p in shipped_protocols().items()}


def _schema_of(doc) -> str:
    return "threshold_protocol" if doc.get("task") == "threshold" else "protocol"


def test_shipped_protocols_take_the_quick_path():
    for name, doc in _DOCS.items():
        assert schemas.is_valid(doc, _schema_of(doc)), name


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_quick_check_never_accepts_an_invalid_protocol(data):
    name = data.draw(st.sampled_from(sorted(_DOCS)))
    schema = _schema_of(_DOCS[name])
    doc = copy.deepcopy(_DOCS[name])
    for _ in range(data.draw(st.integers(1, 3))):
        paths = list(_leaves(doc))
        path = data.draw(st.sampled_from(paths))
        action = data.draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and path:
            parent = doc
            for p in path[:-1]:
                parent = parent[p]
            del parent[path[-1]]
        elif action == "add":
            parent = doc
            for p in path:
                parent = parent[p]
            if isinstance(parent, dict):
                parent[data.draw(st.sampled_from(["extra", "name", "levels"]))] = data.draw(
                    _json_values()
                )
        else:
            doc = _set(doc, path, data.draw(_json_values()))
    ref = not list(schemas.validator(schema).iter_errors(doc))
    if schemas.is_valid(doc, schema):
        assert ref
    assert (schemas.errors(doc, schema) == []) == ref


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(
        ["trial", "session", "dataset_description", "threshold_curve", "threshold_trial"]
    ),
    st.data(),
)
def test_quick_check_sound_on_other_schemas(name, data):
    schema = schemas.load_schema(name)
    props = sorted(schema.get("properties", {}))
    doc = data.draw(
        st.one_of(
            _json_values(),
            st.dictionaries(st.sampled_from(props or ["a"]), _json_values(), max_size=8),
        )
    )
    if schemas.is_valid(doc, name):
        assert not list(schemas.validator(name).iter_errors(json.loads(json.dumps(doc))))
