"""Bad input to the X-ray engines (issue 4, item 7; issue 11, item 7): clear errors that name
the argument — a view that sees nothing of the mesh or volume among them — and the cases that
are not errors (a mesh outside the image, points behind the source), and mirrored views.
"""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(3, radius=20.0)


@pytest.fixture(scope="module")
def view():
    return sa.View.from_c_arm(1000.0, 600.0, 0.5, (48, 40))


@pytest.fixture(scope="module")
def vol():
    return sa.Volume(np.zeros((8, 9, 10)), (1.0, 1.0, 1.0), (-4.0, -4.0, -4.0))


def _p() -> np.ndarray:
    return sa.View.from_c_arm(1000.0, 600.0, 0.5, (48, 40)).matrix.copy()


# ---------------------------------------------------------------- a view that sees nothing
def test_a_mesh_wholly_behind_the_source_is_an_error(sphere):
    """An empty silhouette or an all-false mask would be a result users trust (issue 11,
    item 7): a mesh wholly behind the source raises, naming the view."""
    behind = sa.View.from_c_arm(1000, 600, 0.5, (64, 64), primary_angle=180, isocenter=(0, -900, 0))
    assert (behind.depth(sphere.vertices) < 0).all()
    for call in (
        lambda: sa.silhouette(sphere, behind),
        lambda: sa.silhouette(sphere, behind, outer_only=True),
        lambda: sa.project_mask(sphere, behind),
    ):
        with pytest.raises(ValueError, match=r"`view`.*behind the source.*mirrored"):
            call()
    # projecting points is not an error: rows of NaN flag the points behind
    uv = behind.project(sphere.vertices)
    assert uv.shape == (len(sphere.vertices), 2) and np.isnan(uv).all()


def test_a_mesh_in_front_but_outside_the_image_is_not_an_error(sphere):
    aside = sa.View.from_c_arm(1000, 600, 0.5, (64, 64), isocenter=(300.0, 0.0, 0.0))
    cs = sa.silhouette(sphere, aside, outer_only=True)
    assert cs and all((c.points[:, 0] < 0).all() for c in cs)
    assert not sa.project_mask(sphere, aside).any()


def test_drr_of_a_volume_wholly_behind_the_source_is_an_error(vol):
    behind = sa.View.from_c_arm(1000, 600, 0.5, (16, 16), primary_angle=180, isocenter=(0, -900, 0))
    with pytest.raises(ValueError, match=r"`view`.*behind the source"):
        sa.drr(vol.with_data(np.ones(vol.shape)), behind, attenuation=None)


def test_mirrored_views_render_what_the_standard_view_renders(sphere, vol):
    """A P in (row, column) pixel order (a DLT fit, DiffDRR's rays): read as a standard camera
    it puts the scene behind the source (an error now, an all-zero DRR before); declared
    mirrored, or detected from a point in front, it renders the transposed images."""
    std = sa.View.from_c_arm(1000.0, 600.0, 0.5, (48, 40))
    rc = std.matrix[[1, 0, 2]]
    as_standard = sa.View(rc, 40, 48)
    assert not as_standard.mirrored
    with pytest.raises(ValueError, match="mirrored"):
        sa.project_mask(sphere, as_standard)
    for mirrored in (sa.View(rc, 40, 48, mirrored=True), sa.View(rc, 40, 48, front=[0, 0, 0])):
        assert mirrored.mirrored
        np.testing.assert_array_equal(
            sa.project_mask(sphere, mirrored), sa.project_mask(sphere, std).T
        )
        ct = vol.with_data(np.ones(vol.shape))
        np.testing.assert_allclose(
            sa.drr(ct, mirrored, attenuation=None), sa.drr(ct, std, attenuation=None).T, rtol=1e-5
        )
        a = sa.silhouette(sphere, mirrored, outer_only=True)[0].points
        b = sa.silhouette(sphere, std, outer_only=True)[0].points
        assert len(a) == len(b) and np.abs(np.sort(a[:, 0]) - np.sort(b[:, 1])).max() < 1e-9
        back = sa.View.from_json(mirrored.to_json())
        assert back.mirrored and np.allclose(back.matrix, mirrored.matrix)
        import pickle

        assert pickle.loads(pickle.dumps(mirrored)).mirrored
    with pytest.raises(ValueError, match="not both"):
        sa.View(rc, 40, 48, mirrored=True, front=[0, 0, 0])
    with pytest.raises(ValueError, match="front"):
        sa.View(rc, 40, 48, front=std.source)
    with pytest.raises(TypeError, match="mirrored"):
        sa.View(rc, 40, 48, mirrored="yes")


def test_points_behind_the_source_are_flagged_not_projected(view):
    s = view.source
    _, d = view.rays([[10.0, 20.0]])
    pts = np.array([s + 100 * d[0], s - 100 * d[0], s - 1e-3 * d[0], [0.0, -1000.0, 0.0]])
    depth = view.depth(pts)
    uv = view.project(pts)
    assert depth[0] > 0 and (depth[1:] < 0).all()
    assert np.isfinite(uv[0]).all()
    assert np.isnan(uv[1:]).all()


# ---------------------------------------------------------------- views
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_matrix(bad):
    p = _p()
    p[2, 1] = bad
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(p, 48, 40)


def test_rank_deficient_matrix():
    p = _p()
    p[:, 2] = p[:, 0] + p[:, 1]  # left 3 × 3 of rank 2
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(p, 48, 40)
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(np.hstack([np.zeros((3, 3)), np.ones((3, 1))]), 48, 40)


def test_wrong_matrix_shape():
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(np.eye(3), 48, 40)
    with pytest.raises(TypeError, match="`matrix`"):
        sa.View("P", 48, 40)


