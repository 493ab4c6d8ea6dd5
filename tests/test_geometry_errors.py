"""Bad input to the geometry engine (issue 3, section 7): clear errors that name the argument,
no crash, and the documented winding-number behaviour for open meshes."""

from __future__ import annotations

import numpy as np
import pytest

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


# ---------------------------------------------------------------- Volume
@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        (
            {"spacing": (1, 0, 1)},
            ValueError,
            r"Expected `spacing` to be positive \(three finite values > 0\), got \[1.0, 0.0, 1.0\]",
        ),
        ({"spacing": -1.0}, ValueError, r"Expected `spacing` to be positive"),
        ({"spacing": (1, np.nan, 1)}, ValueError, r"`spacing` to contain only finite values"),
        ({"spacing": (1, 1)}, ValueError, r"Expected `spacing` to have shape \(3,\), got \(2,\)"),
        ({"origin": (1, 1)}, ValueError, r"Expected `origin` to have shape \(3,\), got \(2,\)"),
        ({"origin": (0, 0, np.inf)}, ValueError, r"`origin` to contain only finite values"),
        (
            {"direction": [[1, 0, 0], [0, 1, 0], [1, 1, 0]]},
            ValueError,
            r"Expected `direction` to be an invertible 3×3 matrix, got .* \(determinant 0\)",
        ),
        ({"direction": np.zeros((3, 3))}, ValueError, r"`direction` to be an invertible"),
        (
            {"direction": np.eye(2)},
            ValueError,
            r"Expected `direction` to have shape \(3, 3\), got \(2, 2\)",
        ),
    ],
    ids=[
        "zero-spacing",
        "negative-spacing",
        "nan-spacing",
        "spacing-2",
        "origin-2",
        "inf-origin",
        "singular",
        "zero-direction",
        "direction-2x2",
    ],
)
def test_bad_volume_geometry(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        sa.Volume(np.zeros((4, 5, 6)), **kwargs)


@pytest.mark.parametrize(
    ("data", "exc", "match"),
    [
        (
            np.zeros((4, 5)),
            ValueError,
            r"Expected `data` to have shape \(nx, ny, nz\), got \(4, 5\)",
        ),
        (
            np.zeros((4, 5, 6, 2)),
            ValueError,
            r"Expected `data` to have shape \(nx, ny, nz\), got \(4, 5, 6, 2\)",
        ),
        (
            np.zeros((0, 5, 6)),
            ValueError,
            r"Expected `data` to have no empty axis, got \(0, 5, 6\)",
        ),
        (np.full((2, 2, 2), "a"), TypeError, r"Expected `data` to be real numbers, got dtype <U1"),
    ],
    ids=["2d", "4d", "empty", "strings"],
)
def test_bad_volume_data(data, exc, match):
    with pytest.raises(exc, match=match):
        sa.Volume(data)


def test_bad_affine():
    with pytest.raises(ValueError, match=r"Expected `affine` to have shape \(4, 4\), got \(3, 4\)"):
        sa.Volume.from_affine(np.zeros((2, 2, 2)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match=r"Expected `affine` to have non-zero columns"):
        sa.Volume.from_affine(np.zeros((2, 2, 2)), np.diag([1.0, 0.0, 1.0, 1.0]))
    with pytest.raises(
        ValueError, match=r"Expected `data` to have shape \(4, 5, 6\), got \(4, 5, 7\)"
    ):
        VOL.with_data(np.zeros((4, 5, 7)))


@pytest.mark.parametrize("order", [2, 3, -1])
def test_sample_order(order):
    with pytest.raises(
        ValueError, match=rf"Expected `order` to be 0 \(nearest\) or 1 \(trilinear\), got {order}"
    ):
        VOL.sample(np.zeros((1, 3)), order=order)


def test_volume_point_shapes():
    with pytest.raises(ValueError, match=r"Expected `points` to have shape \(n, 3\), got \(2, 2\)"):
        VOL.sample(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"Expected `points` to have shape \(n, 3\), got \(2, 2\)"):
        VOL.world_to_index(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"Expected `index` to have shape \(n, 3\), got \(2, 4\)"):
        VOL.index_to_world(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"`points` to contain only finite values"):
        VOL.sample(np.array([[np.nan, 0.0, 0.0]]))


def test_bad_grid_arguments():
    with pytest.raises(ValueError, match=r"Expected either `like` or `shape`"):
        sa.voxelize(MESH)
    with pytest.raises(ValueError, match=r"Expected `shape` to have 3 sizes, got 2"):
        sa.voxelize(MESH, shape=(4, 4))
    with pytest.raises(ValueError, match=r"Expected `shape` to be an integer >= 1, got 0"):
        sa.voxelize(MESH, shape=(4, 0, 4))
    with pytest.raises(TypeError, match=r"Expected `like` to be a shapeatlas.Volume, got ndarray"):
        sa.voxelize(MESH, like=np.zeros((3, 3, 3)))
    with pytest.raises(ValueError, match=r"Expected `spacing` to be positive"):
        sa.voxelize(MESH, shape=(4, 4, 4), spacing=0.0)
    with pytest.raises(ValueError, match=r"`direction` to be an invertible"):
        sa.signed_distance_volume(MESH, shape=(4, 4, 4), direction=np.zeros((3, 3)))
    with pytest.raises(
        TypeError, match=r"Expected `volume` to be a shapeatlas.Volume, got ndarray"
    ):
        sa.sample_inside(np.zeros((3, 3, 3)), MESH)
    with pytest.raises(TypeError, match=r"Expected `volume` to be a shapeatlas.Volume"):
        sa.sample_profiles(np.zeros((3, 3, 3)), MESH, 1.0, 3)
    with pytest.raises(ValueError, match=r"Expected `n` to be an integer >= 2, got 1"):
        sa.sample_profiles(VOL, MESH, 2.0, 1)
    for length in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"Expected `length` to be a positive number"):
            sa.sample_profiles(VOL, MESH, length, 5)
    for level in (1000.0, 0.0, np.nan):
        with pytest.raises(
            ValueError, match=r"Expected `level` strictly between the volume's minimum and maximum"
        ):
            sa.mesh_from_volume(VOL, level)
    with pytest.raises(TypeError, match=r"Expected `volume` to be a shapeatlas.Volume"):
        sa.mesh_from_volume(np.zeros((3, 3, 3)), 0.5)


# ---------------------------------------------------------------- registration
A = sa.Mesh.from_trimesh(trimesh.creation.icosphere(2))
B = sa.Mesh.from_trimesh(trimesh.creation.icosphere(2, radius=1.2))
LM = A.vertices[[0, 5, 9, 20]]


@pytest.mark.parametrize(
    ("template_landmarks", "target_landmarks", "match"),
    [
        (
            LM,
            LM[:3],
            r"Expected `target_landmarks` to have shape \(4, 3\) \(one per template landmark\), got \(3, 3\)",
        ),
        (
            [0, 5, 9, 20],
            LM[:3],
            r"Expected `target_landmarks` to have shape \(4, 3\) \(one per template landmark\), got \(3, 3\)",
        ),
        (LM, None, r"Expected both `template_landmarks` and `target_landmarks`, or neither"),
        (None, LM, r"Expected both `template_landmarks` and `target_landmarks`, or neither"),
        (
            LM[:, :2],
            LM[:, :2],
            r"Expected `template_landmarks` to have shape \(n, 3\), got \(4, 2\)",
        ),
        (LM, LM[:, :2], r"Expected `target_landmarks` to have shape \(n, 3\), got \(4, 2\)"),
        (
            [0, 5, 9, 100000],
            LM,
            r"Expected `template_landmarks` to hold vertex indices in \[0, 162\), got 100000",
        ),
        (
            [0, 5, -1, 3],
            LM,
            r"Expected `template_landmarks` to hold vertex indices in \[0, 162\), got -1",
        ),
        (
            LM,
            np.where(np.eye(4, 3) > 0, np.nan, LM),
            r"`target_landmarks` to contain only finite values",
        ),
    ],
    ids=[
        "count",
        "count-indices",
        "template-only",
        "target-only",
        "2d",
        "2d-target",
        "index-range",
        "negative-index",
        "nan",
    ],
)
def test_nonrigid_landmark_errors(template_landmarks, target_landmarks, match):
    with pytest.raises(ValueError, match=match):
        sa.nonrigid_icp(A, B, template_landmarks, target_landmarks)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"stiffness": [(1.0, 2.0)]},
            r"Expected `stiffness` to be a sequence of \(stiffness, landmark weight, max iterations\), got shape \(1, 2\)",
        ),
        ({"stiffness": []}, r"Expected `stiffness` to be a sequence"),
        ({"stiffness": [(-1.0, 0.0, 3)]}, r"Expected `stiffness` to hold non-negative values"),
        ({"distance_threshold": 0.0}, r"Expected `distance_threshold` to be positive, got 0"),
        ({"distance_threshold": -2.0}, r"Expected `distance_threshold` to be positive"),
    ],
    ids=[
        "stiffness-shape",
        "stiffness-empty",
        "stiffness-negative",
        "threshold-zero",
        "threshold-negative",
    ],
)
def test_nonrigid_option_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.nonrigid_icp(A, B, **kwargs)


