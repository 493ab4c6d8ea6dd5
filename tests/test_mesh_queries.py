"""Mesh queries against independent oracles and real data (issue 3, section 5).

Oracles: brute-force numpy point-triangle distances and ray-triangle intersections
(``geometry_oracles``), Open3D's ``RaycastingScene`` (float32), trimesh (with embree), and
analytic shapes. Real data: the 10 VerSe L1 vertebrae, the Demosthenes bust (has a boundary).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require
from geometry_oracles import (
    VERSE_SUBJECTS,
    brute_force_closest,
    brute_force_ray_hits,
    brute_force_winding_number,
    grid_mesh,
    load_trimesh,
    point_face_distance,
    verse_paths,
)

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")

F32 = np.finfo(np.float32).eps


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def verse_trimeshes(data_dir):
    out = {}
    for s in VERSE_SUBJECTS:
        path, _ = verse_paths(data_dir, s)
        out[s] = load_trimesh(require(path))
    return out


@pytest.fixture(scope="module")
def femur():
    v, f = sa.synth.femur_template(1.5)
    return sa.Mesh(v, f)


@pytest.fixture(scope="module")
def vertebra(verse_trimeshes):
    return sa.Mesh.from_trimesh(verse_trimeshes["013"])


@pytest.fixture(params=["vertebra", "femur"])
def nonconvex(request, vertebra, femur):
    return vertebra if request.param == "vertebra" else femur


def _queries(mesh: sa.Mesh, rng: np.random.Generator, n_far: int, n_near: int) -> np.ndarray:
    """Points in and around the bounding box, and points scattered close to the surface."""
    lo, hi = mesh.bounds
    far = rng.uniform(lo - 10, hi + 10, (n_far, 3))
    near = mesh.vertices[rng.choice(len(mesh.vertices), n_near)] + rng.normal(0, 0.3, (n_near, 3))
    return np.concatenate([far, near])


def _scene(mesh: sa.Mesh):
    o3d = pytest.importorskip("open3d")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    return o3d, scene


def _icosphere(subdivisions: int = 3, radius: float = 1.0) -> sa.Mesh:
    return sa.Mesh.from_trimesh(trimesh.creation.icosphere(subdivisions, radius=radius))


def _holed_icosphere() -> tuple[sa.Mesh, np.ndarray]:
    """An icosphere with the 6 faces nearest the +z pole removed (one boundary loop)."""
    ico = _icosphere(3)
    top = np.argsort(-ico.vertices[ico.faces].mean(axis=1)[:, 2])[:6]
    keep = np.setdiff1d(np.arange(len(ico.faces)), top)
    return sa.Mesh(ico.vertices, ico.faces[keep]), top


# ---------------------------------------------------------------- closest points
def test_closest_points_equal_brute_force(nonconvex):
    rng = np.random.default_rng(1)
    q = _queries(nonconvex, rng, 200, 100)
    d_ref, c_ref, _ = brute_force_closest(nonconvex.vertices, nonconvex.faces, q)
    cp = nonconvex.closest_points(q)
    assert cp.points.shape == (300, 3) and cp.distance.shape == (300,)
    np.testing.assert_allclose(cp.distance, d_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cp.points, c_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(cp.points - q, axis=1), cp.distance, atol=1e-9)


def test_closest_points_barycentric_and_face(nonconvex):
    rng = np.random.default_rng(2)
    q = _queries(nonconvex, rng, 200, 200)
    cp = nonconvex.closest_points(q)
    tri = nonconvex.vertices[nonconvex.faces[cp.face_index]]
    # barycentric coordinates are a convex combination that reconstructs the closest point
    assert cp.barycentric.min() >= -1e-12
    np.testing.assert_allclose(cp.barycentric.sum(axis=1), 1.0, atol=1e-12)
    rec = np.einsum("mk,mkj->mj", cp.barycentric, tri)
    np.testing.assert_allclose(rec, cp.points, atol=1e-9)
    # the reported face is a closest face: the distance to that one face is the minimum
    d_face = point_face_distance(nonconvex.vertices, nonconvex.faces, q, cp.face_index)
    np.testing.assert_allclose(d_face, cp.distance, atol=1e-9)
    # and the closest point lies in the face's plane
    n = nonconvex.face_normals[cp.face_index]
    off = np.einsum("ij,ij->i", cp.points - tri[:, 0], n)
    assert np.abs(off).max() < 1e-9


def test_closest_points_of_vertices_are_the_vertices(vertebra):
    cp = vertebra.closest_points(vertebra.vertices[::7])
    assert cp.distance.max() < 1e-12
    np.testing.assert_allclose(cp.points, vertebra.vertices[::7], atol=1e-12)
    # the vertex is a corner of the face returned, with barycentric weight 1
    f = vertebra.faces[cp.face_index]
    idx = np.arange(0, len(vertebra.vertices), 7)
    corner = f == idx[:, None]
    assert corner.any(axis=1).all()
    np.testing.assert_allclose(cp.barycentric[corner], 1.0, atol=1e-12)


def test_closest_points_empty_query(vertebra):
    cp = vertebra.closest_points(np.zeros((0, 3)))
    assert cp.points.shape == (0, 3) and cp.distance.shape == (0,)
    assert cp.face_index.shape == (0,) and cp.barycentric.shape == (0, 3)


def test_closest_points_match_open3d(nonconvex):
    o3d, scene = _scene(nonconvex)
    rng = np.random.default_rng(3)
    q = _queries(nonconvex, rng, 1500, 500)
    cp = nonconvex.closest_points(q)
    res = scene.compute_closest_points(o3d.core.Tensor(q.astype(np.float32)))
    po = res["points"].numpy().astype(np.float64)
    ids = res["primitive_ids"].numpy().astype(np.int64)
    d_o3d = np.linalg.norm(po - q, axis=1)
    # float32 precision: a few ulps of the coordinates, plus 1e-4 relative
    scale = np.abs(nonconvex.vertices).max()
    tol = 1e-4 * cp.distance + 16 * F32 * scale
    assert (np.abs(d_o3d - cp.distance) <= tol).all()
    # the same closest points, except at near-ties between distinct surface points; the
    # face ids differ more often, where the closest point is a vertex or an edge of several
    close = np.linalg.norm(po - cp.points, axis=1) <= 16 * F32 * scale
    assert close.mean() > 0.99
    # Open3D's face is always as close as ours (to float32 precision)
    d_other = point_face_distance(nonconvex.vertices, nonconvex.faces, q, ids)
    assert (np.abs(d_other - cp.distance) <= tol).all()
    same = ids == cp.face_index
    assert same.mean() > 0.5


# ---------------------------------------------------------------- rays
def _rays(mesh: sa.Mesh, rng: np.random.Generator, n: int):
    """Rays from around the mesh towards points near its surface (most hit, some miss),
    with direction vectors of random lengths."""
    c = mesh.vertices.mean(axis=0)
    o = c + rng.normal(size=(n, 3)) * 60
    aim = mesh.vertices[rng.choice(len(mesh.vertices), n)] + rng.normal(0, 3, (n, 3))
    d = (aim - o) * rng.uniform(0.1, 10, (n, 1))
    return o, d


def test_ray_cast_matches_brute_force(vertebra):
    rng = np.random.default_rng(4)
    o, d = _rays(vertebra, rng, 120)
    dist, face = vertebra.ray_cast(o, d)
    hits = vertebra.ray_cast_all(o, d)
    assert len(hits) == 120
    n_hit = 0
    for i in range(120):
        t_ref, f_ref = brute_force_ray_hits(vertebra.vertices, vertebra.faces, o[i], d[i])
        t_all, f_all = hits[i]
        assert len(t_all) == len(t_ref), i
        np.testing.assert_allclose(t_all, t_ref, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(f_all, f_ref)
        if len(t_ref):
            n_hit += 1
            assert dist[i] == pytest.approx(t_ref[0], abs=1e-9) and face[i] == f_ref[0]
        else:
            assert np.isinf(dist[i]) and face[i] == -1
    assert 60 < n_hit < 120  # both hits and misses were exercised
    # each ray from outside crosses the closed surface an even number of times
    assert all(len(h[0]) % 2 == 0 for h in hits)


def test_ray_cast_distance_is_euclidean_and_max_distance(vertebra):
    rng = np.random.default_rng(5)
    o, d = _rays(vertebra, rng, 400)
    dist, face = vertebra.ray_cast(o, d)
    dist2, face2 = vertebra.ray_cast(o, d * 7.3)
    np.testing.assert_allclose(dist2, dist, rtol=1e-12)
    np.testing.assert_array_equal(face2, face)
    hit = np.isfinite(dist)
    # the hit point lies on the face hit
    pts = o[hit] + dist[hit, None] * d[hit] / np.linalg.norm(d[hit], axis=1, keepdims=True)
    assert point_face_distance(vertebra.vertices, vertebra.faces, pts, face[hit]).max() < 1e-9
    srt = np.sort(dist[hit])
    limit = float(0.5 * (srt[len(srt) // 2] + srt[len(srt) // 2 + 1]))  # not exactly a hit
    dl, fl = vertebra.ray_cast(o, d, max_distance=limit)
    keep = dist <= limit
    np.testing.assert_array_equal(dl[keep], dist[keep])
    assert np.isinf(dl[~keep]).all() and (fl[~keep] == -1).all()
    assert 0 < keep.sum() < hit.sum()
    for (t_all, _), t0 in zip(vertebra.ray_cast_all(o, d, max_distance=limit), dl, strict=True):
        assert (t_all <= limit).all()
        assert (len(t_all) == 0) == np.isinf(t0)


def test_ray_cast_matches_open3d_and_trimesh(vertebra, verse_trimeshes):
    rng = np.random.default_rng(6)
    o, d = _rays(vertebra, rng, 2000)
    dist, face = vertebra.ray_cast(o, d)
    du = d / np.linalg.norm(d, axis=1, keepdims=True)
    o3d, scene = _scene(vertebra)
    rays = o3d.core.Tensor(np.hstack([o, du]).astype(np.float32))
    res = scene.cast_rays(rays)
    t_hit = res["t_hit"].numpy().astype(np.float64)
    ids = res["primitive_ids"].numpy().astype(np.int64)
    ids[ids == np.iinfo(np.uint32).max] = -1
    hit = np.isfinite(dist)
    assert 0.6 < hit.mean() < 0.98
    # same hits and misses, same faces, distances to float32 precision
    assert (np.isfinite(t_hit) == hit).mean() > 0.998
    both = hit & np.isfinite(t_hit)
    assert (ids[both] == face[both]).mean() > 0.995
    np.testing.assert_allclose(t_hit[both], dist[both], rtol=1e-4, atol=1e-3)
    # crossings: Open3D's count_intersections equals the number of hits of ray_cast_all
    counts = scene.count_intersections(rays).numpy()
    mine = np.array([len(h[0]) for h in vertebra.ray_cast_all(o, d)])
    assert (counts == mine).mean() > 0.995
    assert mine.max() >= 4  # the non-convex shape gives rays with several crossings
    # trimesh (embree) first hits
    tm = verse_trimeshes["013"]
    first = tm.ray.intersects_first(o, du)
    assert (first == face).mean() > 0.995
    loc, ray_idx, _ = tm.ray.intersects_location(o, du, multiple_hits=False)
    np.testing.assert_allclose(np.linalg.norm(loc - o[ray_idx], axis=1), dist[ray_idx], atol=1e-4)


def test_ray_cast_all_sphere_crossings():
    ico = _icosphere(3)
    tri = ico.vertices[ico.faces]
    # the smallest distance from the centre to a face plane: the sphere of this radius is inside
    r_in = np.abs(np.einsum("ij,ij->i", ico.face_normals, tri[:, 0])).min()
    # through the centre (the z axis passes exactly through two vertices: a tie), from inside,
    # a miss, and a generic ray through
    u = np.array([0.37, -0.21, 0.9])
    u /= np.linalg.norm(u)
    o = np.array([[0.0, 0.0, -3.0], [0.1, -0.2, 0.05], [5.0, 5.0, 5.0], -3 * u])
    d = np.array([[0.0, 0.0, 1.0], [0.3, 0.2, -1.0], [1.0, 0.0, 0.0], 2 * u])
    assert np.abs(ico.vertices - [0, 0, 1]).sum(axis=1).min() < 1e-12
    hits = ico.ray_cast_all(o, d)
    assert [len(h[0]) for h in hits] == [2, 1, 0, 2]
    t, f = hits[0]
    np.testing.assert_allclose(t, [2.0, 4.0], atol=1e-12)  # through the two pole vertices
    t, f = hits[3]
    assert t[0] < t[1] and len(set(f.tolist())) == 2
    assert 2.0 <= t[0] <= 3.0 - r_in + 1e-12 and 3.0 + r_in - 1e-12 <= t[1] <= 4.0 + 1e-12
    dist, face = ico.ray_cast(o, d)
    assert dist[3] == t[0] and face[3] == f[0]
    assert np.isinf(dist[2]) and face[2] == -1


# ---------------------------------------------------------------- inside tests and voxelization
@pytest.mark.parametrize("subject", VERSE_SUBJECTS)
def test_contains_and_voxelize_match_open3d_and_trimesh(subject, verse_trimeshes):
    """Every voxel centre of a 1 mm grid around each real vertebra: voxelize == contains ==
    contains(exact=True), and Open3D's occupancy and trimesh's contains agree except within
    1e-6 of the surface."""
    tm = verse_trimeshes[subject]
    mesh = sa.Mesh.from_trimesh(tm)
    assert mesh.is_watertight and mesh.is_winding_consistent
    lo = np.floor(mesh.bounds[0]) - 3.0
    shape = tuple(int(s) for s in np.ceil(mesh.bounds[1] + 3.0 - lo) + 1)
    assert 64**3 <= np.prod(shape) <= 110**3
    vox = sa.voxelize(mesh, shape=shape, spacing=1.0, origin=lo)
    assert vox.data.dtype == np.bool_ and vox.shape == shape
    pts = vox.voxel_centres()
    inside = vox.data.ravel()
    np.testing.assert_array_equal(mesh.contains(pts), inside)
    np.testing.assert_array_equal(mesh.contains(pts, exact=True), inside)
    # 1 mm³ voxels: their count is the enclosed volume to within a percent
    assert inside.sum() == pytest.approx(mesh.volume, rel=0.01)

    def near_surface(idx: np.ndarray) -> np.ndarray:
        return mesh.closest_points(pts[idx]).distance <= 1e-6

    # Open3D: majority vote of 3 rays (float32; its single-ray default misclassifies a few
    # voxel centres far from the surface on these meshes, as the winding number confirms)
    o3d, scene = _scene(mesh)
    occ = scene.compute_occupancy(o3d.core.Tensor(pts.astype(np.float32)), nsamples=3)
    occ = occ.numpy().astype(bool)
    bad = np.flatnonzero(occ != inside)
    assert near_surface(bad).all(), pts[bad]
    # trimesh with embree, on a random fifth of the grid
    rng = np.random.default_rng(int(subject))
    sub = rng.choice(len(pts), len(pts) // 5, replace=False)
    tc = tm.ray.contains_points(pts[sub])
    bad = sub[tc != inside[sub]]
    assert near_surface(bad).all(), pts[bad]


def test_contains_exact_on_vertical_ties():
    """Points whose vertical line passes exactly through vertices and edges of the mesh (the
    parity tie-breaking cases) are classified like the analytic octahedron |x|+|y|+|z| < 1."""
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    f = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    )
    m = sa.Mesh(v, f)
    assert m.is_watertight and m.volume == pytest.approx(4 / 3)
    g = np.stack(np.meshgrid(*[np.arange(-1.5, 1.51, 0.25)] * 3, indexing="ij"), -1)
    g = g.reshape(-1, 3)
    l1 = np.abs(g).sum(axis=1)
    off = ~np.isclose(l1, 1.0)
    for exact in (False, True):
        np.testing.assert_array_equal(m.contains(g, exact=exact)[off], (l1 < 1)[off])
    np.testing.assert_allclose(m.winding_number(g[off]), (l1 < 1)[off], atol=1e-9)
    vox = sa.voxelize(m, shape=(13, 13, 13), spacing=0.25, origin=(-1.5, -1.5, -1.5))
    np.testing.assert_array_equal(vox.data.ravel()[off], (l1 < 1)[off])


def test_voxelize_agrees_with_contains_on_surface_points():
    """A voxel centre is inside iff ``Mesh.contains`` says so, also for centres lying exactly
    on the surface (the faces of a box at half-integer coordinates, on a 0.5 grid): both use
    the same tie-breaking rule."""
    box = sa.Mesh.from_trimesh(trimesh.creation.box(extents=(5.0, 3.0, 7.0)))
    vox = sa.voxelize(box, shape=(17, 13, 21), spacing=0.5, origin=(-4.0, -3.0, -5.0))
    pts = vox.voxel_centres()
    inside = vox.data.ravel()
    strictly = (np.abs(pts) < np.array([2.5, 1.5, 3.5])).all(axis=1)
    outside = (np.abs(pts) > np.array([2.5, 1.5, 3.5])).any(axis=1)
    # off the surface, both are right
    assert inside[strictly].all() and not inside[outside].any()
    contains = box.contains(pts)
    assert contains[strictly].all() and not contains[outside].any()
    # on the surface they must agree, as documented
    on = ~strictly & ~outside
    assert on.sum() == 17 * 13 * 21 - outside.sum() - strictly.sum()
    mismatch = np.flatnonzero(contains != inside)
    assert len(mismatch) == 0, (
        f"voxelize and contains disagree on {len(mismatch)} voxel centres on the surface, "
        f"e.g. {pts[mismatch[:3]].tolist()}: voxelize {inside[mismatch[:3]].tolist()}, "
        f"contains {contains[mismatch[:3]].tolist()}"
    )


def test_winding_number_watertight(vertebra):
    rng = np.random.default_rng(7)
    q = _queries(vertebra, rng, 450, 150)
    w = vertebra.winding_number(q)
    inside = vertebra.contains(q, exact=True)
    d = vertebra.closest_points(q).distance
    far = d > 1e-3
    assert far.sum() > 550 and 30 < inside.sum() < 570
    np.testing.assert_allclose(w[far], inside[far].astype(float), atol=1e-8)
    sub = slice(0, None, 4)
    np.testing.assert_allclose(
        w[sub], brute_force_winding_number(vertebra.vertices, vertebra.faces, q[sub]), atol=1e-9
    )
    # an inward-oriented copy has winding number -1 inside
    flipped = sa.Mesh(vertebra.vertices, vertebra.faces[:, ::-1])
    assert flipped.volume == pytest.approx(-vertebra.volume)
    np.testing.assert_allclose(flipped.winding_number(q[sub]), -w[sub], atol=1e-8)


def test_mesh_with_hole_uses_winding_number():
    holed, _ = _holed_icosphere()
    assert not holed.is_watertight
    assert len(holed.boundary_loops) == 1 and len(holed.boundary_loops[0]) == 6
    rng = np.random.default_rng(8)
    p = rng.uniform(-1.5, 1.5, (4000, 3))
    r = np.linalg.norm(p, axis=1)
    w = holed.winding_number(p)
    np.testing.assert_allclose(
        w, brute_force_winding_number(holed.vertices, holed.faces, p), rtol=0, atol=1e-10
    )
    # the documented rule: inside iff winding number >= 0.5
    assert sa.mesh.WINDING_THRESHOLD == 0.5
    np.testing.assert_array_equal(holed.contains(p), w >= 0.5)
    # the winding number is still ~1 well inside and ~0 well outside, despite the hole
    assert np.abs(w[r < 0.5] - 1).max() < 0.02 and np.abs(w[r > 1.5]).max() < 0.02
    assert ((w >= 0.5) == (r < 1))[np.abs(r - 1) > 0.1].all()
    # points in the hole's cone see a fractional winding number, and the threshold decides
    axis = np.array([[0, 0, z] for z in np.linspace(0.0, 0.99, 12)])
    w_axis = holed.winding_number(axis)
    assert np.all(np.diff(w_axis) < 0) and 0.5 < w_axis[0] < 1 and w_axis[-1] < 0.6
    np.testing.assert_array_equal(holed.contains(axis), w_axis >= 0.5)
    # exactness cannot be had for an open mesh
    with pytest.raises(ValueError, match=r"`mesh`.*closed.*boundary edges"):
        holed.contains(p, exact=True)
    # signed distance follows the same inside test
    sd = holed.signed_distance(p)
    np.testing.assert_array_equal(sd < 0, holed.contains(p))
    np.testing.assert_allclose(np.abs(sd), holed.closest_points(p).distance, atol=1e-12)


def test_signed_distance_sign_and_magnitude(femur):
    rng = np.random.default_rng(9)
    q = _queries(femur, rng, 1500, 500)
    sd = femur.signed_distance(q)
    cp = femur.closest_points(q)
    np.testing.assert_allclose(np.abs(sd), cp.distance, rtol=0, atol=1e-12)
    inside = femur.contains(q)
    assert 200 < inside.sum() < 1800
    np.testing.assert_array_equal(sd < 0, inside & (cp.distance > 0))
    # points on the surface have zero signed distance
    assert np.abs(femur.signed_distance(femur.vertices[:50])).max() < 1e-12


# ---------------------------------------------------------------- normals
def _angle_weighted_normals(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    vn = np.zeros_like(v)
    for k in range(3):
        e1 = tri[:, (k + 1) % 3] - tri[:, k]
        e2 = tri[:, (k + 2) % 3] - tri[:, k]
        cos = (
            np.einsum("ij,ij->i", e1, e2) / np.linalg.norm(e1, axis=1) / np.linalg.norm(e2, axis=1)
        )
        np.add.at(vn, f[:, k], fn * np.arccos(np.clip(cos, -1, 1))[:, None])
    return fn, vn / np.linalg.norm(vn, axis=1, keepdims=True)


def test_normals_vertebra(vertebra, verse_trimeshes):
    tm = verse_trimeshes["013"]
    fn, vn = _angle_weighted_normals(vertebra.vertices, vertebra.faces)
    np.testing.assert_allclose(vertebra.face_normals, fn, atol=1e-12)
    np.testing.assert_allclose(vertebra.face_normals, tm.face_normals, atol=1e-12)
    np.testing.assert_allclose(vertebra.vertex_normals, vn, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(vertebra.vertex_normals, axis=1), 1.0, atol=1e-12)
    # outward: a short step along the normal leaves the bone, a step against it enters
    n = vertebra.vertex_normals[::10]
    p = vertebra.vertices[::10]
    assert (~vertebra.contains(p + 0.02 * n)).mean() > 0.99
    assert vertebra.contains(p - 0.02 * n).mean() > 0.99


def test_normals_icosphere_radial():
    ico = _icosphere(3)
    radial = ico.vertices / np.linalg.norm(ico.vertices, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", ico.vertex_normals, radial), -1, 1)))
    assert ang.max() < 0.5
    c = ico.vertices[ico.faces].mean(axis=1)
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", ico.face_normals, c).min() > 0.999
    assert ico.volume == pytest.approx(4 / 3 * np.pi, rel=0.01) and ico.volume < 4 / 3 * np.pi
    assert ico.area == pytest.approx(4 * np.pi, rel=0.01) and ico.area < 4 * np.pi


# ---------------------------------------------------------------- topology
def test_edges_and_adjacency(vertebra, verse_trimeshes):
    tm = verse_trimeshes["013"]
    e = vertebra.edges
    np.testing.assert_array_equal(e, np.unique(np.sort(tm.edges, axis=1), axis=0))
    assert (e[:, 0] < e[:, 1]).all()
    assert len(e) * 2 == len(vertebra.faces) * 3  # closed: every edge in two faces
    a = vertebra.adjacency()
    assert a.shape == (len(vertebra.vertices),) * 2 and a.nnz == 2 * len(e)
    assert (a != a.T).nnz == 0
    np.testing.assert_array_equal(np.asarray(a[e[:, 0], e[:, 1]]).ravel(), 1.0)
    deg = np.bincount(e.ravel(), minlength=len(vertebra.vertices))
    np.testing.assert_array_equal(np.asarray(a.sum(axis=1)).ravel(), deg)
    # the vertebral foramen makes the L1 surface a torus: V - E + F = 0
    assert len(vertebra.vertices) - len(e) + len(vertebra.faces) == 0
    assert vertebra.boundary_loops == []


def test_watertight_flags(verse_trimeshes):
    for tm in verse_trimeshes.values():
        assert sa.Mesh.from_trimesh(tm).is_watertight == tm.is_watertight
    ico = _icosphere(2)
    assert ico.is_watertight and ico.boundary_loops == []
    assert len(ico.vertices) - len(ico.edges) + len(ico.faces) == 2
    holed, _ = _holed_icosphere()
    assert not holed.is_watertight
    flipped_one = ico.faces.copy()
    flipped_one[0] = flipped_one[0, ::-1]
    odd = sa.Mesh(ico.vertices, flipped_one)
    assert not odd.is_winding_consistent and ico.is_winding_consistent


def _check_loop(mesh: sa.Mesh, loop: np.ndarray, boundary_edges: set) -> None:
    nxt = np.roll(loop, -1)
    for a, b in zip(loop, nxt, strict=True):
        assert (min(a, b), max(a, b)) in boundary_edges


def test_boundary_loops_grid():
    n = 5
    v, f = grid_mesh(n)
    m = sa.Mesh(v, f)
    assert not m.is_watertight
    loops = m.boundary_loops
    assert len(loops) == 1 and len(loops[0]) == 4 * n
    loop = loops[0]
    assert len(set(loop.tolist())) == 4 * n
    on_border = np.flatnonzero(((v[:, :2] == 0) | (v[:, :2] == 1)).any(axis=1))
    assert set(loop.tolist()) == set(on_border.tolist())
    tm = trimesh.Trimesh(v, f, process=False)
    be = tm.edges_sorted[trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)]
    _check_loop(m, loop, set(map(tuple, be.tolist())))
    assert len(m.edges) == len(np.unique(tm.edges_sorted, axis=0))


def test_boundary_loops_demosthenes(data_dir):
    path = require(
        data_dir / "body-templates-odedstein" / "demosthenes" / "demosthenes-low-res.obj"
    )
    tm = load_trimesh(path)
    m = sa.Mesh.from_trimesh(tm)
    assert not m.is_watertight and not tm.is_watertight
    be = tm.edges_sorted[trimesh.grouping.group_rows(tm.edges_sorted, require_count=1)]
    assert len(be) > 0
    loops = m.boundary_loops
    assert len(loops) >= 1
    loop_vertices = np.concatenate(loops)
    assert len(loop_vertices) == len(be)  # one boundary edge per loop step
    assert set(loop_vertices.tolist()) == set(np.unique(be).tolist())
    edges = set(map(tuple, be.tolist()))
    for loop in loops:
        _check_loop(m, loop, edges)


# ---------------------------------------------------------------- Loop subdivision
def _loop_oracle(v: np.ndarray, f: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Loop (1987) subdivision in plain numpy: even vertices first, then one odd vertex per
    edge in the given order; boundary vertices and edges by the cubic B-spline rules."""
    nv = len(v)
    nbrs: list[set] = [set() for _ in range(nv)]
    for a, b in edges:
        nbrs[a].add(b)
        nbrs[b].add(a)
    opposite: dict[tuple[int, int], list[int]] = {}
    for tri in f:
        for k in range(3):
            a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            opposite.setdefault((min(a, b), max(a, b)), []).append(int(c))
    bnbrs: list[list[int]] = [[] for _ in range(nv)]
    for (a, b), opp in opposite.items():
        if len(opp) == 1:
            bnbrs[a].append(b)
            bnbrs[b].append(a)
    even = np.empty_like(v)
    for i in range(nv):
        if bnbrs[i]:
            even[i] = 0.75 * v[i] + 0.125 * v[bnbrs[i]].sum(axis=0)
        else:
            k = len(nbrs[i])
            beta = (5 / 8 - (3 / 8 + np.cos(2 * np.pi / k) / 4) ** 2) / k
            even[i] = (1 - k * beta) * v[i] + beta * v[list(nbrs[i])].sum(axis=0)
    odd = np.empty((len(edges), 3))
    for j, (a, b) in enumerate(edges):
        opp = opposite[(a, b)]
        if len(opp) == 1:
            odd[j] = 0.5 * (v[a] + v[b])
        else:
            odd[j] = 0.375 * (v[a] + v[b]) + 0.125 * (v[opp[0]] + v[opp[1]])
    return np.vstack([even, odd])


