"""Bad input gets a clear ValueError/TypeError naming the argument, the expectation and what came."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
PTS3 = RNG.uniform(-1, 1, (20, 3))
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


# ---------------------------------------------------------------- Procrustes
def test_procrustes_shapes():
    with pytest.raises(
        ValueError, match=r"Expected `target` to have shape \(20, 3\), got \(20, 2\)"
    ):
        sa.procrustes(PTS3, PTS3[:, :2])
    with pytest.raises(
        ValueError, match=r"Expected `target` to have shape \(20, 3\), got \(19, 3\)"
    ):
        sa.procrustes(PTS3, PTS3[:19])
    with pytest.raises(ValueError, match=r"Expected `source` to have at least 2 points, got 1"):
        sa.procrustes(PTS3[:1], PTS3[:1])
    with pytest.raises(ValueError, match=r"Expected `source` to have shape \(n, D\), got \(60,\)"):
        sa.procrustes(PTS3.ravel(), PTS3.ravel())


def test_procrustes_values():
    bad = PTS3.copy()
    bad[4, 0] = np.nan
    with pytest.raises(
        ValueError,
        match=r"Expected `target` to contain only finite values, got a non-finite value in row 4",
    ):
        sa.procrustes(PTS3, bad)
    with pytest.raises(
        ValueError,
        match=r"Expected `weights` to be finite non-negative values, got -1 at index 3",
    ):
        w = np.ones(20)
        w[3] = -1
        sa.procrustes(PTS3, PTS3, weights=w)
    with pytest.raises(ValueError, match=r"Expected `weights` to be at least one positive weight"):
        sa.procrustes(PTS3, PTS3, weights=np.zeros(20))
    with pytest.raises(ValueError, match=r"Expected `weights` to have shape \(20,\), got \(19,\)"):
        sa.procrustes(PTS3, PTS3, weights=np.ones(19))
    same = np.ones((5, 3))
    with pytest.raises(ValueError, match=r"Expected `source` to be points with non-zero spread"):
        sa.procrustes(same, PTS3[:5])


def test_gpa_errors():
    with pytest.raises(ValueError, match=r"Expected `shapes` to have at least 2 shapes, got 1"):
        sa.generalized_procrustes(POP[:1])
    with pytest.raises(ValueError, match=r"Expected `tol` to be positive, got -1.0"):
        sa.generalized_procrustes(POP, tol=-1)
    with pytest.raises(ValueError, match=r"Expected `max_iter` to be an integer >= 1, got 0"):
        sa.generalized_procrustes(POP, max_iter=0)
    flat = POP.copy()
    flat[2] = 1.0
    with pytest.raises(ValueError, match=r"shape 2 has all its points equal"):
        sa.generalized_procrustes(flat)


def test_gpa_warns_when_not_converged():
    with pytest.warns(RuntimeWarning, match=r"did not converge in 1 iterations"):
        sa.generalized_procrustes(POP, max_iter=1)


def test_similarity_transform_checks():
    t = sa.procrustes(PTS3, PTS3 * 2)
    with pytest.raises(ValueError, match=r"Expected `points` to have shape \(n, 3\), got \(4, 2\)"):
        t.apply(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"Expected `scale` to be positive, got -1"):
        sa.SimilarityTransform(np.eye(3), -1.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"Expected `rotation` to be an orthogonal matrix"):
        sa.SimilarityTransform(np.eye(3) * 1.1, 1.0, np.zeros(3))
    with pytest.raises(
        ValueError, match=r"Expected `rotation` to have shape \(3, 3\), got \(2, 2\)"
    ):
        sa.SimilarityTransform(np.eye(2), 1.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"Expected `matrix` to be a similarity"):
        sa.SimilarityTransform.from_matrix(np.diag([1.0, 2.0, 3.0, 1.0]))


# ---------------------------------------------------------------- RBF
def test_rbf_kernel_name():
    with pytest.raises(
        ValueError, match=r"Expected `kernel` to be one of .*'thin_plate_spline'.* got 'spline'"
    ):
        sa.RbfWarp(PTS3, PTS3, kernel="spline")
    with pytest.raises(TypeError, match=r"Expected `kernel` to be a string, got int"):
        sa.RbfWarp(PTS3, PTS3, kernel=3)


def test_rbf_epsilon():
    with pytest.raises(
        ValueError,
        match=r"Expected `epsilon` \(the shape parameter\) to be given for the 'gaussian' kernel",
    ):
        sa.RbfWarp(PTS3, PTS3, kernel="gaussian")
    with pytest.raises(
        ValueError,
        match=r"Expected `epsilon` \(the support radius\) to be given for the 'wendland' kernel",
    ):
        sa.RbfWarp(PTS3, PTS3, kernel="wendland")
    with pytest.raises(ValueError, match=r"Expected `epsilon` to be a positive number, got -2.0"):
        sa.RbfWarp(PTS3, PTS3, kernel="gaussian", epsilon=-2)
    with pytest.raises(TypeError, match=r"Expected `epsilon` to be a number, got str"):
        sa.RbfWarp(PTS3, PTS3, kernel="gaussian", epsilon="1")


def test_rbf_target_shape():
    with pytest.raises(
        ValueError,
        match=r"Expected `target` to have shape \(20, 3\) \(or \(20, k\) / \(20,\)\), got \(19, 3\)",
    ):
        sa.RbfWarp(PTS3, PTS3[:19])


def test_rbf_duplicate_centres_report_rank():
    dup = PTS3.copy()
    dup[7] = dup[2]
    with pytest.raises(
        ValueError,
        match=r"Expected the rows of `source` to be distinct, got duplicates: rows 2 and 7 are equal; the system is singular \(rank 23, expected 24\)",
    ):
        sa.ThinPlateSpline(dup, dup)
    # with smoothing the system is regular again, as in scipy
    sa.RbfWarp(dup, dup, smoothing=1e-3)


def test_rbf_degenerate_polynomial_reports_rank():
    flat = PTS3.copy()
    flat[:, 2] = 0.0
    with pytest.raises(
        ValueError,
        match=r"Singular system: rank 23, expected 24: the degree-1 polynomial part has 4 monomials but they span only 3",
    ):
        sa.ThinPlateSpline(flat, flat)


def test_rbf_too_few_points():
    with pytest.raises(
        ValueError,
        match=r"Expected `source` to have at least 4 points \(one per monomial of the polynomial part\), got 3",
    ):
        sa.ThinPlateSpline(PTS3[:3], PTS3[:3])


def test_rbf_smoothing_checks():
    with pytest.raises(
        ValueError, match=r"Expected `smoothing` to be a scalar or have shape \(20,\), got \(3,\)"
    ):
        sa.RbfWarp(PTS3, PTS3, smoothing=[1, 2, 3])
    with pytest.raises(ValueError, match=r"Expected `smoothing` to be non-negative, got -1.0"):
        sa.RbfWarp(PTS3, PTS3, smoothing=-1.0)
    with pytest.raises(ValueError, match=r"Expected `smoothing` to contain only finite values"):
        sa.RbfWarp(PTS3, PTS3, smoothing=np.nan)


def test_rbf_centers_checks():
    with pytest.raises(
        ValueError, match=r"Expected `centers` to hold indices in \[0, 20\), got 20"
    ):
        sa.RbfWarp(PTS3, PTS3, centers=[0, 1, 20])
    with pytest.raises(ValueError, match=r"Expected `centers` to hold distinct indices"):
        sa.RbfWarp(PTS3, PTS3, centers=[0, 1, 1, 2, 3])
    with pytest.raises(
        ValueError,
        match=r"Expected `centers` to be at most the number of source points \(20\), got 21",
    ):
        sa.RbfWarp(PTS3, PTS3, centers=21)
    with pytest.raises(
        TypeError, match=r"Expected `centers` to be an array of integer indices, got dtype float64"
    ):
        sa.RbfWarp(PTS3, PTS3, centers=[0.5, 1.5])
    with pytest.raises(ValueError, match=r"Expected `centers` to have at least 4 centres"):
        sa.RbfWarp(PTS3, PTS3, centers=[0, 1, 2])


def test_rbf_degree_checks():
    with pytest.raises(ValueError, match=r"Expected `degree` to be an integer >= -1, got -2"):
        sa.RbfWarp(PTS3, PTS3, degree=-2)
    with pytest.raises(TypeError, match=r"Expected `degree` to be an integer, got float"):
        sa.RbfWarp(PTS3, PTS3, degree=1.0)
    with pytest.warns(UserWarning, match=r"`degree` should be at least 2 for the 'quintic' kernel"):
        sa.RbfWarp(PTS3, PTS3, kernel="quintic", degree=1)


def test_rbf_evaluation_shape():
    w = sa.ThinPlateSpline(PTS3, PTS3 * 1.1)
    with pytest.raises(ValueError, match=r"Expected `points` to have shape \(n, 3\), got \(5, 2\)"):
        w(np.zeros((5, 2)))
    with pytest.raises(
        ValueError,
        match=r"Expected `points` to contain only finite values, got a non-finite value in row 0",
    ):
        w(np.full((1, 3), np.inf))
    assert w(np.zeros((0, 3))).shape == (0, 3)


def test_tps_dimension_and_wendland_dimension():
    with pytest.raises(ValueError, match=r"with D in 1..3 for a thin-plate spline, got \(20, 4\)"):
        sa.ThinPlateSpline(np.zeros((20, 4)), np.zeros((20, 4)))
    x4 = RNG.uniform(size=(30, 4))
    with pytest.raises(
        ValueError,
        match=r"Expected `kernel` to be a dimension of at most 3 for 'wendland'",
    ):
        sa.RbfWarp(x4, x4, kernel="wendland", epsilon=1.0)


def test_farthest_point_sampling_checks():
    with pytest.raises(
        ValueError,
        match=r"Expected `k` to be an integer in \[1, 20\] \(at most the number of points\), got 21",
    ):
        sa.farthest_point_sampling(PTS3, 21)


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