def test_nonrigid_mesh_errors():
    with pytest.raises(TypeError, match=r"Expected `template` to be a shapeatlas.Mesh"):
        sa.nonrigid_icp(np.zeros((3, 3)), B)
    with pytest.raises(TypeError, match=r"Expected `target` to be a shapeatlas.Mesh"):
        sa.nonrigid_icp(A, "target.ply")
    # an array is a point cloud: its points must be 3D and finite
    with pytest.raises(ValueError, match=r"`target`"):
        sa.nonrigid_icp(A, np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"`target`"):
        sa.nonrigid_icp(A, np.full((5, 3), np.nan))
    with pytest.raises(ValueError, match=r"`vertices` to contain only finite values"):
        sa.nonrigid_icp(
            A,
            trimesh.Trimesh(np.where(B.vertices > 1.1, np.nan, B.vertices), B.faces, process=False),
        )


def test_nonrigid_triangle_soup_template():
    soup = trimesh.Trimesh(
        A.vertices[A.faces].reshape(-1, 3),
        np.arange(3 * len(A.faces)).reshape(-1, 3),
        process=False,
    )
    with pytest.raises(ValueError, match=r"`template` to be a connected surface.*merge_vertices"):
        sa.nonrigid_icp(soup, B)


def test_nonrigid_callback_exception_propagates():
    class Stop(Exception):
        pass

    def callback(info):
        raise Stop(info["step"])

    with pytest.raises(Stop):
        sa.nonrigid_icp(A, B, callback=callback)


