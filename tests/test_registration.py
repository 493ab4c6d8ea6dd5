"""Rigid / similarity ICP and non-rigid template fitting (issue 3, items 4 and 5).

Oracles: known transforms of 20,000 points sampled on a real vertebra (and the femur template),
Open3D's ``registration_icp`` on the same inputs, and the VerSe template fitted to the 10 real
vertebrae (surface distances both ways, landmarks, face orientation).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require
from geometry_oracles import VERSE_SUBJECTS, load_landmarks, load_trimesh, verse_paths
from scipy.spatial.transform import Rotation

import shapeatlas as sa
from shapeatlas.registration import _landmark_vertices

pytest.importorskip("trimesh")


# ---------------------------------------------------------------- data
@pytest.fixture(scope="module")
def targets(data_dir):
    out = {}
    for s in VERSE_SUBJECTS:
        ply, js = verse_paths(data_dir, s)
        out[s] = (sa.Mesh.from_trimesh(load_trimesh(require(ply))), load_landmarks(require(js)))
    return out


@pytest.fixture(scope="module")
def template(data_dir):
    base = data_dir / "verse-l1-vertebrae"
    mesh = sa.Mesh.from_trimesh(load_trimesh(require(base / "ref_20.ply")))
    return mesh, load_landmarks(require(base / "ref_20.json"))


@pytest.fixture(scope="module")
def fits(template, targets):
    """The template fitted to each raw vertebra with its 10 landmarks (default schedule)."""
    tmesh, tlm = template
    out = {}
    for s, (target, lm) in targets.items():
        log: list[dict] = []
        verts = sa.nonrigid_icp(tmesh, target, tlm, lm, callback=log.append).vertices
        out[s] = (verts, log)
    return out


def _sample_surface(mesh: sa.Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    tri = mesh.vertices[mesh.faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = rng.choice(len(tri), n, p=area / area.sum())
    r1, r2 = rng.random((2, n))
    s = np.sqrt(r1)
    bary = np.c_[1 - s, s * (1 - r2), s * r2]
    return np.einsum("nk,nkj->nj", bary, tri[f])


def _known_motion(points: np.ndarray, degrees: float, shift, scale: float = 1.0):
    """Move ``points`` by a similarity about their centroid; return the moved points and the
    transform that maps them back."""
    axis = np.array([0.3, -0.5, 0.8])
    r = Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis)).as_matrix()
    c = points.mean(axis=0)
    fwd = sa.SimilarityTransform(r, scale, c + np.asarray(shift) - scale * r @ c)
    return fwd.apply(points), fwd.inverse()


def _assert_transform(got: sa.SimilarityTransform, want: sa.SimilarityTransform, tol: float):
    np.testing.assert_allclose(got.rotation, want.rotation, rtol=0, atol=tol)
    np.testing.assert_allclose(got.translation, want.translation, rtol=0, atol=tol)
    assert got.scale == pytest.approx(want.scale, abs=tol)
    np.testing.assert_allclose(got.rotation @ got.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(got.rotation) > 0


@pytest.fixture(scope="module")
def vertebra(targets):
    return targets["013"][0]


@pytest.fixture(scope="module")
def femur():
    v, f = sa.synth.femur_template(1.5)
    return sa.Mesh(v, f)


# ---------------------------------------------------------------- rigid ICP
@pytest.mark.parametrize("point_to_plane", [False, True], ids=["point", "plane"])
@pytest.mark.parametrize("which", ["vertebra", "femur"])
def test_icp_recovers_rigid_transform_to_mesh(which, point_to_plane, vertebra, femur):
    mesh = vertebra if which == "vertebra" else femur
    rng = np.random.default_rng(11)
    pts = _sample_surface(mesh, 20000, rng)
    src, expected = _known_motion(pts, 10.0, [2.0, -1.5, 3.0])
    # point-to-point converges linearly (about 110 iterations here), point-to-plane in a few
    tr, rms = sa.icp(
        src, mesh, point_to_plane=point_to_plane, max_iterations=30 if point_to_plane else 150
    )
    _assert_transform(tr, expected, 1e-6)
    assert tr.scale == 1.0
    assert rms < 1e-6 and tr.rms == rms
    np.testing.assert_allclose(tr.apply(src), pts, atol=1e-5)


def test_icp_target_as_points_and_trimesh(vertebra):
    """Target given as its vertices (nearest points of a cloud) and as a trimesh: the source
    is a known motion of the target's own vertices, so the optimum is exact."""
    import trimesh

    src, expected = _known_motion(vertebra.vertices, 8.0, [1.0, 2.0, -1.0])
    for ptp in (False, True):
        tr, rms = sa.icp(src, vertebra.vertices, point_to_plane=ptp, max_iterations=200)
        _assert_transform(tr, expected, 1e-6)
        assert rms < 1e-6
    tm = trimesh.Trimesh(vertebra.vertices, vertebra.faces, process=False)
    a, _ = sa.icp(src, tm, point_to_plane=True, max_iterations=30)
    b, _ = sa.icp(src, vertebra, point_to_plane=True, max_iterations=30)
    np.testing.assert_array_equal(a.matrix, b.matrix)
    _assert_transform(a, expected, 1e-6)


