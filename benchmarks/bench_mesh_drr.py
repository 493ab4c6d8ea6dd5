"""The DRR of a bone surface without a volume (``mesh_drr``), against the two ways a user has
without it, on the 10 real VerSe L1 vertebrae (marching-cubes surfaces, 18–48k faces), AP
views at 256² centred on each, default arguments:

- the exact answer by ray casting: trimesh's ``ray.intersects_location`` with every crossing
  of each pixel's ray, the signed distances summed (as in ``tests/test_mesh_drr.py``);
- the voxel route: ``voxelize`` at 0.5 mm then ``drr`` (what ``reconstruct_from_xrays(
  method="intensity")`` does with an instance, through ``synth.ct_phantom``).

Both are timed per image, as a fitting loop needs one for every new shape. The agreement with
the ray casting is printed (max absolute difference, mm). 2 cores.

    python benchmarks/bench_mesh_drr.py
"""

from __future__ import annotations

import os
from functools import partial

import numpy as np
import trimesh
from _common import best_of, machine, report

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def ray_cast(m: trimesh.Trimesh, view: sa.View) -> np.ndarray:
    """Every pixel's path length inside ``m`` by trimesh's ray casting (all crossings); NaN
    where trimesh finds an odd number of crossings (it can miss one of two faces met 1e-5 mm
    apart, as on VerSe 026, where our ``Mesh.ray_cast_all`` finds both)."""
    h, w = view.shape
    rows, cols = np.divmod(np.arange(h * w), w)
    origins, directions = view.rays(np.column_stack([cols, rows]).astype(np.float64))
    loc, ray, tri = m.ray.intersects_location(origins, directions, multiple_hits=True)
    t = np.einsum("ij,ij->i", loc - origins[ray], directions[ray])
    side = np.sign(np.einsum("ij,ij->i", m.face_normals[tri], directions[ray]))
    out = np.zeros(h * w)
    np.add.at(out, ray, side * t)
    out[np.bincount(ray, minlength=h * w) % 2 == 1] = np.nan
    return out.reshape(h, w)


def voxel_drr(m: sa.Mesh, view: sa.View, spacing: float = 0.5) -> np.ndarray:
    lo, hi = m.bounds
    shape = tuple(int(s) for s in np.ceil((hi - lo + 4.0) / spacing))
    volume = sa.voxelize(m, shape=shape, spacing=(spacing,) * 3, origin=lo - 2.0)
    return sa.drr(volume, view, attenuation=None)


def main() -> None:
    print(machine())
    ours_t, rays_t, vox_t = [], [], []
    for s in SUBJECTS:
        path = os.path.join(DATA, "verse-l1-vertebrae", "raw", f"sub-verse{s}_segment_20.ply")
        tm = trimesh.load(path, process=False)
        view = sa.View.from_c_arm(1000, 700, 0.5, (256, 256), isocenter=tm.vertices.mean(axis=0))
        mesh = sa.Mesh.from_trimesh(tm)
        sa.mesh_drr(mesh, view)
        ours, image = best_of(partial(sa.mesh_drr, mesh, view), 20)
        rays, exact = best_of(partial(ray_cast, tm, view), 1)
        vox, voxels = best_of(partial(voxel_drr, mesh, view), 3)
        ours_t.append(ours)
        rays_t.append(rays)
        vox_t.append(vox)
        print(
            f"  VerSe {s}: {len(tm.faces):,} faces; ours {ours * 1e3:.2f} ms, trimesh rays "
            f"{rays * 1e3:.0f} ms ({rays / ours:.0f}x), voxelize + drr {vox * 1e3:.1f} ms "
            f"({vox / ours:.1f}x); max |ours - rays| {np.nanmax(np.abs(image - exact)):.1e} mm "
            f"({np.isnan(exact).sum()} rays with an odd count left out), mean |voxels - rays| "
            f"{np.abs(voxels - exact)[exact > 0].mean():.2f} mm"
        )
    report(
        "mesh_drr, 10 VerSe vertebrae at 256² (total)",
        sum(ours_t),
        sum(rays_t),
        "trimesh ray casting",
        "exact answer",
    )
    report(
        "mesh_drr, 10 VerSe vertebrae at 256² (total)",
        sum(ours_t),
        sum(vox_t),
        "voxelize (0.5 mm) + drr",
        "per new shape",
    )


if __name__ == "__main__":
    main()
