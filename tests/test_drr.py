"""Digitally reconstructed radiographs and image similarity (issue 4, items 3, 4 and 5).

Oracles: the analytic chord of each pixel's ray through a box of voxels (slab method in index
space), an exact line integral by sorting every voxel-plane crossing (no incremental
traversal), the analytic line integral of a Gaussian, re-indexing a volume (flip, axis swap)
without moving it in the world, the real chest CT sampled with ``scipy.ndimage`` along a few
rays, and numpy implementations of NCC, gradient correlation, mutual information and entropy.

DiffDRR (issue item 5, last bullet) needs torch, which is not installed here: that comparison
lives in ``benchmarks/``.
"""

from __future__ import annotations

import csv
import threading

import numpy as np
import pytest
from conftest import require
from geometry_oracles import random_rotation
from scipy.ndimage import map_coordinates
from xray_oracles import (
    box_chords,
    entropy_ref,
    exact_line_integral,
    gradient_correlation_ref,
    hu_to_mu,
    mutual_information_ref,
    ncc_ref,
    pixel_grid,
    ray_in_index_space,
    slab_interval,
)

import shapeatlas as sa

MU_WATER = sa.xray.MU_WATER


def _flip_rotation(seed: int) -> np.ndarray:
    return random_rotation(np.random.default_rng(seed)) @ np.diag([1.0, -1.0, 1.0])


def _centre(vol: sa.Volume) -> np.ndarray:
    return vol.index_to_world([(np.array(vol.shape) - 1) / 2.0])[0]


def _chords(vol: sa.Volume, view: sa.View) -> np.ndarray:
    o, d = view.rays(pixel_grid(view.width, view.height))
    return box_chords(vol.shape, vol.spacing, vol.origin, vol.direction, o[0], d).reshape(
        view.shape
    )


# ---------------------------------------------------------------- homogeneous boxes
BOX_GEOMETRIES = {
    "identity": ((20, 30, 25), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), np.eye(3)),
    "anisotropic": ((20, 30, 25), (0.7, 1.3, 2.0), (10.0, -20.0, 5.0), np.eye(3)),
    "rotated_flipped": ((20, 30, 25), (0.7, 1.3, 2.0), (10.0, -20.0, 5.0), _flip_rotation(0)),
    "ct_like_flip_x": (
        (40, 36, 12),
        (0.703125, 0.703125, 2.5),
        (166.0, -187.6, -340.0),
        np.diag([-1.0, 1, 1]),
    ),
}


def _box_views(vol: sa.Volume) -> list[sa.View]:
    c = _centre(vol)
    return [
        # oblique, box partly outside the detector (some rays miss), non-square detector
        sa.View.from_c_arm(800, 400, 0.8, (96, 80), 33.0, -20.0, isocenter=c),
        # the box fills the detector
        sa.View.from_c_arm(800, 400, 0.3, (64, 48), 90.0, 0.0, isocenter=c + [3, 1, 2]),
        # axis-aligned rays (beam along +y at zero angles)
        sa.View.from_c_arm(1000, 500, 0.6, (40, 40), isocenter=c),
        # the source inside the box: the chord starts at the source
        sa.View.from_c_arm(10.0, 5.0, 0.3, (32, 32), 10.0, 5.0, isocenter=c),
    ]


@pytest.mark.parametrize("geom", list(BOX_GEOMETRIES))
def test_siddon_homogeneous_box_is_path_length_times_value(geom):
    shape, spacing, origin, direction = BOX_GEOMETRIES[geom]
    mu = 0.37
    vol = sa.Volume(np.full(shape, mu), spacing, origin, direction)
    for view in _box_views(vol):
        img = sa.drr(vol, view, attenuation=None)
        assert img.dtype == np.float32 and img.shape == view.shape
        length = _chords(vol, view)
        expected = mu * length
        assert (length > 0).any()
        # relative error < 1e-6 (against at least one voxel's worth, for grazing rays)
        err = np.abs(img - expected) / np.maximum(expected, mu)
        assert err.max() < 1e-6, (geom, err.max())
        # rays that miss the box integrate nothing
        assert (img[length == 0] == 0).all()


