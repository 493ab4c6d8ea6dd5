"""``fit`` and ``complete``: a shape model fitted to a surface, to points, and to part of a
bone.

Real data: leave-one-out on the VerSe L1 vertebrae (one fold here, every fold in
``benchmarks/bench_fit.py``): the atlas of 9 built with ``build_atlas``, fitted to the left-out
raw mesh (its own tessellation and pose); distances checked with trimesh's closest points.
"""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")


def _symmetric_distance(vertices, faces, target):
    """Mean symmetric surface distance by trimesh (not our BVH)."""
    fitted = trimesh.Trimesh(vertices, faces, process=False)
    true = trimesh.Trimesh(target.vertices, target.faces, process=False)
    a = trimesh.proximity.closest_point(true, vertices)[1]
    b = trimesh.proximity.closest_point(fitted, true.vertices)[1]
    return 0.5 * (a.mean() + b.mean())


@pytest.fixture(scope="module")
def fold(verse_fold0):
    return verse_fold0


def test_full_surface_model_only_and_refined(fold):
    atlas, target, _ = fold
    res = sa.fit(atlas, target)
    assert res.converged and res.iterations < 50
    d = _symmetric_distance(res.model_vertices, atlas.faces, target)
    # the atlas's leave-one-out generalization at 9 modes is about 1.1 mm (BENCHMARKS.md)
    assert d < 1.2, d
    assert res.distance["symmetric"]["mean"] == pytest.approx(d, rel=0.02)
    np.testing.assert_array_equal(res.vertices, res.model_vertices)
    assert np.all(np.diff(res.history[:5]) < 0)
    # the model fit is the model's instance in the fitted pose
    np.testing.assert_allclose(
        res.transform.apply(atlas.instance(res.beta)), res.model_vertices, atol=1e-6
    )
    refined = sa.fit(atlas, target, refine="rbf")
    dr = _symmetric_distance(refined.vertices, atlas.faces, target)
    assert dr < 0.3, dr
    assert refined.extra["model_distance"]["symmetric"]["mean"] == pytest.approx(
        res.distance["symmetric"]["mean"], rel=0.05
    )


def test_vertebral_body_alone_completion(fold):
    """The vertebral body alone observed (the anterior 40 % of the vertebra along LPS y, in
    front of the canal): the whole shape within the issue's 1.5 mm on this fold (1.05 mm;
    1.43 with ``fit``'s noise variance of 1 mm²; over the 10 folds the mean is 1.41, 4 folds
    above 1.5, see BENCHMARKS.md), the unobserved arch within 2.2 mm (1.73), the body
    followed within 0.3 mm; far from the data the completion is the model's prediction,
    untouched by the local correction, and near it the correction applies."""
    from scipy.spatial import cKDTree

    from shapeatlas.fitting import BLEND_WIDTH

    atlas, target, landmarks = fold
    v = target.vertices
    y = v[:, 1]
    seen = y < y.min() + 0.4 * np.ptp(y)
    init = sa.procrustes(atlas.mean[atlas.landmark_vertices], landmarks, scaling=False)
    res = sa.complete(atlas, v[seen], init=init)
    whole = _symmetric_distance(res.vertices, atlas.faces, target)
    assert whole < 1.5, whole
    fitted = trimesh.Trimesh(res.vertices, atlas.faces, process=False)
    unobserved = trimesh.proximity.closest_point(fitted, v[~seen])[1].mean()
    assert unobserved < 2.2, unobserved
    assert res.distance["target_to_model"]["mean"] < 0.3
    d = cKDTree(v[seen]).query(res.model_vertices)[0]
    width = BLEND_WIDTH * np.linalg.norm(np.ptp(res.model_vertices, axis=0))
    far, near = d >= width, d < 0.1 * width
    assert far.sum() > 500 and near.sum() > 500, (far.sum(), near.sum())
    np.testing.assert_allclose(res.vertices[far], res.model_vertices[far], rtol=0, atol=1e-9)
    moved = np.linalg.norm(res.vertices - res.model_vertices, axis=1)
    assert moved[near].mean() > 0.1, moved[near].mean()


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_half_surface_completion(fold, axis):
    """Half the bone observed (one side of a plane through its centroid, across each
    principal axis): the whole shape within 1.5 mm, the start from the 10 landmarks."""
    atlas, target, landmarks = fold
    v = target.vertices
    c = v.mean(axis=0)
    _, _, vt = np.linalg.svd(v - c, full_matrices=False)
    half = v[(v - c) @ vt[axis] > 0]
    init = sa.procrustes(atlas.mean[atlas.landmark_vertices], landmarks, scaling=False)
    res = sa.complete(atlas, half, init=init)
    whole = _symmetric_distance(res.vertices, atlas.faces, target)
    assert whole < 1.5, whole
    # the observed part is followed closely (the blend), and the posterior is uncertain
    # away from it
    assert res.distance["target_to_model"]["mean"] < 0.3
    sd = res.posterior.vertex_std()
    err = target.closest_points(res.vertices).distance
    observed = err < 1.0
    assert sd[~observed].mean() > sd[observed].mean()
    # calibration of the result's uncertainty (posterior + the model's own error)
    within = float(np.mean(err < 2 * res.vertex_std))
    assert 0.65 < within < 0.995, within
    CALIBRATION.append(within)


