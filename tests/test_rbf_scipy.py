"""``shapeatlas.RbfWarp`` / ``ThinPlateSpline`` against scipy and dense numpy references.

Inputs are seeded, well separated (a jittered grid in a box of side 4) and the shape parameter
is chosen so that every saddle-point system has a condition number below ~1e8; agreement to
1e-8 relative is then a meaningful statement about the implementation, not about round-off.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator
from scipy.spatial.distance import cdist

import shapeatlas
from shapeatlas import RbfWarp, ThinPlateSpline

SCIPY_KERNELS = (
    "thin_plate_spline",
    "linear",
    "cubic",
    "quintic",
    "gaussian",
    "multiquadric",
    "inverse_multiquadric",
    "inverse_quadratic",
)
SCALE_INVARIANT = {"thin_plate_spline", "linear", "cubic", "quintic"}
# scipy's minimum polynomial degree for a well-posed interpolant (-1: none needed)
MIN_DEGREE = {
    "thin_plate_spline": 1,
    "linear": 0,
    "cubic": 1,
    "quintic": 2,
    "gaussian": -1,
    "multiquadric": 0,
    "inverse_multiquadric": -1,
    "inverse_quadratic": -1,
}
N_POINTS = 150
REL_TOL = 1e-8


# ----------------------------------------------------------------------------- helpers
def jittered_box(rng: np.random.Generator, n: int, dim: int, side: float = 4.0) -> np.ndarray:
    """``n`` points uniform in ``[-side/2, side/2]^dim`` but at least ~0.4 grid cells apart."""
    m = int(np.ceil(n ** (1.0 / dim)))
    grid = np.stack(np.meshgrid(*[np.arange(m)] * dim, indexing="ij"), -1).reshape(-1, dim)
    grid = grid[rng.permutation(len(grid))[:n]].astype(float)
    grid += rng.uniform(0.2, 0.8, grid.shape)
    return grid * (side / m) - side / 2


def epsilon_for(kernel: str, dim: int) -> float:
    """Shape parameter ~1 (2 for 2D, where 150 points are denser and eps=1 gives cond ~1e11)."""
    if kernel in SCALE_INVARIANT:
        return 1.0
    return 1.0 if dim == 3 else 2.0


def problem(dim: int, seed: int = 0, k: int | None = None):
    rng = np.random.default_rng(seed)
    x = jittered_box(rng, N_POINTS, dim)
    y = rng.standard_normal((N_POINTS, dim if k is None else k))
    q = np.vstack([rng.uniform(-2.5, 2.5, (300, dim)), x[:20]])
    return x, y, q


def rel_err(got: np.ndarray, ref: np.ndarray) -> float:
    assert got.shape == ref.shape
    return float(np.abs(got - ref).max() / np.abs(ref).max())


def scipy_eval(x, y, q, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns for degrees below its minimum
        return RBFInterpolator(x, y, **kw)(q)


def ours(x, y, **kw) -> RbfWarp:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return RbfWarp(x, y, **kw)


def default_degree(kernel: str) -> int:
    return 2 if kernel == "quintic" else 1


# ----------------------------------------------------------------------------- scipy equality
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", SCIPY_KERNELS)
def test_matches_scipy_interpolation(kernel, dim):
    x, y, q = problem(dim, seed=10 + dim)
    eps = epsilon_for(kernel, dim)
    deg = default_degree(kernel)
    ref = scipy_eval(x, y, q, kernel=kernel, epsilon=eps, degree=deg)
    w = ours(x, y, kernel=kernel, epsilon=eps, degree=deg)
    assert w.kernel == kernel and w.degree == deg and w.dim == dim
    assert w.epsilon == pytest.approx(eps)
    assert rel_err(w(q), ref) < REL_TOL


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", sorted(SCALE_INVARIANT))
def test_scale_invariant_default_epsilon_is_one(kernel, dim):
    x, y, q = problem(dim, seed=3)
    deg = default_degree(kernel)
    w = RbfWarp(x, y, kernel=kernel, degree=deg)  # no epsilon
    assert w.epsilon == 1.0
    ref = scipy_eval(x, y, q, kernel=kernel, degree=deg)  # scipy default epsilon = 1
    assert rel_err(w(q), ref) < REL_TOL


@pytest.mark.parametrize(
    "kernel", ["gaussian", "multiquadric", "inverse_multiquadric", "inverse_quadratic", "wendland"]
)
def test_epsilon_required_for_shape_parameter_kernels(kernel):
    x, y, _ = problem(2)
    with pytest.raises(ValueError, match="epsilon"):
        RbfWarp(x, y, kernel=kernel)


LOW_DEGREE_CASES = [(k, deg) for k in SCIPY_KERNELS for deg in (0, -1) if deg >= MIN_DEGREE[k]] + [
    ("thin_plate_spline", 2),
    ("gaussian", 2),
    ("cubic", 3),
    ("linear", 2),
]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(("kernel", "degree"), LOW_DEGREE_CASES)
def test_matches_scipy_other_degrees(kernel, degree, dim):
    x, y, q = problem(dim, seed=20 + dim)
    eps = epsilon_for(kernel, dim)
    ref = scipy_eval(x, y, q, kernel=kernel, epsilon=eps, degree=degree)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # well-posed: no warning expected
        w = RbfWarp(x, y, kernel=kernel, epsilon=eps, degree=degree)
    assert rel_err(w(q), ref) < REL_TOL
    n_mono = {-1: 0, 0: 1, 1: dim + 1, 2: (dim + 1) * (dim + 2) // 2}.get(degree)
    if n_mono is not None:
        assert w.powers.shape == (n_mono, dim)
        assert w.polynomial_coefficients.shape == (n_mono, dim)


@pytest.mark.parametrize("kernel", ["thin_plate_spline", "cubic", "quintic"])
def test_warns_below_minimum_degree(kernel):
    x, y, _ = problem(2)
    with pytest.warns(UserWarning, match="degree"):
        RbfWarp(x, y, kernel=kernel, degree=MIN_DEGREE[kernel] - 1, smoothing=0.1)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", SCIPY_KERNELS)
@pytest.mark.parametrize("smoothing_kind", ["scalar", "per_point"])
def test_matches_scipy_with_smoothing(kernel, dim, smoothing_kind):
    x, y, q = problem(dim, seed=30 + dim)
    rng = np.random.default_rng(99)
    sm = 0.05 if smoothing_kind == "scalar" else rng.uniform(0.0, 0.2, N_POINTS)
    eps = epsilon_for(kernel, dim)
    deg = default_degree(kernel)
    ref = scipy_eval(x, y, q, kernel=kernel, epsilon=eps, degree=deg, smoothing=sm)
    w = RbfWarp(x, y, kernel=kernel, epsilon=eps, degree=deg, smoothing=sm)
    assert rel_err(w(q), ref) < REL_TOL
    # smoothing really applies: the fit no longer interpolates
    assert np.abs(w(x) - y).max() > 1e-3


def test_per_point_smoothing_differs_from_scalar():
    x, y, q = problem(2, seed=5)
    sm = np.full(N_POINTS, 0.05)
    sm[:10] = 1.0
    a = RbfWarp(x, y, smoothing=sm)(q)
    b = RbfWarp(x, y, smoothing=0.05)(q)
    c = RbfWarp(x, y, smoothing=np.full(N_POINTS, 0.05))(q)
    assert np.abs(a - b).max() > 1e-3
    assert rel_err(c, b) < 1e-12


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", SCIPY_KERNELS + ("wendland",))
def test_exact_interpolation_at_centres(kernel, dim):
    x, y, _ = problem(dim, seed=40 + dim)
    eps = 1.5 if kernel == "wendland" else epsilon_for(kernel, dim)
    w = RbfWarp(x, y, kernel=kernel, epsilon=eps, degree=default_degree(kernel))
    # the residual at the centres is bounded by the system's conditioning, not a fixed 1e-9:
    # quintic (r⁵, cond ~8e7 here) leaves 1.1e-9 relative on an AMD EPYC without AVX-512 and
    # scipy itself 2.0e-9; so: 1e-9, or 10× scipy's own residual where that is larger
    tol = 1e-9
    if kernel in SCIPY_KERNELS:
        ref = RBFInterpolator(x, y, kernel=kernel, epsilon=eps, degree=default_degree(kernel))
        tol = max(tol, 10.0 * np.abs(ref(x) - y).max() / np.abs(y).max())
    assert np.abs(w(x) - y).max() < tol * np.abs(y).max()
    assert w.centers.shape == x.shape
    np.testing.assert_array_equal(w.centers, x)
    assert w.center_indices is None
    assert w.coefficients.shape == (N_POINTS, dim)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", SCIPY_KERNELS + ("wendland",))
def test_affine_target_reproduced(kernel, dim):
    rng = np.random.default_rng(50 + dim)
    x = jittered_box(rng, N_POINTS, dim)
    a_mat = rng.standard_normal((dim, dim)) + 2 * np.eye(dim)
    b = rng.standard_normal(dim) * 3
    y = b + x @ a_mat
    q = rng.uniform(-3, 3, (200, dim))
    eps = 1.5 if kernel == "wendland" else epsilon_for(kernel, dim)
    w = RbfWarp(x, y, kernel=kernel, epsilon=eps, degree=default_degree(kernel))
    assert np.abs(w.coefficients).max() < 1e-9
    assert w.affine.shape == (dim + 1, dim)
    np.testing.assert_allclose(w.affine[0], b, rtol=0, atol=1e-10)
    np.testing.assert_allclose(w.affine[1:], a_mat, rtol=0, atol=1e-10)
    np.testing.assert_allclose(w(q), b + q @ a_mat, rtol=0, atol=1e-9)


def test_affine_attribute_of_a_general_fit_is_its_linear_part():
    """For degree 1, f(x) - sum phi w = b + x @ A: check at points far from any kernel."""
    x, y, _ = problem(3, seed=7)
    w = RbfWarp(x, y, kernel="gaussian", epsilon=3.0, degree=1)
    far = np.array([[40.0, -35.0, 50.0], [-60.0, 45.0, 30.0], [55.0, 60.0, -70.0]])
    np.testing.assert_allclose(w(far), w.affine[0] + far @ w.affine[1:], rtol=1e-12, atol=1e-10)


# ----------------------------------------------------------------------------- ThinPlateSpline
@pytest.mark.parametrize("smoothing", [0.0, 0.1])
def test_thin_plate_spline_2d_equals_scipy_tps(smoothing):
    x, y, q = problem(2, seed=60)
    w = ThinPlateSpline(x, y, smoothing=smoothing)
    assert w.kernel == "thin_plate_spline" and w.degree == 1
    ref = scipy_eval(x, y, q, kernel="thin_plate_spline", degree=1, smoothing=smoothing)
    assert rel_err(w(q), ref) < REL_TOL


@pytest.mark.parametrize("smoothing", [0.0, 0.1])
def test_thin_plate_spline_3d_equals_scipy_linear(smoothing):
    x, y, q = problem(3, seed=61)
    w = ThinPlateSpline(x, y, smoothing=smoothing)
    assert w.kernel == "linear" and w.degree == 1
    ref = scipy_eval(x, y, q, kernel="linear", degree=1, smoothing=smoothing)
    assert rel_err(w(q), ref) < REL_TOL
    # ... and is not scipy's 'thin_plate_spline' in 3D
    other = scipy_eval(x, y, q, kernel="thin_plate_spline", degree=1, smoothing=smoothing)
    assert rel_err(w(q), other) > 1e-3


def test_thin_plate_spline_rejects_4d():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError):
        ThinPlateSpline(rng.standard_normal((20, 4)), rng.standard_normal((20, 4)))


# ----------------------------------------------------------------------------- scalar targets
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["thin_plate_spline", "gaussian", "cubic"])
def test_scalar_targets(kernel, dim):
    x, y, q = problem(dim, seed=70, k=1)
    y1 = y[:, 0]
    eps = epsilon_for(kernel, dim)
    w = RbfWarp(x, y1, kernel=kernel, epsilon=eps)
    out = w(q)
    assert out.shape == (q.shape[0],)
    ref = scipy_eval(x, y1, q, kernel=kernel, epsilon=eps, degree=1)
    assert ref.shape == out.shape
    assert rel_err(out, ref) < REL_TOL
    # same as the (n, 1) fit
    w2 = RbfWarp(x, y, kernel=kernel, epsilon=eps)
    assert w2(q).shape == (q.shape[0], 1)
    assert rel_err(out, w2(q)[:, 0]) < 1e-12
    assert w(q[:1]).shape == (1,)


def test_many_output_columns():
    x, y, q = problem(2, seed=71, k=5)
    w = RbfWarp(x, y)
    ref = scipy_eval(x, y, q, kernel="thin_plate_spline", degree=1)
    assert w(q).shape == (q.shape[0], 5)
    assert rel_err(w(q), ref) < REL_TOL


# ----------------------------------------------------------------------------- Wendland
def wendland_dense(x, y, q, eps, smoothing):
    """Dense numpy solve of [[Phi + diag(s), P], [P^T, 0]] with P = [1, x]."""

    def phi(d):
        r = np.minimum(d / eps, 1.0)
        return (1 - r) ** 4 * (4 * r + 1)

    n, dim = x.shape
    big = phi(cdist(x, x)) + np.diag(np.broadcast_to(smoothing, (n,)))
    p = np.hstack([np.ones((n, 1)), x])
    lhs = np.block([[big, p], [p.T, np.zeros((dim + 1, dim + 1))]])
    rhs = np.vstack([y, np.zeros((dim + 1, y.shape[1]))])
    sol = np.linalg.solve(lhs, rhs)
    return phi(cdist(q, x)) @ sol[:n] + np.hstack([np.ones((len(q), 1)), q]) @ sol[n:]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("eps", [0.8, 1.5, 3.0])
@pytest.mark.parametrize("smoothing_kind", ["zero", "scalar", "per_point"])
def test_wendland_equals_dense_saddle_point_solve(dim, eps, smoothing_kind):
    rng = np.random.default_rng(80 + dim)
    x = rng.uniform(-2, 2, (250, dim))
    y = rng.standard_normal((250, dim))
    q = np.vstack([rng.uniform(-2.3, 2.3, (300, dim)), x[:10]])
    sm = {"zero": 0.0, "scalar": 0.03, "per_point": rng.uniform(0, 0.1, 250)}[smoothing_kind]
    w = RbfWarp(x, y, kernel="wendland", epsilon=eps, smoothing=sm)
    assert w.epsilon == eps
    ref = wendland_dense(x, y, q, eps, sm)
    assert rel_err(w(q), ref) < REL_TOL


def test_wendland_compact_support():
    """Far outside the support of every centre only the affine part remains."""
    x, y, _ = problem(3, seed=81)
    w = RbfWarp(x, y, kernel="wendland", epsilon=0.7)
    far = np.array([[10.0, 10.0, 10.0], [-9.0, 3.0, 8.0]])
    np.testing.assert_allclose(w(far), w.affine[0] + far @ w.affine[1:], rtol=1e-13, atol=1e-12)
    # and just inside, the kernels contribute
    near = x[:3] + 0.05
    assert np.abs(w(near) - (w.affine[0] + near @ w.affine[1:])).max() > 1e-2


# ----------------------------------------------------------------------------- centers=
def subset_lstsq_reference(x, y, q, idx, kernel_fn, smoothing=0.0):
    """min ||Phi_xc w + P_x a - y||^2 + lam w^T Phi_cc w  s.t.  P_c^T w = 0 (degree 1)."""
    c = x[idx]
    phi_xc = kernel_fn(cdist(x, c))
    phi_cc = kernel_fn(cdist(c, c))
    px = np.hstack([np.ones((len(x), 1)), x])
    pc = np.hstack([np.ones((len(c), 1)), c])
    # null space of P_c^T
    u, _, _ = np.linalg.svd(pc, full_matrices=True)
    nul = u[:, pc.shape[1] :]
    design = np.hstack([phi_xc @ nul, px])
    g = design.T @ design
    g[: nul.shape[1], : nul.shape[1]] += smoothing * nul.T @ phi_cc @ nul
    sol = np.linalg.solve(g, design.T @ y)
    wts = nul @ sol[: nul.shape[1]]
    a = sol[nul.shape[1] :]
    return kernel_fn(cdist(q, c)) @ wts + np.hstack([np.ones((len(q), 1)), q]) @ a


def tps2(d):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, d**2 * np.log(np.where(d > 0, d, 1.0)), 0.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["thin_plate_spline", "linear", "gaussian", "wendland"])
def test_centers_all_indices_gives_exact_interpolant(kernel, dim):
    x, y, q = problem(dim, seed=90 + dim)
    eps = {"gaussian": epsilon_for("gaussian", dim) + 1.0, "wendland": 1.5}.get(kernel)
    full = RbfWarp(x, y, kernel=kernel, epsilon=eps)
    rng = np.random.default_rng(1)
    for idx in (np.arange(N_POINTS), rng.permutation(N_POINTS)):
        sub = RbfWarp(x, y, kernel=kernel, epsilon=eps, centers=idx)
        np.testing.assert_array_equal(sub.center_indices, idx)
        np.testing.assert_array_equal(sub.centers, x[idx])
        # normal equations square the condition number: "nearly" exact
        assert rel_err(sub(q), full(q)) < 1e-6
        assert np.abs(sub(x) - y).max() < 1e-6 * np.abs(y).max()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("smoothing", [0.0, 0.05])
def test_centers_subset_is_constrained_least_squares(dim, smoothing):
    x, y, q = problem(dim, seed=95 + dim)
    idx = np.random.default_rng(2).choice(N_POINTS, 40, replace=False)
    kernel, kfn = ("thin_plate_spline", tps2) if dim == 2 else ("linear", lambda d: -d)
    w = RbfWarp(x, y, kernel=kernel, centers=idx, smoothing=smoothing)
    ref = subset_lstsq_reference(x, y, q, idx, kfn, smoothing)
    assert rel_err(w(q), ref) < 1e-7
    # a least-squares fit on 40 centres does not interpolate 150 random values
    assert np.abs(w(x) - y).max() > 0.1


def farthest_point_reference(x: np.ndarray, k: int) -> np.ndarray:
    """Greedy farthest-point sampling, starting at the point farthest from the centroid."""
    first = int(np.argmax(((x - x.mean(0)) ** 2).sum(1)))
    chosen = [first]
    d = ((x - x[first]) ** 2).sum(1)
    while len(chosen) < k:
        nxt = int(np.argmax(d))
        chosen.append(nxt)
        d = np.minimum(d, ((x - x[nxt]) ** 2).sum(1))
    return np.array(chosen)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["thin_plate_spline", "gaussian", "wendland"])
def test_centers_int_uses_farthest_point_sampling(kernel, dim):
    rng = np.random.default_rng(100 + dim)
    x = rng.uniform(-2, 2, (400, dim))
    y = np.sin(x).sum(1, keepdims=True) * np.ones((1, dim)) + 0.01 * rng.standard_normal((400, dim))
    q = rng.uniform(-2, 2, (200, dim))
    eps = {"gaussian": 1.0, "wendland": 2.0}.get(kernel)
    w = RbfWarp(x, y, kernel=kernel, epsilon=eps, centers=60)
    idx = w.center_indices
    assert idx is not None and idx.shape == (60,)
    assert len(np.unique(idx)) == 60
    np.testing.assert_array_equal(idx, farthest_point_reference(x, 60))
    np.testing.assert_array_equal(idx, shapeatlas.farthest_point_sampling(x, 60))
    np.testing.assert_array_equal(w.centers, x[idx])
    assert w.coefficients.shape == (60, dim)
    # farthest-point sampling spreads the centres: covering radius well below a random pick's
    cover = cdist(x, x[idx]).min(1).max()
    rand = cdist(x, x[rng.choice(400, 60, replace=False)]).min(1).max()
    assert cover < rand
    # same fit as passing the indices explicitly
    w_idx = RbfWarp(x, y, kernel=kernel, epsilon=eps, centers=idx)
    assert rel_err(w(q), w_idx(q)) < 1e-12
    # a tiny chunk size gives the same values (the normal equations are accumulated by rows)
    w7 = RbfWarp(x, y, kernel=kernel, epsilon=eps, centers=60, chunk_size=7)
    np.testing.assert_array_equal(w7.center_indices, idx)
    assert rel_err(w7(q), w(q)) < 1e-6
    # the kernels contribute: it fits the data much better than the best affine map
    p = np.hstack([np.ones((400, 1)), x])
    affine_res = y - p @ np.linalg.lstsq(p, y, rcond=None)[0]
    assert np.sqrt(((w(x) - y) ** 2).mean()) < 0.5 * np.sqrt((affine_res**2).mean())


def test_centers_validation():
    x, y, _ = problem(2)
    with pytest.raises(ValueError):
        RbfWarp(x, y, centers=N_POINTS + 1)
    with pytest.raises(ValueError):
        RbfWarp(x, y, centers=[0, 1, 1, 2, 3])
    with pytest.raises(ValueError):
        RbfWarp(x, y, centers=10, smoothing=np.zeros(N_POINTS))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel", ["quintic", "thin_plate_spline", "gaussian"])
def test_quadratic_target_reproduced_with_degree_2(kernel, dim):
    rng = np.random.default_rng(110 + dim)
    x = jittered_box(rng, N_POINTS, dim)
    a_mat = rng.standard_normal((dim, dim))
    b = rng.standard_normal(dim)
    quad = 0.5 * x[:, :1] ** 2 - 0.3 * x[:, :1] * x[:, 1:2]
    y = b + x @ a_mat + quad
    w = RbfWarp(x, y, kernel=kernel, epsilon=epsilon_for(kernel, dim), degree=2)
    assert np.abs(w.coefficients).max() < 1e-8
    # `affine` is the constant and linear part of the quadratic polynomial
    np.testing.assert_allclose(w.affine[0], b, atol=1e-9)
    np.testing.assert_allclose(w.affine[1:], a_mat, atol=1e-9)
    q = rng.uniform(-3, 3, (100, dim))
    expected = b + q @ a_mat + 0.5 * q[:, :1] ** 2 - 0.3 * q[:, :1] * q[:, 1:2]
    np.testing.assert_allclose(w(q), expected, atol=1e-8)
