"""Calibration of the simulated participant to the published pattern of Okamoto & Yamada (2013).

The targets (REFERENCES.md, issue 16) on the synthetic textures of the shipped protocols
(``okamoto2013-wood``, ``okamoto2013-sandpaper``: every component kept, the paper's
quantizer), as the analysis decides them (one-sided paired t-test at alpha = 0.05, Holm over
the levels of a texture x method, the paper rule):

- wood, linear: L = 14 not significant, L <= 12 significant;
- wood, threshold: significant from b0 = 4 dB (0 and 2 dB not significant);
- sandpaper, linear: significant at 18.8 % (L = 8) and below, not above.

For a set of observer parameters, :func:`target_probabilities` gives, for every target level,
the probability that the analysis of ``participants`` simulated participants decides it as the
paper did: the power of the one-sided test at the Holm step the level takes in the expected
ordering (:mod:`experiment.session.detection`) for a significant target, one minus it for a
non-significant one. :func:`fit` chooses the free parameters (the curve's anchor
``threshold_offset_db`` and the scale ``d0_jnd``, on :data:`FIT_GRID`) that maximise the
smallest of these probabilities: the worst-placed level is as far from the knife edge as the
model allows at the chosen steepness ``transducer_exponent`` = 5, which the pattern does not
determine (see :data:`FIT_GRID`). :func:`sensitivity` moves one parameter at a time and reports the
implied levels. ``python -m experiment.session.calibration`` prints the report;
``make observer-calibration`` writes it to ``docs/observer-calibration.json`` for the docs.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from experiment.session.detection import Design, implied_level, power, predicted_p
from experiment.session.observer import (
    ObserverParams,
    differences_from_spectra,
    felt,
    felt_spectra,
    rating_model,
)

__all__ = [
    "TARGETS",
    "PAPER_DESIGN",
    "Target",
    "Case",
    "cases",
    "differences",
    "target_probabilities",
    "fit",
    "sensitivity",
    "report",
]


@dataclass(frozen=True)
class Target:
    """One texture x method of the paper and which of its levels differed significantly.

    ``levels`` run from the least to the most compressed, with their codec keyword arguments.
    """

    texture: str
    seed: int
    method: str
    labels: tuple[str, ...]
    codec: tuple[tuple[tuple[str, Any], ...], ...]
    significant: tuple[bool, ...]


def _linear(texture: str, seed: int, significant_from: int) -> Target:
    levels = (14, 12, 10, 8, 6, 4)
    return Target(
        texture,
        seed,
        "linear",
        tuple(f"L = {n}" for n in levels),
        tuple((("method", "linear"), ("levels", n)) for n in levels),
        tuple(n <= significant_from for n in levels),
    )


def _threshold(texture: str, seed: int, significant_from: float) -> Target:
    shifts = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
    return Target(
        texture,
        seed,
        "threshold",
        tuple(f"b0 = {b:g} dB" for b in shifts),
        tuple((("method", "threshold"), ("shift_db", b)) for b in shifts),
        tuple(b >= significant_from for b in shifts),
    )


#: The paper's pattern on the textures (and seeds) of the shipped protocols.
TARGETS: tuple[Target, ...] = (
    _linear("wood", 1, 12),
    _threshold("wood", 1, 4.0),
    _linear("sandpaper", 2, 8),
)
#: The shipped okamoto2013 protocols' design (4 repetitions, 8 control pairs, alpha 0.05,
#: Holm) for 8 participants (our choice: the paper's number is not in REFERENCES.md).
PAPER_DESIGN = Design(participants=8, repetitions=4, controls=8, alpha=0.05, correction="holm")


@dataclass(frozen=True)
class Case:
    """The in-band spectra of a target's reference and compressed textures (cached)."""

    target: Target
    f_hz: np.ndarray
    reference: np.ndarray
    levels: tuple[np.ndarray, ...]


@lru_cache(maxsize=4)
def cases(targets: tuple[Target, ...] = TARGETS) -> tuple[Case, ...]:
    """Encode and decode every target level as the shipped protocols do (full band)."""
    from experiment.codec.pipeline import CodecParams, decode, encode
    from experiment.codec.textures import synthetic

    out = []
    p = ObserverParams()
    for t in targets:
        tex = synthetic(t.texture, seed=t.seed)
        ref = decode(encode(tex, CodecParams("none", skin_limit_hz=None)).data).texture
        spectra = []
        f = a_ref = None
        for kw in t.codec:
            comp = decode(encode(tex, CodecParams(skin_limit_hz=None, **dict(kw))).data).texture
            f, a_ref, a_oth = felt_spectra(ref, comp, p)
            spectra.append(a_oth)
        assert f is not None and a_ref is not None  # every target has levels
        out.append(Case(t, f, a_ref, tuple(spectra)))
    return tuple(out)


