"""Reconstruction from calibrated X-rays (``shapeatlas.reconstruct``): contour extraction,
triangulation, and contour-based 2D/3D registration.

Real data: the left-out VerSe L1 vertebra of fold 0 (the atlas of the other 9), voxelized into
a CT-like phantom (cortical shell, cancellous bone, soft tissue), two DRRs (AP + lateral) with
Poisson noise; starts 10 mm / 10° away from the model's best pose. Distances are checked with
trimesh's closest points, not our BVH. Every fold is in ``benchmarks/bench_reconstruct.py``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")
Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def _symmetric_distance(vertices, faces, target):
    """Mean symmetric surface distance by trimesh."""
    fitted = trimesh.Trimesh(vertices, faces, process=False)
    true = trimesh.Trimesh(target.vertices, target.faces, process=False)
    a = trimesh.proximity.closest_point(true, vertices)[1]
    b = trimesh.proximity.closest_point(fitted, true.vertices)[1]
    return 0.5 * (a.mean() + b.mean())


def perturb(t: sa.SimilarityTransform, centre, seed: int, mm=10.0, deg=10.0):
    """``t`` followed by a rotation of ``deg`` about a random axis through ``centre`` and a
    shift of ``mm`` in a random direction."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    r = Rotation.from_rotvec(np.deg2rad(deg) * axis / np.linalg.norm(axis)).as_matrix()
    d = rng.normal(size=3)
    d *= mm / np.linalg.norm(d)
    return sa.SimilarityTransform(
        r @ t.rotation, t.scale, r @ (t.translation - centre) + centre + d
    )


