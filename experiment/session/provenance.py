"""Provenance of a session: what it runs with, and whether that changed before a resume.

* :func:`texture_provenance`: the textures (SHA-256 of each file, or of a synthetic
  texture's samples) a session uses, recorded in its metadata;
* :func:`condition_catalogue`: what each condition id of the protocol stands for, recorded so
  that the analysis can check every row against it (:mod:`analysis.consistency`);
* :func:`changed_provenance`: what changed since a session started (``--resume`` refuses it);
* :func:`protocol_url`: the display a protocol names, confined
  (:mod:`experiment.protocol.sandbox`): a ``wav://`` sink writes inside the data directory.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from experiment.errors import VibrotexError
from experiment.protocol import sandbox
from experiment.session import stimuli as st

__all__ = [
    "changed_provenance",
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
    specs = {t.id: t for t in protocol.textures}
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
