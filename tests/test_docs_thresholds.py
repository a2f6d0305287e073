"""The how-to "Measure your own thresholds", run as written (issue 12, "done when").

Every ``sh`` block of ``docs/how-to/measure-thresholds.md`` runs, in order, in an empty folder
with this vibrotex on the PATH: the shipped threshold protocol on the emulator with six
simulated participants around a known curve (``--observer-curve``), the fit, and a texture
compressed by truncation under the fitted curve. Then: the fitted group curve lies within
3 dB RMS of the known curve, the curve file carries its provenance, the figure exists, and the
rating protocol's preview counts the components the lab curve keeps.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.codec.threshold import load_curve, parse_curve

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "how-to" / "measure-thresholds.md"


def sh_blocks(text: str) -> list[str]:
    """The page's ```sh blocks, in order."""
    return re.findall(r"(?ms)^```sh\n(.*?)^```$", text)


def test_the_page_has_its_commands() -> None:
    blocks = sh_blocks(PAGE.read_text(encoding="utf-8"))
    joined = "\n".join(blocks)
    for needed in (
        "vibrotex protocol new --from thresholds",
        "--observer-curve known-curve.csv",
        "vibrotex thresholds thresholds-data -o lab-curve.csv",
        "--curve lab-curve.csv",
    ):
        assert needed in joined, needed


@pytest.mark.slow
def test_the_how_to_runs_and_recovers_the_known_curve(tmp_path) -> None:
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["VIBROTEX_CACHE"] = str(tmp_path / "cache")
    outputs = []
    for block in sh_blocks(PAGE.read_text(encoding="utf-8")):
        proc = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", block],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, f"{block}\n--- stderr:\n{proc.stderr[-2000:]}"
        outputs.append(proc.stdout)
    known = load_curve(tmp_path / "known-curve.csv")
    fitted = load_curve(tmp_path / "lab-curve.csv")
    assert list(fitted.frequency_hz) == list(known.frequency_hz)
    diff = fitted.threshold_db - known.threshold_db
    rms = math.sqrt(float((diff**2).mean()))
    assert rms <= 3.0, (rms, list(diff))
    text = (tmp_path / "lab-curve.csv").read_text()
    doc_points = parse_curve(text)  # schema-valid, provenance included
    assert len(doc_points.frequency_hz) == 8  # 20 Hz to the 1 kHz band edge
    for key in ("dataset", "participants", "procedure", "date", "contactor"):
        assert f"\n# {key}: " in text
    assert "S01, S02, S03, S04, S05, S06" in text and "SIMULATED" in text
    assert (tmp_path / "lab-curve.png").stat().st_size > 10_000
    assert (tmp_path / "wood.vtc").stat().st_size > 0
    assert "threshold truncation" in outputs[-1] and "b0=0:" in outputs[-1]
    sessions = sorted((tmp_path / "thresholds-data" / "data").glob("*_task-threshold_data.csv"))
    assert len(sessions) == 6
