"""``shapeatlas.validation`` (generalization, compactness, specificity, validate) vs numpy oracles.

The references here are written from scratch in numpy (SVD PCA, Kabsch alignment, brute-force
nearest-shape search) and trimesh (point-to-surface distances); none calls shapeatlas code.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from conftest import require

from shapeatlas import ShapeModel, generalized_procrustes
from shapeatlas.validation import (
    compactness,
    generalization,
    plot_validation,
    specificity,
    validate,
)

trimesh = pytest.importorskip("trimesh")

RTOL = 1e-9


# --------------------------------------------------------------------------- data
def low_rank_shapes(n=8, v=30, d=3, rank=4, noise=0.05, seed=0):
    """``n`` random shapes ``(v, d)``: a mean plus ``rank`` random modes (+ optional noise)."""
    rng = np.random.default_rng(seed)
    mean = rng.normal(scale=3.0, size=(v, d))
    modes = rng.normal(size=(rank, v, d))
    coef = rng.normal(size=(n, rank)) * np.linspace(2.0, 0.5, rank)
    x = mean + np.einsum("nr,rvd->nvd", coef, modes)
    if noise:
        x = x + noise * rng.normal(size=x.shape)
    return x


def random_rotation(rng, d=3):
    q, r = np.linalg.qr(rng.normal(size=(d, d)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def rotated_copies(x, seed=1, shift=5.0):
    rng = np.random.default_rng(seed)
    out = np.empty_like(x)
    for i, s in enumerate(x):
        out[i] = s @ random_rotation(rng, x.shape[2]).T + rng.normal(scale=shift, size=x.shape[2])
    return out


# --------------------------------------------------------------------------- oracles
def np_pca(train):
    """numpy PCA of ``(n, v, d)`` training shapes: flat mean, ``Vt`` (rank, v·d), singular values."""
    flat = train.reshape(train.shape[0], -1)
    mean = flat.mean(axis=0)
    _, s, vt = np.linalg.svd(flat - mean, full_matrices=False)
    r = train.shape[0] - 1  # centring removes one dimension
    return mean, vt[:r], s[:r]


def np_kabsch(src, tgt):
    """Rigid (no scaling, no reflection) least-squares fit of ``src`` onto ``tgt``, applied."""
    cs, ct = src.mean(axis=0), tgt.mean(axis=0)
    a, b = src - cs, tgt - ct
    u, _, vt = np.linalg.svd(b.T @ a)
    sign = np.ones(src.shape[1])
    sign[-1] = np.sign(np.linalg.det(u @ vt))
    r = (u * sign) @ vt
    return a @ r.T + ct


def np_generalization(data, k=1, max_modes=None, align=False, faces=None):
    """Leave-k-out reference: per-shape vertex (and surface / Hausdorff) errors, (n, M)."""
    n, v, d = data.shape
    m_max = n - k - 1 if max_modes is None else min(n - k - 1, max_modes)
    vv = np.full((n, m_max), np.nan)
    ss = np.full((n, m_max), np.nan)
    hd = np.full((n, m_max), np.nan)
    for start in range(0, n, k):
        out = list(range(start, min(start + k, n)))
        keep = np.setdiff1d(np.arange(n), out)
        mean, vt, _ = np_pca(data[keep])
        for i in out:
            x = data[i]
            if align:
                x = np_kabsch(x, mean.reshape(v, d))
            for j, m in enumerate(range(1, m_max + 1)):
                w = vt[:m]
                coeff = w @ (x.reshape(-1) - mean)
                rec = (mean + w.T @ coeff).reshape(v, d)
                vv[i, j] = np.linalg.norm(rec - x, axis=1).mean()
                if faces is not None:
                    ss[i, j], hd[i, j] = trimesh_surface_distances(rec, x, faces)
    return vv, ss, hd


def trimesh_surface_distances(a, b, faces):
    """Symmetric mean / Hausdorff surface distance between two meshes, via trimesh."""
    ma = trimesh.Trimesh(a, faces, process=False)
    mb = trimesh.Trimesh(b, faces, process=False)
    _, d_ab, _ = trimesh.proximity.closest_point(mb, a)  # a's vertices to b's surface
    _, d_ba, _ = trimesh.proximity.closest_point(ma, b)
    return 0.5 * (d_ab.mean() + d_ba.mean()), max(d_ab.max(), d_ba.max())


def np_specificity(mean, basis, std, train, n_samples, seed, m_max):
    rng = np.random.default_rng(seed)
    beta = rng.standard_normal((n_samples, std.shape[0]))
    out = []
    for m in range(1, m_max + 1):
        vals = []
        for s in range(n_samples):
            b = beta[s, :m]
            sample = mean + (basis[:, :m] @ (std[:m] * b)).reshape(mean.shape)
            dist = [np.linalg.norm(sample - t, axis=1).mean() for t in train]
            vals.append(min(dist))
        out.append(np.mean(vals))
    return np.array(out)


def deformed_spheres(n=6, subdivisions=2, seed=3):
    """``n`` icospheres deformed by random smooth radial fields (same faces, in correspondence)."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions)
    p = np.asarray(sphere.vertices, dtype=np.float64)
    rng = np.random.default_rng(seed)
    fields = np.stack([p[:, 0], p[:, 1] * p[:, 2], p[:, 0] ** 2 - p[:, 1] ** 2, p[:, 2]])
    shapes = []
    for _ in range(n):
        r = 10.0 + fields.T @ rng.normal(scale=1.0, size=fields.shape[0])
        r = r + 0.05 * rng.normal(size=r.shape)
        shapes.append(p * r[:, None])
    return np.stack(shapes), np.asarray(sphere.faces, dtype=np.int64)


