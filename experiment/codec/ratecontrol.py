"""Rate control: the smallest file that meets a quality target, or the best quality in a size.

``vibrotex compress --target stsim:0.95 | snr:DB | size:PCT`` searches the one free parameter
of the chosen method (:func:`free_parameter`) and keeps the rest of the settings:

========================  ===========================  ===================================
method                    parameter searched            range, resolution
========================  ===========================  ===================================
linear, log               L (levels)                    L_min..4096, integers
threshold                 b0 (shift, dB)                -60..+60 dB, 0.25 dB
threshold+linear / +log   L, or b0 when L is given      as above
perceptual                w (relative step)             0.001..100, 1 % (geometric)
========================  ===========================  ===================================

Targets
    ``stsim:S`` ST-SIM of the decoded signal >= S (:mod:`experiment.codec.metrics`);
    ``snr:DB`` SNR over the whole signal >= DB; for both, the smallest file that meets it.
    ``size:PCT`` the file (header included) at most PCT % of the 16-bit original, with the
    finest setting that fits it.
Search
    The settings form a grid from the coarsest to the finest (table above). Quality grows
    and size falls along it as a rule, but not strictly (a finer grid can move levels so
    that one component lands worse). The search tries both ends, then bisects between a
    setting that misses the target and one that meets it, so it evaluates at most
    2 + ceil(log2 G) settings for a grid of G (at most 14: 4095 levels, 481 shifts, 1159
    steps), each an encode, a decode and, for ST-SIM, a score of the decoded signal. It
    returns a setting that meets the target next to one that does not; where the measure
    is not monotone a smaller file may exist elsewhere in the range, and the trace (every
    setting tried) shows what was seen. A target that neither end of the range meets is a
    one-line :class:`~experiment.errors.InputError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from experiment.codec.textures import Texture
from experiment.errors import InputError

__all__ = [
    "KINDS",
    "Target",
    "Outcome",
    "parse_target",
    "boundary",
    "free_parameter",
    "grid",
    "search",
    "with_parameter",
]

KINDS = ("stsim", "snr", "size")
_LEVELS = (2, 4096)
_SHIFT = (-60.0, 60.0, 0.25)
_STEP = (0.001, 100.0, 1.01)


@dataclass(frozen=True)
class Target:
    """A rate-control target: ``kind`` in :data:`KINDS` and its value."""

    kind: str
    value: float

    def __str__(self) -> str:
        return f"{self.kind}:{self.value:.15g}"  # as given (:g rounded 0.9999999 to 1)


def parse_target(text: str) -> Target:
    """Parse ``stsim:S``, ``snr:DB`` or ``size:PCT``; a one-line :class:`InputError` else."""
    kind, sep, raw = text.partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in KINDS:
        raise InputError(f"--target must be stsim:S, snr:DB or size:PCT, got {text!r}")
    try:
        value = float(raw)
    except ValueError:
        raise InputError(f"--target {kind}: not a number: {raw!r}") from None
    if not math.isfinite(value):
        raise InputError(f"--target {kind}: must be finite, got {raw!r}")
    if kind == "stsim" and not 0.0 < value <= 1.0:
        raise InputError(f"--target stsim must lie in (0, 1], got {value:g}")
    if kind == "size" and not 0.0 < value <= 1000.0:
        raise InputError(f"--target size is a percentage in (0, 1000], got {value:g}")
    return Target(kind, value)


def free_parameter(params: Any) -> str:
    """``levels``, ``shift_db`` or ``step``: what the search varies for these settings."""
    m = params.method
    if m == "perceptual":
        return "step"
    if m in ("linear", "log"):
        return "levels"
    if m == "threshold":
        return "shift_db"
    if m in ("threshold+linear", "threshold+log"):
        return "levels" if params.levels is None else "shift_db"
    raise InputError(f"method {m} has no parameter to search for a target")


@dataclass(frozen=True)
class Outcome:
    """The chosen setting, its report, and every setting tried."""

    params: Any  # CodecParams
    report: Any  # pipeline.Report
    parameter: str
    value: float
    met: bool
    trace: list[dict[str, Any]]

    def as_dict(self, target: Target) -> dict[str, Any]:
        return {
            "target": str(target),
            "parameter": self.parameter,
            "value": self.value,
            "met": self.met,
            "evaluations": len(self.trace),
            "trace": self.trace,
        }


def _grid(parameter: str, params: Any) -> tuple[list[float], bool]:
    """Candidate values from the coarsest to the finest, and whether finer = larger value."""
    if parameter == "levels":
        first = 3 if params.quantizer_kind == "midtread" else _LEVELS[0]
        return [float(v) for v in range(first, _LEVELS[1] + 1)], True
    if parameter == "shift_db":
        lo, hi, res = _SHIFT
        n = int(round((hi - lo) / res))
        return [hi - i * res for i in range(n + 1)], False  # finer = lower shift
    lo, hi, ratio = _STEP
    n = int(math.ceil(math.log(hi / lo) / math.log(ratio)))
    return [hi / ratio**i for i in range(n + 1)], False  # finer = smaller step


def _with(params: Any, parameter: str, value: float) -> Any:
    if parameter == "levels":
        return replace(params, levels=int(value))
    if parameter == "shift_db":
        return replace(params, shift_db=float(value))
    return replace(params, step=float(value))


def search(
    texture: Texture,
    params: Any,
    target: Target,
    *,
    parameter: str | None = None,
    evaluate: Callable[[Texture, Any, str], tuple[Any, dict[str, Any]]] | None = None,
) -> Outcome:
    """Search the free parameter of ``params`` for ``target`` (module docstring).

    ``parameter`` overrides :func:`free_parameter` (``levels`` or ``shift_db`` of a combined
    method). ``evaluate(texture, params)`` returns ``(report, figures)`` with ``figures``
    holding ``ratio``, ``snr_db`` and ``stsim``; by default :func:`_evaluate` (encode,
    decode, score).
    """
    from experiment.codec import metrics

    if target.kind == "stsim":
        metrics.require_metrics()
    parameter = parameter or free_parameter(params)
    values = grid(parameter, params)
    run = evaluate or _evaluate
    seen: dict[int, tuple[Any, dict[str, Any], bool]] = {}
    trace: list[dict[str, Any]] = []

    def ok(i: int) -> bool:
        if i not in seen:
            p = _with(params, parameter, values[i])
            report, figures = run(texture, p, target.kind)
            good = _meets(target, figures)
            seen[i] = (p, report, good)
            trace.append({parameter: values[i], **figures, "meets": good})
        return seen[i][2]

    # The grid runs from the coarsest setting (index 0) to the finest. Quality targets want
    # the coarsest setting that meets them, size targets the finest that fits.
    best = boundary(ok, len(values), coarsest=target.kind != "size")
    if best is None:
        return _fail(target, parameter, seen, trace)
    p, report, _ = seen[best]
    return Outcome(p, report, parameter, values[best], True, trace)


def boundary(ok: Callable[[int], bool], size: int, *, coarsest: bool) -> int | None:
    """Bisection for the edge of the settings 0..size-1 (coarsest first) where ``ok`` holds.

    ``coarsest``: the lowest index where ``ok`` holds (``ok`` assumed to hold from some index
    on); otherwise the highest (``ok`` assumed to hold up to some index). Tries both ends,
    then bisects: at most 2 + ceil(log2 size) calls. None when neither end qualifies.
    """
    last = size - 1
    if coarsest:
        if ok(0):
            return 0
        if not ok(last):
            return None
        lo, hi = 0, last  # lo misses, hi meets
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ok(mid):
                hi = mid
            else:
                lo = mid
        return hi
    if ok(last):
        return last
    if not ok(0):
        return None
    lo, hi = 0, last  # lo fits, hi does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def grid(parameter: str, params: Any) -> list[float]:
    """The settings of ``parameter`` the search walks, from the coarsest to the finest."""
    return _grid(parameter, params)[0]


def with_parameter(params: Any, parameter: str, value: float) -> Any:
    """``params`` with the searched parameter set to ``value``."""
    return _with(params, parameter, value)


def _meets(target: Target, figures: dict[str, Any]) -> bool:
    if target.kind == "size":
        return figures["ratio"] is not None and 100.0 * figures["ratio"] <= target.value
    value = figures.get("snr_db" if target.kind == "snr" else "stsim")
    if value is None:
        return target.kind == "snr"  # exact reconstruction: infinite SNR
    return value >= target.value  # NaN (an undefined ST-SIM) never meets


def _fail(target, parameter, seen, trace) -> Outcome:
    closest = "; ".join(f"{parameter}={t[parameter]:g}: " + _figure(target, t) for t in trace[-1:])
    raise InputError(f"target {target} not reached in the search range ({closest})")


def _figure(target: Target, t: dict[str, Any]) -> str:
    if target.kind == "size":
        return f"{100 * t['ratio']:.3g} % of the original"
    key = "snr_db" if target.kind == "snr" else "stsim"
    return f"{key} {t[key]:.4g}" if t.get(key) is not None else f"{key} n/a"


def _evaluate(texture: Texture, params: Any, kind: str) -> tuple[Any, dict[str, Any]]:
    """Encode, decode and measure one setting (ST-SIM only for an ST-SIM target)."""
    from experiment.codec import metrics
    from experiment.codec.pipeline import compress

    report = compress(texture, params)
    figures: dict[str, Any] = {
        "ratio": report.encoded.stats.ratio,
        "compressed_bytes": report.encoded.stats.compressed_bytes,
        "snr_db": report.errors.as_dict()["snr_db"],
        "stsim": None,
    }
    if kind == "stsim":
        assert report.decoded is not None  # compress always decodes
        value = metrics.stsim(texture, report.decoded, params.velocity_mm_s)
        figures["stsim"] = None if math.isnan(value) else value
    return report, figures
