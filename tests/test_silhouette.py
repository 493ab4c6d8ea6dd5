"""Projected silhouettes and triangle masks (issue 4, items 2 and 5, and the empty-view part of 7).

Oracles: the analytic outline of a sphere (the projected tangency circle of the cone from the
source, and the ray-to-centre distance ``r``), contour edges recomputed in numpy from face
normals and the source (trimesh adjacency), boundary edges counted in numpy, the even-odd fill
of the contours by ``matplotlib.path.Path``, and a point-in-triangle rasterizer at pixel
centres (``xray_oracles.raster_triangles``).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require
from geometry_oracles import VERSE_SUBJECTS, load_trimesh, verse_paths
from scipy.spatial import cKDTree
from xray_oracles import (
    pixel_grid,
    point_segments_distance,
    raster_triangles,
    tangency_circle,
)

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")
mpath = pytest.importorskip("matplotlib.path")

RADIUS = 30.0
CENTRE = np.array([12.0, -5.0, 8.0])


def _c_arm(sdd, sid, ps, size, primary, secondary, iso):
    return lambda: sa.View.from_c_arm(sdd, sid, ps, size, primary, secondary, isocenter=iso)


def _oblique() -> sa.View:
    # the sphere 35° off the optical axis of a close camera: a clearly elliptic outline
    source = CENTRE - np.array([56.0, 10.0, 80.0])
    k = np.array([[220.0, 0, -10.0], [0, 220.0, 110.0], [0, 0, 1]])
    return sa.View.from_intrinsics(k, np.eye(3), -source, 320, 260)


# (view factory, size of a pixel at the sphere in mm)
SPHERE_VIEWS = {
    "pa": (_c_arm(1000.0, 600.0, 0.5, (256, 256), 0.0, 0.0, (12, 0, 8)), 0.5 * 600 / 1000),
    "p50s20": (_c_arm(1000.0, 400.0, 0.7, (320, 280), 50.0, 20.0, (25, -5, 0)), 0.7 * 400 / 1000),
    "p90": (_c_arm(1200.0, 800.0, 0.4, (300, 260), 90.0, 0.0, (12, -5, 8)), 0.4 * 800 / 1200),
    "oblique": (_oblique, 98.0 / 220.0),
}


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(6, radius=RADIUS)
    s.apply_translation(CENTRE)
    assert len(s.faces) == 81920
    return s


@pytest.fixture(scope="module")
def sphere_mesh(sphere):
    return sa.Mesh(sphere.vertices, sphere.faces)


@pytest.fixture(scope="module")
def femur():
    v, f = sa.synth.femur_template(2.0)
    return trimesh.Trimesh(v, f, process=False)


def _segments(c: sa.Contour) -> np.ndarray:
    """The ``(S, 2)`` vertex pairs of a contour's segments (``S = M`` closed, ``M − 1`` open)."""
    return c.mesh_edges if c.closed else c.mesh_edges[:-1]


def _edge_set(pairs) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in np.sort(np.asarray(pairs).reshape(-1, 2), axis=1)}


def _contour_edges_numpy(tm, source) -> set[tuple[int, int]]:
    """Edges between a face that faces the source and one that faces away."""
    v, f = tm.vertices, tm.faces
    facing = np.einsum("ij,ij->i", tm.face_normals, v[f[:, 0]] - source) < 0
    adj = tm.face_adjacency
    fold = facing[adj[:, 0]] != facing[adj[:, 1]]
    return _edge_set(tm.face_adjacency_edges[fold])


def _boundary_edges_numpy(faces) -> set[tuple[int, int]]:
    e = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(e, axis=0, return_counts=True)
    return _edge_set(u[cnt == 1])


def _even_odd_fill(contours, width, height) -> np.ndarray:
    pc = pixel_grid(width, height)
    count = np.zeros(len(pc), dtype=int)
    for c in contours:
        count += mpath.Path(c.points, closed=True).contains_points(pc)
    return (count % 2 == 1).reshape(height, width)


