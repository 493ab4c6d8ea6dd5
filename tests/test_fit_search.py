"""Global searches of `fit` (issue 10 §2): from starts far from the answer (a femur turned by
120–180°), the closed-form alternation stops in a wrong minimum and CMA-ES (from the cube's 24
rotations) finds the right one; Levenberg–Marquardt, Powell and Nelder–Mead reach the same fit
as the alternation from a moderate start."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import shapeatlas as sa
from shapeatlas.fit_search import _cube_rotations
from shapeatlas.procrustes import rotation_from_vector as _rotation


@pytest.fixture(scope="module")
def setup():
    pop = sa.synth.femur_population(10, seed=5)
    return sa.ShapeModel.build(pop.meshes[1:]), pop.meshes[0]


def _turned(mesh, degrees, axis):
    a = np.asarray(axis, dtype=float)
    r = _rotation(np.deg2rad(degrees) * a / np.linalg.norm(a))
    c = mesh.vertices.mean(axis=0)
    out = mesh.copy()
    out.vertices = (mesh.vertices - c) @ r.T + c + [20.0, -10.0, 5.0]
    return out


def _corr(res, target):
    return float(np.linalg.norm(res.vertices - target.vertices, axis=1).mean())


@pytest.mark.parametrize(("degrees", "axis"), [(150, (1, 0.2, 0.1)), (180, (0, 0, 1))])
def test_cma_finds_the_pose_the_alternation_misses(setup, degrees, axis):
    model, truth = setup
    target = _turned(truth, degrees, axis)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        icp = sa.fit(model, target)
    res = sa.fit(model, target, optimizer="cma")
    print(f"{degrees}°: icp {_corr(icp, target):.1f} mm, cma {_corr(res, target):.2f} mm")
    assert _corr(icp, target) > 10.0  # the alternation stops in a wrong minimum
    assert _corr(res, target) < 1.0 and res.distance["symmetric"]["mean"] < 0.1
    assert res.extra["search"]["optimizer"] == "cma" and res.extra["search"]["evaluations"] > 100


@pytest.mark.parametrize("optimizer", ["lm", "powell", "nelder-mead"])
def test_local_searches_agree_with_the_alternation(setup, optimizer):
    model, truth = setup
    target = _turned(truth, 30, (0.3, 1, 0.2))
    ref = sa.fit(model, target)
    res = sa.fit(model, target, optimizer=optimizer)
    assert res.distance["symmetric"]["mean"] < 1.1 * ref.distance["symmetric"]["mean"] + 1e-3
    assert _corr(res, target) < 1.0
    assert res.extra["search"]["optimizer"] == optimizer


def test_cube_rotations_are_the_24_rotations():
    ms = [_rotation(r) for r in _cube_rotations()]
    assert len({tuple(np.round(m).astype(int).ravel()) for m in ms}) == 24
    for m in ms:
        np.testing.assert_allclose(m, np.round(m), atol=1e-12)
        assert np.linalg.det(m) == pytest.approx(1.0)


def test_unknown_optimizer_is_refused(setup):
    model, truth = setup
    with pytest.raises(ValueError, match="optimizer"):
        sa.fit(model, truth, optimizer="adam")
