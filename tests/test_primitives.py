"""Automatic initialization of a proximal femur from two calibrated X-rays (issue 11 §2): the
geometric femur (head sphere, neck cone, shaft cylinder) fitted with no initial guess, checked
against the synthetic femur's own construction (its head centre, neck and shaft axes), then the
statistical model aligned to it and the X-ray reconstruction run from there."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa
from shapeatlas.synth import _turned_femur_scan


def _rotation(axis, degrees):
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(degrees)).as_matrix()


def _angle(a, b):
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), -1.0, 1.0))))


def _views(centre, size=256, pixel=1.2):
    return [
        sa.View.from_c_arm(1000.0, 700.0, pixel, (size, size), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]


def _scan(seed):
    """A femur scan (its own tessellation) moved by a random rotation of up to 15° and a shift
    of up to 8 mm, in a soft-tissue box; two noisy DRRs 90° apart; and the true primitives."""
    moved, centre, truth = _turned_femur_scan(seed)
    views = _views(centre)
    ct = sa.synth.ct_phantom(moved, spacing=1.0, margin=30.0)
    images = [
        sa.synth.poisson_noise(sa.drr(ct, w), 1e4, seed=seed + i) for i, w in enumerate(views)
    ]
    return images, views, truth


@pytest.mark.parametrize("seed", [1, 3])
def test_primitives_found_with_no_initial_guess(seed):
    """Seed 1 used to put the head on the box's edge (strong edges crossed at an angle scored
    as bone) and seed 3 to lose the shaft (too few first draws): both within the issue's
    bounds now (head centre < 1 mm, axes < 2°)."""
    images, views, truth = _scan(seed)
    g = sa.femur_primitives(images, views, seed=0)
    assert np.linalg.norm(g.head_centre - truth["head"]) < 1.0
    assert abs(g.head_radius - truth["head_radius"]) < 1.0
    assert _angle(g.neck_axis, truth["neck"]) < 2.0
    assert _angle(g.shaft_axis, truth["shaft"]) < 2.0
    # the shaft axis points distally: away from the head
    assert (g.head_centre - g.shaft_point) @ g.shaft_axis < 0
    assert abs(g.neck_shaft_angle - truth["neck_shaft_angle"]) < 3.0
    assert 0.5 < g.score <= 1.0
    assert len(g.history) > 50 and g.history[-1] >= g.history[0]
    d = g.to_dict()
    assert d["neck_length"] == pytest.approx(g.neck_length)
    if seed == 1:
        # radiographs displayed the other way round (bone dark): the same fit
        dark = sa.femur_primitives([-im for im in images], views, polarity="dark", seed=0)
        np.testing.assert_allclose(dark.head_centre, g.head_centre, atol=1e-9)


def test_initialize_from_primitives_recovers_a_known_transform():
    """With the model's primitives given, the alignment is the transform between the two sets
    (exactly, when one is the other moved)."""
    pop = sa.synth.femur_population(6, seed=0, resolution=3.0)
    model = sa.ShapeModel.build(pop.meshes)
    mine = sa.FemurPrimitives(
        head_centre=np.array([40.0, 8.0, 30.0]),
        head_radius=23.0,
        neck_base=np.array([3.0, 0.0, 0.0]),
        neck_axis=np.array([37.0, 8.0, 30.0]) / np.linalg.norm([37.0, 8.0, 30.0]),
        neck_radii=np.array([14.0, 14.5]),
        shaft_point=np.array([0.0, 0.0, 0.0]),
        shaft_axis=np.array([0.0, 0.0, -1.0]),
        shaft_radius=13.5,
    )
    true = sa.SimilarityTransform(_rotation([1.0, -2.0, 0.5], 33.0), 1.1, [5.0, -20.0, 12.0])
    init = sa.initialize_from_primitives(model, mine.transformed(true), model_primitives=mine)
    np.testing.assert_allclose(init.rotation, true.rotation, atol=1e-12)
    assert init.scale == pytest.approx(1.1)
    np.testing.assert_allclose(init.translation, true.translation, atol=1e-9)


def test_primitives_start_recovers_a_strongly_rotated_femur():
    """A femur turned 40° and moved 15 mm: the model aligned to the primitives found in the
    images (both measured the same way) starts within a few mm of the bone, and the
    reconstruction from there converges onto it (from the default start, the mean where the
    central rays meet, it does not: 13.4 mm, not converged)."""
    pop = sa.synth.femur_population(12, seed=1)
    model = sa.ShapeModel.build(pop.meshes[1:])
    m = pop.meshes[0]
    rng = np.random.default_rng(1)
    rot = _rotation(rng.standard_normal(3), 40.0)
    centre = m.vertices.mean(axis=0)
    shift = rng.standard_normal(3)
    shift *= 15.0 / np.linalg.norm(shift)
    patient = sa.Mesh((m.vertices - centre) @ rot.T + centre + shift, m.faces)
    views = _views(centre)
    ct = sa.synth.ct_phantom(patient, spacing=1.0, margin=30.0)
    images = [sa.synth.poisson_noise(sa.drr(ct, w), 1e4, seed=i) for i, w in enumerate(views)]
    g = sa.femur_primitives(images, views, seed=0)
    mine = sa.mean_shape_primitives(model)  # measured once, reusable for every patient
    assert 110 < mine.neck_shaft_angle < 140 and 18 < mine.head_radius < 30
    init = sa.initialize_from_primitives(model, g, model_primitives=mine)
    start = patient.closest_points(init.apply(model.mean.reshape(-1, 3))).distance.mean()
    assert start < 6.0
    res = sa.reconstruct_from_xrays(model, images, views, init)
    assert res.converged
    assert patient.closest_points(res.vertices).distance.mean() < 0.6


def test_errors_name_the_argument():
    pop = sa.synth.femur_population(4, seed=1, resolution=3.0)
    model = sa.ShapeModel.build(pop.meshes)
    views = _views(pop.meshes[0].vertices.mean(axis=0), size=64, pixel=4.0)
    images = [sa.project_mask(pop.meshes[0], v).astype(float) for v in views]
    with pytest.raises(ValueError, match="at least two `views`"):
        sa.femur_primitives(images[:1], views[:1])
    with pytest.raises(ValueError, match="one image per view"):
        sa.femur_primitives(images[:1], views)
    with pytest.raises(ValueError, match="polarity"):
        sa.femur_primitives(images, views, polarity="up")
    with pytest.raises(ValueError, match="n_particles"):
        sa.femur_primitives(images, views, n_particles=5)
    bad = images[0].copy()
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match=r"images\[0\].*finite"):
        sa.femur_primitives([bad, images[1]], views)
    with pytest.raises(ValueError, match=r"images\[1\]"):
        sa.femur_primitives([images[0], images[1][:10]], views)
    with pytest.raises(ValueError, match="flat image"):
        sa.femur_primitives([np.zeros(v.shape) for v in views], views)
    with pytest.raises(TypeError, match="View"):
        sa.femur_primitives(images, [views[0], "lateral"])
    with pytest.raises(TypeError, match="FemurPrimitives"):
        sa.initialize_from_primitives(model, {"head_centre": [0, 0, 0]})
    with pytest.raises(TypeError, match="ShapeModel"):
        sa.initialize_from_primitives("model.h5", None)
    with pytest.raises(TypeError, match="ShapeModel"):
        sa.mean_shape_primitives("model.h5")
    g = sa.FemurPrimitives(
        np.zeros(3),
        20.0,
        np.ones(3),
        np.ones(3) / 3**0.5,
        np.ones(2),
        np.ones(3),
        np.array([0.0, 0.0, -1.0]),
        10.0,
    )
    with pytest.raises(TypeError, match="model_primitives"):
        sa.initialize_from_primitives(model, g, model_primitives="mean")
    with pytest.raises(TypeError, match="SimilarityTransform"):
        g.transformed(np.eye(4))
    with pytest.raises(ValueError, match="`head_centre` to be 3 finite"):
        sa.FemurPrimitives(
            np.zeros(2), 20.0, np.ones(3), np.ones(3), np.ones(2), np.ones(3), np.ones(3), 1.0
        )
    with pytest.raises(ValueError, match="at an angle"):
        sa.FemurPrimitives(
            np.zeros(3), 20.0, np.ones(3), [0, 0, 1.0], np.ones(2), np.ones(3), [0, 0, -1.0], 9.0
        )
    with pytest.raises(ValueError, match="head_radius"):
        sa.FemurPrimitives(
            np.zeros(3), -2.0, np.ones(3), [1.0, 0, 0], np.ones(2), np.ones(3), [0, 0, 1.0], 9.0
        )


def _score_numpy(vd, x, inner, keep, sigma, sign):
    """The observation model in numpy (how femur_primitives scored before the core did):
    the oracle of ``_core.limb_agreement``."""
    from scipy import ndimage

    def project(p):
        h = p @ vd.view.matrix[:, :3].T + vd.view.matrix[:, 3]
        ok = h[..., 2] > 0
        uv = h[..., :2] / np.where(ok, h[..., 2], 1.0)[..., None]
        return np.where(ok[..., None], uv, 0.0), ok

    uv, ok = project(x)
    c, ok2 = project(np.broadcast_to(inner, x.shape))
    t = np.zeros_like(uv)
    t[..., 1:-1, :] = uv[..., 2:, :] - uv[..., :-2, :]
    t[..., 0, :] = uv[..., 1, :] - uv[..., 0, :]
    t[..., -1, :] = uv[..., -1, :] - uv[..., -2, :]
    length = 0.5 * np.linalg.norm(t, axis=-1)
    length[..., 0] *= 2.0
    length[..., -1] *= 2.0
    n = np.stack([t[..., 1], -t[..., 0]], axis=-1)
    flip = np.einsum("...i,...i->...", n, uv - c) < 0
    n = np.where(flip[..., None], -n, n)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    gx, gy = vd.grads[sigma]
    h, w = gx.shape
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0)
    inside &= uv[..., 1] <= h - 1
    flat = uv.reshape(-1, 2)
    coords = np.array([flat[:, 1], flat[:, 0]])
    sx = ndimage.map_coordinates(gx, coords, order=1, mode="nearest").reshape(uv.shape[:-1])
    sy = ndimage.map_coordinates(gy, coords, order=1, mode="nearest").reshape(uv.shape[:-1])
    mag = np.hypot(sx, sy)
    cos = -sign * (sx * n[..., 0] + sy * n[..., 1]) / np.maximum(mag, 1e-12)
    v = np.maximum(cos, 0.0) ** 2 * np.tanh(mag)
    wt = np.where(ok & ok2 & np.broadcast_to(keep, ok.shape), np.minimum(length, 4.0), 0.0)
    return np.where(inside, v, 0.0), wt


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_limb_agreement_matches_numpy(sign):
    """The core's edge agreement of limb samples equals the numpy observation model to
    rounding: tubes and spheres of random particles (some partly outside the image, some
    samples behind the source), masks, both polarities."""
    from shapeatlas.primitives import _sphere_limb, _tube_limbs, _ViewData

    rng = np.random.default_rng(7)
    centre = np.array([10.0, -5.0, 3.0])
    view = _views(centre, size=96, pixel=3.0)[0]
    yy, xx = np.mgrid[:96, :96]
    image = np.exp(-((xx - 40.0) ** 2 + (yy - 55.0) ** 2) / 300.0) + 0.05 * rng.random((96, 96))
    vd = _ViewData(image, view, (2.0,))
    p = 40
    a = centre + rng.normal(scale=60.0, size=(p, 3))
    d = rng.normal(size=(p, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.linspace(-80.0, 80.0, 33)[None, :] + rng.uniform(-5, 5, (p, 1))
    r = np.broadcast_to(rng.uniform(5.0, 20.0, (p, 1)), t.shape)
    limb, axis = _tube_limbs(a, d, t, r, vd.source)
    limb[0, 0, :5] = vd.source - 100.0 * (centre - vd.source)  # behind the source
    axis = axis.copy()
    axis[1, 1, 3:9] = vd.source - 50.0 * (centre - vd.source)  # inner points behind it
    keep = rng.random(limb.shape[:-1]) > 0.2
    got = vd.score(limb, axis, keep, 2.0, sign)
    want = _score_numpy(vd, limb, axis, keep, 2.0, sign)
    assert (want[1] == 0).any() and (want[0] > 0.1).any()
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
    ring, inner = _sphere_limb(a, rng.uniform(10.0, 30.0, p), vd.source, 24)
    keep = np.ones(ring.shape[:-1], dtype=bool)
    got = vd.score(ring[:, None], inner[:, None], keep[:, None], 2.0, sign)
    want = _score_numpy(vd, ring[:, None], inner[:, None], keep[:, None], 2.0, sign)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


def test_tube_limbs_match_numpy():
    """The core's limb lines of tubes equal the numpy construction (how femur_primitives made
    them before the core did) to rounding, cones and cylinders, some with a radius larger
    than the distance to the source's line (clamped)."""
    from shapeatlas.primitives import _tube_limbs

    rng = np.random.default_rng(3)
    p, n = 50, 17
    s = np.array([3.0, -650.0, 20.0])
    a = rng.normal(scale=40.0, size=(p, 3))
    d = rng.normal(size=(p, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.linspace(-60.0, 60.0, n)[None, :] + rng.uniform(-5, 5, (p, 1))
    r = rng.uniform(5.0, 25.0, (p, 1)) * np.linspace(1.0, 0.7, n)[None, :]
    r[0] = 1e4  # wider than the distance to the source: clamped
    got = _tube_limbs(a, d, t, r, s)
    ax = a[:, None, :] + t[..., None] * d[:, None, :]
    w = s - ax
    w = w - np.einsum("ptk,pk->pt", w, d)[..., None] * d[:, None, :]
    rho = np.linalg.norm(w, axis=-1)
    wu = w / np.maximum(rho, 1e-9)[..., None]
    b = np.cross(d[:, None, :], wu)
    ca = np.clip(r / np.maximum(rho, 1e-9), 0.0, 0.999)
    sa = np.sqrt(1.0 - ca * ca)
    rad = r[..., None]
    left = ax + rad * (ca[..., None] * wu + sa[..., None] * b)
    right = ax + rad * (ca[..., None] * wu - sa[..., None] * b)
    want = np.stack([left, right], axis=1), np.stack([ax, ax], axis=1)
    for g, w_ in zip(got, want, strict=True):
        assert g.shape == (p, 2, n, 3)
        np.testing.assert_allclose(g, w_, rtol=1e-12, atol=1e-9)
    # broadcast (read-only, strided) stations and radii as femur_primitives passes them
    tb = np.broadcast_to(np.linspace(-60.0, 60.0, n), (p, n))
    rb = np.broadcast_to(np.full((p, 1), 9.0), (p, n))
    limbs, axis = _tube_limbs(a, d, tb, rb, s)
    np.testing.assert_allclose(np.linalg.norm(limbs - axis, axis=-1), 9.0, rtol=1e-12)


def _inside_tube_numpy(x, a, d, length, r0, r1, margin):
    """Which of x (P, ..., 3) lie inside the truncated cones, in numpy (how femur_primitives
    masked its samples before the core did): the oracle of ``_core.inside_tubes``."""
    extra = (1,) * (x.ndim - 2)
    a_ = a.reshape(a.shape[0], *extra, 3)
    d_ = d.reshape(d.shape[0], *extra, 3)
    rel = x - a_
    t = np.einsum("...k,...k->...", rel, d_)
    radial = np.linalg.norm(rel - t[..., None] * d_, axis=-1)
    lf = np.reshape(length, (-1,) + extra)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.clip(t / lf, 0.0, 1.0)
    rad = np.reshape(r0, (-1,) + extra) * (1 - f) + np.reshape(r1, (-1,) + extra) * f
    return (t > 0) & (t < lf) & (radial < rad + margin)


@pytest.mark.parametrize("margin", [-3.0, 0.0, 3.0])
def test_inside_tube_matches_numpy(margin):
    """The core's test of points against tubes equals the numpy construction: points around
    random cones (some of zero length, some with a margin deeper than their radius), shaped
    as the limb lines (P, 2, T, 3) and the head's ring (P, K, 3)."""
    from shapeatlas.primitives import _inside_tube

    rng = np.random.default_rng(11)
    p = 60
    a = rng.normal(scale=20.0, size=(p, 3))
    d = rng.normal(size=(p, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    length = rng.uniform(10.0, 60.0, p)
    length[:3] = 0.0
    r0, r1 = rng.uniform(1.0, 20.0, p), rng.uniform(1.0, 20.0, p)
    r0[3] = r1[3] = 2.0  # the dropped margin is deeper than the tube
    for shape in [(p, 2, 25, 3), (p, 48, 3)]:
        x = a.reshape(p, *(1,) * (len(shape) - 2), 3) + rng.normal(scale=25.0, size=shape)
        got = _inside_tube(x, a, d, length, r0, r1, margin)
        want = _inside_tube_numpy(x, a, d, length, r0, r1, margin)
        assert got.shape == want.shape == shape[:-1]
        assert want.any() and not want.all()
        # the two agree but on points within rounding of a surface (none here)
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="`points`"):
        _inside_tube(np.full((p, 4, 3), np.nan), a, d, length, r0, r1, margin)


def test_beside_shaft_matches_numpy():
    """The neck's samples hidden by the shaft (a tube from the shaft's proximal end down, in
    the core) are those of the numpy construction femur_primitives used before: within
    _BLEND of the shaft's surface and not above one shaft radius proximal of the neck's foot,
    for necks pointing either way along the shaft's direction."""
    from shapeatlas.primitives import _BLEND, _C, _D, _H, _J, _RS, _beside_shaft

    rng = np.random.default_rng(5)
    p = 80
    X = np.zeros((p, 16))
    X[:, _C] = rng.normal(scale=10.0, size=(p, 3))
    d = rng.normal(size=(p, 3))
    X[:, _D] = d / np.linalg.norm(d, axis=1, keepdims=True)
    X[:, _RS] = rng.uniform(8.0, 16.0, p)
    X[:, _J] = X[:, _C] + rng.normal(scale=20.0, size=(p, 3))
    X[:, _H] = X[:, _J] + rng.normal(scale=40.0, size=(p, 3))
    x = X[:, None, None, _J] + rng.normal(scale=25.0, size=(p, 2, 30, 3))
    got = _beside_shaft(x, X)
    c, dd, rs, j, h = X[:, _C], X[:, _D], X[:, _RS], X[:, _J], X[:, _H]
    rel = x - c[:, None, None, :]
    along = np.einsum("pltk,pk->plt", rel, dd)
    radial = np.linalg.norm(rel - along[..., None] * dd[:, None, None, :], axis=-1)
    foot = np.einsum("pk,pk->p", j - c, dd)
    up = np.where(np.einsum("pk,pk->p", h - j, dd) > 0, 1.0, -1.0)
    above = up[:, None, None] * (along - foot[:, None, None]) > rs[:, None, None]
    want = ~((radial > rs[:, None, None] + _BLEND) | above)
    assert (up > 0).any() and (up < 0).any()
    assert want.any() and not want.all()
    np.testing.assert_array_equal(got, want)
