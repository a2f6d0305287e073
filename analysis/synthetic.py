"""Synthetic datasets with planted effects, for the tests and the analysis benchmark.

A planted study fixes, per texture x method, which levels feel the same as the reference
(effect 0) and which do not (effect ``shift`` scale points). Each participant has an
offset (their use of the scale), and each rating is the rounded, clipped sum of reference
level, effect, offset and Gaussian noise: ``clip(round(base + effect + u_i + e_ij), 0, 3)``.
The acceptable level is then known by construction: the most compressed level whose
effect, and that of every milder level, is 0.

Records go through :mod:`experiment.session.records` and are written by
:class:`experiment.session.storage.Storage` (the session runner's storage), so the analysis reads
exactly what a real session writes.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "WOOD_DIRECTION",
    "PlantedMethod",
    "planted_records",
    "write_dataset",
    "paper_like_design",
    "session_metadata",
]

_LABELS = ("same", "probably same", "probably different", "different")


@dataclass(frozen=True)
class PlantedMethod:
    """One texture x method with its levels and the planted effect of each.

    ``levels`` holds ``(levels, shift_db, data_size_ratio, effect)`` per level.
    """

    texture: str
    method: str
    levels: tuple[tuple[int | None, float | None, float, float], ...]


def _condition_id(texture: str, method: str, levels: int | None, shift: float | None) -> str:
    if method == "none":
        return f"{texture}/none"
    if method in ("linear", "log"):
        return f"{texture}/{method}/L{levels}"
    if method == "threshold":
        return f"{texture}/threshold/b{shift:g}"
    return f"{texture}/{method}/b{shift:g}-L{levels}"


def _stim(*parts: object) -> str:
    return hashlib.sha256("/".join(map(str, parts)).encode()).hexdigest()[:16]


#: The wood study of issue 16: L = 20 rated *less* different than the reference pairs
#: (-0.25), L = 16 the same, L = 14 and L = 12 more different. The one-sided paper rule must
#: find L = 16; the two-sided one stops at L = 20 ("no acceptable level").
WOOD_DIRECTION = (
    PlantedMethod(
        "wood",
        "linear",
        tuple(
            (L, None, math.log2(L) / 16, e)
            for L, e in ((20, -0.25), (16, 0.0), (14, 1.0), (12, 1.5))
        ),
    ),
)


def paper_like_design(
    textures: Sequence[str] = ("wood", "sandpaper", "leather"),
    n_conditions: int = 20,
    accept_at: int = 3,
    effect: float = 1.2,
) -> list[PlantedMethod]:
    """A design with ``n_conditions`` compressed levels per texture.

    Levels are spread over linear and log quantization (L from 16 down, size log2(L)/16,
    as Okamoto & Yamada 2013 report sizes) and threshold shifts (b0 from 0 dB up, size falling);
    in each method the ``accept_at`` least compressed levels have effect 0 and the rest
    ``effect`` scale points, growing by 0.1 per further level.
    """
    out = []
    per = [n_conditions // 3 + (1 if i < n_conditions % 3 else 0) for i in range(3)]
    for tex in textures:
        for method, k in zip(("linear", "log", "threshold"), per, strict=True):
            rows: list[tuple[int | None, float | None, float, float]] = []
            for j in range(k):
                eff = 0.0 if j < accept_at else effect + 0.1 * (j - accept_at)
                if method == "threshold":
                    rows.append((None, 2.0 * j, round(0.6 * 0.85**j, 6), eff))
                else:
                    L = 16 - j
                    rows.append((L, None, math.log2(L) / 16, eff))
            out.append(PlantedMethod(tex, method, tuple(rows)))
    return out


def planted_records(
    design: Sequence[PlantedMethod],
    *,
    participants: int = 12,
    repetitions: int = 6,
    controls: int | None = None,
    base: float = 0.3,
    subject_sd: float = 0.3,
    noise_sd: float = 0.45,
    practice: int = 2,
    seed: int = 0,
    study: str = "planted",
    order_effect: float = 0.0,
) -> dict[str, list[dict[str, Any]]]:
    """Typed trial records per participant (``{"P01": [record, ...], ...}``).

    Each participant gets ``repetitions`` trials per level and ``controls`` (default
    ``repetitions``) control pairs per texture, plus ``practice`` practice trials
    (rating 3, which must be excluded) and one skipped trial. ``order_effect`` (scale
    points) is added to compressed pairs with the reference first minus those with the
    compressed texture first (half of it up, half down), a planted pair-order effect.
    """
    rng = np.random.default_rng(seed)
    controls = repetitions if controls is None else controls
    textures = sorted({m.texture for m in design})
    out: dict[str, list[dict[str, Any]]] = {}
    for p in range(1, participants + 1):
        subj = f"P{p:02d}"
        u = rng.normal(0.0, subject_sd)
        plan: list[tuple[str, str, int | None, float | None, float, float, int]] = []
        for tex in textures:
            plan += [(tex, "none", None, None, 1.0, 0.0, r) for r in range(1, controls + 1)]
        for m in design:
            for levels, shift, ratio, eff in m.levels:
                plan += [
                    (m.texture, m.method, levels, shift, ratio, eff, r)
                    for r in range(1, repetitions + 1)
                ]
        order = rng.permutation(len(plan))
        recs: list[dict[str, Any]] = []
        for i in range(practice):
            tex, meth, lv, sh, ratio, _, _ = plan[int(order[i % len(order)])]
            recs.append(
                _record(
                    study,
                    subj,
                    len(recs) + 1,
                    0,
                    tex,
                    meth,
                    lv,
                    sh,
                    ratio,
                    3,
                    i + 1,
                    True,
                    "reference_first",
                )
            )
        for k, idx in enumerate(order):
            tex, meth, lv, sh, ratio, eff, rep = plan[int(idx)]
            pair = "reference_first" if (k + rep) % 2 else "compressed_first"
            tilt = 0.0 if meth == "none" else order_effect / 2.0
            tilt = tilt if pair == "reference_first" else -tilt
            score = int(np.clip(np.rint(base + eff + u + tilt + rng.normal(0.0, noise_sd)), 0, 3))
            recs.append(
                _record(
                    study, subj, len(recs) + 1, 1, tex, meth, lv, sh, ratio, score, rep, False, pair
                )
            )
        skip = dict(recs[-1])
        skip.update(
            trial=len(recs) + 1,
            rating=None,
            rating_label=None,
            rt_s=None,
            status="skipped",
            repetition=recs[-1]["repetition"] + 1,
        )
        recs.append(skip)
        out[subj] = recs
    return out


def _record(
    study: str,
    subj: str,
    trial: int,
    block: int,
    tex: str,
    meth: str,
    levels: int | None,
    shift: float | None,
    ratio: float,
    rating: int,
    rep: int,
    practice: bool,
    pair: str,
) -> dict[str, Any]:
    cond = _condition_id(tex, meth, levels, shift)
    ref, comp = _stim(tex, "ref"), _stim(cond)
    if meth == "none":
        a = b = ref
    else:
        a, b = (ref, comp) if pair == "reference_first" else (comp, ref)
    return {
        "study": study,
        "subject": subj,
        "session": 1,
        "trial": trial,
        "attempt": 1,
        "block": block,
        "texture": tex,
        "method": meth,
        "levels": levels,
        "shift_db": shift,
        "data_size_ratio": float(ratio),
        "pair_order": pair,
        "is_control": meth == "none",
        "is_practice": practice,
        "rating": rating,
        "rating_label": _LABELS[rating],
        "rt_s": 1.5,
        "onset_utc": f"2026-01-01T10:{(trial // 60) % 60:02d}:{trial % 60:02d}.000Z",
        "status": "completed",
        "responder": "simulated",
        "condition": cond,
        "repetition": rep,
        "stimulus_a": a,
        "stimulus_b": b,
        "quantizer": "paper" if "linear" in meth else None,
        "plays": 1,
        "undos": 0,
    }


def write_dataset(
    root: str | Path,
    records: Mapping[str, list[dict[str, Any]]],
    *,
    analysis: Mapping[str, Any] | None = None,
    study: str = "planted",
    responder: str = "simulated",
) -> Path:
    """Write records as a Psych-DS dataset through :class:`experiment.session.storage.Storage`.

    ``responder`` is written on every row and in the metadata (``keyboard`` stands the
    planted data in for people's, to test how the analysis treats a dataset of people).
    """
    from experiment.session.storage import Storage

    store = Storage(root)
    store.ensure_dataset(
        {
            "@context": "https://schema.org/",
            "@type": "Dataset",
            "name": study,
            "description": "Synthetic vibrotex dataset with planted effects",
            "variableMeasured": ["rating"],
        }
    )
    for subj, recs in records.items():
        meta = session_metadata(study, subj, analysis, responder=responder)
        with store.create_session(study, subj, 1, meta) as w:
            for r in recs:
                w.append_trial({**r, "responder": responder})
    return Path(root)


def session_metadata(
    study: str,
    subject: str,
    analysis: Mapping[str, Any] | None = None,
    *,
    responder: str = "simulated",
) -> dict[str, Any]:
    """Session metadata valid against ``data_schema/session.schema.json``."""
    import platform

    from experiment import __version__
    from experiment.session.records import TRIAL_FORMAT_VERSION

    try:
        from experiment import CODEC_VERSION
    except ImportError:  # pragma: no cover
        CODEC_VERSION = "unknown"
    return {
        "format": "vibrotex-session/1",
        "study": study,
        "subject": subject,
        "session": 1,
        "protocol": {"file": "synthetic", "sha256": hashlib.sha256(study.encode()).hexdigest()},
        "codec_version": str(CODEC_VERSION),
        "versions": {"vibrotex": __version__, "python": platform.python_version()},
        "seed": 0,
        "start_utc": "2026-01-01T10:00:00.000Z",
        "end_utc": "2026-01-01T10:30:00.000Z",
        "status": "completed",
        "responses": {"kind": responder},
        "trial_format": TRIAL_FORMAT_VERSION,
        "analysis": dict(
            analysis or {"alpha": 0.05, "correction": "holm", "equivalence_margin": 0.5}
        ),
    }
