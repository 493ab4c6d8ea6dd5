"""Body model (issue 12 §2–§7): the SMPL skeleton, skinning and posing, template fitting to
noisy depth scans of the posed SMPL woman with the SMPL man as template (ground truth: the
shared topology), laser-spot position specification, and bad input.

Thresholds are issue 12's: front + back, posed target: mean surface distance < 2.42 mm and
mean vertex correspondence error < 15 mm; without the skeleton initialization visibly worse;
spots on 20 visible points located within 5 mm and named by the right reference.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas.body import Skeleton, rotation

trimesh = pytest.importorskip("trimesh")

CENTRE = np.array([0.0, 0.85, 0.0])


def _load(data_dir, who):
    path = require(data_dir / "body-templates-odedstein" / "human" / f"human_{who}.obj")
    m = trimesh.load(path, process=False, force="mesh")
    return sa.Mesh(np.asarray(m.vertices), np.asarray(m.faces))


@pytest.fixture(scope="module")
def man(data_dir):
    return _load(data_dir, "man")


@pytest.fixture(scope="module")
def woman(data_dir):
    return _load(data_dir, "woman")


@pytest.fixture(scope="module")
def posed(woman):
    return Skeleton.smpl(woman).pose(woman, sa.body.example_pose())


def _cameras():
    # portrait Kinects 1.6 m in front of and behind the body (the whole body in view)
    return [
        sa.DepthCamera.looking_at(eye=CENTRE + [0, 0, s * 1.6], target=CENTRE, up=(1, 0, 0))
        for s in (1.0, -1.0)
    ]


@pytest.fixture(scope="module")
def scans(posed):
    cams = _cameras()
    depths = [c.scan(posed.mesh, seed=i) for i, c in enumerate(cams)]
    return cams, depths


@pytest.fixture(scope="module")
def sensor_joints(posed):
    # a sensor's joints: the target's own, 2 cm off (Kinect)
    return posed.skeleton.with_noise(0.02, seed=1)


def _errors(fitted, target):
    surface = target.closest_points(fitted.vertices).distance.mean()
    correspondence = np.linalg.norm(fitted.vertices - target.vertices, axis=1).mean()
    return 1000 * surface, 1000 * correspondence


@pytest.fixture(scope="module")
def front_back(man, posed, scans, sensor_joints):
    cams, depths = scans
    scan = sa.body.scan_mesh(cams, depths)
    return scan, sa.body.fit(man, scan, Skeleton.smpl(man), sensor_joints)


# ------------------------------------------------------------------------------ skeleton


def test_smpl_skeleton_has_kinect_joints_in_place(man, woman):
    s = Skeleton.smpl(man)
    assert len(s) == 20 and s.bones.shape == (19, 2)
    assert s.parents[s.index("hip_center")] == -1
    # on the body, in anatomical order (y up)
    y = {n: s[n][1] for n in s.names}
    assert y["ankle_left"] < y["knee_left"] < y["hip_left"] < y["hip_center"] < y["spine"]
    assert y["spine"] < y["shoulder_center"] < y["head"]
    assert s["hand_left"][0] > s["wrist_left"][0] > s["elbow_left"][0] > s["shoulder_left"][0] > 0
    assert man.contains(s.joints).all(), "every joint lies inside the body"
    # the same definition on the woman: the joints of her body
    w = Skeleton.smpl(woman)
    assert woman.contains(w.joints).all()
    assert w["head"][1] < s["head"][1]  # she is shorter
    # rings survive a Loop subdivision (the first V vertices are the originals)
    sub = Skeleton.smpl(man.subdivide())
    assert np.abs(sub.joints - s.joints).max() < 0.02


def test_landmarks_are_on_the_surface_and_named(woman):
    lm = sa.body.smpl_landmarks(woman)
    assert len(lm) == 20 and {"nose", "navel", "patella_left", "heel_right"} <= set(lm)
    d = woman.closest_points(np.stack(list(lm.values()))).distance
    assert d.max() < 1e-9
    assert lm["nose"][1] > lm["navel"][1] > lm["patella_left"][1] > lm["heel_left"][1]
    assert lm["nipple_left"][0] > 0 > lm["nipple_right"][0]


def test_skinning_weights_are_normalized_and_local(man):
    s = Skeleton.smpl(man)
    w = s.weights(man)
    assert w.shape == (len(man.vertices), 19)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    assert (w >= 0).all()
    b = [s.names[j] for j in s.bones[:, 1]]
    v = man.vertices
    # fingertips go with the hand, the crown with the head, toes with the foot
    assert w[np.argmax(v[:, 0]), b.index("hand_left")] > 0.99
    assert w[np.argmax(v[:, 1]), b.index("head")] > 0.99
    # the side of the chest stays on the spine, not on the upper arm next to it
    chest = np.nonzero(
        (np.abs(v[:, 0]) > 0.15) & (np.abs(v[:, 0]) < 0.18) & (np.abs(v[:, 1] - 1.25) < 0.03)
    )[0]
    assert len(chest) > 0
    arm = [b.index("elbow_left"), b.index("elbow_right")]
    assert w[chest][:, arm].max() < 0.05
    # the weights blend across a joint: near the elbow both bones share the vertex
    elbow = np.argmin(np.linalg.norm(v - s["elbow_left"] - [0, 0.04, 0], axis=1))
    row = w[elbow, [b.index("elbow_left"), b.index("wrist_left")]]
    assert row.min() > 0.1, row


def test_pose_is_forward_kinematics_by_lbs(man):
    s = Skeleton.smpl(man)
    rest = s.pose(man, {})
    np.testing.assert_allclose(rest.mesh.vertices, man.vertices, atol=1e-12)
    np.testing.assert_allclose(rest.skeleton.joints, s.joints, atol=1e-12)
    r = rotation((0, 0, 1), -90.0)
    out = s.pose(man, {"shoulder_left": r})
    j = out.skeleton
    # the elbow and wrist turn about the shoulder; the shoulder itself and the other side stay
    for n in ("elbow_left", "wrist_left", "hand_left"):
        np.testing.assert_allclose(
            j[n], s["shoulder_left"] + r @ (s[n] - s["shoulder_left"]), atol=1e-12
        )
    for n in ("shoulder_left", "elbow_right", "knee_left", "head"):
        np.testing.assert_allclose(j[n], s[n], atol=1e-12)
    # the arm hangs down: the hand below the shoulder by the arm's length
    arm = np.linalg.norm(s["hand_left"] - s["shoulder_left"])
    assert j["hand_left"][1] == pytest.approx(s["shoulder_left"][1] - arm, abs=0.05)
    # vertices weighted wholly to the bones past the shoulder move rigidly with the arm
    w = s.weights(man)
    b = [s.names[k] for k in s.bones[:, 1]]
    arm_w = w[:, [b.index(n) for n in ("elbow_left", "wrist_left", "hand_left")]].sum(axis=1)
    k = np.nonzero(arm_w > 1 - 1e-12)[0]
    assert len(k) > 500
    want = s["shoulder_left"] + (man.vertices[k] - s["shoulder_left"]) @ r.T
    np.testing.assert_allclose(out.mesh.vertices[k], want, atol=1e-9)
    # rotation vectors and arrays mean the same
    rv = np.zeros((20, 3))
    rv[s.index("shoulder_left")] = [0, 0, -np.pi / 2]
    np.testing.assert_allclose(s.pose(man, rv).mesh.vertices, out.mesh.vertices, atol=1e-9)


def test_bone_transforms_recover_a_pose(woman, posed):
    """The seed's per-bone maps from the rest skeleton to the posed one carry the rest body
    close to the posed body (exact joints: what is left is the twist of the leaf bones)."""
    s = Skeleton.smpl(woman)
    t = s.bone_transforms(posed.skeleton)
    assert t.shape == (19, 3, 4)
    deformed = s.deform(woman, posed.skeleton)
    err = np.linalg.norm(deformed.vertices - posed.mesh.vertices, axis=1)
    assert 1000 * err.mean() < 10.0, 1000 * err.mean()
    # a rigid motion of the whole skeleton is reproduced exactly
    r = rotation((0.3, 1, 0.2), 70.0)
    moved = s.with_joints(s.joints @ r.T + [1.0, 2.0, 3.0])
    d = s.deform(woman, moved)
    np.testing.assert_allclose(d.vertices, woman.vertices @ r.T + [1.0, 2.0, 3.0], atol=1e-9)


def test_skeleton_is_picklable_and_immutable(man):
    s = Skeleton.smpl(man)
    t = pickle.loads(pickle.dumps(s))
    np.testing.assert_array_equal(t.joints, s.joints)
    assert t.names == s.names and t.rings is not None
    with pytest.raises(ValueError):
        s.joints[0, 0] = 1.0


# ------------------------------------------------------------------------------ depth mesh


def _on_triangle(camera, depth):
    """Indices (into ``camera.points(depth)``) of the valid pixels on a triangle: a numpy
    oracle of the triangulation rule (2 × 2 blocks, max/min depth − 1 <= 0.02)."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    h, w = d.shape
    used = np.zeros((h, w), bool)
    a, b, c, e = d[:-1, :-1], d[:-1, 1:], d[1:, :-1], d[1:, 1:]
    for tri, cells in (
        ((a, c, b), ((0, 0), (1, 0), (0, 1))),
        ((b, c, e), ((0, 1), (1, 0), (1, 1))),
    ):
        z = np.stack(tri)
        ok = np.isfinite(z).all(axis=0)
        with np.errstate(invalid="ignore"):
            ok &= z.max(axis=0) / z.min(axis=0) - 1 <= 0.02
        for dr, dc in cells:
            used[dr : dr + h - 1, dc : dc + w - 1] |= ok
    valid = np.isfinite(d)
    return np.nonzero(used[valid])[0]


