"""Volume geometry, sampling and mesh ↔ volume (issue 3, items 2, 3 and 5).

Oracles: the NIfTI/ITK convention ``world = origin + direction @ (index * spacing)`` written
out in numpy, scipy's ``map_coordinates``, nibabel's affine, analytic boxes and spheres, and the
real CT label map of ``lidc-chest-ct-diffdrr`` (round trip label → mesh → voxels).
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import require
from geometry_oracles import random_rotation
from scipy.ndimage import map_coordinates

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")

CT_SPACING = (0.703125, 0.703125, 2.5)


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def ct_dir(data_dir):
    return data_dir / "lidc-chest-ct-diffdrr"


@pytest.fixture(scope="module")
def mask(ct_dir):
    return sa.Volume.from_nifti(require(ct_dir / "mask.nii.gz"))


@pytest.fixture(scope="module")
def labels(ct_dir):
    with open(require(ct_dir / "structures.csv"), newline="") as fh:
        return {row["structure"]: int(row["id"]) for row in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def ct(ct_dir):
    return sa.Volume.from_nifti(require(ct_dir / "cxr.nii.gz"))


@pytest.fixture(scope="module")
def label_meshes(mask, labels):
    out = {}
    for name in ("vertebrae_L1", "vertebrae_T12"):
        lab = mask.data == labels[name]
        out[name] = (lab, sa.mesh_from_volume(mask.with_data(lab), 0.5))
    return out


def _oblique_volume(data=None, shape=(7, 8, 9), seed=0) -> sa.Volume:
    """A volume with a rotated, flipped (left-handed) direction and anisotropic spacing."""
    rng = np.random.default_rng(seed)
    d = random_rotation(rng)
    d[:, 1] *= -1
    assert np.linalg.det(d) < 0
    if data is None:
        data = rng.normal(size=shape)
    return sa.Volume(data, spacing=(0.5, 1.25, 2.0), origin=(10.0, -5.0, 3.0), direction=d)


def _sphere(radius: float, centre, subdivisions: int = 4) -> sa.Mesh:
    ico = trimesh.creation.icosphere(subdivisions, radius=radius)
    return sa.Mesh(np.asarray(ico.vertices) + centre, ico.faces)


def _sagitta(mesh: sa.Mesh, centre, radius: float) -> float:
    """Largest distance between the inscribed polyhedron and its sphere (at face centres the
    polyhedron is deepest; every vertex is on the sphere)."""
    tri = mesh.vertices[mesh.faces] - centre
    n = mesh.face_normals
    return float(radius - np.abs(np.einsum("ij,ij->i", n, tri[:, 0])).min())


# ---------------------------------------------------------------- geometry
def test_index_world_round_trip():
    vol = _oblique_volume()
    rng = np.random.default_rng(1)
    idx = rng.uniform(-2, 10, (200, 3))
    world = vol.index_to_world(idx)
    expected = np.array([vol.origin + vol.direction @ (i * vol.spacing) for i in idx])
    np.testing.assert_allclose(world, expected, atol=1e-12)
    np.testing.assert_allclose(vol.world_to_index(world), idx, atol=1e-12)
    # voxel centres: C-order over the integer indices
    centres = vol.voxel_centres()
    assert centres.shape == (7 * 8 * 9, 3)
    np.testing.assert_allclose(centres[1], vol.index_to_world([[0, 0, 1]])[0], atol=1e-12)
    np.testing.assert_allclose(centres[9], vol.index_to_world([[0, 1, 0]])[0], atol=1e-12)
    np.testing.assert_allclose(centres[-1], vol.index_to_world([[6, 7, 8]])[0], atol=1e-12)
    # neighbouring voxel centres are one spacing apart along each index axis
    grid = centres.reshape(7, 8, 9, 3)
    for axis in range(3):
        step = np.diff(grid, axis=axis)
        np.testing.assert_allclose(np.linalg.norm(step, axis=-1), vol.spacing[axis], atol=1e-12)


def test_affine_round_trip():
    vol = _oblique_volume()
    a = vol.affine
    assert a.shape == (4, 4)
    np.testing.assert_array_equal(a[3], [0, 0, 0, 1])
    np.testing.assert_allclose(a[:3, :3], vol.direction * vol.spacing, atol=1e-15)
    np.testing.assert_allclose(a[:3, 3], vol.origin)
    back = sa.Volume.from_affine(vol.data, a)
    np.testing.assert_allclose(back.spacing, vol.spacing, atol=1e-14)
    np.testing.assert_allclose(back.origin, vol.origin, atol=1e-14)
    np.testing.assert_allclose(back.direction, vol.direction, atol=1e-14)
    np.testing.assert_allclose(back.affine, a, atol=1e-14)
    rng = np.random.default_rng(2)
    idx = rng.uniform(0, 6, (50, 3))
    homog = np.c_[idx, np.ones(50)] @ a.T
    np.testing.assert_allclose(back.index_to_world(idx), homog[:, :3], atol=1e-12)
    # any invertible matrix: a sheared affine survives the round trip too
    sheared = np.array(
        [[0.7, 0.2, 0.0, 1.0], [0.0, -0.7, 0.3, 2.0], [0.1, 0.0, 2.5, 3.0], [0, 0, 0, 1]]
    )
    vs = sa.Volume.from_affine(np.zeros((3, 4, 5)), sheared)
    np.testing.assert_allclose(vs.affine, sheared, atol=1e-14)
    np.testing.assert_allclose(vs.world_to_index(vs.index_to_world(idx)), idx, atol=1e-12)


def test_with_data_keeps_geometry():
    vol = _oblique_volume()
    other = vol.with_data(np.ones(vol.shape, dtype=np.int16))
    np.testing.assert_array_equal(other.affine, vol.affine)
    assert other.data.dtype == np.int16 and other.shape == vol.shape
    assert not other.data.flags.writeable and not vol.data.flags.writeable


# ---------------------------------------------------------------- sampling
def test_sample_linear_field_exact():
    vol = _oblique_volume()
    a, b = np.array([0.3, -1.2, 2.5]), 4.0
    lin = vol.with_data((vol.voxel_centres() @ a + b).reshape(vol.shape))
    rng = np.random.default_rng(3)
    idx = rng.uniform(0, [6, 7, 8], (500, 3))
    idx[:4] = [[1, 1, 1], [5, 6, 7], [3, 3.5, 4], [1e-9, 1e-9, 1e-9]]
    pts = vol.index_to_world(idx)
    np.testing.assert_allclose(lin.sample(pts), pts @ a + b, rtol=0, atol=1e-10)
    # on an axis-aligned grid, exactly on the outer voxel centres too
    ax = sa.Volume(np.zeros((7, 8, 9)), spacing=(0.5, 1.25, 2.0), origin=(10.0, -5.0, 3.0))
    lin = ax.with_data((ax.voxel_centres() @ a + b).reshape(ax.shape))
    corners = ax.index_to_world(
        [[0, 0, 0], [6, 7, 8], [6, 0, 0], [0, 7, 0], [0, 0, 8], [3, 3.5, 8]]
    )
    np.testing.assert_allclose(lin.sample(corners), corners @ a + b, rtol=0, atol=1e-10)


def test_sample_at_own_voxel_centres():
    """Sampling a volume with a rotated direction at its own voxel centres gives back its data
    with both orders, border voxels included (the world → index rounding may put the outer
    centres a few ulps beyond the grid: they must not come back as ``fill``)."""
    vol = _oblique_volume()
    np.testing.assert_array_equal(
        vol.sample(vol.voxel_centres(), order=0).reshape(vol.shape), vol.data
    )
    got = vol.sample(vol.voxel_centres()).reshape(vol.shape)
    interior = np.zeros(vol.shape, bool)
    interior[1:-1, 1:-1, 1:-1] = True
    np.testing.assert_allclose(got[interior], vol.data[interior], atol=1e-12)
    assert not np.isnan(got).any(), f"{np.isnan(got).sum()} of {got.size} voxels came back NaN"
    np.testing.assert_allclose(got, vol.data, atol=1e-12)


def test_sample_trilinear_equals_scipy():
    vol = _oblique_volume(shape=(11, 12, 13))
    rng = np.random.default_rng(4)
    idx = rng.uniform(0, [10, 11, 12], (2000, 3))
    got = vol.sample(vol.index_to_world(idx))
    ref = map_coordinates(np.asarray(vol.data), idx.T, order=1)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    # integer data is interpolated as float
    ints = vol.with_data(rng.integers(-1000, 3000, vol.shape).astype(np.int16))
    ref = map_coordinates(np.asarray(ints.data, dtype=np.float64), idx.T, order=1)
    np.testing.assert_allclose(ints.sample(vol.index_to_world(idx)), ref, atol=1e-9)


def test_sample_nearest():
    vol = _oblique_volume(shape=(11, 12, 13))
    rng = np.random.default_rng(5)
    idx = rng.uniform(0, [10, 11, 12], (2000, 3))
    idx = idx[(np.abs(idx - np.floor(idx) - 0.5) > 1e-6).all(axis=1)]  # no ties
    got = vol.sample(vol.index_to_world(idx), order=0)
    ref = np.asarray(vol.data)[tuple(np.rint(idx).astype(int).T)]
    np.testing.assert_array_equal(got, ref)
    ref_scipy = map_coordinates(np.asarray(vol.data), idx.T, order=0)
    np.testing.assert_array_equal(got, ref_scipy)


def test_sample_fill_outside_trilinear():
    data = np.random.default_rng(6).normal(size=(4, 5, 6))
    vol = sa.Volume(data, spacing=(1.0, 2.0, 0.5), origin=(1.0, 2.0, 3.0))
    inside = np.array([[0, 0, 0], [3, 4, 5], [3, 0, 0], [1.5, 2.5, 5.0]])
    outside = np.array([[-0.01, 0, 0], [3.01, 1, 1], [1, -0.5, 1], [1, 1, 5.2], [-5, 20, 3]])
    got_in = vol.sample(vol.index_to_world(inside), fill=-7.0)
    np.testing.assert_allclose(got_in, map_coordinates(data, inside.T, order=1), atol=1e-12)
    np.testing.assert_array_equal(vol.sample(vol.index_to_world(outside), fill=-7.0), -7.0)
    assert np.isnan(vol.sample(vol.index_to_world(outside))).all()  # default fill: NaN
    assert vol.sample(np.zeros((0, 3))).shape == (0,)


def test_sample_fill_outside_nearest():
    """``fill`` applies beyond the outer voxel centres for ``order=0`` too, as scipy's
    ``map_coordinates(mode="constant")`` (not half a voxel further)."""
    data = np.random.default_rng(6).normal(size=(4, 5, 6))
    vol = sa.Volume(data)
    outside = np.array([[-0.4, 1, 1], [3.4, 1, 1], [1, -0.3, 1], [1, 1, 5.45]])
    ref = map_coordinates(data, outside.T, order=0, mode="constant", cval=-7.0)
    np.testing.assert_array_equal(ref, -7.0)
    np.testing.assert_array_equal(vol.sample(outside, order=0, fill=-7.0), ref)


# ---------------------------------------------------------------- NIfTI
def test_from_nifti_mask(mask, ct_dir):
    nib = pytest.importorskip("nibabel")
    img = nib.load(str(ct_dir / "mask.nii.gz"))
    assert mask.shape == (512, 512, 133)
    np.testing.assert_allclose(mask.spacing, CT_SPACING, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mask.affine, img.affine, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(mask.data, np.asarray(img.dataobj))
    assert mask.data.dtype == np.uint8 and mask.data.max() <= 118
    from nibabel.affines import apply_affine

    idx = np.array([[0, 0, 0], [511, 511, 132], [100.5, 200.25, 66.0]])
    np.testing.assert_allclose(mask.index_to_world(idx), apply_affine(img.affine, idx), atol=1e-9)
    # the x axis runs towards −x (a left-handed voxel grid in RAS+)
    assert np.linalg.det(mask.direction) < 0


def test_from_nifti_ct_hounsfield(ct, mask):
    np.testing.assert_allclose(ct.affine, mask.affine, atol=1e-12)
    # stored int16 − 1024 (scl_inter) = HU: air about −1000, the maximum 3071
    assert ct.data.max() == 3071
    assert np.median(ct.data[:, :, 66][:10, :10]) < -900  # a corner of a slice: air or padding


# ---------------------------------------------------------------- voxelization
def test_voxelize_box_half_integer_faces():
    """A box whose faces lie at half-integer positions on an integer grid: no voxel centre is
    on the surface, so the occupancy is exactly the voxels of the box."""
    box = trimesh.creation.box(extents=(5.0, 3.0, 7.0))
    box.apply_translation([1.0, 1.0, -1.0])
    vox = sa.voxelize(box, shape=(10, 9, 12), spacing=1.0, origin=(-4.0, -3.0, -6.0))
    assert vox.data.dtype == np.bool_ and vox.shape == (10, 9, 12)
    np.testing.assert_array_equal(vox.origin, [-4.0, -3.0, -6.0])
    expected = np.zeros((10, 9, 12), bool)
    # x in (-1.5, 3.5) → indices 3..7, y in (-0.5, 2.5) → 3..5, z in (-4.5, 2.5) → 2..8
    expected[3:8, 3:6, 2:9] = True
    np.testing.assert_array_equal(vox.data, expected)
    assert vox.data.sum() == 5 * 3 * 7
    # anisotropic spacing: 0.5 along z puts centres at ±0.25 from the faces, never on them
    vz = sa.voxelize(box, shape=(10, 9, 24), spacing=(1.0, 1.0, 0.5), origin=(-4.0, -3.0, -5.75))
    assert vz.data.sum() == 5 * 3 * 14


def test_voxelize_sphere_volume_and_contains():
    r = 10.0
    c = np.array([1.37, -0.71, 0.43])
    mesh = _sphere(r, c)
    grid = sa.Volume(np.zeros((27, 31, 19)), spacing=(0.9, 0.8, 1.3), origin=c - [12.1, 12.3, 12.2])
    vox = sa.voxelize(mesh, like=grid)
    np.testing.assert_array_equal(vox.affine, grid.affine)
    n = vox.data.sum()
    assert n * np.prod(grid.spacing) == pytest.approx(4 / 3 * np.pi * r**3, rel=0.03)
    pts = grid.voxel_centres()
    np.testing.assert_array_equal(vox.data.ravel(), mesh.contains(pts))
    # and exactly the analytic ball, away from the polyhedron's sagitta
    rad = np.linalg.norm(pts - c, axis=1)
    sag = _sagitta(mesh, c, r)
    clear = (rad < r - sag) | (rad > r)
    np.testing.assert_array_equal(vox.data.ravel()[clear], (rad < r)[clear])


def test_voxelize_any_direction():
    """Rotating the grid and the mesh together (including a left-handed, anisotropic grid)
    gives the same occupancy; a sheared grid matches ``contains`` at its voxel centres."""
    v, f = sa.synth.femur_template(2.0)
    mesh = sa.Mesh(v, f)
    lo, hi = mesh.bounds
    spacing = np.array([2.1, 1.7, 2.3])
    shape = tuple(int(s) for s in np.ceil((hi - lo + 6) / spacing) + 1)
    origin = lo - 3.0
    base = sa.voxelize(mesh, shape=shape, spacing=spacing, origin=origin)
    assert 1000 < base.data.sum() < base.data.size // 2
    np.testing.assert_array_equal(base.data.ravel(), mesh.contains(base.voxel_centres()))
    rng = np.random.default_rng(7)
    for flip in (False, True):
        q = random_rotation(rng)
        t = rng.normal(size=3) * 50
        d = q.copy()
        if flip:  # a left-handed grid: the first index axis reversed
            d[:, 0] *= -1
            o = q @ (origin + [spacing[0] * (shape[0] - 1), 0, 0]) + t
        else:
            o = q @ origin + t
        moved = sa.Mesh(v @ q.T + t, f)
        vox = sa.voxelize(moved, shape=shape, spacing=spacing, origin=o, direction=d)
        expected = base.data[::-1] if flip else base.data
        np.testing.assert_array_equal(vox.data, expected)
        np.testing.assert_allclose(vox.direction, d)
    shear = np.array([[1.0, 0.3, 0.0], [0.0, 1.0, 0.2], [0.1, 0.0, 1.0]])
    vs = sa.voxelize(
        mesh, shape=shape, spacing=spacing, origin=origin - [10, 10, 10], direction=shear
    )
    np.testing.assert_array_equal(vs.data.ravel(), mesh.contains(vs.voxel_centres()))
    assert vs.data.sum() > 1000


def test_signed_distance_volume_sphere():
    r = 8.0
    c = np.array([0.31, 0.27, -0.19])
    mesh = _sphere(r, c)
    grid = sa.Volume(np.zeros((24, 22, 26)), spacing=1.0, origin=c - [11.5, 10.6, 12.3])
    sdv = sa.signed_distance_volume(mesh, like=grid)
    assert sdv.data.dtype == np.float64
    np.testing.assert_array_equal(sdv.affine, grid.affine)
    pts = grid.voxel_centres()
    exact = np.linalg.norm(pts - c, axis=1) - r
    sag = _sagitta(mesh, c, r)
    assert 0 < sag < 0.02
    # the polyhedron lies between the spheres of radii r − sagitta and r
    err = sdv.data.ravel() - exact
    assert err.min() >= -1e-12 and err.max() <= sag + 1e-12
    np.testing.assert_allclose(sdv.data.ravel(), mesh.signed_distance(pts), atol=0)
    np.testing.assert_array_equal(sdv.data.ravel() < 0, sa.voxelize(mesh, like=grid).data.ravel())
    # shape= form gives the same
    sdv2 = sa.signed_distance_volume(mesh, shape=grid.shape, spacing=1.0, origin=grid.origin)
    np.testing.assert_array_equal(sdv2.data, sdv.data)


# ---------------------------------------------------------------- round trip on the real CT labels
@pytest.mark.parametrize("name", ["vertebrae_L1", "vertebrae_T12"])
def test_label_mesh_voxelize_round_trip(name, mask, label_meshes):
    lab, mesh = label_meshes[name]
    assert lab.sum() > 20000
    assert mesh.is_watertight and mesh.is_winding_consistent
    voxel_volume = float(np.prod(mask.spacing))
    # outward orientation on this left-handed grid, enclosing about the label's volume
    assert mesh.volume == pytest.approx(lab.sum() * voxel_volume, rel=0.02)
    # in world (RAS+) coordinates: inside the CT's field of view
    corners = mask.index_to_world(np.array([[0, 0, 0], [511, 511, 132]]))
    assert (mesh.bounds[0] >= corners.min(axis=0)).all()
    assert (mesh.bounds[1] <= corners.max(axis=0)).all()
    vox = sa.voxelize(mesh, like=mask)
    np.testing.assert_array_equal(vox.affine, mask.affine)
    dice = 2 * (vox.data & lab).sum() / (vox.data.sum() + lab.sum())
    assert dice >= 0.97


def test_mesh_from_volume_sphere_left_handed():
    """The 0-isosurface of a field that is positive inside a ball, on a left-handed
    anisotropic grid: a closed, outward sphere."""
    r, c = 6.0, np.array([0.2, -0.3, 0.1])
    d = np.diag([-1.0, 1.0, 1.0])
    grid = sa.Volume(
        np.zeros((20, 21, 22)), spacing=(0.8, 0.75, 0.7), direction=d, origin=c + [8, -7.5, -7.35]
    )
    inside_positive = (r - np.linalg.norm(grid.voxel_centres() - c, axis=1)).reshape(grid.shape)
    mesh = sa.mesh_from_volume(grid.with_data(inside_positive), 0.0)
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.02)
    rad = np.linalg.norm(mesh.vertices - c, axis=1)
    assert np.abs(rad - r).max() < 0.03
    # the normals point outwards
    radial = (mesh.vertices - c) / rad[:, None]
    assert np.einsum("ij,ij->i", mesh.vertex_normals, radial).min() > 0.9


def test_mesh_from_signed_distance_volume_round_trip():
    """The 0-level isosurface of the package's own ``signed_distance_volume`` (negative inside)
    is the sphere, not the grid's bounding box minus a ball: ``mesh_from_volume`` finds which
    side of the level is the object."""
    r = 6.0
    sphere = _sphere(r, np.zeros(3))
    sdv = sa.signed_distance_volume(sphere, shape=(20, 20, 20), spacing=0.8, origin=(-7.6,) * 3)
    back = sa.mesh_from_volume(sdv, 0.0)
    rad = np.linalg.norm(back.vertices, axis=1)
    assert back.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.02), (
        f"volume {back.volume:.1f}, vertex radii {rad.min():.2f}..{rad.max():.2f}"
    )
    assert np.abs(rad - r).max() < 0.05


# ---------------------------------------------------------------- sample_inside on the real CT
def test_sample_inside_ct(ct, label_meshes):
    lab, mesh = label_meshes["vertebrae_L1"]
    s = sa.sample_inside(ct, mesh)
    occ = sa.voxelize(mesh, like=ct).data
    np.testing.assert_array_equal(s.indices, np.argwhere(occ))
    np.testing.assert_array_equal(s.values, np.asarray(ct.data)[occ])
    np.testing.assert_array_equal(s.values, np.asarray(ct.data)[tuple(s.indices.T)])
    assert s.mean == pytest.approx(float(np.mean(s.values)), rel=1e-12)
    assert s.std == pytest.approx(float(np.std(s.values)), rel=1e-12)
    # the label's own voxels: the same set (the round trip is exact on this label) and mean
    ref = np.asarray(ct.data)[lab]
    assert abs(len(s.values) - len(ref)) <= 0.03 * len(ref)
    assert s.mean == pytest.approx(ref.mean(), rel=0.02)
    np.testing.assert_array_equal(np.sort(s.values[lab[occ]]), np.sort(ref[occ[lab]]))
    # bone: a trabecular/cortical mean well above soft tissue
    assert s.mean > 150
    counts, edges = s.histogram
    assert counts.sum() == len(s.values) and len(counts) == 64
    assert edges[0] == s.values.min() and edges[-1] == s.values.max()
    np.testing.assert_array_equal(counts, np.histogram(s.values.astype(float), bins=64)[0])


def test_sample_inside_empty_and_synthetic():
    data = np.arange(10 * 11 * 12, dtype=np.float64).reshape(10, 11, 12)
    vol = sa.Volume(data, spacing=1.0, origin=(-5.0, -5.0, -5.0))
    box = trimesh.creation.box(extents=(3.0, 3.0, 3.0))  # centres at -1, 0, 1 per axis
    s = sa.sample_inside(vol, box)
    assert len(s.values) == 27
    idx = np.stack(np.meshgrid(*[np.arange(4, 7)] * 3, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_array_equal(s.indices, idx)
    np.testing.assert_array_equal(s.values, data[4:7, 4:7, 4:7].ravel())
    assert s.mean == pytest.approx(data[4:7, 4:7, 4:7].mean())
    far = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    far.apply_translation([100.0, 0, 0])
    e = sa.sample_inside(vol, far)
    assert len(e.values) == 0 and e.indices.shape == (0, 3) and np.isnan(e.mean)


# ---------------------------------------------------------------- profiles
def test_sample_profiles_signed_distance_sphere():
    r = 10.0
    c = np.array([0.37, -0.41, 0.23])
    mesh = _sphere(r, c)
    grid = sa.Volume(np.zeros((33, 33, 33)), spacing=1.0, origin=c - 16.0)
    sdf = (np.linalg.norm(grid.voxel_centres() - c, axis=1) - r).reshape(grid.shape)
    vol = grid.with_data(sdf)
    length, n = 6.0, 13
    prof, off = sa.sample_profiles(vol, mesh, length, n)
    assert prof.shape == (len(mesh.vertices), n) and off.shape == (n,)
    np.testing.assert_allclose(off, np.linspace(-3.0, 3.0, 13), atol=1e-15)
    np.testing.assert_allclose(off, -off[::-1], atol=1e-15)
    # along the outward normal the signed distance grows like the offset (inside first)
    assert np.abs(prof - off).max() < 0.05
    assert np.median(np.abs(prof - off)) < 0.025
    assert (np.diff(prof, axis=1) > 0).all()
    # exactly the trilinear samples at vertex + offset · normal
    pts = mesh.vertices[:, None, :] + off[None, :, None] * mesh.vertex_normals[:, None, :]
    np.testing.assert_allclose(prof, vol.sample(pts.reshape(-1, 3)).reshape(prof.shape), atol=1e-12)
    # nearest neighbour, and fill where profiles leave the grid
    p0, _ = sa.sample_profiles(vol, mesh, length, n, order=0)
    np.testing.assert_allclose(p0, vol.sample(pts.reshape(-1, 3), order=0).reshape(prof.shape))
    long, off_long = sa.sample_profiles(vol, mesh, 20.0, 5, fill=-99.0)
    np.testing.assert_allclose(off_long, [-10, -5, 0, 5, 10])
    assert (long[:, -1] == -99.0).any() and (long[:, 2] != -99.0).all()


# ---------------------------------------------------------------- Volume (bad input)
ICO = trimesh.creation.icosphere(1)
V = np.asarray(ICO.vertices)
F = np.asarray(ICO.faces)
MESH = sa.Mesh(V, F)
VOL = sa.Volume(np.arange(120.0).reshape(4, 5, 6))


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