def test_siddon_box_source_inside_integrates_from_the_source():
    shape, spacing, origin, direction = BOX_GEOMETRIES["rotated_flipped"]
    vol = sa.Volume(np.full(shape, 2.0), spacing, origin, direction)
    view = _box_views(vol)[3]
    idx = vol.world_to_index([view.source])[0]
    assert ((idx > -0.5) & (idx < np.array(shape) - 0.5)).all()
    length = _chords(vol, view)
    img = sa.drr(vol, view, attenuation=None)
    np.testing.assert_allclose(img, 2.0 * length, rtol=1e-6, atol=0)
    # shorter than the full chord through the box
    o, d = view.rays([[16.0, 16.0]])
    far = o[0] + 1000.0 * d[0]
    full = box_chords(shape, spacing, origin, direction, far, -d)[0]
    assert length[16, 16] < full


def test_box_behind_the_source_is_an_error():
    vol = sa.Volume(np.ones((10, 10, 10)), 1.0, (0, 0, 0))
    view = sa.View.from_c_arm(1000, 600, 0.5, (32, 32), primary_angle=180, isocenter=(5, -900, 5))
    assert (view.depth(vol.voxel_centres()) < 0).all()
    with pytest.raises(ValueError, match="behind the source"):
        sa.drr(vol, view, attenuation=None)


@pytest.mark.parametrize(
    ("hu", "factor"), [(1000.0, 2.0), (0.0, 1.0), (500.0, 1.5), (-1000.0, 0.0), (-2000.0, 0.0)]
)
def test_hounsfield_conversion(hu, factor):
    shape, spacing, origin, direction = BOX_GEOMETRIES["rotated_flipped"]
    vol = sa.Volume(np.full(shape, hu), spacing, origin, direction)
    view = _box_views(vol)[0]
    length = _chords(vol, view)
    for mu_water, kw in ((MU_WATER, {}), (0.031, {"mu_water": 0.031})):
        img = sa.drr(vol, view, **kw)  # attenuation="hu" is the default
        expected = factor * mu_water * length
        assert np.abs(img - expected).max() <= 1e-6 * max(expected.max(), mu_water)
        if factor == 0.0:
            assert not img.any()
    np.testing.assert_array_equal(sa.drr(vol, view, attenuation="hu"), sa.drr(vol, view))
    assert MU_WATER == 0.02


# ---------------------------------------------------------------- exact integral, any data
def test_siddon_random_volume_matches_sorted_crossings():
    rng = np.random.default_rng(5)
    shape, spacing, origin = (17, 23, 11), np.array([0.9, 1.4, 2.2]), np.array([3.0, -8.0, 40.0])
    direction = _flip_rotation(9)
    data = rng.uniform(0.0, 2.0, shape)
    vol = sa.Volume(data, spacing, origin, direction)
    c = _centre(vol)
    for view in (
        sa.View.from_c_arm(700, 350, 0.9, (48, 40), 17.0, 31.0, isocenter=c),
        sa.View.from_c_arm(900, 300, 0.5, (40, 48), -75.0, -12.0, isocenter=c + [4, -3, 2]),
    ):
        img = sa.drr(vol, view, attenuation=None)
        px = pixel_grid(view.width, view.height)[::7]
        o, d = view.rays(px)
        ref = np.array(
            [exact_line_integral(data, spacing, origin, direction, o[0], dk) for dk in d]
        )
        got = img[px[:, 1].astype(int), px[:, 0].astype(int)]
        assert (ref > 0).sum() > 50
        np.testing.assert_allclose(got, ref, rtol=2e-6, atol=1e-6)


def test_reindexed_volume_renders_the_same_image():
    # the same world image stored with a flipped axis, or with two axes swapped
    rng = np.random.default_rng(6)
    data = rng.uniform(0.0, 1.0, (14, 19, 9))
    spacing = np.array([0.8, 1.1, 1.9])
    origin = np.array([-5.0, 7.0, 2.0])
    direction = random_rotation(rng)
    vol = sa.Volume(data, spacing, origin, direction)
    n = np.array(data.shape)
    flip = sa.Volume(
        data[::-1].copy(),
        spacing,
        origin + direction[:, 0] * spacing[0] * (n[0] - 1),
        direction @ np.diag([-1.0, 1.0, 1.0]),
    )
    swap = sa.Volume(
        data.transpose(1, 0, 2).copy(), spacing[[1, 0, 2]], origin, direction[:, [1, 0, 2]]
    )
    np.testing.assert_allclose(flip.voxel_centres()[0], vol.index_to_world([[n[0] - 1, 0, 0]])[0])
    view = sa.View.from_c_arm(800, 400, 0.7, (48, 48), 21.0, -14.0, isocenter=_centre(vol))
    ref = sa.drr(vol, view, attenuation=None)
    assert ref.max() > 0
    for other in (flip, swap):
        for method in ("siddon", "trilinear"):
            a = sa.drr(vol, view, attenuation=None, method=method)
            b = sa.drr(other, view, attenuation=None, method=method)
            np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-5 * a.max())