def test_depth_mesh_is_the_scan_surface(posed, scans):
    cams, depths = scans
    m = cams[0].mesh(depths[0])
    pts = cams[0].points(depths[0])
    # its vertices are the scan's points (those on a triangle), in the same order
    assert 0.95 * len(pts) < len(m.vertices) <= len(pts)
    np.testing.assert_allclose(
        m.vertices, pts[np.isin(np.arange(len(pts)), _on_triangle(cams[0], depths[0]))]
    )
    on = posed.mesh.closest_points(m.vertices).distance
    assert np.median(on) < 0.005  # sensor noise, metres
    # it faces the camera
    n = m.face_normals
    to_cam = cams[0].centre - m.vertices[m.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", n, to_cam) > 0).mean() > 0.99
    # the occlusion edges are cut: no triangle spans the gap between an arm and the torso
    lengths = np.linalg.norm(m.vertices[m.faces[:, 0]] - m.vertices[m.faces[:, 1]], axis=1)
    assert lengths.max() < 0.04


# ------------------------------------------------------------------------------ fitting


def test_front_back_fit_of_the_posed_woman(front_back, posed):
    scan, fit = front_back
    surface, correspondence = _errors(fit.fitted, posed.mesh)
    print(f"front+back posed: surface {surface:.2f} mm, correspondence {correspondence:.1f} mm")
    assert surface < 2.42
    assert correspondence < 15.0
    names = [s.name for s in fit.stages]
    assert names == ["initial", "reinitialized", "nonrigid", "subdivided"]
    # every stage brings the surface closer to the scan
    d = [s.scan_to_surface for s in fit.stages[:3]]
    assert d[0] > d[1] > d[2]
    # Loop subdivision: four times the faces, same shape
    assert len(fit.faces) == 4 * len(fit.fitted.faces)
    assert fit.stage("subdivided").scan_to_surface < 1.2 * fit.stage("nonrigid").scan_to_surface
    # the fitted skeleton is the target's, closer than the sensor's
    err = np.linalg.norm(fit.skeleton.joints - posed.skeleton.joints, axis=1).mean()
    assert err < 0.012


def test_coarse_levels_keep_the_errors(man, posed, front_back, sensor_joints):
    """The default fit runs the re-initialization rounds and the stiff levels on the coarse
    SMPL mesh; with ``coarse=False`` everything runs on the template: both meet the issue's
    bounds, within 0.2 mm / 2 mm of each other."""
    scan, fit = front_back
    fine = sa.body.fit(man, scan, Skeleton.smpl(man), sensor_joints, coarse=False)
    s0, c0 = _errors(fit.fitted, posed.mesh)
    s1, c1 = _errors(fine.fitted, posed.mesh)
    print(f"coarse levels: {s0:.2f} mm / {c0:.1f} mm; template only: {s1:.2f} mm / {c1:.1f} mm")
    assert s1 < 2.42 and c1 < 15.0
    assert abs(s0 - s1) < 0.2 and abs(c0 - c1) < 2.0
    # the default did take the coarse levels: another fit
    assert np.abs(np.asarray(fit.fitted.vertices) - fine.fitted.vertices).max() > 1e-3


def test_smpl_coarse_maps(man, woman):
    """The coarse SMPL mesh: its vertices lie on any SMPL-topology surface (barycentric on its
    faces), its faces index them, and carrying a mesh's coarse vertices back reproduces the
    mesh within the decimation's error; a constant displacement is carried exactly."""
    from shapeatlas.body.fit import _smpl_coarse

    c = _smpl_coarse()
    for body in (man, woman):
        v = np.asarray(body.vertices)
        cv = c.down(v)
        assert cv.shape == (3002, 3) and c.faces.max() == len(cv) - 1
        assert sa.Mesh(cv, c.faces).is_watertight
        assert c.fits(np.asarray(body.faces))
        assert body.closest_points(cv).distance.max() < 1e-5
        back = c.up(cv)
        err = np.linalg.norm(back - v, axis=1)
        assert err.mean() < 1e-3 and err.max() < 0.02, (err.mean(), err.max())
    shift = np.full((3002, 3), [0.1, -0.2, 0.3])
    np.testing.assert_allclose(c.up(shift), np.full((6890, 3), [0.1, -0.2, 0.3]), atol=1e-6)


def test_front_back_fit_to_the_scan_points(man, posed, scans, sensor_joints):
    """The scan as points (no triangles: nearest points, normals estimated and turned away
    from the sensor skeleton's bones): close to the fit to the triangulated scan."""
    cams, depths = scans
    points = sa.body.merge_scans(cams, depths)
    fit = sa.body.fit(man, points, Skeleton.smpl(man), sensor_joints, subdivide=0)
    surface, correspondence = _errors(fit.fitted, posed.mesh)
    print(
        f"front+back posed, points: surface {surface:.2f} mm, correspondence {correspondence:.1f} mm"
    )
    assert surface < 2.42
    assert correspondence < 20.0


def test_nonrigid_icp_to_a_point_cloud():
    """A sphere onto the points of an ellipsoid with their exact normals."""
    sphere = trimesh.creation.icosphere(3, radius=10.0)
    e = trimesh.creation.icosphere(4, radius=1.0)
    axes = np.array([13.0, 8.0, 11.0])
    pts = e.vertices * axes
    normals = e.vertices / axes**2
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    res = sa.nonrigid_icp(sphere, pts, target_normals=normals)
    # the fitted vertices lie on the ellipsoid: |v / axes| = 1
    r = np.linalg.norm(res.vertices / axes, axis=1)
    assert np.abs(r - 1).max() < 0.02, np.abs(r - 1).max()
    # normals estimated from the cloud (turned away from its centre) do as well
    est = sa.nonrigid_icp(sphere, pts)
    assert np.abs(np.linalg.norm(est.vertices / axes, axis=1) - 1).max() < 0.02
    est_n = sa.spatial.estimate_normals(pts, outward_from=np.zeros(3))
    assert np.einsum("ij,ij->i", est_n, normals).min() > 0.95  # the ellipsoid's own, outwards
    with pytest.raises(ValueError, match="target_normals"):
        sa.nonrigid_icp(sphere, pts, target_normals=normals[:10])
    with pytest.raises(ValueError, match="target_normals"):
        sa.nonrigid_icp(sphere, sphere, target_normals=normals)


def test_without_skeleton_initialization_the_fit_is_worse(man, posed, front_back, sensor_joints):
    scan, fit = front_back
    plain = sa.body.fit(man, scan, Skeleton.smpl(man), sensor_joints, initialize=False, subdivide=0)
    s0, c0 = _errors(fit.fitted, posed.mesh)
    s1, c1 = _errors(plain.fitted, posed.mesh)
    print(f"without initialization: surface {s1:.2f} mm, correspondence {c1:.1f} mm")
    assert [s.name for s in plain.stages] == ["initial", "nonrigid"]
    assert c1 > 3 * c0 and s1 > s0


def test_front_view_only_fit(man, posed, scans, sensor_joints):
    cams, depths = scans
    scan = cams[0].mesh(depths[0])
    fit = sa.body.fit(man, scan, Skeleton.smpl(man), sensor_joints, subdivide=0)
    v, t = fit.fitted.vertices, posed.mesh.vertices
    # visible: template vertices whose true position faces the camera
    normals = posed.mesh.vertex_normals
    visible = np.einsum("ij,ij->i", normals, cams[0].centre - t) > 0
    d = posed.mesh.closest_points(v).distance
    c = np.linalg.norm(v - t, axis=1)
    print(
        f"front only: visible surface {1000 * d[visible].mean():.2f} mm, correspondence "
        f"{1000 * c[visible].mean():.1f} mm; hidden {1000 * d[~visible].mean():.2f} mm, "
        f"{1000 * c[~visible].mean():.1f} mm"
    )
    assert 1000 * d[visible].mean() < 3.0
    assert 1000 * c[visible].mean() < 30.0
    # the hidden side comes from the template and the skeleton: worse, but a body
    assert 1000 * d[~visible].mean() < 25.0
    assert fit.stage("nonrigid").matched < 0.8  # the back found no match


# ------------------------------------------------------------------------------ locate


def _spot_frames(camera, pixels, shape_image):
    """A background frame and one frame per spot: a red Gaussian (σ 1.2 px) at each sub-pixel
    position on a grey image of the body."""
    h, w = camera.shape
    rows, cols = np.mgrid[0:h, 0:w]
    base = np.stack([shape_image] * 3, axis=-1)
    frames = [base.copy()]
    for r, c in pixels:
        g = np.exp(-((rows - r) ** 2 + (cols - c) ** 2) / (2 * 1.2**2))
        f = base.copy()
        f[..., 0] = np.clip(f[..., 0] + 200 * g, 0, 255)
        f[..., 1] = np.clip(f[..., 1] - 60 * g, 0, 255)
        f[..., 2] = np.clip(f[..., 2] - 60 * g, 0, 255)
        frames.append(f.astype(np.uint8))
    frames[0] = frames[0].astype(np.uint8)
    return frames


def test_locate_laser_spots_on_the_fitted_body(posed, scans, front_back):
    cams, depths = scans
    cam, depth = cams[0], depths[0]
    _, fit = front_back
    clean = cam.render(posed.mesh)
    rng = np.random.default_rng(7)
    ok = np.argwhere(np.isfinite(clean))
    # 20 random visible points (away from the outline), at sub-pixel positions
    pixels = []
    while len(pixels) < 20:
        r, c = ok[rng.integers(len(ok))]
        if np.isfinite(clean[r - 4 : r + 5, c - 4 : c + 5]).all():
            pixels.append((r + rng.uniform(-0.5, 0.5), c + rng.uniform(-0.5, 0.5)))
    pixels = np.array(pixels)
    rays = cam.directions(pixels[:, 0], pixels[:, 1])
    dist, _ = posed.mesh.ray_cast(np.tile(cam.centre, (20, 1)), rays)
    truth = cam.centre + dist[:, None] * rays / np.linalg.norm(rays, axis=1, keepdims=True)
    shade = np.where(np.isfinite(clean), 120.0, 30.0)
    frames = _spot_frames(cam, pixels, shade)
    out = sa.body.locate(frames, depth, cam, fit)
    assert out[0] is None  # the background frame
    located = out[1:]
    assert all(loc is not None for loc in located)
    err = np.array([np.linalg.norm(loc.point - t) for loc, t in zip(located, truth, strict=True)])
    px = np.array(
        [np.linalg.norm(loc.spot.pixel - p) for loc, p in zip(located, pixels, strict=True)]
    )
    print(
        f"spots: pixel error max {px.max():.3f} px; 3D error mean {1000 * err.mean():.2f}, max {1000 * err.max():.2f} mm"
    )
    assert px.max() < 0.25
    assert err.max() < 0.005
    # named by the nearest reference of the true body
    true_refs = {
        **dict(zip(posed.skeleton.names, posed.skeleton.joints, strict=True)),
        **sa.body.smpl_landmarks(posed.mesh),
    }
    names = list(true_refs)
    pts = np.stack([true_refs[n] for n in names])
    exact = 0
    for loc, t in zip(located, truth, strict=True):
        d = np.linalg.norm(pts - t, axis=1)
        order = np.argsort(d)
        if loc.reference == names[order[0]]:
            exact += 1
        else:
            # a near tie may go either way: the fitted body's references are its vertices,
            # which are the true ones to the correspondence error (13 mm on average)
            k = names.index(loc.reference)
            assert d[k] - d[order[0]] < 0.025, (loc.reference, names[order[0]])
        # the offset is the point's, from the reference, in the body's axes
        frame = fit.skeleton.body_frame()
        ref = sa.body.references(fit)[loc.reference]
        np.testing.assert_allclose(frame @ loc.offset, loc.point - ref, atol=1e-12)
        assert loc.distance == pytest.approx(np.linalg.norm(loc.offset))
    print(f"spots named by the true nearest reference: {exact} of 20")
    assert exact >= 18


def test_frames_without_a_spot_say_so(scans):
    cams, _ = scans
    h, w = cams[0].shape
    grey = np.full((h, w, 3), 100, np.uint8)
    white = grey.copy()
    white[100:104, 100:104] = 255  # brighter, but not red: no laser
    spots = sa.body.detect_spots([grey, grey, white])
    assert spots == [None, None, None]


# ------------------------------------------------------------------------------ errors


def test_bad_input_names_the_argument(man, woman, scans, sensor_joints):
    cams, depths = scans
    s = Skeleton.smpl(man)
    with pytest.raises(ValueError, match="SMPL template topology"):
        Skeleton.smpl(sa.Mesh(man.vertices[:100], man.faces[:10]))
    with pytest.raises(ValueError, match="parents"):
        Skeleton(np.zeros((3, 3)), [-1, -1, 0], ["a", "b", "c"])
    with pytest.raises(ValueError, match="cycle"):
        Skeleton(np.zeros((3, 3)), [-1, 2, 1], ["a", "b", "c"])
    with pytest.raises(ValueError, match="names"):
        Skeleton(np.zeros((3, 3)), [-1, 0, 0], ["a", "a", "c"])
    other = Skeleton(s.joints[:3], [-1, 0, 0], ["a", "b", "c"])
    scan = cams[0].mesh(depths[0])
    with pytest.raises(ValueError, match="scan_skeleton"):
        sa.body.fit(man, scan, s, other)
    with pytest.raises(TypeError, match="triangulated scan"):
        sa.body.fit(man, "scan.ply", s, sensor_joints)
    with pytest.raises(TypeError, match="coarse"):
        sa.body.fit(man, scan, s, sensor_joints, coarse="yes")
    with pytest.raises(ValueError, match="coarse=True"):
        sa.body.fit(man, scan, s, sensor_joints, coarse=True, marker_weight=1.0)
    fine = man.subdivide(1)
    with pytest.raises(ValueError, match="6890 vertices.*got 27554"):
        sa.body.fit(fine, scan, Skeleton.smpl(fine), sensor_joints, coarse=True)
    # 6,890 vertices, other triangles: not the SMPL topology (faces reordered within each
    # triangle are the same triangles)
    from shapeatlas.body.fit import _smpl_coarse

    f = np.asarray(man.faces)
    assert _smpl_coarse().fits(f[:, [1, 2, 0]])
    assert not _smpl_coarse().fits(np.roll(f, 1, axis=0) + [0, 0, 1])
    other = sa.Mesh(man.vertices, (f + 1) % len(man.vertices))
    with pytest.raises(ValueError, match="13776 triangles"):
        sa.body.fit(other, scan, s, sensor_joints, coarse=True)
    with pytest.raises(ValueError, match="valid"):
        cams[0].mesh(np.full(cams[0].shape, np.nan))
    with pytest.raises(ValueError, match="depth"):
        cams[0].mesh(np.ones((10, 10)))
    with pytest.raises(ValueError, match="frames\\[1\\]"):
        sa.body.detect_spots([np.zeros((4, 4, 3)), np.zeros((5, 4, 3))])
    with pytest.raises(ValueError, match="at least 2"):
        sa.body.detect_spots([np.zeros((4, 4, 3))])
    with pytest.raises(ValueError, match="weights"):
        s.pose(man, {}, weights=np.ones((10, 19)))
    with pytest.raises(ValueError, match="joint name"):
        s.pose(man, {"elbow": np.eye(3)})
    with pytest.raises(ValueError, match="rotation"):
        s.pose(man, {"elbow_left": 2 * np.eye(3)})
    with pytest.raises(ValueError, match="camera"):
        sa.DepthCamera.looking_at(eye=(0, 0, -5), target=(0, 0, -10)).render(man)


# ------------------------------------------------------------------------------ CLI


def test_cli_body_fit_and_locate(tmp_path, data_dir, posed, scans, sensor_joints, monkeypatch):
    import json

    from shapeatlas.cli import main

    monkeypatch.setenv("SHAPEATLAS_DATA", str(data_dir))
    cams, depths = scans
    scan = sa.body.scan_mesh(cams, depths)
    sa.io.write_mesh(tmp_path / "scan.ply", scan)
    joints = {n: j.tolist() for n, j in zip(sensor_joints.names, sensor_joints.joints, strict=True)}
    (tmp_path / "joints.json").write_text(json.dumps(joints))
    out = tmp_path / "fitted.ply"
    argv = ["body", "fit", str(tmp_path / "scan.ply"), "--joints", str(tmp_path / "joints.json")]
    assert main([*argv, "--template", "smpl-male", "-o", str(out)]) == 0
    report = json.loads((tmp_path / "fitted_fit.json").read_text())
    assert [s["name"] for s in report["stages"]][-1] == "subdivided"
    assert (tmp_path / "fitted_fit.png").stat().st_size > 10_000
    fitted = sa.io.read_mesh(out)
    assert len(fitted.vertices) == sa.body.SMPL_SIZES[1]
    d = posed.mesh.closest_points(np.asarray(fitted.vertices)).distance.mean()
    assert d < 0.003
    # locate one spot with the saved files
    cam, depth = cams[0], depths[0]
    clean = cam.render(posed.mesh)
    r, c = 250, 330
    assert np.isfinite(clean[r - 3 : r + 4, c - 3 : c + 4]).all()
    frames = np.stack(
        _spot_frames(cam, [(r + 0.3, c - 0.2)], np.where(np.isfinite(clean), 120.0, 30.0))
    )
    np.save(tmp_path / "frames.npy", frames)
    np.save(tmp_path / "depth.npy", depth)
    (tmp_path / "camera.json").write_text(json.dumps(cam.to_dict()))
    loc = tmp_path / "spots.json"
    argv = ["body", "locate", str(tmp_path / "frames.npy"), "--depth", str(tmp_path / "depth.npy")]
    argv += ["--camera", str(tmp_path / "camera.json"), "--fitted", str(out), "-o", str(loc)]
    assert main(argv) == 0
    rows = json.loads(loc.read_text())["locations"]
    assert [row["found"] for row in rows] == [False, True]
    ray = cam.directions([r + 0.3], [c - 0.2])
    dist, _ = posed.mesh.ray_cast(cam.centre[None], ray)
    truth = cam.centre + dist[0] * ray[0] / np.linalg.norm(ray[0])
    assert np.linalg.norm(np.array(rows[1]["point"]) - truth) < 0.005
    # a wrong joints file names what is missing
    (tmp_path / "bad.json").write_text(json.dumps({"head": [0, 0, 0]}))
    bad = ["body", "fit", str(tmp_path / "scan.ply"), "--joints", str(tmp_path / "bad.json")]
    assert main([*bad, "-o", str(tmp_path / "x.ply")]) == 2
