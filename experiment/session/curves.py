"""The threshold curves a session uses, with their digests (``curves`` in the metadata).

A session's results rest on its curves: the codec's threshold truncation (``codec.curve``, a
method's ``curve``), the simulated participant's (``--observer-curve``), a threshold task's
prior. Each is recorded with the SHA-256 of its CSV file (a shipped curve's own file for a
name), so a curve changed later cannot pass for the one the session used.
"""

from __future__ import annotations

from typing import Any

from experiment.session.observer import ObserverParams

__all__ = ["curve_entry", "observer_params", "session_curves"]


def curve_entry(role: str, curve: str) -> dict[str, str]:
    """A ``curves`` entry of the session metadata: role, name or path, SHA-256, source."""
    from experiment.codec.threshold import curve_sha256, load_curve

    return {
        "role": role,
        "name": str(curve),
        "sha256": curve_sha256(curve),
        "source": load_curve(curve).source,
    }


def observer_params(opts: Any) -> ObserverParams:
    """The rating model's parameters: its threshold curve is ``--observer-curve`` if given."""
    return ObserverParams(curve=opts.observer_curve) if opts.observer_curve else ObserverParams()


def session_curves(protocol: Any, opts: Any) -> list[dict[str, str]]:
    """The curves a rating session uses (its threshold conditions', the simulated
    participant's), each with the SHA-256 of its file (``curves`` in the metadata)."""
    names = dict.fromkeys(
        str(c.codec["curve"]) for c in protocol.conditions if c.method.startswith("threshold")
    )
    out = [curve_entry("codec", name) for name in names]
    if opts.responses == "simulated":
        out.append(curve_entry("observer", observer_params(opts).curve))
    return out
