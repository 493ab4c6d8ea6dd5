"""The numpydoc *Examples* sections of the package run as doctests (and stay true), and every
public function has one."""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil

import numpy as np
import pytest

import shapeatlas

MODULES = sorted(
    m.name
    for m in pkgutil.walk_packages(shapeatlas.__path__, "shapeatlas.")
    if not m.name.endswith(("_core", "__main__"))
)

#: Public functions without an example, and why.
NO_EXAMPLE = {
    # they need the SMPL templates, read from $SHAPEATLAS_DATA (not shipped in the package);
    # the README's body example runs them (tests/test_readme.py)
    "shapeatlas.body.fit",
    "shapeatlas.body.locate",
    "shapeatlas.body.references",
    "shapeatlas.body.smpl_landmarks",
    # needs an appearance model built from a set of radiographs (AppearanceModel.build)
    "shapeatlas.plots.plot_appearance_modes",
    # the command line: the README's commands and tests/test_cli.py run it
    "shapeatlas.cli.main",
    # steps of other functions, tested through them: `fit(..., optimizer=...)`
    # (tests/test_fit_search.py) and `ShapeModel.build` of a population streamed from an
    # iterator (tests/test_cohort.py)
    "shapeatlas.fit_search.search_pose",
    "shapeatlas.streamed.build_streamed",
}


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


def _public_functions():
    """(qualified name, function) of the public functions of the package and its modules."""
    seen = {}
    for name in ["shapeatlas", *MODULES]:
        if any(part.startswith("_") for part in name.split(".")):
            continue
        module = importlib.import_module(name)
        names = getattr(module, "__all__", None)
        if names is None:
            continue
        for n in names:
            obj = inspect.unwrap(getattr(module, n))
            if inspect.isfunction(obj) and obj.__module__.startswith("shapeatlas"):
                public = f"{name}.{n}"
                seen.setdefault(obj, public)
    return sorted((q, f) for f, q in seen.items())


def test_every_public_function_has_an_example():
    missing = [
        q
        for q, f in _public_functions()
        if q not in NO_EXAMPLE and ">>>" not in (inspect.getdoc(f) or "")
    ]
    assert missing == []


def test_the_exemptions_are_current():
    """Every exemption names a public function that still has no example."""
    public = dict(_public_functions())
    for q in NO_EXAMPLE:
        assert q in public, f"{q} is not a public function"
        assert ">>>" not in (inspect.getdoc(public[q]) or ""), f"{q} has an example now"
