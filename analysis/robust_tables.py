"""The robustness sections of a report: pair-order effects and the second-opinion models.

Used by :mod:`analysis.tables` (Markdown, LaTeX and the CSV columns); the JSON keys
``order_effects`` and ``models`` come from the dataclasses' ``as_dict`` directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from analysis.order import OrderEffect
from analysis.summary import MethodResult, StudyResult

__all__ = ["robust_markdown", "robust_latex", "csv_extra", "order_rows", "model_rows"]


def _p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "n/a"
    return "< 0.001" if p < 0.001 else f"{p:.4f}" if p < 0.01 else f"{p:.3f}"


def _x(x: float, digits: int = 2) -> str:
    if x is None or math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.{digits}f}"


def _ci(est: float, lo: float, hi: float) -> str:
    return f"{_x(est)} [{_x(lo)}, {_x(hi)}]"


ORDER_HEADER = ["scope", "n", "RF - CF [95 % CI]", "t", "p", "p adj", "note"]


def order_rows(result: StudyResult) -> list[list[str]]:
    """The pair-order table: ``overall`` first, then every compressed condition."""
    es = sorted(result.order, key=lambda e: e.scope != "overall")
    return [
        [
            e.scope,
            str(e.n),
            _ci(e.mean, e.ci_low, e.ci_high),
            _x(e.t),
            _p(e.p),
            _p(e.p_adjusted),
            e.note,
        ]
        for e in es
    ]


MODEL_HEADER = [
    "texture",
    "method",
    "condition",
    "t-test diff [95 % CI]",
    "t p adj",
    "mixed diff [95 % CI]",
    "mixed p adj",
    "ordinal log OR [95 % CI]",
    "ordinal p adj",
    "note",
]


def model_rows(result: StudyResult) -> list[list[str]]:
    """One row per level: the t-test beside the mixed and ordinal models."""
    rows = []
    for m in result.methods:
        by = {(e.model, e.condition): e for e in m.models}
        for c in m.conditions:
            cells = [c.texture, c.method, c.condition]
            t = c.test
            cells += [_ci(t.mean_diff, t.ci_low, t.ci_high), _p(c.p_adjusted)]
            notes = []
            for name in ("mixed", "ordinal"):
                e = by.get((name, c.condition))
                if e is None:
                    cells += ["", ""]
                    continue
                cells += [_ci(e.estimate, e.ci_low, e.ci_high), _p(e.p_adjusted)]
                if e.note:
                    notes.append(f"{name}: {e.note}")
            rows.append(cells + ["; ".join(dict.fromkeys(notes))])
    return rows


def _md(header: list[str], rows: list[list[str]]) -> list[str]:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")

    out = [
        "| " + " | ".join(esc(h) for h in header) + " |",
        "|" + "|".join(":---" for _ in header) + "|",
    ]
    return out + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]


def robust_markdown(result: StudyResult) -> list[str]:
    """Markdown sections (lines) for the order effects and, if fitted, the models."""
    out: list[str] = []
    if result.order:
        out += [
            "## Pair-order effect (reference first minus compressed first)",
            "",
            *_md(ORDER_HEADER, order_rows(result)),
            "",
            "Per participant, the mean rating with the reference first minus that with the "
            "compressed texture first; two-sided t-tests across participants, p adjusted over "
            f"the conditions ({result.settings.correction}).",
            "",
        ]
    if result.models:
        out += [
            "## Second opinions: trial-level models",
            "",
            *_md(MODEL_HEADER, model_rows(result)),
            "",
            "mixed: linear mixed model with a random intercept per participant (REML), "
            "difference in scale points; ordinal: cumulative-logit model with participant "
            "effects, log cumulative odds ratio (> 0: rated more different). Wald 95 % CIs; "
            f"p for the {result.settings.alternative} alternative, adjusted over the levels "
            f"({result.settings.correction}). Disagreements with the t-test are listed in "
            "the notes.",
            "",
        ]
    return out


def robust_latex(result: StudyResult, esc: Callable[[str], str]) -> list[str]:
    """LaTeX tables (booktabs) of the same sections."""
    out: list[str] = []
    for title, header, rows, show in (
        (
            "Pair-order effect (reference first minus compressed first).",
            ORDER_HEADER,
            order_rows(result),
            bool(result.order),
        ),
        (
            "Second opinions: mixed and ordinal models.",
            MODEL_HEADER,
            model_rows(result),
            bool(result.models),
        ),
    ):
        if not show:
            continue
        out += [
            r"\begin{table}[htbp]",
            r"\centering",
            r"\caption{" + esc(title) + "}",
            r"\begin{tabular}{" + "l" * len(header) + "}",
            r"\toprule",
            " & ".join(esc(h) for h in header) + r" \\",
            r"\midrule",
        ]
        out += [" & ".join(esc(c) for c in r) + r" \\" for r in rows]
        out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return out


def csv_extra(condition: str, m: MethodResult, order: Mapping[str, OrderEffect]) -> dict[str, Any]:
    """CSV columns of one level: its order effect and, when fitted, the models' figures."""
    e = order.get(condition)
    out: dict[str, Any] = {
        "order_effect": e.mean if e else math.nan,
        "order_p_adjusted": e.p_adjusted if e else math.nan,
    }
    for fx in m.models:
        if fx.condition == condition:
            out[f"{fx.model}_estimate"] = fx.estimate
            out[f"{fx.model}_ci_low"] = fx.ci_low
            out[f"{fx.model}_ci_high"] = fx.ci_high
            out[f"{fx.model}_p_adjusted"] = fx.p_adjusted
    return out
