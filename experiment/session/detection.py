"""What the analysis will detect in the simulated participant's ratings: the observer's decision.

The simulated participant (:mod:`experiment.session.observer`) rates a pair with felt
difference S = (D / D_0)^gamma as psi = g S + b + e, rating = number of criteria c_j below psi, with a
participant's gain g = exp(sigma_g z_1), bias b = sigma_b z_2 and trial noise e ~ N(0, sigma^2)
(z_1, z_2 standard normal). The analysis (:mod:`analysis.summary`) averages each participant's
R ratings of a level and C ratings of the texture's control pairs, and tests the paired
differences d_i = mean_R r - mean_C r_0 with a one-sided paired t-test (compressed rated more
different, ``--alternative greater``) at level alpha, p adjusted over the levels of the
texture x method, and takes the paper rule: the most compressed level such that it and every
milder level are not significant.

This module computes that decision from the model, in closed form:

- Given (g, b), P(r >= j) = Phi((g S + b - c_j) / sigma), so
  E[r] = sum_j P(r >= j) and E[r^2] = sum_j (2j - 1) P(r >= j) (ratings are counts).
- Over participants (Gauss-Hermite quadrature in z_1, z_2, :data:`QUADRATURE_NODES` a side):
  mu_d = E[E[r | S] - E[r | 0]],
  sigma_d^2 = Var[E[r | S] - E[r | 0]] + E[Var[r | S] / R + Var[r | 0] / C].
- The t statistic of n participants is then noncentral t with n - 1 degrees of freedom and
  noncentrality delta = sqrt(n) mu_d / sigma_d (the normal approximation of d_i; the tests
  check it against simulated sessions). Its power at level a is
  P(T > t_{1-a, n-1}) (:func:`power`), and the **predicted p** is the one-sided p of the
  median outcome, p = P(T_{n-1} > median(T)) (:func:`predicted_p`).
- :func:`implied_level` adjusts the predicted p's with the study's correction and applies the
  paper rule, with the analysis's own functions (:func:`analysis.multicomp.adjust`,
  :func:`analysis.acceptable.paper_rule`), so that model and analysis cannot disagree by
  construction of the rule.

A single comparison is *detectable* when its predicted p is below alpha, which is the same
as: the one-sided test detects it with probability at least one half.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from experiment.errors import InputError

__all__ = [
    "DEFAULT_DESIGN",
    "QUADRATURE_NODES",
    "Design",
    "RatingModel",
    "difference_moments",
    "noncentrality",
    "power",
    "predicted_p",
    "implied_level",
]

#: Gauss-Hermite nodes per dimension of the (gain, bias) population integral.
QUADRATURE_NODES = 24


@dataclass(frozen=True)
class Design:
    """What the analysis sees: participants, repetitions, control pairs, alpha, correction.

    Attributes
    ----------
    participants : int
        n, participants with a score for the level and the reference.
    repetitions : int
        R, ratings of each compressed level per participant (``design.repetitions``).
    controls : int
        C, rated control pairs of the texture per participant (``controls.per_texture``).
    alpha : float
        Level of the one-sided test.
    correction : str
        Adjustment over the levels of a texture x method (``analysis.correction``).
    alternative : {"greater", "two-sided"}
        The analysis's test: one-sided, compressed rated more different than the reference
        (``analyze --alternative greater``, the default), or two-sided.
    """

    participants: int = 8
    repetitions: int = 4
    controls: int = 8
    alpha: float = 0.05
    correction: str = "holm"
    alternative: str = "greater"

    def __post_init__(self) -> None:
        if self.participants < 2 or self.repetitions < 1 or self.controls < 1:
            raise InputError(
                "observer design: at least 2 participants, 1 repetition and 1 control pair"
            )
        if not 0 < self.alpha < 1:
            raise InputError(f"observer design: alpha must be in (0, 1), got {self.alpha}")
        if self.alternative not in ("greater", "two-sided"):
            raise InputError(
                f"observer design: alternative must be greater or two-sided, "
                f"got {self.alternative!r}"
            )

    @classmethod
    def from_protocol(cls, protocol: object, participants: int) -> Design:
        """The design of a loaded :class:`~experiment.protocol.model.Protocol` for n people."""
        data = protocol.data  # type: ignore[attr-defined]
        reps = int(data["design"]["repetitions"])
        controls = data["controls"]["per_texture"]
        return cls(
            participants=int(participants),
            repetitions=reps,
            controls=int(reps if controls is None else controls),
            alpha=float(data["analysis"]["alpha"]),
            correction=str(data["analysis"]["correction"]),
        )


#: The default design: the shipped okamoto2013 protocols for 8 participants.
DEFAULT_DESIGN = Design()


@dataclass(frozen=True)
class RatingModel:
    """The response stage of the observer (see :class:`~experiment.session.observer.ObserverParams`)."""

    criteria: tuple[float, float, float]
    noise_sd: float
    bias_sd: float
    gain_sd: float


@lru_cache(maxsize=8)
def _nodes(count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Probabilists' Gauss-Hermite nodes and weights normalised to sum 1 (N(0, 1))."""
    from numpy.polynomial.hermite_e import hermegauss

    x, w = hermegauss(count)
    return x, w / w.sum()


