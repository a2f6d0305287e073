"""Stimuli: encode exactly what a schedule uses, once, and cache it on disk.

Every stimulus is a texture encoded with one set of codec parameters
(:class:`experiment.codec.pipeline.CodecParams`): the reference (method ``none``: the
in-band DCT components as float64, a band-limited float64 file, not 16-bit samples) and each
compressed variant of Okamoto and Yamada (IEEE ToH 6(1), 2013). Its id
is a content hash::

    id = sha256(texture digest, canonical JSON of the codec parameters,
                experiment.CODEC_VERSION, display_table.TABLE_VERSION)[:16 hex]

where the texture digest is SHA-256 of the texture's kind, sampling interval and float64
samples, and a threshold curve given as a file enters by the SHA-256 of its bytes. The id
is the cache key and the ``stimulus_a``/``stimulus_b`` of trial records.

Cache layout (``$VIBROTEX_CACHE``, else ``~/.cache/vibrotex/stimuli``)::

    <cache>/<id[:2]>/<id>.vtc         the encoded bitstream (experiment.codec.pipeline)
    <cache>/<id[:2]>/<id>.stimulus    a first line "vibrotex-stimulus/3"; the entry as one
                                      JSON line: parameters, compression statistics (with the
                                      ST-SIM and SPQI of the decoded stimulus), provenance, the
                                      display table's fields (experiment.display.table) and the
                                      SHA-256 of the .vtc and of the heights; then the table's
                                      int16 heights, little-endian

Each file is written to a temporary name and renamed into place, the ``.stimulus`` last; an
entry whose checksums do not match (or that has no ``.stimulus``) is encoded again, so a
crash never leaves an entry that is used half-written. Two files an entry, not three: a file
created on ext4 costs about a fifth of the DCT of a 20,000-sample texture.
New entries are written in batches (up to :data:`BATCH_ENTRIES` entries or
:data:`BATCH_BYTES` bytes) made durable by one filesystem sync per batch
(:func:`experiment.fileio.write_batch`) rather than one fsync per file: the fsyncs were most
of a cold preparation (issue 14), and the checksums make them unnecessary for correctness.
A second :func:`prepare` finds every entry and recomputes nothing.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from experiment import CODEC_VERSION
from experiment.errors import VibrotexError
from experiment.fileio import read_bounded, write_batch
from experiment.protocol.model import Condition, Protocol

__all__ = [
    "Stimulus",
    "default_cache_dir",
    "params_digest",
    "prepare",
    "provenance",
    "sizes",
    "stimulus_id",
    "stimulus_ids",
    "texture_digest",
    "used_conditions",
]

ENTRY_FORMAT = "vibrotex-stimulus/3"  # 3: the entry and its display table in one file
#: Version of the figures an entry's ``stats`` hold (the stimulus id covers the bytes only):
#: an entry of another version is built again. 2: the paper accounting counts a
#: truncation against the in-band components (:func:`experiment.codec.pipeline.paper_ratio`).
STATS_VERSION = 2


def default_cache_dir() -> Path:
    """``$VIBROTEX_CACHE`` if set, else ``~/.cache/vibrotex/stimuli``."""
    env = os.environ.get("VIBROTEX_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "vibrotex" / "stimuli"


def texture_digest(texture: Any) -> str:
    """SHA-256 (hex) of a texture's kind, sampling and float64 samples (little-endian)."""
    h = hashlib.sha256()
    h.update(f"{texture.kind}|dx_um={texture.dx_um!r}|rate_hz={texture.rate_hz!r}|".encode())
    h.update(np.ascontiguousarray(texture.values, dtype="<f8").tobytes())
    return h.hexdigest()


def _curve_token(curve: str) -> str:
    p = Path(curve)
    if p.is_absolute() and p.is_file():
        return "sha256:" + hashlib.sha256(p.read_bytes()).hexdigest()
    return curve


def params_digest(codec_kwargs: Mapping[str, Any]) -> str:
    """Canonical JSON of codec parameters (curve files by content), for hashing."""
    d = dict(codec_kwargs)
    d["curve"] = _curve_token(str(d.get("curve", "")))
    if d.get("velocity_range_mm_s") is not None:
        d["velocity_range_mm_s"] = [float(v) for v in d["velocity_range_mm_s"]]
    return json.dumps(d, sort_keys=True, separators=(",", ":"))