def assert_close(actual, expected, rtol=RTOL, atol=0.0):
    np.testing.assert_allclose(np.asarray(actual, dtype=float), expected, rtol=rtol, atol=atol)


# --------------------------------------------------------------------------- generalization
@pytest.fixture(scope="module")
def small():
    return low_rank_shapes()


def test_generalization_loo_unaligned_matches_numpy(small):
    g = generalization(small, align=False)
    n = small.shape[0]
    ref, _, _ = np_generalization(small, k=1, align=False)
    assert g["k"] == 1
    assert g["modes"] == list(range(1, n - 1))
    vps = np.asarray(g["vertex_per_shape"])
    assert vps.shape == (n, n - 2)
    assert_close(vps, ref)
    assert_close(g["vertex"], ref.mean(axis=0))
    # no faces: surface measures are all NaN
    assert np.isnan(g["surface"]).all() and np.isnan(g["hausdorff"]).all()
    assert np.isnan(g["surface_per_shape"]).all() and np.isnan(g["hausdorff_per_shape"]).all()
    # the whole result is JSON-ready (plain lists / numbers)
    json.dumps(g)


@pytest.mark.parametrize("k", [2, 3])
def test_generalization_leave_k_out_matches_numpy(small, k):
    n = small.shape[0]
    g = generalization(small, k=k, align=False)
    ref, _, _ = np_generalization(small, k=k, align=False)
    assert g["k"] == k
    assert g["modes"] == list(range(1, n - k))
    assert np.asarray(g["vertex_per_shape"]).shape == (n, n - k - 1)
    assert_close(g["vertex_per_shape"], ref)
    assert_close(g["vertex"], ref.mean(axis=0))


def test_generalization_folds_are_consecutive_groups(small):
    """k=2 folds are {0,1}, {2,3}, …: a model without shape 0 and 1 reconstructs shape 0."""
    g = generalization(small, k=2, align=False)
    mean, vt, _ = np_pca(small[2:])
    x = small[0].reshape(-1)
    rec = mean + vt[:1].T @ (vt[:1] @ (x - mean))
    expected = np.linalg.norm((rec - x).reshape(-1, 3), axis=1).mean()
    assert_close(g["vertex_per_shape"][0][0], expected)
    # … and differs from the leave-one-out value of the same shape
    g1 = generalization(small, k=1, align=False)
    assert abs(g1["vertex_per_shape"][0][0] - expected) > 1e-6