# ---------------------------------------------------------------- the sphere: analytic conic
@pytest.mark.parametrize("name", list(SPHERE_VIEWS))
def test_sphere_silhouette_is_one_closed_contour_on_the_analytic_conic(sphere_mesh, name):
    make, mm_per_px = SPHERE_VIEWS[name]
    view = make()
    contours = sa.silhouette(sphere_mesh, view)
    assert len(contours) == 1
    c = contours[0]
    assert c.closed
    assert len(c) > 300
    # the whole outline is inside the image (so the view really sees the sphere)
    assert (c.points >= 0).all() and (c.points < [view.width, view.height]).all()
    curve = view.project(tangency_circle(view.source, CENTRE, RADIUS, n=20000))
    assert np.isfinite(curve).all()
    # every contour point lies within 0.5 px of the projected conic ...
    dist, _ = cKDTree(curve).query(c.points)
    assert dist.max() < 0.5, dist.max()
    # ... and the contour goes all the way round it (no piece of the conic is missed)
    seg_a = c.points
    seg_b = np.roll(c.points, -1, axis=0)
    back = point_segments_distance(curve[::4], seg_a, seg_b)
    assert back.max() < 0.5, back.max()
    # the ray through each contour pixel grazes the sphere: distance ≈ r from its centre
    o, d = view.rays(c.points)
    w = CENTRE - o
    perp = np.linalg.norm(w - (w * d).sum(axis=1)[:, None] * d, axis=1)
    assert np.abs(perp - RADIUS).max() < 0.1 * mm_per_px
    assert np.abs(perp - RADIUS).max() < 1e-3 * RADIUS


def test_sphere_outer_only_is_the_same_single_loop(sphere_mesh):
    view = SPHERE_VIEWS["p50s20"][0]()
    full = sa.silhouette(sphere_mesh, view)
    outer = sa.silhouette(sphere_mesh, view, outer_only=True)
    assert len(outer) == 1 and outer[0].closed
    assert set(outer[0].vertices.tolist()) == set(full[0].vertices.tolist())


def test_sphere_contour_correspondence(sphere, sphere_mesh):
    view = SPHERE_VIEWS["oblique"][0]()
    (c,) = sa.silhouette(sphere_mesh, view)
    m = len(c)
    assert c.points.shape == (m, 2) and c.points3d.shape == (m, 3)
    assert c.vertices.shape == (m,) and c.mesh_edges.shape == (m, 2)
    assert c.on_boundary.shape == (m,)  # closed: one segment per point
    assert not c.on_boundary.any()  # a closed sphere has no boundary
    assert len(np.unique(c.vertices)) == m  # a simple loop
    # points3d are the mesh vertices, and they project to points
    np.testing.assert_array_equal(c.points3d, sphere.vertices[c.vertices])
    np.testing.assert_allclose(view.project(c.points3d), c.points, atol=1e-9)
    # mesh_edges chain the vertices: (v_i, v_{i+1}), closing on v_0
    np.testing.assert_array_equal(c.mesh_edges[:, 0], c.vertices)
    np.testing.assert_array_equal(c.mesh_edges[:, 1], np.roll(c.vertices, -1))
    # ... and they are real mesh edges, each a fold between a front and a back face
    real = _edge_set(sphere.edges_unique)
    assert _edge_set(c.mesh_edges) <= real
    assert _edge_set(c.mesh_edges) == _contour_edges_numpy(sphere, view.source)


def test_silhouette_accepts_trimesh_and_mesh_alike(sphere, sphere_mesh):
    view = SPHERE_VIEWS["pa"][0]()
    a = sa.silhouette(sphere, view)
    b = sa.silhouette(sphere_mesh, view)
    assert len(a) == len(b) == 1
    np.testing.assert_array_equal(a[0].vertices, b[0].vertices)


