"""Shared pytest fixtures. Keep this file small."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def shared_data_dir() -> Path:
    """The folder of real recordings (``<shared>/data``), or skip with the reason.

    ``<shared>`` is ``$VIBROTEX_SHARED`` if set, else ``<repo>/../shared``. The recordings are
    not part of the repository (see ``../shared/data/README.md``), so tests that need them
    skip, visibly, on a user's machine.
    """
    env = os.environ.get("VIBROTEX_SHARED")
    base = Path(env) if env else REPO.parent / "shared"
    data = base / "data"
    if not data.is_dir():
        pytest.skip(f"shared recordings not found at {data} (set VIBROTEX_SHARED)")
    return data


#: The files whose tests take longest (``pytest --durations=0``, summed by file: 25-115 s each
#: on this project's 2-core VM), longest first. ``make test`` runs two workers a file at a
#: time (``--dist loadfile --no-loadscope-reorder``), in collection order: these start first,
#: so that no long file is left for the end while the other worker idles (xdist's own order
#: puts the files with the fewest tests, these among them, last).
_LONGEST_FIRST = (
    "test_wheel.py",
    "test_docs_thresholds.py",
    "test_keyboard_tmux.py",
    "test_firmware_build.py",
    "test_session_checks.py",
    "test_crash_resume.py",
    "test_demo.py",
    "test_device_contract.py",
)


def pytest_collection_modifyitems(config, items) -> None:
    """Run the longest files first, then the files with a test marked slow, then the rest
    (each group in collection order; the tests of a file stay together and in order)."""
    slow = {item.path for item in items if item.get_closest_marker("slow") is not None}

    def rank(item) -> tuple[int, int]:
        name = item.path.name
        if name in _LONGEST_FIRST:
            return 0, _LONGEST_FIRST.index(name)
        return (1 if item.path in slow else 2), 0

    items.sort(key=rank)  # stable


# Property tests: random in development, reproducible in CI (CI=true derandomizes).
from hypothesis import settings as _hyp_settings  # noqa: E402

_hyp_settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    _hyp_settings.load_profile("ci")


@pytest.fixture(scope="session")
def firmware_build(tmp_path_factory) -> Path:
    """The firmware's host build and its core as a shared library, built once
    per test process (``tests/firmware_tools.py``; skips the test without a C compiler)."""
    from firmware_tools import build

    return build(tmp_path_factory.mktemp("firmware"), "all", "lib")


@pytest.fixture(scope="session")
def table():
    """A display table of a 20,000-sample random walk (10 to 200 mm/s): what the device
    tests upload and compare bit for bit."""
    import numpy as np

    from experiment.codec.textures import Texture
    from experiment.display.table import make_table

    rng = np.random.default_rng(7)
    tex = Texture(np.cumsum(rng.standard_normal(20000)) * 0.01, dx_um=0.5, name="walk")
    return make_table(tex, v_min_mm_s=10, v_max_mm_s=200)
