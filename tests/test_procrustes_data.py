"""Procrustes fits and GPA on Dryden & Mardia's great-ape skulls (2D) and brain landmarks (3D)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import load_r_array, require
from scipy.spatial.transform import Rotation

from shapeatlas import GpaResult, SimilarityTransform, generalized_procrustes, procrustes


@pytest.fixture(scope="module")
def apes(data_dir):
    x = load_r_array(require(data_dir / "landmarks-2d3d-shapes" / "npz" / "apes.npz"))
    assert x.shape == (167, 8, 2)
    # R layout check: gorf's first skull (the first in apes) starts (5, 193), (53, -27), (0, 0)
    np.testing.assert_array_equal(x[0, :3], [[5, 193], [53, -27], [0, 0]])
    return x


@pytest.fixture(scope="module")
def brains(data_dir):
    x = load_r_array(require(data_dir / "landmarks-2d3d-shapes" / "npz" / "brains.npz"))
    assert x.shape == (58, 24, 3)
    assert np.isfinite(x).all()
    return x


# ----------------------------------------------------------------------------- helpers
def rot2(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def random_rotation(rng: np.random.Generator, dim: int) -> np.ndarray:
    if dim == 2:
        return rot2(rng.uniform(-np.pi, np.pi))
    return Rotation.random(random_state=rng).as_matrix()


def centroid_size(x: np.ndarray) -> float:
    return float(np.sqrt(((x - x.mean(0)) ** 2).sum()))


def similarity_residual(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the best similarity fit of ``a`` onto ``b``, relative to b's RMS radius."""
    t = procrustes(a, b)
    return t.rms * np.sqrt(len(b)) / centroid_size(b)


def full_procrustes_mean_2d(shapes: np.ndarray) -> np.ndarray:
    """Kent (1994): dominant eigenvector of sum z z* / (z* z) of the centred complex configurations."""
    z = shapes[:, :, 0] + 1j * shapes[:, :, 1]
    z = z - z.mean(axis=1, keepdims=True)
    s = sum(np.outer(zi, zi.conj()) / np.vdot(zi, zi).real for zi in z)
    assert np.allclose(s, s.conj().T)
    w, v = np.linalg.eigh(s)
    assert w[-1] > 10 * w[-2]  # well separated
    mu = v[:, -1]
    return np.stack([mu.real, mu.imag], axis=1)


def gower_gpa(shapes: np.ndarray, scaling: bool = True, tol: float = 1e-14, max_iter: int = 500):
    """Independent Gower-style GPA: centre, unit size, then rotate (no reflection) each shape to
    the mean by SVD, (with ``scaling``) scale it to the mean, update and renormalize the mean."""
    y = shapes - shapes.mean(axis=1, keepdims=True)
    y = y / np.sqrt((y**2).sum(axis=(1, 2)))[:, None, None]
    mean = y[0].copy()
    dim = shapes.shape[2]
    for _ in range(max_iter):
        fitted = []
        for yi in y:
            u, _, vt = np.linalg.svd(yi.T @ mean)
            d = np.eye(dim)
            d[-1, -1] = np.sign(np.linalg.det(u @ vt))
            zi = yi @ (u @ d @ vt)
            if scaling:
                zi = zi * (zi * mean).sum() / (zi * zi).sum()
            fitted.append(zi)
        fitted = np.array(fitted)
        new = fitted.mean(axis=0)
        new /= np.sqrt((new**2).sum())
        delta = np.sqrt(((new - mean) ** 2).sum())
        mean = new
        if delta < tol:
            return mean, fitted
    raise AssertionError("reference GPA did not converge")


