"""Rigid intensity-based 2D/3D registration (issue 11 §4): the chest CT of
``lidc-chest-ct-diffdrr`` (512 × 512 × 133, as ``Volume.from_nifti`` returns it: Fortran-ordered
float64) registered to two of its own DRRs (AP and
lateral, 256², C-arm 1020/850 mm) from 20 random starts 20 mm / 10° off; target registration
error over a 4 × 4 × 4 grid of points in the CT's central 60 %.

DiffDRR is not installed here (torch); the issue records its time on this machine: a median
118.6 s to < 1 mm from a 10° / 20 mm start with one 128² view.

Run: ``python benchmarks/bench_register_volume.py [--levels 8 4 2]``.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from _common import machine

import shapeatlas as sa
from shapeatlas.intensity import register_volume
from shapeatlas.procrustes import rotation_from_vector as _rotation

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", type=int, nargs="+", default=[8, 4])
    ap.add_argument("--starts", type=int, default=20)
    args = ap.parse_args()
    print(machine())
    # the CT exactly as a user loads it (nibabel's Fortran-ordered float64)
    ct = sa.Volume.from_nifti(os.path.join(DATA, "lidc-chest-ct-diffdrr", "cxr.nii.gz"))
    centre = ct.index_to_world((np.array(ct.shape, dtype=float)[None] - 1) / 2)[0]
    views = [
        sa.View.from_c_arm(1020, 850, 2.0, (256, 256), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]
    images = [sa.drr(ct, v) for v in views]
    lo = ct.index_to_world(np.zeros((1, 3)))[0]
    hi = ct.index_to_world((np.array(ct.shape) - 1.0)[None])[0]
    axes = [
        np.linspace(a + 0.2 * (b - a), b - 0.2 * (b - a), 4) for a, b in zip(lo, hi, strict=True)
    ]
    g = np.stack(np.meshgrid(*axes), -1).reshape(-1, 3)
    rows = []
    for seed in range(args.starts):
        rng = np.random.default_rng(100 + seed)
        d, ax = rng.normal(size=3), rng.normal(size=3)
        r = _rotation(np.deg2rad(10.0) * ax / np.linalg.norm(ax))
        init = np.eye(4)
        init[:3, :3], init[:3, 3] = r, centre - r @ centre + 20.0 * d / np.linalg.norm(d)
        res = register_volume(ct, images, views, init=init, levels=tuple(args.levels))
        tre = float(np.linalg.norm(res.transform.apply(g) - g, axis=1).mean())
        rows.append((tre, res.seconds, res.evaluations))
        print(
            f"start {seed:2d}: TRE {tre:.3f} mm, {res.seconds:.1f} s, {res.evaluations} DRR pairs"
        )
    r = np.array(rows)
    ok = (r[:, 0] < 1.0).mean()
    print(
        f"levels {args.levels}: TRE < 1 mm in {100 * ok:.0f} % of {len(r)} starts (target >= 95 %); "
        f"median TRE {np.median(r[:, 0]):.3f} mm, max {r[:, 0].max():.3f}; median time "
        f"{np.median(r[:, 1]):.1f} s (target < 5 s; DiffDRR, one 128² view: 118.6 s)"
    )


if __name__ == "__main__":
    main()