@pytest.mark.parametrize("point_to_plane", [False, True], ids=["point", "plane"])
def test_icp_similarity(point_to_plane, vertebra):
    rng = np.random.default_rng(12)
    pts = _sample_surface(vertebra, 20000, rng)
    src, expected = _known_motion(pts, 6.0, [1.0, -2.0, 0.5], scale=1.08)
    assert expected.scale == pytest.approx(1 / 1.08)
    iters = 30 if point_to_plane else 150
    tr, rms = sa.icp(
        src, vertebra, scaling=True, point_to_plane=point_to_plane, max_iterations=iters
    )
    _assert_transform(tr, expected, 1e-6)
    assert rms < 1e-6
    # without scaling the fit cannot be exact
    rigid, rms_rigid = sa.icp(src, vertebra, point_to_plane=point_to_plane, max_iterations=30)
    assert rigid.scale == 1.0 and rms_rigid > 0.1


def test_icp_init_and_max_iterations(vertebra):
    rng = np.random.default_rng(13)
    pts = _sample_surface(vertebra, 5000, rng)
    src, expected = _known_motion(pts, 10.0, [2.0, -1.5, 3.0])
    # starting at the answer: stays there
    tr, rms = sa.icp(src, vertebra, init=expected)
    _assert_transform(tr, expected, 1e-9)
    # one iteration does not get there, many do
    one, rms1 = sa.icp(src, vertebra, max_iterations=1)
    assert rms1 > 100 * rms and np.abs(one.translation - expected.translation).max() > 1e-3


def test_icp_trim_rejects_outliers(vertebra):
    rng = np.random.default_rng(14)
    pts = _sample_surface(vertebra, 18000, rng)
    lo, hi = vertebra.bounds
    centre = 0.5 * (lo + hi)
    # 10% outliers: 2,000 points 25–40 mm away from the surface
    dirs = rng.normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    outl = centre + dirs * (np.linalg.norm(hi - lo) / 2 + rng.uniform(25, 40, (2000, 1)))
    assert vertebra.closest_points(outl).distance.min() > 20
    allp = np.vstack([pts, outl])
    src, expected = _known_motion(allp, 8.0, [1.5, -1.0, 2.0])
    plain, _ = sa.icp(src, vertebra, max_iterations=30)
    assert np.abs(plain.translation - expected.translation).max() > 0.05  # pulled off
    for ptp, iters in ((True, 30), (False, 150)):
        tr, rms = sa.icp(src, vertebra, trim=0.85, point_to_plane=ptp, max_iterations=iters)
        _assert_transform(tr, expected, 1e-6)
        assert rms < 1e-6


def test_icp_equals_open3d(vertebra):
    """Point-cloud target, sampled source (no exact correspondences): both converge to the
    same fixed point."""
    o3d = pytest.importorskip("open3d")
    reg = o3d.pipelines.registration
    rng = np.random.default_rng(15)
    pts = _sample_surface(vertebra, 20000, rng)
    src, _ = _known_motion(pts, 10.0, [2.0, -1.5, 3.0])
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(vertebra.vertices)))
    sp = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    crit = reg.ICPConvergenceCriteria(
        relative_fitness=1e-15, relative_rmse=1e-15, max_iteration=200
    )
    ref = reg.registration_icp(
        sp, tgt, 1e3, np.eye(4), reg.TransformationEstimationPointToPoint(), crit
    )
    tr, rms = sa.icp(src, vertebra.vertices, max_iterations=200, tolerance=1e-15)
    np.testing.assert_allclose(tr.matrix, ref.transformation, rtol=0, atol=1e-6)
    assert rms == pytest.approx(ref.inlier_rmse, rel=1e-6)
    assert 0.3 < rms < 1.0  # a real residual: sampled points vs vertices
    # point-to-plane, with Open3D's normals given as the target normals
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(10))
    normals = np.asarray(tgt.normals)
    ref = reg.registration_icp(
        sp, tgt, 1e3, np.eye(4), reg.TransformationEstimationPointToPlane(), crit
    )
    tr, rms = sa.icp(
        src,
        vertebra.vertices,
        point_to_plane=True,
        target_normals=normals,
        max_iterations=200,
        tolerance=1e-15,
    )
    np.testing.assert_allclose(tr.matrix, ref.transformation, rtol=0, atol=1e-6)


