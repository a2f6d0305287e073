"""The analysis settings (alpha, correction, equivalence margin, alternative, rule): their
checks, and how the sessions' metadata and the command line combine into one
:class:`Settings` (:func:`resolve_settings`). Re-exported by :mod:`analysis.load`."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from analysis import (
    DEFAULT_ALPHA,
    DEFAULT_ALTERNATIVE,
    DEFAULT_CORRECTION,
    DEFAULT_MARGIN,
    DEFAULT_RULE,
)
from analysis.acceptable import RULES
from analysis.multicomp import CORRECTIONS
from experiment.errors import InputError

__all__ = ["ALTERNATIVES", "SETTING_KEYS", "Settings", "check_setting", "resolve_settings"]

#: The settings a session's ``analysis`` metadata and the command line may set.
SETTING_KEYS = ("alpha", "correction", "equivalence_margin", "alternative", "rule")
#: The alternatives ``analyze --alternative`` accepts.
ALTERNATIVES = ("greater", "two-sided")


@dataclass(frozen=True)
class Settings:
    """Analysis settings with where each came from (``source`` maps key to origin)."""

    alpha: float = DEFAULT_ALPHA
    correction: str = DEFAULT_CORRECTION
    equivalence_margin: float = DEFAULT_MARGIN
    alternative: str = DEFAULT_ALTERNATIVE
    rule: str = DEFAULT_RULE
    source: dict[str, str] = field(default_factory=lambda: dict.fromkeys(SETTING_KEYS, "default"))


def check_setting(key: str, value: Any) -> Any:
    """Validate one analysis setting; raise :class:`InputError` naming the problem."""
    if key == "alpha":
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < 1:
            raise InputError(f"must be a number between 0 and 1, got {value!r}")
        return float(value)
    if key == "correction":
        if value not in CORRECTIONS:
            raise InputError(f"must be one of {', '.join(CORRECTIONS)}, got {value!r}")
        return value
    if key == "equivalence_margin":
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or not 0 < value <= 3
        ):
            raise InputError(f"must be a number of scale points in (0, 3], got {value!r}")
        return float(value)
    if key == "alternative":
        if value not in ALTERNATIVES:
            raise InputError(f"must be one of {', '.join(ALTERNATIVES)}, got {value!r}")
        return value
    if key == "rule":
        if value not in RULES:
            raise InputError(f"must be one of {', '.join(RULES)}, got {value!r}")
        return value
    return value  # other keys (e.g. planning figures) pass through unchecked


def resolve_settings(
    per_session: list[tuple[str, dict[str, Any]]],
    overrides: dict[str, Any] | None = None,
    problems: list[Any] | None = None,
) -> Settings:
    """Combine the sessions' ``analysis`` settings and CLI overrides.

    The value most sessions agree on wins (a disagreement is a warning); CLI ``overrides``
    (non-None entries) win over both.
    """
    from analysis.load import Problem  # at call time: analysis.load imports this module

    values: dict[str, Any] = {}
    source: dict[str, str] = {}
    for key in SETTING_KEYS:
        seen = Counter(d[key] for _, d in per_session if key in d)
        if seen:
            value, _ = seen.most_common(1)[0]
            values[key] = value
            source[key] = "session metadata"
            if len(seen) > 1 and problems is not None:
                opts = ", ".join(f"{v!r} ({k} file(s))" for v, k in seen.most_common())
                problems.append(
                    Problem(
                        "(dataset)",
                        f"sessions disagree on analysis.{key}: {opts}; using {value!r}",
                        "warning",
                    )
                )
        else:
            source[key] = "default"
    for key, value in (overrides or {}).items():
        if value is not None:
            values[key] = check_setting(key, value)
            source[key] = "command line"
    return Settings(**values, source=source)
