"""The package's exceptions: the core's errors are ValueErrors of the package's hierarchy,
never panics (the per-module bad-input tests are in each module's test file)."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
PTS3 = RNG.uniform(-1, 1, (20, 3))


def test_core_errors_are_value_errors_not_panics():
    # straight into the extension, bypassing the Python checks: still a ValueError
    from shapeatlas import _core

    with pytest.raises(
        ValueError, match=r"Expected `target` to have shape \(20, k\) with k >= 1, got \(3, 3\)"
    ):
        _core.RbfCore(PTS3, PTS3[:3], "linear", None, np.zeros(0), 1)
    with pytest.raises(ValueError, match=r"Expected `kernel` to be"):
        _core.RbfCore(PTS3, PTS3, "nope", None, np.zeros(0), 1)
    with pytest.raises(ValueError, match=r"Expected `shapes` to have at least 2 shapes, got 1"):
        _core.PcaModel.fit(np.zeros((1, 6)))
    with pytest.raises(ValueError, match=r"Expected `shapes` to be a C-contiguous array"):
        _core.PcaModel.fit(np.zeros((6, 4))[:, ::2])
    with pytest.raises(TypeError):
        _core.PcaModel.fit(np.zeros((4, 6), dtype=np.float32))
    # the package's exceptions: ValueErrors, numerical failures a subclass
    assert issubclass(sa.ShapeatlasError, ValueError)
    assert issubclass(sa.NumericalError, sa.ShapeatlasError)
    with pytest.raises(sa.ShapeatlasError):
        _core.PcaModel.fit(np.zeros((1, 6)))