def _face_set(faces: np.ndarray) -> set:
    return set(map(tuple, np.sort(faces, axis=1).tolist()))


def test_loop_subdivision_counts_and_oracle():
    ico = _icosphere(2)
    s = ico.subdivide()
    assert len(s.faces) == 4 * len(ico.faces)
    assert len(s.vertices) == len(ico.vertices) + len(ico.edges)
    assert s.is_watertight and s.is_winding_consistent and s.volume > 0
    np.testing.assert_allclose(
        s.vertices, _loop_oracle(ico.vertices, ico.faces, ico.edges), atol=1e-13
    )
    # topology: each face (a, b, c) → (a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)
    nv = len(ico.vertices)
    eid = {tuple(e): nv + j for j, e in enumerate(ico.edges.tolist())}

    def mid(a, b):
        return eid[(min(a, b), max(a, b))]

    expected = []
    for a, b, c in ico.faces.tolist():
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        expected += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    assert _face_set(s.faces) == _face_set(np.array(expected))
    # two iterations at once
    s2 = ico.subdivide(2)
    assert len(s2.faces) == 16 * len(ico.faces)
    np.testing.assert_array_equal(s2.vertices, s.subdivide().vertices)


def test_loop_subdivision_stays_near_sphere():
    ico = _icosphere(3)
    r = np.linalg.norm(ico.subdivide().vertices, axis=1)
    assert r.max() <= 1.0 + 1e-12 and r.min() > 0.99
    assert ico.subdivide().volume == pytest.approx(ico.volume, rel=0.01)


