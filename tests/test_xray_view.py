"""Calibrated views (issue 4, item 1, and the view part of item 7).

Oracles: ``P = K [R | t]`` multiplied out in numpy, the camera centre ``−Rᵀ t``, the C-arm
geometry written out by hand (source distance, magnification ``SDD / SID``, rotation of the
source about the patient axes), and JSON as the standard library reads it.
"""

from __future__ import annotations

import json
import os
import pathlib

import numpy as np
import pytest
from geometry_oracles import random_rotation

import shapeatlas as sa


def _rz(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _random_k(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [
            [rng.uniform(200, 3000), rng.uniform(-5, 5), rng.uniform(-100, 700)],
            [0.0, rng.uniform(200, 3000), rng.uniform(-100, 700)],
            [0.0, 0.0, 1.0],
        ]
    )


K0 = np.array([[1200.0, 0.5, 255.5], [0.0, 1180.0, 250.0], [0.0, 0.0, 1.0]])
R0 = _rz(30.0) @ _rx(-20.0)
T0 = np.array([10.0, -20.0, 1000.0])


@pytest.fixture
def view0() -> sa.View:
    return sa.View.from_intrinsics(K0, R0, T0, 512, 500)


# ---------------------------------------------------------------- projection of known points
def test_projection_of_known_points_matches_hand_computed_p(view0):
    p = K0 @ np.hstack([R0, T0[:, None]])
    np.testing.assert_allclose(view0.matrix, p, rtol=0, atol=1e-9)
    x = np.array([[0.0, 0.0, 0.0], [50.0, -30.0, 20.0], [-100.0, 80.0, -60.0], [5, 5, 5]])
    h = p @ np.hstack([x, np.ones((len(x), 1))]).T
    expected = (h[:2] / h[2]).T
    np.testing.assert_allclose(view0.project(x), expected, rtol=0, atol=1e-9)
    # depth: the third homogeneous coordinate, which is the z of the camera frame (mm)
    np.testing.assert_allclose(view0.depth(x), h[2], rtol=1e-12)
    np.testing.assert_allclose(view0.depth(x), (x @ R0.T + T0)[:, 2], rtol=1e-12)


def test_pixel_convention_centre_of_top_left_pixel_is_zero():
    # world plane z = 0 maps to pixels (u, v) = (x, y): K = diag(100, 100, 1), camera 100 mm away
    view = sa.View.from_intrinsics(np.diag([100.0, 100.0, 1.0]), np.eye(3), [0, 0, 100.0], 16, 12)
    np.testing.assert_allclose(
        view.project([[0, 0, 0], [3, 7, 0], [15, 11, 0]]), [[0, 0], [3, 7], [15, 11]], atol=1e-12
    )
    # a tiny triangle around (u, v) = (7, 3) rasterizes into the image array at row 3, column 7
    tri = sa.Mesh(np.array([[6.8, 2.8, 0], [7.3, 2.8, 0], [7.0, 3.3, 0]]), np.array([[0, 1, 2]]))
    mask = sa.project_mask(tri, view)
    assert mask.shape == (12, 16) == view.shape
    assert np.argwhere(mask).tolist() == [[3, 7]]


def test_project_accepts_no_points(view0):
    assert view0.project(np.zeros((0, 3))).shape == (0, 2)
    assert view0.depth(np.zeros((0, 3))).shape == (0,)


# ---------------------------------------------------------------- decomposition and source
def test_decompose_round_trip_random_views():
    rng = np.random.default_rng(3)
    for _ in range(100):
        k = _random_k(rng)
        r = random_rotation(rng)
        t = rng.normal(scale=500.0, size=3)
        view = sa.View.from_intrinsics(k, r, t, 640, 480)
        k2, r2, t2 = view.decompose()
        np.testing.assert_allclose(k2, k, rtol=0, atol=1e-9 * np.abs(k).max())
        np.testing.assert_allclose(r2, r, rtol=0, atol=1e-10)
        np.testing.assert_allclose(t2, t, rtol=0, atol=1e-9 * np.abs(t).max())
        assert np.allclose(np.tril(k2, -1), 0) and (np.diag(k2) > 0).all() and k2[2, 2] == 1.0
        np.testing.assert_allclose(r2 @ r2.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r2) == pytest.approx(1.0, abs=1e-12)
        # the source is the camera centre −Rᵀ t
        np.testing.assert_allclose(view.source, -r.T @ t, rtol=0, atol=1e-9 * np.abs(t).max())
        # ... the one point that P sends to zero
        np.testing.assert_allclose(view.matrix @ np.append(view.source, 1.0), 0, atol=1e-6)


def test_decompose_of_a_scaled_or_negated_matrix_recovers_k_r_t():
    rng = np.random.default_rng(7)
    for s in (1e-3, 0.5, 7.0, -1.0, -3.5):
        k = _random_k(rng)
        r = random_rotation(rng)
        t = rng.normal(scale=300.0, size=3)
        view = sa.View(s * k @ np.hstack([r, t[:, None]]), 300, 200)
        k2, r2, t2 = view.decompose()
        np.testing.assert_allclose(k2, k, atol=1e-9 * np.abs(k).max())
        np.testing.assert_allclose(r2, r, atol=1e-10)
        np.testing.assert_allclose(t2, t, atol=1e-9 * np.abs(t).max())


def test_negated_matrix_is_the_same_view(view0):
    neg = sa.View(-view0.matrix, view0.width, view0.height)
    np.testing.assert_array_equal(neg.matrix, view0.matrix)
    np.testing.assert_allclose(neg.source, view0.source, atol=1e-9)
    x = np.array([[0.0, 0.0, 0.0], [30.0, 40.0, -50.0]])
    np.testing.assert_allclose(neg.project(x), view0.project(x), atol=1e-12)
    np.testing.assert_allclose(neg.depth(x), view0.depth(x), atol=1e-9)
    assert (neg.depth(x) > 0).all()
    # a positive rescaling projects identically too
    big = sa.View(4.0 * view0.matrix, view0.width, view0.height)
    np.testing.assert_allclose(big.project(x), view0.project(x), atol=1e-9)
    np.testing.assert_allclose(big.source, view0.source, atol=1e-9)


def test_view_is_immutable(view0):
    for arr in (view0.matrix, view0.source):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    k, r, t = view0.decompose()
    k[0, 0] = -1.0  # a copy: the view keeps its own
    assert view0.decompose()[0][0, 0] == pytest.approx(K0[0, 0])


# ---------------------------------------------------------------- rays
def test_rays_round_trip(view0):
    rng = np.random.default_rng(11)
    px = np.column_stack([rng.uniform(-50, 560, 200), rng.uniform(-50, 550, 200)])
    origins, dirs = view0.rays(px)
    assert origins.shape == (200, 3) and dirs.shape == (200, 3)
    np.testing.assert_allclose(origins, np.tile(view0.source, (200, 1)), atol=0)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    for lam in (1.0, 250.0, 1e4):
        x = origins + lam * dirs
        np.testing.assert_allclose(view0.project(x), px, rtol=0, atol=1e-7)
        # in front of the source, at depth proportional to the distance along the ray
        assert (view0.depth(x) > 0).all()
    np.testing.assert_allclose(
        view0.depth(origins + 2 * dirs), 2 * view0.depth(origins + dirs), rtol=1e-9
    )
    assert view0.rays(np.zeros((0, 2)))[1].shape == (0, 3)


def test_principal_ray_is_the_optical_axis(view0):
    # the ray through the principal point runs along the third row of R
    _, d = view0.rays([[K0[0, 2], K0[1, 2]]])
    np.testing.assert_allclose(d[0], R0[2], atol=1e-12)


# ---------------------------------------------------------------- depth and points behind
def test_depth_sign_and_nan_behind_the_source(view0):
    _, d = view0.rays([[100.0, 200.0], [400.0, 30.0]])
    s = view0.source
    front = s + 500.0 * d
    behind = s - 500.0 * d
    pts = np.vstack([front[0], behind[0], front[1], behind[1], s])
    depth = view0.depth(pts)
    assert depth[0] > 0 and depth[2] > 0
    assert depth[1] < 0 and depth[3] < 0
    assert depth[4] == pytest.approx(0.0, abs=1e-9)
    uv = view0.project(pts)
    assert np.isfinite(uv[[0, 2]]).all()
    np.testing.assert_allclose(uv[[0, 2]], [[100.0, 200.0], [400.0, 30.0]], atol=1e-8)
    # behind the source: a NaN row, not the mirrored pixel (the source itself has a depth of
    # rounding size, either sign, so it is not asserted on)
    assert np.isnan(uv[[1, 3]]).all()
    # the depth of a from_intrinsics view with K[2, 2] = 1 is the distance along the axis (mm)
    np.testing.assert_allclose(depth[0], 500.0 * d[0] @ R0[2], rtol=1e-9)


# ---------------------------------------------------------------- C-arm geometry
@pytest.mark.parametrize("iso", [(0.0, 0.0, 0.0), (12.0, -40.0, 250.0)])
def test_c_arm_at_zero_angles(iso):
    sdd, sid, w, h = 1020.0, 510.0, 200, 150
    ps = (0.5, 0.8)
    iso = np.array(iso)
    view = sa.View.from_c_arm(sdd, sid, ps, (w, h), isocenter=iso)
    assert (view.width, view.height, view.shape) == (w, h, (h, w))
    assert view.pixel_spacing == (0.5, 0.8)
    # the isocentre projects to the detector centre
    np.testing.assert_allclose(view.project([iso])[0], [(w - 1) / 2, (h - 1) / 2], atol=1e-9)
    # the source sits SID before the isocentre on the −y side (beam along +y)
    np.testing.assert_allclose(view.source, iso + [0.0, -sid, 0.0], atol=1e-9)
    assert np.linalg.norm(view.source - iso) == pytest.approx(sid)
    np.testing.assert_allclose(view.depth([iso]), [sid], rtol=1e-12)
    # magnification SDD/SID: 10 mm at the isocentre, across and along the detector
    c = view.project([iso])[0]
    px = view.project([iso + [10.0, 0, 0], iso + [0, 0, 10.0], iso + [0, 0, -10.0]])
    mag = sdd / sid
    np.testing.assert_allclose(px[0] - c, [10.0 * mag / ps[0], 0.0], atol=1e-9)  # columns +x
    np.testing.assert_allclose(px[1] - c, [0.0, -10.0 * mag / ps[1]], atol=1e-9)  # rows −z
    np.testing.assert_allclose(px[2] - c, [0.0, 10.0 * mag / ps[1]], atol=1e-9)
    k, r, _ = view.decompose()
    np.testing.assert_allclose(
        k, [[sdd / ps[0], 0, (w - 1) / 2], [0, sdd / ps[1], (h - 1) / 2], [0, 0, 1]], atol=1e-9
    )
    np.testing.assert_allclose(r[2], [0.0, 1.0, 0.0], atol=1e-12)  # viewing direction +y


@pytest.mark.parametrize("angle", [-135.0, -30.0, 45.0, 90.0, 180.0])
def test_c_arm_primary_angle_rotates_the_source_about_z(angle):
    iso = np.array([5.0, -7.0, 30.0])
    sid = 600.0
    base = sa.View.from_c_arm(1000.0, sid, 0.6, (128, 96), isocenter=iso)
    view = sa.View.from_c_arm(1000.0, sid, 0.6, (128, 96), primary_angle=angle, isocenter=iso)
    np.testing.assert_allclose(view.source - iso, _rz(angle) @ (base.source - iso), atol=1e-9)
    a = np.deg2rad(angle)
    np.testing.assert_allclose(
        view.source, iso + sid * np.array([np.sin(a), -np.cos(a), 0.0]), atol=1e-9
    )
    # still centred and still head up: +z goes up the image (smaller v) in the centre column
    c = view.project([iso])[0]
    np.testing.assert_allclose(c, [63.5, 47.5], atol=1e-9)
    up = view.project([iso + [0, 0, 10.0]])[0]
    assert up[0] == pytest.approx(c[0], abs=1e-9) and up[1] < c[1]
    # the whole view is the base view rotated about z through the isocentre
    x = np.array([[10.0, 20.0, -30.0], [-40.0, 5.0, 12.0]])
    np.testing.assert_allclose(
        view.project(iso + (x - iso) @ _rz(angle).T), base.project(x), atol=1e-8
    )


@pytest.mark.parametrize("angle", [-40.0, 25.0, 60.0])
def test_c_arm_secondary_angle_rotates_the_source_about_x(angle):
    sid = 700.0
    base = sa.View.from_c_arm(1100.0, sid, 0.5, (64, 64))
    view = sa.View.from_c_arm(1100.0, sid, 0.5, (64, 64), secondary_angle=angle)
    np.testing.assert_allclose(view.source, _rx(angle) @ base.source, atol=1e-9)
    # both angles: the source stays at SID from the isocentre, which stays centred
    both = sa.View.from_c_arm(
        1100.0, sid, 0.5, (64, 64), primary_angle=33.0, secondary_angle=angle, isocenter=(1, 2, 3)
    )
    assert np.linalg.norm(both.source - [1, 2, 3]) == pytest.approx(sid)
    np.testing.assert_allclose(both.project([[1.0, 2.0, 3.0]])[0], [31.5, 31.5], atol=1e-9)


def test_c_arm_scalar_pixel_spacing_and_sizes():
    view = sa.View.from_c_arm(1000, 500, 1.6, (128, 64))
    assert view.pixel_spacing == (1.6, 1.6)
    assert view.shape == (64, 128)
    k, _, _ = view.decompose()
    np.testing.assert_allclose(np.diag(k)[:2], [1000 / 1.6, 1000 / 1.6])


# ---------------------------------------------------------------- JSON
def test_json_round_trip_string_and_file(tmp_path, view0):
    arm = sa.View.from_c_arm(
        1000, 600, (0.5, 0.8), (200, 100), primary_angle=20, isocenter=(1, 2, 3)
    )
    for view in (view0, arm):
        text = view.to_json()
        d = json.loads(text)
        assert set(d) == {"matrix", "width", "height", "pixel_spacing", "mirrored"}
        assert d["mirrored"] is False
        back = sa.View.from_json(text)
        np.testing.assert_array_equal(back.matrix, view.matrix)
        assert (back.width, back.height, back.pixel_spacing) == (
            view.width,
            view.height,
            view.pixel_spacing,
        )
        path = tmp_path / "view.json"
        written = view.to_json(path)
        assert written == text
        assert json.loads(path.read_text()) == d
        for src in (path, str(path)):
            again = sa.View.from_json(src)
            np.testing.assert_array_equal(again.matrix, view.matrix)
            assert again.pixel_spacing == view.pixel_spacing
            np.testing.assert_allclose(again.source, view.source, atol=1e-9)
    assert arm.pixel_spacing == (0.5, 0.8)
    assert sa.View.from_json(view0.to_json()).pixel_spacing is None
    # only the file itself is left behind (the temporary file was renamed onto it)
    assert sorted(os.listdir(tmp_path)) == ["view.json"]


def test_json_write_is_atomic(tmp_path, view0, monkeypatch):
    path = tmp_path / "view.json"
    old = sa.View.from_c_arm(1000, 600, 0.5, (10, 10))
    old.to_json(path)
    before = path.read_text()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(sa.io.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        view0.to_json(path)
    # the file is either the old view or the new one, never a partial write, and the
    # temporary file is gone
    assert path.read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.json"]
    monkeypatch.undo()
    view0.to_json(path)
    np.testing.assert_array_equal(sa.View.from_json(path).matrix, view0.matrix)


# ---------------------------------------------------------------- bad input
def _p() -> np.ndarray:
    return K0 @ np.hstack([R0, T0[:, None]])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_matrix(bad):
    p = _p()
    p[1, 3] = bad
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(p, 100, 100)
    p = _p()
    p[0, 0] = bad
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(p, 100, 100)


@pytest.mark.parametrize("shape", [(3, 3), (4, 4), (12,), (3, 4, 1)])
def test_matrix_of_the_wrong_shape(shape):
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(np.ones(shape), 100, 100)


def test_rank_deficient_left_block():
    p = _p()
    p[1, :3] = 2.0 * p[0, :3]
    with pytest.raises(ValueError, match="`matrix`.*invertible"):
        sa.View(p, 100, 100)
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View(np.zeros((3, 4)), 100, 100)
    # an intrinsics matrix with a zero focal length gives the same clear error
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View.from_intrinsics(np.diag([1.0, 0.0, 1.0]), np.eye(3), [0, 0, 1], 10, 10)


@pytest.mark.parametrize(("width", "height", "name"), [(0, 10, "width"), (10, 0, "height")])
def test_zero_image_size(width, height, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        sa.View(_p(), width, height)
    with pytest.raises(ValueError, match=f"`{name}`"):
        sa.View.from_intrinsics(K0, R0, T0, width, height)


def test_non_integer_image_size():
    with pytest.raises(TypeError, match="`width`"):
        sa.View(_p(), 100.0, 10)
    with pytest.raises(TypeError, match="`height`"):
        sa.View(_p(), 10, "10")


def test_r_not_a_rotation():
    with pytest.raises(ValueError, match="`R`"):
        sa.View.from_intrinsics(K0, np.diag([1.0, 1.0, -1.0]), T0, 10, 10)  # a reflection
    with pytest.raises(ValueError, match="`R`"):
        sa.View.from_intrinsics(K0, 2.0 * np.eye(3), T0, 10, 10)  # not orthonormal
    with pytest.raises(ValueError, match="`R`"):
        sa.View.from_intrinsics(K0, R0 + 1e-3, T0, 10, 10)


def test_intrinsics_of_the_wrong_shape_or_non_finite():
    with pytest.raises(ValueError, match="`K`"):
        sa.View.from_intrinsics(np.eye(2), R0, T0, 10, 10)
    with pytest.raises(ValueError, match="`t`"):
        sa.View.from_intrinsics(K0, R0, [0.0, 1.0], 10, 10)
    with pytest.raises(ValueError, match="`t`"):
        sa.View.from_intrinsics(K0, R0, [0.0, np.nan, 1.0], 10, 10)
    with pytest.raises(ValueError, match="`K`"):
        sa.View.from_intrinsics(np.full((3, 3), np.inf), R0, T0, 10, 10)


@pytest.mark.parametrize(
    ("sdd", "sid", "name"),
    [
        (0.0, 600.0, "source_to_detector"),
        (-1000.0, 600.0, "source_to_detector"),
        (1000.0, 0.0, "source_to_isocenter"),
        (1000.0, -5.0, "source_to_isocenter"),
        (np.nan, 600.0, "source_to_detector"),
        (1000.0, np.inf, "source_to_isocenter"),
    ],
)
def test_c_arm_bad_distances(sdd, sid, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        sa.View.from_c_arm(sdd, sid, 0.5, (64, 64))


def test_c_arm_detector_inside_the_isocentre_distance():
    # documented: source_to_detector > source_to_isocenter > 0 (the isocentre lies between the
    # source and the detector); a detector closer to the source than the isocentre is bad input
    with pytest.raises(ValueError, match="source_to_detector"):
        sa.View.from_c_arm(500.0, 600.0, 0.5, (64, 64))


@pytest.mark.parametrize("ps", [0.0, -0.5, (0.5, 0.0), (0.5, -1.0), np.nan, (np.inf, 1.0)])
def test_c_arm_bad_pixel_spacing(ps):
    with pytest.raises(ValueError, match="`pixel_spacing`"):
        sa.View.from_c_arm(1000.0, 600.0, ps, (64, 64))


def test_c_arm_pixel_spacing_of_the_wrong_length():
    with pytest.raises(ValueError, match="pixel_spacing"):
        sa.View.from_c_arm(1000.0, 600.0, (0.5, 0.5, 0.5), (64, 64))


def test_c_arm_bad_detector_size():
    with pytest.raises(ValueError, match="`detector_size`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (0, 64))
    with pytest.raises(ValueError, match="`detector_size`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 64, 3))
    with pytest.raises(TypeError, match="`detector_size`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64.5, 64))


def test_c_arm_bad_angles():
    with pytest.raises(ValueError, match="`primary_angle`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 64), primary_angle=np.inf)
    with pytest.raises(ValueError, match="`secondary_angle`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 64), secondary_angle=np.nan)
    with pytest.raises(ValueError, match="`isocenter`"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 64), isocenter=(0.0, np.nan, 0.0))


def test_c_arm_isocenter_of_the_wrong_shape():
    with pytest.raises(ValueError, match="isocenter"):
        sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 64), isocenter=(0.0, 0.0))


@pytest.mark.parametrize(
    "text",
    [
        '{"matrix": ',  # truncated
        "{matrix: 1}",  # not JSON
        '{"width": 3, "height": 4}',  # no matrix
        '{"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1]], "height": 4}',  # no width
    ],
)
def test_malformed_json(text, tmp_path):
    with pytest.raises(ValueError, match="view JSON"):
        sa.View.from_json(text)
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match="view JSON"):
        sa.View.from_json(path)


def test_json_with_bad_values_names_the_field():
    good = json.loads(sa.View.from_c_arm(1000, 600, 0.5, (10, 10)).to_json())
    bad = dict(good, matrix=[[1, 2, 3], [4, 5, 6]])
    with pytest.raises(ValueError, match="`matrix`"):
        sa.View.from_json(json.dumps(bad))
    bad = dict(good, width=0)
    with pytest.raises(ValueError, match="`width`"):
        sa.View.from_json(json.dumps(bad))
    bad = dict(good, height="10")
    with pytest.raises(TypeError, match="`height`"):
        sa.View.from_json(json.dumps(bad))


def test_json_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        sa.View.from_json(tmp_path / "nope.json")
    with pytest.raises(FileNotFoundError):
        sa.View.from_json(str(pathlib.Path(tmp_path, "nope.json")))


def test_points_and_pixels_of_the_wrong_shape(view0):
    with pytest.raises(ValueError, match="`points`"):
        view0.project(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="`points`"):
        view0.depth(np.zeros(3))
    with pytest.raises(ValueError, match="`points`"):
        view0.project([[0.0, np.nan, 1.0]])
    with pytest.raises(ValueError, match="`pixels`"):
        view0.rays(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="`pixels`"):
        view0.rays([[np.inf, 0.0]])