def stimulus_id(tex_digest: str, codec_kwargs: Mapping[str, Any]) -> str:
    """Content-hash id (16 hex digits) of a texture encoded with these parameters."""
    from experiment.display.table import TABLE_VERSION

    text = (
        f"{tex_digest}\n{params_digest(codec_kwargs)}\ncodec={CODEC_VERSION}\ntable={TABLE_VERSION}"
    )
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def stimulus_ids(
    protocol: Protocol, digests: Mapping[str, str] | None = None
) -> dict[str, tuple[str, str]]:
    """Condition id -> (reference id, compressed id); loads each texture once (``digests``:
    texture id -> :func:`texture_digest`, when the caller has them already)."""
    if digests is None:
        digests = _digests(protocol)
    out = {}
    for c in protocol.conditions:
        d = digests[c.texture]
        out[c.id] = (stimulus_id(d, c.reference_codec), stimulus_id(d, c.codec))
    return out


def _digests(protocol: Protocol) -> dict[str, str]:
    return {t.id: texture_digest(protocol.load_texture(t.id)) for t in protocol.textures}


def provenance(protocol: Protocol) -> dict[str, Any]:
    """Session-metadata fields that come from the protocol (``session.schema.json``).

    ``protocol`` (file, sha256, study_version), ``textures`` (id, source, sha256 of the file
    or of the synthetic samples, values_sha256), ``codec_version``, ``seed``, ``analysis``.
    """
    textures = []
    for t in protocol.textures:
        values = texture_digest(protocol.load_texture(t.id))
        digest = hashlib.sha256(t.file.read_bytes()).hexdigest() if t.file else values
        textures.append({"id": t.id, "source": t.source, "sha256": digest, "values_sha256": values})
    return {
        "protocol": {
            "file": str(protocol.path),
            "sha256": protocol.sha256,
            "study_version": str(protocol.data["study"]["version"]),
        },
        "textures": textures,
        "codec_version": CODEC_VERSION,
        "seed": protocol.seed,
        "analysis": dict(protocol.analysis),
    }


def used_conditions(trials: Iterable[Any]) -> list[str]:
    """Distinct condition ids of a schedule, in first-use order."""
    seen: dict[str, None] = {}
    for t in trials:
        seen.setdefault(t["condition"] if isinstance(t, Mapping) else t.condition, None)
    return list(seen)


@dataclass(frozen=True)
class Stimulus:
    """A prepared stimulus in the cache.

    Attributes
    ----------
    id : str
        Content hash (cache key).
    texture_id : str
        Protocol texture id.
    params : dict
        ``CodecParams`` keyword arguments.
    stats : dict
        ``CompressionStats.as_dict()`` of the encoding (``paper_ratio``, bytes ...).
    vtc_path, table_path : Path
        The cached ``.vtc`` bitstream, and the ``.stimulus`` file that holds the entry and
        its display table.
    computed : bool
        True if this call encoded it, False if it came from the cache.
    """

    id: str
    texture_id: str
    params: dict[str, Any] = field(compare=False)
    stats: dict[str, Any] = field(compare=False)
    vtc_path: Path = Path()
    table_path: Path = Path()
    computed: bool = False

    @property
    def is_reference(self) -> bool:
        """True for the uncompressed (method ``none``) reference."""
        return self.params["method"] == "none"

    @property
    def data_size_ratio(self) -> float:
        """Compressed / original size in the paper's accounting (1 for the reference)."""
        r = self.stats.get("paper_ratio")
        return 1.0 if r is None else float(r)

    @cached_property
    def texture(self) -> Any:
        """The decoded texture (:class:`experiment.codec.textures.Texture`)."""
        from experiment.codec.pipeline import decode

        # our own cache entry, checked against its SHA-256 when prepared: not bounded by the
        # expansion limit for files of unknown origin (a texture truncated to its mean is a
        # header of ~170 bytes whatever its length)
        data = read_bounded(self.vtc_path, MAX_CACHE_FILE_BYTES, follow_symlinks=False)
        return decode(data, source=str(self.vtc_path), max_expansion=None).texture

    @cached_property
    def table(self) -> Any:
        """The display table (:class:`experiment.display.table.DisplayTable`)."""
        return _load_table(self.table_path)


# --------------------------------------------------------------------------- cache files