# ---------------------------------------------------------------- trilinear marching
def _gaussian_volume():
    shape = (64, 72, 56)
    spacing = np.array([1.0, 0.9, 1.25])
    direction = _flip_rotation(4)
    vol0 = sa.Volume(np.zeros(shape), spacing, (-10.0, 20.0, 5.0), direction)
    c = _centre(vol0)
    cov = np.diag([8.0, 7.5, 7.0]) ** 2
    a = np.linalg.inv(cov)
    x = vol0.voxel_centres() - c
    g = np.exp(-0.5 * np.einsum("ij,jk,ik->i", x, a, x)).reshape(shape)
    return vol0.with_data(g), c, a


def test_trilinear_agrees_with_siddon_and_the_analytic_integral_on_a_smooth_volume():
    vol, c, a = _gaussian_volume()
    view = sa.View.from_c_arm(800, 400, 2.0, (64, 56), 25.0, 15.0, isocenter=c)
    sid = sa.drr(vol, view, attenuation=None)
    tri = sa.drr(vol, view, attenuation=None, method="trilinear")
    fine = sa.drr(vol, view, attenuation=None, method="trilinear", step=0.1)
    o, d = view.rays(pixel_grid(view.width, view.height))
    p = o - c
    dad = np.einsum("ij,jk,ik->i", d, a, d)
    pad = np.einsum("ij,jk,ik->i", p, a, d)
    pap = np.einsum("ij,jk,ik->i", p, a, p)
    ref = (np.sqrt(2 * np.pi / dad) * np.exp(-0.5 * (pap - pad**2 / dad))).reshape(view.shape)
    m = ref > 0.1 * ref.max()
    assert m.sum() > 200
    assert np.abs(tri - sid)[m].max() / sid[m].max() < 0.01
    assert (np.abs(tri - sid) / sid)[m].max() < 0.01
    for img in (sid, tri, fine):
        assert (np.abs(img - ref) / ref)[m].max() < 0.01
    # the step is a sampling detail: 0.1 mm and the default (half a voxel) agree closely
    assert (np.abs(fine - tri) / tri)[m].max() < 2e-3


def test_trilinear_homogeneous_box_inside_the_outer_voxel_centres():
    # trilinear marching spans the outer voxel centres: chord of the box [0, n − 1]
    shape, spacing, origin, direction = BOX_GEOMETRIES["rotated_flipped"]
    vol = sa.Volume(np.full(shape, 1.5), spacing, origin, direction)
    view = _box_views(vol)[1]
    o, d = view.rays(pixel_grid(view.width, view.height))
    p0, dp = ray_in_index_space(origin, spacing, direction, o[0], d)
    t0, t1 = slab_interval(p0, dp, 0.0, np.array(shape, float) - 1.0)
    length = np.maximum(t1 - t0, 0).reshape(view.shape)
    img = sa.drr(vol, view, attenuation=None, method="trilinear", step=0.05)
    inside = length > 1.0
    np.testing.assert_allclose(img[inside], 1.5 * length[inside], rtol=1e-3)


# ---------------------------------------------------------------- labels
def test_labels_render_only_those_labels():
    rng = np.random.default_rng(8)
    shape = (24, 20, 16)
    hu = rng.uniform(-1000.0, 1500.0, shape)
    lab = rng.integers(0, 4, shape).astype(np.uint8)
    lab[:, :, :4] = 0
    geom = dict(spacing=(0.9, 1.1, 1.6), origin=(4.0, -3.0, 2.0), direction=_flip_rotation(2))
    vol = sa.Volume(hu, **geom)
    labels = sa.Volume(lab, **geom)
    view = sa.View.from_c_arm(700, 350, 0.6, (48, 40), 40.0, 10.0, isocenter=_centre(vol))
    for ids in ([1], [1, 3], [2, 3, 99], None):
        keep = lab != 0 if ids is None else np.isin(lab, ids)
        for method in ("siddon", "trilinear"):
            # attenuation=None: other voxels zeroed
            got = sa.drr(vol, view, attenuation=None, labels=labels, label_ids=ids, method=method)
            ref = sa.drr(
                vol.with_data(np.where(keep, hu, 0.0)), view, attenuation=None, method=method
            )
            np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-5)
            # HU: other voxels set to air (−1000 HU: no attenuation)
            got = sa.drr(vol, view, labels=labels, label_ids=ids, method=method)
            ref = sa.drr(vol.with_data(np.where(keep, hu, -1000.0)), view, method=method)
            np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)
    # labels in the list that are absent render nothing; the parts add up to the whole
    assert not sa.drr(vol, view, labels=labels, label_ids=[42]).any()
    parts = sum(sa.drr(vol, view, labels=labels, label_ids=[k]) for k in (1, 2, 3))
    whole = sa.drr(vol, view, labels=labels)
    np.testing.assert_allclose(parts, whole, rtol=1e-5, atol=1e-5)