@pytest.mark.parametrize("max_modes", [1, 3, 6, 50])
def test_generalization_max_modes_truncates(small, max_modes):
    n = small.shape[0]
    g = generalization(small, max_modes=max_modes, align=False)
    m = min(max_modes, n - 2)
    assert g["modes"] == list(range(1, m + 1))
    full, _, _ = np_generalization(small, align=False)
    assert np.asarray(g["vertex_per_shape"]).shape == (n, m)
    assert_close(g["vertex_per_shape"], full[:, :m])
    assert_close(g["vertex"], full[:, :m].mean(axis=0))


def test_generalization_accepts_a_list_of_arrays(small):
    a = generalization(small, align=False)
    b = generalization(list(small), align=False)
    assert_close(b["vertex_per_shape"], np.asarray(a["vertex_per_shape"]))


def test_generalization_aligned_matches_kabsch_oracle(small):
    rotated = rotated_copies(small)
    g = generalization(rotated, align=True)
    ref, _, _ = np_generalization(rotated, align=True)
    assert_close(g["vertex_per_shape"], ref, rtol=1e-8)
    assert_close(g["vertex"], ref.mean(axis=0), rtol=1e-8)
    # alignment matters here: without it, the rotated shapes reconstruct much worse
    unaligned = generalization(rotated, align=False)
    ref_u, _, _ = np_generalization(rotated, align=False)
    assert_close(unaligned["vertex_per_shape"], ref_u)
    assert np.all(ref_u > ref)
    assert np.mean(unaligned["vertex"]) > 1.5 * np.mean(g["vertex"])


def test_generalization_aligned_2d():
    x = rotated_copies(low_rank_shapes(n=7, v=20, d=2, seed=5), seed=6)
    g = generalization(x, align=True, k=2)
    ref, _, _ = np_generalization(x, align=True, k=2)
    assert_close(g["vertex_per_shape"], ref, rtol=1e-8)


