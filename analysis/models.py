"""Second opinions beside the t-tests: an ordinal model and a linear mixed model.

The t-tests of :mod:`analysis.summary` reduce each participant's ratings to means and
treat the 0..3 scale as interval. A referee may ask whether the answer survives models
fitted to the trial-level ratings. Per texture x method (the reference's control pairs and
every level of the method), two models are fitted:

- **ordinal**: a cumulative-link (proportional-odds) model of the rating,
  ``logit P(Y <= j) = theta_j - (beta_level + u_participant)``
  (:class:`statsmodels.miscmodels.ordinal_model.OrderedModel`, ``distr="logit"``), with
  the levels as dummies against the reference and one fixed effect per participant. A
  level's ``estimate`` is its log cumulative odds ratio against the reference (> 0: rated
  more different). Participants whose ratings in the family all sit in the lowest or all
  in the highest category carry no information on the contrasts (their offset runs to
  infinity) and are left out of the fit; a level whose every rating is in the top (or
  bottom) category is completely separated from the rest, its estimate is +inf (-inf)
  and it is left out of the fit and reported as not estimable. Fitted by BFGS with the
  analytic gradient of the log-likelihood (:class:`_OrderedModelAnalytic`; statsmodels'
  own numerical gradient gives the same optimum about a hundred times more slowly) and
  the covariance from the numerical Jacobian of that gradient.
- **mixed**: a linear mixed model of the rating in scale points with a random intercept
  per participant (:class:`statsmodels.regression.mixed_linear_model.MixedLM`, REML),
  ``rating = mu + beta_level + u_participant + e``; a level's ``estimate`` is its mean
  difference from the reference in scale points, comparable with the t-test's
  ``mean_diff``. Unlike the t-test on participant means, it treats the trials of one
  participant and level as independent given the participant's intercept (no random
  slopes), so its CIs are narrower when participants disagree about a level.

Both report Wald CIs (two-sided, at the analysis's confidence) and the Wald p for the
chosen alternative, adjusted over the levels of the family by the chosen correction, as
the t-tests are. :func:`disagreements` names every level whose "differs" decision (adjusted
p < alpha) is not the t-test's.

References
----------
.. [1] P. McCullagh, "Regression models for ordinal data," J. R. Statist. Soc. B
   42:109-142, 1980.
.. [2] A. Agresti, Analysis of Ordinal Categorical Data, 2nd ed., Wiley, 2010, ch. 3 and 10.
.. [3] N. M. Laird and J. H. Ware, "Random-effects models for longitudinal data,"
   Biometrics 38:963-974, 1982.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "MODELS",
    "ModelEffect",
    "fit_ordinal",
    "fit_mixed",
    "disagreements",
    "untested",
]

#: The second-opinion models (``analyze --models``).
MODELS = ("ordinal", "mixed")


@dataclass(frozen=True)
class ModelEffect:
    """One level's effect against the reference in one model (full precision).

    ``estimate``: log cumulative odds ratio (ordinal) or scale points (mixed); ``p`` for
    the chosen alternative, ``p_adjusted`` over the family; ``n_trials`` and
    ``n_participants`` the data of the fit.
    """

    model: str
    condition: str
    estimate: float
    se: float
    ci_low: float
    ci_high: float
    p: float
    p_adjusted: float
    n_trials: int
    n_participants: int
    note: str = ""

    def as_dict(self) -> dict:
        """JSON-able dict."""
        return dict(self.__dict__)


def _wald(est: float, se: float, alternative: str, confidence: float) -> tuple[float, ...]:
    from scipy import stats

    if not (math.isfinite(est) and math.isfinite(se) and se > 0):
        return (math.nan, math.nan, math.nan)
    z = est / se
    if alternative == "greater":
        p = float(stats.norm.sf(z))
    elif alternative == "less":
        p = float(stats.norm.cdf(z))
    else:
        p = float(2.0 * stats.norm.sf(abs(z)))
    half = float(stats.norm.ppf(0.5 + confidence / 2.0)) * se
    return (est - half, est + half, p)


def _family_frame(trials: pd.DataFrame, conditions: Sequence[str]) -> pd.DataFrame:
    """The family's rows: reference trials (``is_control``) and the given levels."""
    df = trials.loc[:, ["subject", "condition", "rating", "is_control"]]
    keep = df["is_control"].astype(bool) | df["condition"].isin(list(conditions))
    return df[keep.to_numpy(bool)].reset_index(drop=True)


def _not_fitted(
    model: str, conditions: Sequence[str], note: str, n_trials: int = 0, n_part: int = 0
) -> list[ModelEffect]:
    nan = math.nan
    return [
        ModelEffect(model, c, nan, nan, nan, nan, nan, nan, n_trials, n_part, note)
        for c in conditions
    ]