def test_zero_pixel_spacing_and_distances():
    with pytest.raises(ValueError, match="`pixel_spacing`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.0, (48, 40))
    with pytest.raises(ValueError, match="`source_to_detector`"):
        sa.View.from_c_arm(0.0, 600.0, 0.5, (48, 40))
    with pytest.raises(ValueError, match="`source_to_isocenter`"):
        sa.View.from_c_arm(1000.0, 0.0, 0.5, (48, 40))


# ---------------------------------------------------------------- volumes
@pytest.mark.parametrize("spacing", [0.0, (1.0, 0.0, 1.0), (1.0, 1.0, -2.0), (1.0, np.nan, 1.0)])
def test_zero_or_bad_volume_spacing(spacing):
    with pytest.raises(ValueError, match="`spacing`"):
        sa.Volume(np.zeros((4, 4, 4)), spacing)


def test_singular_volume_direction():
    d = np.eye(3)
    d[2] = d[1]
    with pytest.raises(ValueError, match="`direction`"):
        sa.Volume(np.zeros((4, 4, 4)), 1.0, (0, 0, 0), d)


# ---------------------------------------------------------------- drr
def test_bad_method(vol, view):
    for m in ("Siddon", "nearest", ""):
        with pytest.raises(ValueError, match="`method`"):
            sa.drr(vol, view, method=m)


def test_bad_attenuation(vol, view):
    for a in ("HU", "linear", "none", ""):
        with pytest.raises(ValueError, match="`attenuation`"):
            sa.drr(vol, view, attenuation=a)


def test_labels_of_the_wrong_shape(vol, view):
    lab = sa.Volume(np.ones((8, 9, 11), dtype=np.uint8))
    with pytest.raises(ValueError, match="`labels`"):
        sa.drr(vol, view, labels=lab)
    with pytest.raises(TypeError, match="`labels`"):
        sa.drr(vol, view, labels=np.ones(vol.shape, dtype=np.uint8))


def test_label_ids_without_labels(vol, view):
    with pytest.raises(ValueError, match="`labels`"):
        sa.drr(vol, view, label_ids=[1])


def test_bad_step_and_mu_water(vol, view):
    for st in (0.0, -1.0):
        with pytest.raises(ValueError, match="`step`"):
            sa.drr(vol, view, method="trilinear", step=st)
    with pytest.raises(ValueError, match="`step`"):
        sa.drr(vol, view, method="trilinear", step=np.nan)
    with pytest.raises(ValueError, match="`mu_water`"):
        sa.drr(vol, view, mu_water=np.inf)


def test_drr_wrong_types(vol, view):
    with pytest.raises(TypeError, match="`volume`"):
        sa.drr(np.zeros((4, 4, 4)), view)
    with pytest.raises(TypeError, match="`view`"):
        sa.drr(vol, view.matrix)


def test_silhouette_wrong_types(sphere, view):
    with pytest.raises(TypeError, match="`view`"):
        sa.silhouette(sphere, view.matrix)
    with pytest.raises(TypeError, match="`view`"):
        sa.project_mask(sphere, None)


# ---------------------------------------------------------------- similarity measures
@pytest.fixture(scope="module")
def pair():
    rng = np.random.default_rng(0)
    return rng.random((12, 10)), rng.random((12, 10))


@pytest.mark.parametrize("shape", [(12, 9), (10, 12), (120,), (12, 10, 1)])
def test_similarity_images_of_different_shapes(pair, shape):
    a, _ = pair
    b = np.zeros(shape)
    with pytest.raises(ValueError, match="`b`.*shape"):
        sa.ncc(a, b)
    with pytest.raises(ValueError, match="`b`.*shape"):
        sa.gradient_correlation(a, b)
    with pytest.raises(ValueError, match="`b`.*shape"):
        sa.mutual_information(a, b)


def test_gradient_correlation_needs_2d_images_of_3x3(pair):
    a, b = pair
    with pytest.raises(ValueError, match="`a`"):
        sa.gradient_correlation(a.ravel(), b.ravel())
    with pytest.raises(ValueError, match="`a`"):
        sa.gradient_correlation(a[:2, :2], b[:2, :2])


def test_mutual_information_bins(pair):
    a, b = pair
    with pytest.raises(ValueError, match="`bins`"):
        sa.mutual_information(a, b, bins=1)
    with pytest.raises(TypeError, match="`bins`"):
        sa.mutual_information(a, b, bins=8.0)


def test_empty_images():
    with pytest.raises(ValueError, match="`b`"):
        sa.ncc(np.zeros(0), np.zeros(0))


def test_similarity_non_numeric(pair):
    a, _ = pair
    with pytest.raises(TypeError, match="`b`"):
        sa.ncc(a, "image")


def test_similarity_mask_of_the_wrong_size(pair):
    a, b = pair
    with pytest.raises(ValueError, match="`mask`"):
        sa.ncc(a, b, mask=np.ones(5, dtype=bool))
    with pytest.raises(ValueError, match="`mask`"):
        sa.mutual_information(a, b, mask=np.ones((3, 3), dtype=bool))


def test_ncc_with_a_nan_pixel_is_not_silently_zero(pair):
    # an image with one NaN pixel compared with itself: ignoring the pixel gives 1, propagating
    # it gives NaN, rejecting it raises -- but 0.0 ("uncorrelated") is wrong on every reading
    a, _ = pair
    an = a.copy()
    an[3, 4] = np.nan
    try:
        r = sa.ncc(an, an)
    except ValueError:
        return
    assert np.isnan(r) or r == pytest.approx(1.0), r
