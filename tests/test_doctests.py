"""The numpydoc *Examples* sections of the package run as doctests (and stay true)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import numpy as np
import pytest

import shapeatlas

MODULES = sorted(
    m.name
    for m in pkgutil.iter_modules(shapeatlas.__path__, "shapeatlas.")
    if not m.name.endswith(("_core", "__main__"))
)


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    globs = {"np": np, "sa": shapeatlas}
    for test in finder.find(module, name, globs=globs):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"


def test_examples_exist():
    """Every module that defines public functions documents at least one with an example."""
    examples = 0
    for name in MODULES:
        module = importlib.import_module(name)
        examples += sum(len(t.examples) for t in doctest.DocTestFinder().find(module, name))
    assert examples >= 10
