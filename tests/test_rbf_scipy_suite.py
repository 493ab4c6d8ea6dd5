"""The properties scipy's own RBFInterpolator suite checks, asked of ``RbfWarp`` (issue 13 §1).

Written for shapeatlas after scipy's ``interpolate/tests/test_rbfinterp.py`` (the applicable
properties, not its code): scale invariance of the polyharmonic kernels, extreme domains,
polynomial reproduction, vector and complex data, misfit of each kernel on Wahba's 1D and
Franke's 2D functions, smoothing of noise, per-point smoothing of an outlier, the warning
below a kernel's minimum degree, a rank-deficient polynomial part, and pickling. Messages
follow the package's own style, so scipy's message tests are not repeated.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.stats.qmc import Halton

from shapeatlas import RbfWarp

KERNELS = (
    "cubic",
    "gaussian",
    "inverse_multiquadric",
    "inverse_quadratic",
    "linear",
    "multiquadric",
    "quintic",
    "thin_plate_spline",
)
SCALE_INVARIANT = ("cubic", "linear", "quintic", "thin_plate_spline")
MIN_DEGREE = {"linear": 0, "multiquadric": 0, "thin_plate_spline": 1, "cubic": 1, "quintic": 2}


def wahba(x):
    """Wahba's 1D test function on (0, 3)."""
    t = x[:, 0]
    return 4.26 * (np.exp(-t) - 4 * np.exp(-2 * t) + 3 * np.exp(-3 * t))


def franke(x):
    """Franke's 2D test function on the unit square."""
    a, b = 9 * x[:, 0], 9 * x[:, 1]
    return (
        0.75 * np.exp(-((a - 2) ** 2) / 4 - (b - 2) ** 2 / 4)
        + 0.75 * np.exp(-((a + 1) ** 2) / 49 - (b + 1) / 10)
        + 0.5 * np.exp(-((a - 7) ** 2) / 4 - (b - 3) ** 2 / 4)
        - 0.2 * np.exp(-((a - 4) ** 2) - (b - 7) ** 2)
    )


def halton(dim, n, seed=0, scale=1.0):
    return scale * Halton(dim, scramble=False, seed=seed).random(n)


def monomials(x, degree):
    """All monomials of total degree <= ``degree`` of the columns of ``x``."""
    import itertools

    d = x.shape[1]
    powers = [p for p in itertools.product(range(degree + 1), repeat=d) if sum(p) <= degree]
    return np.stack([np.prod(x ** np.array(p), axis=1) for p in powers], axis=1)


@pytest.mark.parametrize("kernel", SCALE_INVARIANT)
@pytest.mark.parametrize("dim", [1, 2])
def test_scale_invariant_kernels_ignore_epsilon(kernel, dim):
    x = halton(dim, 60, scale=3.0 if dim == 1 else 1.0)
    q = halton(dim, 120, seed=1)[60:] * (3.0 if dim == 1 else 1.0)
    y = wahba(x) if dim == 1 else franke(x)
    a = RbfWarp(x, y, kernel=kernel, epsilon=1.0)(q)
    b = RbfWarp(x, y, kernel=kernel, epsilon=2.0)(q)
    np.testing.assert_allclose(a, b, atol=1e-8)


@pytest.mark.parametrize("kernel", KERNELS)
def test_extreme_domains(kernel):
    scale, shift = 1e50, 1e55
    x = halton(2, 100)
    q = halton(2, 200)[100:]
    y = franke(x)
    eps = None if kernel in SCALE_INVARIANT else 5.0
    a = RbfWarp(x, y, kernel=kernel, epsilon=eps)(q)
    b = RbfWarp(x * scale + shift, y, kernel=kernel, epsilon=None if eps is None else eps / scale)(
        q * scale + shift
    )
    np.testing.assert_allclose(a, b, atol=1e-8)


def test_polynomial_reproduction_degree_3():
    rng = np.random.default_rng(0)
    x, q = halton(2, 50), halton(2, 100)[50:]
    coeffs = rng.normal(size=monomials(x, 3).shape[1])
    warp = RbfWarp(x, monomials(x, 3) @ coeffs, degree=3)
    np.testing.assert_allclose(warp(q), monomials(q, 3) @ coeffs, atol=1e-8)