def test_drr_is_thread_safe():
    vol, c, _ = _gaussian_volume()
    view = sa.View.from_c_arm(800, 400, 0.8, (64, 64), 10.0, 5.0, isocenter=c)
    ref = sa.drr(vol, view, attenuation=None)
    out: list[np.ndarray] = [None] * 4  # type: ignore[list-item]

    def work(i):
        out[i] = sa.drr(vol, view, attenuation=None)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for img in out:
        np.testing.assert_array_equal(img, ref)


# ---------------------------------------------------------------- the real chest CT
@pytest.fixture(scope="module")
def ct_dir(data_dir):
    return data_dir / "lidc-chest-ct-diffdrr"


@pytest.fixture(scope="module")
def ct(ct_dir):
    return sa.Volume.from_nifti(require(ct_dir / "cxr.nii.gz"), dtype=np.float64)


@pytest.fixture(scope="module")
def ct_labels(ct_dir):
    return sa.Volume.from_nifti(require(ct_dir / "mask.nii.gz"))


@pytest.fixture(scope="module")
def structures(ct_dir):
    with open(require(ct_dir / "structures.csv"), newline="") as fh:
        return {row["structure"]: int(row["id"]) for row in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def pa_view(ct):
    # 128 × 4 mm at the detector, magnification 2: a 256 mm field at the isocentre
    return sa.View.from_c_arm(1020.0, 510.0, 4.0, (128, 128), isocenter=_centre(ct))


@pytest.fixture(scope="module")
def ct_drr(ct, pa_view):
    return sa.drr(ct, pa_view)


def test_ct_geometry(ct):
    assert ct.shape == (512, 512, 133)
    np.testing.assert_allclose(ct.spacing, [0.703125, 0.703125, 2.5])
    np.testing.assert_allclose(ct.direction, np.diag([-1.0, 1.0, 1.0]), atol=1e-12)


def test_ct_pa_drr_is_finite_non_negative_and_shows_the_spine(
    ct_drr, pa_view, ct, ct_labels, structures
):
    img = ct_drr
    assert img.shape == (128, 128) and img.dtype == np.float32
    assert np.isfinite(img).all() and (img >= 0).all() and img.max() > 1.0
    lab = np.asarray(ct_labels.data)

    def pixel_of(names):
        ids = [structures[n] for n in names]
        idx = np.argwhere(np.isin(lab, ids)).mean(axis=0)
        uv = pa_view.project(ct.index_to_world([idx]))[0]
        j, i = np.round(uv).astype(int)
        assert 3 <= i < 125 and 3 <= j < 125, (names, uv)
        return i, j

    spine = [n for n in structures if n.startswith("vertebrae_T")]
    si, sj = pixel_of(spine)
    for lung in (
        ["lung_upper_lobe_right", "lung_lower_lobe_right", "lung_middle_lobe_right"],
        ["lung_upper_lobe_left", "lung_lower_lobe_left"],
    ):
        li, lj = pixel_of(lung)
        # the lungs are lateral to the spine ...
        assert abs(lj - sj) > 15
        # ... and the X-ray passes them far more easily than the spine
        lung_val = img[li - 2 : li + 3, lj - 2 : lj + 3].mean()
        spine_val = img[si - 2 : si + 3, sj - 2 : sj + 3].mean()
        assert spine_val > 1.3 * lung_val, (spine_val, lung_val)


def test_ct_drr_matches_a_numpy_line_integral(ct, pa_view, ct_drr):
    a_inv = np.linalg.inv(ct.affine)
    px = np.array([[64, 64], [30, 70], [100, 40], [10, 10], [90, 110], [64, 5], [120, 64]], float)
    o, d = pa_view.rays(px)
    step = 0.1
    t = np.arange(0.0, 1020.0, step) + step / 2
    hi = np.array(ct.shape) - 0.5
    for k in range(len(px)):
        pts = o[k] + t[:, None] * d[k]
        idx = pts @ a_inv[:3, :3].T + a_inv[:3, 3]
        inside = np.all((idx >= -0.5) & (idx < hi), axis=1)
        vals = map_coordinates(ct.data, idx[inside].T, order=0, mode="nearest")
        ref = hu_to_mu(vals, MU_WATER).sum() * step
        got = float(ct_drr[int(px[k, 1]), int(px[k, 0])])
        assert got == pytest.approx(ref, rel=0.01), (px[k], got, ref)


def test_ct_trilinear_is_close_to_siddon(ct, pa_view, ct_drr):
    tri = sa.drr(ct, pa_view, method="trilinear")
    assert np.corrcoef(tri.ravel(), ct_drr.ravel())[0, 1] > 0.999
    assert np.abs(tri - ct_drr).max() < 0.05 * ct_drr.max()


def test_ct_one_bone_label(ct, pa_view, ct_drr, ct_labels, structures):
    ids = [v for k, v in structures.items() if k.startswith("vertebrae")]
    bone = sa.drr(ct, pa_view, labels=ct_labels, label_ids=ids)
    assert (bone >= 0).all() and (bone <= ct_drr + 1e-4).all()
    lab = np.asarray(ct_labels.data)
    ref = sa.drr(ct.with_data(np.where(np.isin(lab, ids), ct.data, -1000.0)), pa_view)
    np.testing.assert_allclose(bone, ref, rtol=1e-6, atol=1e-6)
    # the spine is a vertical band: most columns (of a 256 mm field) see no vertebra at all
    cols = (bone > 0.05).any(axis=0)
    assert 10 < cols.sum() < 64
    rows = (bone > 0.05).any(axis=1)
    assert rows.sum() > 100


# ---------------------------------------------------------------- image similarity
@pytest.fixture(scope="module")
def images():
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:64, 0:80]
    a = np.sin(x / 7.0) + np.cos(y / 5.0 + x / 11.0) + 0.1 * rng.normal(size=x.shape)
    b = 0.5 * a + np.exp(-((x - 40) ** 2 + (y - 30) ** 2) / 200.0) + 0.2 * rng.normal(size=x.shape)
    return a, b


