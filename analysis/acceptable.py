"""The acceptable compression level of one texture x method, by three rules.

Levels are ordered by data size (``data_size_ratio``), from the least to the most
compressed, so the rules do not depend on whether a method's parameter grows or shrinks
with compression (L falls, b0 rises). Each level's null hypothesis is "not felt as more
different from the reference than the reference is from itself" (one-sided by default,
see :mod:`analysis.ttest`); a rejection says the level *differs*.

- **paper** (after Okamoto & Yamada 2013): the most compressed level such that it and
  every less compressed level show no significant difference (adjusted p >= alpha). The
  claims "level k differs" are those of the adjusted tests, so the correction (Holm by
  default) bounds the family-wise error rate (FWER) of those claims by alpha. A level
  whose test is undefined stops the walk, except when every paired difference is exactly
  0 (identical ratings: no difference by any standard).
- **sequence**: the fixed-sequence procedure (Maurer, Hothorn & Lehmacher 1995; Westfall
  & Krishen 2001). The order is fixed before the data: from the most compressed level,
  where a difference is expected first, toward the least compressed. Each level is tested
  at the full alpha (unadjusted p) and only while every more compressed level has been
  found to differ; the first level that does not differ ends the sequence and is the
  acceptable level. A false claim needs the first true null hypothesis met on the way to
  be rejected, which has probability <= alpha, so the FWER is <= alpha in the strong
  sense with no Holm-type division of alpha. Running the other way (from the mildest
  level, each at full alpha, stopping at the first significant one) would be the paper
  rule without correction: under the global null its FWER is up to ``1 - (1 - alpha)^m``.
  When a level milder than the acceptable one has an unadjusted p < alpha (the effect is
  not monotone in compression) the reason says so.
- **equivalence**: the most compressed level such that it and every less compressed level
  are shown equivalent to the reference within the margin (adjusted p < alpha) and none
  of them differs by the paper rule's tests, so it never passes a level beyond one that
  differs. Under the one-sided question (``alternative="greater"``) the evidence is the
  non-inferiority test, TOST's upper one-sided test alone (H0: mean difference >= +margin):
  a level rated *less* different than the reference is acceptable, not "inequivalent";
  with ``"two-sided"`` it is the full TOST (Schuirmann 1987). Walking from the mildest level and stopping at the first
  failure is the step-down procedure of Hsu & Berger (1999): each equivalence claim is
  made only when every milder one was, so the FWER of the claims is <= alpha even at the
  unadjusted level (``--correction none``); the chosen correction makes it conservative.

References
----------
.. [1] W. Maurer, L. A. Hothorn and W. Lehmacher, "Multiple comparisons in drug clinical
   trials and preclinical assays: a-priori ordered hypotheses," in Biometrie in der
   chemisch-pharmazeutischen Industrie 6 (J. Vollmar, ed.), Fischer, 1995, pp. 3-21.
.. [2] P. H. Westfall and A. Krishen, "Optimally weighted, fixed sequence and gatekeeper
   multiple testing procedures," J. Statist. Plann. Inference 99:25-40, 2001.
.. [3] J. C. Hsu and R. L. Berger, "Stepwise confidence intervals without multiplicity
   adjustment for dose-response and toxicity studies," J. Amer. Statist. Assoc.
   94:468-482, 1999.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = [
    "RULES",
    "LevelEvidence",
    "Acceptable",
    "paper_rule",
    "sequence_rule",
    "equivalence_rule",
    "apply_rules",
]

#: Accepted rule names (``analyze --rule``, the protocol's ``analysis.rule``).
RULES = ("paper", "sequence", "equivalence")


@dataclass(frozen=True)
class LevelEvidence:
    """What the rules need to know about one compressed level.

    ``p_adjusted`` and ``p`` are the adjusted and unadjusted p of the difference test (for
    the chosen alternative); ``p_tost_adjusted`` is the adjusted p of the equivalence
    evidence (non-inferiority under "greater", TOST under "two-sided").
    """

    condition: str
    label: str
    levels: int | None
    shift_db: float | None
    data_size_ratio: float
    p_adjusted: float
    p_tost_adjusted: float
    all_differences_zero: bool = False
    p: float = math.nan


@dataclass(frozen=True)
class Acceptable:
    """The acceptable level by one rule, or ``condition is None`` when there is none.

    ``differs`` lists the conditions the rule declares different from the reference;
    ``equivalent`` those it declares equivalent (equivalence rule only).
    """

    texture: str
    method: str
    rule: str  # one of RULES
    condition: str | None
    label: str | None
    levels: int | None
    shift_db: float | None
    data_size_ratio: float | None
    reason: str
    differs: tuple[str, ...] = ()
    equivalent: tuple[str, ...] = ()
    #: True when the rule stopped at a level it could not test (too few pairs, no
    #: variance): "none" then means "not known", not "every level differs"
    untested: bool = False

    def as_dict(self) -> dict:
        """JSON-able dict (full precision)."""
        d = dict(self.__dict__)
        d["differs"] = list(self.differs)
        d["equivalent"] = list(self.equivalent)
        return d


def _ordered(levels: Sequence[LevelEvidence]) -> list[LevelEvidence]:
    """Least compressed first."""
    return sorted(levels, key=lambda e: (-e.data_size_ratio, e.condition))


def _result(
    texture: str,
    method: str,
    rule: str,
    e: LevelEvidence | None,
    reason: str,
    differs: Sequence[str] = (),
    equivalent: Sequence[str] = (),
    untested: bool = False,
) -> Acceptable:
    extra = (tuple(differs), tuple(equivalent), untested)
    if e is None:
        return Acceptable(texture, method, rule, None, None, None, None, None, reason, *extra)
    return Acceptable(
        texture,
        method,
        rule,
        e.condition,
        e.label,
        e.levels,
        e.shift_db,
        e.data_size_ratio,
        reason,
        *extra,
    )


def _pct(r: float) -> str:
    return f"{100 * r:.1f} %"


def _sig(p: float, alpha: float) -> bool:
    return math.isfinite(p) and p < alpha


def _adjusted_differs(levels: Sequence[LevelEvidence], alpha: float) -> list[str]:
    return [e.condition for e in _ordered(levels) if _sig(e.p_adjusted, alpha)]


def paper_rule(
    texture: str, method: str, levels: Sequence[LevelEvidence], alpha: float
) -> Acceptable:
    """Most compressed level with no significant difference at it or any milder level.

    Examples
    --------
    >>> ev = [LevelEvidence(f"w/linear/L{L}", f"L = {L}", L, None, r, p, 0.01)
    ...       for L, r, p in [(14, .238, .9), (12, .224, .5), (10, .208, .01), (8, .1875, .6)]]
    >>> paper_rule("w", "linear", ev, 0.05).levels
    12
    """
    ordered = _ordered(levels)
    differs = _adjusted_differs(levels, alpha)
    best: LevelEvidence | None = None
    why = "no level differs significantly" if ordered else "no compressed level"
    untested = False
    for e in ordered:
        p = e.p_adjusted
        if _sig(p, alpha):
            why = f"{e.label} ({_pct(e.data_size_ratio)}) differs (adjusted p = {p:.3g})"
            break
        if not math.isfinite(p) and not e.all_differences_zero:
            why = f"{e.label} ({_pct(e.data_size_ratio)}) could not be tested"
            untested = True
            break
        best = e
    else:
        return _result(texture, method, "paper", best, why, differs)
    why = f"next level {why}" if best is not None else f"least compressed level {why}"
    return _result(texture, method, "paper", best, why, differs, untested=untested)


def sequence_rule(
    texture: str, method: str, levels: Sequence[LevelEvidence], alpha: float
) -> Acceptable:
    """Fixed-sequence procedure from the most compressed level, each test at full alpha.

    Examples
    --------
    >>> ev = [LevelEvidence(f"w/linear/L{L}", f"L = {L}", L, None, r, 1.0, 1.0, p=p)
    ...       for L, r, p in [(14, .238, .9), (12, .224, .04), (10, .208, .01), (8, .1875, .001)]]
    >>> a = sequence_rule("w", "linear", ev, 0.05)
    >>> a.levels, a.differs
    (14, ('w/linear/L8', 'w/linear/L10', 'w/linear/L12'))
    """
    ordered = _ordered(levels)
    if not ordered:
        return _result(texture, method, "sequence", None, "no compressed level")
    rejected: list[str] = []
    for i in range(len(ordered) - 1, -1, -1):
        e = ordered[i]
        if _sig(e.p, alpha):
            rejected.append(e.condition)
            continue
        if not math.isfinite(e.p) and not e.all_differences_zero:
            why = f"{e.label} ({_pct(e.data_size_ratio)}) could not be tested; the sequence ends"
            return _result(texture, method, "sequence", None, why, rejected, untested=True)
        p = "identical ratings" if not math.isfinite(e.p) else f"p = {e.p:.3g}"
        why = f"first level in the sequence not shown to differ ({p} >= {alpha:g})"
        if rejected:
            why += f"; every more compressed level differs ({len(rejected)} tested)"
        odd = [o for o in ordered[:i] if _sig(o.p, alpha)]
        if odd:
            o = odd[0]
            why += (
                f"; not monotone: the milder {o.label} has unadjusted p = {o.p:.3g} < {alpha:g}"
                " (outside the sequence)"
            )
        return _result(texture, method, "sequence", e, why, rejected)
    return _result(
        texture,
        method,
        "sequence",
        None,
        f"every level differs (unadjusted p < {alpha:g} down to the least compressed)",
        rejected,
    )


def equivalence_rule(
    texture: str, method: str, levels: Sequence[LevelEvidence], alpha: float
) -> Acceptable:
    """Most compressed level such that it and every milder one are shown equivalent and
    none of them differs.

    Examples
    --------
    >>> ev = [LevelEvidence(f"w/linear/L{L}", f"L = {L}", L, None, r, p, pt)
    ...       for L, r, p, pt in [(16, .25, .9, .01), (14, .238, 1e-7, .9), (12, .224, .5, .01)]]
    >>> equivalence_rule("w", "linear", ev, 0.05).levels  # never beyond L = 14, which differs
    16
    """
    ordered = _ordered(levels)
    differs = _adjusted_differs(levels, alpha)
    best: LevelEvidence | None = None
    passed: list[str] = []
    why = "every level shown equivalent" if ordered else "no compressed level"
    untested = False
    for e in ordered:
        where = f"{e.label} ({_pct(e.data_size_ratio)})"
        if _sig(e.p_adjusted, alpha):
            why = f"{where} differs (adjusted p = {e.p_adjusted:.3g})"
            break
        if not _sig(e.p_tost_adjusted, alpha):
            pt = e.p_tost_adjusted
            untested = not math.isfinite(pt)
            shown = f"equivalence adjusted p = {pt:.3g}" if not untested else "no test"
            why = f"{where} not shown equivalent ({shown})"
            break
        best = e
        passed.append(e.condition)
    else:
        return _result(texture, method, "equivalence", best, why, differs, passed)
    why = f"next level {why}" if best is not None else f"least compressed level {why}"
    return _result(texture, method, "equivalence", best, why, differs, passed, untested)


_RULE_FUNCS: dict[str, Callable[[str, str, Sequence[LevelEvidence], float], Acceptable]] = {
    "paper": paper_rule,
    "sequence": sequence_rule,
    "equivalence": equivalence_rule,
}


def apply_rules(
    texture: str, method: str, levels: Sequence[LevelEvidence], alpha: float
) -> dict[str, Acceptable]:
    """Every rule of :data:`RULES` on one texture x method, by name."""
    return {name: f(texture, method, levels, alpha) for name, f in _RULE_FUNCS.items()}