CALIBRATION: list[float] = []


def test_calibration_over_the_cuts():
    """80–99 % of the vertices within 2 × ``vertex_std`` of the true surface, over the three
    half-surface cuts of this fold (each cut alone: 0.89–0.94)."""
    if len(CALIBRATION) != 3:
        pytest.skip("needs the three half-surface tests of this module")
    assert 0.8 <= float(np.mean(CALIBRATION)) <= 0.99, CALIBRATION


def test_pose_prior_between_refined_and_kept(fold):
    """The body alone with a pose prior about the landmarks' pose: a vanishing prior keeps
    the start's pose (as ``pose=None``), a vast one is the refined fit, and 3° / 2 mm turns
    the pose less than refining it does; the completion stays within 1.5 mm (1.00)."""
    from scipy.spatial.transform import Rotation

    atlas, target, landmarks = fold
    v = target.vertices
    part = v[v[:, 1] < v[:, 1].min() + 0.4 * np.ptp(v[:, 1])]
    init = sa.procrustes(atlas.mean[atlas.landmark_vertices], landmarks, scaling=False)
    centre = atlas.mean.reshape(-1, 3).mean(axis=0)

    def moved(t):
        angle = np.degrees(Rotation.from_matrix(t.rotation @ init.rotation.T).magnitude())
        return angle, float(np.linalg.norm(t.apply(centre[None]) - init.apply(centre[None])))

    fit = dict(n_modes=5, refine=None, regularization=256.0, robust="trimmed", trim=0.95)
    free = sa.fit(atlas, part, init=init, pose="rigid", **fit)
    # these two to a tight tolerance: at the default (1e-3) they stop after 6 and 4
    # iterations on one machine (AVX-512) and 0.024 mm apart on average; at 1e-5 0.003 mm
    close = {**fit, "tolerance": 1e-5, "max_iter": 200}
    kept = sa.fit(atlas, part, init=init, pose=None, **close)
    tight = sa.fit(atlas, part, init=init, pose="rigid", pose_prior=(1e-5, 1e-5), **close)
    vast = sa.fit(atlas, part, init=init, pose="rigid", pose_prior=(1e5, 1e6), **fit)
    mid = sa.fit(atlas, part, init=init, pose="rigid", pose_prior=(3.0, 2.0), **fit)
    a_tight, d_tight = moved(tight.transform)
    assert a_tight < 1e-3 and d_tight < 1e-3, (a_tight, d_tight)
    # (the same to the convergence tolerance)
    gap = np.linalg.norm(tight.model_vertices - kept.model_vertices, axis=1)
    assert gap.mean() < 0.01 and gap.max() < 0.06, (gap.mean(), gap.max())
    a_free, d_free = moved(free.transform)
    # (the free fit starts with closed-form poses, the prior's does not: close, not equal)
    a_vast, d_vast = moved(vast.transform)
    assert abs(a_vast - a_free) < 1.0 and abs(d_vast - d_free) < 1.0, (a_vast, a_free)
    a_mid, d_mid = moved(mid.transform)
    assert a_mid < a_free and d_mid < d_free, (a_mid, a_free, d_mid, d_free)
    assert mid.converged
    res = sa.complete(atlas, part, init=init, pose_prior=(3.0, 2.0))
    assert _symmetric_distance(res.vertices, atlas.faces, target) < 1.5


