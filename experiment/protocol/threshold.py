"""Threshold protocols (``task: threshold``): a detection task whose curve the codec uses.

A threshold protocol (schema ``data_schema/threshold_protocol.schema.json``) states the display
and its amplitude calibration, the sinusoid bursts (frequencies, duration, ramps), the
procedure (2IFC or yes/no; QUEST+ or a transformed staircase; trials per frequency,
interleaving, catch trials, practice, prior), the presentation, the breaks and the seed. It is
checked like a rating protocol, every problem as ``FILE:LINE:COL: message``
(:func:`check_threshold`, called by :func:`experiment.protocol.model.check_protocol` when the
document says ``task: threshold``), and loads as a :class:`ThresholdProtocol`.

Levels are dB re 1 um of peak displacement at the skin. The display's calibration is a gain
G(f) in dB (output / command), linear in dB against log10 f between its rows and constant
beyond them; flat when the table is empty. To present the level x at f, vibrotex commands the
amplitude 10^((x - G(f)) / 20) um, and the largest level it can present at f is
20 log10(max_amplitude_um) + G(f).
"""

from __future__ import annotations

import copy
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiment import schemas
from experiment.protocol.model import MAX_TRIALS, Problem, Sections
from experiment.protocol.yamlload import Loaded

__all__ = ["ThresholdProtocol", "check_threshold", "SCHEMA", "contactor_area_cm2"]

#: Name of the schema of threshold protocols.
SCHEMA = "threshold_protocol"


def contactor_area_cm2(diameter_mm: float) -> float:
    """Area of a round contactor, pi d^2 / 4, in cm^2 (11.6 mm: 1.06 cm^2)."""
    return math.pi * (float(diameter_mm) / 10.0) ** 2 / 4.0


@dataclass(frozen=True)
class ThresholdProtocol(Sections):
    """A validated threshold protocol, with schema defaults applied.

    Attributes
    ----------
    path : Path or None
    sha256 : str
        SHA-256 of the file's bytes.
    data : dict
        The whole document with defaults filled in (JSON-able).
    prior_curve : str
        The prior curve: a shipped name, or the CSV's absolute path.
    """

    path: Path | None
    sha256: str
    data: dict[str, Any] = field(hash=False, compare=False)
    prior_curve: str = "fingertip-default"

    task = "threshold"

    @property
    def stimulus(self) -> dict[str, Any]:
        """``stimulus`` section."""
        return self.data["stimulus"]

    @property
    def procedure(self) -> dict[str, Any]:
        """``procedure`` section."""
        return self.data["procedure"]

    @property
    def frequencies(self) -> tuple[float, ...]:
        """Test frequencies (Hz), as listed."""
        return tuple(float(f) for f in self.stimulus["frequencies_hz"])

    @property
    def paradigm(self) -> str:
        """``"2ifc"`` or ``"yesno"``."""
        return str(self.procedure["paradigm"])

    @property
    def method(self) -> str:
        """``"questplus"`` or ``"staircase"``."""
        return str(self.procedure["method"])

    @property
    def analysis(self) -> dict[str, Any]:
        """No analysis settings (a threshold session is fitted by ``vibrotex thresholds``)."""
        return {}

    def n_catch(self) -> int:
        """Catch trials per frequency (yes/no): round(catch_fraction x trials per frequency)."""
        if self.paradigm != "yesno":
            return 0
        p = self.procedure
        return int(round(float(p["catch_fraction"]) * int(p["trials_per_frequency"])))

    def n_trials(self) -> int:
        """Most trials in a session: practice, plus stimulus and catch trials per frequency."""
        per = int(self.procedure["trials_per_frequency"]) + self.n_catch()
        return int(self.procedure["practice_trials"]) + per * len(self.frequencies)

    def gain_db(self, frequency_hz: float) -> float:
        """The display's calibration gain G(f) (dB; 0 when the table is empty)."""
        rows = self.display["calibration"]["gain_db"]
        if not rows:
            return 0.0
        f = np.log10([float(r["frequency_hz"]) for r in rows])
        g = [float(r["gain_db"]) for r in rows]
        return float(np.interp(math.log10(float(frequency_hz)), f, g))

    def max_level_db(self, frequency_hz: float) -> float:
        """Largest level presentable at ``frequency_hz``: 20 log10(max amplitude) + G(f)."""
        amp = float(self.display["max_amplitude_um"])
        return 20.0 * math.log10(amp) + self.gain_db(frequency_hz)

    def command_um(self, frequency_hz: float, level_db: float) -> float:
        """The amplitude to command for ``level_db`` at the skin: 10^((x - G(f)) / 20) um."""
        return 10.0 ** ((float(level_db) - self.gain_db(frequency_hz)) / 20.0)


# --------------------------------------------------------------------------- checks


