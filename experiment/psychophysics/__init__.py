"""Psychophysics: detection procedures and psychometric functions, as pure code (no I/O).

Public face (each name is imported from its module on first use, PEP 562):

* :mod:`~experiment.psychophysics.psychometric`: the Weibull and logistic psychometric
  functions on a dB scale (:func:`psi`, :func:`inverse`, :class:`Psychometric`) and the dB
  conversions of a displacement amplitude.
* :mod:`~experiment.psychophysics.staircase`: the transformed up-down staircase of Levitt
  (1971), n-down 1-up with step halving at reversals (:class:`Staircase`).
* :mod:`~experiment.psychophysics.questplus`: QUEST+ (Watson 2017) on a numpy grid over
  threshold, slope, guess and lapse rate, choosing the next stimulus by expected entropy
  (:class:`QuestPlus`).
* :mod:`~experiment.psychophysics.fit`: the maximum-likelihood fit of a psychometric function
  to trials, with a profile-likelihood interval (:func:`fit_threshold`).
* :mod:`~experiment.psychophysics.observer`: a simulated participant that detects sinusoids
  from a psychometric function around a threshold curve (:class:`DetectionObserver`).

Nothing here touches a file, a device or the clock: the session
(:mod:`experiment.session.threshold_task`) and the analysis (:mod:`analysis.thresholds`)
drive these objects.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from experiment.psychophysics.fit import ThresholdFit, fit_threshold
    from experiment.psychophysics.observer import DetectionObserver, DetectionParams
    from experiment.psychophysics.psychometric import Psychometric, inverse, psi
    from experiment.psychophysics.questplus import QuestPlus, QuestPlusGrid
    from experiment.psychophysics.staircase import Staircase, StaircaseRule

#: Public name -> the submodule that defines it.
_EXPORTS: dict[str, str] = {
    "psi": "psychometric",
    "inverse": "psychometric",
    "Psychometric": "psychometric",
    "Staircase": "staircase",
    "StaircaseRule": "staircase",
    "QuestPlus": "questplus",
    "QuestPlusGrid": "questplus",
    "fit_threshold": "fit",
    "ThresholdFit": "fit",
    "DetectionObserver": "observer",
    "DetectionParams": "observer",
}

__all__ = [
    "psi",
    "inverse",
    "Psychometric",
    "Staircase",
    "StaircaseRule",
    "QuestPlus",
    "QuestPlusGrid",
    "fit_threshold",
    "ThresholdFit",
    "DetectionObserver",
    "DetectionParams",
]


def __getattr__(name: str) -> Any:
    """Import a public name from its submodule on first use (PEP 562)."""
    if name in _EXPORTS:
        value = getattr(import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