#: The fields of a display table in its entry's ``"table"`` object, and their types.
_TABLE_FIELDS = {"n": int, "dx_um": float, "um_per_count": float, "offset_um": float, "name": str}
#: First line of a ``.stimulus`` file (the entry format, then a newline).
ENTRY_MAGIC = (ENTRY_FORMAT + "\n").encode("ascii")


def _table_head(table: Any) -> dict[str, Any]:
    """A display table's fields but its heights: sample count, grid, scale, offset, name and
    derivation (floats as JSON numbers: their shortest exact repr)."""
    return {
        "n": int(table.n),
        "dx_um": float(table.dx_um),
        "um_per_count": float(table.um_per_count),
        "offset_um": float(table.offset_um),
        "name": str(table.name),
        "meta": table.meta,
    }


def _entry_bytes(entry: dict[str, Any], heights: bytes) -> bytes:
    """The ``.stimulus`` file of an entry: :data:`ENTRY_MAGIC`, the entry as one JSON line
    (the display table's fields under ``"table"``, the SHA-256 of the heights and of the
    ``.vtc``), then the table's int16 heights, little-endian."""
    line = json.dumps(entry, default=_json_default)  # one line: json's C encoder
    return b"".join((ENTRY_MAGIC, line.encode("utf-8"), b"\n", heights))


def _split_entry(data: bytes) -> tuple[dict[str, Any], memoryview]:
    """The entry and the heights' bytes of a ``.stimulus`` file; ValueError naming what is
    wrong (the JSON line is read within :data:`MAX_ENTRY_JSON_BYTES`)."""
    if not data.startswith(ENTRY_MAGIC):
        raise ValueError(f"not a {ENTRY_FORMAT} entry")
    start = len(ENTRY_MAGIC)
    end = data.find(b"\n", start, start + MAX_ENTRY_JSON_BYTES)
    if end < 0:
        raise ValueError("no entry line")
    try:
        entry = json.loads(data[start:end])
    except RecursionError:  # "[[[[..." a megabyte deep: not ours
        raise ValueError("the entry line nests too deeply") from None
    if not isinstance(entry, dict):
        raise ValueError("the entry line is not an object")
    return entry, memoryview(data)[end + 1 :]


def _table_of_entry(entry: dict[str, Any], body: memoryview) -> Any:
    """The :class:`~experiment.display.table.DisplayTable` of an entry and its heights;
    ValueError (or InputError from the table's own checks) naming what is wrong."""
    from experiment.display.table import DisplayTable

    head = entry.get("table")
    if not isinstance(head, dict) or not isinstance(head.get("meta"), dict):
        raise ValueError("the entry has no table object")
    for key, kind in _TABLE_FIELDS.items():
        value = head.get(key)
        if isinstance(value, bool) or not isinstance(
            value, (int, float) if kind is float else kind
        ):
            raise ValueError(f"table field {key!r} is missing or not a {kind.__name__}")
    if not math.isfinite(head["offset_um"]):
        raise ValueError("table field 'offset_um' is not finite")
    if len(body) != 2 * head["n"]:
        raise ValueError(f"{len(body)} bytes of heights for n={head['n']}")
    return DisplayTable(
        heights=np.frombuffer(body, "<i2").astype(np.int16),
        dx_um=float(head["dx_um"]),
        um_per_count=float(head["um_per_count"]),
        offset_um=float(head["offset_um"]),
        name=head["name"],
        meta=head["meta"],
    )


def _load_table(path: Path) -> Any:
    data = read_bounded(path, MAX_CACHE_FILE_BYTES, follow_symlinks=False)
    try:
        return _table_of_entry(*_split_entry(data))
    except (ValueError, VibrotexError) as exc:
        why = exc.message if isinstance(exc, VibrotexError) else str(exc)
        raise VibrotexError(f"corrupt cached display table ({why}); delete it", path=path) from None


def _entry_paths(cache: Path, sid: str) -> tuple[Path, Path]:
    d = cache / sid[:2]
    return d / f"{sid}.vtc", d / f"{sid}.stimulus"


#: Largest cache file read back (a display table of a long texture is a few MB; an entry's
#: line a few kB). A larger one is not ours: the entry is built again.
MAX_CACHE_FILE_BYTES = 1 << 30
MAX_ENTRY_JSON_BYTES = 1 << 20