# ---------------------------------------------------------------- non-convex: the femur
@pytest.mark.parametrize(("primary", "secondary"), [(0.0, 10.0), (70.0, 10.0), (160.0, -25.0)])
def test_femur_contour_edges_are_exactly_the_facing_changes(femur, primary, secondary):
    centre = femur.vertices.mean(axis=0)
    view = sa.View.from_c_arm(1000, 600, 1.0, (200, 300), primary, secondary, isocenter=centre)
    contours = sa.silhouette(femur, view)
    assert contours
    segs = [_segments(c) for c in contours]
    got = _edge_set(np.vstack(segs))
    n_segs = sum(len(s) for s in segs)
    expected = _contour_edges_numpy(femur, view.source)
    assert got == expected
    assert n_segs == len(expected)  # every contour edge exactly once
    for c in contours:
        np.testing.assert_array_equal(c.points3d, femur.vertices[c.vertices])
        np.testing.assert_allclose(view.project(c.points3d), c.points, atol=1e-9)
        assert not c.on_boundary.any()
        # consecutive points are joined by their mesh edge
        s = _segments(c)
        np.testing.assert_array_equal(s[:, 0], c.vertices[: len(s)])
        np.testing.assert_array_equal(s[:, 1], np.roll(c.vertices, -1)[: len(s)])
        if not c.closed:
            # an open chain: the last entry repeats the last segment
            np.testing.assert_array_equal(c.mesh_edges[-1], c.mesh_edges[-2])
            assert c.on_boundary.shape == (len(c) - 1,)


def test_femur_outer_fill_matches_project_mask(femur):
    centre = femur.vertices.mean(axis=0)
    for primary in (0.0, 70.0, 160.0):
        view = sa.View.from_c_arm(1000, 600, 1.5, (160, 260), primary, 10.0, isocenter=centre)
        mask = sa.project_mask(femur, view)
        assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
        fill = _even_odd_fill(sa.silhouette(femur, view, outer_only=True), *view.shape[::-1])
        iou = (fill & mask).sum() / (fill | mask).sum()
        assert iou >= 0.99, (primary, iou)


# ---------------------------------------------------------------- real VerSe vertebrae
@pytest.fixture(scope="module")
def vertebrae(data_dir):
    return {s: load_trimesh(require(verse_paths(data_dir, s)[0])) for s in VERSE_SUBJECTS}


def _vertebra_view(mesh, angle) -> sa.View:
    return sa.View.from_c_arm(
        1000.0, 700.0, 1.2, (160, 160), primary_angle=angle, isocenter=mesh.vertices.mean(axis=0)
    )


@pytest.mark.parametrize("subject", VERSE_SUBJECTS)
def test_verse_outer_silhouette_fill_equals_project_mask(vertebrae, subject):
    mesh = vertebrae[subject]
    for angle in (0.0, 60.0, 120.0):
        view = _vertebra_view(mesh, angle)
        mask = sa.project_mask(mesh, view)
        # the whole vertebra is in the image
        assert mask.sum() > 2000
        assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())
        outer = sa.silhouette(mesh, view, outer_only=True)
        assert outer
        fill = _even_odd_fill(outer, view.width, view.height)
        iou = (fill & mask).sum() / (fill | mask).sum()
        assert iou >= 0.99, (subject, angle, iou)
        # the main loop is the outline of the projected shape: it carries the 2D-3D link
        main = max(outer, key=len)
        assert main.closed and len(main) > 100
        np.testing.assert_array_equal(main.points3d, mesh.vertices[main.vertices])
        np.testing.assert_allclose(view.project(main.points3d), main.points, atol=1e-9)


def test_verse_outer_only_contours_are_closed_loops(vertebrae):
    # documented: outer_only=True gives the outer boundary "chained into closed loops"
    open_ones = []
    for subject, mesh in vertebrae.items():
        for angle in (0.0, 60.0, 120.0):
            view = _vertebra_view(mesh, angle)
            for c in sa.silhouette(mesh, view, outer_only=True):
                if not c.closed:
                    open_ones.append((subject, angle, len(c)))
    assert open_ones == [], f"{len(open_ones)} open outer contours, e.g. {open_ones[:5]}"


def test_verse_outer_only_mesh_edges_are_mesh_edges(vertebrae):
    # documented: mesh_edges[i] is "the mesh edge to the next point", except on the segments
    # flagged `gap` (bridges where projected contour curves cross), which are few and short
    bad = []
    n_gap = n_seg = 0
    for subject in VERSE_SUBJECTS[:3]:
        mesh = vertebrae[subject]
        real = _edge_set(mesh.edges_unique)
        for angle in (0.0, 60.0, 120.0):
            view = _vertebra_view(mesh, angle)
            for c in sa.silhouette(mesh, view, outer_only=True):
                segs = _segments(c)
                assert c.gap.shape == (len(segs),) and c.on_boundary.shape == (len(segs),)
                n_seg += len(segs)
                for e, is_gap in zip(segs, c.gap, strict=True):
                    assert e[0] != e[1], "no repeated points"
                    if is_gap:
                        n_gap += 1
                        p = view.project(mesh.vertices[list(e)])
                        assert np.linalg.norm(p[0] - p[1]) < 15.0
                    elif (min(e), max(e)) not in real:
                        bad.append((subject, angle, tuple(int(x) for x in e)))
    assert bad == [], f"{len(bad)} outer-contour segments are not mesh edges, e.g. {bad[:3]}"
    assert n_gap < 0.2 * n_seg


