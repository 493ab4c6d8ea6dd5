"""Shape + density atlases (issue: appearance and intensity, §2).

Oracles: analytic fields (a linear field is exactly a degree-1 Bernstein density, a quadratic
one exactly degree 2 and not degree 1), barycentric coordinates that rebuild the voxel centres,
the exact voxelization of the surface for the coverage of the tetrahedra, and the real chest CT
(``lidc-chest-ct-diffdrr``): the 14 vertebrae T1-L2, their fit residual per degree against
the voxels' own spread, the leave-one-out density prediction against a constant, and DRRs of
model instances against DRRs of the real vertebrae.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh
from density_cases import VERTEBRAE, crop

import shapeatlas as sa
from shapeatlas import _core
from shapeatlas.density import DensityAtlas, fit_density, tetrahedralize


@pytest.fixture(scope="module")
def ball() -> sa.Mesh:
    m = trimesh.creation.icosphere(3, radius=10.0)
    return sa.Mesh(m.vertices, m.faces)


def _grid(spacing: float = 0.8) -> sa.Volume:
    n = int(np.ceil(24.0 / spacing))
    return sa.Volume(np.zeros((n, n, n), np.float32), spacing, [-12.0, -12.0, -12.0])


# -- the mesh and its voxels --------------------------------------------------------------------


def test_tetrahedralize_fills_the_surface(ball) -> None:
    tm = tetrahedralize(ball, spacing=3.0)
    assert (tm.volumes > 0).all()
    np.testing.assert_array_equal(tm.nodes[: len(tm.surface)], ball.vertices[tm.surface])
    # the tetrahedra fill the ball: their volume is the inscribed polyhedron's
    exact = 4.0 / 3.0 * np.pi * 10.0**3
    assert 0.93 * exact < tm.volumes.sum() <= exact
    g = _grid()
    vox, tet, bary = _core.rasterize_tetrahedra(g._grid, tm.nodes, tm.tets.astype(np.uint32), False)
    inside = np.asarray(sa.voxelize(ball, g).data).reshape(-1)
    covered = np.zeros_like(inside)
    covered[vox.astype(np.int64)] = True
    assert (covered & ~inside).sum() == 0
    assert covered.sum() > 0.93 * inside.sum()
    # barycentric coordinates rebuild every voxel centre
    centres = g.index_to_world(np.stack(np.unravel_index(vox.astype(np.int64), g.shape), 1))
    rebuilt = np.einsum("ij,ijk->ik", bary, tm.nodes[tm.tets[tet]])
    np.testing.assert_allclose(rebuilt, centres, atol=1e-9)
    assert len(np.unique(vox)) == len(vox)


@pytest.mark.parametrize(
    ("field", "exact_from"),
    [
        (lambda x: 3.0 * x[:, 0] - 2.0 * x[:, 1] + 0.5 * x[:, 2] + 40.0, 1),
        (lambda x: (x**2).sum(axis=1) + 2.0 * x[:, 0] * x[:, 2], 2),
    ],
)
def test_bernstein_fit_reproduces_polynomials(ball, field, exact_from: int) -> None:
    tm = tetrahedralize(ball, spacing=4.0)
    g = _grid()
    values = field(g.voxel_centres()).reshape(g.shape).astype(np.float64)
    vol = g.with_data(values)
    scale = float(np.abs(values).max())
    rms = {
        d: fit_density(vol, tm.nodes, tm.tets, degree=d, regularization=1e-10).rms
        for d in (1, 2, 3)
    }
    for d, e in rms.items():
        if d >= exact_from:
            assert e < 1e-5 * scale, rms
        else:  # a piecewise-linear approximation of a quadratic: h² f'' / 8 or so
            assert e > 1e-3 * scale and e > 1e3 * rms[exact_from], rms


def test_bernstein_basis_properties() -> None:
    rng = np.random.default_rng(0)
    lam = rng.dirichlet(np.ones(4), 50)
    for d in (1, 2, 3):
        b = _core.bernstein_basis(lam, d)
        alpha = _core.bernstein_multi_indices(d).astype(int)
        np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-13)
        # an independent evaluation of B_α(λ) = d!/α! Π λ^α
        from math import factorial

        coef = np.array([factorial(d) / np.prod([factorial(k) for k in a]) for a in alpha])
        ref = coef * np.prod(lam[:, None, :] ** alpha[None], axis=2)
        np.testing.assert_allclose(b, ref, rtol=1e-12)


def test_density_errors_name_the_argument(ball) -> None:
    tm = tetrahedralize(ball, spacing=4.0)
    vol = _grid()
    flat = tm.tets.copy()
    flat[0, 3] = flat[0, 2]
    with pytest.raises(ValueError, match="`tets`.*zero volume"):
        fit_density(vol, tm.nodes, flat)
    with pytest.raises(ValueError, match="degree"):
        fit_density(vol, tm.nodes, tm.tets, degree=4)
    with pytest.raises(ValueError, match=r"`tets` to have shape \(T, 4\)"):
        fit_density(vol, tm.nodes, tm.tets[:, :3])
    with pytest.raises(ValueError, match="cover voxel centres"):
        fit_density(vol, tm.nodes + 1000.0, tm.tets)
    with pytest.raises(TypeError, match="volume"):
        fit_density(np.zeros((3, 3, 3)), tm.nodes, tm.tets)
    shapes = np.stack([ball.vertices, 1.1 * ball.vertices])
    with pytest.raises(ValueError, match="one volume per shape"):
        DensityAtlas.build(shapes, ball.faces, [vol])
    with pytest.raises(ValueError, match=r"`shapes` to have shape \(N, V, 3\)"):
        DensityAtlas.build(shapes[..., :2], ball.faces, vol)


def test_synthetic_atlas_instances_files_and_pickle(ball, tmp_path) -> None:
    """Balls of growing radius whose density grows towards the surface: the first mode
    carries size and density together; instances render as volumes."""
    g = _grid(0.8)
    x = g.voxel_centres()
    r = np.linalg.norm(x, axis=1)
    shapes, vols = [], []
    for s in (0.85, 0.9, 0.95, 1.0):
        shapes.append(ball.vertices * s)
        vols.append(g.with_data((300.0 + 800.0 * s * (r / (10.0 * s)) ** 2).reshape(g.shape)))
    da = DensityAtlas.build(np.stack(shapes), ball.faces, vols, degree=2, spacing=3.0)
    assert max(f.rms for f in da.fits) < 15.0
    assert da.model.explained_variance_ratio[0] > 0.5  # measured 0.58: fit noise adds modes
    nodes, c = da.instance()
    assert nodes.shape == (da.n_nodes, 3) and c.shape == (da.n_coefficients,)
    vol = da.instance_volume(like=g)
    assert vol.data.dtype == np.float32 and vol.shape == g.shape
    inside = vol.data > -1000.0
    # a ball of radius ~9.25 in a 24 mm cube: 24 %
    assert (vol.data[~inside] == -1000.0).all() and 0.2 < inside.mean() < 0.28
    # the training shapes come back from their coefficients
    c_true = da.fits[2].coefficients
    beta = da.project(da.nodes_for(shapes[2]), c_true)
    n2, c2 = da.instance(beta)
    assert np.linalg.norm(c2 - c_true) < 0.05 * np.linalg.norm(c_true - c)
    other = pickle.loads(pickle.dumps(da))
    np.testing.assert_array_equal(other.instance_volume(like=g).data, vol.data)
    da.save(tmp_path / "atlas.npz")
    loaded = DensityAtlas.load(tmp_path / "atlas.npz")
    np.testing.assert_allclose(loaded.instance_volume(like=g).data, vol.data, atol=1e-3)
    np.testing.assert_allclose(loaded.poses[1].matrix, da.poses[1].matrix)
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(ValueError, match="format tag"):
        DensityAtlas.load(tmp_path / "other.npz")


# -- the chest CT's vertebrae ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def chest_atlases(chest_vertebrae):
    ct, mask, ids, reg, faces = chest_vertebrae
    return {d: DensityAtlas.build(reg, faces, ct, degree=d) for d in (1, 2)}


def test_fit_residual_falls_with_degree(chest_vertebrae, chest_atlases) -> None:
    ct, mask, ids, reg, faces = chest_vertebrae
    rms = {d: np.array([f.rms for f in a.fits]) for d, a in chest_atlases.items()}
    # measured: 115 HU (degree 1), 77 HU (degree 2), 48 HU (degree 3) against a spread of
    # 200 HU of the voxels themselves (BENCHMARKS.md)
    da = chest_atlases[1]
    stds = []
    for i in range(len(reg)):
        sub = crop(ct, reg[i])
        vox, _ = da.evaluate(sub, da.nodes_for(reg[i]), np.zeros(da.n_coefficients))
        stds.append(np.asarray(sub.data).reshape(-1)[vox].std())
    assert (rms[1] < 0.75 * np.asarray(stds)).all(), (rms[1], stds)
    assert (rms[2] < rms[1]).all()
    assert rms[2].mean() < 0.5 * np.mean(stds)


@pytest.mark.parametrize("left_out", [3, 9])
def test_leave_one_out_density_and_drr(chest_vertebrae, left_out: int) -> None:
    ct, mask, ids, reg, faces = chest_vertebrae
    keep = [j for j in range(len(reg)) if j != left_out]
    da = DensityAtlas.build(reg[keep], faces, ct, degree=2)
    nodes = da.nodes_for(reg[left_out])
    sub, msub = crop(ct, reg[left_out]), crop(mask, reg[left_out])
    vox, _ = da.evaluate(sub, nodes, np.zeros(da.n_coefficients))
    truth = np.asarray(sub.data, dtype=np.float64).reshape(-1)[vox]
    _, mean_c = da.instance()
    pred_c = da.predict_density(nodes)
    rms = {}
    for name, c in (("mean", mean_c), ("predicted", pred_c)):
        _, v = da.evaluate(sub, nodes, c)
        rms[name] = float(np.sqrt(np.mean((v - truth) ** 2)))
    own = da.fit_density(sub, nodes)
    # the atlas's density, carried by the correspondence, beats a constant; the vertebra's
    # own fit is the floor (measured T4: std 168, mean 129, predicted ~125, own 27 HU)
    assert rms["mean"] < 0.9 * truth.std(), (rms, truth.std())
    assert rms["predicted"] < 0.95 * truth.std(), (rms, truth.std())
    assert own.rms < 0.5 * rms["mean"]
    # DRR of the predicted instance against the real vertebra's DRR
    inst = np.full(sub.shape, -1000.0, np.float32)
    inst.reshape(-1)[vox] = da.evaluate(sub, nodes, pred_c)[1]
    view = sa.View.from_c_arm(1000.0, 700.0, 0.5, (160, 160), 90.0, 0.0, reg[left_out].mean(0))
    real = sa.drr(sub, view, labels=msub, label_ids=[ids[VERTEBRAE[left_out]]])
    model_drr = sa.drr(sub.with_data(inst), view)
    assert sa.ncc(model_drr, real) > 0.97


def test_instance_volume_lands_on_the_vertebra(chest_vertebrae, chest_atlases) -> None:
    ct, mask, ids, reg, faces = chest_vertebrae
    da = chest_atlases[2]
    i = 6
    like = crop(ct, reg[i])
    vol = da.instance_volume(like=like, transform=da.poses[i])
    bone = np.asarray(crop(mask, reg[i]).data) == ids[VERTEBRAE[i]]
    inst = vol.data > -1000.0
    dice = 2.0 * (inst & bone).sum() / (inst.sum() + bone.sum())
    assert dice > 0.75, dice
    # HU inside are bone-like
    assert 100.0 < float(np.median(vol.data[inst])) < 600.0
