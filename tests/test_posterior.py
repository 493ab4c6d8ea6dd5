"""``ShapeModel.posterior``, ``vertex_std`` and ``vertex_covariance``.

Oracles: dense numpy Gaussian conditioning of the model's full ``(V·D, V·D)`` covariance on a
model of real knee femurs (1,000 vertices: 3,000 coordinates), and the real Statismo mandible
model (7,516 points) for reconstruction from a few points.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def knee_model(data_dir):
    folder = data_dir / "knee-ssm-synthetic" / "meshes"
    paths = [require(folder / f"S{i:03d}_Femur.ply") for i in range(1, 13)]
    x = np.stack([np.asarray(trimesh.load(p, process=False).vertices) for p in paths])
    keep = np.sort(sa.farthest_point_sampling(x[0], 1000))
    return sa.ShapeModel.build(x[:, keep]), x[:, keep]


@pytest.fixture(scope="module")
def mandibles(data_dir):
    return sa.ShapeModel.load(require(data_dir / "statismo-models" / "statismo-cpp_mandibles.h5"))


def _dense_posterior(model, idx, y, s2):
    """Gaussian conditioning with the dense covariance ``U diag(λ) Uᵀ``."""
    u, lam = model.basis, model.variance
    cov = (u * lam) @ u.T
    obs = (3 * idx[:, None] + np.arange(3)).ravel()
    mu = model.mean.reshape(-1)
    gain = cov[:, obs] @ np.linalg.inv(cov[np.ix_(obs, obs)] + s2 * np.eye(len(obs)))
    mean = mu + gain @ (y.reshape(-1) - mu[obs])
    return mean.reshape(-1, 3), cov - gain @ cov[obs]


@pytest.mark.parametrize(("n_obs", "s2"), [(1, 1.0), (12, 0.5), (200, 1e-3)])
def test_equals_dense_gaussian_conditioning(knee_model, n_obs, s2):
    model, x = knee_model
    rng = np.random.default_rng(n_obs)
    idx = rng.choice(model.n_points, n_obs, replace=False)
    y = x[3][idx] + rng.normal(scale=0.3, size=(n_obs, 3))
    post = model.posterior(y, idx, noise_variance=s2)
    mean, cov = _dense_posterior(model, idx, y, s2)
    # the dense oracle subtracts from the prior covariance: its own rounding is relative to
    # the prior's scale (the posterior's can be 1e-8 of it with many precise observations)
    scale = np.abs((model.basis * model.variance) @ model.basis.T).max()
    np.testing.assert_allclose(post.mean, mean, rtol=0, atol=1e-8 * np.abs(mean).max())
    got = (post.basis * post.variance) @ post.basis.T
    np.testing.assert_allclose(got, cov, rtol=0, atol=1e-8 * scale)
    # the posterior's basis is orthonormal, its variances decreasing and below the prior's
    np.testing.assert_allclose(post.basis.T @ post.basis, np.eye(post.n_modes), atol=1e-10)
    assert np.all(np.diff(post.variance) <= 0)
    assert post.variance[0] <= model.variance[0] * (1 + 1e-12)
    # per-vertex uncertainty: the dense covariance's 3×3 blocks
    trace = np.einsum("vava->v", cov.reshape(model.n_points, 3, model.n_points, 3))
    np.testing.assert_allclose(
        post.vertex_std() ** 2, np.maximum(trace, 0) / 3, rtol=1e-8, atol=1e-8 * scale
    )
    i = int(idx[0])
    np.testing.assert_allclose(
        post.vertex_covariance(i), cov[3 * i : 3 * i + 3, 3 * i : 3 * i + 3], atol=1e-8 * scale
    )
    assert post.faces is None and post.scores is None


def test_vertex_std_of_the_prior(knee_model):
    model, x = knee_model
    # the sample standard deviation of the training shapes, per vertex (the model keeps all)
    dev = x - x.mean(axis=0)
    ref = np.sqrt((dev**2).sum(axis=(0, 2)) / (len(x) - 1) / 3)
    np.testing.assert_allclose(model.vertex_std(), ref, rtol=1e-8)
    c = model.vertex_covariance(5)
    np.testing.assert_allclose(c, dev[:, 5].T @ dev[:, 5] / (len(x) - 1), rtol=1e-8, atol=1e-10)


def test_reconstruction_from_a_few_points_of_the_mandible_model(mandibles):
    """A random mandible of the real Statismo model, observed at 10 well-spread points with
    0.5 mm noise: the posterior mean recovers the whole surface far better than the mean
    shape, and the truth lies within the posterior's uncertainty."""
    model = mandibles
    truth = model.sample(1, seed=3)[0]
    idx = sa.farthest_point_sampling(model.mean, 10)
    rng = np.random.default_rng(0)
    y = truth[idx] + rng.normal(scale=0.5, size=(10, 3))
    post = model.posterior(y, idx, noise_variance=0.25)
    err_prior = np.linalg.norm(model.mean - truth, axis=1).mean()
    err_post = np.linalg.norm(post.mean - truth, axis=1).mean()
    assert err_post < 0.35 * err_prior, (err_post, err_prior)
    sd = post.vertex_std()
    assert sd.mean() < 0.5 * model.vertex_std().mean()
    assert sd[idx].max() < 0.6  # about the noise at the observed points
    within = np.linalg.norm(post.mean - truth, axis=1) / np.sqrt(3) <= 3 * sd
    assert within.mean() > 0.9
    assert post.faces is not None and np.array_equal(post.faces, model.faces)


