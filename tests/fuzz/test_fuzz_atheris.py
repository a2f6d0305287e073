"""The atheris harnesses still run (skipped where atheris, an optional tool, is absent).

A short run of each harness in its own process: the corpus folder is seeded with the
crafted files, every seed and a few hundred mutations of them pass through the target, and
libFuzzer reports no finding. The long runs are in docs/how-to/fuzzing.md.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fuzz.crafted import protocol_seeds, vtc_seeds

pytest.importorskip("atheris")

HERE = Path(__file__).resolve().parent
RUNS = 300


@pytest.mark.slow
@pytest.mark.parametrize(
    "harness,seeds", [("atheris_vtc.py", vtc_seeds), ("atheris_protocol.py", protocol_seeds)]
)
def test_a_short_atheris_run_finds_nothing(harness, seeds, tmp_path):
    corpus = tmp_path / "corpus"
    r = subprocess.run(
        [
            sys.executable,
            str(HERE / harness),
            f"-runs={RUNS}",
            "-rss_limit_mb=2048",
            "-timeout=60",
            f"-artifact_prefix={tmp_path}/",
            str(corpus),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"Done {RUNS} runs" in r.stderr, r.stderr[-3000:]
    assert len(list(corpus.iterdir())) >= len(seeds())  # seeded with every crafted input
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(("crash-", "oom-", "timeout-"))]