def test_loop_subdivision_boundary():
    v, f = grid_mesh(4)
    v = v.copy()
    v[:, 2] = np.random.default_rng(10).normal(0, 0.1, len(v))
    m = sa.Mesh(v, f)
    s = m.subdivide()
    assert len(s.faces) == 4 * len(f) and len(s.vertices) == len(v) + len(m.edges)
    np.testing.assert_allclose(s.vertices, _loop_oracle(v, f, m.edges), atol=1e-13)
    assert len(s.boundary_loops) == 1 and len(s.boundary_loops[0]) == 2 * len(m.boundary_loops[0])
    # a flat grid stays flat and inside its square
    flat = sa.Mesh(grid_mesh(4)[0], f).subdivide()
    assert np.abs(flat.vertices[:, 2]).max() == 0
    assert flat.vertices[:, :2].min() >= 0 and flat.vertices[:, :2].max() <= 1


@pytest.mark.parametrize("which", ["icosphere", "vertebra"])
def test_loop_subdivision_matches_trimesh(which, verse_trimeshes):
    from scipy.spatial import cKDTree

    tm = trimesh.creation.icosphere(2) if which == "icosphere" else verse_trimeshes["016"]
    m = sa.Mesh.from_trimesh(tm)
    s = m.subdivide()
    tv, tf = trimesh.remesh.subdivide_loop(np.asarray(tm.vertices), np.asarray(tm.faces))
    assert tv.shape == s.vertices.shape and tf.shape == s.faces.shape
    nv = len(tm.vertices)
    np.testing.assert_allclose(s.vertices[:nv], tv[:nv], atol=1e-10)  # same even vertices
    # the odd vertices come in another order: match them by position
    dist, idx = cKDTree(tv).query(s.vertices)
    assert dist.max() < 1e-10
    assert len(np.unique(idx)) == len(tv)
    assert _face_set(idx[s.faces]) == _face_set(tf)