# -- ordinal --------------------------------------------------------------------------------
def _ordered_model_class() -> type:
    """:class:`OrderedModel` with the analytic gradient of its log-likelihood.

    For an observation in category ``j`` with linear predictor ``eta = x beta`` and
    cutpoints ``theta`` (``theta_{-1} = -inf``, ``theta_{K-1} = +inf``),
    ``p = F(theta_j - eta) - F(theta_{j-1} - eta)``, so
    ``d log p / d beta = -x (f(theta_j - eta) - f(theta_{j-1} - eta)) / p`` and
    ``d log p / d theta_m = (f(theta_j - eta) [m = j] - f(theta_{j-1} - eta) [m = j-1]) / p``.
    statsmodels parameterises ``theta_0 = tau_0``, ``theta_m = theta_{m-1} + exp(tau_m)``,
    so ``d/d tau_0 = sum_m d/d theta_m`` and ``d/d tau_l = exp(tau_l) sum_{m >= l} d/d theta_m``.
    The Hessian is the central-difference Jacobian of this gradient.
    """
    from scipy.special import expit
    from statsmodels.miscmodels.ordinal_model import OrderedModel
    from statsmodels.tools.numdiff import approx_fprime

    class _OrderedModelAnalytic(OrderedModel):
        # The logistic distribution in closed form (scipy.stats' argument checks cost
        # more than the arithmetic here); the same functions as distr="logit".
        def cdf(self, x: np.ndarray) -> np.ndarray:
            return expit(x)

        def pdf(self, x: np.ndarray) -> np.ndarray:
            e = expit(x)
            return e * (1.0 - e)

        def _score_parts(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """Per-observation ``d log p / d eta`` and ``d log p / d tau`` (n x k)."""
            k = self.k_levels - 1  # cutpoints
            thresh = self.transform_threshold_params(params)  # -inf, theta_0..theta_{k-1}, inf
            xb = self._linpred(params)
            j = self._codes
            upp = thresh[j + 1] - xb
            low = thresh[j] - xb
            prob = np.maximum(expit(upp) - expit(low), 1e-300)
            f_upp = self.pdf(upp)  # 0 at +/-inf
            f_low = self.pdf(low)
            d_eta = -(f_upp - f_low) / prob
            d_theta = np.zeros((j.size, k))
            d_theta[self._up_rows, j[self._up_rows]] += f_upp[self._up_rows] / prob[self._up_rows]
            lo = self._lo_rows
            d_theta[lo, j[lo] - 1] -= f_low[lo] / prob[lo]
            tail = np.cumsum(d_theta[:, ::-1], axis=1)[:, ::-1]  # sum_{m >= l}
            tau = params[-k:]
            return d_eta, tail * np.concatenate(([1.0], np.exp(tau[1:])))[None, :]

        @property
        def _codes(self) -> np.ndarray:
            if not hasattr(self, "_codes_cache"):
                j = np.asarray(self.endog, dtype=int)
                self._codes_cache = j
                self._up_rows = np.flatnonzero(j < self.k_levels - 1)
                self._lo_rows = np.flatnonzero(j > 0)
            return self._codes_cache

        def score_obs(self, params: np.ndarray) -> np.ndarray:
            d_eta, d_tau = self._score_parts(params)
            return np.column_stack((self.exog * d_eta[:, None], d_tau))

        def score(self, params: np.ndarray) -> np.ndarray:
            d_eta, d_tau = self._score_parts(params)
            return np.concatenate((self.exog.T @ d_eta, d_tau.sum(axis=0)))

        def hessian(self, params: np.ndarray) -> np.ndarray:
            h = approx_fprime(np.asarray(params, float), self.score, centered=True)
            return (h + h.T) / 2.0

    return _OrderedModelAnalytic


def fit_ordinal(
    trials: pd.DataFrame,
    conditions: Sequence[str],
    *,
    alternative: str = "greater",
    confidence: float = 0.95,
    method: str = "bfgs",
    analytic: bool = True,
) -> list[ModelEffect]:
    """Cumulative-logit model of one family's ratings; one :class:`ModelEffect` per level.

    Parameters
    ----------
    trials : pandas.DataFrame
        Rated trials of the family: columns ``subject``, ``condition``, ``rating`` and
        ``is_control`` (the reference's control pairs have ``is_control`` true).
    conditions : sequence of str
        The levels, in report order.
    alternative, confidence
        As for the t-tests.
    method, analytic
        Optimiser, and whether to use the analytic gradient (False: statsmodels' own
        :class:`OrderedModel` with numerical derivatives; for checks).

    Returns
    -------
    list of ModelEffect
        ``p_adjusted`` is NaN here (the caller adjusts over the family).
    """
    df = _family_frame(trials, conditions)
    is_ref = df["is_control"].astype(bool)
    if df.empty or not is_ref.any():
        return _not_fitted("ordinal", conditions, "no reference ratings")
    notes: dict[str, str] = {
        c: "no ratings" for c in conditions if not (df["condition"] == c).any()
    }
    fixed: dict[str, float] = {}
    fits: dict[str, tuple[float, float, str]] = {}
    n_trials = n_part = 0
    remaining = [c for c in conditions if c not in notes]
    for _ in range(len(conditions) + 1):
        sub = df[is_ref | df["condition"].isin(remaining)]
        lo_cat, hi_cat = float(sub["rating"].min()), float(sub["rating"].max())
        ref = sub.loc[sub["is_control"].astype(bool), "rating"].to_numpy(float)
        if remaining and lo_cat != hi_cat and (np.all(ref == lo_cat) or np.all(ref == hi_cat)):
            for c in remaining:
                fixed[c] = math.inf if np.all(ref == lo_cat) else -math.inf
                notes[c] = (
                    f"every reference rating is {ref[0]:g}: the reference is separated, "
                    "not estimable"
                )
            remaining = []
        separated = _separated_levels(sub, remaining, lo_cat, hi_cat)
        if separated:
            for c, (sign, why) in separated.items():
                fixed[c], notes[c] = sign, why
            remaining = [c for c in remaining if c not in separated]
            continue
        sub = _informative(sub, lo_cat, hi_cat)
        n_trials, n_part = len(sub), int(sub["subject"].nunique())
        if not remaining or n_part < 2 or sub["rating"].nunique() < 2:
            for c in remaining:
                notes[c] = "too few informative participants to fit"
            break
        est, se, note = _ordinal_fit(sub, remaining, method, analytic)
        diverged = {
            c: est[c]
            for c in remaining
            if not (math.isfinite(est[c]) and math.isfinite(se[c]))
            or abs(est[c]) > _MAX_LOG_OR
            or se[c] > _MAX_SE
        }
        if diverged:
            for c, e in diverged.items():
                fixed[c] = math.copysign(math.inf, e) if math.isfinite(e) and e != 0 else math.nan
                notes[c] = "separated within participants (the estimate diverges), not estimable"
            remaining = [c for c in remaining if c not in diverged]
            continue
        fits = {c: (est[c], se[c], note) for c in remaining}
        break
    out = []
    nan = math.nan
    for c in conditions:
        if c in fits:
            e, sd, note = fits[c]
            lo, hi, p = _wald(e, sd, alternative, confidence)
            out.append(ModelEffect("ordinal", c, e, sd, lo, hi, p, nan, n_trials, n_part, note))
        else:
            e = fixed.get(c, nan)
            out.append(
                ModelEffect("ordinal", c, e, nan, nan, nan, nan, nan, n_trials, n_part, notes[c])
            )
    return out


#: Beyond these, a log odds ratio (or its SE) is taken to be running off to infinity.
_MAX_LOG_OR = 15.0
_MAX_SE = 50.0


def _separated_levels(
    df: pd.DataFrame, levels: Sequence[str], lo_cat: float, hi_cat: float
) -> dict[str, tuple[float, str]]:
    """Levels whose every rating is in the top (or bottom) category of the data."""
    out = {}
    for c in levels:
        r = df.loc[df["condition"] == c, "rating"].to_numpy(float)
        if r.size and (np.all(r == hi_cat) or np.all(r == lo_cat)):
            sign = math.inf if np.all(r == hi_cat) else -math.inf
            out[c] = (sign, f"every rating {r[0]:g}: separated from the rest, not estimable")
    return out


def _informative(df: pd.DataFrame, lo_cat: float, hi_cat: float) -> pd.DataFrame:
    """Leave out participants whose ratings all sit in the lowest or the highest category."""
    g = df.groupby("subject")["rating"]
    lo, hi = g.transform("min"), g.transform("max")
    flat = (lo == hi) & ((lo == lo_cat) | (hi == hi_cat))
    return df[~flat.to_numpy(bool)]


def _ordinal_fit(
    df: pd.DataFrame, conds: Sequence[str], method: str, analytic: bool
) -> tuple[dict[str, float], dict[str, float], str]:
    from statsmodels.miscmodels.ordinal_model import OrderedModel

    subjects = sorted(df["subject"].unique())
    x_lvl = np.column_stack([(df["condition"] == c).to_numpy(float) for c in conds])
    subj = df["subject"].to_numpy()
    x_sub = np.column_stack([(subj == s).astype(float) for s in subjects[1:]])
    exog = np.column_stack([x_lvl, x_sub]) if x_sub.size else x_lvl
    y = df["rating"].to_numpy(int)
    cls = _ordered_model_class() if analytic else OrderedModel
    note = ""
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        model = cls(y, exog, distr="logit", hasconst=False)
        res = model.fit(method=method, disp=False, maxiter=2000, gtol=1e-8)
        converged = bool(res.mle_retvals.get("converged", True))
        params = np.asarray(res.params, float)
        try:
            cov = np.asarray(res.cov_params(), float)
            se_all = np.sqrt(np.where(np.diag(cov) > 0, np.diag(cov), np.nan))
        except (np.linalg.LinAlgError, ValueError):
            se_all = np.full(params.shape, np.nan)
    if not converged:
        note = "the ordinal fit did not converge"
    est = {c: float(params[i]) for i, c in enumerate(conds)}
    se = {c: float(se_all[i]) for i, c in enumerate(conds)}
    return est, se, note


# -- mixed ----------------------------------------------------------------------------------
def fit_mixed(
    trials: pd.DataFrame,
    conditions: Sequence[str],
    *,
    alternative: str = "greater",
    confidence: float = 0.95,
) -> list[ModelEffect]:
    """Linear mixed model with a random participant intercept; one effect per level.

    Same data as :func:`fit_ordinal`. The estimate is in scale points; with every
    participant rating every cell equally often it equals the difference of the cell means.
    """
    df = _family_frame(trials, conditions)
    if df.empty or not df["is_control"].astype(bool).any():
        return _not_fitted("mixed", conditions, "no reference ratings")
    present = [c for c in conditions if (df["condition"] == c).any()]
    n_part = int(df["subject"].nunique())
    if not present or n_part < 2:
        return _not_fitted("mixed", conditions, "too few participants or levels", len(df), n_part)
    y = df["rating"].to_numpy(float)
    x = np.column_stack(
        [np.ones(len(df))] + [(df["condition"] == c).to_numpy(float) for c in present]
    )
    note = ""
    from statsmodels.regression.mixed_linear_model import MixedLM

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        try:
            res = MixedLM(y, x, groups=df["subject"].to_numpy()).fit(reml=True)
        except (np.linalg.LinAlgError, ValueError) as exc:
            return _not_fitted("mixed", conditions, f"not fitted ({exc})", len(df), n_part)
    if any("converge" in str(w.message).lower() for w in seen):
        note = "the mixed-model fit reported a convergence problem"
    if float(np.ptp(y)) == 0:
        return _not_fitted("mixed", conditions, f"every rating is {y[0]:g}", len(df), n_part)
    fe = np.asarray(res.fe_params, float)
    se_fe = np.asarray(res.bse_fe, float)
    out = []
    for c in conditions:
        if c not in present:
            out.extend(_not_fitted("mixed", [c], "no ratings", len(df), n_part))
            continue
        i = present.index(c) + 1
        lo, hi, p = _wald(float(fe[i]), float(se_fe[i]), alternative, confidence)
        out.append(
            ModelEffect(
                "mixed",
                c,
                float(fe[i]),
                float(se_fe[i]),
                lo,
                hi,
                p,
                math.nan,
                len(df),
                n_part,
                note,
            )
        )
    return out


def disagreements(
    t_adjusted: dict[str, float], effects: Sequence[ModelEffect], alpha: float
) -> list[tuple[str, bool, bool]]:
    """``(condition, t-test differs, model differs)`` where the two decisions differ.

    A decision is "differs" when the adjusted p is below ``alpha``; levels where either p
    is undefined are skipped.
    """
    out = []
    for e in effects:
        pt = t_adjusted.get(e.condition, math.nan)
        if not (math.isfinite(pt) and math.isfinite(e.p_adjusted)):
            continue
        a, b = pt < alpha, e.p_adjusted < alpha
        if a != b:
            out.append((e.condition, a, b))
    return out


def untested(t_adjusted: dict[str, float], effects: Sequence[ModelEffect]) -> list[str]:
    """Conditions the t-test decides on (finite adjusted p) but the model cannot.

    A separated level (every rating in the top or bottom category, or the reference's
    ratings all in one) has no finite estimate in the ordinal model, hence no test: there
    the model gives no second opinion, which is neither agreement nor disagreement and is
    reported apart from :func:`disagreements`.
    """
    return [
        e.condition
        for e in effects
        if math.isfinite(t_adjusted.get(e.condition, math.nan)) and not math.isfinite(e.p_adjusted)
    ]