def test_vector_data_is_componentwise():
    x, q = halton(2, 100), halton(2, 200)[100:]
    y = np.stack([franke(x), franke(x[:, ::-1])], axis=1)
    both = RbfWarp(x, y)(q)
    np.testing.assert_allclose(both[:, 0], RbfWarp(x, y[:, 0])(q), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(both[:, 1], RbfWarp(x, y[:, 1])(q), rtol=1e-10, atol=1e-12)


def test_complex_data_is_real_and_imaginary_parts():
    x, q = halton(2, 100), halton(2, 200)[100:]
    y = franke(x) + 1j * franke(x[:, ::-1])
    got = RbfWarp(x, y)(q)
    np.testing.assert_allclose(got.real, RbfWarp(x, y.real)(q), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got.imag, RbfWarp(x, y.imag)(q), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kernel", KERNELS)
def test_misfit_1d(kernel):
    x, q = halton(1, 50, scale=3.0), halton(1, 100, scale=3.0)[50:]
    got = RbfWarp(x, wahba(x), kernel=kernel, epsilon=5.0)(q)
    assert np.mean((got - wahba(q)) ** 2) < 1e-4


@pytest.mark.parametrize("kernel", KERNELS)
def test_misfit_2d(kernel):
    x, q = halton(2, 100), halton(2, 200)[100:]
    got = RbfWarp(x, franke(x), kernel=kernel, epsilon=5.0)(q)
    assert np.mean((got - franke(q)) ** 2) < 2e-4


@pytest.mark.parametrize("kernel", KERNELS)
def test_some_smoothing_removes_the_noise(kernel):
    rng = np.random.default_rng(0)
    x = halton(1, 100, scale=3.0)
    truth = wahba(x)
    noisy = truth + rng.normal(0.0, 0.2, 100)
    rmse = [
        np.sqrt(
            np.mean((RbfWarp(x, noisy, kernel=kernel, epsilon=1.0, smoothing=s)(x) - truth) ** 2)
        )
        for s in 10 ** np.linspace(-4, 1, 20)
    ]
    assert min(rmse) < 0.1


def test_per_point_smoothing_discounts_an_outlier():
    rng = np.random.default_rng(0)
    x = halton(1, 50)
    y = monomials(x, 2) @ rng.normal(size=3)
    bad = y.copy()
    bad[10] += 1.0
    smoothing = np.zeros(50)
    smoothing[10] = 1000.0
    np.testing.assert_allclose(RbfWarp(x, bad, smoothing=smoothing, degree=2)(x), y, atol=1e-4)


@pytest.mark.parametrize(("kernel", "deg"), sorted(MIN_DEGREE.items()))
def test_warning_below_the_minimum_degree(kernel, deg):
    x = np.linspace(0, 1, 5)[:, None]
    with pytest.warns(UserWarning, match=f"at least {deg}"):
        RbfWarp(x, np.zeros(5), kernel=kernel, epsilon=1.0, degree=deg - 1)


def test_collinear_points_under_an_affine_part_are_a_linalg_error():
    x = np.array([[2.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(np.linalg.LinAlgError):
        RbfWarp(x, np.zeros(3), kernel="thin_plate_spline")


def test_smoothing_limit_is_polynomial_least_squares():
    x, q = halton(1, 50, scale=3.0), halton(1, 100, scale=3.0)[50:]
    y = wahba(x)
    got = RbfWarp(x, y, degree=3, smoothing=1e8)(q)
    ref = monomials(q, 3) @ np.linalg.lstsq(monomials(x, 3), y, rcond=None)[0]
    np.testing.assert_allclose(got, ref, atol=1e-8)


def test_pickled_warp_gives_the_same_values():
    x, q = halton(1, 50, seed=3, scale=3.0), halton(1, 100, seed=3, scale=3.0)[50:]
    warp = RbfWarp(x, wahba(x))
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(warp))(q), warp(q))