def test_ncc_of_an_intensity_affine_copy_is_one(images):
    a, _ = images
    for scale, shift in ((1.0, 0.0), (3.0, 2.0), (0.01, -50.0), (1e4, 1e3)):
        assert sa.ncc(a, scale * a + shift) == pytest.approx(1.0, abs=1e-12)
        assert sa.ncc(a, -scale * a + shift) == pytest.approx(-1.0, abs=1e-12)
        assert sa.gradient_correlation(a, scale * a + shift) == pytest.approx(1.0, abs=1e-12)
        assert sa.gradient_correlation(a, -scale * a + shift) == pytest.approx(-1.0, abs=1e-12)


def test_similarity_against_numpy_references(images):
    a, b = images
    assert sa.ncc(a, b) == pytest.approx(ncc_ref(a, b), abs=1e-10)
    assert sa.gradient_correlation(a, b) == pytest.approx(gradient_correlation_ref(a, b), abs=1e-10)
    for bins in (2, 7, 32, 64):
        assert sa.mutual_information(a, b, bins=bins) == pytest.approx(
            mutual_information_ref(a, b, bins), abs=1e-10
        )
    assert sa.mutual_information(a, b) == pytest.approx(mutual_information_ref(a, b, 32), abs=1e-10)
    # any shape for NCC and MI (they see pixels), same result
    assert sa.ncc(a.ravel(), b.ravel()) == pytest.approx(ncc_ref(a, b), abs=1e-10)
    assert sa.mutual_information(a[None], b[None]) == pytest.approx(
        mutual_information_ref(a, b, 32), abs=1e-10
    )
    # symmetric
    assert sa.ncc(b, a) == pytest.approx(sa.ncc(a, b), abs=1e-14)
    assert sa.mutual_information(b, a) == pytest.approx(sa.mutual_information(a, b), abs=1e-12)