def test_complete_noise_variance_from_the_model_error(fold):
    """``complete``'s default noise variance: ``COMPLETE_NOISE_FACTOR`` × the atlas's mean
    leave-one-out error variance (computed here by numpy from its training shapes), at least
    1; the default call equals the call with that value."""
    from shapeatlas.fitting import COMPLETE_NOISE_FACTOR, complete_noise_variance

    atlas, target, landmarks = fold
    shapes = atlas.aligned
    err = []
    for j in range(len(shapes)):
        rest = sa.ShapeModel.build(np.delete(shapes, j, axis=0))
        x = sa.procrustes(shapes[j], rest.mean, scaling=False).apply(shapes[j])
        err.append(((rest.reconstruct(x) - x) ** 2).sum(axis=1).mean() / 3.0)
    expected = COMPLETE_NOISE_FACTOR * float(np.mean(err))
    assert complete_noise_variance(atlas) == pytest.approx(expected, rel=1e-9)
    assert 100.0 < expected < 500.0, expected
    exact = sa.ShapeModel.build(sa.synth.femur_population(6, seed=2).meshes)
    assert complete_noise_variance(exact) == 1.0
    v = target.vertices
    half = v[v[:, 0] > v[:, 0].mean()]
    init = sa.procrustes(atlas.mean[atlas.landmark_vertices], landmarks, scaling=False)
    a = sa.complete(atlas, half, init=init, blend=False)
    b = sa.complete(atlas, half, init=init, blend=False, regularization=expected)
    np.testing.assert_allclose(a.vertices, b.vertices, rtol=0, atol=1e-6)
    assert a.extra["noise_variance"] == pytest.approx(expected, rel=1e-9)
    # the default call hands its error variance to the result; the explicit one computes
    # it on first access of vertex_std: the same uncertainty
    assert a._error_variance is not None and b._error_variance is None
    np.testing.assert_allclose(a.vertex_std, b.vertex_std, rtol=1e-6)


def test_pose_prior_bad_arguments(fold):
    atlas, target, _ = fold
    pts = target.vertices[::20]
    init = sa.SimilarityTransform.identity(3)
    with pytest.raises(TypeError, match="pose_prior"):
        sa.fit(atlas, pts, pose_prior=3.0)
    with pytest.raises(TypeError, match="pose_prior"):
        sa.fit(atlas, pts, pose_prior=(3.0, 2.0, 1.0))
    with pytest.raises(TypeError, match="pose_prior"):
        sa.fit(atlas, pts, pose_prior="3, 2")
    with pytest.raises(ValueError, match="pose_prior rotation"):
        sa.fit(atlas, pts, init=init, pose_prior=(0.0, 2.0))
    with pytest.raises(ValueError, match="pose_prior translation"):
        sa.fit(atlas, pts, init=init, pose_prior=(3.0, -2.0))
    with pytest.raises(ValueError, match="pose_prior translation"):
        sa.fit(atlas, pts, init=init, pose_prior=(3.0, np.nan))
    with pytest.raises(TypeError, match="pose_prior"):
        sa.fit(atlas, pts, pose_prior={"rotation": 3.0, "translation": 2.0})
    with pytest.raises(ValueError, match="optimizer"):
        sa.fit(atlas, pts, init=init, pose_prior=(3.0, 2.0), optimizer="powell")
    # a prior needs a start of known accuracy, not the default centroid start
    with pytest.raises(ValueError, match="init"):
        sa.fit(atlas, pts, pose_prior=(3.0, 2.0))


def test_landmarks_alone_posterior(fold):
    atlas, target, landmarks = fold
    lv = atlas.landmark_vertices
    to_model = sa.procrustes(landmarks, atlas.mean[lv], scaling=False)
    post = atlas.posterior(to_model.apply(landmarks), lv, noise_variance=4.0)
    d = _symmetric_distance(to_model.inverse().apply(post.mean), atlas.faces, target)
    # the posterior follows the landmarks (the mean does not) ...
    lm = to_model.apply(landmarks)
    assert (
        np.linalg.norm(post.mean[lv] - lm, axis=1).mean()
        < np.linalg.norm(atlas.mean[lv] - lm, axis=1).mean()
    )
    # ... and the whole surface stays within a few mm (10 hand-placed landmarks do not
    # beat the mean shape of 9 vertebrae on this fold: 1.53 mm against 1.36, BENCHMARKS.md)
    assert d < 2.5, d


def test_fit_to_points_and_landmarks_on_synthetic_femurs():
    pop = sa.synth.femur_population(10, seed=5)
    model = sa.ShapeModel.build(pop.meshes[1:])
    truth = pop.meshes[0]
    rot = sa.SimilarityTransform.from_matrix(
        trimesh.transformations.rotation_matrix(0.1, [0, 0, 1])
    )
    moved = rot.apply(truth.vertices) + [2.0, -1.0, 0.5]
    target = sa.Mesh(moved, truth.faces)
    res = sa.fit(model, target)
    assert res.distance["symmetric"]["mean"] < 0.1
    # points only (a cloud of the vertices), from the landmark pose
    idx = sa.farthest_point_sampling(model.mean, 8)
    res_p = sa.fit(model, moved, landmarks=(idx, moved[idx]))
    assert res_p.distance["target_to_model"]["mean"] < 0.1
    # rigid: no scale; None: the initial pose is kept
    rigid = sa.fit(model, target, pose="rigid")
    assert rigid.transform.scale == 1.0
    fixed = sa.fit(model, target, pose=None, init=res.transform)
    np.testing.assert_allclose(fixed.transform.matrix, res.transform.matrix)
    assert sa.fit(model, target, n_modes=2).beta.shape == (2,)
    # robust options run and agree on clean data
    for kw in ({"robust": "trimmed", "trim": 0.9}, {"robust": "huber"}):
        r = sa.fit(model, target, **kw)
        assert r.distance["symmetric"]["mean"] < 0.15, kw


