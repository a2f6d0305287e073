"""Stimulus cache entries written in batches with one sync per batch (issue 14 item 1).

Counts of fsync calls are what these tests are about (not timing): per-file fsyncs were
most of a cold preparation. Durability rests on the checksums: an entry torn by a crash
before the batch's sync is found and rebuilt.
"""

from __future__ import annotations

import os
import stat

import pytest

import experiment.fileio as fileio
from experiment.errors import InputError, VibrotexError
from experiment.protocol.model import load_protocol
from experiment.resources import shipped_protocols
from experiment.session import stimuli


@pytest.fixture(scope="module")
def demo():
    return load_protocol(shipped_protocols()["demo"])


@pytest.fixture
def counted(monkeypatch):
    calls = {"fsync": 0, "sync": 0}
    real_fsync, real_sync = os.fsync, fileio.sync_filesystem

    def fsync(fd):
        calls["fsync"] += 1
        return real_fsync(fd)

    def sync(path):
        calls["sync"] += 1
        return real_sync(path)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(fileio, "sync_filesystem", sync)
    return calls


@pytest.mark.parametrize("batch", [64, 4])
def test_one_sync_per_batch_and_no_per_file_fsync(demo, tmp_path, counted, monkeypatch, batch):
    monkeypatch.setattr(stimuli, "BATCH_ENTRIES", batch)
    out = stimuli.prepare(demo, None, tmp_path)
    n = len(out)
    assert n > 4 and all(s.computed for s in out.values())
    assert counted == {"fsync": 0, "sync": -(-n // batch)}
    again = stimuli.prepare(demo, None, tmp_path)  # warm: nothing written, nothing synced
    assert not any(s.computed for s in again.values())
    assert counted["sync"] == -(-n // batch)


def test_scores_do_not_depend_on_the_batch(demo, tmp_path, monkeypatch):
    """ST-SIM and SPQI are filled in per batch (one Scorer.score_many per texture): any
    split gives the same numbers, in the Stimulus and in the entry written to disk."""
    import json

    from experiment.codec import metrics

    whole = stimuli.prepare(demo, None, tmp_path / "whole")
    monkeypatch.setattr(stimuli, "BATCH_ENTRIES", 3)
    split = stimuli.prepare(demo, None, tmp_path / "split")
    assert {k: s.stats for k, s in split.items()} == {k: s.stats for k, s in whole.items()}
    scored = 0
    for s in split.values():
        line = s.table_path.read_bytes().split(b"\n", 2)[1]
        assert json.loads(line)["stats"] == json.loads(json.dumps(s.stats))
        scored += s.stats["stsim"] is not None and s.params["method"] != "none"
    assert scored > 0 or not metrics.available()


def test_batch_is_bounded_by_bytes(demo, tmp_path, counted, monkeypatch):
    monkeypatch.setattr(stimuli, "BATCH_BYTES", 1)  # every entry alone
    n = len(stimuli.prepare(demo, None, tmp_path))
    assert counted["sync"] == n


@pytest.mark.parametrize(
    "damage",
    ["truncate vtc", "truncate heights", "empty entry", "no entry", "torn entry line"],
)
def test_entry_torn_before_the_sync_is_rebuilt(demo, tmp_path, damage):
    first = stimuli.prepare(demo, None, tmp_path)
    sid = sorted(first)[1]
    vtc, entry = stimuli._entry_paths(tmp_path, sid)
    if damage == "truncate vtc":
        vtc.write_bytes(vtc.read_bytes()[:-3])
    elif damage == "truncate heights":  # the line whole, the heights not
        entry.write_bytes(entry.read_bytes()[:-1])
    elif damage == "empty entry":
        entry.write_bytes(b"")
    elif damage == "no entry":
        entry.unlink()
    else:
        entry.write_bytes(entry.read_bytes()[:40])
    again = stimuli.prepare(demo, None, tmp_path)
    assert [k for k, s in again.items() if s.computed] == [sid]
    assert again[sid].stats == first[sid].stats
    assert vtc.read_bytes() == first[sid].vtc_path.read_bytes()
    assert again[sid].table.heights.tobytes() == first[sid].table.heights.tobytes()


def test_failure_midway_keeps_what_was_built(demo, tmp_path, monkeypatch):
    real = stimuli._build_entry
    built = []

    def flaky(protocol, sid, tex, kwargs, *shared):
        if len(built) == 3:
            raise VibrotexError("texture went away")
        built.append(sid)
        return real(protocol, sid, tex, kwargs, *shared)

    monkeypatch.setattr(stimuli, "_build_entry", flaky)
    with pytest.raises(VibrotexError, match="texture went away"):
        stimuli.prepare(demo, None, tmp_path)
    monkeypatch.setattr(stimuli, "_build_entry", real)
    again = stimuli.prepare(demo, None, tmp_path)
    assert {k for k, s in again.items() if not s.computed} == set(built)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores folder permissions")
def test_unwritable_cache_is_one_line_and_leaves_no_temporary(demo, tmp_path):
    stimuli.prepare(demo, ["wood/linear/L8"], tmp_path)
    sub = [p for p in tmp_path.iterdir() if p.is_dir()]
    for d in sub:
        d.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        with pytest.raises(VibrotexError) as exc:
            stimuli.prepare(demo, None, tmp_path)
        assert "cannot write the stimulus cache" in exc.value.message
        assert "\n" not in exc.value.message
    finally:
        for d in sub:
            d.chmod(stat.S_IRWXU)
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_write_batch_order_and_errors(tmp_path):
    files = [(tmp_path / "a" / "x.bin", b"1"), (tmp_path / "a" / "y.json", b"2")]
    out = fileio.write_batch(files)
    assert [p.read_bytes() for p in out] == [b"1", b"2"]
    (tmp_path / "f").write_bytes(b"")
    with pytest.raises(InputError):
        fileio.write_batch([(tmp_path / "f" / "under-a-file", b"")])
    assert fileio.sync_filesystem(tmp_path) is True


def test_a_cache_file_replaced_by_a_link_is_not_read_but_rebuilt(demo, tmp_path):
    out = stimuli.prepare(demo, None, tmp_path)
    s = next(iter(out.values()))
    real = tmp_path / "elsewhere.vtc"
    real.write_bytes(s.vtc_path.read_bytes())
    s.vtc_path.unlink()
    s.vtc_path.symlink_to(real)  # same bytes: only the link makes it not ours
    with pytest.raises(InputError, match="symbolic link"):
        s.texture  # noqa: B018 - reading it is the test
    again = stimuli.prepare(demo, None, tmp_path)
    rebuilt = [k for k, v in again.items() if v.computed]
    assert rebuilt == [next(iter(out))]
    assert not s.vtc_path.is_symlink() and s.vtc_path.read_bytes() == real.read_bytes()


def test_write_batch_failed_rename_is_one_line_and_leaves_no_temporary(tmp_path):
    """A target that is a folder: the rename fails, the temporary goes (no root needed)."""
    (tmp_path / "d" / "taken").mkdir(parents=True)
    with pytest.raises(InputError) as exc:
        fileio.write_batch([(tmp_path / "d" / "ok.bin", b"1"), (tmp_path / "d" / "taken", b"2")])
    assert "\n" not in exc.value.message and "taken" in str(exc.value)
    assert (tmp_path / "d" / "ok.bin").read_bytes() == b"1"  # the files before it stay
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_write_batch_file_mode_and_a_stale_temporary_name(tmp_path, monkeypatch):
    """Files get 0o666 less the umask, as atomic_write gives; a temporary name that exists
    (left by a crashed process with the same pid) is not touched and not followed."""
    import itertools

    monkeypatch.setattr(fileio, "_TMP_SEQ", itertools.count(7))
    stale = tmp_path / f".x.bin.{os.getpid()}.7.tmp"
    stale.symlink_to(tmp_path / "elsewhere")
    (out,) = fileio.write_batch([(tmp_path / "x.bin", b"data")])
    assert out.read_bytes() == b"data" and not (tmp_path / "elsewhere").exists()
    assert stale.is_symlink()
    ref = fileio.atomic_write(tmp_path / "ref.bin", b"")
    assert stat.S_IMODE(out.stat().st_mode) == stat.S_IMODE(ref.stat().st_mode)


def _entry_file(**change) -> bytes:
    import json

    head = {"n": 2, "dx_um": 5.0, "um_per_count": 0.01, "offset_um": 0.0, "name": "t", "meta": {}}
    head.update(change)
    line = json.dumps({"format": stimuli.ENTRY_FORMAT, "table": head}).encode()
    return stimuli.ENTRY_MAGIC + line + b"\n" + b"\x01\x00\xff\xff"


def test_cached_table_round_trip_is_exact():
    import numpy as np

    from experiment.display.table import DisplayTable

    t = DisplayTable(
        heights=np.array([-32768, 0, 7, 32767], dtype=np.int16),
        dx_um=0.1 + 0.2,  # not a short decimal: the JSON repr must give it back exactly
        um_per_count=1 / 3,
        offset_um=-2.5e-17,
        name="wood",
        meta={"band_hz": 1000.0, "source": "x"},
    )
    heights = t.heights.astype("<i2").tobytes()
    data = stimuli._entry_bytes({"id": "x", "table": stimuli._table_head(t)}, heights)
    entry, body = stimuli._split_entry(data)
    assert entry["id"] == "x" and bytes(body) == heights
    back = stimuli._table_of_entry(entry, body)
    assert back.heights.tobytes() == t.heights.tobytes() and back.heights.flags.writeable
    assert (back.dx_um, back.um_per_count, back.offset_um, back.name, back.meta) == (
        t.dx_um,
        t.um_per_count,
        t.offset_um,
        t.name,
        t.meta,
    )
    assert stimuli._table_of_entry(*stimuli._split_entry(_entry_file())).heights.tolist() == [1, -1]


@pytest.mark.parametrize(
    ("data", "why"),
    [
        (b"PK\x03\x04 an old .npz", "not a vibrotex-stimulus/3 entry"),
        (stimuli.ENTRY_MAGIC + b'{"n": 2', "no entry line"),
        (stimuli.ENTRY_MAGIC + b"[1, 2]\n", "not an object"),
        (stimuli.ENTRY_MAGIC + b"{}\n", "no table object"),
        (stimuli.ENTRY_MAGIC + b"[" * 200_000 + b"\n", "nests too deeply"),
        (stimuli.ENTRY_MAGIC + b'{"a": "\xff"}\n', "utf-8"),
        (_entry_file(n=3), "bytes of heights for n=3"),
        (_entry_file(n=True), "'n'"),
        (_entry_file(dx_um="5"), "'dx_um'"),
        (_entry_file(offset_um=float("nan")), "not finite"),
        (_entry_file(um_per_count=0.0), "um_per_count must be positive"),
        (_entry_file(meta=[]), "no table object"),
    ],
)
def test_a_hostile_cached_table_is_one_line(tmp_path, data, why):
    path = tmp_path / "x.stimulus"
    path.write_bytes(data)
    with pytest.raises(VibrotexError) as exc:
        stimuli._load_table(path)
    assert why in exc.value.message and "\n" not in exc.value.message
    assert "corrupt cached display table" in exc.value.message