def test_posterior_of_exact_observations_of_every_point_is_the_shape(knee_model):
    model, x = knee_model
    post = model.posterior(x[2], np.arange(model.n_points), noise_variance=1e-10)
    np.testing.assert_allclose(post.mean, x[2], atol=1e-5)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"indices": [0, 0]}, ValueError, r"Expected `indices` to be distinct point indices"),
        ({"indices": [0, 1000]}, ValueError, r"`indices` to hold indices in \[0, 1000\)"),
        ({"indices": [0.5, 1]}, TypeError, r"`indices` to be an array of integer indices"),
        ({"points": np.zeros((3, 3))}, ValueError, r"Expected `points` to have shape \(2, 3\)"),
        ({"points": np.zeros((2, 2))}, ValueError, r"Expected `points` to have shape \(2, 3\)"),
        ({"points": [[np.nan, 0, 0], [0, 0, 0]]}, ValueError, r"`points` to contain only finite"),
        ({"noise_variance": 0.0}, ValueError, r"Expected `noise_variance` to be a positive"),
        ({"noise_variance": -1.0}, ValueError, r"Expected `noise_variance` to be a positive"),
        ({"indices": []}, ValueError, r"`indices` to have at least one index"),
    ],
)
def test_errors_name_the_argument(knee_model, kwargs, exc, match):
    model, x = knee_model
    args = {"points": x[0][:2], "indices": [0, 1], "noise_variance": 1.0} | kwargs
    with pytest.raises(exc, match=match):
        model.posterior(**args)


def test_vertex_covariance_errors(knee_model):
    model, _ = knee_model
    with pytest.raises(ValueError, match=r"Expected `i` to be a point index in \[0, 1000\)"):
        model.vertex_covariance(1000)
    with pytest.raises(TypeError, match=r"Expected `i` to be an integer"):
        model.vertex_covariance(1.5)


def test_scalismo_gp_basis_is_diagonalized_on_load(data_dir):
    """Scalismo's file stores its Gaussian process basis as it is (not orthonormal): the model
    read back has an orthonormal basis and exactly the file's covariance ``B diag(λ) Bᵀ``."""
    h5py = pytest.importorskip("h5py")
    path = require(data_dir / "statismo-models" / "scalismo_asmData_model.h5")
    model = sa.ShapeModel.load(path)
    with h5py.File(path, "r") as f:
        b = f["model/pcaBasis"][()].astype(np.float64)
        lam = f["model/pcaVariance"][()].astype(np.float64)
    assert np.abs((b**2).sum(axis=0) - 1).max() > 0.1  # the file's basis is not orthonormal
    np.testing.assert_allclose(model.basis.T @ model.basis, np.eye(model.n_modes), atol=1e-10)
    cov = (b * lam) @ b.T
    got = (model.basis * model.variance) @ model.basis.T
    np.testing.assert_allclose(got, cov, atol=1e-10 * np.abs(cov).max())
    assert model.explained_variance_ratio.sum() == pytest.approx(1.0)
    # and it conditions like any model
    post = model.posterior(model.mean[:5] + 0.5, np.arange(5), noise_variance=0.1)
    assert post.vertex_std()[:5].max() < model.vertex_std()[:5].min()