def _read_entry(sid: str, paths: tuple[Path, Path]) -> dict[str, Any] | None:
    """The cache entry ``sid`` (its ``.vtc`` and ``.stimulus``, :func:`_entry_paths`) if its
    files are whole and ours, else None (built again).

    Each file is read as the analysis reads data files (:func:`experiment.fileio.read_bounded`:
    no symbolic links, regular files only, never more than a bound): the ``.vtc`` no larger
    than the entry records, so a cache folder someone else can write cannot make a session
    read a FIFO, a device or a file elsewhere. The heights must match the SHA-256 the entry
    line records, and the ``.vtc`` its own."""
    vtc, path = paths
    if not (path.is_file() and vtc.is_file()):
        return None
    try:
        entry, body = _split_entry(read_bounded(path, MAX_CACHE_FILE_BYTES, follow_symlinks=False))
    except (VibrotexError, ValueError):
        return None
    if entry.get("format") != ENTRY_FORMAT or entry.get("id") != sid:
        return None
    if entry.get("stats_version", 1) != STATS_VERSION:  # figures of an older definition
        return None
    if hashlib.sha256(body).hexdigest() != entry.get("table_sha256"):
        return None
    n_vtc = entry.get("vtc_bytes")
    if not isinstance(n_vtc, int) or isinstance(n_vtc, bool) or not 0 <= n_vtc:
        return None
    try:
        data = read_bounded(vtc, min(n_vtc, MAX_CACHE_FILE_BYTES), follow_symlinks=False)
    except VibrotexError:
        return None
    if hashlib.sha256(data).hexdigest() != entry.get("vtc_sha256"):
        return None
    return entry


@dataclass
class _Built:
    """One cache entry computed in memory, not yet written (:func:`_build_entry`)."""

    sid: str
    entry: dict[str, Any]
    vtc: bytes
    heights: bytes  # the display table's, little-endian int16
    paths: tuple[Path, Path] | None = None  # the .vtc and .stimulus: set by prepare
    # until scored (:func:`_score_batch`): the file's parts (header, in-band spectrum, side
    # information) to decode, and the dicts its ST-SIM and SPQI go into (the entry's stats,
    # the Stimulus's copy)
    parts: tuple[Any, Any, Any] | None = None
    velocity_mm_s: float = 0.0
    stats: list[dict[str, Any]] = field(default_factory=list)

    @property
    def nbytes(self) -> int:
        """Its bytes in memory until written, the decoded signal it is scored by included
        (8 N bytes, decoded with its batch)."""
        pending = 8 * self.parts[0].n if self.parts is not None else 0
        return len(self.vtc) + len(self.heights) + pending


class _Shared:
    """What the stimuli of one :func:`prepare` share, computed once: each texture's digest
    and forward transform (:class:`experiment.codec.spectra.TextureSpectra`) and, per
    texture and scene velocity, the reference half of the quality metrics
    (:class:`experiment.codec.scorer.Scorer`)."""

    def __init__(self, protocol: Protocol, digests: Mapping[str, str] | None = None) -> None:
        self.protocol = protocol
        self._digests: dict[str, str] = dict(digests or {})
        self._scorers: dict[tuple[str, float], Any] = {}
        self._spectra: dict[str, Any] = {}

    def spectra(self, texture_id: str) -> Any:
        if texture_id not in self._spectra:
            from experiment.codec.spectra import TextureSpectra

            self._spectra[texture_id] = TextureSpectra(self.protocol.load_texture(texture_id))
        return self._spectra[texture_id]

    def digest(self, texture_id: str) -> str:
        if texture_id not in self._digests:
            self._digests[texture_id] = texture_digest(self.protocol.load_texture(texture_id))
        return self._digests[texture_id]

    def scorer(self, texture_id: str, velocity_mm_s: float) -> Any:
        from experiment.codec.scorer import Scorer

        key = (texture_id, float(velocity_mm_s))
        if key not in self._scorers:
            self._scorers[key] = Scorer(self.protocol.load_texture(texture_id), velocity_mm_s)
        return self._scorers[key]


def table_of_parts(parts: tuple[Any, Any, Any], params: Any, sid: str) -> Any:
    """The display table of stimulus ``sid``: straight from its in-band spectrum to the
    display's grid for the scene of its codec parameters (one inverse DCT of the table's
    size, :func:`experiment.display.table.table_from_parts`)."""
    from experiment.display.table import table_from_parts

    v_min, v_max = params.velocities
    return table_from_parts(
        *parts,
        refresh_hz=params.refresh_hz,
        v_min_mm_s=v_min,
        v_max_mm_s=v_max,
        band_hz=params.skin_limit_hz if params.skin_limit_hz is not None else 1000.0,
        name="decoded",
        source=sid,
    )


