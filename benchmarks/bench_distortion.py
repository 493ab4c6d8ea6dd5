"""C-arm distortion (issue 14 §3): leave-one-pose-out recovery of the whole distortion field
from a few beads through the statistical model of 120 poses (one every 3° along the propeller
axis, the seed's protocol), all 120 folds; and the cost of calibrating from a phantom image and
of undistorting an image.

Data: ``synth.CarmDistortion`` (pincushion + angle-dependent S-distortion + sag; 2.1 mm mean,
4.9 mm max displacement over 512² pixels of 0.5 mm), degree-5 Bernstein fields fitted to a
16 × 16 bead grid; the left-out pose's beads with 0.05 px noise.

Run: ``python benchmarks/bench_distortion.py``.
"""

from __future__ import annotations

import time

import numpy as np
from _common import best_of, machine

from shapeatlas import synth
from shapeatlas.distortion import Distortion, DistortionModel

SHAPE = (512, 512)
PIXEL_MM = 0.5


def main() -> None:
    print(machine())
    grid = synth.bead_grid(SHAPE, 16)
    truths = [synth.CarmDistortion(a) for a in np.arange(0, 360, 3.0)]
    fits = [Distortion.fit(grid, t.forward(grid), SHAPE, degree=5) for t in truths]
    model = DistortionModel.build(fits)
    k = len(model.variances)
    print(f"modes kept: {k}; cumulative variance {np.round(model.explained, 4).tolist()}")
    v, u = np.mgrid[0:512:8, 0:512:8]
    test = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    rng = np.random.default_rng(0)
    for n_beads in (4, 6, 10):
        errs = []
        for i in range(len(fits)):
            loo = DistortionModel.build([f for j, f in enumerate(fits) if j != i], n_modes=k)
            b = rng.choice(len(grid), n_beads, replace=False)
            noisy = truths[i].forward(grid[b]) + rng.normal(scale=0.05, size=(n_beads, 2))
            rec = loo.recover(grid[b], noisy, noise=0.05)
            e = np.linalg.norm(rec.distort_points(test) - truths[i].forward(test), axis=1)
            errs.append(PIXEL_MM * e.mean())
        errs = np.array(errs)
        print(
            f"{n_beads:2d} beads, 120 folds: mean error {errs.mean():.4f} mm, 95th pct "
            f"{np.percentile(errs, 95):.4f}, max {errs.max():.4f} mm (seed: < 0.1 mm)"
        )
    image = synth.bead_phantom_image(truths[10].forward(grid), SHAPE, seed=1)
    t_cal, d = best_of(lambda: Distortion.calibrate(image, grid, degree=5), repeat=3)
    t_und, _ = best_of(lambda: d.undistort(image), repeat=5)
    t0 = time.perf_counter()
    DistortionModel.build(fits)
    t_build = time.perf_counter() - t0
    print(
        f"calibrate (detect 256 beads + match + fit) {1000 * t_cal:.1f} ms; undistort 512² "
        f"{1000 * t_und:.1f} ms; model of 120 poses {1000 * t_build:.1f} ms"
    )


if __name__ == "__main__":
    main()
