"""Depth cameras (issue 12 §1): the rendered depth of the SMPL template against Open3D's ray
caster, back-projected points on the surface, the Kinect-like noise model, merged views, and
bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")
o3d = pytest.importorskip("open3d")


@pytest.fixture(scope="module")
def body(data_dir):
    path = require(data_dir / "body-templates-odedstein" / "human" / "human_man.obj")
    m = trimesh.load(path, process=False, force="mesh")
    return sa.Mesh(np.asarray(m.vertices), np.asarray(m.faces))


@pytest.fixture(scope="module")
def front(body):
    centre = body.vertices.mean(axis=0)
    return sa.DepthCamera.looking_at(eye=centre + [0.0, 0.0, 2.2], target=centre)


def _open3d_depth(mesh, cam):
    """z-depth of the first hit through each pixel centre, by Open3D's Embree ray caster."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    h, w = cam.shape
    d = cam.directions()  # camera z of 1: t is the z-depth
    rays = np.hstack([np.tile(cam.centre, (len(d), 1)), d]).astype(np.float32)
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(h, w)
    return np.where(np.isfinite(t), t, np.nan)


def test_depth_equals_open3d_ray_casts(body, front):
    ours = front.render(body)
    theirs = _open3d_depth(body, front)
    both = np.isfinite(ours) & np.isfinite(theirs)
    assert both.sum() > 20000
    diff = np.abs(ours[both] - theirs[both])
    # Open3D holds the vertices in float32 (~1e-7 m here): grazing faces amplify that
    assert np.median(diff) < 1e-6 and diff.max() < 1e-4, (np.median(diff), diff.max())
    differ = np.isfinite(ours) != np.isfinite(theirs)
    assert differ.sum() <= 0.002 * both.sum()  # pixel centres on a silhouette edge


def test_points_lie_on_the_surface(body, front):
    depth = front.render(body)
    pts = front.points(depth)
    assert len(pts) == np.isfinite(depth).sum()
    assert body.closest_points(pts).distance.max() < 1e-5
    # and they face the camera: nearer than the body's centre along the view
    assert (np.linalg.norm(pts - front.centre, axis=1) < 2.2 + 0.5).all()


def test_front_and_back_cover_both_sides(body, front):
    centre = body.vertices.mean(axis=0)
    back = sa.DepthCamera.looking_at(eye=centre - [0.0, 0.0, 2.2], target=centre)
    cloud = sa.body.merge_scans([front, back], [front.render(body), back.render(body)])
    z = cloud[:, 2] - centre[2]
    assert (z > 0.02).sum() > 10000 and (z < -0.02).sum() > 10000
    # every body vertex is near the merged cloud except the hidden flanks
    d = np.min(np.linalg.norm(body.vertices[::7, None, :] - cloud[None, ::25, :], axis=-1), axis=1)
    assert np.median(d) < 0.02


def test_kinect_noise_model(body, front):
    clean = front.render(body)
    noisy = front.scan(body, seed=3, holes=0.0, grazing=89.9)
    both = np.isfinite(clean) & np.isfinite(noisy)
    z = clean[both].astype(np.float64)
    sigma = 0.0012 + 0.0019 * (z - 0.4) ** 2
    ratio = np.std((noisy[both] - clean[both]) / sigma)
    assert 0.95 < ratio < 1.05
    # reproducible, and the dropouts: grazing incidence and random holes
    np.testing.assert_array_equal(front.scan(body, seed=3), front.scan(body, seed=3))
    holes = front.scan(body, seed=1, holes=0.2, grazing=89.9)
    lost = np.isfinite(clean) & ~np.isfinite(holes)
    assert 0.17 < lost.sum() / np.isfinite(clean).sum() < 0.23
    grazing = front.scan(body, seed=1, holes=0.0, grazing=60.0)
    assert (np.isfinite(clean) & ~np.isfinite(grazing)).sum() > 0.05 * np.isfinite(clean).sum()
    # millimetres: the same noise relative to the depth
    mm = sa.Mesh(body.vertices * 1000, body.faces)
    cam_mm = sa.DepthCamera.looking_at(
        eye=(body.vertices.mean(axis=0) + [0, 0, 2.2]) * 1000, target=body.vertices.mean(0) * 1000
    )
    noisy_mm = cam_mm.scan(mm, units=0.001, seed=3, holes=0.0, grazing=89.9)
    assert np.nanstd(noisy_mm / 1000 - clean) == pytest.approx(np.nanstd(noisy - clean), rel=0.05)


def test_camera_pickles_and_kinect_preset(front):
    back = pickle.loads(pickle.dumps(front))
    np.testing.assert_array_equal(back.pose, front.pose)
    assert sa.DepthCamera.kinect().shape == (480, 640)


def test_bad_input(body, front):
    with pytest.raises(ValueError, match="`fx`"):
        sa.DepthCamera(0.0, 525, 319.5, 239.5, 640, 480)
    with pytest.raises(ValueError, match="`width`"):
        sa.DepthCamera(525, 525, 319.5, 239.5, 0, 480)
    with pytest.raises(ValueError, match="`pose`"):
        sa.DepthCamera(525, 525, 319.5, 239.5, 640, 480, pose=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="`pose`"):
        sa.DepthCamera(525, 525, 319.5, 239.5, 640, 480, pose=np.eye(3))
    away = sa.DepthCamera.looking_at(eye=(0, 0, 5), target=(0, 0, 10))
    with pytest.raises(ValueError, match="`camera`"):
        away.render(body)
    with pytest.raises(ValueError, match="`depth`"):
        front.points(np.full(front.shape, np.nan))
    with pytest.raises(ValueError, match=r"`depth` to have shape \(480, 640\)"):
        front.points(np.ones((10, 10)))
    with pytest.raises(ValueError, match="one depth image per camera"):
        sa.body.merge_scans([front, front], [front.render(body)])
    with pytest.raises(ValueError, match="`holes`"):
        front.scan(body, holes=1.5)
    with pytest.raises(ValueError, match="`target` to differ"):
        sa.DepthCamera.looking_at(eye=(0, 0, 1), target=(0, 0, 1))
