"""RbfWarp and ThinPlateSpline: bad input gets a ValueError/TypeError naming the argument, the
expectation and what came (the scipy oracles are in test_rbf_scipy*.py)."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
PTS3 = RNG.uniform(-1, 1, (20, 3))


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