# ----------------------------------------------------------------------------- pairwise fits
@pytest.mark.parametrize("which", ["apes", "brains"])
def test_recovers_known_similarity(which, request):
    shapes = request.getfixturevalue(which)
    rng = np.random.default_rng(1)
    for i in (0, 17, 40):
        x = shapes[i]
        dim = x.shape[1]
        r = random_rotation(rng, dim)
        s = rng.uniform(0.3, 3.0)
        t = rng.uniform(-500, 500, dim)
        y = s * x @ r.T + t
        fit = procrustes(x, y)
        assert isinstance(fit, SimilarityTransform) and fit.dim == dim
        np.testing.assert_allclose(fit.rotation, r, rtol=0, atol=1e-10)
        assert fit.scale == pytest.approx(s, rel=1e-10)
        np.testing.assert_allclose(fit.translation, t, rtol=0, atol=1e-10 * (1 + np.abs(t).max()))
        assert fit.rms < 1e-10 * centroid_size(y)
        np.testing.assert_allclose(fit.apply(x), y, atol=1e-9)
        np.testing.assert_allclose(fit(x), y, atol=1e-9)
        assert np.linalg.det(fit.rotation) == pytest.approx(1.0, abs=1e-12)
        # the inverse maps back
        inv = fit.inverse()
        np.testing.assert_allclose(inv.apply(y), x, atol=1e-9)
        np.testing.assert_allclose((inv @ fit).matrix, np.eye(dim + 1), atol=1e-12)
        m = np.eye(dim + 1)
        m[:dim, :dim] = s * r
        m[:dim, dim] = t
        np.testing.assert_allclose(fit.matrix, m, atol=1e-9)
        back = SimilarityTransform.from_matrix(fit.matrix)
        assert back.scale == pytest.approx(s, rel=1e-10)


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_rigid_fit(which, request):
    shapes = request.getfixturevalue(which)
    rng = np.random.default_rng(2)
    x = shapes[3]
    dim = x.shape[1]
    r = random_rotation(rng, dim)
    t = rng.uniform(-50, 50, dim)
    fit = procrustes(x, x @ r.T + t, scaling=False)
    assert fit.scale == 1.0
    np.testing.assert_allclose(fit.rotation, r, atol=1e-10)
    np.testing.assert_allclose(fit.translation, t, atol=1e-9)
    # a scaled target: the rigid fit keeps scale 1 and has a residual, the similarity fit doesn't
    y = 2.0 * x @ r.T + t
    rigid = procrustes(x, y, scaling=False)
    assert rigid.scale == 1.0 and rigid.rms > 1.0
    np.testing.assert_allclose(rigid.rotation, r, atol=1e-10)
    assert procrustes(x, y).rms < 1e-9


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_reflection(which, request):
    shapes = request.getfixturevalue(which)
    rng = np.random.default_rng(3)
    x = shapes[5]
    dim = x.shape[1]
    mirror = np.diag([-1.0] + [1.0] * (dim - 1))
    r = random_rotation(rng, dim) @ mirror  # an improper orthogonal matrix
    s, t = 1.3, rng.uniform(-10, 10, dim)
    y = s * x @ r.T + t
    no = procrustes(x, y, reflection=False)
    assert np.linalg.det(no.rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(no.rotation @ no.rotation.T, np.eye(dim), atol=1e-12)
    assert no.rms > 1e-3 * centroid_size(y) / np.sqrt(len(y))
    # the default is no reflection
    assert np.linalg.det(procrustes(x, y).rotation) > 0
    yes = procrustes(x, y, reflection=True)
    assert np.linalg.det(yes.rotation) == pytest.approx(-1.0, abs=1e-12)
    np.testing.assert_allclose(yes.rotation, r, atol=1e-10)
    assert yes.scale == pytest.approx(s, rel=1e-10)
    np.testing.assert_allclose(yes.translation, t, atol=1e-9)
    assert yes.rms < 1e-10 * centroid_size(y)
    # reflection=True does not reflect when a rotation fits better
    y2 = s * x @ random_rotation(rng, dim).T + t
    assert np.linalg.det(procrustes(x, y2, reflection=True).rotation) > 0


def test_reflection_false_never_reflects_over_the_population(apes, brains):
    rng = np.random.default_rng(4)
    for shapes in (apes, brains):
        for i in range(0, len(shapes), 7):
            j = (i * 13 + 5) % len(shapes)
            x, y = shapes[i], shapes[j] * np.r_[-1.0, np.ones(shapes.shape[2] - 1)]
            fit = procrustes(x, y + rng.normal(0, 1, y.shape), reflection=False)
            assert np.linalg.det(fit.rotation) > 0.999999


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_zero_weight_ignores_outlier(which, request):
    shapes = request.getfixturevalue(which)
    rng = np.random.default_rng(5)
    x = shapes[11]
    dim = x.shape[1]
    r = random_rotation(rng, dim)
    s, t = 0.7, rng.uniform(-100, 100, dim)
    y = s * x @ r.T + t
    y_bad = y.copy()
    y_bad[2] += 1e3 * rng.standard_normal(dim)
    w = np.ones(len(x))
    w[2] = 0.0
    fit = procrustes(x, y_bad, weights=w)
    np.testing.assert_allclose(fit.rotation, r, atol=1e-10)
    assert fit.scale == pytest.approx(s, rel=1e-10)
    np.testing.assert_allclose(fit.translation, t, atol=1e-9)
    assert fit.rms < 1e-10 * centroid_size(y)
    plain = procrustes(x, y_bad)
    assert plain.rms > 10.0
    assert abs(plain.scale - s) > 1e-3


def test_weighted_fit_equals_numpy_umeyama(brains):
    """Non-trivial weights: compare with a weighted Umeyama fit written in numpy."""
    rng = np.random.default_rng(6)
    x, y = brains[0], brains[9]
    w = rng.uniform(0.1, 2.0, len(x))
    p = w / w.sum()
    mx, my = p @ x, p @ y
    xc, yc = x - mx, y - my
    cov = (yc * p[:, None]).T @ xc
    u, sv, vt = np.linalg.svd(cov)
    d = np.eye(3)
    d[-1, -1] = np.sign(np.linalg.det(u @ vt))
    r = u @ d @ vt
    s = np.trace(np.diag(sv) @ d) / (p @ (xc**2).sum(1))
    t = my - s * r @ mx
    rms = np.sqrt(p @ ((s * x @ r.T + t - y) ** 2).sum(1))
    fit = procrustes(x, y, weights=w)
    np.testing.assert_allclose(fit.rotation, r, atol=1e-10)
    assert fit.scale == pytest.approx(s, rel=1e-10)
    np.testing.assert_allclose(fit.translation, t, atol=1e-9)
    assert fit.rms == pytest.approx(rms, rel=1e-9)
    # multiplying every weight by a constant changes nothing
    fit2 = procrustes(x, y, weights=5 * w)
    np.testing.assert_allclose(fit2.matrix, fit.matrix, atol=1e-10)


# ----------------------------------------------------------------------------- GPA
def test_gpa_2d_mean_is_full_procrustes_mean(apes):
    res = generalized_procrustes(apes)
    analytic = full_procrustes_mean_2d(apes)
    assert similarity_residual(analytic, res.mean) < 1e-8
    # and it is not just any shape: the plain average of the raw skulls is clearly different
    assert similarity_residual(apes.mean(0), res.mean) > 1e-3


def test_gpa_2d_mean_per_group(data_dir, apes):
    with np.load(data_dir / "landmarks-2d3d-shapes" / "npz" / "apes.npz") as d:
        group = d["group"]
    for g in np.unique(group)[:3]:
        sub = apes[group == g]
        res = generalized_procrustes(sub)
        assert similarity_residual(full_procrustes_mean_2d(sub), res.mean) < 1e-8


def test_gpa_3d_matches_numpy_gower(brains):
    res = generalized_procrustes(brains, tol=1e-14)
    ref_mean, ref_aligned = gower_gpa(brains)
    assert similarity_residual(ref_mean, res.mean) < 1e-8
    # the aligned shapes agree up to one common similarity (the one between the two means)
    common = procrustes(res.mean, ref_mean)
    mapped = np.array([common.apply(a) for a in res.aligned])
    scale = np.sqrt((ref_aligned**2).sum(axis=(1, 2))).max()
    assert np.abs(mapped - ref_aligned).max() < 1e-8 * scale
    # the default tolerance gets the same mean
    assert similarity_residual(ref_mean, generalized_procrustes(brains).mean) < 1e-8


def test_gpa_3d_without_scaling_matches_partial_gower(brains):
    """Rotation-only GPA of unit-size shapes is the partial-Procrustes Gower iteration."""
    unit = brains - brains.mean(axis=1, keepdims=True)
    unit /= np.sqrt((unit**2).sum(axis=(1, 2)))[:, None, None]
    res = generalized_procrustes(unit, scaling=False, tol=1e-14)
    ref_mean, ref_aligned = gower_gpa(brains, scaling=False)
    assert similarity_residual(ref_mean, res.mean) < 1e-8
    # without scaling the aligned shapes keep unit size: one common rigid motion maps them
    common = procrustes(res.mean, ref_mean * centroid_size(res.mean), scaling=False)
    mapped = np.array([common.apply(a) for a in res.aligned])
    assert np.abs(mapped - ref_aligned).max() < 1e-8


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_gpa_invariance_to_similarities_of_the_inputs(which, request):
    shapes = request.getfixturevalue(which)
    shapes = shapes[:40]
    rng = np.random.default_rng(7)
    dim = shapes.shape[2]
    moved = np.array(
        [
            rng.uniform(0.2, 5.0) * s @ random_rotation(rng, dim).T + rng.uniform(-1e3, 1e3, dim)
            for s in shapes
        ]
    )
    a = generalized_procrustes(shapes, tol=1e-14)
    b = generalized_procrustes(moved, tol=1e-14)
    assert similarity_residual(b.mean, a.mean) < 1e-8
    common = procrustes(b.mean, a.mean)
    mapped = np.array([common.apply(x) for x in b.aligned])
    size = centroid_size(a.mean)
    assert np.abs(mapped - a.aligned).max() < 1e-8 * size
    # the Procrustes residuals (relative to size) are the same
    ra = np.array([t.rms for t in a.transforms]) / size
    rb = np.array([t.rms for t in b.transforms]) / centroid_size(b.mean)
    np.testing.assert_allclose(ra, rb, rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("which", ["apes", "brains"])
@pytest.mark.parametrize("scaling", [True, False])
def test_gpa_result_structure(which, scaling, request):
    shapes = request.getfixturevalue(which)
    res = generalized_procrustes(shapes, scaling=scaling)
    assert isinstance(res, GpaResult)
    aligned, mean, transforms = res
    assert aligned is res.aligned and mean is res.mean and transforms is res.transforms
    n, v, d = shapes.shape
    assert aligned.shape == (n, v, d) and mean.shape == (v, d) and len(transforms) == n
    for i in range(n):
        t = transforms[i]
        assert isinstance(t, SimilarityTransform)
        np.testing.assert_allclose(
            aligned[i], t.apply(shapes[i]), rtol=0, atol=1e-9 * centroid_size(shapes[i])
        )
        assert np.linalg.det(t.rotation) == pytest.approx(1.0, abs=1e-10)
        rms = np.sqrt(((aligned[i] - mean) ** 2).sum(1).mean())
        assert t.rms == pytest.approx(rms, rel=1e-9)
    # the mean has the orientation of the first shape
    np.testing.assert_allclose(transforms[0].rotation, np.eye(d), atol=1e-5)
    # the mean is centred at the origin
    np.testing.assert_allclose(mean.mean(0), 0, atol=1e-9 * centroid_size(mean))
    np.testing.assert_allclose(aligned.mean(1), 0, atol=1e-8 * centroid_size(mean))
    scales = np.array([t.scale for t in transforms])
    sizes = np.array([centroid_size(s) for s in shapes])
    if not scaling:
        np.testing.assert_array_equal(scales, 1.0)
        np.testing.assert_allclose([centroid_size(a) for a in aligned], sizes, rtol=1e-12)
    else:
        # the mean has the inputs' average centroid size
        assert centroid_size(mean) == pytest.approx(sizes.mean(), rel=1e-9)
        assert np.std(scales) > 1e-3


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_gpa_mean_is_the_average_of_the_aligned_shapes(which, request):
    """At convergence the mean is a fixed point: the (rescaled) average of the aligned shapes,
    and re-fitting every input to the mean gives back the GPA transforms."""
    shapes = request.getfixturevalue(which)
    aligned, mean, transforms = generalized_procrustes(shapes, tol=1e-14)
    avg = aligned.mean(0)
    assert similarity_residual(avg, mean) < 1e-8
    for i in range(0, len(shapes), 11):
        refit = procrustes(shapes[i], mean)
        np.testing.assert_allclose(refit.rotation, transforms[i].rotation, atol=1e-7)


@pytest.mark.parametrize("which", ["apes", "brains"])
def test_gpa_of_exact_similarity_copies_converges(which, request):
    """Shapes that are exact similarity copies of one skull have a Procrustes sum of squares
    of 0 (round-off): GPA must converge at once, without a RuntimeWarning. The relative-only
    stopping rule |ΔSS| <= tol * SS never holds when SS is round-off (BUG, see the report)."""
    shapes = request.getfixturevalue(which)
    rng = np.random.default_rng(8)
    x = shapes[0]
    dim = x.shape[1]
    copies = np.array(
        [x]
        + [
            rng.uniform(0.5, 2.0) * x @ random_rotation(rng, dim).T + rng.uniform(-100, 100, dim)
            for _ in range(4)
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        res = generalized_procrustes(copies)
    assert similarity_residual(x, res.mean) < 1e-12
    assert max(t.rms for t in res.transforms) < 1e-10 * centroid_size(res.mean)