def _semantic_problems(
    doc: Loaded, data: dict[str, Any], base: Path, roots: tuple[Path, ...] = ()
) -> list[Problem]:
    """What the schema cannot say about a threshold protocol (files confined to ``base`` and
    the allowed ``roots``, devices as a rating protocol's: :mod:`experiment.protocol.sandbox`)."""
    from experiment.protocol.checks import _at, _curve_problem
    from experiment.protocol.sandbox import url_problem

    out: list[Problem] = []
    url_why = url_problem(str(data.get("display", {}).get("url", "loop://")))
    if url_why:
        out.append(_at(doc, ("display", "url"), f"display.url: {url_why}"))
    proc, stim = data["procedure"], data["stimulus"]
    if stim["ramp_s"] > stim["duration_s"] / 2:
        out.append(
            _at(
                doc,
                ("stimulus", "ramp_s"),
                f"stimulus.ramp_s: {stim['ramp_s']:g} s ramps do not fit a "
                f"{stim['duration_s']:g} s burst (at most half of it)",
            )
        )
    if proc["paradigm"] == "2ifc" and proc["catch_fraction"] > 0:
        out.append(
            _at(
                doc,
                ("procedure", "catch_fraction"),
                "procedure.catch_fraction: catch trials belong to the yesno paradigm "
                "(in 2ifc every trial holds one burst)",
            )
        )
    sc = proc["staircase"]
    if sc["min_step_db"] > sc["step_db"]:
        msg = "procedure.staircase.min_step_db: larger than step_db"
        out.append(_at(doc, ("procedure", "staircase", "min_step_db"), msg))
    if sc["mean_of_last"] % 2:
        msg = "procedure.staircase.mean_of_last: must be even (Levitt: an even number of reversals)"
        out.append(_at(doc, ("procedure", "staircase", "mean_of_last"), msg))
    qt = proc["questplus"]["threshold_db"]
    if not qt["min"] < qt["max"]:
        msg = "procedure.questplus.threshold_db: min must be below max"
        out.append(_at(doc, ("procedure", "questplus", "threshold_db"), msg))
    out += _gain_problems(doc, data)
    out += _curve_problem(doc, ("procedure", "prior", "curve"), proc["prior"]["curve"], base, roots)
    out += _level_problems(doc, data)
    return out


def _gain_problems(doc: Loaded, data: dict[str, Any]) -> list[Problem]:
    from experiment.protocol.checks import _at

    rows = data["display"]["calibration"]["gain_db"]
    for j in range(1, len(rows)):
        if not rows[j]["frequency_hz"] > rows[j - 1]["frequency_hz"]:
            msg = (
                f"display.calibration.gain_db[{j}].frequency_hz: frequencies must increase "
                f"({rows[j]['frequency_hz']:g} Hz after {rows[j - 1]['frequency_hz']:g} Hz)"
            )
            return [_at(doc, ("display", "calibration", "gain_db", j, "frequency_hz"), msg)]
    return []


def _level_problems(doc: Loaded, data: dict[str, Any]) -> list[Problem]:
    """The display can reach above the lowest level at every frequency; the session fits."""
    from experiment.protocol.checks import _at

    out: list[Problem] = []
    proto = ThresholdProtocol(None, "", data)
    lo = float(data["procedure"]["min_level_db"])
    for i, f in enumerate(proto.frequencies):
        top = proto.max_level_db(f)
        if top <= lo + 6.0:
            out.append(
                _at(
                    doc,
                    ("stimulus", "frequencies_hz", i),
                    f"stimulus.frequencies_hz[{i}]: at {f:g} Hz the display reaches only "
                    f"{top:.1f} dB re 1 um, too close to min_level_db {lo:g} dB; raise "
                    "display.max_amplitude_um or check the calibration",
                )
            )
    n = proto.n_trials()
    if n > MAX_TRIALS:
        msg = f"procedure.trials_per_frequency: {n} trials per session (more than {MAX_TRIALS})"
        out.append(_at(doc, ("procedure", "trials_per_frequency"), msg))
    return out


def _resolve_curve(curve: str, base: Path) -> str:
    from experiment.protocol.model import curve_names

    if curve in (curve_names() or ()):
        return curve
    p = Path(curve)
    return str(p if p.is_absolute() else (base / p).resolve())


def check_threshold(
    doc: Loaded, raw: bytes, path: Path | None, base: Path, roots: tuple[Path, ...] = ()
) -> tuple[ThresholdProtocol | None, list[Problem]]:
    """Check a ``task: threshold`` document; the protocol, or None and every problem
    (``roots``: the folders besides ``base`` that ``--allow-path`` allows)."""
    from experiment.protocol import checks

    problems = checks.schema_problems(doc, SCHEMA)
    root = schemas.load_schema(SCHEMA)
    data = checks.apply_defaults(copy.deepcopy(doc.data), root, root)
    if problems:
        try:
            problems += _semantic_problems(doc, data, base, roots)
        except Exception:  # noqa: BLE001 - a malformed structure: the schema has said it
            pass
        return None, checks.without_repeats(problems)
    problems = _semantic_problems(doc, data, base, roots)
    if problems:
        return None, checks.without_repeats(problems)
    prior = _resolve_curve(str(data["procedure"]["prior"]["curve"]), base)
    digest = hashlib.sha256(raw).hexdigest()
    return ThresholdProtocol(path, digest, data, prior), []