def _rating_moments(
    felt: float, model: RatingModel, gain: NDArray[np.float64], bias: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """E[r] and Var[r] of one trial at felt difference S for participants (gain, bias)."""
    from scipy.special import ndtr

    m = gain * felt + bias
    ge = [ndtr((m - c) / model.noise_sd) for c in sorted(model.criteria)]
    mean = sum(ge)
    second = sum((2 * j + 1) * p for j, p in enumerate(ge))
    return mean, np.maximum(second - mean * mean, 0.0)


def difference_moments(felt: float, model: RatingModel, design: Design) -> tuple[float, float]:
    """(mu_d, sigma_d): mean and SD over participants of the paired difference d_i.

    ``felt`` is the felt difference S of the pair (:func:`experiment.session.observer.felt`);
    d_i = mean of R ratings of the level - mean of C ratings of the control pairs; see the
    module docstring for the quadrature.
    """
    if not (felt >= 0 and math.isfinite(felt)):
        raise InputError(f"felt difference must be a finite number >= 0, got {felt!r}")
    z, w = _nodes(QUADRATURE_NODES)
    gain = np.exp(model.gain_sd * z)[:, None]
    bias = (model.bias_sd * z)[None, :]
    ww = w[:, None] * w[None, :]
    mu_s, v_s = _rating_moments(felt, model, gain, bias)
    mu_0, v_0 = _rating_moments(0.0, model, gain, bias)
    diff = mu_s - mu_0
    mean = float(np.sum(ww * diff))
    between = float(np.sum(ww * diff * diff)) - mean * mean
    within = float(np.sum(ww * (v_s / design.repetitions + v_0 / design.controls)))
    return mean, math.sqrt(max(between, 0.0) + within)


def noncentrality(felt: float, model: RatingModel, design: Design) -> float:
    """delta = sqrt(n) mu_d / sigma_d of the paired t statistic."""
    mean, sd = difference_moments(felt, model, design)
    if sd == 0.0:
        return math.inf if mean > 0 else 0.0
    return math.sqrt(design.participants) * mean / sd


def power(felt: float, model: RatingModel, design: Design, alpha: float | None = None) -> float:
    """Probability that the paired t-test at ``alpha`` (default the design's) is significant:
    P(T_{n-1, delta} > t_{1-alpha, n-1}) one-sided; two-sided also counts the lower tail."""
    from scipy import stats

    a = design.alpha if alpha is None else alpha
    delta = noncentrality(felt, model, design)
    df = design.participants - 1
    if math.isinf(delta):
        return 1.0
    if design.alternative == "greater":
        return float(stats.nct.sf(stats.t.isf(a, df), df, delta))
    crit = stats.t.isf(a / 2, df)
    return float(stats.nct.sf(crit, df, delta) + stats.nct.cdf(-crit, df, delta))


def predicted_p(felt: float, model: RatingModel, design: Design) -> float:
    """p of the median outcome: P(T_{n-1} > median of T_{n-1, delta}), twice that for a
    two-sided test (the median t is >= 0: the compressed pair is never felt as less
    different than the control pairs)."""
    from scipy import stats

    delta = noncentrality(felt, model, design)
    df = design.participants - 1
    if math.isinf(delta):
        return 0.0
    p = float(stats.t.sf(stats.nct.median(df, delta), df))
    return p if design.alternative == "greater" else min(1.0, 2.0 * p)


def implied_level(
    felts: Sequence[float], model: RatingModel, design: Design
) -> tuple[int | None, list[float], list[float]]:
    """The paper rule on predicted p's: index of the most compressed acceptable level.

    ``felts`` are the levels' felt differences S, least compressed first. Returns (index or
    None when even the mildest level is significant, predicted p's, adjusted p's), with the
    adjustment and the rule of the analysis itself.
    """
    from analysis.acceptable import LevelEvidence, paper_rule
    from analysis.multicomp import adjust

    p = [predicted_p(s, model, design) for s in felts]
    adj = [float(v) for v in adjust(p, design.correction)] if p else []
    evidence = [
        LevelEvidence(f"level{i}", f"level {i}", None, None, 1.0 - i / (len(p) + 1), pa, math.nan)
        for i, pa in enumerate(adj)
    ]
    result = paper_rule("model", "model", evidence, design.alpha)
    index = None if result.condition is None else int(result.condition[len("level") :])
    return index, p, adj


def _holm_adjusted(p: NDArray[np.float64], correction: str) -> NDArray[np.float64]:
    """Adjusted p of each row of ``p`` (replicates x levels): Holm, Bonferroni, BH or none."""
    m = p.shape[1]
    if correction == "none":
        return p
    if correction == "bonferroni":
        return np.minimum(p * m, 1.0)
    order = np.argsort(p, axis=1, kind="stable")
    ps = np.take_along_axis(p, order, axis=1)
    if correction == "holm":
        adj = np.maximum.accumulate(ps * (m - np.arange(m)), axis=1)
    elif correction == "fdr_bh":
        adj = np.minimum.accumulate((ps * m / np.arange(1, m + 1))[:, ::-1], axis=1)[:, ::-1]
    else:
        raise InputError(f"observer design: unknown correction {correction!r}")
    out = np.empty_like(p)
    np.put_along_axis(out, order, np.minimum(adj, 1.0), axis=1)
    return out


def simulate_family(
    felts: Sequence[float],
    model: RatingModel,
    design: Design,
    *,
    replicates: int = 4000,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Simulated studies of one texture x method: per level the rate of significance after
    the correction, and the distribution of the paper rule's outcome.

    Every replicate draws ``design.participants`` participants (gain, bias), their R ratings
    of each level and C ratings of the control pairs (shared by the levels, as in the
    analysis), the one-sided paired t-test of each level, the adjustment and the paper rule.
    Returns (rejection rate per level, P(acceptable = level i) for i = 0..m-1 followed by
    P(none acceptable)). The check of the closed forms, and the knife-edge measure.
    """
    from scipy import stats

    rng = np.random.default_rng(seed)
    n, reps, m = design.participants, int(replicates), len(felts)
    gain = np.exp(rng.normal(0.0, model.gain_sd, (reps, n)))
    bias = rng.normal(0.0, model.bias_sd, (reps, n))
    crit = np.asarray(sorted(model.criteria))

    def mean_rating(s: float, count: int) -> NDArray[np.float64]:
        psi = (gain * s + bias)[..., None] + rng.normal(0.0, model.noise_sd, (reps, n, count))
        return (psi[..., None] > crit).sum(axis=-1).mean(axis=-1)

    control = mean_rating(0.0, design.controls)
    p = np.empty((reps, m))
    for i, s in enumerate(felts):
        d = mean_rating(float(s), design.repetitions) - control
        mean = d.mean(axis=1)
        sd = d.std(axis=1, ddof=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = mean / (sd / math.sqrt(n))
        pv = stats.t.sf(t, n - 1)
        if design.alternative == "two-sided":
            pv = 2.0 * stats.t.sf(np.abs(t), n - 1)
        # zero variance: all differences equal; positive -> p 0, else not significant
        p[:, i] = np.where(sd > 0, pv, np.where(mean > 0, 0.0, 1.0))
    adj = _holm_adjusted(p, design.correction)
    sig = adj < design.alpha
    first = np.where(sig.any(axis=1), sig.argmax(axis=1), m)  # first significant level
    outcome = np.bincount(first, minlength=m + 1)[: m + 1] / reps  # acceptable = first - 1
    acceptable = np.concatenate([outcome[1:], outcome[:1]])  # i -> P(acceptable = i); none last
    return sig.mean(axis=0), acceptable
