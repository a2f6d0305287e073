"""Pair-order effect: does it matter whether the reference or the compressed texture came first?

Every compressed pair is presented in one of two orders (``pair_order``:
``reference_first`` or ``compressed_first``). A rating that depends on the order (a
time-order error, e.g. the second stimulus of a pair felt as rougher) adds noise to the
comparison with the reference and, when a participant met one order more often, bias.

For each compressed condition, a participant's order effect is
``mean rating (reference first) - mean rating (compressed first)`` over their trials of
that condition; participants who met only one order are left out. The effect is tested
against 0 by a two-sided one-sample t-test across participants (:func:`analysis.ttest.paired_ttest`
of the two means), with its 95 % CI. **Overall**, each participant's effects are averaged
over the conditions where they met both orders and tested the same way. The per-condition
p values are adjusted over all conditions with the analysis's correction.

Control pairs are left out: both of their stimuli are the reference.

References
----------
.. [1] Å. Hellström, "The time-order error and its relatives: mirrors of cognitive
   processes in comparing," Psychol. Bull. 97(1):35-61, 1985.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.multicomp import adjust
from analysis.ttest import paired_ttest

__all__ = ["OrderEffect", "order_effects"]

_FIRST = ("reference_first", "compressed_first")
_COLUMNS = ("condition", "subject", "pair_order", "rating", "texture", "method")
_EMPTY = (pd.Index([]), np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class OrderEffect:
    """The order effect of one condition (``scope`` a condition id) or ``"overall"``.

    ``mean`` is reference-first minus compressed-first, in scale points, over ``n``
    participants who met both orders.
    """

    scope: str
    texture: str | None
    method: str | None
    n: int
    mean: float
    ci_low: float
    ci_high: float
    t: float
    p: float
    p_adjusted: float
    note: str = ""

    def as_dict(self) -> dict:
        """JSON-able dict."""
        return dict(self.__dict__)


def _all_per_participant(comp: pd.DataFrame) -> dict[str, tuple[pd.Index, np.ndarray, np.ndarray]]:
    """Condition -> (subjects, mean rating with the reference first, with the compressed
    texture first) of the participants who met both orders, for every condition of
    ``comp`` from one grouped mean (not one pivot table per condition); conditions and
    subjects in sorted order. Integer ratings (the schema's) take :func:`_integer_means`."""
    rating = comp["rating"].to_numpy(float)
    if rating.size and np.isfinite(rating).all() and (rating == np.round(rating)).all():
        if float(np.abs(rating).sum()) < 2.0**52:
            counted = _integer_means(comp, rating)
            if counted is not None:
                return counted
    means = comp.groupby(["condition", "subject", "pair_order"], sort=True)["rating"].mean()
    wide = means.unstack("pair_order")
    if not all(c in wide.columns for c in _FIRST):
        return {}
    first = wide[_FIRST[0]].to_numpy(float)
    second = wide[_FIRST[1]].to_numpy(float)
    both = ~(np.isnan(first) | np.isnan(second))
    conds = wide.index.get_level_values("condition")
    subjects = wide.index.get_level_values("subject")
    codes, names = pd.factorize(conds)  # sorted by condition: each a contiguous run
    bounds = np.flatnonzero(np.diff(codes)) + 1
    out = {}
    for start, stop in zip(
        np.concatenate([[0], bounds]), np.concatenate([bounds, [codes.size]]), strict=True
    ):
        keep = np.flatnonzero(both[start:stop]) + start
        out[str(names[codes[start]])] = (subjects[keep], first[keep], second[keep])
    return out


def _integer_means(
    comp: pd.DataFrame, rating: np.ndarray
) -> dict[str, tuple[pd.Index, np.ndarray, np.ndarray]] | None:
    """:func:`_all_per_participant` of whole-number ratings by counting: each cell's sum of
    ratings is exact in float64 whatever the order of the additions (integers below 2^53),
    so sum / count is the grouped mean's value bit for bit, from two ``np.bincount`` over
    (condition, subject, order) cells instead of a group-by and an unstack. None where a
    condition or subject is missing (the group-by leaves those rows out)."""
    cond, cond_names = pd.factorize(comp["condition"], sort=True)
    subj, subj_names = pd.factorize(comp["subject"], sort=True)
    if cond.size and min(int(cond.min()), int(subj.min())) < 0:
        return None
    second = comp["pair_order"].to_numpy() == _FIRST[1]
    cells = (cond.astype(np.intp) * subj_names.size + subj) * 2 + second
    size = cond_names.size * subj_names.size * 2
    count = np.bincount(cells, minlength=size).reshape(cond_names.size, subj_names.size, 2)
    total = np.bincount(cells, weights=rating, minlength=size).reshape(count.shape)
    both: np.ndarray = np.all(count > 0, axis=2)
    out = {}
    for c in np.flatnonzero(both.any(axis=1)).tolist():
        keep = np.flatnonzero(both[c])
        mean = total[c, keep] / count[c, keep]
        out[str(cond_names[c])] = (subj_names[keep], mean[:, 0], mean[:, 1])
    return out


def _overall(per_subject: list[tuple[pd.Index, np.ndarray]]) -> np.ndarray:
    """Each participant's order effect averaged over the conditions where they met both
    orders (``per_subject``: the conditions' subjects and effects, in the report's order),
    participants in order of first appearance: what the columns' outer join and a row mean
    skipping NaN give (the sum over conditions in their order, over the count), without
    aligning a Series per condition."""
    subjects = np.concatenate([np.asarray(subj, dtype=object) for subj, _ in per_subject])
    column = pd.Index(pd.unique(subjects)).get_indexer(subjects)  # by first appearance
    row = np.repeat(np.arange(len(per_subject)), [len(subj) for subj, _ in per_subject])
    table = np.zeros((len(per_subject), int(column.max()) + 1))
    table[row, column] = np.concatenate([effect for _, effect in per_subject])
    count = np.bincount(column, minlength=table.shape[1]).astype(float)
    # the conditions added left to right, as pandas adds a row across that frame's columns
    # (np.sum would add a single participant's pairwise: other last bits)
    total = np.zeros(table.shape[1])
    for effects in table:
        total += effects
    return total[count > 0] / count[count > 0]


def _effect(
    scope: str, tex: str | None, meth: str | None, first: np.ndarray, second: np.ndarray
) -> OrderEffect:
    n = int(first.size)
    if n == 0:
        nan = math.nan
        return OrderEffect(
            scope, tex, meth, 0, nan, nan, nan, nan, nan, nan, "no participant met both orders"
        )
    r = paired_ttest(
        first,
        second,
        dz_ci=False,  # not reported: the effect is in scale points
        signed_rank=False,  # likewise
        describe=False,  # only the differences are reported
    )
    return OrderEffect(
        scope, tex, meth, n, r.mean_diff, r.ci_low, r.ci_high, r.t, r.p, math.nan, r.note
    )


def order_effects(
    trials: pd.DataFrame, conditions: Sequence[str], correction: str = "holm"
) -> tuple[OrderEffect, ...]:
    """Order effect per compressed condition (in ``conditions`` order) and ``"overall"`` last.

    Parameters
    ----------
    trials : pandas.DataFrame
        Rated trials with ``subject``, ``condition``, ``texture``, ``method``,
        ``pair_order``, ``rating`` and ``is_control``.
    conditions : sequence of str
        The compressed conditions to report.
    correction : str
        Adjustment of the per-condition p values (:func:`analysis.multicomp.adjust`).

    Returns
    -------
    tuple of OrderEffect
        Empty when the trials carry no ``pair_order`` (e.g. an import without it).
    """
    if "pair_order" not in trials.columns or trials["pair_order"].isna().all():
        return ()
    rows = ~trials["is_control"].to_numpy(bool) & trials["pair_order"].isin(_FIRST).to_numpy()
    comp = trials.loc[rows, list(_COLUMNS)]  # the columns used, not a copy of every one
    out: list[OrderEffect] = []
    per_subject: list[tuple[pd.Index, np.ndarray]] = []
    firsts = comp.drop_duplicates("condition")
    names = dict(
        zip(firsts["condition"], zip(firsts["texture"], firsts["method"], strict=True), strict=True)
    )
    tables = _all_per_participant(comp)
    for cond in conditions:
        if cond not in names:
            nan = math.nan
            out.append(OrderEffect(cond, None, None, 0, nan, nan, nan, nan, nan, nan, "no ratings"))
            continue
        subjects, first, second = tables.get(cond, _EMPTY)
        out.append(_effect(cond, str(names[cond][0]), str(names[cond][1]), first, second))
        if first.size:
            per_subject.append((subjects, first - second))
    p_adj = adjust([e.p for e in out], correction)
    out = [
        OrderEffect(**{**e.__dict__, "p_adjusted": float(pa)})
        for e, pa in zip(out, p_adj, strict=True)
    ]
    if per_subject:
        overall = _overall(per_subject)
        e = _effect("overall", None, None, overall, np.zeros(overall.size))
        out.append(OrderEffect(**{**e.__dict__, "p_adjusted": e.p}))
    else:
        out.append(_effect("overall", None, None, np.zeros(0), np.zeros(0)))
    return tuple(out)
