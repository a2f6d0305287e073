"""Stimuli: exactly what the schedule uses, encoded once, cached by content hash."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

import experiment
from experiment.cli import main
from experiment.codec import metrics
from experiment.codec.pipeline import CodecParams, decode, encode
from experiment.protocol.model import load_protocol, loads_protocol
from experiment.session import stimuli
from experiment.session.schedule import build_schedule, with_sizes

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "protocols" / "demo.yaml"


@pytest.fixture(scope="module")
def demo():
    return load_protocol(DEMO)


@pytest.fixture(scope="module")
def prepared(demo, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    trials = build_schedule(demo, "P01")
    return cache, trials, stimuli.prepare(demo, stimuli.used_conditions(trials), cache)


def test_prepares_exactly_the_stimuli_the_schedule_uses(prepared):
    _, trials, out = prepared
    used = {t.stimulus_a for t in trials} | {t.stimulus_b for t in trials}
    assert set(out) == used
    assert all(s.computed for s in out.values())
    refs = [s for s in out.values() if s.is_reference]
    assert {s.texture_id for s in refs} == {t.texture for t in trials}
    assert len(refs) == len({t.texture for t in trials})  # one 16-bit reference per texture


def test_second_call_recomputes_nothing(prepared, demo, monkeypatch):
    cache, trials, first = prepared

    def boom(*a, **k):
        raise AssertionError("encoded again")

    monkeypatch.setattr("experiment.codec.pipeline.encode", boom)
    again = stimuli.prepare(demo, stimuli.used_conditions(trials), cache)
    assert set(again) == set(first)
    assert not any(s.computed for s in again.values())


def test_cache_files_and_decoded_content(prepared, demo):
    cache, _, out = prepared
    for sid, s in out.items():
        assert s.vtc_path == cache / sid[:2] / f"{sid}.vtc"
        entry_file = (cache / sid[:2] / f"{sid}.stimulus").read_bytes()
        assert s.table_path == cache / sid[:2] / f"{sid}.stimulus"
        magic, line, _ = entry_file.split(b"\n", 2)
        assert magic == b"vibrotex-stimulus/3"
        meta = json.loads(line)
        assert meta["id"] == sid and meta["codec_version"] == experiment.CODEC_VERSION
        assert meta["stats"] == json.loads(json.dumps(s.stats))  # written once scored
        # independent re-encoding gives the same bytes and the same decoded profile
        enc = encode(demo.load_texture(s.texture_id), CodecParams(**s.params))
        assert enc.data == s.vtc_path.read_bytes()
        np.testing.assert_array_equal(s.texture.values, decode(enc.data).texture.values)
        table = s.table
        assert table.heights.dtype == np.int16 and table.n > 0
        assert table.n * table.dx_um == pytest.approx(s.texture.n * s.texture.dx_um)
        # the table and the scores come from the encoder's parts: they are those of the file
        want = _table_of_file(s.vtc_path.read_bytes(), CodecParams(**s.params), sid)
        assert table.heights.tobytes() == want.heights.tobytes()
        assert (table.dx_um, table.um_per_count, table.offset_um, table.name) == (
            want.dx_um,
            want.um_per_count,
            want.offset_um,
            want.name,
        )
        assert table.meta == json.loads(json.dumps(want.meta, default=str))
        if s.params["method"] != "none" and metrics.available():
            q = metrics.objective_quality(demo.load_texture(s.texture_id), decode(enc.data).texture)
            assert (s.stats["stsim"], s.stats["spqi"]) == (q.stsim, q.spqi)
    assert not list(cache.rglob("*.tmp"))


def _table_of_file(data: bytes, params: CodecParams, sid: str):
    from experiment.codec.decoder import decode_parts

    return stimuli.table_of_parts(decode_parts(data), params, sid)


def test_paper_sizes(prepared):
    _, trials, out = prepared
    for s in out.values():
        if s.is_reference:
            assert s.data_size_ratio == 1.0
        elif s.params["method"] == "linear":  # paper: log2(L)/16
            assert s.data_size_ratio == pytest.approx(math.log2(s.params["levels"]) / 16)
        else:
            assert 0 <= s.data_size_ratio <= 1
    filled = with_sizes(trials, stimuli.sizes(out))
    assert all(t.data_size_ratio is not None for t in filled)


def test_ids_are_content_hashes(demo, tmp_path):
    tex = demo.load_texture("wood")
    kw = demo.condition("wood/linear/L12").codec
    sid = stimuli.stimulus_id(stimuli.texture_digest(tex), kw)
    assert sid == stimuli.stimulus_ids(demo)["wood/linear/L12"][1]
    # any change of texture, parameter or codec version changes the id
    bumped = type(tex)(tex.values + 1e-9, dx_um=tex.dx_um, name=tex.name)
    assert stimuli.stimulus_id(stimuli.texture_digest(bumped), kw) != sid
    assert stimuli.stimulus_id(stimuli.texture_digest(tex), {**kw, "levels": 5}) != sid
    old = experiment.CODEC_VERSION
    try:
        stimuli.CODEC_VERSION = old + "-next"
        assert stimuli.stimulus_id(stimuli.texture_digest(tex), kw) != sid
    finally:
        stimuli.CODEC_VERSION = old
    from experiment.display import table as display_table

    old_t = display_table.TABLE_VERSION
    try:
        display_table.TABLE_VERSION = old_t + "-next"
        assert stimuli.stimulus_id(stimuli.texture_digest(tex), kw) != sid
    finally:
        display_table.TABLE_VERSION = old_t


def test_same_texture_under_another_id_shares_the_cache(tmp_path):
    text = (
        DEMO.read_text()
        .replace("  - id: wood\n", "  - id: oak\n")
        .replace("textures: [wood]", "textures: [oak]")
    )
    a = stimuli.stimulus_ids(load_protocol(DEMO))
    b = stimuli.stimulus_ids(loads_protocol(text))
    assert a["wood/linear/L12"] == b["oak/linear/L12"]


def test_corrupt_entry_is_recomputed(demo, tmp_path):
    out = stimuli.prepare(demo, ["wood/linear/L12"], tmp_path)
    sid = demo.condition("wood/linear/L12")
    comp = stimuli.stimulus_ids(demo)[sid.id][1]
    out[comp].vtc_path.write_bytes(b"garbage")
    again = stimuli.prepare(demo, ["wood/linear/L12"], tmp_path)
    assert again[comp].computed
    assert not [s for k, s in again.items() if k != comp and s.computed]


def test_file_texture_and_curve_file(tmp_path):
    from experiment.codec import textures

    textures.save(textures.synthetic("wood", seed=4, n=4000), tmp_path / "w.csv")
    from experiment.codec.threshold import CURVE_DIR

    curves = sorted(CURVE_DIR.glob("*.csv"))
    assert curves, f"no shipped curve CSV in {CURVE_DIR}"
    (tmp_path / "my-curve.csv").write_bytes(curves[0].read_bytes())
    text = """format: vibrotex-protocol/1
