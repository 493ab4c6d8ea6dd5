"""``mesh_drr``: the DRR of a solid bounded by a mesh, against two independent oracles on a real
VerSe vertebra (trimesh's ray casting, every crossing along each ray; our volume DRR of the
mesh voxelized), and its errors."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from conftest import require

import shapeatlas as sa


@pytest.fixture(scope="module")
def vertebra(data_dir):
    path = require(data_dir / "verse-l1-vertebrae" / "raw" / "sub-verse010_segment_20.ply")
    m = trimesh.load(path, process=False)
    view = sa.View.from_c_arm(1000, 700, 0.5, (256, 256), 20, 10, isocenter=m.vertices.mean(0))
    return m, view


def test_path_lengths_equal_the_crossings_of_trimesh_rays(vertebra):
    m, view = vertebra
    image = sa.mesh_drr(m, view)
    assert image.shape == (256, 256) and image.dtype == np.float32
    rng = np.random.default_rng(0)
    rows, cols = np.divmod(rng.choice(256 * 256, 4000, replace=False), 256)
    origins, directions = view.rays(np.column_stack([cols, rows]).astype(np.float64))
    loc, ray, tri = m.ray.intersects_location(origins, directions, multiple_hits=True)
    t = np.einsum("ij,ij->i", loc - origins[ray], directions[ray])
    # leaving the solid where the face turns away from the source
    side = np.sign(np.einsum("ij,ij->i", m.face_normals[tri], directions[ray]))
    chord = np.zeros(len(rows))
    np.add.at(chord, ray, side * t)
    hit = chord > 0
    assert hit.sum() > 500, f"only {hit.sum()} of the rays cross the vertebra"
    # trimesh can miss one of two faces met ~1e-5 mm apart (an odd count: VerSe 026 has one
    # such pixel in 256²); those rays are left out
    crossings = np.bincount(ray, minlength=len(rows))
    even = crossings % 2 == 0
    assert (~even).sum() <= 4
    got = image[rows, cols].astype(np.float64)
    np.testing.assert_allclose(got[even], chord[even], rtol=1e-6, atol=1e-4)
    # several sheets: rays that cross the surface more than twice (the arch, the processes)
    assert (crossings >= 4).sum() > 50


def test_the_volume_drr_of_the_voxelized_mesh_agrees(vertebra):
    m, view = vertebra
    lo, hi = m.bounds
    spacing = 0.4
    shape = tuple(int(s) for s in np.ceil((hi - lo + 4.0) / spacing))
    volume = sa.voxelize(m, shape=shape, spacing=(spacing,) * 3, origin=lo - 2.0)
    ref = sa.drr(volume, view, attenuation=None)
    mu = 0.03
    image = sa.mesh_drr(m, view, mu=mu) / mu
    either = (image > 0) | (ref > 0)
    # the voxels' staircase: a fraction of a voxel per crossing on average
    assert np.abs(image - ref)[either].mean() < spacing
    assert abs(image.sum() / ref.sum() - 1.0) < 0.005
    # the masks agree but along the outline
    assert ((image > 0) != (ref > 0)).sum() < 0.03 * either.sum()


def test_flipping_changes_nothing_and_disjoint_solids_add(vertebra):
    m, view = vertebra
    a = sa.mesh_drr(m, view)
    flipped = trimesh.Trimesh(m.vertices, m.faces[:, ::-1], process=False)
    np.testing.assert_allclose(sa.mesh_drr(flipped, view), a, atol=1e-4)
    # a copy 90 mm nearer the source along the central ray: disjoint in space, overlapping
    # (and larger) in the image
    towards = view.source - m.vertices.mean(0)
    copy = trimesh.Trimesh(m.vertices + 90.0 * towards / np.linalg.norm(towards), m.faces)
    b = sa.mesh_drr(copy, view)
    both = sa.mesh_drr(trimesh.util.concatenate([m, copy]), view)
    assert ((a > 0) & (b > 0)).sum() > 5000
    np.testing.assert_allclose(both, a + b, atol=1e-4)


def test_bad_input_is_refused(vertebra):
    m, view = vertebra
    open_mesh = trimesh.Trimesh(m.vertices, m.faces[1:], process=False)
    with pytest.raises(ValueError, match="mesh.*closed"):
        sa.mesh_drr(open_mesh, view)
    behind = trimesh.Trimesh(m.vertices - m.vertices.mean(0) + view.source, m.faces, process=False)
    with pytest.raises(ValueError, match="behind the source"):
        sa.mesh_drr(behind, view)
    for mu in (float("nan"), -1.0, float("inf")):
        with pytest.raises(ValueError, match="mu"):
            sa.mesh_drr(m, view, mu=mu)
    with pytest.raises(ValueError, match="mu.*float32"):
        sa.mesh_drr(m, view, mu=1e300)
    # a second, disjoint copy oriented inwards (90 mm nearer the source): no solid's cavity
    towards = view.source - m.vertices.mean(0)
    shift = 90.0 * towards / np.linalg.norm(towards)
    away = trimesh.Trimesh(m.vertices + shift, m.faces[:, ::-1], process=False)
    with pytest.raises(ValueError, match="negative path length"):
        sa.mesh_drr(trimesh.util.concatenate([m, away]), view)
    with pytest.raises(TypeError, match="mu"):
        sa.mesh_drr(m, view, mu="1")
    with pytest.raises(TypeError, match="view"):
        sa.mesh_drr(m, view.matrix)