def test_generalization_2d_with_faces_gives_nan_surface_without_warning():
    """Surface distances need 3-D meshes: 2-D shapes with faces get NaN curves, no warning."""
    x = low_rank_shapes(n=6, v=12, d=2, seed=9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = generalization(x, faces=np.array([[0, 1, 2]]), align=False)
    assert np.isnan(g["surface"]).all() and np.isnan(g["hausdorff"]).all()
    ref, _, _ = np_generalization(x, align=False)
    assert_close(g["vertex_per_shape"], ref)


def test_generalization_invariant_to_a_global_rigid_motion(small):
    rng = np.random.default_rng(11)
    r, t = random_rotation(rng), rng.normal(size=3) * 10
    moved = small @ r.T + t
    for align in (False, True):
        a = generalization(small, align=align)
        b = generalization(moved, align=align)
        assert_close(b["vertex_per_shape"], np.asarray(a["vertex_per_shape"]), rtol=1e-7)


def test_generalization_exact_low_rank_is_zero_from_rank_on():
    rank = 3
    x = low_rank_shapes(n=9, v=25, rank=rank, noise=0.0, seed=7)
    g = generalization(x, align=False)
    v = np.asarray(g["vertex"])
    scale = np.linalg.norm(x - x.mean(axis=0), axis=2).mean()
    assert np.all(v[: rank - 1] > 1e-3 * scale)
    assert np.all(v[rank - 1 :] < 1e-9 * scale)
    assert np.all(np.asarray(g["vertex_per_shape"])[:, rank - 1 :] < 1e-9 * scale)
    # with k=2 the folds keep 7 shapes, still spanning the 3 modes
    g2 = generalization(x, k=2, align=False)
    assert np.all(np.asarray(g2["vertex"])[rank - 1 :] < 1e-9 * scale)


def test_generalization_surface_distances_match_trimesh():
    x, faces = deformed_spheres()
    n = x.shape[0]
    g = generalization(x, faces=faces, align=True)
    vv, ss, hd = np_generalization(x, align=True, faces=faces)
    assert_close(g["vertex_per_shape"], vv, rtol=1e-8)
    assert_close(g["surface_per_shape"], ss, rtol=1e-6, atol=1e-9)
    assert_close(g["hausdorff_per_shape"], hd, rtol=1e-6, atol=1e-9)
    assert_close(g["surface"], ss.mean(axis=0), rtol=1e-6, atol=1e-9)
    assert_close(g["hausdorff"], hd.mean(axis=0), rtol=1e-6, atol=1e-9)
    assert np.asarray(g["surface_per_shape"]).shape == (n, n - 2)
    # point-to-surface is never farther than vertex-to-vertex; Hausdorff bounds the mean
    s, h = np.asarray(g["surface_per_shape"]), np.asarray(g["hausdorff_per_shape"])
    assert np.all(s <= np.asarray(g["vertex_per_shape"]) + 1e-12)
    assert np.all(s <= h + 1e-12)


def test_generalization_faces_from_meshes():
    x, faces = deformed_spheres(n=5)
    meshes = [trimesh.Trimesh(s, faces, process=False) for s in x]
    a = generalization(meshes, align=False)  # faces taken from the meshes
    b = generalization(x, faces=faces, align=False)
    _, ss, hd = np_generalization(x, align=False, faces=faces)
    assert_close(a["surface_per_shape"], ss, rtol=1e-6, atol=1e-9)
    assert_close(a["hausdorff_per_shape"], hd, rtol=1e-6, atol=1e-9)
    assert_close(a["surface_per_shape"], np.asarray(b["surface_per_shape"]), rtol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [{"k": 0}, {"k": -1}, {"max_modes": 0}, {"k": 7}, {"k": 8}, {"k": 20}],
)
def test_generalization_rejects_bad_arguments(small, kwargs):
    with pytest.raises(ValueError):
        generalization(small, **kwargs)


def test_generalization_largest_valid_k(small):
    n = small.shape[0]
    g = generalization(small, k=n - 2, align=False)  # 2 training shapes, 1 mode
    ref, _, _ = np_generalization(small, k=n - 2, align=False)
    assert g["modes"] == [1]
    assert_close(g["vertex_per_shape"], ref)


# --------------------------------------------------------------------------- real knee femurs
@pytest.fixture(scope="module")
def femurs(data_dir):
    folder = data_dir / "knee-ssm-synthetic" / "meshes"
    paths = [require(folder / f"S{i:03d}_Femur.ply") for i in range(1, 13)]
    x = np.stack(
        [np.asarray(trimesh.load(p, process=False).vertices, dtype=np.float64) for p in paths]
    )
    assert x.shape == (12, 7313, 3)
    return generalized_procrustes(x, scaling=False).aligned


def test_knee_femur_loo_curve_decreases(femurs):
    g = generalization(femurs, align=True)
    v = np.asarray(g["vertex"])
    assert g["modes"] == list(range(1, 11))
    assert np.all(np.isfinite(v)) and np.all(v > 0)
    assert np.all(np.diff(v) <= 1e-9 * v[0]), v
    assert v[-1] < 0.5 * v[0], v
    ref, _, _ = np_generalization(femurs, align=True)
    assert_close(g["vertex_per_shape"], ref, rtol=1e-7)


# --------------------------------------------------------------------------- compactness
@pytest.mark.parametrize("n_modes", [None, 3])
def test_compactness_matches_numpy(small, n_modes):
    model = ShapeModel.build(small, n_modes=n_modes)
    c = compactness(model)
    _, _, s = np_pca(small)
    n = small.shape[0]
    k = len(s) if n_modes is None else n_modes
    assert c["modes"] == list(range(1, k + 1))
    lam = s**2
    assert_close(c["cumulative_ratio"], (np.cumsum(lam) / lam.sum())[:k], rtol=1e-9)
    assert_close(c["cumulative_variance"], np.cumsum(lam / (n - 1))[:k], rtol=1e-9)
    if n_modes is None:
        assert c["cumulative_ratio"][-1] == pytest.approx(1.0, rel=1e-12)
    else:
        assert c["cumulative_ratio"][-1] < 1.0
    assert np.all(np.diff(c["cumulative_ratio"]) > 0)


# --------------------------------------------------------------------------- specificity
@pytest.fixture(scope="module")
def small_model(small):
    return ShapeModel.build(small)


@pytest.mark.parametrize("seed", [0, 123])
def test_specificity_matches_brute_force(small, small_model, seed):
    m = small_model
    sp = specificity(m, small, n_samples=40, seed=seed)
    assert sp["n_samples"] == 40
    assert sp["modes"] == list(range(1, m.n_modes + 1))
    ref = np_specificity(m.mean, m.basis, m.std, small, 40, seed, m.n_modes)
    assert_close(sp["specificity"], ref, rtol=1e-10)


def test_specificity_seed_and_max_modes(small, small_model):
    a = specificity(small_model, small, n_samples=30, seed=5)
    b = specificity(small_model, small, n_samples=30, seed=5)
    c = specificity(small_model, small, n_samples=30, seed=6)
    assert a == b
    assert not np.allclose(a["specificity"], c["specificity"])
    t = specificity(small_model, small, n_samples=30, seed=5, max_modes=2)
    assert t["modes"] == [1, 2]
    assert_close(t["specificity"], np.asarray(a["specificity"][:2]), rtol=1e-12)
    big = specificity(small_model, small, n_samples=30, seed=5, max_modes=100)
    assert big["modes"] == a["modes"]
    with pytest.raises(ValueError):
        specificity(small_model, small, n_samples=0)
    with pytest.raises(ValueError):
        specificity(small_model, small, max_modes=0)


def test_specificity_uses_the_given_training_shapes(small, small_model):
    """Distances are to the shapes passed in: moving them away raises specificity by that much."""
    a = specificity(small_model, small, n_samples=20, seed=1, max_modes=1)["specificity"][0]
    b = specificity(small_model, small + [100.0, 0.0, 0.0], n_samples=20, seed=1, max_modes=1)
    assert b["specificity"][0] > a + 90.0


# --------------------------------------------------------------------------- validate
def _assert_same_numbers(a, b, path="results"):
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for key in a:
            _assert_same_numbers(a[key], b[key], f"{path}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_numbers(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and np.isnan(a):
        # validation.json is strict JSON: NaN is written as null
        assert b is None or (isinstance(b, float) and np.isnan(b)), path
    else:
        assert a == b, path


def test_validate_writes_png_and_json(tmp_path):
    x, faces = deformed_spheres(n=6)
    meshes = [trimesh.Trimesh(s, faces, process=False) for s in x]
    aligned = generalized_procrustes(x, scaling=False).aligned
    model = ShapeModel.build(meshes)  # keeps the faces: surface distances are computed
    out = tmp_path / "report"
    res = validate(model, aligned, out_dir=out, n_samples=25, seed=3)
    png, js = out / "validation.png", out / "validation.json"
    assert png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(js, encoding="utf-8") as fh:
        loaded = json.load(fh)
    _assert_same_numbers(res, loaded)
    assert sorted(p.name for p in out.iterdir()) == ["validation.json", "validation.png"]

    assert res["n_shapes"] == 6
    # the pieces are the stand-alone functions' results
    _assert_same_numbers(res["generalization"], generalization(aligned, faces))
    _assert_same_numbers(res["compactness"], compactness(model))
    _assert_same_numbers(res["specificity"], specificity(model, aligned, n_samples=25, seed=3))
    assert not np.isnan(res["generalization"]["surface"]).any()
    # and agree with the oracles
    vv, ss, _ = np_generalization(aligned, align=True, faces=faces)
    assert_close(res["generalization"]["vertex_per_shape"], vv, rtol=1e-8)
    assert_close(res["generalization"]["surface"], ss.mean(axis=0), rtol=1e-6, atol=1e-9)
    ref = np_specificity(model.mean, model.basis, model.std, aligned, 25, 3, model.n_modes)
    assert_close(res["specificity"]["specificity"], ref, rtol=1e-10)


def test_validate_without_out_dir_writes_nothing(tmp_path, small, small_model, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = validate(small_model, small, k=2, n_samples=10, max_modes=3)
    assert list(tmp_path.iterdir()) == []
    assert res["generalization"]["k"] == 2
    assert res["generalization"]["modes"] == [1, 2, 3]
    assert res["specificity"]["modes"] == [1, 2, 3]
    assert res["compactness"]["modes"] == list(range(1, small_model.n_modes + 1))
    # no faces: surface curves are NaN, and JSON (with NaN) round-trips
    assert np.isnan(res["generalization"]["surface"]).all()
    _assert_same_numbers(res, json.loads(json.dumps(res, allow_nan=True)))


def test_validate_uses_an_atlas_like_models_aligned_shapes(small):
    class WithAligned(ShapeModel):
        pass

    base = ShapeModel.build(small)
    m = WithAligned(base.mean, base.basis, base.variance, total_variance=base.total_variance)
    m.aligned = small
    a = validate(m, n_samples=10)
    b = validate(m, small, n_samples=10)
    _assert_same_numbers(a, b)
    m.aligned = small[:0]
    with pytest.raises(ValueError, match="shapes"):
        validate(m)


def test_validate_errors(small, small_model, tmp_path):
    with pytest.raises(ValueError, match="shapes"):
        validate(small_model)
    n = small.shape[0]
    for kwargs in ({"k": n - 1}, {"k": n}, {"k": 0}, {"max_modes": 0}, {"n_samples": 0}):
        with pytest.raises(ValueError):
            validate(small_model, small, out_dir=tmp_path / "bad", **kwargs)
    assert not (tmp_path / "bad").exists()


def test_plot_validation_partial_results(tmp_path, small):
    g = generalization(small, align=False)
    path = plot_validation({"generalization": g}, tmp_path / "sub" / "g.png")
    assert path == str(tmp_path / "sub" / "g.png")
    data = (tmp_path / "sub" / "g.png").read_bytes()
    assert data[:4] == b"\x89PNG" and len(data) > 1000
    assert plot_validation({}, tmp_path / "empty.png")
    assert (tmp_path / "empty.png").read_bytes()[:4] == b"\x89PNG"


def test_validation_json_is_strict(tmp_path):
    """Without faces the surface curves are not numbers: ``null`` in the file, never ``NaN``."""
    x = np.random.default_rng(5).normal(size=(6, 12, 3))
    model = ShapeModel.build(x)
    validate(model, x, out_dir=tmp_path, n_samples=5)
    text = (tmp_path / "validation.json").read_text()
    assert "NaN" not in text

    def reject(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    loaded = json.loads(text, parse_constant=reject)
    assert all(v is None for v in loaded["generalization"]["surface"])
    assert all(isinstance(v, float) for v in loaded["generalization"]["vertex"])


def test_specificity_checks_the_shapes():
    model = ShapeModel.build(np.random.default_rng(0).normal(size=(6, 10, 2)))
    with pytest.raises(ValueError, match=r"`shapes`.*\(N, 10, 2\), got \(6, 11, 2\)"):
        specificity(model, np.random.default_rng(1).normal(size=(6, 11, 2)))


def test_plot_validation_from_json(tmp_path):
    """A validation.json read back (null for NaN) plots again."""
    x = np.random.default_rng(5).normal(size=(6, 12, 3))
    model = ShapeModel.build(x)
    validate(model, x, out_dir=tmp_path, n_samples=5)
    loaded = json.loads((tmp_path / "validation.json").read_text())
    out = plot_validation(loaded, tmp_path / "again.png")
    assert (tmp_path / "again.png").read_bytes()[:4] == b"\x89PNG" and out.endswith("again.png")
