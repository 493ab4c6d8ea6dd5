"""Intensity-based 2D/3D registration (issue 11 §4): the chest CT of `lidc-chest-ct-diffdrr`
registered to two of its own DRRs (AP and lateral, 256²) from 20 mm / 10° off, by CMA-ES then
Powell over a multi-resolution pyramid; the target registration error over a grid of points in
the CT. Two starts here; `benchmarks/bench_register_volume.py` runs the issue's 20."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas.intensity import register_volume
from shapeatlas.procrustes import rotation_from_vector as _rotation


@pytest.fixture(scope="module")
def chest(data_dir):
    ct = sa.Volume.from_nifti(require(data_dir / "lidc-chest-ct-diffdrr" / "cxr.nii.gz"))
    return ct.with_data(np.asfortranarray(ct.data, dtype=np.float32))


@pytest.fixture(scope="module")
def pair(chest):
    centre = chest.index_to_world((np.array(chest.shape, dtype=float)[None] - 1) / 2)[0]
    views = [
        sa.View.from_c_arm(1020, 850, 2.0, (256, 256), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]
    return centre, views, [sa.drr(chest, v) for v in views]


def _targets(ct):
    lo = ct.index_to_world(np.zeros((1, 3)))[0]
    hi = ct.index_to_world((np.array(ct.shape) - 1.0)[None])[0]
    axes = [
        np.linspace(a + 0.2 * (b - a), b - 0.2 * (b - a), 4) for a, b in zip(lo, hi, strict=True)
    ]
    return np.stack(np.meshgrid(*axes), -1).reshape(-1, 3)


def _start(centre, seed, mm=20.0, deg=10.0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    ax = rng.normal(size=3)
    r = _rotation(np.deg2rad(deg) * ax / np.linalg.norm(ax))
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = centre - r @ centre + mm * d / np.linalg.norm(d)
    return m


@pytest.mark.parametrize("seed", [0, 1])
def test_registers_the_chest_ct_to_its_drrs(chest, pair, seed):
    centre, views, images = pair
    init = _start(centre, seed)
    g = _targets(chest)
    before = np.linalg.norm(g @ init[:3, :3].T + init[:3, 3] - g, axis=1).mean()
    res = register_volume(chest, images, views, init=init)
    tre = np.linalg.norm(res.transform.apply(g) - g, axis=1).mean()
    print(
        f"start {before:.1f} mm -> TRE {tre:.3f} mm in {res.seconds:.1f} s ({res.evaluations} DRR pairs)"
    )
    assert before > 20.0
    assert tre < 1.0
    assert res.similarity > 0.99
    assert [h["optimizer"] for h in res.history] == ["cma-es", "powell"]
    assert np.allclose(res.transform.rotation.T @ res.transform.rotation, np.eye(3))
    assert res.transform.scale == 1.0


def test_bad_input_names_the_argument(chest, pair):
    _, views, images = pair
    with pytest.raises(ValueError, match="one image per view"):
        register_volume(chest, images[:1], views)
    with pytest.raises(ValueError, match="images\\[1\\]"):
        register_volume(chest, [images[0], images[1][:100]], views)
    bad = images[0].copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="images\\[0\\]"):
        register_volume(chest, [bad, images[1]], views)
    with pytest.raises(ValueError, match="similarity"):
        register_volume(chest, images, views, similarity="mi")
    with pytest.raises(ValueError, match="init"):
        register_volume(chest, images, views, init=np.eye(3))
    with pytest.raises(TypeError, match="volume"):
        register_volume(images[0], images, views)


def test_mirrored_views_register_as_their_standard_twins():
    """Views whose P gives pixels as (row, column) (mirrored, as a DLT calibration may give
    them) and the transposed images: the same registration as the standard views. The
    downsampled levels used to rebuild each view as a standard one, so every pose rendered
    nothing and the result drifted ~60 mm."""
    femur = sa.synth.femur_population(2, seed=1).meshes[0]
    ct = sa.synth.ct_phantom(femur, spacing=1.5, margin=10.0)
    c = femur.vertices.mean(axis=0)
    views = [sa.View.from_c_arm(1000, 700, 1.0, (128, 128), a, isocenter=c) for a in (0.0, 90.0)]
    images = [sa.drr(ct, v) for v in views]
    mirrored = [sa.View(v.matrix[[1, 0, 2]], v.height, v.width, front=c) for v in views]
    assert all(w.mirrored for w in mirrored)
    start = sa.SimilarityTransform(np.eye(3), 1.0, [3.0, -2.0, 1.0])
    a = register_volume(ct, images, views, init=start)
    b = register_volume(ct, [im.T for im in images], mirrored, init=start)
    for reg in (a, b):
        moved = reg.transform.apply(femur.vertices) - femur.vertices
        assert np.linalg.norm(moved, axis=1).max() < 2.0
    np.testing.assert_allclose(b.transform.matrix, a.transform.matrix, atol=1e-6)
