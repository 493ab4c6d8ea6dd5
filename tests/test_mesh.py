"""Bad input to shapeatlas.Mesh: clear errors that name the argument, no crash, and the
documented winding-number behaviour for open meshes (the oracle tests are in
test_mesh_queries.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")
ICO = trimesh.creation.icosphere(1)
V = np.asarray(ICO.vertices)
F = np.asarray(ICO.faces)
MESH = sa.Mesh(V, F)
OPEN = sa.Mesh(V, F[1:])  # one face removed: 3 boundary edges
PTS = np.random.default_rng(0).uniform(-0.5, 0.5, (10, 3))
VOL = sa.Volume(np.arange(120.0).reshape(4, 5, 6))


# ---------------------------------------------------------------- open meshes where exactness is asked
def test_open_mesh_contains_exact():
    with pytest.raises(
        ValueError,
        match=r"Expected `mesh` to be a closed.*exact inside test.*3 boundary edges",
    ):
        OPEN.contains(PTS, exact=True)
    # the default uses the generalized winding number (documented threshold 0.5)
    np.testing.assert_array_equal(OPEN.contains(PTS), OPEN.winding_number(PTS) >= 0.5)
    assert OPEN.contains(np.zeros((1, 3)))[0]


@pytest.mark.parametrize(
    "call",
    [
        lambda m: sa.voxelize(m, shape=(4, 4, 4)),
        lambda m: sa.sample_inside(VOL, m),
    ],
    ids=["voxelize", "sample_inside"],
)
def test_open_mesh_voxelize(call):
    with pytest.raises(ValueError, match=r"Expected `mesh` to be a closed.*3 boundary edges"):
        call(OPEN)
    # a trimesh with the same hole gets the same error
    with pytest.raises(ValueError, match=r"`mesh`.*boundary edges"):
        call(trimesh.Trimesh(V, F[1:], process=False))


def test_inconsistent_orientation_contains_exact():
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ValueError, match=r"`mesh`.*inconsistent face orientation"):
        sa.Mesh(V, flipped).contains(PTS, exact=True)


def test_inconsistent_orientation_voxelize_message():
    """``voxelize`` rejects a closed mesh with one flipped face, and its message names the
    problem (inconsistent orientation), not only the boundary-edge count."""
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ValueError, match=r"`mesh`") as info:
        sa.voxelize(sa.Mesh(V, flipped), shape=(4, 4, 4))
    assert "inconsistent" in str(info.value)


# ---------------------------------------------------------------- Mesh construction
def test_degenerate_face_repeated_vertex():
    f = F.copy()
    f[3] = [f[3, 0], f[3, 0], f[3, 1]]
    with pytest.raises(
        ValueError,
        match=r"Expected `faces` to be faces with three distinct vertices, got face 3",
    ):
        sa.Mesh(V, f)


@pytest.mark.parametrize("third", [[4.0, 0.0, 0.0], [4.0, 1e-15, 0.0], [2.0, 0.0, 0.0]])
def test_degenerate_face_zero_area(third):
    v = np.vstack([V, [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], third]])
    f = np.vstack([F, [len(V), len(V) + 1, len(V) + 2]])
    with pytest.raises(
        ValueError,
        match=rf"Expected `faces` to be faces of non-zero area.*got face {len(F)} .*zero area",
    ):
        sa.Mesh(v, f)


def test_thin_but_valid_face_accepted():
    v = np.vstack([V, [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [4.0, 1e-6, 0.0]]])
    f = np.vstack([F, [len(V), len(V) + 1, len(V) + 2]])
    m = sa.Mesh(v, f)
    np.testing.assert_allclose(m.face_normals[-1], [0, 0, 1], atol=1e-12)
    assert np.isfinite(m.vertex_normals).all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_vertices(bad):
    v = V.copy()
    v[2, 1] = bad
    with pytest.raises(
        ValueError,
        match=r"Expected `vertices` to contain only finite values, got a non-finite value in row 2",
    ):
        sa.Mesh(v, F)
    with pytest.raises(ValueError, match=r"`vertices`.*finite"):
        sa.Mesh.from_trimesh(trimesh.Trimesh(v, F, process=False))


@pytest.mark.parametrize("bad", [len(V), len(V) + 100, -1])
def test_face_index_out_of_range(bad):
    with pytest.raises(
        ValueError, match=rf"Expected `faces` to hold vertex indices in \[0, {len(V)}\), got {bad}"
    ):
        sa.Mesh(V, np.vstack([F, [0, 1, bad]]))


@pytest.mark.parametrize(
    ("vertices", "faces", "match"),
    [
        (
            np.zeros((0, 3)),
            np.zeros((0, 3), int),
            r"Expected `vertices` to have at least 3 points, got 0",
        ),
        (V, np.zeros((0, 3), int), r"Expected `faces` to have at least 1 face, got 0"),
        (V[:, :2], F, r"Expected `vertices` to have shape \(n, 3\), got \(42, 2\)"),
        (V, np.c_[F, F[:, 0]], r"Expected `faces` to have shape \(F, 3\), got \(80, 4\)"),
    ],
    ids=["no-vertices", "no-faces", "2d-vertices", "quads"],
)
def test_bad_mesh_arrays(vertices, faces, match):
    with pytest.raises(ValueError, match=match):
        sa.Mesh(vertices, faces)


def test_bad_mesh_types():
    with pytest.raises(
        TypeError, match=r"Expected `faces` to be an integer array, got dtype float64"
    ):
        sa.Mesh(V, F.astype(float))
    with pytest.raises(TypeError, match=r"Expected `mesh` to be a trimesh.Trimesh"):
        sa.Mesh.from_trimesh(V)
    with pytest.raises(ValueError, match=r"`vertices` to have at least 3 points, got 0"):
        sa.Mesh.from_trimesh(trimesh.Trimesh())
    with pytest.raises(
        TypeError,
        match=r"Expected `mesh` to be a shapeatlas.Mesh, a trimesh.Trimesh or \(vertices, faces\), got ndarray",
    ):
        sa.voxelize(V, shape=(4, 4, 4))
    with pytest.raises(ValueError, match=r"`vertices` to have at least 3 points"):
        sa.voxelize(trimesh.Trimesh(), shape=(4, 4, 4))


def test_mesh_is_immutable():
    with pytest.raises(ValueError, match="read-only"):
        MESH.vertices[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        MESH.faces[0, 0] = 1
    with pytest.raises(AttributeError):
        MESH.vertices = V  # type: ignore[misc]


# ---------------------------------------------------------------- queries
@pytest.mark.parametrize(
    "method", ["closest_points", "contains", "winding_number", "signed_distance"]
)
@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((4, 2)), r"Expected `points` to have shape \(n, 3\), got \(4, 2\)"),
        (np.zeros(3), r"Expected `points` to have shape \(n, 3\), got \(3,\)"),
        (
            np.array([[0.0, np.nan, 0.0]]),
            r"Expected `points` to contain only finite values, got a non-finite value in row 0",
        ),
    ],
    ids=["n-by-2", "flat", "nan"],
)
def test_query_point_shapes(method, points, match):
    with pytest.raises(ValueError, match=match):
        getattr(MESH, method)(points)


def test_ray_arguments():
    o = np.zeros((2, 3))
    with pytest.raises(
        ValueError, match=r"Expected `directions` to have shape \(2, 3\), got \(2, 2\)"
    ):
        MESH.ray_cast(o, np.ones((2, 2)))
    with pytest.raises(
        ValueError, match=r"Expected `directions` to have shape \(2, 3\), got \(3, 3\)"
    ):
        MESH.ray_cast(o, np.ones((3, 3)))
    with pytest.raises(
        ValueError, match=r"Expected `origins` to have shape \(n, 3\), got \(2, 2\)"
    ):
        MESH.ray_cast(np.zeros((2, 2)), np.ones((2, 3)))
    with pytest.raises(
        ValueError,
        match=r"`directions` to contain only finite values, got a non-finite value in row 1",
    ):
        MESH.ray_cast(o, np.array([[0, 0, 1.0], [np.nan, 0, 0]]))


@pytest.mark.parametrize("method", ["ray_cast", "ray_cast_all"])
def test_zero_ray_direction(method):
    with pytest.raises(
        ValueError,
        match=r"Expected `directions` to be non-zero direction vectors, got a zero vector in row 1",
    ):
        getattr(MESH, method)(np.zeros((2, 3)), np.array([[0, 0, 1.0], [0, 0, 0]]))


def test_ray_max_distance_nan():
    """``max_distance=nan`` is rejected with a message naming the argument (it would turn every
    ray into a miss)."""
    with pytest.raises(ValueError, match=r"`max_distance`"):
        MESH.ray_cast(np.zeros((2, 3)), np.ones((2, 3)), max_distance=np.nan)


def test_subdivide_iterations():
    """``subdivide`` validates ``iterations``: 0 is the mesh itself, -1 is a ValueError and 1.5
    a TypeError, both naming the argument."""
    assert MESH.subdivide(0).faces.shape == MESH.faces.shape
    with pytest.raises(ValueError, match=r"`iterations`"):
        MESH.subdivide(-1)
    with pytest.raises(TypeError, match=r"`iterations`"):
        MESH.subdivide(1.5)


# ---------------------------------------------------------------- the caller's arrays, new vertices
def test_mesh_leaves_the_callers_array_alone():
    v = V.copy()
    m = sa.Mesh(v, F)
    assert v.flags.writeable  # not frozen by the mesh
    v[0] += 1.0  # and its changes do not show through
    np.testing.assert_array_equal(m.vertices, V)
    w = V * 2.0
    big = m.with_vertices(w)
    assert w.flags.writeable
    w[0] = 0.0
    np.testing.assert_array_equal(big.vertices, V * 2.0)
    with pytest.raises(ValueError, match="read-only"):
        big.vertices[0, 0] = 1.0


def _deformed(v: np.ndarray, amp: float) -> np.ndarray:
    c = v.mean(axis=0)
    u = (v - c) / np.abs(v - c).max()
    k = 1.0 + amp * np.sin(3.0 * u[:, 0]) * np.cos(2.0 * u[:, 1])
    return c + (v - c) * k[:, None] + [0.0, 0.0, 5.0 * amp]


def _same_mesh(a: sa.Mesh, b: sa.Mesh, view: sa.View, q: np.ndarray) -> None:
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.face_normals, b.face_normals)
    np.testing.assert_allclose(a.vertex_normals, b.vertex_normals, atol=1e-12)
    assert a.volume == pytest.approx(b.volume, rel=1e-12)
    assert a.area == pytest.approx(b.area, rel=1e-12)
    assert a.is_watertight == b.is_watertight
    ca, cb = a.closest_points(q), b.closest_points(q)
    np.testing.assert_allclose(ca.distance, cb.distance, atol=1e-12)
    np.testing.assert_array_equal(a.contains(q), b.contains(q))
    # the silhouette: the same contours, point for point, whether the faces were tested
    # one by one (a mesh's first silhouettes) or by the patches' normal cones (a mesh seen
    # in many views; the moved mesh's patches reuse its base's grouping of faces)
    first = sa.silhouette(b, view)
    for _ in range(6):
        sa_, sb = sa.silhouette(a, view), sa.silhouette(b, view)
        for s in (sa_, sb):
            np.testing.assert_array_equal(s.vertices, first.vertices)
            np.testing.assert_array_equal(s.points, first.points)
            np.testing.assert_array_equal(s.offsets, first.offsets)
            np.testing.assert_array_equal(s.closed, first.closed)


def test_with_vertices_is_the_mesh_built_afresh(data_dir):
    """On a real VerSe vertebra (its own marching-cubes tessellation), deformed ever more:
    the moved mesh answers every query as ``Mesh(vertices, faces)`` does."""
    tm = trimesh.load(
        require(data_dir / "verse-l1-vertebrae" / "raw" / "sub-verse013_segment_20.ply"),
        process=False,
    )
    base = sa.Mesh.from_trimesh(tm)
    view = sa.View.from_c_arm(1000, 700, 0.5, (256, 256), isocenter=tm.vertices.mean(axis=0))
    for _ in range(6):  # seen in several views: its patches built, the moved meshes reuse them
        sa.silhouette(base, view)
    rng = np.random.default_rng(3)
    q = tm.vertices.mean(axis=0) + rng.normal(scale=20.0, size=(200, 3))
    moved = base
    for amp in (0.0, 0.02, 0.1, 0.3):
        v = _deformed(np.asarray(tm.vertices), amp)
        moved = moved.with_vertices(v)  # chained: each made from the last
        _same_mesh(moved, sa.Mesh(v, tm.faces), view, q)
        # and the core's meshes agree with trimesh's normals
        np.testing.assert_allclose(
            moved.face_normals,
            trimesh.Trimesh(v, tm.faces, process=False).face_normals,
            atol=1e-9,
        )


def test_with_vertices_validates():
    with pytest.raises(
        ValueError, match=r"Expected `vertices` to have shape \(42, 3\), got \(41, 3\)"
    ):
        MESH.with_vertices(V[:-1])
    with pytest.raises(
        ValueError, match=r"Expected `vertices` to have shape \(42, 3\), got \(42, 2\)"
    ):
        MESH.with_vertices(V[:, :2])
    bad = V.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="`vertices` to contain only finite values.*row 5"):
        MESH.with_vertices(bad)
    with pytest.raises(ValueError, match="zero area"):
        MESH.with_vertices(np.ones_like(V))
    with pytest.raises(TypeError, match="`vertices`"):
        MESH.with_vertices("vertices")


def test_with_vertices_pickles_and_accepts_a_trimesh():
    import pickle

    tm = trimesh.Trimesh(V * 3.0, F, process=False)
    m = MESH.with_vertices(tm)  # a mesh-like gives its vertices
    back = pickle.loads(pickle.dumps(m))
    np.testing.assert_array_equal(back.vertices, V * 3.0)
    assert back.area == pytest.approx(9.0 * MESH.area)