def test_outliers_are_trimmed():
    pop = sa.synth.femur_population(10, seed=6)
    model = sa.ShapeModel.build(pop.meshes[1:])
    pts = np.asarray(pop.meshes[0].vertices)
    rng = np.random.default_rng(0)
    junk = pts.mean(axis=0) + rng.uniform(-60, 60, (len(pts) // 10, 3))
    cloud = np.vstack([pts, junk])
    plain = sa.fit(model, cloud, init=sa.SimilarityTransform.identity(3))
    trimmed = sa.fit(model, cloud, robust="trimmed", trim=0.85, init=plain.transform)
    err = lambda r: sa.Mesh(r.vertices, model.faces).closest_points(pts).distance.mean()  # noqa: E731
    assert err(trimmed) < err(plain)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"pose": "affine"}, ValueError, r"Expected `pose` to be 'similarity', 'rigid' or None"),
        ({"robust": "l1"}, ValueError, r"Expected `robust` to be None, 'trimmed' or 'huber'"),
        ({"refine": "tps"}, ValueError, r"Expected `refine` to be None, 'rbf' or 'nonrigid'"),
        ({"regularization": 0.0}, ValueError, r"Expected `regularization` to be a positive"),
        ({"robust": "trimmed", "trim": 1.5}, ValueError, r"Expected `trim` to be a fraction"),
        ({"n_modes": 0}, ValueError, r"Expected `n_modes` to be an integer >= 1"),
        ({"max_iter": 0}, ValueError, r"Expected `max_iter` to be an integer >= 1"),
        ({"optimizer": "adam"}, ValueError, r"Expected `optimizer` to be one of"),
        ({"landmarks": np.zeros((3, 3))}, ValueError, r"this model has no landmark vertices"),
        ({"landmarks": ([0, 1, 99999], np.zeros((3, 3)))}, ValueError, r"vertex indices in"),
        ({"landmarks": ([0, 1], np.zeros((3, 3)))}, ValueError, r"to have 2 points"),
        ({"init": "identity"}, TypeError, r"Expected `init` to be a 3D"),
    ],
)
def test_errors_name_the_argument(kwargs, exc, match):
    pop = sa.synth.femur_population(4, seed=1)
    model = sa.ShapeModel.build(pop.meshes)
    with pytest.raises(exc, match=match):
        sa.fit(model, pop.meshes[0], **kwargs)


def test_bad_targets_and_models():
    pop = sa.synth.femur_population(4, seed=1)
    model = sa.ShapeModel.build(pop.meshes)
    with pytest.raises(ValueError, match=r"Expected `target` to have at least 4 points"):
        sa.fit(model, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"`target` to contain only finite values"):
        sa.fit(model, np.full((10, 3), np.nan))
    with pytest.raises(ValueError, match=r"Expected `model` to be a surface model"):
        sa.fit(sa.ShapeModel.build(pop.vertices), pop.meshes[0])
    with pytest.raises(TypeError, match=r"Expected `model` to be a shapeatlas.ShapeModel"):
        sa.fit(pop.meshes[0], pop.meshes[0])
    with pytest.raises(ValueError, match=r"Expected a surface `target` for refine='nonrigid'"):
        sa.fit(model, pop.vertices[0], refine="nonrigid")