def test_icp_stops_when_converged(vertebra):
    """``tolerance`` stops the iterations: once point-to-plane ICP reaches an exact fit (the
    RMS is the same iteration after iteration) it reports convergence instead of running all
    ``max_iterations``; the result says how many ran."""
    rng = np.random.default_rng(12)
    pts = _sample_surface(vertebra, 20000, rng)
    src, expected = _known_motion(pts, 6.0, [1.0, -2.0, 0.5])
    short, rms_short = sa.icp(src, vertebra, point_to_plane=True, max_iterations=30)
    _assert_transform(short, expected, 1e-9)
    assert rms_short < 1e-9
    res = sa.icp(src, vertebra, point_to_plane=True, max_iterations=200)
    _assert_transform(res.transform, expected, 1e-9)
    assert res.iterations < 200 and res.converged, (
        f"ran {res.iterations} of 200 iterations (converged={res.converged}) at RMS {res.rms:.3g}"
    )
    assert res.fitness == 1.0  # every source point matched (no trimming, no distance limit)
    transform, rms = res  # unpacks as before
    assert rms == res.rms and transform is res.transform


def test_icp_max_distance_ignores_far_matches(vertebra):
    rng = np.random.default_rng(16)
    pts = _sample_surface(vertebra, 5000, rng)
    far = pts[:500] + 30.0
    src, expected = _known_motion(np.vstack([pts, far]), 3.0, [0.5, 0.2, -0.3])
    tr, rms = sa.icp(src, vertebra, max_distance=5.0, point_to_plane=True, max_iterations=30)
    _assert_transform(tr, expected, 1e-6)
    assert rms < 1e-6


# ---------------------------------------------------------------- non-rigid ICP
def _surface_distances(fit: sa.Mesh, target: sa.Mesh) -> tuple[float, float]:
    """Mean template-vertex → target-surface and target-vertex → fitted-surface distances."""
    there = target.closest_points(fit.vertices).distance.mean()
    back = fit.closest_points(target.vertices).distance.mean()
    return float(there), float(back)


@pytest.mark.parametrize("subject", VERSE_SUBJECTS)
def test_nonrigid_fit_surface_distance(subject, fits, template, targets):
    tmesh, _ = template
    target, _ = targets[subject]
    verts, _ = fits[subject]
    assert verts.shape == tmesh.vertices.shape and np.isfinite(verts).all()
    fit = sa.Mesh(verts, tmesh.faces)
    there, back = _surface_distances(fit, target)
    assert there < 0.5 and back < 0.5
    assert 0.5 * (there + back) < 0.5
    # the template itself (after the landmark similarity) is far from it: the fit did work
    t = sa.procrustes(tmesh.vertices[_landmark_vertices(tmesh, template[1])], targets[subject][1])
    there0, back0 = _surface_distances(sa.Mesh(t.apply(tmesh.vertices), tmesh.faces), target)
    assert 0.5 * (there0 + back0) > 3 * 0.5 * (there + back)


@pytest.mark.parametrize("subject", VERSE_SUBJECTS)
def test_nonrigid_fit_keeps_orientation(subject, fits, template, targets):
    tmesh, _ = template
    target, _ = targets[subject]
    fit = sa.Mesh(fits[subject][0], tmesh.faces)
    assert fit.is_watertight and fit.volume > 0
    cp = target.closest_points(fit.vertices[fit.faces].mean(axis=1))
    agree = np.einsum("ij,ij->i", fit.face_normals, target.face_normals[cp.face_index]) > 0
    assert agree.mean() > 0.95
    # the enclosed volume follows the target's
    assert fit.volume == pytest.approx(target.volume, rel=0.05)


