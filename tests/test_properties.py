"""Hypothesis property tests: TPS interpolation and PCA shape-model round trips."""

from __future__ import annotations

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, assume, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402
from scipy.spatial.distance import pdist  # noqa: E402

from shapeatlas import ShapeModel, ThinPlateSpline  # noqa: E402

SETTINGS = settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

finite = dict(allow_nan=False, allow_infinity=False)


# ----------------------------------------------------------------------------- TPS
@st.composite
def landmark_pairs(draw, dim: int):
    """Well-separated landmarks: distinct integer cells plus a jitter below 0.3 cell, then an
    arbitrary scale and offset; targets are arbitrary values of the same magnitude."""
    n = draw(st.integers(dim + 2, 25))
    cells = draw(
        st.lists(st.tuples(*[st.integers(-5, 5)] * dim), min_size=n, max_size=n, unique=True)
    )
    jitter = draw(arrays(np.float64, (n, dim), elements=st.floats(-0.3, 0.3, **finite)))
    scale = draw(st.floats(1e-2, 1e3, **finite))
    offset = draw(arrays(np.float64, (dim,), elements=st.floats(-20, 20, **finite)))
    source = (np.asarray(cells, dtype=np.float64) + jitter + offset) * scale
    target = draw(arrays(np.float64, (n, dim), elements=st.floats(-10, 10, **finite))) * scale
    return source, target, scale


def well_posed(source: np.ndarray, scale: float) -> bool:
    n, dim = source.shape
    if pdist(source).min() < 0.3 * scale:  # no near-duplicate points
        return False
    p = np.hstack([np.ones((n, 1)), (source - source.mean(0)) / scale])
    s = np.linalg.svd(p, compute_uv=False)
    return bool(s[-1] > 1e-2 * s[0])  # not (nearly) collinear / coplanar


@pytest.mark.parametrize("dim", [2, 3])
@SETTINGS
@given(data=st.data())
def test_tps_interpolates_exactly(dim, data):
    source, target, scale = data.draw(landmark_pairs(dim), label="landmarks")
    assume(well_posed(source, scale))
    tps = ThinPlateSpline(source, target)
    err = np.abs(tps(source) - target).max()
    assert err <= 1e-8 * max(np.abs(target).max(), scale), err


@pytest.mark.parametrize("dim", [2, 3])
@SETTINGS
@given(data=st.data())
def test_tps_reproduces_affine_maps(dim, data):
    source, _, scale = data.draw(landmark_pairs(dim), label="landmarks")
    assume(well_posed(source, scale))
    a_mat = data.draw(
        arrays(np.float64, (dim, dim), elements=st.floats(-3, 3, **finite)), label="A"
    )
    b = data.draw(arrays(np.float64, (dim,), elements=st.floats(-100, 100, **finite)), label="b")
    target = b * scale + source @ a_mat
    tps = ThinPlateSpline(source, target)
    mag = np.abs(target).max() + scale
    query = source[::2] * 0.7 + source.mean(0) * 0.3
    np.testing.assert_allclose(tps(query), b * scale + query @ a_mat, rtol=0, atol=1e-8 * mag)
    np.testing.assert_allclose(tps.affine[1:], a_mat, rtol=0, atol=1e-7 * (1 + np.abs(a_mat).max()))
    np.testing.assert_allclose(tps.coefficients, 0, atol=1e-8 * (1 + np.abs(a_mat).max()) / scale)


# ----------------------------------------------------------------------------- PCA
@st.composite
def populations(draw):
    n = draw(st.integers(3, 10))
    v = draw(st.integers(2, 30))
    d = draw(st.integers(2, 3))
    seed = draw(st.integers(0, 2**32 - 1))
    scale = draw(st.sampled_from([1e-3, 1.0, 1e3]))
    rng = np.random.default_rng(seed)
    base = rng.uniform(-10, 10, (v, d))
    data = base + scale * rng.standard_normal((n, v, d))
    method = draw(st.sampled_from(["auto", "svd", "gram"]))
    return data, method


@SETTINGS
@given(populations())
def test_pca_round_trips(case):
    data, method = case
    n, v, d = data.shape
    model = ShapeModel.build(data, method=method)
    k = model.n_modes
    assert k == min(n - 1, v * d)  # generic data: full rank after centring
    assert model.basis.shape == (v * d, k)
    np.testing.assert_allclose(model.basis.T @ model.basis, np.eye(k), rtol=0, atol=1e-10)
    assert np.all(model.variance > 0) and np.all(np.diff(model.variance) <= 0)
    np.testing.assert_allclose(model.mean, data.mean(0), rtol=0, atol=1e-12 * np.abs(data).max())
    # every training shape is reconstructed exactly with all modes
    size = np.abs(data).max()
    np.testing.assert_allclose(model.reconstruct(data), data, rtol=0, atol=1e-9 * size)
    for i in range(n):
        np.testing.assert_allclose(
            model.instance(model.project(data[i])), data[i], rtol=0, atol=1e-9 * size
        )
    # project(instance(beta)) == beta
    beta = np.random.default_rng(n * 100 + v).standard_normal(k) * 2
    np.testing.assert_allclose(model.project(model.instance(beta)), beta, rtol=0, atol=1e-7)
    # variances are those of the population
    flat = data.reshape(n, -1)
    s = np.linalg.svd(flat - flat.mean(0), compute_uv=False)[:k]
    np.testing.assert_allclose(model.variance, s**2 / (n - 1), rtol=1e-8)


# ----------------------------------------------------------------------------- rank deficiency
@pytest.mark.parametrize("method", ["svd", "gram", "auto"])
def test_pca_rank_deficient_population_in_scanner_coordinates(method):
    """8 configurations of 10 landmarks, in scanner coordinates (~500 mm from the origin), that
    vary along exactly 2 directions with ~1 mm amplitude. The model must have 2 modes: the
    other singular values are round-off of the centring (~1e-13 mm) and "modes whose variance
    is zero to working precision are dropped". 'svd' (which 'auto' picks here: V*D < 4 N)
    keeps round-off modes of variance ~1e-26, so that a shape 0.01 mm off the model space
    gets a Mahalanobis distance of ~1e10 (BUG, see the report)."""
    rng = np.random.default_rng(0)
    base = rng.uniform(-50, 50, (10, 3)) + np.array([300.0, -200.0, 500.0])
    modes = np.linalg.qr(rng.standard_normal((30, 2)))[0]
    beta = rng.standard_normal((8, 2))
    data = base + (beta @ modes.T).reshape(8, 10, 3)
    model = ShapeModel.build(data, method=method)
    assert model.n_modes == 2, (model.method, model.variance)
    # a shape 0.01 mm (isotropic noise) away from shape 0 is about as typical as shape 0
    noisy = data[0] + 0.01 * rng.standard_normal((10, 3))
    assert model.mahalanobis(noisy) < model.mahalanobis(data[0]) + 1.0