def differences(case: Case, params: ObserverParams) -> list[float]:
    """Pooled differences D of a case's levels under ``params``."""
    out = []
    for a in case.levels:
        _, d = differences_from_spectra(case.f_hz, case.reference, a, params=params)
        out.append(float(np.sum(d**params.pooling_p) ** (1.0 / params.pooling_p)))
    return out


def _holm_alphas(p: Sequence[float], alpha: float, correction: str) -> list[float]:
    """Level at which each test is made in the expected ordering (Holm: alpha / (m - rank))."""
    m = len(p)
    if correction == "none":
        return [alpha] * m
    if correction == "bonferroni":
        return [alpha / m] * m
    order = sorted(range(m), key=lambda i: p[i])
    out = [alpha] * m
    for rank, i in enumerate(order):
        out[i] = alpha / (m - rank) if correction == "holm" else alpha * (rank + 1) / m
    return out


def target_probabilities(
    params: ObserverParams | None = None,
    design: Design = PAPER_DESIGN,
    targets: tuple[Target, ...] = TARGETS,
) -> list[dict]:
    """Per target level: D, felt S, predicted p, power and P(the analysis decides as the paper)
    (``params`` defaults to the shipped observer)."""
    params = params or ObserverParams()
    model = rating_model(params)
    rows = []
    for case in cases(targets):
        ds = differences(case, params)
        s = [felt(d, params) for d in ds]
        p = [predicted_p(v, model, design) for v in s]
        alphas = _holm_alphas(p, design.alpha, design.correction)
        index, _, adj = implied_level(s, model, design)
        for i, t in enumerate(case.target.labels):
            pw = power(s[i], model, design, alphas[i])
            sig = case.target.significant[i]
            rows.append(
                {
                    "texture": case.target.texture,
                    "method": case.target.method,
                    "level": t,
                    "paper_significant": sig,
                    "D": ds[i],
                    "S": s[i],
                    "predicted_p": p[i],
                    "predicted_p_adjusted": adj[i],
                    "test_alpha": alphas[i],
                    "power": pw,
                    "agreement": pw if sig else 1.0 - pw,
                    "implied_acceptable": None if index is None else case.target.labels[index],
                }
            )
    return rows


def _score(rows: Iterable[dict]) -> tuple[float, float]:
    """(smallest agreement, mean log agreement): what :func:`fit` maximises, in that order."""
    a = [max(r["agreement"], 1e-300) for r in rows]
    return min(a), float(np.mean(np.log(a)))


#: The grid of :func:`fit`: the curve's anchor offset (dB) and D_0 (JND) around the shipped
#: values, at gamma = 5. gamma is not fitted: the criterion grows with the steepness without
#: bound (a step transducer, gamma -> infinity, turns every level into a sure decision, the
#: D >= D_0 rule of the old observer), so the paper's pattern cannot tell gamma; 5 is a
#: modelling choice (:data:`STEEPER`, ``tests/test_calibration.py``).
FIT_GRID: dict[str, tuple[float, ...]] = {
    "threshold_offset_db": (10.25, 11.25, 11.75, 12.0, 12.25, 12.5, 12.75, 13.25, 14.25),
    "d0_jnd": tuple(4.75 * 2.0 ** (k / 8) for k in range(-3, 4)),
    "transducer_exponent": (5.0,),
}
#: A steeper transducer with its own anchor and D_0 that the criterion scores higher than the
#: shipped observer (why gamma is a choice, not a fit).
STEEPER = {
    "threshold_offset_db": 12.5,
    "d0_jnd": 4.75 * 2.0 ** (-1 / 8),
    "transducer_exponent": 7.0,
}


def fit(
    base: ObserverParams | None = None,
    grid: Mapping[str, Sequence[float]] | None = None,
    design: Design = PAPER_DESIGN,
) -> tuple[ObserverParams, list[dict]]:
    """Grid search of the free parameters maximising the worst target agreement."""
    base = base or ObserverParams()
    axes: Mapping[str, Sequence[float]] = FIT_GRID if grid is None else grid
    names = list(axes)
    best = None
    for values in itertools.product(*(axes[k] for k in names)):
        moved: dict[str, Any] = {k: float(v) for k, v in zip(names, values, strict=True)}
        params = replace(base, **moved)
        score = _score(target_probabilities(params, design))
        if best is None or score > best[0]:
            best = (score, params)
    assert best is not None
    return best[1], target_probabilities(best[1], design)


