"""The examples in the docstrings run, and print what they say (the scientific audit found
one that did not: ``threshold_in_unit_db`` claimed -42.12 dB for -12.16 dB)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import analysis
import experiment


def _modules() -> list[str]:
    names = []
    for pkg in (experiment, analysis):
        names.append(pkg.__name__)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=pkg.__name__ + "."):
            if not info.name.endswith("__main__"):
                names.append(info.name)
    return sorted(names)


MODULES = _modules()


def test_every_package_module_is_visited():
    assert "experiment.codec.units" in MODULES and "experiment.display.table" in MODULES
    assert len(MODULES) > 100


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, verbose=False, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
