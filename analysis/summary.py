"""From trials to the study's answer: participant means, tests per level, acceptable levels.

The procedure follows Okamoto & Yamada (2013), who compared the scores of each compressed
texture with those of the uncompressed one by paired t-tests:

1. Each participant's score for a condition (texture x method x level) is their mean
   rating over its repetitions; their reference score for a texture is their mean over
   the uncompressed control pairs of that texture.
2. Per texture x method, an omnibus repeated-measures ANOVA over the reference and the
   levels (:mod:`analysis.anova`); its post-hoc comparisons are
3. the paired t-tests of every level against the reference (:mod:`analysis.ttest`), one-
   sided by default (``alternative="greater"``: rated more different than the reference),
   with p adjusted over the levels of the texture x method (:mod:`analysis.multicomp`),
   the Wilcoxon signed-rank test and TOST (:mod:`analysis.equivalence`, adjusted likewise);
   the two-sided p is kept, and a note names every level whose two-sided test finds it
   rated significantly *less* different than the reference;
4. the acceptable level by every rule of :mod:`analysis.acceptable` (paper, sequence,
   equivalence; ``settings.rule`` names the one the reports lead with);
5. robustness checks: the pair-order effect (:mod:`analysis.order`) and, on request, the
   ordinal and mixed models of :mod:`analysis.models` with a note wherever their decision
   differs from the t-test's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from analysis import DZ_STANDARDISER
from analysis.acceptable import RULES, Acceptable, LevelEvidence, apply_rules
from analysis.anova import RMAnova, rm_anova
from analysis.equivalence import Tost, tost_paired
from analysis.load import Dataset, Settings
from analysis.models import MODELS, ModelEffect, disagreements, untested
from analysis.multicomp import adjust
from analysis.order import OrderEffect, order_effects
from analysis.power import achieved_power, detectable_dz
from analysis.ttest import PairedTest, paired_ttest, with_dz_cis

__all__ = [
    "ConditionResult",
    "MethodResult",
    "Reference",
    "StudyResult",
    "PowerRow",
    "level_label",
    "summarize",
    "power_rows",
]

#: Method display order (the paper's, then the combinations).
METHOD_ORDER = ("linear", "log", "threshold", "threshold+linear", "threshold+log")


def level_label(method: str, levels: int | None, shift_db: float | None) -> str:
    """Human label of a level: ``L = 14``, ``b0 = 4 dB``, ``b0 = 4 dB, L = 14``."""
    parts = []
    if shift_db is not None and not (isinstance(shift_db, float) and math.isnan(shift_db)):
        parts.append(f"b0 = {float(shift_db):g} dB")
    if levels is not None and not (isinstance(levels, float) and math.isnan(levels)):
        parts.append(f"L = {int(levels)}")
    return ", ".join(parts) or method


@dataclass(frozen=True)
class Reference:
    """A texture's reference scores (participant means over the control pairs)."""

    texture: str
    n: int
    mean: float
    sd: float