#: One-at-a-time perturbations of :func:`sensitivity` (parameter, values).
SENSITIVITY = (
    ("threshold_offset_db", (-3.0, -1.0, 1.0, 3.0)),  # added to the fitted value
    ("d0_jnd", (0.8, 0.9, 1.1, 1.25)),  # factors
    ("transducer_exponent", (0.8, 0.9, 1.1, 1.25)),
    ("weber_fraction", (0.1, 0.2)),  # values
    ("noise_sd", (0.8, 1.25)),
    ("gain_sd", (0.5, 2.0)),
    ("bias_sd", (0.5, 2.0)),
    ("pooling_p", (1.5, 3.0)),  # values
    ("band_width_octaves", (1.0 / 3.0, 1.0)),  # values
)
_ADDITIVE = {"threshold_offset_db"}
_VALUES = {"weber_fraction", "pooling_p", "band_width_octaves"}


def sensitivity(params: ObserverParams, design: Design = PAPER_DESIGN) -> list[dict]:
    """Implied levels and worst agreement when one parameter moves (the others fixed)."""
    out = []
    for name, moves in SENSITIVITY:
        for m in moves:
            v0 = getattr(params, name)
            v = v0 + m if name in _ADDITIVE else (m if name in _VALUES else v0 * m)
            moved: dict[str, Any] = {name: v}
            rows = target_probabilities(replace(params, **moved), design)
            out.append(
                {
                    "parameter": name,
                    "value": v,
                    "implied": _implied(rows),
                    "worst_agreement": _score(rows)[0],
                }
            )
    for n in (6, 10, 12):
        rows = target_probabilities(params, replace(design, participants=n))
        out.append(
            {
                "parameter": "participants",
                "value": n,
                "implied": _implied(rows),
                "worst_agreement": _score(rows)[0],
            }
        )
    return out


def _implied(rows: list[dict]) -> dict[str, str]:
    out = {}
    for r in rows:
        out[f"{r['texture']} {r['method']}"] = r["implied_acceptable"] or "none acceptable"
    return out


def paper_implied(targets: tuple[Target, ...] = TARGETS) -> dict[str, str]:
    """The acceptable level the paper's pattern gives by the paper rule."""
    out = {}
    for t in targets:
        best = "none acceptable"
        for label, sig in zip(t.labels, t.significant, strict=True):
            if sig:
                break
            best = label
        out[f"{t.texture} {t.method}"] = best
    return out


def report(params: ObserverParams | None = None, design: Design = PAPER_DESIGN) -> dict:
    """The calibration as JSON-able data: parameters, per-level fit and sensitivity."""
    params = params or ObserverParams()
    rows = target_probabilities(params, design)
    return {
        "design": asdict(design),
        "params": {k: getattr(params, k) for k in FIT_GRID},
        "levels": rows,
        "worst_agreement": _score(rows)[0],
        "implied": _implied(rows),
        "paper": paper_implied(),
        "sensitivity": sensitivity(params, design),
    }


def levels_markdown(rows: list[dict]) -> str:
    """The per-level fit as a Markdown table."""
    lines = [
        "| texture | method | level | paper | D (JND) | S | predicted p | power | agreement |",
        "|---|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['texture']} | {r['method']} | {r['level']} | "
            f"{'significant' if r['paper_significant'] else 'n.s.'} | {r['D']:.2f} | "
            f"{r['S']:.3f} | {r['predicted_p']:.3g} | {r['power']:.2f} | {r['agreement']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def sensitivity_markdown(sensitivity: list[dict], paper: dict[str, str]) -> str:
    """The sensitivity table: implied levels when one parameter moves (* where they differ
    from the paper's)."""
    lines = ["| parameter | value | implied levels | worst agreement |", "|---|---:|---|---:|"]
    for s in sensitivity:
        implied = "; ".join(
            f"{k}: {v}{'' if paper.get(k) == v else ' *'}" for k, v in s["implied"].items()
        )
        lines.append(
            f"| {s['parameter']} | {s['value']:.4g} | {implied} | {s['worst_agreement']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def report_markdown(doc: dict) -> str:
    """The report as Markdown tables (the per-level fit, then the sensitivity)."""
    return (
        levels_markdown(doc["levels"])
        + "\n"
        + sensitivity_markdown(doc["sensitivity"], doc["paper"])
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiment.session.calibration [--fit] [--json]``."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m experiment.session.calibration")
    ap.add_argument("--fit", action="store_true", help="search the grid (slow) and report it")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", metavar="FILE", help="write the JSON report to FILE")
    args = ap.parse_args(argv)
    params = fit()[0] if args.fit else ObserverParams()
    doc = report(params)
    if args.out:
        from experiment.fileio import atomic_write

        atomic_write(args.out, (json.dumps(doc, indent=2) + "\n").encode())
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(json.dumps(doc["params"]))
        print(report_markdown(doc))
        print("implied:", doc["implied"], "paper:", doc["paper"])
        print(f"worst agreement {doc['worst_agreement']:.3f}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
