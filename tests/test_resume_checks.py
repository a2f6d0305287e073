"""What a resume refuses before it touches the device or a file, and what it records.

A resumed session must be the session that started: the same time scale and simulated
participant (each process's settings recorded), rows on disk that are valid trial records of
its schedule, and a refusal that leaves every file as it was (no repair made and lost).
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import pytest
from test_runner_fakes import folder_digest, run_options

from experiment.errors import SessionStopped, StorageError, VibrotexError
from experiment.session import storage as storage_mod
from experiment.session.orchestrate import RunOptions, run_protocol
from experiment.session.provenance import changed_settings
from experiment.session.storage import Storage, read_journal, read_trials

ROOT = Path(__file__).resolve().parent.parent
DEMO = ROOT / "protocols" / "demo.yaml"


def _opts(tmp_path: Path, protocol: Path = DEMO, **kw) -> RunOptions:
    return run_options(tmp_path, protocol=str(protocol), **kw)


@pytest.fixture
def aborted(tmp_path: Path) -> Path:
    """Session 1 of R01 (demo, time scale 0.02), aborted after three trials: its dataset."""
    result = run_protocol(_opts(tmp_path, script={(4, "rating"): ["Q"]}), out=io.StringIO())
    assert result.status == "aborted" and result.completed == 3
    return tmp_path / "ds"


def _paths(ds: Path, session: int = 1):
    return Storage(ds).paths("demo", "R01", session)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"time_scale": 0.05}, "ran at --time-scale 0.02; resuming it at 0.05"),
        ({"observer_curve": "vcpwq-shape"}, "params.curve: 'fingertip-default' recorded"),
        (
            {"observer_seed": 7},
            r"\(seed: 1 recorded, 7 now\); resume with the session's observer seed",
        ),
    ],
)
def test_a_resume_that_would_run_the_session_otherwise_is_refused_untouched(
    tmp_path, aborted, change, message
):
    csv_path = _paths(aborted).data
    with open(csv_path, "ab") as fh:  # a torn half-row: a refused resume must not repair it
        fh.write(b"demo,R01,1,4,1,wood,lin")
    before = folder_digest(aborted)
    with pytest.raises(VibrotexError, match=message):
        run_protocol(_opts(tmp_path, resume=True, **change), out=io.StringIO())
    assert folder_digest(aborted) == before


def test_each_process_records_its_device_time_scale_and_participant(tmp_path, aborted):
    url = "loop://?seed=3"  # another device is allowed (a cable replugged elsewhere)
    done = run_protocol(_opts(tmp_path, resume=True, device=url), out=io.StringIO())
    assert done.status == "completed"
    meta = json.loads(_paths(aborted).meta.read_text())
    start, resume = meta["processes"]
    assert (start["device"], resume["device"]) == ("loop://", url)
    assert start["time_scale"] == resume["time_scale"] == 0.02
    assert start["observer"] == resume["observer"] == meta["responses"]["observer"]
    assert meta["resumes"][0]["device"] == url and meta["resumes"][0]["time_scale"] == 0.02
    (event,) = [e for e in read_journal(_paths(aborted).journal) if e["event"] == "resume"]
    assert event["device"] == url and event["time_scale"] == 0.02


def test_changed_settings_in_closed_form():
    obs = {"model": "m", "seed": 1, "params": {"curve": "a", "criteria": [0.5, 1.0]}}
    meta = {"time_scale": 1.0, "responses": {"observer": obs}}
    assert changed_settings(meta, 1.0, obs) is None
    assert (
        changed_settings(meta, 1.0, {**obs, "params": {"curve": "a", "criteria": (0.5, 1.0)}})
        is None
    )
    assert "--time-scale 1" in changed_settings(meta, 0.5, obs)
    assert "--observer-curve" in changed_settings(
        meta, 1.0, {**obs, "params": {"curve": "b", "criteria": [0.5, 1.0]}}
    )
    assert "params.criteria" in changed_settings(
        meta, 1.0, {**obs, "params": {"curve": "a", "criteria": [1.0]}}
    )
    assert changed_settings(meta, 1.0, None) is None  # a person answers the resume
    assert changed_settings({}, 0.5, obs) is None  # nothing recorded to compare with


def _edit_row(path: Path, line: int, old: str, new: str) -> None:
    lines = path.read_text().split("\n")
    assert old in lines[line - 1]
    lines[line - 1] = lines[line - 1].replace(old, new, 1)
    path.write_text("\n".join(lines))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda p: _edit_row(p, 3, "demo,R01,1,2,", "demo,R01,1,x,"),
            r"_data\.csv:3: column 'trial'",
        ),
        (lambda p: _edit_row(p, 2, ",completed,", ",Completed,"), r"_data\.csv:2: "),
        (lambda p: _edit_row(p, 2, ",false,", ",FALSE,"), r"_data\.csv:2: column 'is_\w+'"),
        (
            lambda p: p.write_text(p.read_text() + p.read_text().split("\n")[1] + "\n"),
            r"_data\.csv:\d+: trial 1 attempt 1 is already on .*_data\.csv:2;",
        ),
    ],
)
def test_a_resume_from_rows_that_are_not_valid_records_is_refused_untouched(
    tmp_path, aborted, edit, message
):
    edit(_paths(aborted).data)
    before = folder_digest(aborted)
    with pytest.raises(VibrotexError, match=message) as err:
        run_protocol(_opts(tmp_path, resume=True), out=io.StringIO())
    assert "cannot be resumed from it" in err.value.message and "\n" not in err.value.message
    assert folder_digest(aborted) == before


def test_a_resume_refused_for_a_changed_protocol_repairs_nothing(tmp_path, aborted):
    """The protocol's SHA-256 is compared before the torn tail is cut: the later resume
    that succeeds finds the torn tail, cuts it, and records the repair."""
    proto = tmp_path / "demo.yaml"
    shutil.copy(DEMO, proto)
    ds = tmp_path / "other"
    run_protocol(
        _opts(tmp_path, proto, data_dir=str(ds), script={(3, "rating"): ["Q"]}), out=io.StringIO()
    )
    csv_path = Storage(ds).paths("demo", "R01", 1).data
    with open(csv_path, "ab") as fh:
        fh.write(b"demo,R01,1,3,1,wood,lin")
    proto.write_text(proto.read_text() + "# edited\n")
    before = folder_digest(ds)
    with pytest.raises(VibrotexError, match=r"protocol file changed.*--session 2"):
        run_protocol(_opts(tmp_path, proto, data_dir=str(ds), resume=True), out=io.StringIO())
    assert folder_digest(ds) == before
    shutil.copy(DEMO, proto)
    run_protocol(_opts(tmp_path, proto, data_dir=str(ds), resume=True), out=io.StringIO())
    meta = json.loads(Storage(ds).paths("demo", "R01", 1).meta.read_text())
    assert (
        len(meta["resumes"]) == 1
        and "torn last line of 23 bytes" in meta["resumes"][0]["repairs"][0]
    )
    assert all(r["status"] in ("completed", "aborted") for r in read_trials(csv_path))


def _session(store: Storage, n: int, status: str) -> None:
    with store.create_session("demo", "R01", n, {"status": status, "session": n}) as w:
        w.write_metadata(status=status)


def test_the_advice_after_a_complete_session_names_an_incomplete_one(tmp_path):
    store = Storage(tmp_path / "ds")
    _session(store, 1, "completed")
    _session(store, 2, "running")  # killed mid-session: to be resumed, not abandoned
    for refuse in (store.ensure_new, store.open_for_resume):
        with pytest.raises(
            StorageError,
            match="session 2 is incomplete: resume it with "
            "--session 2 --resume, or start a new session with --session 3",
        ):
            refuse("demo", "R01", 1)
    assert store.incomplete_sessions("demo", "R01") == [2]
    _session(store, 3, "completed")
    assert store.incomplete_sessions("demo", "R01") == [2]
    assert store.incomplete_sessions("demo", "R02") == []
    other = Storage(tmp_path / "ds2")
    _session(other, 1, "completed")
    with pytest.raises(StorageError, match=r"complete; start a new session with --session 2$"):
        other.ensure_new("demo", "R01", 1)


def test_the_dataset_description_lists_the_columns_of_every_task(tmp_path):
    store = Storage(tmp_path / "ds")
    store.ensure_dataset({"name": "first", "variableMeasured": ["a", "b"]})
    store.ensure_dataset({"name": "second", "variableMeasured": ["b", "c", "a", "d"]})
    desc = json.loads((tmp_path / "ds" / "dataset_description.json").read_text())
    assert desc == {"name": "first", "variableMeasured": ["a", "b", "c", "d"]}


def test_a_metadata_write_that_fails_mid_session_says_how_to_resume(tmp_path, monkeypatch):
    store = Storage(tmp_path / "ds")
    writer = store.create_session("demo", "R01", 1, {"status": "running"})

    def full(path, text):
        raise StorageError("cannot write: No space left on device", path=path)

    monkeypatch.setattr(storage_mod, "atomic_write_text", full)
    with pytest.raises(SessionStopped, match="every trial recorded so far is on disk.*--resume"):
        writer.write_metadata(status="completed")  # exit 1: stopped, resumable
    writer.close()
    with pytest.raises(StorageError, match=r"No space left on device$"):  # while creating
        store.create_session("demo", "R01", 2, {"status": "running"})


def test_a_session_whose_metadata_is_a_link_is_not_called_resumable(tmp_path):
    store = Storage(tmp_path / "ds")
    _session(store, 1, "completed")
    meta = store.paths("demo", "R01", 1).meta
    real = tmp_path / "elsewhere.json"
    meta.rename(real)
    meta.symlink_to(real)
    with pytest.raises(StorageError, match="metadata file is a symbolic link.*--session 2$"):
        store.ensure_new("demo", "R01", 1)


def test_a_session_whose_start_was_never_recorded_is_started_by_its_resume(tmp_path, monkeypatch):
    # the disk filled between the session's creation and the record of its start (v1: the
    # resume ran every trial but the metadata never got a start, a preflight or a handshake)
    from experiment.session import orchestrate
    from experiment.session.orchestrate import run_protocol
    from experiment.session.storage import read_journal

    real = orchestrate._record_start

    def full(writer, *args, **kwargs):
        raise SessionStopped("cannot write: No space left on device", path=writer.paths.meta)

    monkeypatch.setattr(orchestrate, "_record_start", full)
    with pytest.raises(SessionStopped) as stopped:
        run_protocol(run_options(tmp_path), out=io.StringIO())
    assert stopped.value.exit_code == 1  # stopped and resumable, as an interrupted session
    monkeypatch.setattr(orchestrate, "_record_start", real)
    result = run_protocol(run_options(tmp_path, resume=True), out=io.StringIO())
    assert result.status == "completed"
    store = Storage(tmp_path / "ds")
    meta = store.read_metadata("demo", "R01", 1)
    assert [p["role"] for p in meta["processes"]] == ["start"]
    assert meta["preflight"] and meta["device"]["handshake"]
    events = [e["event"] for e in read_journal(store.paths("demo", "R01", 1).journal)]
    assert events.count("session_start") == 1 and "resume" not in events


def test_a_session_running_elsewhere_is_not_called_resumable(tmp_path):
    # the environment audit: a second `run` of a session another process was running was
    # told "resume it with --resume", which would then fail on the lock
    import fcntl
    import os

    store = Storage(tmp_path / "ds")
    writer = store.create_session("demo", "R01", 1, {"status": "running"})
    try:
        with pytest.raises(StorageError, match="open in another vibrotex process"):
            store.ensure_new("demo", "R01", 1)
    finally:
        writer.close()
    fd = os.open(store.paths("demo", "R01", 1).data, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a stand-in for another process
        with pytest.raises(StorageError, match="open in another vibrotex process"):
            store.ensure_new("demo", "R01", 1)
    finally:
        os.close(fd)
    with pytest.raises(StorageError, match="resume it with --resume"):  # nobody runs it now
        store.ensure_new("demo", "R01", 1)


@pytest.mark.parametrize("column", ["condition", "pair_order", "repetition"])
def test_a_resume_whose_rows_disagree_with_the_schedule_is_refused(tmp_path, column):
    # rows of another schedule (a changed protocol, or vibrotex's schedule rules changed, as
    # the repetition numbering did): v1 compared condition and stimulus only, so rows with
    # other repetition numbers resumed and the analysis then left the file out as duplicated
    from experiment.session.orchestrate import run_protocol

    opts = run_options(tmp_path)
    assert run_protocol(opts, out=io.StringIO()).status == "completed"
    store = Storage(tmp_path / "ds")
    paths = store.paths("demo", "R01", 1)
    lines = paths.data.read_text(encoding="utf-8").splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    rows = [ln.rstrip("\n").split(",") for ln in lines[1:6]]
    i = header.index(column)
    if column == "condition":  # a consistent row of another condition: its ids too
        other = next(r[i] for r in rows if r[i] != rows[2][i])
        j = header.index("stimulus_a")
        rows[2][j] = next(r[j] for r in rows if r[i] == other)
    elif column == "pair_order":
        other = "compressed_first" if rows[2][i] == "reference_first" else "reference_first"
    else:
        other = str(int(rows[2][i]) + 7)
    rows[2][i] = other
    paths.data.write_text(lines[0] + "".join(",".join(r) + "\n" for r in rows), encoding="utf-8")
    meta = json.loads(paths.meta.read_text())
    meta["status"] = "interrupted"
    paths.meta.write_text(json.dumps(meta))
    with pytest.raises(VibrotexError, match="does not match the schedule"):
        run_protocol(run_options(tmp_path, resume=True), out=io.StringIO())
