"""``ShapeModel.build`` on 12 real-SSM knee femurs (7,313 vertices in correspondence) vs numpy."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require

from shapeatlas import ShapeModel

trimesh = pytest.importorskip("trimesh")

N_SUBJECTS = 12
N_VERTICES = 7313


@pytest.fixture(scope="module")
def femurs(data_dir):
    folder = data_dir / "knee-ssm-synthetic" / "meshes"
    paths = [require(folder / f"S{i:03d}_Femur.ply") for i in range(1, N_SUBJECTS + 1)]
    return [trimesh.load(p, process=False) for p in paths]


@pytest.fixture(scope="module")
def data(femurs):
    x = np.stack([np.asarray(m.vertices, dtype=np.float64) for m in femurs])
    assert x.shape == (N_SUBJECTS, N_VERTICES, 3)
    return x


@pytest.fixture(scope="module")
def reference(data):
    """numpy thin SVD of the centred, point-interleaved (12, 7313*3) data matrix."""
    flat = data.reshape(N_SUBJECTS, -1)
    mean = flat.mean(axis=0)
    u, s, vt = np.linalg.svd(flat - mean, full_matrices=False)
    rank = int((s > s[0] * 1e-10).sum())
    assert rank == N_SUBJECTS - 1  # centring removes one dimension
    return {"flat": flat, "mean": mean, "s": s[:rank], "vt": vt[:rank], "u": u[:, :rank]}


@pytest.fixture(scope="module", params=["svd", "gram", "auto"])
def model(request, femurs):
    return ShapeModel.build(femurs, method=request.param)


def test_dataset_shape_and_topology(femurs):
    faces = np.asarray(femurs[0].faces)
    assert faces.shape == (14622, 3)
    for m in femurs[1:]:
        np.testing.assert_array_equal(np.asarray(m.faces), faces)


def test_method_recorded(model, request):
    expected = {"svd": "svd", "gram": "gram", "auto": "gram"}  # V*D = 21939 >= 4 N
    param = request.node.callspec.params["model"]
    assert model.method == expected[param]


def test_mean(model, reference):
    assert model.mean.shape == (N_VERTICES, 3)
    np.testing.assert_allclose(model.mean.ravel(), reference["mean"], rtol=0, atol=1e-10)
    assert model.n_points == N_VERTICES and model.dim == 3


def test_variances(model, reference):
    expected = reference["s"] ** 2 / (N_SUBJECTS - 1)
    assert model.n_modes == N_SUBJECTS - 1
    np.testing.assert_allclose(model.variance, expected, rtol=1e-9, atol=0)
    np.testing.assert_allclose(model.std, np.sqrt(expected), rtol=1e-9)
    assert np.all(np.diff(model.variance) < 0)
    total = ((reference["flat"] - reference["mean"]) ** 2).sum() / (N_SUBJECTS - 1)
    assert model.total_variance == pytest.approx(total, rel=1e-12)


def test_basis_equals_right_singular_vectors_up_to_sign(model, reference):
    b = model.basis
    assert b.shape == (N_VERTICES * 3, N_SUBJECTS - 1)
    dots = np.abs(np.sum(b * reference["vt"].T, axis=0))
    assert np.all(dots > 1 - 1e-9), dots


def test_basis_orthonormal(model):
    g = model.basis.T @ model.basis
    np.testing.assert_allclose(g, np.eye(model.n_modes), rtol=0, atol=1e-12)


def test_methods_agree(femurs):
    ms = {m: ShapeModel.build(femurs, method=m) for m in ("svd", "gram", "auto")}
    ref = ms["svd"]
    for name in ("gram", "auto"):
        m = ms[name]
        np.testing.assert_allclose(m.mean, ref.mean, rtol=0, atol=1e-10)
        np.testing.assert_allclose(m.variance, ref.variance, rtol=1e-9)
        signs = np.sign(np.sum(m.basis * ref.basis, axis=0))
        np.testing.assert_allclose(m.basis * signs, ref.basis, rtol=0, atol=1e-8)
        np.testing.assert_allclose(m.scores * signs, ref.scores, rtol=0, atol=1e-7)
        assert m.total_variance == pytest.approx(ref.total_variance, rel=1e-12)


def test_faces_kept(model, femurs):
    assert model.faces is not None
    np.testing.assert_array_equal(model.faces, np.asarray(femurs[0].faces))
    assert model.faces.dtype == np.int64
    mesh = model.mesh()
    np.testing.assert_allclose(mesh.vertices, model.mean, atol=1e-12)
    assert mesh.faces.shape == (14622, 3)


def test_array_input_has_no_faces(data):
    m = ShapeModel.build(data)
    assert m.faces is None
    with pytest.raises(ValueError):
        m.mesh()


def test_explained_variance_ratio(model, reference):
    s2 = reference["s"] ** 2
    np.testing.assert_allclose(model.explained_variance_ratio, s2 / s2.sum(), rtol=1e-9)
    assert model.explained_variance_ratio.sum() == pytest.approx(1.0, rel=1e-12)


def test_explained_variance_ratio_equals_sklearn(model, reference):
    decomposition = pytest.importorskip("sklearn.decomposition")
    pca = decomposition.PCA().fit(reference["flat"])
    k = model.n_modes
    np.testing.assert_allclose(
        model.explained_variance_ratio, pca.explained_variance_ratio_[:k], rtol=1e-9
    )
    np.testing.assert_allclose(model.variance, pca.explained_variance_[:k], rtol=1e-9)
    assert np.all(pca.explained_variance_ratio_[k:] < 1e-20)


def test_project_instance_round_trip(model, data):
    betas = model.project(data)
    assert betas.shape == (N_SUBJECTS, model.n_modes)
    for i in range(N_SUBJECTS):
        b = model.project(data[i])
        np.testing.assert_allclose(b, betas[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(model.instance(b), data[i], rtol=0, atol=1e-8)
        np.testing.assert_allclose(model.reconstruct(data[i]), data[i], rtol=0, atol=1e-8)
    # training scores are the projections, standardized: mean 0, variance 1
    np.testing.assert_allclose(model.scores, betas, rtol=0, atol=1e-9)
    np.testing.assert_allclose(betas.mean(0), 0, atol=1e-10)
    np.testing.assert_allclose(betas.var(0, ddof=1), 1, rtol=1e-9)
    np.testing.assert_allclose(model.instance(), model.mean)
    # flattened (V*D,) input is accepted and point-interleaved
    np.testing.assert_allclose(model.project(data[3].ravel()), betas[3], atol=1e-12)


def test_instance_definition(model):
    beta = np.array([1.5, -0.5, 2.0])
    expected = model.mean.ravel() + model.basis[:, :3] @ (model.std[:3] * beta)
    np.testing.assert_allclose(model.instance(beta).ravel(), expected, rtol=0, atol=1e-10)
    with pytest.raises(ValueError):
        model.instance(np.zeros(model.n_modes + 1))


def test_truncate(model, data):
    k = 4
    t = model.truncate(k)
    assert t.n_modes == k
    np.testing.assert_array_equal(t.variance, model.variance[:k])
    np.testing.assert_array_equal(t.basis, model.basis[:, :k])
    np.testing.assert_array_equal(t.mean, model.mean)
    np.testing.assert_array_equal(t.faces, model.faces)
    assert t.total_variance == model.total_variance
    np.testing.assert_allclose(t.explained_variance_ratio, model.explained_variance_ratio[:k])
    p = N_VERTICES * 3
    expected_noise = (model.total_variance - model.variance[:k].sum()) / (p - k)
    assert t.noise_variance == pytest.approx(expected_noise, rel=1e-12)
    assert t.noise_variance > 0
    # reconstruction = orthogonal projection on the first k modes
    x = data[5].ravel() - model.mean.ravel()
    b = model.basis[:, :k]
    np.testing.assert_allclose(
        t.reconstruct(data[5]).ravel() - model.mean.ravel(), b @ (b.T @ x), atol=1e-8
    )
    np.testing.assert_allclose(t.project(data[5]), model.project(data[5])[:k], atol=1e-12)
    for bad in (0, model.n_modes + 1):
        with pytest.raises(ValueError):
            model.truncate(bad)


def test_n_modes_and_variance_kept(femurs, reference):
    s2 = reference["s"] ** 2
    cum = np.cumsum(s2) / s2.sum()
    m3 = ShapeModel.build(femurs, n_modes=3)
    assert m3.n_modes == 3
    np.testing.assert_allclose(m3.variance, s2[:3] / (N_SUBJECTS - 1), rtol=1e-9)
    # the ratio stays relative to the full population's variance
    np.testing.assert_allclose(m3.explained_variance_ratio, s2[:3] / s2.sum(), rtol=1e-9)
    assert m3.noise_variance == pytest.approx(
        (s2[3:].sum() / (N_SUBJECTS - 1)) / (N_VERTICES * 3 - 3), rel=1e-9
    )
    for frac in (0.5, 0.9, 0.95, 0.99, 0.999, 1.0):
        m = ShapeModel.build(femurs, variance_kept=frac)
        expected = int(np.searchsorted(cum, frac * (1 - 1e-12)) + 1)
        assert m.n_modes == min(expected, N_SUBJECTS - 1), frac
        assert m.explained_variance_ratio.sum() >= frac - 1e-12
        if m.n_modes > 1:
            assert m.explained_variance_ratio[:-1].sum() < frac
    assert ShapeModel.build(femurs, n_modes=5, variance_kept=0.99).n_modes == min(
        5, int(np.searchsorted(cum, 0.99) + 1)
    )
    assert ShapeModel.build(femurs, n_modes=100).n_modes == N_SUBJECTS - 1
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(ValueError):
            ShapeModel.build(femurs, variance_kept=bad)


def test_sample(femurs):
    model = ShapeModel.build(femurs)
    a = model.sample(300, seed=123)
    b = model.sample(300, seed=123)
    c = model.sample(300, seed=124)
    assert a.shape == (300, N_VERTICES, 3)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1.0
    # samples lie in the model space ...
    np.testing.assert_allclose(model.reconstruct(a[:5]), a[:5], atol=1e-8)
    # ... with standard-normal coefficients
    beta = model.project(a)
    assert beta.shape == (300, model.n_modes)
    var = beta.var(axis=0, ddof=1)
    assert abs(var.mean() - 1.0) < 0.1  # pooled over 11 modes x 300 samples
    assert np.all(np.abs(var - 1.0) < 0.35)
    assert np.all(np.abs(beta.mean(axis=0)) < 0.25)
    corr = np.corrcoef(beta.T)
    assert np.abs(corr - np.eye(model.n_modes)).max() < 0.25
    rng = np.random.default_rng(7)
    np.testing.assert_array_equal(
        model.sample(2, seed=np.random.default_rng(7)), model.sample(2, seed=rng)
    )
    assert model.sample().shape == (1, N_VERTICES, 3)


def test_mahalanobis(model, data):
    for i in (0, 6, 11):
        np.testing.assert_allclose(
            model.mahalanobis(data[i]), np.linalg.norm(model.project(data[i])), rtol=1e-12
        )
    assert model.mahalanobis(model.mean) == pytest.approx(0.0, abs=1e-12)
    beta = np.array([3.0, 0.0, -4.0])
    assert model.mahalanobis(model.instance(beta)) == pytest.approx(5.0, rel=1e-9)
    # Mahalanobis distance is standardized: moving 1 std along mode 0 or along mode 9 counts the same
    assert model.mahalanobis(model.instance(np.eye(10)[9])) == pytest.approx(1.0, rel=1e-8)