@pytest.mark.parametrize(
    ("args", "kwargs", "exc", "match"),
    [
        (
            (np.zeros((10, 2)), B),
            {},
            ValueError,
            r"Expected `source_points` to have shape \(n, 3\), got \(10, 2\)",
        ),
        (
            (np.zeros((10, 3)), np.zeros((10, 2))),
            {},
            ValueError,
            r"Expected `target` to have shape \(n, 3\), got \(10, 2\)",
        ),
        (
            (np.full((5, 3), np.nan), B),
            {},
            ValueError,
            r"`source_points` to contain only finite values",
        ),
        (
            (A.vertices[:2], B),
            {},
            ValueError,
            r"Expected `source_points` to have at least 3 points, got 2",
        ),
        (
            (A.vertices, B),
            {"trim": 0.0},
            ValueError,
            r"Expected `trim` to be a fraction in \(0, 1\], got 0",
        ),
        (
            (A.vertices, B),
            {"trim": 1.5},
            ValueError,
            r"Expected `trim` to be a fraction in \(0, 1\], got 1.5",
        ),
        (
            (A.vertices, B),
            {"max_iterations": 0},
            ValueError,
            r"Expected `max_iterations` to be an integer >= 1, got 0",
        ),
        (
            (A.vertices, B),
            {"init": np.eye(4)},
            TypeError,
            r"Expected `init` to be a 3D shapeatlas.SimilarityTransform",
        ),
        (
            (A.vertices, B.vertices),
            {"point_to_plane": True, "target_normals": np.zeros((3, 3))},
            ValueError,
            r"Expected `target_normals` to have shape \(162, 3\), got \(3, 3\)",
        ),
        (
            (A.vertices, B),
            {"max_distance": 1e-9},
            ValueError,
            r"`source_points` to have at least 3 matches within `max_distance`, got 0",
        ),
    ],
    ids=[
        "source-2d",
        "target-2d",
        "source-nan",
        "two-points",
        "trim-0",
        "trim-1.5",
        "iterations-0",
        "init-matrix",
        "normals-shape",
        "no-matches",
    ],
)
def test_icp_errors(args, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        sa.icp(*args, **kwargs)


def test_icp_negative_max_distance():
    """A negative ``max_distance`` is rejected with a message naming it (it must not behave
    like no limit at all)."""
    with pytest.raises(ValueError, match=r"`max_distance`"):
        sa.icp(A.vertices + 0.05, B, max_distance=-1.0)
