"""DRR of the chest CT: shapeatlas vs DiffDRR (PyTorch, CPU), same geometry, same values.

Issue 4's workload: a 512×512 DRR of the 512×512×133 chest CT (`../shared/data/
lidc-chest-ct-diffdrr/cxr.nii.gz`) with DiffDRR's Siddon renderer on the CPU (target: >= 20x
faster), and the agreement of the images (Pearson correlation, target >= 0.99).

DiffDRR needs torch, too heavy for CI: this comparison lives here (the tests check the DRR
against analytic path lengths and an independent numpy line integral). Run it where
`diffdrr` is installed (`pip install diffdrr==0.6.1`). Both renderers integrate DiffDRR's own
density volume (its HU → density conversion), on DiffDRR's geometry: its detector's rays
give the projection matrix of an equivalent shapeatlas View (a DLT fit to points along the
rays, exact for a pinhole).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from _common import machine, report

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)


def dlt(world: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """The 3×4 projection matrix that maps `world (n, 3)` onto `pixels (n, 2)` (least squares)."""
    n = len(world)
    a = np.zeros((2 * n, 12))
    xh = np.hstack([world, np.ones((n, 1))])
    a[0::2, 0:4] = xh
    a[0::2, 8:12] = -pixels[:, :1] * xh
    a[1::2, 4:8] = xh
    a[1::2, 8:12] = -pixels[:, 1:2] * xh
    _, _, vt = np.linalg.svd(a, full_matrices=False)
    return vt[-1].reshape(3, 4)


def main() -> None:
    try:
        import torch
        from diffdrr.data import read
        from diffdrr.drr import DRR
        from diffdrr.pose import convert
    except ImportError:
        print("diffdrr (and torch) are not installed: nothing to compare (pip install diffdrr)")
        sys.exit(0)
    print(machine(), f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    subject = read(os.path.join(DATA, "lidc-chest-ct-diffdrr", "cxr.nii.gz"))
    height = 512
    drr = DRR(subject, sdd=1020.0, height=height, delx=2.0)
    pose = convert(
        torch.tensor([[0.0, 0.0, 0.0]]),
        torch.tensor([[0.0, 850.0, 0.0]]),
        parameterization="euler_angles",
        convention="ZXY",
    )
    with torch.no_grad():
        source, target = drr.detector(pose, None)
        t = time.perf_counter()
        theirs_img = drr(pose)[0, 0].numpy()
        theirs = time.perf_counter() - t
    tgt = target[0].numpy().astype(np.float64)
    jj, ii = np.meshgrid(np.arange(height), np.arange(height))
    pixels = np.stack([jj.ravel(), ii.ravel()], axis=1).astype(np.float64)
    # the targets are coplanar (the detector): add points halfway along each ray so that the
    # fit determines the whole matrix, the source included
    mid = 0.5 * (tgt + source[0, 0].numpy().astype(np.float64))
    view = sa.View(dlt(np.vstack([tgt, mid]), np.vstack([pixels, pixels])), height, height)
    err = max(np.abs(view.project(tgt) - pixels).max(), np.abs(view.project(mid) - pixels).max())
    density = subject.density.data.squeeze().numpy().astype(np.float64)
    volume = sa.Volume.from_affine(density, np.asarray(subject.volume.affine, dtype=np.float64))
    sa.drr(volume, sa.View(view.matrix, 8, 8), attenuation=None)  # warm-up
    t = time.perf_counter()
    ours_img = sa.drr(volume, view, attenuation=None)
    ours = time.perf_counter() - t
    report(
        "DRR 512x512 of the 512x512x133 chest CT (Siddon)", ours, theirs, "DiffDRR (CPU)", ">= 20x"
    )
    r = np.corrcoef(ours_img.ravel(), theirs_img.ravel())[0, 1]
    rel = np.abs(ours_img - theirs_img).mean() / np.abs(theirs_img).mean()
    print(
        f"  Pearson r = {r:.5f} (target >= 0.99); mean |difference| / mean = {rel:.2e}; DLT fit error {err:.1e} px"
    )


if __name__ == "__main__":
    main()
