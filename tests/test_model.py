"""ShapeModel: bad input gets a ValueError/TypeError naming the argument, the expectation and
what came."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
POP = RNG.normal(size=(6, 10, 3))


# ---------------------------------------------------------------- ShapeModel
def test_build_needs_two_shapes():
    with pytest.raises(ValueError, match=r"Expected `shapes` to have at least 2 shapes, got 1"):
        sa.ShapeModel.build(POP[:1])


def test_build_needs_3d_array():
    with pytest.raises(
        ValueError, match=r"Expected `shapes` to have shape \(N, V, D\), got \(6, 30\)"
    ):
        sa.ShapeModel.build(POP.reshape(6, 30))


def test_build_shapes_must_correspond():
    shapes = [POP[0], POP[1], POP[2][:9]]
    with pytest.raises(ValueError, match=r"got \(9, 3\) for `shapes\[2\]`"):
        sa.ShapeModel.build(shapes)


def test_build_rejects_nan():
    bad = POP.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(
        ValueError,
        match=r"Expected `shapes` to contain only finite values, got a non-finite value in row 3",
    ):
        sa.ShapeModel.build(bad)


def test_build_rejects_non_numeric():
    with pytest.raises(TypeError, match=r"Expected `shapes` to be an \(N, V, D\) array"):
        sa.ShapeModel.build("shapes.ply")
    with pytest.raises(
        TypeError, match=r"Expected `shapes\[0\]` to be an array of real numbers, got dtype <U1"
    ):
        sa.ShapeModel.build([np.array([["a", "b"]]), np.array([["c", "d"]])])
    with pytest.raises(TypeError, match=r"got dtype complex128"):
        sa.ShapeModel.build(POP + 1j)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_modes": 0}, r"Expected `n_modes` to be an integer >= 1, got 0"),
        ({"variance_kept": 1.5}, r"Expected `variance_kept` to be a fraction in \(0, 1\], got 1.5"),
        ({"variance_kept": 0.0}, r"fraction in \(0, 1\], got 0"),
        ({"method": "eig"}, r"Expected `method` to be one of 'auto', 'svd', 'gram', got 'eig'"),
    ],
)
def test_build_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.ShapeModel.build(POP, **kwargs)


def test_build_n_modes_type():
    with pytest.raises(TypeError, match=r"Expected `n_modes` to be an integer, got float"):
        sa.ShapeModel.build(POP, n_modes=2.5)


def test_model_operations_check_shapes():
    m = sa.ShapeModel.build(POP)
    with pytest.raises(ValueError, match=r"Expected `shape` to have shape \(10, 3\), got \(9, 3\)"):
        m.project(POP[0][:9])
    with pytest.raises(
        ValueError, match=r"Expected `beta` to have shape \(k,\) with k <= 5, got \(6,\)"
    ):
        m.instance(np.zeros(6))
    with pytest.raises(ValueError, match=r"Expected `beta` to contain only finite values"):
        m.instance([np.inf])
    with pytest.raises(ValueError, match=r"Expected `k` to be an integer in \[1, 5\], got 6"):
        m.truncate(6)
    with pytest.raises(ValueError, match=r"Expected `n` to be an integer >= 1, got 0"):
        m.sample(0)
    with pytest.raises(ValueError, match=r"This model has no `faces`"):
        m.mesh()


def test_model_from_parts_checks_consistency():
    with pytest.raises(
        ValueError, match=r"Expected `basis` to have shape \(30, 2\), got \(30, 3\)"
    ):
        sa.ShapeModel(np.zeros((10, 3)), np.zeros((30, 3)), np.ones(2))
    with pytest.raises(
        ValueError, match=r"Expected `variance` to be positive finite values, got -1"
    ):
        sa.ShapeModel(np.zeros((10, 3)), np.eye(30)[:, :2], np.array([1.0, -1.0]))
    with pytest.raises(
        ValueError,
        match=r"Expected `basis` to be orthonormal columns \(unit length\), got column 0",
    ):
        sa.ShapeModel(np.zeros((10, 3)), np.zeros((30, 2)), np.ones(2))
    with pytest.raises(ValueError, match=r"Expected `total_variance` to be a finite non-negative"):
        sa.ShapeModel(np.zeros((10, 3)), np.eye(30)[:, :2], np.ones(2), total_variance=np.nan)
    with pytest.raises(ValueError, match=r"Expected `faces` to index the 10 points, got index 10"):
        sa.ShapeModel(np.zeros((10, 3)), np.eye(30)[:, :1], np.ones(1), faces=[[0, 1, 10]])
