"""Storage: Psych-DS layout, append-only fsynced rows, torn-tail repair, refusal to overwrite."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_runner_fakes import make_stimuli, make_trials

from experiment import schemas
from experiment.errors import StorageError
from experiment.session.records import TRIAL_COLUMNS, parse_row
from experiment.session.storage import (
    Storage,
    dataset_description,
    file_label,
    read_journal,
    read_trials,
    repair_torn_tail,
)


def _record(n=1, **kw):
    _, ids = make_stimuli()
    rec = dict(make_trials(ids)[n - 1])
    rec.update(
        rating=2,
        rating_label="probably different",
        rt_s=0.75,
        onset_utc="2026-01-02T03:04:05.678Z",
        status="completed",
        attempt=1,
        responder="scripted",
    )
    rec.update(kw)
    return rec


def _writer(tmp_path, session=1):
    return Storage(tmp_path).create_session("unit-study", "P01", session, {"status": "running"})


def test_layout_is_psych_ds(tmp_path):
    s = Storage(tmp_path)
    desc = s.ensure_dataset(dataset_description("unit-study"))
    assert schemas.errors(json.loads(desc.read_text()), "dataset_description") == []
    assert json.loads(desc.read_text())["variableMeasured"] == list(TRIAL_COLUMNS)
    p = s.paths("okamoto2013-wood", "P01", 3)
    assert p.data.name == "study-okamoto2013wood_subject-P01_session-3_data.csv"
    assert p.journal.name == "study-okamoto2013wood_subject-P01_session-3_journal.jsonl"
    assert p.meta.name == "study-okamoto2013wood_subject-P01_session-3_session.json"
    assert p.data.parent == tmp_path / "data"


@pytest.mark.parametrize("bad", ["P_01", "P-01", "", "P 1", "../x"])
def test_participant_ids_must_be_alphanumeric(bad):
    with pytest.raises(StorageError, match="letters and digits"):
        file_label(bad, "participant")


def test_each_row_is_on_disk_when_append_returns(tmp_path):
    w = _writer(tmp_path)
    for n in range(1, 4):
        w.append_trial(_record(n))
        # read back through a separate file object: flushed (and fsynced) already
        assert len(read_trials(w.paths.data)) == n
    w.journal("trial_done", trial=3)
    assert read_journal(w.paths.journal)[-1]["event"] == "trial_done"
    w.close()
    rows = read_trials(w.paths.data)
    assert [parse_row(r)["trial"] for r in rows] == [1, 2, 3]


def test_invalid_record_is_refused_and_nothing_written(tmp_path):
    w = _writer(tmp_path)
    with pytest.raises(StorageError, match="invalid trial record"):
        w.append_trial(_record(1, rating=7))
    assert read_trials(w.paths.data) == []


def test_refuses_to_overwrite_and_says_how_to_resume(tmp_path):
    w = _writer(tmp_path)
    w.append_trial(_record(1))
    w.close()
    with pytest.raises(StorageError) as exc:
        _writer(tmp_path)
    msg = str(exc.value)
    assert "refusing to overwrite" in msg and "--resume" in msg and "--session 2" in msg
    # the existing data is untouched
    assert len(read_trials(w.paths.data)) == 1
    # a complete session: only --session N+1 is offered
    w.write_metadata(status="completed")
    with pytest.raises(StorageError, match="complete; start a new session with --session 2"):
        _writer(tmp_path)
    with pytest.raises(StorageError, match="already complete"):
        Storage(tmp_path).open_for_resume("unit-study", "P01", 1)


def test_metadata_is_replaced_atomically(tmp_path):
    w = _writer(tmp_path)
    w.write_metadata(status="aborted", extra={"a": 1})
    assert json.loads(w.paths.meta.read_text())["status"] == "aborted"
    leftovers = [p.name for p in w.paths.meta.parent.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []


@pytest.mark.parametrize("tail", [b"demo,P01,1,4,1,wo", b"\xff\xfe", b"a,b,c\n"])
def test_torn_csv_tail_is_repaired_on_resume(tmp_path, tail):
    w = _writer(tmp_path)
    w.append_trial(_record(1))
    w.append_trial(_record(2))
    w.close()
    good = w.paths.data.read_bytes()
    with open(w.paths.data, "ab") as fh:
        fh.write(tail)
    with open(w.paths.journal, "ab") as fh:
        fh.write(b'{"t": "2026-01-01", "event": "trial_st')
    w2, rows, notes = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    assert w.paths.data.read_bytes() == good
    assert [int(r["trial"]) for r in rows] == [1, 2]
    assert any("torn last line" in n and w.paths.data.name in n for n in notes)
    assert any(w.paths.journal.name in n for n in notes)
    w2.append_trial(_record(3))
    w2.close()
    assert [int(r["trial"]) for r in read_trials(w.paths.data)] == [1, 2, 3]


def test_repair_never_touches_intact_files(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_bytes(b'{"a": 1}\n{"b": 2}\n')
    assert repair_torn_tail(p, kind="jsonl") is None
    assert p.read_bytes() == b'{"a": 1}\n{"b": 2}\n'


def test_resume_of_absent_session_is_refused(tmp_path):
    with pytest.raises(StorageError, match="nothing to resume"):
        Storage(tmp_path).open_for_resume("unit-study", "P01", 1)


_text = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\r\n\x00"),
    min_size=1,
    max_size=20,
)


@settings(max_examples=40, deadline=None)
@given(
    label=_text, texture=_text.filter(lambda s: "/" not in s and not any(c.isspace() for c in s))
)
def test_csv_round_trips_any_text(tmp_path_factory, label, texture):
    """Commas, quotes and non-ASCII text survive (proper CSV quoting, unlike PsychoPy's)."""
    d = tmp_path_factory.mktemp("rt")
    w = Storage(d).create_session("unit-study", "P01", 1, {"status": "running"})
    rec = _record(1, rating_label=label, texture=texture, condition=f"{texture}/linear/L14")
    w.append_trial(rec)
    w.close()
    (row,) = read_trials(w.paths.data)
    back = parse_row(row)
    assert back["rating_label"] == label and back["texture"] == texture


def test_line_breaks_in_values_are_refused(tmp_path):
    w = _writer(tmp_path)
    with pytest.raises(StorageError, match="line break"):
        w.append_trial(_record(1, rating_label="a\nb"))


def test_atomic_files_get_normal_permissions(tmp_path):
    import os
    import stat

    w = _writer(tmp_path)
    mask = os.umask(0)
    os.umask(mask)
    mode = stat.S_IMODE(w.paths.meta.stat().st_mode)
    assert mode == 0o666 & ~mask


def test_a_running_session_cannot_be_opened_twice(tmp_path):
    w = _writer(tmp_path)
    w.append_trial(_record(1))
    with pytest.raises(StorageError, match="open in another vibrotex process"):
        Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    w.close()
    w2, rows, _ = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    assert len(rows) == 1
    w2.close()


def test_torn_header_is_rewritten(tmp_path):
    w = _writer(tmp_path)
    w.close()
    w.paths.data.write_bytes(b"study,subj")  # killed while writing the header
    w2, rows, notes = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    assert rows == [] and any("header" in n for n in notes)
    w2.append_trial(_record(1))
    w2.close()
    assert len(read_trials(w.paths.data)) == 1


def test_a_failing_disk_is_a_storage_error_and_the_session_resumes(tmp_path, monkeypatch):
    import errno

    import experiment.session.storage as storage_mod

    w = _writer(tmp_path)
    w.append_trial(_record(1))
    real_fsync = storage_mod.os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(storage_mod.os, "fsync", full)
    with pytest.raises(StorageError, match="No space left on device.*--resume"):
        w.append_trial(_record(2))
    with pytest.raises(StorageError, match="_journal.jsonl"):
        w.journal("trial_done", trial=2)
    w.close()  # no second error while closing
    monkeypatch.setattr(storage_mod.os, "fsync", real_fsync)
    w2, rows, _notes = Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    w2.close()
    assert [r["trial"] for r in rows][:1] == ["1"]  # what was saved before the failure is kept


def test_a_session_killed_while_being_created_can_start_again(tmp_path):
    """kill -9 between the CSV's creation and its metadata leaves no data: start over."""
    w = _writer(tmp_path)
    paths = w.paths
    w.close()
    paths.meta.unlink()  # as if killed before the metadata was written
    with pytest.raises(StorageError, match="run without --resume to start it again"):
        Storage(tmp_path).open_for_resume("unit-study", "P01", 1)
    w2 = _writer(tmp_path)  # not refused: nothing of a participant's was there
    w2.append_trial(_record(1))
    w2.close()
    assert len(read_trials(paths.data)) == 1 and paths.meta.exists()
    # with a trial on disk, the same situation is never cleared
    paths.meta.unlink()
    with pytest.raises(StorageError, match="refusing to overwrite"):
        _writer(tmp_path)
    assert len(read_trials(paths.data)) == 1


def test_a_stub_held_by_a_running_process_is_left_alone(tmp_path):
    w = _writer(tmp_path)
    w.paths.meta.unlink()
    with pytest.raises(StorageError, match="open in another vibrotex process"):
        _writer(tmp_path)
    assert w.paths.data.exists()
    w.close()


def test_ensure_idle_refuses_a_session_held_by_another_process(tmp_path):
    w = _writer(tmp_path)
    st = Storage(tmp_path)
    with pytest.raises(StorageError, match="open in another vibrotex process"):
        st.ensure_idle("unit-study", "P01", 1)
    w.close()
    st.ensure_idle("unit-study", "P01", 1)  # free again, and the probe does not keep it
    w2, _, _ = st.open_for_resume("unit-study", "P01", 1)
    w2.close()


def test_a_journal_line_nested_too_deeply_is_cut_as_torn(tmp_path):
    """json's RecursionError is not a ValueError: a last line of a megabyte of "[" is torn
    (it cannot be ours), not a traceback."""
    p = tmp_path / "x.jsonl"
    p.write_bytes(b'{"a": 1}\n' + b"[" * 200_000 + b"\n")
    note = repair_torn_tail(p, kind="jsonl")
    assert note is not None and "torn last line" in note
    assert p.read_bytes() == b'{"a": 1}\n'
