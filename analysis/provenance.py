"""Where a report came from: tool and library versions, command, input files.

Used by :mod:`analysis.tables` (every output format carries it) and re-exported there as
``analysis.tables.provenance``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from analysis.handspeed import median_speeds
from analysis.load import Dataset

__all__ = ["provenance", "brief", "trial_events"]


def provenance(ds: Dataset, argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Where a table came from: tool and library versions, command, input files, settings."""
    import platform
    import sys
    from datetime import UTC, datetime
    from pathlib import Path

    import numpy
    import pandas
    import scipy
    import statsmodels

    from experiment import __version__

    root = Path(ds.root)

    def rel(p: str) -> str:
        try:
            inside = Path(p).relative_to(root)
        except ValueError:
            return p
        return str(inside) if inside.parts else Path(p).name  # a single file: its name

    return {
        "tool": "vibrotex analyze",
        "version": __version__,
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z"),
        "command": list(sys.argv if argv is None else argv),
        "dataset": str(root.resolve()),
        "files": [
            {
                "path": rel(s.path),
                "sha256": s.sha256,
                "rows": s.rows,
                "analysed_trials": s.analysed,
                "responders": list(s.responders),
            }
            for s in ds.sessions
        ],
        "excluded": {
            "practice_trials": ds.excluded_practice,
            "skipped_trials": ds.excluded_skipped,
            "bad_files": sum(1 for p in ds.problems if p.severity == "error"),
            "participants": list(ds.excluded_subjects),
        },
        "trial_events": trial_events(ds),
        # each participant's median hand speed (mm/s) over the analysed trials, None where
        # no speed was recorded (analysis.handspeed; statistics unchanged)
        "hand_speed_mm_s": median_speeds(ds.sessions),
        "unfinished_sessions": [
            {
                "session": s.label(),
                "status": s.status,
                "planned_trials": s.planned_trials,
                "completed_trials": s.completed_trials,
            }
            for s in ds.sessions
            if s.planned_trials is not None and s.completed_trials < s.planned_trials
        ],
        "python": platform.python_version(),
        "libraries": {
            "numpy": numpy.__version__,
            "scipy": scipy.__version__,
            "statsmodels": statsmodels.__version__,
            "pandas": pandas.__version__,
        },
    }


def trial_events(ds: Dataset) -> dict[str, Any]:
    """The analysed trials whose pair was presented more than once (``replayed_trials``:
    ``plays`` > 1) or whose rating was undone and given again (``rerated_trials``;
    ``undone_ratings``: the ratings undone, in all), over the sessions that record them
    (trial format 3); ``not_recorded``: the sessions that do not (formats 1 and 2). Counted
    only: the statistics analyse these trials like the others."""
    known = [s.events for s in ds.sessions if s.events is not None]
    return {
        "replayed_trials": sum(e.replayed for e in known),
        "rerated_trials": sum(e.rerated for e in known),
        "undone_ratings": sum(e.undone for e in known),
        "not_recorded": [s.label() for s in ds.sessions if s.events is None],
    }


def brief(prov: dict[str, Any]) -> dict[str, Any]:
    """Provenance for text formats: the file list folded into a count and one digest.

    ``files_sha256`` is the SHA-256 of the sorted ``"<sha256>  <path>"`` lines of the
    input files (the JSON output lists them one by one).
    """
    import hashlib

    files = prov.get("files", [])
    lines = sorted(f"{f['sha256']}  {f['path']}" for f in files)
    out = {k: v for k, v in prov.items() if k != "files"}
    out["files"] = len(files)
    out["files_sha256"] = hashlib.sha256("\n".join(lines).encode()).hexdigest()
    return out
