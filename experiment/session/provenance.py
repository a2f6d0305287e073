"""Provenance of a session: what it runs with, and whether that changed before a resume.

* :func:`texture_provenance`: the textures (SHA-256 of each file, or of a synthetic
  texture's samples) a session uses, recorded in its metadata;
* :func:`condition_catalogue`: what each condition id of the protocol stands for, recorded so
  that the analysis can check every row against it (:mod:`analysis.consistency`);
* :func:`changed_provenance`: what changed since a session started (``--resume`` refuses it);
* :func:`changed_settings`: how a resume would run the session otherwise than it started
  (its ``--time-scale``, its simulated participant): refused too;
* :func:`protocol_url`: the display a protocol names, confined
  (:mod:`experiment.protocol.sandbox`): a ``wav://`` sink writes inside the data directory.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from experiment.errors import VibrotexError
from experiment.protocol import sandbox
from experiment.session import stimuli as st

__all__ = [
    "changed_protocol",
    "changed_provenance",
    "changed_settings",
    "check_resume_rows",
    "check_rows_on_disk",
    "condition_catalogue",
    "protocol_url",
    "sha256_file",
    "texture_provenance",
]


def sha256_file(path: Any) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def texture_provenance(protocol: Any) -> list[dict[str, str]]:
    """``textures`` of the session metadata: id, source, SHA-256 of the file (or, for a
    synthetic texture, of its samples) and of the loaded samples."""
    textures = []
    for spec in protocol.textures:
        digest = st.texture_digest(protocol.load_texture(spec.id))
        file_sha = sha256_file(spec.file) if spec.file is not None else digest
        textures.append(
            {"id": spec.id, "source": spec.source, "sha256": file_sha, "values_sha256": digest}
        )
    return textures


def condition_catalogue(protocol: Any) -> list[dict[str, Any]]:
    """``conditions`` of the session metadata: what each condition id stands for, so that
    the analysis can check every row against the protocol (issue 10) without the protocol
    module: id, texture, method, levels, shift_db and presentations per session."""
    return [
        {
            "id": c.id,
            "texture": c.texture,
            "method": c.method,
            "levels": c.levels,
            "shift_db": c.shift_db,
            "count": c.count,
        }
        for c in protocol.conditions
    ]


def changed_provenance(protocol: Any, meta: Mapping[str, Any]) -> str | None:
    """What changed since the session of ``meta`` started, or None: a texture (its file's
    bytes, or a synthetic texture's samples) or a threshold-curve file, by SHA-256."""
    specs = {t.id: t for t in getattr(protocol, "textures", ())}  # a threshold task has none
    for rec in meta.get("textures") or []:
        spec = specs.get(rec.get("id"))
        if spec is None:
            return f"texture {rec.get('id')!r} of the session is no longer in the protocol"
        if spec.file is not None:
            try:
                now = sha256_file(spec.file)
            except OSError as exc:
                return f"texture {spec.id!r} ({spec.file}) cannot be read: {exc.strerror}"
        else:
            now = st.texture_digest(protocol.load_texture(spec.id))
        if now != rec.get("sha256"):
            return (
                f"texture {spec.id!r} ({spec.source}) changed since the session started "
                f"(SHA-256 {now[:12]}..., recorded {str(rec.get('sha256'))[:12]}...)"
            )
    from experiment.codec.threshold import curve_sha256
    from experiment.errors import InputError

    for rec in meta.get("curves") or []:  # {role, name, sha256}: experiment.session.curves
        name = rec.get("name", rec.get("file"))
        if name is None:
            continue
        try:
            now = curve_sha256(str(name))
        except InputError as exc:
            return f"threshold curve {name} cannot be read: {exc.message}"
        if now != rec.get("sha256"):
            return f"threshold curve {name} changed since the session started (SHA-256 differs)"
    return None


def changed_protocol(protocol: Any, meta: Mapping[str, Any]) -> str | None:
    """Why the session of ``meta`` cannot be resumed with ``protocol``: it started with
    another protocol file (by SHA-256); else None (also for no metadata: the resume then
    says what is missing)."""
    if meta and (meta.get("protocol") or {}).get("sha256") != protocol.sha256:
        return "the protocol file changed since this session started (SHA-256 differs)"
    return None


#: The flag that sets each field of a simulated participant's record, for the refusal.
_OBSERVER_FLAGS = {"curve": "--observer-curve", "seed": "observer seed"}


def _first_difference(was: Any, now: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The dotted path of the first field where two JSON values differ ("" for the values
    themselves) and its two values, or None when they are equal."""
    if isinstance(was, dict) and isinstance(now, dict):
        for key in sorted({*was, *now}, key=str):
            found = _first_difference(was.get(key), now.get(key), f"{path}.{key}" if path else key)
            if found is not None:
                return found
        return None
    return None if was == now else (path, was, now)


def changed_settings(
    meta: Mapping[str, Any], time_scale: float, observer: Mapping[str, Any] | None
) -> str | None:
    """How a resume with ``time_scale`` and the simulated participant ``observer`` (its
    metadata record, None for a person) would run the session of ``meta`` otherwise than
    it started, or None.

    A session is one run at one time scale: a resume at another would present its trials
    with other durations (a dry run's ``--time-scale 0.01`` continuing a real session), and
    one simulated participant answers it throughout (its model, seed and curve). Where the
    session was answered by a person, or its record is older than the field, nothing is
    compared.
    """
    was = meta.get("time_scale")
    if isinstance(was, (int, float)) and not isinstance(was, bool) and was != time_scale:
        return (
            f"the session ran at --time-scale {was:g}; resuming it at {time_scale:g} would "
            f"change its timing mid-session; resume with --time-scale {was:g}"
        )
    old = (meta.get("responses") or {}).get("observer")
    if observer is None or not isinstance(old, dict):
        return None
    found = _first_difference(
        json.loads(json.dumps(old, default=str)),
        json.loads(json.dumps(dict(observer), default=str)),
    )
    if found is None:
        return None
    field, recorded, given = found
    flag = _OBSERVER_FLAGS.get(field.rsplit(".", 1)[-1])
    how = f"resume with the session's {flag}" if flag else "resume with the session's settings"
    return (
        f"the simulated participant differs from the session's ({field}: {recorded!r} "
        f"recorded, {given!r} now); {how}"
    )


def protocol_url(proto: Any, data_dir: str) -> str:
    """The display URL of a protocol, confined (:mod:`experiment.protocol.sandbox`).

    A ``wav://`` sink's path is made absolute inside the data directory and its trajectory
    inside the protocol's roots; other URLs are checked again and returned as written.
    ``proto`` is a rating :class:`Protocol` or a threshold protocol (its folder is its root).
    """
    url = str(proto.display.get("url", "loop://")).strip()
    problem = sandbox.url_problem(url)
    if problem:
        raise VibrotexError(f"display.url: {problem}")
    if not url.lower().startswith("wav://"):
        return url
    traj = sandbox.wav_trajectory(url)
    traj_path = None
    if traj is not None:
        roots = getattr(proto, "roots", None) or (
            (Path(proto.path).resolve().parent,) if getattr(proto, "path", None) else ()
        )
        base = roots[0] if roots else Path(".").resolve()
        traj_path, inside = sandbox.confine(traj, base, roots[1:])
        if not inside:
            raise VibrotexError(f"display.url: trajectory {sandbox.outside_message(traj, base)}")
    try:
        return sandbox.wav_in_data_dir(url, Path(data_dir), traj_path)
    except ValueError as exc:
        raise VibrotexError(f"display.url: {exc}") from None


def check_resume_rows(
    rows: Sequence[Mapping[str, str]], plan: Any, next_session: int | None = None
) -> None:
    """Refuse a resume whose rows on disk are not trials of this schedule (``plan``, a
    :class:`~experiment.session.plan.SessionPlan`): the protocol, textures or codec changed."""
    how = (
        "start a new session instead"
        if next_session is None
        else (f"start a new session with --session {next_session}")
    )
    by_no = {int(t["trial"]): t for t in plan.trials}
    for r in rows:
        t = by_no.get(int(r["trial"]))
        if t is None or any(
            str(r[k]) != str(t[k]) for k in ("condition", "stimulus_a", "pair_order", "repetition")
        ):
            raise VibrotexError(
                f"trial {r['trial']} on disk does not match the schedule (condition "
                f"{r['condition']!r}); the protocol, textures, codec or vibrotex's schedule "
                f"changed since the session started, so it cannot be resumed exactly; {how}"
            )


def check_rows_on_disk(
    storage: Any,
    key: tuple[str, str, int],
    parse: Callable[..., Mapping[str, Any]],
    plan: Any = None,
) -> None:
    """Refuse a resume from rows that are not valid records (``parse``: the session kind's
    row parser; an edited cell, a status the schema does not know), read without changing
    anything (:meth:`~experiment.session.storage.Storage.rows_on_disk`; ``key`` is study,
    participant and session): the queue of the resumed session is a function of these rows.
    With the rating session's ``plan``, also a trial twice and a row not of its schedule."""
    from experiment.session.records import identity_errors

    rows = storage.rows_on_disk(*key)
    name = storage.paths(*key).data.name
    where = [f"{name}:{i + 2}" for i in range(len(rows))]
    nxt = storage.next_free_session(key[0], key[1])
    how = f"restore the file, or start a new session with --session {nxt}"
    try:
        typed = [parse(r, where=w) for r, w in zip(rows, where, strict=True)]
    except VibrotexError as exc:
        raise VibrotexError(
            f"{exc.message}; the session cannot be resumed from it: {how}"
        ) from None
    if plan is None:
        return
    problems = identity_errors(typed, where)
    if problems:
        raise VibrotexError(f"{problems[0]}; the session cannot be resumed from it: {how}")
    check_resume_rows(rows, plan, nxt)
