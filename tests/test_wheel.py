"""The wheel runs the whole study from an empty folder outside the checkout (issue 11, part 1).

The test builds the wheel from a copy of the source tree (``pip wheel --no-deps``, so that no
stale ``build/`` folder of the checkout leaks into it), installs it into a fresh virtual
environment (dependencies from the package index or pip's cache) and runs, from an empty
folder, every step of a study: ``protocol new``, ``protocol validate`` by file and by the name
of a shipped protocol, ``textures make``, ``compress`` with every method, ``decompress``,
``demo --participants 2``, ``analyze`` on the demo's dataset and ``bench``. Nothing there can
read the checkout: the working folder is empty, ``PYTHONPATH`` is unset and the test checks
that ``experiment`` is imported from the environment. One environment serves the whole module.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from experiment.cli import build_parser

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
# What the wheel is built from; everything else (environments, outputs, caches) stays behind.
_SKIP = {".git", ".venv", "build", "site", "out", "vibrotex-data", ".pytest_cache", ".hypothesis"}
_SKIP_GLOBS = ("__pycache__", "*.egg-info", ".ruff_cache", "*.pyc")


def _run(cmd: list[str], *, cwd: Path, env: dict[str, str], timeout: float = 300) -> str:
    proc = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    assert proc.returncode == 0, (
        f"{' '.join(cmd)} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n"
        f"stderr:\n{proc.stderr[-3000:]}"
    )
    return proc.stdout


@pytest.fixture(scope="module")
def env_bin(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh virtual environment with the wheel installed; its ``bin`` folder."""
    root = tmp_path_factory.mktemp("wheel")
    src = root / "src"
    shutil.copytree(
        REPO,
        src,
        ignore=lambda d, names: [
            n
            for n in names
            if (Path(d) == REPO and n in _SKIP) or any(Path(n).match(g) for g in _SKIP_GLOBS)
        ],
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PIP_REQUIRE_VIRTUALENV")}
    dist = root / "dist"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(src)],
        cwd=root,
        env=env,
    )
    (wheel,) = dist.glob("vibrotex-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=root, env=env)
    python = venv / "bin" / "python"
    # this environment's pip installs into the new one (--python); --no-compile saves a minute
    _run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet"]
        + ["--no-compile", str(wheel)],
        cwd=root,
        env=env,
        timeout=600,
    )
    return venv / "bin"


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """An empty folder outside the checkout, and the environment to run the commands in."""
    folder = tmp_path_factory.mktemp("empty")
    assert not any(folder.iterdir()) and REPO not in folder.parents
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIBROTEX_SHARED")}
    env["VIBROTEX_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    return folder, env


def _methods() -> list[str]:
    """The choices of ``vibrotex compress --method``, read from the parser."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    compress = sub.choices["compress"]
    (method,) = [a for a in compress._actions if "--method" in a.option_strings]
    return list(method.choices)


def test_imports_the_installed_copy(env_bin: Path, work: tuple[Path, dict[str, str]]) -> None:
    folder, env = work
    out = _run(
        [str(env_bin / "python"), "-c", "import experiment; print(experiment.__file__)"],
        cwd=folder,
        env=env,
    )
    path = Path(out.strip())
    assert env_bin.parent in path.parents and REPO not in path.parents
    version = _run([str(env_bin / "vibrotex"), "--version"], cwd=folder, env=env)
    assert version.startswith("vibrotex ")
    meta = _run(
        [
            str(env_bin / "python"),
            "-c",
            "import importlib.metadata as m; print(m.files('vibrotex'))",
        ],
        cwd=folder,
        env=env,
    )
    for shipped in ("LICENSE", "py.typed", "protocol.schema.json", "demo.yaml", "bench_codec.py"):
        assert shipped in meta, shipped


def test_the_whole_study_from_an_empty_folder(
    env_bin: Path, work: tuple[Path, dict[str, str]]
) -> None:
    folder, env = work
    vt = str(env_bin / "vibrotex")

    def run(*args: str) -> str:
        return _run([vt, *args], cwd=folder, env=env)

    run("protocol", "new", "-o", "study.yaml")
    assert (folder / "study.yaml").is_file()
    assert "study.yaml: ok" in run("protocol", "validate", "study.yaml")
    assert "demo: ok" in run("protocol", "validate", "demo", "okamoto2013-wood")

    run("textures", "make", "wood", "-o", "wood.csv")
    assert (folder / "wood.csv").stat().st_size > 0
    methods = _methods()
    assert {"none", "linear", "log", "threshold"} <= set(methods)
    for method in methods:
        extra = ["--levels", "14"] if ("linear" in method or "log" in method) else []
        extra += ["--shift", "0"] if "threshold" in method else []
        extra += ["--step", "0.3"] if method == "perceptual" else []
        out = f"wood-{method.replace('+', '-')}.vtc"
        report = json.loads(
            run("compress", "wood.csv", "-o", out, "--method", method, *extra, "--json")
        )
        assert (folder / out).stat().st_size == report["compressed_bytes"], method
    run("decompress", "wood-linear.vtc", "-o", "back.csv")
    assert (folder / "back.csv").is_file()

    run("demo", "--participants", "2", "--out", "demo", "--time-scale", "0.05")
    data = sorted((folder / "demo" / "dataset" / "data").glob("*_data.csv"))
    assert len(data) == 2
    for made in ("significance.md", "significance.json", "plots/dissimilarity.png"):
        assert (folder / "demo" / made).stat().st_size > 0, made

    run("analyze", "demo/dataset", "--out", "analysis.json", "--plot", "analysis.png")
    result = json.loads((folder / "analysis.json").read_text())
    assert result["rows"] and (folder / "analysis.png").stat().st_size > 0

    bench = json.loads(run("bench", "--quick", "--json", "--cases", "wood/none@default"))
    assert [c["id"] for c in bench["cases"]] == ["wood/none@default"]
    assert bench["provenance"]["git_commit"] is None  # an installed copy has no commit