def test_verse_full_silhouette_edges_are_the_facing_changes(vertebrae):
    mesh = vertebrae[VERSE_SUBJECTS[1]]
    view = _vertebra_view(mesh, 60.0)
    contours = sa.silhouette(mesh, view)
    got = np.vstack([_segments(c) for c in contours])
    assert _edge_set(got) == _contour_edges_numpy(mesh, view.source)
    assert len(got) == len(_edge_set(got))


# ---------------------------------------------------------------- project_mask
@pytest.mark.parametrize("subject", VERSE_SUBJECTS[:2])
def test_project_mask_agrees_with_point_in_triangle_rasterization(vertebrae, subject):
    mesh = vertebrae[subject]
    view = _vertebra_view(mesh, 60.0)
    mask = sa.project_mask(mesh, view)
    assert mask.dtype == np.bool_ and mask.shape == view.shape
    inner, outer = raster_triangles(view.project(mesh.vertices)[mesh.faces], *view.shape[::-1])
    # every pixel centre clearly inside a projected triangle is set; nothing clearly outside is
    assert not (inner & ~mask).any()
    assert not (mask & ~outer).any()
    assert (outer & ~inner).sum() <= 0.01 * inner.sum()  # the ambiguous band is thin


def test_project_mask_of_a_square_has_no_gap_on_the_shared_diagonal():
    view = sa.View.from_intrinsics(np.diag([100.0, 100.0, 1.0]), np.eye(3), [0, 0, 100.0], 16, 12)
    v = np.array([[2, 2, 0], [10, 2, 0], [10, 8, 0], [2, 8, 0.0]])
    for faces in ([[0, 1, 2], [0, 2, 3]], [[0, 1, 3], [1, 2, 3]]):
        mask = sa.project_mask(sa.Mesh(v, np.array(faces)), view)
        # strictly inside the square: all set, diagonal included
        assert mask[3:8, 3:10].all()
        # outside the closed square: none set
        outside = np.ones_like(mask)
        outside[2:9, 2:11] = False
        assert not mask[outside].any()


def test_project_mask_of_the_sphere_is_the_analytic_disc(sphere_mesh):
    view = SPHERE_VIEWS["oblique"][0]()
    mask = sa.project_mask(sphere_mesh, view)
    curve = view.project(tangency_circle(view.source, CENTRE, RADIUS, n=20000))
    pc = pixel_grid(view.width, view.height)
    inside = mpath.Path(curve[::10], closed=True).contains_points(pc).reshape(view.shape)
    # the polyhedron is inscribed in the sphere: only pixels at the rim may differ
    d = cKDTree(curve).query(pc)[0].reshape(view.shape)
    assert not ((mask != inside) & (d > 0.5)).any()
    assert not (mask & ~inside & (d > 1e-3)).any()


# ---------------------------------------------------------------- open meshes
@pytest.fixture(scope="module")
def capped_sphere():
    s = trimesh.creation.icosphere(4, radius=20.0)
    keep = s.triangles_center[:, 2] < 12.0
    return trimesh.Trimesh(s.vertices, s.faces[keep], process=False)


@pytest.mark.parametrize("secondary", [0.0, 60.0, -60.0, 90.0])
def test_open_sphere_boundary_segments(capped_sphere, secondary):
    view = sa.View.from_c_arm(1000, 600, 0.5, (200, 200), secondary_angle=secondary)
    contours = sa.silhouette(capped_sphere, view)
    assert contours
    bnd = _boundary_edges_numpy(capped_sphere.faces)
    seg_b, seg_f = [], []
    for c in contours:
        s = _segments(c)
        assert c.on_boundary.shape == (len(s),)
        seg_b += [tuple(sorted(map(int, e))) for e in s[c.on_boundary]]
        seg_f += [tuple(sorted(map(int, e))) for e in s[~c.on_boundary]]
    # every boundary edge once, flagged; the folds are exactly the facing changes
    assert sorted(seg_b) == sorted(bnd)
    assert set(seg_f) == _contour_edges_numpy(capped_sphere, view.source)
    assert len(seg_f) == len(set(seg_f))
    assert any(c.on_boundary.any() for c in contours)


