"""``build_atlas`` end to end on real data.

- VerSe L1: 10 vertebrae, each with its own tessellation (8,810–24,112 vertices), registered
  from the 5,000-vertex template ``ref_20.ply`` through its 10 landmarks; distances checked with
  an independent oracle (Open3D's raycasting scene, else trimesh).
- Knee femurs (already corresponded): ``iterations=0`` equals ``ShapeModel.build`` after GPA.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas.validation import generalization

trimesh = pytest.importorskip("trimesh")

SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def _oracle_distance(vertices, faces, points):
    """Unsigned distance of ``points`` to the mesh, computed by a library other than ours."""
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - open3d is in CI's requirements
        m = trimesh.Trimesh(vertices, faces, process=False)
        return trimesh.proximity.closest_point(m, points)[1]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices, np.float32)),
        o3d.core.Tensor(np.asarray(faces, np.uint32)),
    )
    q = o3d.core.Tensor(np.asarray(points, np.float32))
    return scene.compute_distance(q).numpy().astype(np.float64)


@pytest.fixture(scope="module")
def verse(data_dir):
    folder = data_dir / "verse-l1-vertebrae"
    meshes = [require(folder / "raw" / f"sub-verse{s}_segment_20.ply") for s in SUBJECTS]
    landmarks = [m.with_suffix(".json") for m in meshes]
    return {
        "meshes": meshes,
        "landmarks": [require(p) for p in landmarks],
        "template": require(folder / "ref_20.ply"),
        "template_landmarks": require(folder / "ref_20.json"),
    }


@pytest.fixture(scope="module")
def verse_atlas(verse):
    return sa.build_atlas(
        verse["meshes"],
        verse["template"],
        verse["template_landmarks"],
        verse["landmarks"],
        iterations=2,
        progress=False,
    )


def test_verse_all_registered(verse_atlas):
    atlas = verse_atlas
    assert atlas.failures == []
    assert atlas.names == [f"sub-verse{s}_segment_20" for s in SUBJECTS]
    assert atlas.registered.shape == (10, 5000, 3)
    assert atlas.aligned.shape == (10, 5000, 3)
    assert atlas.n_points == 5000
    assert atlas.n_modes == 9
    # bootstrapping: the reports are those of the second round (template = first round's mean)
    assert {r.iteration for r in atlas.report} == {1}


def test_verse_within_half_a_millimetre(verse, verse_atlas):
    """Every fitted template is within 0.5 mm mean surface distance of its raw mesh, both
    directions, measured by an independent distance oracle in the raw mesh's coordinates."""
    faces = verse_atlas.faces
    for path, fitted, rep in zip(
        verse["meshes"], verse_atlas.registered, verse_atlas.report, strict=True
    ):
        raw = trimesh.load(path, process=False)
        d_fwd = _oracle_distance(raw.vertices, raw.faces, fitted)
        d_back = _oracle_distance(fitted, faces, raw.vertices)
        assert d_fwd.mean() < 0.5, (path.name, d_fwd.mean())
        assert d_back.mean() < 0.5, (path.name, d_back.mean())
        # the report says the same (float32 oracle: 1e-3 mm)
        assert rep.mean_distance == pytest.approx(d_fwd.mean(), abs=1e-3)
        assert rep.reverse_distance == pytest.approx(d_back.mean(), abs=1e-3)
        assert rep.hausdorff == pytest.approx(max(d_fwd.max(), d_back.max()), abs=1e-3)
        # the fit is in the raw mesh's own coordinates: bounding boxes agree to ~a millimetre
        np.testing.assert_allclose(fitted.min(axis=0), raw.vertices.min(axis=0), atol=2.0)
        np.testing.assert_allclose(fitted.max(axis=0), raw.vertices.max(axis=0), atol=2.0)


def test_verse_landmarks_followed(verse, verse_atlas):
    """The template's landmark vertices land near each subject's landmarks."""
    tl = json.loads(verse["template_landmarks"].read_text())
    tv = np.asarray(trimesh.load(verse["template"], process=False).vertices)
    tpts = np.array([x["coordinates"] for x in tl])
    lv = verse_atlas.landmark_vertices
    assert lv.shape == (10,)
    # landmark vertices are the template vertices nearest to its landmarks
    nearest = np.argmin(np.linalg.norm(tv[None] - tpts[:, None], axis=2), axis=1)
    np.testing.assert_array_equal(lv, nearest)
    for lm_path, fitted, rep in zip(
        verse["landmarks"], verse_atlas.registered, verse_atlas.report, strict=True
    ):
        pts = np.array([x["coordinates"] for x in json.loads(lm_path.read_text())])
        err = np.linalg.norm(fitted[lv] - pts, axis=1)
        assert rep.landmark_error == pytest.approx(err.mean(), rel=1e-9)
        assert err.mean() < 3.0, (lm_path.name, err)