def test_cli_fit_writes_mesh_report_and_png(tmp_path, capsys):
    import json

    from shapeatlas.cli import main
    from shapeatlas.io import read_mesh, write_mesh

    pop = sa.synth.femur_population(8, seed=7)
    model = sa.ShapeModel.build(pop.meshes[1:])
    model_path = tmp_path / "femur.npz"
    model.save(model_path)
    scan = tmp_path / "scan.ply"
    moved = np.asarray(pop.meshes[0].vertices) + [1.0, 2.0, -1.0]
    write_mesh(scan, (moved, pop.meshes[0].faces))
    out = tmp_path / "fitted.ply"
    assert main(["fit", str(model_path), str(scan), "-o", str(out), "--refine", "rbf"]) == 0
    assert "mean distance" in capsys.readouterr().out
    fitted = read_mesh(out)
    assert np.asarray(fitted.vertices).shape == model.mean.shape
    report = json.loads((tmp_path / "fitted_fit.json").read_text())
    assert report["converged"] and report["refine"] == "rbf"
    assert report["noise_variance_mm2"] == 1.0
    assert report["distance_mm"]["symmetric"]["mean"] < 0.1
    assert len(report["beta"]) == model.n_modes
    assert (tmp_path / "fitted_fit.png").read_bytes()[:4] == b"\x89PNG"
    # part of the bone, completed
    part = tmp_path / "part.ply"
    keep = moved[:, 2] > np.median(moved[:, 2])
    trimesh.PointCloud(moved[keep]).export(part)
    out2 = tmp_path / "completed.ply"
    assert main(["fit", str(model_path), str(part), "-o", str(out2), "--partial"]) == 0
    rep2 = json.loads((tmp_path / "completed_fit.json").read_text())
    assert rep2["partial"] and rep2["distance_mm"]["target_to_model"]["mean"] < 0.5
    # complete's default for an exact synthetic model (no error): fit's 1
    assert rep2["noise_variance_mm2"] == sa.fitting.complete_noise_variance(model) == 1.0
    # a bad argument is an error message naming it, exit code 2
    assert main(["fit", str(model_path), str(scan), "-o", str(out), "--n-modes", "0"]) == 2
    assert "n_modes" in capsys.readouterr().err


def test_posterior_is_computed_on_access_and_survives_pickling():
    """``FitResult.posterior`` is the model conditioned on the fit's final correspondences,
    computed on first access; a pickled result (Dask) gives the same posterior."""
    import pickle

    pop = sa.synth.femur_population(10, seed=5)
    model = sa.ShapeModel.build(pop.meshes[1:])
    truth = pop.meshes[0].copy().apply_translation([1.0, -0.5, 0.2])
    points = np.asarray(truth.vertices)[::3]
    res = sa.fit(model, points)
    assert "posterior" not in res.__dict__  # not computed yet
    cv = res.extra["correspondence_vertices"]
    expected = model.posterior(
        res.extra["correspondence_points"], cv, noise_variance=1.0 / res.transform.scale**2
    )
    again = pickle.loads(pickle.dumps(res))
    np.testing.assert_allclose(res.posterior.mean, expected.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.posterior.variance, expected.variance, rtol=1e-12)
    assert res.posterior is res.posterior  # computed once
    np.testing.assert_allclose(again.posterior.mean, expected.mean, rtol=0, atol=1e-12)
    # the posterior is tighter than the prior where the fit observed the shape
    assert res.posterior.vertex_std()[cv].mean() < model.vertex_std()[cv].mean()
    # a point target has no model -> target distances (part of a surface says nothing there)
    assert set(res.distance) == {"target_to_model"}


def test_distances_are_computed_on_access_from_the_result_as_returned():
    """``FitResult.distance`` is computed on first access (the closest points on the faces
    around each target point's nearest fitted vertex, which here equal trimesh's exact
    ``closest_point``); changing the returned arrays afterwards does not change it, and a
    pickled result gives the same."""
    import pickle

    import trimesh

    pop = sa.synth.femur_population(10, seed=5)
    model = sa.ShapeModel.build(pop.meshes[1:])
    truth = pop.meshes[0].copy().apply_translation([1.0, -0.5, 0.2])
    res = sa.fit(model, truth)
    assert "distance" not in res.__dict__
    again = pickle.loads(pickle.dumps(res))
    fitted = trimesh.Trimesh(res.vertices.copy(), res.faces, process=False)
    res.vertices[:] += 100.0  # the statistics are of the result as it was returned
    d = res.distance
    assert set(d) == {"model_to_target", "target_to_model", "symmetric"}
    assert again.distance == d
    # oracle: trimesh's exact closest points, both ways
    _, back, _ = trimesh.proximity.closest_point(fitted, np.asarray(truth.vertices))
    _, fwd, _ = trimesh.proximity.closest_point(truth, np.asarray(fitted.vertices))
    assert d["target_to_model"]["mean"] == pytest.approx(back.mean(), rel=1e-6)
    assert d["model_to_target"]["hausdorff"] == pytest.approx(fwd.max(), rel=1e-6)
    assert d["symmetric"]["mean"] == pytest.approx(0.5 * (back.mean() + fwd.mean()), rel=1e-6)