def test_nonrigid_landmarks_end_near_targets(fits, template, targets):
    tmesh, tlm = template
    idx = _landmark_vertices(tmesh, tlm)
    assert np.abs(tmesh.vertices[idx] - tlm).max() < 1e-9  # the template landmarks are vertices
    per_subject = []
    for s, (verts, _) in fits.items():
        err = np.linalg.norm(verts[idx] - targets[s][1], axis=1)
        per_subject.append(err.mean())
        assert np.median(err) < 3.0
    assert max(per_subject) < 3.0
    # a schedule that keeps a landmark weight in its last level holds every landmark
    steps = list(sa.registration.DEFAULT_STIFFNESS)
    steps[-1] = (steps[-1][0], 0.5, steps[-1][2])
    target, lm = targets["016"]
    verts = sa.nonrigid_icp(tmesh, target, idx, lm, stiffness=steps).vertices
    assert np.linalg.norm(verts[idx] - lm, axis=1).max() < 3.0


def test_nonrigid_callback_progress(fits):
    verts, log = fits["016"]
    assert len(log) > 5
    keys = {"step", "iteration", "stiffness", "mean_distance", "matched"}
    assert all(keys <= set(d) for d in log)
    schedule = sa.registration.DEFAULT_STIFFNESS
    steps = [d["step"] for d in log]
    assert steps == sorted(steps)
    assert steps[-1] == len(schedule) - 1 and log[-1]["stiffness"] == schedule[-1][0]
    # every level of the schedule reports, with its stiffness and at most its iterations
    for k, (stiffness, _, max_iter) in enumerate(schedule):
        level = [d for d in log if d["step"] == k]
        assert 1 <= len(level) <= max_iter
        assert all(d["stiffness"] == stiffness for d in level)
        assert [d["iteration"] for d in level] == list(range(len(level)))
    assert all(0 < d["matched"] <= 1 for d in log)
    # the fit gets closer
    assert log[-1]["mean_distance"] < 0.2 * log[0]["mean_distance"]


def test_nonrigid_callback_false_stops(fits, template, targets):
    tmesh, tlm = template
    target, lm = targets["016"]
    _, full_log = fits["016"]
    log: list[dict] = []

    def stop_after_three(info):
        log.append(info)
        return len(log) < 3

    verts = sa.nonrigid_icp(tmesh, target, tlm, lm, callback=stop_after_three).vertices
    assert len(log) == 3 < len(full_log)
    assert verts.shape == tmesh.vertices.shape and np.isfinite(verts).all()
    there, back = _surface_distances(sa.Mesh(verts, tmesh.faces), target)
    full = _surface_distances(sa.Mesh(fits["016"][0], tmesh.faces), target)
    assert there + back > 2 * (full[0] + full[1])  # stopped before converging


def test_nonrigid_landmark_indices_like_points(fits, template, targets):
    tmesh, tlm = template
    target, lm = targets["016"]
    idx = _landmark_vertices(tmesh, tlm)
    assert idx.shape == (10,)
    verts = sa.nonrigid_icp(tmesh, target, idx.astype(np.int64), lm).vertices
    np.testing.assert_allclose(verts, fits["016"][0], rtol=0, atol=1e-9)
    # points off the surface snap to the nearest template vertex of their closest point
    nudged = tlm + 0.05 * tmesh.vertex_normals[idx]
    np.testing.assert_array_equal(_landmark_vertices(tmesh, nudged), idx)


def test_nonrigid_without_landmarks_smpl(data_dir):
    """The SMPL male template onto the female one (same topology, metres): no landmarks,
    scale-free stiffness; the fit ends far closer than the start."""
    human = data_dir / "body-templates-odedstein" / "human"
    man = sa.Mesh.from_trimesh(load_trimesh(require(human / "human_man.obj")))
    woman = sa.Mesh.from_trimesh(load_trimesh(require(human / "human_woman.obj")))
    before = _surface_distances(man, woman)
    corr_before = np.median(np.linalg.norm(man.vertices - woman.vertices, axis=1))
    steps = sa.registration.DEFAULT_STIFFNESS[:3]
    verts = sa.nonrigid_icp(man, woman, stiffness=steps).vertices
    after = _surface_distances(sa.Mesh(verts, man.faces), woman)
    assert 0.5 * sum(after) < 0.35 * 0.5 * sum(before)
    assert 0.5 * sum(after) < 0.005  # 5 mm
    # the same vertex index moves towards the same body part of the other template
    corr = np.linalg.norm(verts - woman.vertices, axis=1)
    assert np.median(corr) < 0.6 * corr_before