def test_open_femoral_shaft_has_boundary_segments(femur):
    keep = femur.triangles_center[:, 2] > femur.bounds[0, 2] + 40.0  # cut the shaft
    cut = trimesh.Trimesh(femur.vertices, femur.faces[keep], process=False)
    bnd = _boundary_edges_numpy(cut.faces)
    assert len(bnd) > 10
    view = sa.View.from_c_arm(1000, 600, 1.0, (200, 300), 20.0, 5.0, isocenter=cut.vertices.mean(0))
    contours = sa.silhouette(cut, view)
    flagged = set()
    for c in contours:
        s = _segments(c)
        flagged |= _edge_set(s[c.on_boundary])
        assert _edge_set(s[~c.on_boundary]).isdisjoint(bnd)
    assert flagged == bnd


def test_cut_cylinder_contours(tmp_path):
    cyl = trimesh.creation.cylinder(radius=10.0, height=40.0, sections=64)
    # drop the two caps: an open tube, boundary = the two rims
    normals_z = np.abs(cyl.face_normals[:, 2])
    tube = trimesh.Trimesh(cyl.vertices, cyl.faces[normals_z < 0.5], process=False)
    bnd = _boundary_edges_numpy(tube.faces)
    assert len(bnd) == 128
    view = sa.View.from_c_arm(1000, 600, 0.5, (200, 200), secondary_angle=30.0)
    contours = sa.silhouette(tube, view)
    flagged = set()
    for c in contours:
        flagged |= _edge_set(_segments(c)[c.on_boundary])
    assert flagged == bnd
    # the two side lines of the tube are the folds
    folds = set()
    for c in contours:
        folds |= _edge_set(_segments(c)[~c.on_boundary])
    assert folds == _contour_edges_numpy(tube, view.source)
    assert len(folds) >= 2


# ---------------------------------------------------------------- views that do not see the mesh
def test_mesh_behind_the_source_is_an_error(sphere_mesh):
    # source at y = −300 looking along −y (towards an isocentre at y = −900): the sphere,
    # around y = −5, is behind it — an empty result would be trusted (issue 11, item 7)
    view = sa.View.from_c_arm(1000, 600, 0.5, (200, 200), primary_angle=180, isocenter=(0, -900, 0))
    assert (view.depth(sphere_mesh.vertices) < 0).all()
    for outer in (False, True):
        with pytest.raises(ValueError, match="behind the source"):
            sa.silhouette(sphere_mesh, view, outer_only=outer)
    with pytest.raises(ValueError, match="behind the source"):
        sa.project_mask(sphere_mesh, view)


def test_packed_silhouette_is_a_sequence_of_contours(sphere_mesh):
    view = sa.View.from_c_arm(1000, 600, 0.5, (200, 200), isocenter=(0, 0, 0))
    s = sa.silhouette(sphere_mesh, view)
    assert isinstance(s, sa.Silhouette) and len(s) >= 1
    assert s.offsets[-1] == len(s.points) == len(s.vertices) == len(s.points3d)
    cs = list(s)
    assert len(cs) == len(s) and len(s[:1]) == 1
    np.testing.assert_array_equal(s[-1].vertices, cs[-1].vertices)
    assert s[0].closed == bool(s.closed[0])
    np.testing.assert_array_equal(np.concatenate([c.points for c in cs]), s.points)
    assert sum(len(c.gap) for c in cs) == len(s.gap)
    with pytest.raises(IndexError):
        s[len(s)]
    with pytest.raises(AttributeError):
        s.points = None
    with pytest.raises(ValueError):
        s.points[0, 0] = 1.0


def test_silhouette_bad_view_type(sphere_mesh):
    with pytest.raises(TypeError, match="`view`"):
        sa.silhouette(sphere_mesh, np.eye(3, 4))
    with pytest.raises(TypeError, match="`view`"):
        sa.project_mask(sphere_mesh, "view")
