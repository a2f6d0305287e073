"""The provenance line every file we write starts with (a CSV comment, a ``.npy`` field title).

``vibrotex <version> kind=... n=... dx_um=... unit=... name=... source=...``: values are
percent-encoded where needed, so :func:`parse_provenance` gives back exactly what
:func:`provenance_line` wrote, and the loaders take the sampling, unit and name from it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING
from urllib.parse import quote, unquote

from experiment.errors import InputError
from experiment.fileio import quote_start

if TYPE_CHECKING:
    from experiment.codec.textures.model import Texture

__all__ = ["parse_provenance", "prov_float", "provenance_line"]


def provenance_line(texture: Texture) -> str:
    """The provenance text we write into every file: ``vibrotex <version> kind=... source=...``.

    Values are percent-encoded where needed (spaces, ``%``, newlines), so the line parses back
    exactly with :func:`parse_provenance`; ``source`` comes last.
    """
    from experiment import __version__

    fields: list[tuple[str, str]] = [("kind", texture.kind), ("n", str(texture.n))]
    if texture.kind == "profile":
        fields.append(("dx_um", repr(float(texture.dx_um))))  # type: ignore[arg-type]
    else:
        fields.append(("rate_hz", repr(float(texture.rate_hz))))  # type: ignore[arg-type]
    fields += [("unit", texture.unit), ("name", texture.name), ("source", texture.source)]
    body = " ".join(f"{k}={quote(v, safe=_QUOTE_SAFE)}" for k, v in fields)
    return f"vibrotex {__version__} {body}"


_QUOTE_SAFE = ":/@+,;=()[]!*'$&"


def parse_provenance(text: str) -> dict[str, str] | None:
    """Parse a line written by :func:`provenance_line` (leading ``#`` allowed); else None."""
    text = text.lstrip("#").strip()
    parts = text.split()
    if len(parts) < 2 or parts[0] != "vibrotex":
        return None
    out = {"vibrotex_version": parts[1]}
    for token in parts[2:]:
        key, sep, value = token.partition("=")
        if sep:
            out[key] = unquote(value)
    return out


def prov_float(prov: dict[str, str] | None, key: str, path: Path) -> float | None:
    """The positive number ``key`` of a parsed provenance line; None when it is not there."""
    if not prov or key not in prov:
        return None
    try:
        value = float(prov[key])
    except ValueError:
        raise InputError(
            f"provenance line: {key}={quote_start(prov[key])} is not a number", path=path
        ) from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(
            f"provenance line: {key}={quote_start(prov[key])} must be positive", path=path
        )
    return value