def test_nonrigid_symmetric_cell():
    """The symmetric term's bins: cubes far smaller than the target's spacing hold one vertex
    each (the fit of every vertex on its own); half an edge on a 16× denser target fits as
    closely, the vertices slid along the surface by a fraction of an edge."""
    tm = pytest.importorskip("trimesh")
    template = sa.Mesh.from_trimesh(tm.creation.icosphere(3, radius=10.0))
    dense = tm.creation.icosphere(5, radius=10.0)
    dense.vertices *= [1.3, 0.8, 1.1]
    target = sa.Mesh.from_trimesh(dense)
    every = sa.nonrigid_icp(template, target)
    tiny = sa.nonrigid_icp(template, target, symmetric_cell=1e-6)
    np.testing.assert_allclose(tiny.vertices, every.vertices, rtol=0, atol=1e-6)
    half = sa.nonrigid_icp(template, target, symmetric_cell=0.5)
    assert half.mean_distance < 0.02 and every.mean_distance < 0.02
    edge = np.linalg.norm(np.diff(template.vertices[template.faces[:, :2]], axis=1), axis=2).mean()
    slide = np.linalg.norm(half.vertices - every.vertices, axis=1).mean()
    assert 0 < slide < 0.15 * edge, (slide, edge)
    # the target's own vertices are as close to both fits
    back = []
    for r in (half, every):
        back.append(
            sa.Mesh(r.vertices, template.faces).closest_points(target.vertices).distance.mean()
        )
    assert back[0] < 1.2 * back[1] + 1e-3, back


# ---------------------------------------------------------------- registration (bad input)
trimesh = pytest.importorskip("trimesh")


A = sa.Mesh.from_trimesh(trimesh.creation.icosphere(2))
B = sa.Mesh.from_trimesh(trimesh.creation.icosphere(2, radius=1.2))
LM = A.vertices[[0, 5, 9, 20]]


@pytest.mark.parametrize(
    ("template_landmarks", "target_landmarks", "match"),
    [
        (
            LM,
            LM[:3],
            r"Expected `target_landmarks` to have shape \(4, 3\) \(one per template landmark\), got \(3, 3\)",
        ),
        (
            [0, 5, 9, 20],
            LM[:3],
            r"Expected `target_landmarks` to have shape \(4, 3\) \(one per template landmark\), got \(3, 3\)",
        ),
        (LM, None, r"Expected both `template_landmarks` and `target_landmarks`, or neither"),
        (None, LM, r"Expected both `template_landmarks` and `target_landmarks`, or neither"),
        (
            LM[:, :2],
            LM[:, :2],
            r"Expected `template_landmarks` to have shape \(n, 3\), got \(4, 2\)",
        ),
        (LM, LM[:, :2], r"Expected `target_landmarks` to have shape \(n, 3\), got \(4, 2\)"),
        (
            [0, 5, 9, 100000],
            LM,
            r"Expected `template_landmarks` to hold vertex indices in \[0, 162\), got 100000",
        ),
        (
            [0, 5, -1, 3],
            LM,
            r"Expected `template_landmarks` to hold vertex indices in \[0, 162\), got -1",
        ),
        (
            LM,
            np.where(np.eye(4, 3) > 0, np.nan, LM),
            r"`target_landmarks` to contain only finite values",
        ),
    ],
    ids=[
        "count",
        "count-indices",
        "template-only",
        "target-only",
        "2d",
        "2d-target",
        "index-range",
        "negative-index",
        "nan",
    ],
)
def test_nonrigid_landmark_errors(template_landmarks, target_landmarks, match):
    with pytest.raises(ValueError, match=match):
        sa.nonrigid_icp(A, B, template_landmarks, target_landmarks)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"stiffness": [(1.0, 2.0)]},
            r"Expected `stiffness` to be a sequence of \(stiffness, landmark weight, max iterations\), got shape \(1, 2\)",
        ),
        ({"stiffness": []}, r"Expected `stiffness` to be a sequence"),
        ({"stiffness": [(-1.0, 0.0, 3)]}, r"Expected `stiffness` to hold non-negative values"),
        ({"distance_threshold": 0.0}, r"Expected `distance_threshold` to be positive, got 0"),
        ({"distance_threshold": -2.0}, r"Expected `distance_threshold` to be positive"),
        ({"symmetric_cell": -0.5}, r"Expected `symmetric_cell` to be a finite non-negative"),
        ({"symmetric_cell": np.inf}, r"Expected `symmetric_cell` to be a finite number"),
    ],
    ids=[
        "stiffness-shape",
        "stiffness-empty",
        "stiffness-negative",
        "threshold-zero",
        "threshold-negative",
        "cell-negative",
        "cell-inf",
    ],
)
def test_nonrigid_option_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.nonrigid_icp(A, B, **kwargs)