def test_similarity_with_a_mask(images):
    a, b = images
    m = np.random.default_rng(1).random(a.shape) > 0.3
    assert sa.ncc(a, b, mask=m) == pytest.approx(ncc_ref(a[m], b[m]), abs=1e-10)
    assert sa.mutual_information(a, b, mask=m) == pytest.approx(
        mutual_information_ref(a[m], b[m], 32), abs=1e-10
    )


def test_mutual_information_of_independent_noise_is_about_zero():
    rng = np.random.default_rng(2)
    n1 = rng.normal(size=(256, 256))
    n2 = rng.normal(size=(256, 256))
    bins = 16
    mi = sa.mutual_information(n1, n2, bins=bins)
    bias = (bins - 1) ** 2 / (2 * n1.size)  # Miller–Madow bias of the plug-in estimate
    assert 0.0 <= mi < 3 * bias
    assert mi == pytest.approx(mutual_information_ref(n1, n2, bins), abs=1e-10)
    # while a dependent image shares a lot
    assert sa.mutual_information(n1, n1 + 0.3 * n2, bins=bins) > 0.5


def test_mutual_information_of_an_image_with_itself_is_its_entropy(images):
    a, _ = images
    for bins in (8, 16, 32):
        h = entropy_ref(a, bins)
        assert sa.mutual_information(a, a, bins=bins) == pytest.approx(h, abs=1e-10)
        # invariant to monotone affine maps of either image (same binning up to order)
        assert sa.mutual_information(a, 3 * a + 2, bins=bins) == pytest.approx(h, abs=1e-10)
        assert h <= np.log(bins) + 1e-12


def test_ncc_of_a_constant_image_is_zero(images):
    a, _ = images
    assert sa.ncc(a, np.full_like(a, 5.0)) == 0.0
    assert sa.gradient_correlation(a, np.full_like(a, 5.0)) == 0.0


def test_ncc_of_a_drr_with_itself_and_a_shifted_view(ct_drr):
    img = ct_drr.astype(np.float64)
    assert sa.ncc(img, img) == pytest.approx(1.0, abs=1e-12)
    shifted = np.roll(img, 5, axis=1)
    assert sa.ncc(img, shifted) < sa.ncc(img, img)
    assert sa.ncc(img, shifted) == pytest.approx(ncc_ref(img, shifted), abs=1e-10)
    assert sa.gradient_correlation(img, shifted) == pytest.approx(
        gradient_correlation_ref(img, shifted), abs=1e-10
    )
    assert sa.mutual_information(img, shifted) == pytest.approx(
        mutual_information_ref(img, shifted, 32), abs=1e-10
    )


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("method", ["siddon", "trilinear"])
def test_volume_read_in_place_in_any_order(dtype, method):
    """A Fortran-ordered volume (as nibabel returns NIfTI data) and a float32 one render
    exactly the image of the C-ordered float64 copy, labels included; ``sample`` too."""
    rng = np.random.default_rng(5)
    c = np.ascontiguousarray(rng.uniform(-1000, 1500, (23, 19, 17)).astype(dtype))
    f = np.asfortranarray(c)
    assert f.flags.f_contiguous and not f.flags.c_contiguous
    geo = {"spacing": (1.2, 0.9, 1.5), "origin": (-14.0, -9.0, -12.0)}
    vc, vf = sa.Volume(c.astype(np.float64), **geo), sa.Volume(f, **geo)
    labels_c = sa.Volume((c > 300).astype(np.int16), **geo)
    labels_f = sa.Volume(np.asfortranarray(labels_c.data), **geo)
    view = sa.View.from_c_arm(600, 400, 0.6, (48, 40), primary_angle=25, isocenter=(0, 0, 0))
    a = sa.drr(vc, view, method=method)
    b = sa.drr(vf, view, method=method)
    assert a.max() > 0
    np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-6 * a.max())
    la = sa.drr(vc, view, method=method, labels=labels_c)
    lb = sa.drr(vf, view, method=method, labels=labels_f)
    lc = sa.drr(vf, view, method=method, labels=labels_c)  # labels in the other order
    assert 0 < la.max() < a.max()
    np.testing.assert_allclose(lb, la, rtol=1e-6, atol=1e-6 * la.max())
    np.testing.assert_allclose(lc, la, rtol=1e-6, atol=1e-6 * la.max())
    pts = vc.index_to_world(rng.uniform(0, 16, (200, 3)))
    np.testing.assert_allclose(vf.sample(pts), vc.sample(pts), rtol=1e-12)
    np.testing.assert_allclose(vf.sample(pts, order=0), vc.sample(pts, order=0), rtol=1e-12)