@dataclass(frozen=True)
class ConditionResult:
    """Every figure for one compressed level, at full precision."""

    texture: str
    method: str
    condition: str
    label: str
    levels: int | None
    shift_db: float | None
    data_size_ratio: float
    raters: int  # participants with at least one rating of the level
    mean: float  # mean over those participants of their mean score (paired or not)
    sd: float
    test: PairedTest
    p_adjusted: float
    tost: Tost
    p_tost_adjusted: float
    note: str
    p_two_sided_adjusted: float = math.nan
    wilcoxon_p_adjusted: float = math.nan
    p_noninferiority_adjusted: float = math.nan
    #: The adjusted p of the equivalence evidence the rules use: the non-inferiority test
    #: (TOST's upper bound alone) under ``alternative="greater"``, the TOST p otherwise.
    p_equivalence_adjusted: float = math.nan

    def shown_equivalent(self, alpha: float) -> bool:
        """True if this level is shown equivalent to the reference on its own: its adjusted
        equivalence p (:attr:`p_equivalence_adjusted`) is below ``alpha``. The tables' and the
        figure's ``†``; the equivalence rule's acceptable level also needs every milder
        level shown equivalent."""
        p = self.p_equivalence_adjusted
        return p is not None and math.isfinite(p) and p < alpha

    def as_row(self) -> dict:
        """The JSON/CSV row (``docs/explanation/statistics.md`` lists the keys)."""
        t = self.test
        return {
            "texture": self.texture,
            "method": self.method,
            "condition": self.condition,
            "label": self.label,
            "levels": self.levels,
            "shift_db": self.shift_db,
            "data_size_ratio": self.data_size_ratio,
            "raters": self.raters,
            "n": t.n,
            "mean": self.mean,
            "sd": self.sd,
            "paired_mean": t.mean_x,
            "paired_sd": t.sd_x,
            "ref_mean": t.mean_y,
            "ref_sd": t.sd_y,
            "mean_diff": t.mean_diff,
            "sd_diff": t.sd_diff,
            "ci_low": t.ci_low,
            "ci_high": t.ci_high,
            "ci_level": t.confidence,
            "t": t.t,
            "df": t.df,
            "p": t.p,
            "p_adjusted": self.p_adjusted,
            "alternative": t.alternative,
            "p_two_sided": t.p_two_sided,
            "p_two_sided_adjusted": self.p_two_sided_adjusted,
            "dz": t.dz,
            "dz_ci_low": t.dz_ci_low,
            "dz_ci_high": t.dz_ci_high,
            "dz_standardiser": DZ_STANDARDISER,
            "wilcoxon_w": t.wilcoxon_w,
            "wilcoxon_p": t.wilcoxon_p,
            "wilcoxon_p_adjusted": self.wilcoxon_p_adjusted,
            "tost_margin": self.tost.margin,
            "tost_p": self.tost.p,
            "tost_p_adjusted": self.p_tost_adjusted,
            "noninferiority_p": self.tost.p_upper,
            "noninferiority_p_adjusted": self.p_noninferiority_adjusted,
            "equivalence_p_adjusted": self.p_equivalence_adjusted,
            "note": self.note,
        }


@dataclass(frozen=True)
class MethodResult:
    """One texture x method: its levels (least compressed first), ANOVA and rules.

    ``models`` holds the second-opinion effects (:mod:`analysis.models`) of its levels,
    empty unless they were requested.
    """

    texture: str
    method: str
    conditions: tuple[ConditionResult, ...]
    anova: RMAnova
    paper: Acceptable
    equivalence: Acceptable
    sequence: Acceptable | None = None
    models: tuple[ModelEffect, ...] = ()

    def acceptable(self, rule: str) -> Acceptable:
        """The acceptable level by ``rule`` (one of :data:`analysis.acceptable.RULES`)."""
        if rule not in RULES:
            raise ValueError(f"unknown rule {rule!r}")
        got = getattr(self, rule)
        if got is None:  # pragma: no cover - summarize always sets it
            raise ValueError(f"rule {rule!r} was not computed")
        return got

    def rules(self) -> tuple[Acceptable, ...]:
        """The acceptable level by every rule, in :data:`RULES` order."""
        return tuple(self.acceptable(r) for r in RULES)


@dataclass(frozen=True)
class StudyResult:
    """The whole analysis.

    ``order`` holds the pair-order effects (every compressed condition, then
    ``"overall"``); ``models`` names the second-opinion models that were fitted.
    """

    settings: Settings
    references: tuple[Reference, ...]
    methods: tuple[MethodResult, ...]
    notes: tuple[str, ...]
    #: Who answered: ``people``, ``simulated`` or ``mixed`` (:attr:`analysis.load.Dataset.origin`).
    origin: str = "people"
    #: The line every table, plot and JSON carries when the data are not all people's.
    origin_text: str | None = None
    #: The simulated or mixed sessions (named when mixed with people's).
    simulated_sessions: tuple[str, ...] = ()
    order: tuple[OrderEffect, ...] = ()
    models: tuple[str, ...] = ()

    def rows(self) -> list[dict]:
        """Every condition's row, in table order."""
        return [c.as_row() for m in self.methods for c in m.conditions]


@dataclass(frozen=True)
class PowerRow:
    """Achieved power of one level's paired t-test."""

    texture: str
    method: str
    condition: str
    n: int
    dz: float
    power_observed: float  # post hoc, at the observed d_z (descriptive only)
    target_dz: float
    power_target: float  # power this n had to detect target_dz
    detectable_dz: float  # smallest d_z this n detects with `power`
    power: float