def test_nonrigid_mesh_errors():
    with pytest.raises(TypeError, match=r"Expected `template` to be a shapeatlas.Mesh"):
        sa.nonrigid_icp(np.zeros((3, 3)), B)
    with pytest.raises(TypeError, match=r"Expected `target` to be a shapeatlas.Mesh"):
        sa.nonrigid_icp(A, "target.ply")
    # an array is a point cloud: its points must be 3D and finite
    with pytest.raises(ValueError, match=r"`target`"):
        sa.nonrigid_icp(A, np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"`target`"):
        sa.nonrigid_icp(A, np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match=r"`vertices` to contain only finite values"):
        sa.nonrigid_icp(
            A,
            trimesh.Trimesh(np.where(B.vertices > 1.1, np.nan, B.vertices), B.faces, process=False),
        )


def test_nonrigid_triangle_soup_template():
    soup = trimesh.Trimesh(
        A.vertices[A.faces].reshape(-1, 3),
        np.arange(3 * len(A.faces)).reshape(-1, 3),
        process=False,
    )
    with pytest.raises(ValueError, match=r"`template` to be a connected surface.*merge_vertices"):
        sa.nonrigid_icp(soup, B)


def test_nonrigid_callback_exception_propagates():
    class Stop(Exception):
        pass

    def callback(info):
        raise Stop(info["step"])

    with pytest.raises(Stop):
        sa.nonrigid_icp(A, B, callback=callback)


@pytest.mark.parametrize(
    ("args", "kwargs", "exc", "match"),
    [
        (
            (np.zeros((10, 2)), B),
            {},
            ValueError,
            r"Expected `source_points` to have shape \(n, 3\), got \(10, 2\)",
        ),
        (
            (np.zeros((10, 3)), np.zeros((10, 2))),
            {},
            ValueError,
            r"Expected `target` to have shape \(n, 3\), got \(10, 2\)",
        ),
        (
            (np.full((5, 3), np.nan), B),
            {},
            ValueError,
            r"`source_points` to contain only finite values",
        ),
        (
            (A.vertices[:2], B),
            {},
            ValueError,
            r"Expected `source_points` to have at least 3 points, got 2",
        ),
        (
            (A.vertices, B),
            {"trim": 0.0},
            ValueError,
            r"Expected `trim` to be a fraction in \(0, 1\], got 0",
        ),
        (
            (A.vertices, B),
            {"trim": 1.5},
            ValueError,
            r"Expected `trim` to be a fraction in \(0, 1\], got 1.5",
        ),
        (
            (A.vertices, B),
            {"max_iterations": 0},
            ValueError,
            r"Expected `max_iterations` to be an integer >= 1, got 0",
        ),
        (
            (A.vertices, B),
            {"init": np.eye(4)},
            TypeError,
            r"Expected `init` to be a 3D shapeatlas.SimilarityTransform",
        ),
        (
            (A.vertices, B.vertices),
            {"point_to_plane": True, "target_normals": np.zeros((3, 3))},
            ValueError,
            r"Expected `target_normals` to have shape \(162, 3\), got \(3, 3\)",
        ),
        (
            (A.vertices, B),
            {"max_distance": 1e-9},
            ValueError,
            r"`source_points` to have at least 3 matches within `max_distance`, got 0",
        ),
    ],
    ids=[
        "source-2d",
        "target-2d",
        "source-nan",
        "two-points",
        "trim-0",
        "trim-1.5",
        "iterations-0",
        "init-matrix",
        "normals-shape",
        "no-matches",
    ],
)
def test_icp_errors(args, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        sa.icp(*args, **kwargs)


def test_icp_negative_max_distance():
    """A negative ``max_distance`` is rejected with a message naming it (it must not behave
    like no limit at all)."""
    with pytest.raises(ValueError, match=r"`max_distance`"):
        sa.icp(A.vertices + 0.05, B, max_distance=-1.0)
