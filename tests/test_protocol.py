"""Protocol YAML: safe loading, validation messages, shipped protocols, template, preview."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from experiment import schemas
from experiment.cli import main
from experiment.errors import ProtocolError
from experiment.protocol.model import check_protocol, load_protocol, loads_protocol
from experiment.protocol.yamlload import MAX_BYTES, YamlError, load_yaml, loads_yaml
from experiment.session.records import PLANNED_COLUMNS, planned_errors

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / "protocols").glob("*.yaml"))
BROKEN_DIR = REPO / "tests" / "data" / "protocols" / "broken"
BROKEN = sorted(BROKEN_DIR.glob("*.yaml"))

MINIMAL = """\
format: vibrotex-protocol/1
study: {name: mini}
textures:
  - {id: wood, synthetic: wood, seed: 1}
conditions:
  linear: {levels: [4, 14]}
randomisation: {seed: 3}
"""


def _expected(path: Path) -> list[str]:
    """The file's ``# expect:`` lines; ``{dir}`` stands for the file's own folder."""
    return [
        m.group(1).replace("{dir}", str(path.resolve().parent))
        for m in re.finditer(r"(?m)^# expect: (.+)$", path.read_text())
    ]


def _run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "experiment.cli", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        env={**os.environ, **(env or {})},
    )


# --------------------------------------------------------------------------- shipped


def test_shipped_protocols_exist():
    names = {p.stem for p in SHIPPED}
    assert {"okamoto2013-wood", "okamoto2013-sandpaper", "okamoto2013-leather", "demo"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_protocol_validates(path):
    proto, problems = check_protocol(path)
    assert problems == []
    assert proto is not None and proto.n_trials() > 0


@pytest.mark.parametrize("name", ["wood", "sandpaper", "leather"])
def test_paper_protocols_follow_the_paper(name):
    proto = load_protocol(REPO / "protocols" / f"okamoto2013-{name}.yaml")
    assert proto.display["refresh_hz"] == 3000.0  # paper: 3.0 kHz
    assert proto.display["contactor_diameter_mm"] == 11.6  # paper: 11.6 mm
    assert proto.display["velocity_mm_s"] == 50.0  # paper: 50 mm/s
    assert [p["label"] for p in proto.rating_points] == [
        "same",
        "probably same",
        "probably different",
        "different",
    ]
    per_method: dict[str, int] = {}
    for c in proto.conditions:
        if not c.is_control:
            per_method[c.method] = per_method.get(c.method, 0) + 1
    assert all(5 <= n <= 7 for n in per_method.values()), per_method  # paper: 5-7 levels
    assert ("log" in per_method) == (name != "leather")  # paper: no log for leather
    if "log" in per_method:  # the paper gives no log range: the protocol states its choice
        assert proto.data["codec"]["log_range_db"] == 60
        assert all(c.codec["log_range_db"] == 60.0 for c in proto.conditions if c.method == "log")
    assert any(c.is_control for c in proto.conditions)
    text = (REPO / "protocols" / f"okamoto2013-{name}.yaml").read_text()
    assert "paper:" in text and "our choice:" in text


def test_cli_validate_shipped_exits_0():
    proc = _run_cli("protocol", "validate", *map(str, SHIPPED))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count(": ok (") == len(SHIPPED)


def test_defaults_applied_from_schema():
    proto = loads_protocol(MINIMAL)
    schema = schemas.load_schema("protocol")
    assert (
        proto.display["refresh_hz"]
        == schema["properties"]["display"]["properties"]["refresh_hz"]["default"]
    )
    assert proto.design["repetitions"] == 4
    assert proto.key_map == {"1": 0, "2": 1, "3": 2, "4": 3}
    assert proto.analysis == {
        "alpha": 0.05,
        "correction": "holm",
        "equivalence_margin": 0.5,
        "alternative": "greater",
        "rule": "paper",
    }
    assert [c.id for c in proto.conditions] == ["wood/none", "wood/linear/L4", "wood/linear/L14"]


def test_condition_codec_params_map_to_codecparams():
    from experiment.codec.pipeline import CodecParams

    proto = load_protocol(REPO / "protocols" / "okamoto2013-wood.yaml")
    for c in proto.conditions:
        params = CodecParams(**c.codec)
        assert params.method == c.method
        assert params.levels == c.levels and params.shift_db == c.shift_db
        assert CodecParams(**c.reference_codec).method == "none"


def test_log_range_reaches_the_log_conditions_only():
    """``codec.log_range_db`` goes to the log quantizer's conditions, and every other stimulus
    keeps its id (the ids hash the codec's keyword arguments)."""
    from experiment.codec.pipeline import CodecParams, encode
    from experiment.session.stimuli import stimulus_ids

    base = MINIMAL.replace(
        "  linear: {levels: [4, 14]}\n", "  linear: {levels: [4]}\n  log: {levels: [8]}\n"
    )
    plain = loads_protocol(base)
    ranged = loads_protocol(base.replace("conditions:", "codec: {log_range_db: 40}\nconditions:"))
    by_id = {c.id: c for c in ranged.conditions}
    assert by_id["wood/log/L8"].codec["log_range_db"] == 40.0
    assert "log_range_db" not in by_id["wood/linear/L4"].codec
    a, b = stimulus_ids(plain), stimulus_ids(ranged)
    assert a["wood/linear/L4"] == b["wood/linear/L4"] and a["wood/log/L8"] != b["wood/log/L8"]
    # 40 dB is what the encoder is given: fewer stored components than its default 60 dB
    tex = ranged.load_texture("wood")
    at40 = encode(tex, CodecParams(**by_id["wood/log/L8"].codec)).stats.as_dict()
    at60 = encode(tex, CodecParams(**{**by_id["wood/log/L8"].codec, "log_range_db": 60.0}))
    default = encode(tex, CodecParams(**{**by_id["wood/log/L8"].codec, "log_range_db": None}))
    assert at60.data == default.data  # the default is 60 dB
    assert at40["nonzero_components"] < at60.stats.as_dict()["nonzero_components"]
    for bad in ("0", "-3", "2000", "'60'"):
        text = base.replace("conditions:", f"codec: {{log_range_db: {bad}}}\nconditions:")
        with pytest.raises(ProtocolError, match="log_range_db"):
            loads_protocol(text)


def test_method_left_out_for_a_texture():
    text = MINIMAL.replace(
        "  - {id: wood, synthetic: wood, seed: 1}\n",
        "  - {id: wood, synthetic: wood}\n  - {id: leather, synthetic: leather}\n",
    )
    text = text.replace(
        "  linear: {levels: [4, 14]}\n",
        "  linear: {levels: [4, 14]}\n  log: {levels: [8], textures: [wood]}\n",
    )
    proto = loads_protocol(text)
    ids = {c.id for c in proto.conditions}
    assert "wood/log/L8" in ids and "leather/log/L8" not in ids
    assert "leather/linear/L14" in ids


@pytest.mark.parametrize(
    ("levels", "named"),
    [("[4, 14, 4]", "4"), ("[16, 16.0, 12]", "16"), ("[4, 14, 14.0, 4]", "4, 14")],
)
def test_a_repeated_level_is_named_however_it_is_spelt(levels, named, tmp_path):
    """JSON Schema's uniqueItems takes 16 and 16.0 for one number: the message names it
    (and 16.0, where an integer is due, is its own problem)."""
    path = tmp_path / "p.yaml"
    path.write_text(MINIMAL.replace("levels: [4, 14]", f"levels: {levels}"))
    _, problems = check_protocol(path)
    messages = [p.message for p in problems]
    assert f"conditions.linear.levels: repeated value(s) {named}" in messages
    floats = [m for m in messages if "must be an integer" in m]
    assert len(floats) == levels.count(".0")


def test_nan_and_floats_where_integers_are_due_are_refused_at_their_place(tmp_path):
    """``.nan`` passed every minimum and maximum of the schema, and ``4.0`` its integers
    (the input audit: tracebacks in preview and run, and NaN limits failing mid-session)."""
    path = tmp_path / "p.yaml"
    text = MINIMAL.replace("levels: [4, 14]", "levels: [4.0, 14]")
    text += "display: {refresh_hz: .inf, max_latency_ms: .nan}\ndesign: {repetitions: 2.0}\n"
    path.write_text(text)
    _, problems = check_protocol(path)
    assert [str(p).split(": ", 1)[1] for p in problems] == [
        "conditions.linear.levels[0]: must be an integer: write 4",
        "display.refresh_hz: must be a finite number, got inf",
        "display.max_latency_ms: must be a finite number, got nan",
        "design.repetitions: must be an integer: write 2",
    ]
    assert all(str(p).startswith(str(path) + ":") for p in problems)
    threshold = tmp_path / "t.yaml"
    shipped = (REPO / "protocols" / "thresholds.yaml").read_text()
    threshold.write_text(shipped.replace("duration_s:", "duration_s: .nan #", 1))
    _, problems = check_protocol(threshold)
    assert any("must be a finite number, got nan" in p.message for p in problems), problems


# --------------------------------------------------------------------------- broken suite


@pytest.mark.parametrize("path", BROKEN, ids=lambda p: p.stem)
def test_broken_protocol_gives_its_exact_message(path):
    expected = _expected(path)
    assert expected, f"{path.name} states no '# expect:' line"
    proto, problems = check_protocol(path)
    assert proto is None
    got = [f"{p.mark}: {p.message}" for p in problems]
    assert got == expected
    with pytest.raises(ProtocolError) as exc:
        load_protocol(path)
    assert str(exc.value).startswith(f"{path}:{expected[0]}")


def test_broken_protocols_through_the_cli_no_traceback():
    rel = [str(p.relative_to(REPO)) for p in BROKEN]
    proc = _run_cli("protocol", "validate", *rel)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    for path, name in zip(BROKEN, rel, strict=True):
        for exp in _expected(path):
            assert f"{name}:{exp}" in lines, f"{name}:{exp}"
    assert len(lines) == sum(len(_expected(p)) for p in BROKEN)


def test_preview_of_broken_protocol_is_one_line_exit_2():
    proc = _run_cli(
        "protocol", "preview", str(BROKEN_DIR / "unknown_key.yaml"), "--participant", "P1"
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "unknown key 'refresh_hs'" in proc.stderr


# --------------------------------------------------------------------------- safe YAML


def test_marks_are_one_based_for_values_and_keys():
    doc = loads_yaml("a:\n  b: [10, 20]\n", "x.yaml")
    assert str(doc.mark(("a", "b", 1))) == "2:11"  # "  b: [10, 20]": the 2 is column 11
    assert str(doc.mark(("a", "b"), key=True)) == "2:3"
    assert doc.data == {"a": {"b": [10, 20]}}


def test_file_too_large_is_refused_before_parsing(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"#" * (MAX_BYTES + 1))
    with pytest.raises(YamlError, match="larger than"):
        load_yaml(big)
    proto, problems = check_protocol(big)
    assert proto is None and "larger than" in problems[0].message


def test_not_utf8_names_the_line(tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"format: x\nstudy: {name: caf\xe9}\n")
    _, problems = check_protocol(bad)
    assert str(problems[0]) == f"{bad}:2:1: file is not valid UTF-8 text"


def test_billion_laughs_fails_fast():
    lines = ["a0: &a0 [" + ", ".join(["lol"] * 10) + "]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 12)]
    # 10**12 nodes if expanded: raising at all proves the expansion was cut short
    with pytest.raises(YamlError, match="alias expansion exceeds"):
        loads_yaml("\n".join(lines))


@pytest.mark.slow
def test_huge_document_stops_while_parsing():
    """A document over MAX_NODES is refused where the limit is crossed: the parser never
    reaches the syntax error at the end (so it stopped early, without timing anything)."""
    from experiment.protocol.yamlload import MAX_NODES

    text = "a:\n" + "- 1\n" * (MAX_NODES + 10) + "b: [unclosed\n"
    assert len(text) < MAX_BYTES
    with pytest.raises(YamlError) as exc:
        loads_yaml(text, "big.yaml")
    # root mapping, key, sequence: item k is node k + 3, on line k + 1
    assert str(exc.value) == f"big.yaml:{MAX_NODES - 1}:3: document has more than {MAX_NODES} nodes"
    with pytest.raises(YamlError, match="syntax error"):  # the tail is broken indeed
        loads_yaml("a:\n- 1\nb: [unclosed\n")


def test_small_aliases_are_fine():
    doc = loads_yaml("x: &v [1, 2]\ny: *v\n")
    assert doc.data == {"x": [1, 2], "y": [1, 2]}


def test_pyyaml_would_run_code_we_refuse():
    text = "a: !!python/object/apply:os.getcwd []\n"
    with pytest.raises(yaml.constructor.ConstructorError):
        yaml.safe_load(text)
    with pytest.raises(YamlError, match=r"^<string>:1:4: tag !!python/object/apply:os.getcwd"):
        loads_yaml(text)


def test_timestamps_stay_text():
    assert loads_yaml("d: 2013-01-01\n").data == {"d": "2013-01-01"}


def test_a_missing_protocol_names_a_close_file_beside_it(tmp_path, capsys):
    """``protocol validate mystdy`` next to ``mystudy.yaml``: the name without its suffix or
    with a typo gets a hint (the wheel audit: a bare "no such file")."""
    (tmp_path / "mystudy.yaml").write_text(MINIMAL)
    for typed in ("mystdy", "mystudy", "mystudy.yml"):
        _, problems = check_protocol(tmp_path / typed)
        want = f"no such file; did you mean {str(tmp_path / 'mystudy.yaml')!r}?"
        assert problems[0].message == want, typed
    _, problems = check_protocol(tmp_path / "unrelated-name.yaml")
    assert problems[0].message == "no such file"


def test_opening_a_display_that_is_not_there_says_so_once():
    from experiment.errors import VibrotexError
    from experiment.session.preflight import open_checked

    with pytest.raises(VibrotexError) as e:
        open_checked("socket://127.0.0.1:1")
    assert str(e.value).count("cannot open") == 1 and "socket://127.0.0.1:1" in str(e.value)


def test_missing_protocol_file_and_directory(tmp_path):
    _, problems = check_protocol(tmp_path / "nope.yaml")
    assert problems[0].message == "no such file"
    _, problems = check_protocol(tmp_path)
    assert "directory" in problems[0].message


def test_free_exploration_protocol():
    text = MINIMAL + "presentation: {mode: free, time_limit_s: 20, expected_response_s: 8}\n"
    proto = loads_protocol(text)
    assert proto.presentation["mode"] == "free"
    from experiment.session.schedule import trial_duration_s

    assert trial_duration_s(proto) == 8 + proto.presentation["iti_s"]
    capped = loads_protocol(text.replace("time_limit_s: 20", "time_limit_s: 5"))
    assert trial_duration_s(capped) == 5 + capped.presentation["iti_s"]


# --------------------------------------------------------------------------- template


def test_protocol_new_writes_a_valid_commented_template(tmp_path):
    out = tmp_path / "mystudy.yaml"
    assert main(["protocol", "new", "-o", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("#") and "paper:" in text
    proto = load_protocol(out)
    assert proto.study == "mystudy"
    assert main(["protocol", "validate", str(out)]) == 0
    # refuses to overwrite
    assert main(["protocol", "new", "-o", str(out)]) == 2


@pytest.mark.parametrize("source", ["okamoto2013-leather", "demo"])
def test_protocol_new_from_each(tmp_path, source):
    out = tmp_path / "x.yaml"
    assert main(["protocol", "new", "--from", source, "-o", str(out), "--name", "s1"]) == 0
    assert load_protocol(out).study == "s1"
    # its comments name no path of the repository a wheel's user does not have
    assert "protocols/" not in out.read_text() and "validate THIS_FILE" in out.read_text()


def test_protocol_new_unknown_source(tmp_path, capsys):
    assert main(["protocol", "new", "--from", "nope", "-o", str(tmp_path / "x.yaml")]) == 2
    assert "neither a shipped protocol" in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()


# --------------------------------------------------------------------------- preview


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_preview_prints_a_schedule_for_every_shipped_protocol(path, capsys):
    assert main(["protocol", "preview", str(path), "--participant", "P01", "--no-prepare"]) == 0
    out = capsys.readouterr().out
    proto = load_protocol(path)
    assert f"{proto.n_trials()} trials" in out
    assert "estimated duration" in out.splitlines()[-1]


def test_preview_json_shape(tmp_path, capsys):
    path = REPO / "protocols" / "demo.yaml"
    rc = main(
        [
            "protocol",
            "preview",
            str(path),
            "--participant",
            "P01",
            "--json",
            "--cache-dir",
            str(tmp_path / "cache"),
        ]
    )
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    proto = load_protocol(path)
    trials = doc["trials"]
    assert len(trials) == doc["n_trials"] == proto.n_trials()
    assert [t["trial"] for t in trials] == list(range(1, len(trials) + 1))
    for t in trials:
        assert tuple(t) == PLANNED_COLUMNS
        assert planned_errors(t) == []
        assert t["stimulus_a"] in doc["stimuli"] and t["stimulus_b"] in doc["stimuli"]
    assert doc["estimated_duration_s"] > 0
    assert doc["protocol_sha256"] == proto.sha256
    assert sum(b["trials"] for b in doc["blocks"]) == len(trials)
    assert doc["cache_dir"] == str(tmp_path / "cache")
    # demo: a simulated participant finishes in well under two minutes
    assert doc["estimated_duration_s"] < 120
    # every condition's stimuli carry their objective quality (issue 13), the reference 1.0
    try:
        import vibromaf  # noqa: F401
    except ImportError:
        return
    for s in doc["stimuli"].values():
        if s["method"] == "none":
            assert s["stsim"] == 1.0
        else:
            assert 0 < s["stsim"] <= 1 and 0 < s["spqi"] <= 1


def test_power_subcommand_is_wired_when_available():
    try:
        from analysis import power_cli  # noqa: F401
    except ImportError:
        pytest.skip("analysis.power_cli not installed yet")
    proc = _run_cli("protocol", "power", "--help")
    assert proc.returncode == 0


# --------------------------------------------------------------------------- fuzz


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True),
    st.text(max_size=8),
)
_trees = st.recursive(
    _scalars,
    lambda kids: st.one_of(
        st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=20,
)
_keys = st.sampled_from(
    [
        "format",
        "study",
        "display",
        "textures",
        "conditions",
        "controls",
        "design",
        "presentation",
        "rating",
        "randomisation",
        "analysis",
    ]
)


@settings(max_examples=150, deadline=None)
@given(st.text(max_size=200))
def test_any_text_gives_yamlerror_or_data(text):
    try:
        loads_yaml(text)
    except YamlError as exc:
        assert re.match(r"^<string>(:\d+:\d+)?: ", str(exc))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(st.dictionaries(_keys, _trees, max_size=8))
def test_any_document_gives_problems_not_exceptions(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("fuzz") / "p.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    proto, problems = check_protocol(path)
    assert (proto is None) == bool(problems)
    for p in problems:
        assert re.match(rf"^{re.escape(str(path))}:\d+:\d+: \S", str(p))


def _paths(tree, prefix=()):
    yield prefix
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _paths(v, (*prefix, i))


_BASE = yaml.safe_load(
    MINIMAL + "design: {repetitions: 2, no_repeat: true, blocks: texture}\n"
    "display: {velocity_range_mm_s: [20, 100]}\n"
)
_BASE_PATHS = [p for p in _paths(_BASE) if p]


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(_BASE_PATHS), _trees)
def test_mutated_valid_protocol_gives_problems_not_exceptions(tmp_path_factory, where, value):
    import copy

    doc = copy.deepcopy(_BASE)
    node = doc
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = value
    path = tmp_path_factory.mktemp("mut") / "p.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    proto, problems = check_protocol(path)
    assert (proto is None) == bool(problems)
    if proto is not None:  # a valid mutant also schedules
        from experiment.session.schedule import build_schedule

        ids = {c.id: ("0" * 16, "1" * 16) for c in proto.conditions}
        assert len(build_schedule(proto, "P1", stimulus_ids=ids)) == proto.n_trials()


@given(
    st.floats(min_value=1e-300, max_value=1e300, allow_nan=False),
    st.sampled_from(["{:e}", "{:.0e}", "{:.3E}"]),
    st.booleans(),
)
def test_exponent_hint_suggests_what_yaml_reads_as_the_same_number(x, fmt, neg):
    """The hint's spelling must load as a float equal to the text, by PyYAML itself."""
    from experiment.protocol.checks import _exponent_hint

    text = fmt.format(-x if neg else x).replace("e+", "e").replace("E+", "E")
    if isinstance(yaml.safe_load(text), float):
        return  # YAML already reads it as a number: no hint is needed
    hint = _exponent_hint(text)
    assert hint, text
    fixed = hint.rsplit("write ", 1)[1].rstrip(")")
    value = yaml.safe_load(fixed)
    assert isinstance(value, float) and value == float(text)
    assert _exponent_hint("fast") == "" and _exponent_hint("3.0") == ""


def test_preview_refuses_a_participant_id_that_run_would_refuse():
    proc = _run_cli("protocol", "preview", "protocols/demo.yaml", "--participant", "P_01")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "letters and digits" in proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize(
    ("written", "read_as"), [("04", 4), ("010", 8), ("1:30", 90), ("0x1f", 31), ("0b11", 3)]
)
def test_integers_not_written_in_decimal_are_refused_at_their_place(written, read_as):
    """YAML 1.1 reads ``010`` as octal 8 and ``1:30`` as 90: ``levels: [04, 010]`` became L4
    and L8 without a word (the input audit)."""
    text = MINIMAL.replace("levels: [4, 14]", f"levels: [4, {written}]")
    with pytest.raises(YamlError) as e:
        loads_yaml(text, "p.yaml")
    assert str(e.value).startswith("p.yaml:6:24:")  # the line and column of the value
    assert f"is not decimal: YAML 1.1 reads it as {read_as}" in str(e.value)
    assert loads_yaml(MINIMAL.replace("seed: 3", "seed: 1_000")).data["randomisation"] == {
        "seed": 1000
    }


@pytest.mark.parametrize(
    ("key", "why"),
    [
        ("44", "is not one key"),
        ("\\r", "is not one key"),
        (" ", "is not one key"),
        ("P", "is a session key"),
        ("u", "is a session key"),
        ("enter", "is a session key"),
        ("a", "is a session key"),
    ],
)
def test_a_rating_key_nobody_can_press_is_refused_at_its_line(key, why):
    """``key: "44"`` validated, and the keyboard then never produced it: the participant could
    not give that rating (the input audit); session keys were refused only by ``run``."""
    text = MINIMAL + (
        "rating:\n  points:\n    - {value: 0, label: same, key: '1'}\n"
        "    - {value: 1, label: probably same, key: '2'}\n"
        "    - {value: 2, label: probably different, key: '3'}\n"
        f'    - {{value: 3, label: different, key: "{key}"}}\n'
    )
    with pytest.raises(ProtocolError) as e:
        loads_protocol(text)
    assert "rating.points[3].key" in str(e.value) and why in str(e.value)
    assert str(e.value).startswith("<string>:13:41:")  # the line and column of that key


def test_keys_a_keyboard_gives_are_accepted():
    text = MINIMAL + (
        "rating:\n  points:\n    - {value: 0, label: same, key: 'space'}\n"
        "    - {value: 1, label: probably same, key: 'é'}\n"
        "    - {value: 2, label: probably different, key: 'escape'}\n"
        "    - {value: 3, label: different, key: 'D'}\n"
    )
    proto = loads_protocol(text)
    assert [p["key"] for p in proto.rating_points] == ["space", "é", "escape", "D"]


def test_settings_that_failed_only_at_run_time_are_refused_by_validate(tmp_path):
    """The input audit: ``controls.per_texture: 0`` validated and the study could never be
    analysed (every cell n/a); ``quantizer: midtread`` with ``levels: [2]`` failed in
    prepare and run without FILE:LINE."""
    path = tmp_path / "p.yaml"
    path.write_text(MINIMAL + "controls: {per_texture: 0}\n")
    _, problems = check_protocol(path)
    assert [p.message for p in problems] == ["controls.per_texture: 0 must be >= 1"]
    text = MINIMAL.replace("linear: {levels: [4, 14]}", "linear: {levels: [2, 14]}")
    path.write_text(text.replace("conditions:", "codec: {quantizer: midtread}\nconditions:"))
    _, problems = check_protocol(path)
    assert [str(p).split(":", 1)[1] for p in problems] == [
        "7:21: conditions.linear.levels[0]: the midtread quantizer needs L >= 3"
    ]


def test_a_texture_file_of_absurd_heights_or_a_folder_is_named(tmp_path):
    """Heights of 1e300 um validated and prepared, and the simulated session then died
    mid-session on a NaN (the input audit); a folder named as the file said "no such file"."""
    (tmp_path / "huge.csv").write_text(
        "x_um,height_um\n" + "".join(f"{0.5 * i},{1e300 * (-1) ** i}\n" for i in range(64))
    )
    (tmp_path / "adir").mkdir()
    for name, said in (("huge.csv", "heights reach 1e+300 um"), ("adir", "not a regular file")):
        path = tmp_path / "p.yaml"
        path.write_text(
            MINIMAL.replace("{id: wood, synthetic: wood, seed: 1}", f"{{id: wood, file: {name}}}")
        )
        _, problems = check_protocol(path)
        assert len(problems) == 1 and said in problems[0].message, problems


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("Hello {participant}", "unknown field {participant}"),
        ("Rate: {}", "unknown field {}"),
        ("Rate {scale:>30}", "a field takes no format"),
        ("Rate {scale!r}", "a field takes no format"),
        ("a { brace", "write {{ and }} for a literal brace"),
        ("a } brace", "write {{ and }} for a literal brace"),
    ],
)
def test_instructions_that_cannot_be_shown_are_refused_at_their_line(text, why):
    """``rating.instructions`` is the lab's text (v1 had no such field: the text was fixed,
    in English, and asked for no stroking speed); a field the session does not fill would
    have failed only when the session showed it."""
    yaml_text = MINIMAL + f"rating:\n  instructions: {json.dumps(text)}\n"
    with pytest.raises(ProtocolError) as e:
        loads_protocol(yaml_text)
    assert "rating.instructions: " in str(e.value) and why in str(e.value)
    assert str(e.value).startswith("<string>:9:")  # the line of the instructions


def test_the_labs_instructions_are_shown_with_their_fields_filled():
    from experiment.session.orchestrate import build_plan
    from experiment.session.plan import DEFAULT_INSTRUCTIONS

    text = "Streichen Sie mit etwa {speed} mm/s. {scale}. {{Leertaste}} zum Beginnen."
    proto = loads_protocol(MINIMAL + "display: {velocity_mm_s: 80}\n")
    plan = build_plan(proto, [], 1)
    assert plan.instructions == DEFAULT_INSTRUCTIONS
    assert "about 80 mm/s" in plan.instructions_text()  # the scene's speed
    assert "Some pairs are identical" in plan.instructions_text()
    own = loads_protocol(
        MINIMAL
        + "display: {velocity_mm_s: 80}\n"
        + f"rating:\n  instructions: {json.dumps(text)}\n"
    )
    assert build_plan(own, [], 1).instructions_text() == (
        "Streichen Sie mit etwa 80 mm/s. 1 = same, 2 = probably same, 3 = probably different, "
        "4 = different. {Leertaste} zum Beginnen."
    )


def test_a_protocols_emulator_may_not_read_a_trajectory_file_from_anywhere():
    # the review: loop://?trajectory=/any/file in display.url read a file outside the
    # protocol's folder and the --allow-path roots (relative to the current directory)
    text = MINIMAL + 'display: {url: "loop://?trajectory=/etc/passwd"}\n'
    with pytest.raises(ProtocolError, match=r"display.url: loop://\?trajectory= reads a file"):
        loads_protocol(text)
    assert loads_protocol(MINIMAL + 'display: {url: "loop://?speed_mm_s=80"}\n')