def _method_key(m: str) -> tuple[int, str]:
    return (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER), m)


def _none_if_nan(v: Any) -> Any:
    """``None`` for a missing level or shift (``None`` or NaN in the conditions table)."""
    if v is None:
        return None
    if isinstance(v, float | np.floating) and math.isnan(v):
        return None
    return v


_EMPTY = pd.Series(dtype=float)


def _split(means: pd.Series) -> dict[Any, pd.Series]:
    """A (key, subject)-indexed Series, sorted, as key -> its subject-indexed part (the
    parts ``means.groupby(level=0)`` gives, cut from the sorted index's runs)."""
    if means.empty:
        return {}
    keys = means.index.get_level_values(0)
    subjects = means.index.get_level_values(1)
    values = means.to_numpy()
    codes, names = pd.factorize(keys)
    bounds = np.flatnonzero(np.diff(codes)) + 1
    starts = np.concatenate([[0], bounds])
    stops = np.concatenate([bounds, [codes.size]])
    return {
        names[codes[a]]: pd.Series(values[a:b], index=subjects[a:b], name=means.name)
        for a, b in zip(starts.tolist(), stops.tolist(), strict=True)
    }


def _paired(x: pd.Series, y: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """The scores of the participants in both (subject-indexed, sorted) Series and not NaN
    in either, in subject order: ``pd.concat([x, y], axis=1, join="inner").dropna()``."""
    _, ix, iy = np.intersect1d(
        x.index.to_numpy(dtype=object),
        y.index.to_numpy(dtype=object),
        assume_unique=True,
        return_indices=True,
    )
    xs = x.to_numpy(float)[ix]
    ys = y.to_numpy(float)[iy]
    keep = ~(np.isnan(xs) | np.isnan(ys))
    return xs[keep], ys[keep]


def summarize(
    ds: Dataset,
    settings: Settings | None = None,
    *,
    confidence: float = 0.95,
    models: tuple[str, ...] = (),
) -> StudyResult:
    """Run the analysis of a loaded dataset.

    Parameters
    ----------
    ds : Dataset
        From :func:`analysis.load.load_dataset`.
    settings : Settings, optional
        Defaults to ``ds.settings``.
    confidence : float
        Coverage of the CIs of the mean difference and of d_z (95 % as in the paper).
    models : tuple of str
        Second-opinion models to fit per texture x method (names in
        :data:`analysis.models.MODELS`; they cost seconds on a large study).
    """
    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise ValueError(f"unknown model(s): {', '.join(unknown)}")
    st = settings or ds.settings
    trials = ds.trials
    notes: list[str] = list(getattr(ds, "notes", ()))
    means = trials.groupby(["condition", "subject"], sort=True)["rating"].mean()
    ref_rows = trials[trials["is_control"].astype(bool)]
    ref = ref_rows.groupby(["texture", "subject"], sort=True)["rating"].mean()
    textures = sorted(set(ds.conditions["texture"]))
    # per condition and per texture, the participants' means (subject-indexed, sorted), split
    # once rather than looked up in the two-level Series once per level
    by_condition = _split(means)
    by_texture = _split(ref)
    references = []
    for tex in textures:
        r = by_texture.get(tex, _EMPTY)
        references.append(
            Reference(
                tex,
                int(r.size),
                float(r.mean()) if r.size else math.nan,
                float(r.std(ddof=1)) if r.size > 1 else math.nan,
            )
        )
        if r.size == 0:
            notes.append(
                f"{tex}: no rated control pair, so no reference score; its levels cannot be tested"
            )
    methods: list[MethodResult] = []
    families = []
    comp = ds.conditions[ds.conditions["method"] != "none"]
    for (tex, method), grp in sorted(
        comp.groupby(["texture", "method"]), key=lambda kv: (kv[0][0], _method_key(kv[0][1]))
    ):
        grp = grp.sort_values(["data_size_ratio", "condition"], ascending=[False, True])
        r = by_texture.get(tex, _EMPTY)
        tests: list[tuple[dict, PairedTest, Tost, np.ndarray, str]] = []
        wide = {"reference": r}
        for c in grp.itertuples(index=False):
            cond_means = by_condition.get(c.condition, _EMPTY)
            wide[c.condition] = cond_means
            x, y = _paired(cond_means, r)
            test = paired_ttest(
                x, y, confidence=confidence, alternative=st.alternative, dz_ci=False
            )
            tost = tost_paired(x, y, st.equivalence_margin)
            if c.rated == 0:
                note = f"nobody rated this level ({c.trials} trial(s), all skipped)"
            elif r.size == 0:
                note = "no reference score (no rated control pair)"
            elif cond_means.size > x.size:
                note = (
                    f"{cond_means.size - x.size} participant(s) without a "
                    f"reference score left out; {test.note}".rstrip("; ")
                )
            else:
                note = test.note
            if x.size >= 2 and np.ptp(np.concatenate([x, y])) == 0:
                note = f"all ratings identical ({x[0]:g}); {note}".rstrip("; ")
            tests.append((c._asdict(), test, tost, cond_means.to_numpy(float), note))
        families.append((tex, method, tests, wide))
    # the d_z CIs of every level of every family in one vectorised call
    cis = iter(with_dz_cis([t for _, _, tests, _ in families for _, t, _, _, _ in tests]))
    for tex, method, tests, wide in families:
        tests = [(c, next(cis), tost, s, n) for c, _, tost, s, n in tests]
        p_adj = adjust([t.p for _, t, _, _, _ in tests], st.correction)
        p2_adj = adjust([t.p_two_sided for _, t, _, _, _ in tests], st.correction)
        w_adj = adjust([t.wilcoxon_p for _, t, _, _, _ in tests], st.correction)
        tost_adj = adjust([t.p for _, _, t, _, _ in tests], st.correction)
        ni_adj = adjust([t.p_upper for _, _, t, _, _ in tests], st.correction)
        conds = []
        for (c, test, tost, scores, note), pa, ta, p2a, wa, na in zip(
            tests, p_adj, tost_adj, p2_adj, w_adj, ni_adj, strict=True
        ):
            levels = _none_if_nan(c["levels"])
            shift = _none_if_nan(c["shift_db"])
            conds.append(
                ConditionResult(
                    texture=tex,
                    method=method,
                    condition=c["condition"],
                    label=level_label(method, levels, shift),
                    levels=None if levels is None else int(levels),
                    shift_db=None if shift is None else float(shift),
                    data_size_ratio=float(c["data_size_ratio"]),
                    raters=int(scores.size),
                    mean=float(scores.mean()) if scores.size else math.nan,
                    sd=float(scores.std(ddof=1)) if scores.size > 1 else math.nan,
                    test=test,
                    p_adjusted=float(pa),
                    tost=tost,
                    p_tost_adjusted=float(ta),
                    note=note,
                    p_two_sided_adjusted=float(p2a),
                    wilcoxon_p_adjusted=float(wa),
                    p_noninferiority_adjusted=float(na),
                    p_equivalence_adjusted=float(na if st.alternative == "greater" else ta),
                )
            )
        anova = rm_anova(pd.DataFrame(wide))
        evidence = [
            LevelEvidence(
                c.condition,
                c.label,
                c.levels,
                c.shift_db,
                c.data_size_ratio,
                c.p_adjusted,
                c.p_equivalence_adjusted,
                c.test.zero_variance and c.test.mean_diff == 0.0,
                c.test.p,
            )
            for c in conds
        ]
        rules = apply_rules(tex, method, evidence, st.alpha)
        fitted = (
            _second_opinions(
                trials[
                    (trials["texture"] == tex)
                    & (trials["is_control"].astype(bool) | (trials["method"] == method))
                ],
                conds,
                models,
                st,
                confidence,
            )
            if models
            else ()
        )
        notes += _less_different_notes(conds, st)
        notes += _disagreement_notes(conds, fitted, st.alpha)
        methods.append(
            MethodResult(
                tex,
                method,
                tuple(conds),
                anova,
                rules["paper"],
                rules["equivalence"],
                rules["sequence"],
                fitted,
            )
        )
    comp_ids = [c.condition for m in methods for c in m.conditions]
    order = order_effects(trials, comp_ids, st.correction)
    notes += _order_notes(order, st.alpha)
    return StudyResult(
        st,
        tuple(references),
        tuple(methods),
        tuple(notes),
        ds.origin,
        ds.origin_text(),
        ds.simulated_sessions,
        order,
        tuple(m for m in MODELS if m in models),
    )


def _second_opinions(
    fam_trials: pd.DataFrame,
    conds: list[ConditionResult],
    models: tuple[str, ...],
    st: Settings,
    confidence: float,
) -> tuple[ModelEffect, ...]:
    """The requested models of one family, their p adjusted over its levels."""
    from analysis.models import fit_mixed, fit_ordinal

    ids = [c.condition for c in conds]
    out: list[ModelEffect] = []
    for name, fit in (("ordinal", fit_ordinal), ("mixed", fit_mixed)):
        if name not in models:
            continue
        effects = fit(fam_trials, ids, alternative=st.alternative, confidence=confidence)
        adj = adjust([e.p for e in effects], st.correction)
        out += [
            ModelEffect(**{**e.__dict__, "p_adjusted": float(a)})
            for e, a in zip(effects, adj, strict=True)
        ]
    return tuple(out)


def _less_different_notes(conds: list[ConditionResult], st: Settings) -> list[str]:
    """Levels whose two-sided test finds them rated *less* different than the reference."""
    out = []
    for c in conds:
        p2 = c.p_two_sided_adjusted
        if math.isfinite(p2) and p2 < st.alpha and c.test.mean_diff < 0:
            how = (
                "the one-sided test does not count it as a difference"
                if st.alternative == "greater"
                else "the two-sided test counts it as a difference"
            )
            out.append(
                f"{c.condition} ({c.label}): rated less different than the reference "
                f"(difference {c.test.mean_diff:.3g}, two-sided adjusted p = {p2:.3g}); {how}"
            )
    return out


def _disagreement_notes(
    conds: list[ConditionResult], fitted: tuple[ModelEffect, ...], alpha: float
) -> list[str]:
    t_adj = {c.condition: c.p_adjusted for c in conds}
    out = []
    for name in MODELS:
        effects = [e for e in fitted if e.model == name]
        for cond, t_diff, m_diff in disagreements(t_adj, effects, alpha):
            e = next(x for x in effects if x.condition == cond)
            out.append(
                f"{cond}: the {name} model {'finds a difference' if m_diff else 'finds no difference'} "
                f"(adjusted p = {e.p_adjusted:.3g}) where the t-test "
                f"{'does' if t_diff else 'does not'} (adjusted p = {t_adj[cond]:.3g})"
            )
        missing = untested(t_adj, effects)
        if missing:
            out.append(
                f"the {name} model gives no test at {', '.join(missing)} (not estimable, "
                "see the second-opinion table): no second opinion there"
            )
    return out


def _order_notes(order: tuple[OrderEffect, ...], alpha: float) -> list[str]:
    out = []
    for e in order:
        if math.isfinite(e.p_adjusted) and e.p_adjusted < alpha:
            where = "over all conditions" if e.scope == "overall" else f"at {e.scope}"
            out.append(
                f"pair-order effect {where}: reference-first minus compressed-first = "
                f"{e.mean:.3g} points [{e.ci_low:.3g}, {e.ci_high:.3g}], n = {e.n}, "
                f"{'p' if e.scope == 'overall' else 'adjusted p'} = {e.p_adjusted:.3g}"
            )
    return out


def power_rows(
    result: StudyResult, *, target_dz: float = 0.5, power: float = 0.8
) -> list[PowerRow]:
    """Achieved power of every level's test at the study's alpha and alternative.

    ``power_observed`` uses the observed d_z ("post hoc power"); it is a monotone
    transform of p and only descriptive. ``power_target`` (the power this n had to detect
    ``target_dz``) and ``detectable_dz`` (the sensitivity at ``power``) are the figures
    to plan with. All three come from :mod:`analysis.power`, which gives 1 (not NaN) for
    very large effects.
    """
    a = result.settings.alpha
    alt = result.settings.alternative
    out = []
    for m in result.methods:
        for c in m.conditions:
            n = c.test.n
            out.append(
                PowerRow(
                    c.texture,
                    c.method,
                    c.condition,
                    n,
                    c.test.dz,
                    achieved_power(c.test.dz, n, a, alt),
                    target_dz,
                    achieved_power(target_dz, n, a, alt),
                    detectable_dz(n, power, a, alt),
                    power,
                )
            )
    return out
