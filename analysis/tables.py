"""Tables of an analysis: Markdown, LaTeX (booktabs), CSV and JSON.

The significance tables follow the layout of Okamoto & Yamada (2013), Tables 2 and 3:
one table per texture and kind of method (quantization: linear / log; threshold
truncation; threshold + quantization), rows are compression levels with their data size
in %, columns are methods, and each cell holds the p value of the paired t-test against
the reference that the chosen rule uses (adjusted for ``paper`` and ``equivalence``,
unadjusted for ``sequence``) with its mark. Rows under each table give the omnibus
repeated-measures ANOVA and the acceptable level by every rule (the chosen one first).

Marks: ``*`` the chosen rule declares the level different (``**`` p < 0.01, ``***``
< 0.001), ``†`` shown equivalent (adjusted p < alpha; under ``alternative="greater"``
the one-sided non-inferiority test, TOST's upper bound, else TOST). ``n/a``: no test (see
notes).

This is the only module that rounds; the JSON and CSV outputs carry every figure at full
precision (CSV: Python's shortest round-trip repr). In JSON, NaN is ``null`` (the row's
``note`` says why) and an infinite value is the string ``"inf"`` or ``"-inf"``
(:data:`INF_SENTINELS`): ``t`` and ``d_z`` are infinite, with their sign, when every paired
difference is the same non-zero number.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from typing import Any

from analysis import DZ_STANDARDISER
from analysis.load import Problem, grouped
from analysis.provenance import brief, provenance
from analysis.robust_tables import csv_extra, robust_latex, robust_markdown
from analysis.summary import ConditionResult, MethodResult, PowerRow, StudyResult

__all__ = [
    "FORMATS",
    "INF_SENTINELS",
    "render",
    "provenance",
    "mark",
    "format_p",
    "json_document",
    "data_origin",
]

FORMATS = ("markdown", "latex", "csv", "json")
#: How JSON writes +inf and -inf (strict JSON has no infinity; NaN is written as null).
INF_SENTINELS = ("inf", "-inf")
_RULE_NAMES = {
    "paper": "paper rule",
    "sequence": "sequence rule",
    "equivalence": "equivalence rule",
}

_KINDS = (
    ("quantization", ("linear", "log")),
    ("threshold truncation", ("threshold",)),
    ("threshold truncation + quantization", ("threshold+linear", "threshold+log")),
)


# -- small formatters ------------------------------------------------------------------
def format_p(p: float) -> str:
    """``0.123``, ``0.0042``, ``< 0.001``; ``n/a`` for an undefined p."""
    if p is None or not math.isfinite(p):
        return "n/a"
    if p < 0.001:
        return "< 0.001"
    if p < 0.01:
        return f"{p:.4f}"
    return f"{p:.3f}"


def mark(p: float, alpha: float) -> str:
    """Significance mark of an adjusted p value (``""`` when not below alpha)."""
    if p is None or not math.isfinite(p) or p >= alpha:
        return ""
    return "***" if p < min(alpha, 0.001) else "**" if p < min(alpha, 0.01) else "*"


def _num(x: float | None, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = f"{x:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text  # not "-0.00"


def _pct(r: float | None) -> str:
    if r is None or not math.isfinite(r):
        return "n/a"
    return f"{100 * r:.1f}" if 100 * r >= 1 or r == 0 else f"{100 * r:.2g}"


def _anova_cell(m: MethodResult) -> str:
    a = m.anova
    if not math.isfinite(a.f):
        return f"n/a ({a.note})" if a.note else "n/a"
    gg = (
        f"; GG ε = {a.gg_epsilon:.2f}, p {_pfx(a.p_gg)}"
        if math.isfinite(a.p_gg) and math.isfinite(a.gg_epsilon)
        else ""
    )
    return f"F({a.df_num:g}, {a.df_den:g}) = {a.f:.2f}, p {_pfx(a.p)}{gg}"


def _pfx(p: float) -> str:
    s = format_p(p)
    return s if s.startswith("<") or s == "n/a" else f"= {s}"


def _acc_cell(acc: Any) -> str:
    """The acceptable level; "none" when every tested level differs, "none (untested)" when
    the rule stopped at a level it could not test (then "none" means "not known"), and the
    level reached with "(then untested)" when it stopped so after it."""
    if acc.condition is None:
        return "none (untested)" if acc.untested else "none"
    cell = f"{acc.label} ({_pct(acc.data_size_ratio)} %)"
    return f"{cell}, then untested" if acc.untested else cell


def rule_p(c: ConditionResult, rule: str) -> float:
    """The p value of ``c`` that ``rule`` decides on (unadjusted for the sequence rule)."""
    return c.test.p if rule == "sequence" else c.p_adjusted


def _stars(p: float) -> str:
    return "***" if p < 0.001 else "**" if p < 0.01 else "*"


def _cell(c: ConditionResult, m: MethodResult, rule: str, alpha: float, with_size: bool) -> str:
    p = rule_p(c, rule)
    s = format_p(p)
    if c.condition in m.acceptable(rule).differs:
        s += _stars(p) if math.isfinite(p) else "*"
    if c.shown_equivalent(alpha):
        s += " †"
    if with_size:
        s += f" ({_pct(c.data_size_ratio)} %)"
    return s


# -- layout ------------------------------------------------------------------------------
def significance_tables(result: StudyResult) -> list[dict[str, Any]]:
    """The paper-style tables as plain data (title, header, rows, footer rows)."""
    alpha = result.settings.alpha
    rule = result.settings.rule
    rules = [rule] + [r for r in _RULE_NAMES if r != rule]
    test = _test_name(result)
    out = []
    textures = sorted({m.texture for m in result.methods})
    for tex in textures:
        for kind, members in _KINDS:
            ms = [m for m in result.methods if m.texture == tex and m.method in members]
            if not ms:
                continue
            # Row key: the level parameters (so linear and log share "L = 14").
            keys: dict[tuple, list[ConditionResult]] = {}
            for m in ms:
                for c in m.conditions:
                    keys.setdefault((c.levels, c.shift_db), []).append(c)
            order = sorted(
                keys, key=lambda k: (-max(c.data_size_ratio for c in keys[k]), keys[k][0].label)
            )
            rows = []
            for k in order:
                cs = keys[k]
                sizes = {round(c.data_size_ratio, 6) for c in cs}
                same = len(sizes) == 1
                by_m = {c.method: c for c in cs}
                rows.append(
                    [cs[0].label, _pct(cs[0].data_size_ratio) if same else "varies"]
                    + [
                        _cell(by_m[m.method], m, rule, alpha, not same) if m.method in by_m else ""
                        for m in ms
                    ]
                )
            footer = [["ANOVA (omnibus)", ""] + [_anova_cell(m) for m in ms]] + [
                [f"acceptable, {_RULE_NAMES[r]}" + (" (chosen)" if r == rule else ""), ""]
                + [_acc_cell(m.acceptable(r)) for m in ms]
                for r in rules
            ]
            which = "unadjusted p" if rule == "sequence" else "adjusted p"
            out.append(
                {
                    "texture": tex,
                    "kind": kind,
                    "title": f"{tex}: {kind}, {which} of the {test} against the reference",
                    "header": ["level", "data size (%)"] + [m.method for m in ms],
                    "rows": rows,
                    "footer": footer,
                }
            )
    return out


def _test_name(result: StudyResult) -> str:
    alt = result.settings.alternative
    # "paired t-test" first, so that the title reads the same in both cases up to the
    # parenthesis ("adjusted p of the paired t-test ...").
    return "paired t-test" if alt == "two-sided" else f"paired t-test (one-sided, {alt})"


def _detail_header() -> list[str]:
    return [
        "texture",
        "method",
        "level",
        "size %",
        "n",
        "mean",
        "SD",
        "diff [95 % CI]",
        "t",
        "df",
        "p",
        "p adj",
        "d_z [95 % CI]",
        "2-sided p adj",
        "Wilcoxon p adj",
        "equiv. p adj",
        "note",
    ]


def _detail_rows(result: StudyResult) -> list[list[str]]:
    rows = []
    for m in result.methods:
        for c in m.conditions:
            t = c.test
            rows.append(
                [
                    c.texture,
                    c.method,
                    c.label,
                    _pct(c.data_size_ratio),
                    str(t.n),
                    _num(c.mean),
                    _num(c.sd),
                    f"{_num(t.mean_diff)} [{_num(t.ci_low)}, {_num(t.ci_high)}]",
                    _num(t.t),
                    str(t.df) if math.isfinite(t.t) or t.n > 1 else "n/a",
                    format_p(t.p),
                    format_p(c.p_adjusted) + mark(c.p_adjusted, result.settings.alpha),
                    f"{_num(t.dz)} [{_num(t.dz_ci_low)}, {_num(t.dz_ci_high)}]",
                    format_p(c.p_two_sided_adjusted),
                    format_p(c.wilcoxon_p_adjusted),
                    format_p(c.p_equivalence_adjusted),
                    c.note,
                ]
            )
    return rows


def _power_header() -> list[str]:
    return [
        "texture",
        "method",
        "condition",
        "n",
        "observed d_z",
        "power at observed d_z",
        "target d_z",
        "power at target",
        "detectable d_z",
    ]


def _power_table(rows: Sequence[PowerRow]) -> list[list[str]]:
    return [
        [
            r.texture,
            r.method,
            r.condition,
            str(r.n),
            _num(r.dz),
            _num(r.power_observed),
            _num(r.target_dz),
            _num(r.power_target),
            _num(r.detectable_dz),
        ]
        for r in rows
    ]


def _settings_dict(result: StudyResult) -> dict[str, Any]:
    s = result.settings
    return {
        "alpha": s.alpha,
        "correction": s.correction,
        "equivalence_margin": s.equivalence_margin,
        "alternative": s.alternative,
        "rule": s.rule,
        "models": list(result.models),
        "inf_sentinels": list(INF_SENTINELS),
        "equivalence_test": (
            "non-inferiority (upper one-sided test of TOST)"
            if s.alternative == "greater"
            else "TOST"
        ),
        "source": dict(s.source),
        "ci_level": 0.95,
        "dz_standardiser": DZ_STANDARDISER,
        "family": "levels of one texture x method",
    }


# -- renderers ---------------------------------------------------------------------------
def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]], align: str = "l") -> str:
    def esc(s: str) -> str:
        return str(s).replace("|", "\\|")

    lines = [
        "| " + " | ".join(esc(h) for h in header) + " |",
        "|"
        + "|".join((":---" if i == 0 or align == "l" else "---:") for i in range(len(header)))
        + "|",
    ]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def render_markdown(
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> str:
    """The full report as Markdown (significance tables, details, notes, provenance)."""
    st = result.settings
    out = ["# vibrotex analysis", ""]
    if result.origin_text:
        out += [f"**{result.origin_text}.**", ""]
    out += [
        f"alpha = {st.alpha:g}, alternative = {st.alternative} (H1: "
        + (
            "compressed rated more different than the reference pairs"
            if st.alternative == "greater"
            else "any difference"
        )
        + f"), correction = {st.correction} (over the levels of each "
        f"texture x method), rule = {st.rule}, TOST margin = ±{st.equivalence_margin:g} "
        f"scale points; d_z standardised by the {DZ_STANDARDISER}.",
        "",
    ]
    tables = significance_tables(result)
    if not tables:
        out += ["No compressed condition in the data: nothing to compare with the reference.", ""]
    for t in tables:
        out += [f"## {t['title']}", "", _md_table(t["header"], t["rows"] + t["footer"]), ""]
    out += [_marks_line(st.rule, st.alternative), ""]
    out += [
        "## Reference scores (uncompressed control pairs)",
        "",
        _md_table(
            ["texture", "n", "mean", "SD"],
            [[r.texture, str(r.n), _num(r.mean), _num(r.sd)] for r in result.references],
        ),
        "",
    ]
    out += ["## All tests", "", _md_table(_detail_header(), _detail_rows(result)), ""]
    if power is not None:
        out += [
            f"## Achieved power (alpha = {st.alpha:g}, {_test_name(result)})",
            "",
            _md_table(_power_header(), _power_table(power)),
            "",
            "Power at the observed d_z is descriptive only (it follows from p); plan "
            f"with the power at the target d_z and the d_z detectable at "
            f"{power[0].power if power else 0.8:g} power.",
            "",
        ]
    out += robust_markdown(result)
    notes = list(result.notes) + grouped(problems)
    if notes:
        out += ["## Problems and notes", ""] + [f"- {n}" for n in notes] + [""]
    out += ["<!-- provenance: " + json.dumps(brief(prov), sort_keys=True) + " -->", ""]
    return "\n".join(out)


_LATEX_SPECIAL = {
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "\\": r"\textbackslash{}",
    "†": r"$^{\dagger}$",
    "±": r"$\pm$",
    "ε": r"$\varepsilon$",
    "<": r"$<$",
    ">": r"$>$",
}


def latex_escape(s: str) -> str:
    """Escape text for LaTeX (significance marks become superscripts)."""
    out = "".join(_LATEX_SPECIAL.get(ch, ch) for ch in str(s))
    for stars in ("***", "**", "*"):
        if stars in out:
            out = out.replace(stars, "$^{" + stars + "}$", 1)
            break
    return out


def render_latex(
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> str:
    """The significance tables as LaTeX ``table`` floats (needs ``\\usepackage{booktabs}``)."""
    st = result.settings
    out = [
        "% vibrotex analysis; needs \\usepackage{booktabs}",
        "% provenance: " + json.dumps(brief(prov), sort_keys=True),
    ]
    if result.origin_text:
        out.append("% " + result.origin_text)
    data_note = f" {latex_escape(result.origin_text)}." if result.origin_text else ""
    for t in significance_tables(result):
        ncol = len(t["header"])
        out += [
            r"\begin{table}[htbp]",
            r"\centering",
            r"\caption{" + latex_escape(t["title"]) + f" ({latex_escape(st.correction)}, "
            f"$\\alpha = {st.alpha:g}$).{data_note}" + "}",
            r"\begin{tabular}{l" + "r" * (ncol - 1) + "}",
            r"\toprule",
            " & ".join(latex_escape(h) for h in t["header"]) + r" \\",
            r"\midrule",
        ]
        out += [" & ".join(latex_escape(c) for c in r) + r" \\" for r in t["rows"]]
        out += [r"\midrule"]
        out += [" & ".join(latex_escape(c) for c in r) + r" \\" for r in t["footer"]]
        out += [
            r"\bottomrule",
            r"\end{tabular}",
            r"\par\smallskip{\footnotesize $^{*}$ differs by the "
            + latex_escape(_RULE_NAMES[st.rule])
            + r" ($p < \alpha$), $^{**}$ $p < 0.01$, "
            r"$^{***}$ $p < 0.001$; $^{\dagger}$ "
            + latex_escape(_equiv_name(st.alternative))
            + r" (margin $\pm"
            f"{st.equivalence_margin:g}$ points).}}",
            r"\end{table}",
            "",
        ]
    if power is not None:
        out += [
            r"\begin{table}[htbp]",
            r"\centering",
            r"\caption{Achieved power.}",
            r"\begin{tabular}{lllrrrrrr}",
            r"\toprule",
            " & ".join(latex_escape(h) for h in _power_header()) + r" \\",
            r"\midrule",
        ]
        out += [" & ".join(latex_escape(c) for c in r) + r" \\" for r in _power_table(power)]
        out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    out += robust_latex(result, latex_escape)
    for p in problems:
        out.append("% " + str(p).replace("\n", " "))
    return "\n".join(out) + "\n"


def _equiv_name(alternative: str) -> str:
    if alternative == "greater":
        return "equivalent: not more different than the margin (non-inferiority, one-sided)"
    return "equivalent by TOST"


def _marks_line(rule: str, alternative: str) -> str:
    return (
        f"Marks: * differs by the {_RULE_NAMES[rule]} (p < alpha), ** p < 0.01, "
        f"*** p < 0.001; † {_equiv_name(alternative)}."
    )


def _clean(v: Any) -> Any:
    """JSON-safe value: NaN becomes null (the row's note says why), +/-inf the strings
    of :data:`INF_SENTINELS`."""
    if isinstance(v, float) and not math.isfinite(v):
        if math.isnan(v):
            return None
        return INF_SENTINELS[0] if v > 0 else INF_SENTINELS[1]
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if hasattr(v, "item") and not isinstance(v, str):  # numpy scalar
        return _clean(v.item())
    return v


def _anova_dict(m: MethodResult) -> dict[str, Any]:
    a = m.anova
    return {
        "texture": m.texture,
        "method": m.method,
        "cells": a.k,
        "n": a.n,
        "n_excluded": a.n_excluded,
        "F": a.f,
        "df_num": a.df_num,
        "df_den": a.df_den,
        "p": a.p,
        "gg_epsilon": a.gg_epsilon,
        "p_gg": a.p_gg,
        "note": a.note,
    }


def json_document(
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> dict[str, Any]:
    """The JSON output as a dict (full precision; NaN as null, +/-inf as ``"inf"``/``"-inf"``)."""
    doc: dict[str, Any] = {
        "data": data_origin(result),
        "provenance": prov,
        "settings": _settings_dict(result),
        "references": [r.__dict__ for r in result.references],
        "rows": result.rows(),
        "anova": [_anova_dict(m) for m in result.methods],
        "acceptable": [a.as_dict() for m in result.methods for a in m.rules()],
        "order_effects": [e.as_dict() for e in result.order],
        "models": [
            {"texture": m.texture, "method": m.method, **e.as_dict()}
            for m in result.methods
            for e in m.models
        ],
        "problems": [p.__dict__ for p in problems],
        "notes": list(result.notes),
    }
    if power is not None:
        doc["power"] = [r.__dict__ for r in power]
    return _clean(doc)


def data_origin(result: StudyResult) -> dict[str, Any]:
    """Who answered, for every output: ``origin`` (people, simulated, mixed), ``simulated``,
    the line shown (``note``) and the simulated or mixed sessions."""
    return {
        "origin": result.origin,
        "simulated": result.origin != "people",
        "note": result.origin_text,
        "simulated_sessions": list(result.simulated_sessions),
    }


def render_json(
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> str:
    """JSON text (``allow_nan=False``: strictly valid JSON)."""
    doc = json_document(result, prov, problems, power)
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def _csv_value(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            repr(v) if math.isfinite(v) else ("" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
        )
    return str(v)


def render_csv(
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> str:
    """One row per condition, every figure at full precision.

    Leading ``#`` lines hold the provenance (read with ``pandas.read_csv(f, comment="#")``).
    Columns: the JSON row keys, then ``mark`` (by the chosen rule), ``equivalent``, the
    method's ANOVA, whether the level is the acceptable one by each rule, its pair-order
    effect, the second-opinion models' estimates when fitted (and the power columns with
    ``--power``).
    """
    alpha = result.settings.alpha
    rule = result.settings.rule
    anova = {(m.texture, m.method): m for m in result.methods}
    conds = {c.condition: c for m in result.methods for c in m.conditions}
    order = {e.scope: e for e in result.order}
    pw = {r.condition: r for r in power} if power is not None else None
    buf = io.StringIO()
    buf.write("# provenance: " + json.dumps(brief(prov), sort_keys=True) + "\n")
    buf.write("# data: " + json.dumps(data_origin(result), sort_keys=True) + "\n")
    buf.write("# settings: " + json.dumps(_settings_dict(result), sort_keys=True) + "\n")
    out_rows: list[dict[str, Any]] = []
    for row in result.rows():
        m = anova[(row["texture"], row["method"])]
        row = dict(row)
        p_rule = rule_p(conds[row["condition"]], rule)
        differs = row["condition"] in m.acceptable(rule).differs
        row["mark"] = (_stars(p_rule) if math.isfinite(p_rule) else "*") if differs else ""
        row["equivalent"] = conds[row["condition"]].shown_equivalent(alpha)
        row["anova_F"], row["anova_p"] = m.anova.f, m.anova.p
        for r in _RULE_NAMES:
            row[f"acceptable_{r}"] = m.acceptable(r).condition == row["condition"]
        row.update(csv_extra(row["condition"], m, order))
        if pw is not None:
            prow = pw[row["condition"]]
            row.update(
                power_observed=prow.power_observed,
                target_dz=prow.target_dz,
                power_target=prow.power_target,
                detectable_dz=prow.detectable_dz,
            )
        out_rows.append(row)
    if out_rows:
        names = list(dict.fromkeys(k for r in out_rows for k in r))
        writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
        writer.writeheader()
        for row in out_rows:
            writer.writerow({k: _csv_value(v) for k, v in row.items()})
    return buf.getvalue()


_RENDER = {
    "markdown": render_markdown,
    "latex": render_latex,
    "csv": render_csv,
    "json": render_json,
}


def render(
    fmt: str,
    result: StudyResult,
    prov: dict[str, Any],
    problems: Sequence[Problem],
    power: Sequence[PowerRow] | None = None,
) -> str:
    """Render ``result`` in one of :data:`FORMATS`."""
    return _RENDER[fmt](result, prov, problems, power)
