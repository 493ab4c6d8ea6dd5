"""C-arm distortion (issue 14 §3): Bernstein polynomial fields fitted to bead phantoms
(against exact polynomial fields and a simulated intensifier), bead detection and matching,
undistortion of images and points, the statistical model over 120 poses and the recovery of a
left-out pose from a few beads (the seed's < 0.1 mm), DRRs through a distortion, and bad input.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import shapeatlas as sa
from shapeatlas import synth
from shapeatlas.distortion import Distortion, DistortionModel, detect_beads, match_beads

SHAPE = (512, 512)
PIXEL_MM = 0.5


def _all_pixels(shape=SHAPE, step=4):
    v, u = np.mgrid[0 : shape[0] : step, 0 : shape[1] : step]
    return np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)


def test_fit_reproduces_a_polynomial_field_exactly():
    rng = np.random.default_rng(0)
    ideal = rng.uniform(0, 511, size=(200, 2))

    # a degree-3 polynomial map in each coordinate (Bernstein of degree >= 3 spans it)
    def f(p):
        x, y = p[:, 0] / 511, p[:, 1] / 511
        return np.stack([p[:, 0] + 3 * x**3 - 2 * y**2, p[:, 1] + 4 * x * y**2], 1)

    d = Distortion.fit(ideal, f(ideal), SHAPE, degree=3)
    test = _all_pixels()
    np.testing.assert_allclose(d.distort_points(test), f(test), atol=1e-8)
    assert d.rms < 1e-9
    for deg in (4, 6):
        np.testing.assert_allclose(
            Distortion.fit(ideal, f(ideal), SHAPE, degree=deg).distort_points(test),
            f(test),
            atol=1e-6,
        )


def test_calibration_from_a_phantom_image():
    truth = synth.CarmDistortion(30.0)
    grid = synth.bead_grid(SHAPE, 16)
    image = synth.bead_phantom_image(truth.forward(grid), SHAPE, seed=1)
    found = detect_beads(image)
    assert len(found) == 256
    i, j = match_beads(found, grid)
    assert len(i) == 256
    # the centroids are sub-pixel
    err = np.linalg.norm(found[i] - truth.forward(grid[j]), axis=1)
    assert err.mean() < 0.1 and err.max() < 0.3, (err.mean(), err.max())
    d = Distortion.calibrate(image, grid, degree=5)
    test = _all_pixels()
    fwd = np.linalg.norm(d.distort_points(test) - truth.forward(test), axis=1) * PIXEL_MM
    inv = np.linalg.norm(d.undistort_points(truth.forward(test)) - test, axis=1) * PIXEL_MM
    disp = np.linalg.norm(truth.forward(test) - test, axis=1) * PIXEL_MM
    print(
        f"displacement mean {disp.mean():.2f} mm; fit error mean {fwd.mean():.4f}, max {fwd.max():.4f} mm"
    )
    assert disp.mean() > 1.5
    assert fwd.mean() < 0.05 and inv.mean() < 0.05
    # the vector map is the displacement
    field = d.displacement()
    assert field.shape == (*SHAPE, 2)
    np.testing.assert_allclose(
        field[100, 200], d.distort_points([[200.0, 100.0]])[0] - [200, 100], atol=1e-9
    )


def test_undistort_an_image():
    truth = synth.CarmDistortion(120.0)
    grid = synth.bead_grid(SHAPE, 16)
    d = Distortion.fit(grid, truth.forward(grid), SHAPE, degree=5)
    # a smooth ideal image, and the C-arm's view of it
    v, u = np.indices(SHAPE, dtype=np.float64)
    ideal = np.sin(u / 17.0) * np.cos(v / 23.0)
    src = truth.inverse(np.stack([u.ravel(), v.ravel()], 1))
    from scipy import ndimage

    seen = ndimage.map_coordinates(ideal, [src[:, 1], src[:, 0]], order=3).reshape(SHAPE)
    back = d.undistort(seen, order=3)
    inner = (slice(20, -20), slice(20, -20))
    assert np.nanmax(np.abs(back[inner] - ideal[inner])) < 0.01
    assert np.abs(seen[inner] - ideal[inner]).max() > 0.2  # the distortion was visible
    # distort() is the C-arm's view of an ideal image
    np.testing.assert_allclose(d.distort(ideal, order=3)[inner], seen[inner], atol=0.01)


def test_statistical_model_recovers_a_left_out_pose_from_few_beads():
    """The seed: 120 poses, one every 3°, along the propeller axis; PCA of the distortion
    maps; leave-out recovery < 0.1 mm from a few beads."""
    grid = synth.bead_grid(SHAPE, 16)
    angles = np.arange(0, 360, 3.0)
    truths = [synth.CarmDistortion(a) for a in angles]
    fits = [Distortion.fit(grid, t.forward(grid), SHAPE, degree=5) for t in truths]
    model = DistortionModel.build(fits)
    assert len(model.variances) <= 6
    assert model.explained[min(2, len(model.variances) - 1)] > 0.99
    test = _all_pixels(step=8)
    rng = np.random.default_rng(3)
    errors = []
    for k in (0, 17, 45, 80, 111):  # leave-out folds (all 120 in benchmarks/)
        loo = DistortionModel.build(
            [f for i, f in enumerate(fits) if i != k], n_modes=len(model.variances)
        )
        beads = rng.choice(len(grid), 8, replace=False)
        noisy = truths[k].forward(grid[beads]) + rng.normal(scale=0.05, size=(8, 2))
        rec = loo.recover(grid[beads], noisy, noise=0.05)
        e = np.linalg.norm(rec.distort_points(test) - truths[k].forward(test), axis=1) * PIXEL_MM
        errors.append(e.mean())
    print("leave-out recovery from 8 beads, mean error (mm):", np.round(errors, 4))
    assert max(errors) < 0.1


def test_drr_through_a_distortion():
    """A DRR seen by a distorting C-arm: the ideal DRR resampled through the field; a point's
    projection moves with it."""
    femur = sa.Mesh(*synth.femur_template(4.0))
    vol = synth.ct_phantom(femur, spacing=1.5)
    centre = femur.vertices.mean(axis=0)
    view = sa.View.from_c_arm(1000.0, 600.0, 1.6, (128, 128), isocenter=centre)
    shape = (128, 128)
    truth = synth.CarmDistortion(60.0, shape, pincushion=2.0, sag=2.0)
    grid = synth.bead_grid(shape, 10, margin=8)
    d = Distortion.fit(grid, truth.forward(grid), shape, degree=4)
    ideal = sa.drr(vol, view)
    seen = sa.drr(vol, view, distortion=d)
    np.testing.assert_allclose(seen, d.distort(ideal), equal_nan=True)
    assert np.nanmax(np.abs(seen - ideal)) > 0.05 * np.nanmax(ideal)
    pts = np.array([[40.0, 50.0], [90.0, 70.0]])
    np.testing.assert_allclose(d.undistort_points(d.distort_points(pts)), pts, atol=0.02)
    with pytest.raises(ValueError, match="distortion"):
        sa.drr(
            vol,
            view,
            distortion=Distortion.fit(
                synth.bead_grid(SHAPE, 8), synth.bead_grid(SHAPE, 8), SHAPE, 3
            ),
        )


def test_view_projects_and_back_projects_through_a_distortion():
    """``View.project(distortion=)`` is where the distorting C-arm shows a point;
    ``View.rays(distortion=)`` of that pixel passes through the point again."""
    shape = (128, 128)
    view = sa.View.from_c_arm(1000.0, 600.0, 1.6, (128, 128))
    truth = synth.CarmDistortion(60.0, shape, pincushion=2.0, sag=2.0)
    grid = synth.bead_grid(shape, 10, margin=8)
    d = Distortion.fit(grid, truth.forward(grid), shape, degree=4)
    pts = np.random.default_rng(0).uniform(-40.0, 40.0, (20, 3))
    ideal = view.project(pts)
    seen = view.project(pts, distortion=d)
    np.testing.assert_allclose(seen, d.distort_points(ideal))
    np.testing.assert_allclose(seen, truth.forward(ideal), atol=0.05)
    assert np.abs(seen - ideal).max() > 1.0
    o, u = view.rays(seen, distortion=d)
    # distance of each point from its ray: the inverse field's fit error (pixels) × the
    # pixel size at the point (< 1.6 mm / magnification)
    r = pts - o
    dist = np.linalg.norm(r - (r * u).sum(axis=1, keepdims=True) * u, axis=1)
    assert dist.max() < 0.05, dist.max()
    # behind the source: NaN with or without the distortion
    behind = view.source + (view.source - pts[:1])
    assert np.isnan(view.project(behind, distortion=d)).all()
    with pytest.raises(ValueError, match="image shape"):
        view.project(pts, distortion=Distortion.fit(grid * 2, grid * 2, (256, 256), 3))
    with pytest.raises(TypeError, match="distortion"):
        view.rays(seen, distortion="pincushion")


def test_distortion_is_picklable_and_json(tmp_path):
    grid = synth.bead_grid(SHAPE, 12)
    d = Distortion.fit(grid, synth.CarmDistortion(10.0).forward(grid), SHAPE, degree=4)
    e = pickle.loads(pickle.dumps(d))
    np.testing.assert_array_equal(e.forward, d.forward)
    f = Distortion.from_dict(d.to_dict())
    np.testing.assert_array_equal(f.inverse, d.inverse)
    assert f.degree == 4 and f.shape == SHAPE
    g = Distortion.from_vector(d.vector(), SHAPE, 4)
    np.testing.assert_array_equal(g.forward, d.forward)
    with pytest.raises(ValueError):
        d.forward[0, 0, 0] = 1.0


def test_bad_input_names_the_argument():
    grid = synth.bead_grid(SHAPE, 5)
    with pytest.raises(ValueError, match="at least 36 beads"):
        Distortion.fit(grid[:20], grid[:20], SHAPE, degree=5)
    line = np.c_[np.linspace(0, 500, 50), np.full(50, 100.0)]
    with pytest.raises(ValueError, match="spread over the image"):
        Distortion.fit(line, line, SHAPE, degree=2)
    with pytest.raises(ValueError, match="distorted"):
        Distortion.fit(grid, grid[:-1], SHAPE, degree=2)
    blank = np.ones(SHAPE)
    with pytest.raises(ValueError, match="image"):
        Distortion.calibrate(blank, synth.bead_grid(SHAPE, 16))
    few = synth.bead_phantom_image(synth.bead_grid(SHAPE, 4), SHAPE)
    with pytest.raises(ValueError, match="at least 36 of the 256 beads"):
        Distortion.calibrate(few, synth.bead_grid(SHAPE, 16))
    d = Distortion.fit(synth.bead_grid(SHAPE, 8), synth.bead_grid(SHAPE, 8), SHAPE, degree=3)
    with pytest.raises(ValueError, match="image"):
        d.undistort(np.ones((10, 10)))
    with pytest.raises(ValueError, match="polarity"):
        detect_beads(blank, polarity="grey")
    other = Distortion.fit(
        synth.bead_grid((256, 256), 8), synth.bead_grid((256, 256), 8), (256, 256), 3
    )
    with pytest.raises(ValueError, match="distortions\\[1\\]"):
        DistortionModel.build([d, other])
