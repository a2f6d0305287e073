"""Statistics of vibrotex studies: paired tests, acceptable compression levels, tables, plots.

Data flows one way: trial records (:mod:`experiment.session.records`) are loaded by
:mod:`analysis.load`, reduced to participant means and compared with the reference by
:mod:`analysis.summary`, which composes the small pure modules named after the
statistic they compute:

- :mod:`analysis.load`         Psych-DS dataset -> validated trials, problems, settings
- :mod:`analysis.summary`      participant means -> every test -> :class:`StudyResult`
- :mod:`analysis.ttest`        paired t-test, mean difference CI, Cohen's d_z and its CI
- :mod:`analysis.multicomp`    Holm / Bonferroni / Benjamini-Hochberg adjustment
- :mod:`analysis.equivalence`  TOST equivalence test (paired)
- :mod:`analysis.anova`        one-way repeated-measures ANOVA (omnibus)
- :mod:`analysis.acceptable`   the paper, fixed-sequence and equivalence rules
- :mod:`analysis.power`        sample size and achieved power (paired t-test)
- :mod:`analysis.tables`       Markdown / LaTeX / CSV / JSON output
- :mod:`analysis.plots`        dissimilarity against data size (matplotlib, Agg)
- :mod:`analysis.power_cli`    ``vibrotex protocol power FILE`` (registered by the protocol CLI)
- :mod:`analysis.synthetic`    datasets with planted effects (tests, benchmark, docs)

Every result is a frozen dataclass holding full-precision values; rounding happens only
when :mod:`analysis.tables` prints.

References
----------
.. [1] S. Okamoto and Y. Yamada, "Lossy Data Compression of Vibrotactile Material-Like
   Textures," IEEE Trans. Haptics 6(1):69-80, 2013.
"""

from __future__ import annotations

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_ALTERNATIVE",
    "DEFAULT_CORRECTION",
    "DEFAULT_MARGIN",
    "DEFAULT_RULE",
    "DZ_STANDARDISER",
]

#: Significance level used when neither the session metadata nor the CLI sets one.
DEFAULT_ALPHA = 0.05
#: Multiple-comparison correction over the levels of one texture x method.
DEFAULT_CORRECTION = "holm"
#: The study's question is one-sided: is the compressed texture felt as *more* different
#: from the reference than the reference pairs are? (``analyze --alternative``).
DEFAULT_ALTERNATIVE = "greater"
#: The acceptable-level rule the reports lead with and the figure marks
#: (:mod:`analysis.acceptable`; every rule is computed and reported).
DEFAULT_RULE = "paper"
#: Equivalence margin for TOST in scale points (our assumption, not the paper's; the
#: protocol's ``analysis.equivalence_margin`` overrides it).
DEFAULT_MARGIN = 0.5
#: The standardiser of Cohen's d_z = mean(d) / SD(d) (Cohen 1988; Lakens 2013), as every
#: output names it: the ``dz_standardiser`` of the JSON rows and settings, the reports' notes
#: and ``vibrotex protocol power``. It is the ``sd_diff`` of :class:`analysis.ttest.PairedTest`.
DZ_STANDARDISER = "SD of the paired differences"