study: {name: filetex}
textures: [{id: w, file: w.csv}]
conditions:
  threshold: {shift_db: [0], curve: my-curve.csv}
design: {repetitions: 1, practice_trials: 0}
randomisation: {seed: 1}
"""
    (tmp_path / "p.yaml").write_text(text)
    proto = load_protocol(tmp_path / "p.yaml")
    out = stimuli.prepare(proto, None, tmp_path / "cache")
    assert len(out) == 2
    prov = stimuli.provenance(proto)
    assert prov["textures"][0]["sha256"] != prov["textures"][0]["values_sha256"]
    # moving the whole study keeps the ids (curve files enter by content)
    moved = tmp_path / "moved"
    moved.mkdir()
    for name in ("w.csv", "my-curve.csv", "p.yaml"):
        (moved / name).write_bytes((tmp_path / name).read_bytes())
    assert stimuli.stimulus_ids(load_protocol(moved / "p.yaml")) == stimuli.stimulus_ids(proto)


def test_provenance_matches_session_schema(demo):
    from experiment import schemas

    prov = stimuli.provenance(demo)
    meta = {
        "study": demo.study,
        "subject": "P01",
        "session": 1,
        **prov,
        "versions": {"vibrotex": experiment.__version__, "python": "3.11"},
        "start_utc": "2026-12-13T16:00:00+00:00",
        "status": "running",
    }
    assert schemas.errors(meta, "session") == []


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("VIBROTEX_CACHE", str(tmp_path / "c"))
    assert stimuli.default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("VIBROTEX_CACHE")
    assert stimuli.default_cache_dir() == Path.home() / ".cache" / "vibrotex" / "stimuli"


def test_prepare_cli_size_table(tmp_path, capsys):
    args = ["protocol", "prepare", str(DEMO), "--cache-dir", str(tmp_path)]
    assert main(args) == 0
    first = capsys.readouterr().out
    assert str(tmp_path) in first and "encoded now" in first
    assert main(args) == 0
    second = capsys.readouterr().out
    n = int(re.search(r"(\d+) stimuli \((\d+) encoded now", first).group(2))
    assert n > 0 and f"(0 encoded now, {n} from the cache)" in second


def test_an_entry_of_older_statistics_is_built_again(demo, tmp_path):
    """The id covers the bytes, not the figures: an entry whose stats were computed by an
    older definition (the paper accounting of a truncation changed in stats version 2) was
    served from the cache with its old data_size_ratio, and the demo's tables with it."""
    cache = tmp_path / "cache"
    first = stimuli.prepare(demo, None, cache)
    sid = next(s.id for s in first.values() if s.params["method"] == "threshold")
    path = next(cache.rglob(f"{sid}.stimulus"))
    data = path.read_bytes()
    head, rest = data.split(b"\n", 1)
    line, heights = rest.split(b"\n", 1)
    entry = json.loads(line)
    assert entry["stats_version"] == stimuli.STATS_VERSION
    del entry["stats_version"]  # as version 1 wrote it
    entry["stats"]["paper_ratio"] = 0.0083
    path.write_bytes(head + b"\n" + json.dumps(entry).encode() + b"\n" + heights)
    again = stimuli.prepare(demo, None, cache)
    assert again[sid].computed and again[sid].data_size_ratio == first[sid].data_size_ratio
    assert not any(s.computed for k, s in again.items() if k != sid)