def _ap_lateral(target: sa.Mesh):
    """The vertebra voxelized into a CT phantom, seen AP and lateral from a C-arm centred on
    it (256², 0.5 mm pixels): ``(views, noisy DRRs)``."""
    ct = sa.synth.ct_phantom(target, spacing=0.75)
    centre = target.vertices.mean(axis=0)
    views = [
        sa.View.from_c_arm(1000.0, 700.0, 0.5, (256, 256), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]
    images = [sa.synth.poisson_noise(sa.drr(ct, v), 1e4, seed=i) for i, v in enumerate(views)]
    return views, images


@pytest.fixture(scope="module")
def xrays(verse_fold0):
    atlas, target, landmarks = verse_fold0
    best = sa.fit(atlas, target).transform  # the model's best pose for this vertebra
    views, images = _ap_lateral(target)
    return atlas, target, landmarks, best, views, images


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_views_from_a_perturbed_start(xrays, seed):
    atlas, target, _, best, views, images = xrays
    centre = best.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
    init = perturb(best, centre, seed)
    start = _symmetric_distance(init.apply(atlas.mean.reshape(-1, 3)), atlas.faces, target)
    res = sa.reconstruct_from_xrays(atlas, images, views, init)
    d = _symmetric_distance(res.vertices, atlas.faces, target)
    # the threshold (seed 000 reports 2.21 mm); the model's own limit on this fold,
    # fitted to the whole true surface, is 1.08 mm
    assert d < 1.5, (start, d)
    assert start > 3.5
    assert res.converged and res.iterations < 40
    for c, rp, rm, u in zip(
        res.contours, res.residuals_px, res.residuals_mm, res.used, strict=True
    ):
        assert len(c) > 150 and len(rp) == len(c) == len(rm) == len(u)
        assert u.mean() > 0.5
        # the model's own misfit on this fold is ~1 mm, i.e. ~2–3 px
        assert np.median(rp[u]) < 3.0
    report = res.report()
    assert report["converged"] and len(report["views"]) == 2
    np.testing.assert_allclose(res.mesh.vertices, res.vertices)


def test_intensity_method_keeps_a_good_contour_fit(xrays):
    """method="intensity" on a start the contours already fit (fold 0): the DRR of the
    voxelized instance moves the pose a little and the contour fit again stays under the
    threshold; every round's registration is in the result."""
    atlas, target, _, best, views, images = xrays
    centre = best.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
    res = sa.reconstruct_from_xrays(
        atlas, images, views, perturb(best, centre, 0), method="intensity"
    )
    first = res.extra["contour_only"]
    (reg,) = res.extra["registrations"]
    assert _symmetric_distance(res.vertices, atlas.faces, target) < 1.5
    assert _symmetric_distance(first.vertices, atlas.faces, target) < 1.5
    # a correction of a few mm / degrees at most, from a start already near
    assert np.degrees(reg.transform.rotation_angle) < 5.0
    assert np.linalg.norm(reg.transform.apply(first.vertices) - first.vertices, axis=1).max() < 5
    assert res.extra["init"] is first.extra["init"]
    (entry,) = res.report()["registrations"]
    assert entry["evaluations"] == reg.evaluations and entry["rotation_deg"] < 5.0
    assert first.report()["registrations"] == []
    assert not res.extra["refused"] and not res.report()["correction_refused"]
    # a correction larger than max_correction is refused, with a warning: the contour fit
    with pytest.warns(UserWarning, match="max_correction"):
        small = sa.reconstruct_from_xrays(
            atlas, images, views, perturb(best, centre, 0), method="intensity", max_correction=1e-6
        )
    assert small.extra["refused"] and small.report()["correction_refused"]
    np.testing.assert_array_equal(small.vertices, small.extra["contour_only"].vertices)
    np.testing.assert_array_equal(small.vertices, first.vertices)


@pytest.fixture(scope="module")
def verse_fold041(data_dir):
    """Leave-one-out fold 041 of the VerSe vertebrae (the atlas of the other 9) with its
    AP + lateral DRRs, as ``xrays`` for fold 0: the fold where a start turned about the axis
    both views are square to ends in a wrong pose for the contour method."""
    from conftest import VERSE_SUBJECTS, require

    folder = data_dir / "verse-l1-vertebrae"
    meshes = [require(folder / "raw" / f"sub-verse{s}_segment_20.ply") for s in VERSE_SUBJECTS]
    atlas = sa.build_atlas(
        meshes[:-1],
        require(folder / "ref_20.ply"),
        require(folder / "ref_20.json"),
        [require(m.with_suffix(".json")) for m in meshes[:-1]],
        progress=False,
    )
    raw = trimesh.load(meshes[-1], process=False)
    target = sa.Mesh(raw.vertices, raw.faces)
    best = sa.fit(atlas, target).transform
    views, images = _ap_lateral(target)
    return atlas, target, best, views, images


def test_the_start_moved_onto_the_bone_mends_a_wrong_pose(verse_fold041):
    """Fold 041, the benchmark's start 1 (seed 901). Left where it is, the start's outline is
    pulled to the nearest edges and the fit ends turned ~12° about the vertical axis (2.8 mm
    on this machine). Moved onto the bone first (``centre_search``, the default: the shift of
    its projected mask to the best contrast in each view), the same fit is under the issue's
    threshold."""
    atlas, target, best, views, images = verse_fold041
    centre = best.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
    init = perturb(best, centre, 901)
    with warnings.catch_warnings():
        # the centred fit may still creep by > `tolerance` at 40 iterations (at ~1.4 mm)
        warnings.simplefilter("ignore", UserWarning)
        res = sa.reconstruct_from_xrays(atlas, images, views, init)
    kept = sa.reconstruct_from_xrays(atlas, images, views, init, centre_search=0.0)
    d = _symmetric_distance(res.vertices, atlas.faces, target)
    d_kept = _symmetric_distance(kept.vertices, atlas.faces, target)
    assert d < 1.5 < d_kept, (d, d_kept)
    np.testing.assert_array_equal(kept.extra["centring"], np.zeros(3))
    # the centring takes the start's centre from 10 mm to a few mm of the bone's
    moved = init.apply(atlas.mean.reshape(-1, 3)).mean(axis=0) + res.extra["centring"]
    before = np.linalg.norm(init.apply(atlas.mean.reshape(-1, 3)).mean(axis=0) - centre)
    assert np.linalg.norm(moved - centre) < 0.5 * before, before
    with pytest.raises(ValueError, match="centre_search"):
        sa.reconstruct_from_xrays(atlas, images, views, init, centre_search=-1.0)


def test_intensity_method_mends_a_turn_the_outlines_miss(verse_fold041):
    """Fold 041, the benchmark's start 1 (seed 901), left where it is (``centre_search=0``):
    the contour fit ends turned ~12° about the vertical axis (2.8 mm on this machine; the
    outlines in AP and lateral barely change with that turn); the DRR of the voxelized
    instance sees the pedicles and processes, and the contour fit from the corrected pose is
    under the issue's threshold."""
    atlas, target, best, views, images = verse_fold041
    centre = best.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
    init = perturb(best, centre, 901)
    res = sa.reconstruct_from_xrays(
        atlas, images, views, init, method="intensity", centre_search=0.0
    )
    contour = _symmetric_distance(res.extra["contour_only"].vertices, atlas.faces, target)
    d = _symmetric_distance(res.vertices, atlas.faces, target)
    assert d < 1.5, (contour, d)
    assert d < contour + 0.1, (contour, d)


def test_one_view_fits_its_own_projection(xrays):
    """One view leaves the depth and the shape along the beam to the prior: the outline in
    that view is matched, and the surface error is reported in BENCHMARKS.md."""
    atlas, target, _, best, views, images = xrays
    centre = best.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
    init = perturb(best, centre, 0, mm=5.0, deg=5.0)
    res = sa.reconstruct_from_xrays(atlas, images[:1], views[:1], init, pose="rigid")
    assert np.isfinite(res.vertices).all()
    assert np.median(res.residuals_px[0][res.used[0]]) < 3.0
    # the projection of the result covers the true projection
    a = sa.project_mask(res.mesh, views[0])
    b = sa.project_mask(target, views[0])
    assert (a & b).sum() / (a | b).sum() > 0.85


def _polyline_distance(points, polylines):
    """Distance of each point to the nearest segment of closed polylines."""
    segs = []
    for p in polylines:
        q = np.vstack([p, p[:1]])
        segs.append(np.stack([q[:-1], q[1:]], axis=1))
    s = np.concatenate(segs)  # (S, 2, 2)
    a, b = s[:, 0], s[:, 1]
    ab = b - a
    t = np.einsum("psk,sk->ps", points[:, None, :] - a[None], ab) / np.maximum(
        np.einsum("sk,sk->s", ab, ab), 1e-12
    )
    t = np.clip(t, 0, 1)
    closest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def test_lbp_contour_beats_the_nearest_edge_under_clutter(xrays):
    """A second bone (a rod) overlapping the vertebra, and noise: the contour extracted by
    belief propagation stays closer to the true outline than the nearest Canny edge along
    each node's normal (the baseline)."""
    feature = pytest.importorskip("skimage.feature")
    atlas, target, _, best, views, _ = xrays
    view = views[0]
    ct = sa.synth.ct_phantom(target, spacing=0.75, tissue_hu=-1000.0)
    rod = trimesh.creation.cylinder(radius=6.0, height=160.0)
    rod.apply_transform(trimesh.transformations.rotation_matrix(np.deg2rad(70), [0, 1, 0]))
    rod.apply_translation(target.vertices.mean(axis=0) + [0.0, 30.0, -8.0])
    rod_ct = sa.synth.ct_phantom(rod, spacing=0.75, tissue_hu=-1000.0)
    line = sa.drr(ct, view) + sa.drr(rod_ct, view)
    image = sa.synth.poisson_noise(line, 2e3, seed=3)
    truth = [c.points for c in sa.silhouette(target, view, outer_only=True) if len(c) > 20]
    edges = feature.canny(image, sigma=1.5)
    offs = np.arange(-12.0, 12.5, 0.5)
    # the template: the model's best fit, moved by 2 mm, and 7 copies moved by σ = 0.05 mm more
    # per axis: one template's mean moves over 3.3-4.0 px with such a jitter (the few nodes
    # that lock onto the rod's edge come and go), so the comparison is over the 8
    rng = np.random.default_rng(0)
    lbp, nearest = [], []
    for k in range(8):
        jitter = 0.05 * rng.normal(size=3) if k else np.zeros(3)
        moved = best.apply(atlas.mean.reshape(-1, 3)) + [2.0, 0.0, 1.5] + jitter
        template = sa.silhouette(sa.Mesh(moved, atlas.faces), view, outer_only=True)
        e = sa.extract_contour(image, view, template, n_nodes=200, search=12.0)
        lbp.append(_polyline_distance(e.points, truth))
        # baseline: the Canny edge nearest the node along its normal, within the same search
        base = []
        for c, n in zip(e.template, e.normals, strict=True):
            q = np.rint(c[None] + offs[:, None] * n[None]).astype(int)
            ok = (q[:, 0] >= 0) & (q[:, 0] < view.width) & (q[:, 1] >= 0)
            ok &= q[:, 1] < view.height
            hit = np.zeros(len(q), bool)
            hit[ok] = edges[q[ok, 1], q[ok, 0]]
            if hit.any():
                base.append(c + offs[np.argmin(np.where(hit, np.abs(offs), np.inf))] * n)
            else:
                base.append(c)
        nearest.append(_polyline_distance(np.array(base), truth))
        assert e.confidence.min() >= 0 and e.confidence.max() <= 1
    lbp_mean, near_mean = np.mean([d.mean() for d in lbp]), np.mean([d.mean() for d in nearest])
    lbp_med = np.mean([np.median(d) for d in lbp])
    near_med = np.mean([np.median(d) for d in nearest])
    lbp_2, near_2 = (
        np.mean([(d < 2.0).mean() for d in lbp]),
        np.mean([(d < 2.0).mean() for d in nearest]),
    )
    # one template: 2.97 px against 4.04 (medians 1.00 and 1.17) when this test was written
    # (Intel Xeon with AVX-512); 3.86 against 4.06 (medians 1.28 / 1.28) on an AMD EPYC without
    # it. Over the 8 templates on the EPYC: means 3.7 / 4.1 px, medians 1.3 / 1.3, within 2 px
    # 61 % / 58 % (measured there only). The LBP contour has fewer gross errors (the mean: the
    # rod's edges attract fewer of its nodes) and more nodes within 2 px; its median is
    # asserted no more than 0.05 px worse (1.32 against 1.34 here: a tie).
    assert lbp_mean < 0.95 * near_mean, (lbp_mean, near_mean)
    assert lbp_2 > near_2, (lbp_2, near_2)
    assert lbp_med < near_med + 0.05, (lbp_med, near_med)


def test_landmarks_on_two_views_initialize_the_pose(xrays):
    atlas, target, landmarks, best, views, images = xrays
    rng = np.random.default_rng(0)
    pixels = [v.project(landmarks) + rng.normal(scale=0.5, size=(len(landmarks), 2)) for v in views]
    tri = sa.triangulate(pixels, views)
    assert np.abs(tri - landmarks).max() < 1.0
    init = sa.initialize_from_landmarks(atlas, atlas.landmark_vertices, pixels, views, scaling=True)
    res = sa.reconstruct_from_xrays(atlas, images, views, init)
    assert _symmetric_distance(res.vertices, atlas.faces, target) < 1.5


def test_default_start_and_a_synthetic_femur():
    """With no ``init``, the mean starts where the views' central rays meet."""
    pop = sa.synth.femur_population(12, seed=3)
    model = sa.ShapeModel.build(pop.meshes[1:])
    truth = pop.meshes[0]
    views = [
        sa.View.from_c_arm(
            1000.0, 700.0, 1.0, (300, 300), primary_angle=a, isocenter=truth.vertices.mean(axis=0)
        )
        for a in (0.0, 90.0)
    ]
    images = [sa.project_mask(truth, v).astype(float) for v in views]
    res = sa.reconstruct_from_xrays(model, images, views)
    assert res.converged
    true = sa.Mesh(truth.vertices, truth.faces)
    assert _symmetric_distance(res.vertices, model.faces, true) < 0.5
    # several starts: the kept one has the lowest score, and is as good here
    multi = sa.reconstruct_from_xrays(model, images, views, n_starts=3)
    scores = multi.extra["start_scores"]
    assert len(scores) == 3 and all(s is not None for s in scores)
    assert scores[multi.extra["start"]] == min(scores)
    assert multi.report()["start"] == multi.extra["start"]
    assert _symmetric_distance(multi.vertices, model.faces, true) < 0.5


@pytest.fixture(scope="module")
def small():
    pop = sa.synth.femur_population(6, seed=1)
    model = sa.ShapeModel.build(pop.meshes)
    c = pop.meshes[0].vertices.mean(axis=0)
    views = [
        sa.View.from_c_arm(1000.0, 700.0, 1.0, (200, 200), primary_angle=a, isocenter=c)
        for a in (0.0, 90.0)
    ]
    images = [sa.project_mask(pop.meshes[0], v).astype(float) for v in views]
    return model, views, images


def test_errors_name_the_argument(small):
    model, views, images = small
    with pytest.raises(ValueError, match="one image per view"):
        sa.reconstruct_from_xrays(model, images[:1], views)
    with pytest.raises(ValueError, match=r"images\[1\]"):
        sa.reconstruct_from_xrays(model, [images[0], images[1][:100]], views)
    bad = images[0].copy()
    bad[5, 7] = np.nan
    with pytest.raises(ValueError, match=r"images\[0\].*finite"):
        sa.reconstruct_from_xrays(model, [bad, images[1]], views)
    with pytest.raises(ValueError, match="one view does not fix the depth"):
        sa.reconstruct_from_xrays(model, images[:1], views[:1])
    far = sa.SimilarityTransform(np.eye(3), 1.0, [0.0, -5000.0, 0.0])
    with pytest.raises(ValueError, match="`init`.*sees the model"):
        sa.reconstruct_from_xrays(model, images, views, far)
    with pytest.raises(ValueError, match="method"):
        sa.reconstruct_from_xrays(model, images, views, method="drr")
    with pytest.raises(ValueError, match="`pose`.*method='intensity'"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", pose=None)
    with pytest.raises(ValueError, match="similarity"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", similarity="mi")
    with pytest.raises(ValueError, match="levels"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", levels=())
    with pytest.raises(ValueError, match="rounds"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", rounds=0)
    with pytest.raises(ValueError, match="density"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", density=(1.0, 2.0))
    with pytest.raises(ValueError, match="max_correction"):
        sa.reconstruct_from_xrays(model, images, views, method="intensity", max_correction=0.0)
    with pytest.raises(ValueError, match="density.*thickness"):
        sa.reconstruct_from_xrays(
            model, images, views, method="intensity", density=(1000.0, 300.0, 0.0)
        )
    with pytest.raises(ValueError, match="polarity"):
        sa.reconstruct_from_xrays(model, images, views, polarity="up")
    with pytest.raises(ValueError, match="search"):
        sa.reconstruct_from_xrays(model, images, views, search=-1.0)
    with pytest.raises(TypeError, match="View"):
        sa.reconstruct_from_xrays(model, images, [views[0], "b"])
    with pytest.raises(ValueError, match="surface model"):
        sa.reconstruct_from_xrays(
            sa.ShapeModel.build(np.random.default_rng(0).random((5, 4, 3))), images, views
        )
    blank = [np.zeros(v.shape) for v in views]
    with pytest.raises(ValueError, match="confident contour points"):
        sa.reconstruct_from_xrays(model, blank, views)
    with pytest.raises(ValueError, match="parallel"):
        sa.triangulate([[[10.0, 10.0]], [[10.0, 10.0]]], [views[0], views[0]])
    with pytest.raises(ValueError, match="one .* per view"):
        sa.triangulate([[[10.0, 10.0]]], views)
    with pytest.raises(TypeError, match="Contour"):
        sa.extract_contour(images[0], views[0], ["not a contour"])
    with pytest.raises(ValueError, match="image"):
        sa.extract_contour(images[0][:10], views[0], [])


def test_ct_phantom_into_a_ct_keeps_the_ct_outside_the_bone():
    ball = trimesh.creation.icosphere(3, radius=8.0)
    ball.apply_translation([3.0, -2.0, 1.0])
    rng = np.random.default_rng(0)
    ct = sa.Volume(rng.normal(size=(30, 28, 26)) * 50.0, (1.0, 1.2, 1.5), (-14.0, -17.0, -18.0))
    out = sa.synth.ct_phantom(ball, into=ct, shell=1.5)
    assert out.shape == ct.shape and np.allclose(out.origin, ct.origin)
    inside = sa.Mesh(ball.vertices, ball.faces).signed_distance(ct.voxel_centres()) <= 0
    inside = inside.reshape(ct.shape)
    data = np.asarray(out.data)
    np.testing.assert_allclose(data[~inside], np.asarray(ct.data, dtype=np.float32)[~inside])
    assert set(np.unique(data[inside])) <= {250.0, 1200.0}
    assert (data[inside] == 1200.0).any() and (data[inside] == 250.0).any()
    with pytest.raises(ValueError, match="no overlap"):
        sa.synth.ct_phantom(ball.copy().apply_translation([500.0, 0, 0]), into=ct)
    with pytest.raises(TypeError, match="into"):
        sa.synth.ct_phantom(ball, into=np.zeros((3, 3, 3)))


def test_cli_reconstruct_writes_mesh_report_and_overlays(tmp_path, capsys):
    """``shapeatlas reconstruct``: views as JSON, images as PNG and .npy, an atlas file."""
    import json

    from skimage import io as skio

    from shapeatlas.cli import main

    pop = sa.synth.femur_population(8, seed=2)
    model = sa.ShapeModel.build(pop.meshes[1:])
    atlas_path = tmp_path / "atlas.npz"
    model.save(atlas_path)
    truth = pop.meshes[0]
    c = truth.vertices.mean(axis=0)
    args = ["reconstruct", str(atlas_path)]
    for i, a in enumerate((0.0, 90.0)):
        v = sa.View.from_c_arm(1000.0, 700.0, 1.0, (240, 240), primary_angle=a, isocenter=c)
        v.to_json(tmp_path / f"v{i}.json")
        img = sa.project_mask(truth, v).astype(float)
        if i == 0:
            skio.imsave(
                tmp_path / "ap.png", (img * 200 + 20).astype(np.uint8), check_contrast=False
            )
            args += ["--view", str(tmp_path / "v0.json"), "--image", str(tmp_path / "ap.png")]
        else:
            np.save(tmp_path / "lat.npy", img)
            args += ["--view", str(tmp_path / "v1.json"), "--image", str(tmp_path / "lat.npy")]
    out = tmp_path / "bone.ply"
    assert main([*args, "-o", str(out)]) == 0
    assert "reconstructed in" in capsys.readouterr().out
    report = json.loads((tmp_path / "bone_reconstruct.json").read_text())
    assert report["converged"] and len(report["views"]) == 2
    assert (tmp_path / "bone_ap.png").stat().st_size > 0
    assert (tmp_path / "bone_lat.png").stat().st_size > 0
    mesh = trimesh.load(out, process=False)
    d = sa.Mesh(truth.vertices, truth.faces).closest_points(mesh.vertices).distance
    assert d.mean() < 1.0
    # the pose refined by the DRR of the voxelized instance, then the contours again
    assert main([*args, "-o", str(out), "--method", "intensity"]) == 0
    report = json.loads((tmp_path / "bone_reconstruct.json").read_text())
    assert len(report["registrations"]) == 1 and report["registrations"][0]["evaluations"]
    mesh = trimesh.load(out, process=False)
    d = sa.Mesh(truth.vertices, truth.faces).closest_points(mesh.vertices).distance
    assert d.mean() < 1.0
    # mismatched counts: an error naming the options, exit status 2
    assert (
        main(
            [
                "reconstruct",
                str(atlas_path),
                "--view",
                str(tmp_path / "v0.json"),
                "-o",
                str(out),
                "--image",
                str(tmp_path / "ap.png"),
                "--image",
                str(tmp_path / "lat.npy"),
            ]
        )
        == 2
    )
    assert "--image per --view" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [1, 4])
def test_synthetic_femur_from_noisy_drrs_converges(seed):
    """A femur's outer contour crosses itself in the AP view (head, neck and trochanter):
    the nodes are oriented by the projected surface normals, not the loop's area, which used
    to flip every other iteration on this femur (seed 4: no convergence, 1.18 mm)."""
    pop = sa.synth.femur_population(12, seed=seed)
    model = sa.ShapeModel.build(pop.meshes[1:])
    patient = pop.meshes[0]
    c = patient.vertices.mean(axis=0)
    views = [
        sa.View.from_c_arm(1000, 700, 1.2, (256, 256), primary_angle=a, isocenter=c)
        for a in (0.0, 90.0)
    ]
    ct = sa.synth.ct_phantom(patient, spacing=2.0, margin=40.0)
    images = [sa.synth.poisson_noise(sa.drr(ct, v), 1e4, seed=i) for i, v in enumerate(views)]
    res = sa.reconstruct_from_xrays(model, images, views)
    assert res.converged
    d = sa.Mesh(patient.vertices, patient.faces).closest_points(res.vertices).distance
    assert d.mean() < 0.5