def _build_entry(
    protocol: Protocol, sid: str, texture_id: str, kwargs: dict, shared: _Shared | None = None
) -> _Built:
    """Encode and tabulate one stimulus; nothing is written, and its quality metrics are
    left to :func:`_score_batch` (the file's parts travel in the result)."""
    from experiment.codec.pipeline import CodecParams, encode

    shared = shared if shared is not None and shared.protocol is protocol else _Shared(protocol)
    params = CodecParams(**kwargs)
    texture = protocol.load_texture(texture_id)
    enc = encode(texture, params, shared.spectra(texture_id))
    # the file's parts as the encoder holds them: the header, the in-band spectrum and the
    # side information that decode_parts(enc.data) gives bit for bit (tests/test_decoder_parts;
    # tests/test_stimuli checks the cached tables against those of the decoded files), so
    # nothing is parsed
    parts = (enc.header, enc.spectrum, enc.side)
    table = table_of_parts(parts, params, sid)
    stats = enc.stats.as_dict() | _unscored(params)
    heights = np.ascontiguousarray(table.heights, dtype="<i2").tobytes()
    from experiment import __version__

    entry = {
        "format": ENTRY_FORMAT,
        "id": sid,
        "texture": texture_id,
        "texture_source": protocol.texture_spec(texture_id).source,
        "texture_sha256": shared.digest(texture_id),
        "params": params.as_dict(),
        "codec_version": CODEC_VERSION,
        "stats_version": STATS_VERSION,
        "vibrotex_version": __version__,
        "stats": stats,
        "vtc_bytes": len(enc.data),
        "vtc_sha256": hashlib.sha256(enc.data).hexdigest(),
        "table_sha256": hashlib.sha256(heights).hexdigest(),
        "table": _table_head(table),  # its sample count is "n"; its size 2 n bytes
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if params.method == "none" or not _scored():  # nothing to score
        return _Built(sid, entry, enc.data, heights)
    return _Built(
        sid,
        entry,
        enc.data,
        heights,
        parts=parts,
        velocity_mm_s=params.velocity_mm_s,
        stats=[stats],
    )


def _score_batch(shared: _Shared, texture_ids: Mapping[str, str], built: list[_Built]) -> None:
    """Fill in ST-SIM and SPQI of the built entries still unscored: their files decoded
    together (:func:`experiment.codec.decoder.decoded_many`), then those of one texture and
    scene velocity scored in one :meth:`~experiment.codec.scorer.Scorer.score_many` call
    (the numbers of :func:`experiment.codec.metrics.objective_quality` for each, computed
    together)."""
    from experiment.codec.decoder import decoded_many

    todo = [(b, b.parts) for b in built if b.parts is not None]
    decoded = decoded_many([parts for _, parts in todo]) if todo else []
    groups: dict[tuple[str, float], list[tuple[_Built, Any]]] = {}
    for (b, _), dec in zip(todo, decoded, strict=True):
        groups.setdefault((texture_ids[b.sid], b.velocity_mm_s), []).append((b, dec.texture))
    for (tex, velocity), group in groups.items():
        scores = shared.scorer(tex, velocity).score_many([t for _, t in group])
        for (b, _), q in zip(group, scores, strict=True):
            for stats in b.stats:
                stats.update(q.as_dict())
            b.parts = None


def _write_entries(cache: Path, built: list[_Built]) -> None:
    """Write a batch of entries and make it durable with one sync
    (:func:`experiment.fileio.write_batch`): every ``.vtc`` first, then the ``.stimulus``
    files whose entry line names their SHA-256. Until the sync a crash may leave an entry
    whose files did not all reach the disk; :func:`_read_entry` then finds a checksum that
    does not match (or no ``.stimulus``) and the entry is encoded again."""
    vtcs: list[tuple[Path, bytes]] = []
    entries: list[tuple[Path, bytes]] = []
    for b in built:
        assert b.paths is not None  # prepare sets them when it builds the entry
        vtc, path = b.paths
        vtcs.append((vtc, b.vtc))
        entries.append((path, _entry_bytes(b.entry, b.heights)))
    try:
        write_batch(vtcs + entries)
    except VibrotexError as exc:
        raise VibrotexError(f"cannot write the stimulus cache: {exc.message}", path=cache) from None


#: A batch of new cache entries is written and synced once it holds this many entries or
#: bytes (and at the end of :func:`prepare`): one sync per batch, memory bounded.
BATCH_ENTRIES = 64
BATCH_BYTES = 64 * 2**20


def _scored() -> bool:
    """True if the quality metrics can be computed (the optional extra vibrotex[metrics])."""
    from experiment.codec.metrics import available

    return available()


def _unscored(params: Any) -> dict[str, Any]:
    """ST-SIM and SPQI before scoring: 1 and None for the uncompressed reference (its own
    texture: a score of 1 says nothing), None for a variant until :func:`_score_batch`
    scores it against its texture (and for good without the optional extra
    vibrotex[metrics], or where the signal is too short to score)."""
    return {"stsim": 1.0 if params.method == "none" else None, "spqi": None}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    return str(o)


def prepare(
    protocol: Protocol,
    conditions_used: Iterable[str] | None = None,
    cache_dir: str | Path | None = None,
    *,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict[str, Stimulus]:
    """Encode (or find in the cache) every stimulus the given conditions use.

    Parameters
    ----------
    protocol : Protocol
    conditions_used : iterable of str, optional
        Condition ids (e.g. :func:`used_conditions` of a schedule); default: all of the
        protocol's conditions. For each, the texture's reference and its compressed
        variant are prepared (a control needs the reference only).
    cache_dir : path, optional
        Default :func:`default_cache_dir`.
    progress : callable, optional
        Called as ``progress(done, total, stimulus_id)`` after each stimulus.

    Returns
    -------
    dict
        Stimulus id -> :class:`Stimulus`, references and variants alike.
    """
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VibrotexError(
            f"cannot create the stimulus cache: {exc.strerror}", path=cache
        ) from None
    wanted = (
        list(conditions_used)
        if conditions_used is not None
        else [c.id for c in protocol.conditions]
    )
    digests = _digests(protocol)  # each texture hashed once: for the ids and the entries
    ids = stimulus_ids(protocol, digests)
    jobs: dict[str, tuple[str, dict[str, Any]]] = {}
    for cid in wanted:
        cond: Condition = protocol.condition(cid)
        ref, comp = ids[cid]
        jobs.setdefault(ref, (cond.texture, cond.reference_codec))
        jobs.setdefault(comp, (cond.texture, cond.codec))
    out: dict[str, Stimulus] = {}
    pending: list[_Built] = []
    shared = _Shared(protocol, digests)
    texture_of = {sid: tex for sid, (tex, _) in jobs.items()}

    def flush(batch: list[_Built]) -> None:
        _score_batch(shared, texture_of, batch)  # before writing: each entry whole
        _write_entries(cache, batch)

    try:
        for i, (sid, (tex, kwargs)) in enumerate(jobs.items(), start=1):
            vtc, table = paths = _entry_paths(cache, sid)
            entry = _read_entry(sid, paths)
            computed = entry is None
            if entry is None:
                pending.append(_build_entry(protocol, sid, tex, kwargs, shared))
                pending[-1].paths = paths
                entry = pending[-1].entry
            stats = dict(entry["stats"])
            out[sid] = Stimulus(sid, tex, dict(kwargs), stats, vtc, table, computed)
            if computed and pending[-1].parts is not None:
                pending[-1].stats.append(stats)  # scored with its batch
            if pending and (
                len(pending) >= BATCH_ENTRIES or sum(b.nbytes for b in pending) >= BATCH_BYTES
            ):
                batch, pending = pending, []
                flush(batch)
            if progress is not None:
                progress(i, len(jobs), sid)
    except BaseException:
        # keep what was built when a later stimulus fails; the first error is the one raised
        if pending:
            with contextlib.suppress(VibrotexError):
                flush(pending)
        raise
    if pending:
        flush(pending)
    return out


def sizes(stimuli: Mapping[str, Stimulus]) -> dict[str, float]:
    """Stimulus id -> data-size ratio (paper accounting), for ``build_schedule(sizes=...)``."""
    return {sid: s.data_size_ratio for sid, s in stimuli.items()}