def test_verse_model_is_pca_of_aligned(verse_atlas):
    """The atlas is the PCA of its Procrustes-aligned training shapes (numpy SVD oracle)."""
    a = verse_atlas
    flat = a.aligned.reshape(10, -1)
    mean = flat.mean(axis=0)
    _, s, vt = np.linalg.svd(flat - mean, full_matrices=False)
    np.testing.assert_allclose(a.mean.reshape(-1), mean, atol=1e-9)
    np.testing.assert_allclose(a.variance, s[:9] ** 2 / 9, rtol=1e-8)
    signs = np.sign(np.sum(a.basis * vt[:9].T, axis=0))
    np.testing.assert_allclose(a.basis * signs, vt[:9].T, atol=1e-7)
    # aligned shapes are rigid copies of the registered ones (rigid GPA: no scaling)
    for x, y in zip(a.registered, a.aligned, strict=True):
        ex = np.linalg.norm(x[None] - x[:, None][:50], axis=2)
        ey = np.linalg.norm(y[None] - y[:, None][:50], axis=2)
        np.testing.assert_allclose(ex, ey, atol=1e-8)


def test_verse_leave_one_out_falls(verse_atlas):
    g = generalization(verse_atlas.aligned, verse_atlas.faces, k=1)
    v = np.asarray(g["vertex"])
    s = np.asarray(g["surface"])
    assert g["modes"] == list(range(1, 9))
    assert np.all(np.diff(v) <= 1e-9), v
    assert v[-1] < 0.8 * v[0], v
    assert np.all(np.isfinite(s)) and s[-1] < s[0], s
    assert np.all(s <= v + 1e-9)  # surface distance never exceeds vertex-vertex distance


def test_verse_atlas_round_trip(verse_atlas, tmp_path):
    path = tmp_path / "verse.h5"
    verse_atlas.save(path)
    back = sa.Atlas.load(path)
    np.testing.assert_array_equal(back.mean, verse_atlas.mean)
    np.testing.assert_array_equal(back.basis, verse_atlas.basis)
    np.testing.assert_array_equal(back.faces, verse_atlas.faces)
    np.testing.assert_array_equal(back.registered, verse_atlas.registered)
    assert back.names == verse_atlas.names
    assert back.report == verse_atlas.report


# --------------------------------------------------------------------------- knee, iterations=0
@pytest.fixture(scope="module")
def knee_femurs(data_dir):
    folder = data_dir / "knee-ssm-synthetic" / "meshes"
    return [require(folder / f"S{i:03d}_Femur.ply") for i in range(1, 13)]


def test_knee_iterations_zero_equals_gpa_then_pca(knee_femurs):
    atlas = sa.build_atlas(knee_femurs, knee_femurs[0], iterations=0, progress=False)
    verts = [np.asarray(trimesh.load(p, process=False).vertices) for p in knee_femurs]
    gpa = sa.generalized_procrustes(verts, scaling=False)
    ref = sa.ShapeModel.build(gpa.aligned)
    assert atlas.n_modes == ref.n_modes == 11
    np.testing.assert_allclose(atlas.mean, ref.mean, atol=1e-10)
    np.testing.assert_allclose(atlas.variance, ref.variance, rtol=1e-10)
    signs = np.sign(np.sum(atlas.basis * ref.basis, axis=0))
    np.testing.assert_allclose(atlas.basis * signs, ref.basis, atol=1e-8)
    np.testing.assert_array_equal(
        atlas.faces, np.asarray(trimesh.load(knee_femurs[0], process=False).faces)
    )
    np.testing.assert_array_equal(atlas.registered, np.stack(verts))
    np.testing.assert_allclose(atlas.aligned, gpa.aligned, atol=1e-10)
    assert atlas.names == [f"S{i:03d}_Femur" for i in range(1, 13)]
    assert all(r.ok and r.mean_distance == 0.0 for r in atlas.report)


def test_knee_iterations_zero_needs_correspondence(knee_femurs, data_dir):
    tibia = require(data_dir / "knee-ssm-synthetic" / "meshes" / "S001_Tibia.ply")
    with pytest.raises(ValueError, match="same number of vertices"):
        sa.build_atlas([*knee_femurs[:3], tibia], knee_femurs[0], iterations=0, progress=False)
