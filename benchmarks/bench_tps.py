"""TPS in 3D: shapeatlas vs scipy.interpolate.RBFInterpolator, side by side in one process.

Workloads (issue 2): fit 2,000 centres and evaluate at 200,000 points (target >= 10x faster
evaluation); fit 5,000 centres (target: no slower than scipy). Issue 9: the same with both
libraries' default kernel and arguments (thin_plate_spline, r² log r), target >= 10x. The same inputs are checked for
agreement (max relative difference printed).
"""

from __future__ import annotations

import numpy as np
from _common import best_of, machine, report
from scipy.interpolate import RBFInterpolator

import shapeatlas as sa


def landmarks(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    src = rng.uniform(-50, 50, (n, 3))
    dst = src + 3.0 * np.sin(src[:, [1, 2, 0]] / 15.0)
    return src, dst


def main() -> None:
    print(machine())
    src, dst = landmarks(2000, 0)
    x = np.random.default_rng(1).uniform(-55, 55, (200_000, 3))
    ours_fit, warp = best_of(lambda: sa.ThinPlateSpline(src, dst), 3)
    theirs_fit, interp = best_of(lambda: RBFInterpolator(src, dst, kernel="linear", degree=1), 3)
    report("TPS fit, 2,000 centres", ours_fit, theirs_fit, "scipy", "no slower")
    ours_eval, y = best_of(lambda: warp(x), 3)
    theirs_eval, y_ref = best_of(lambda: interp(x), 1)
    report(
        "TPS evaluate, 2,000 centres x 200,000 points", ours_eval, theirs_eval, "scipy", ">= 10x"
    )
    print(f"  max relative difference {np.abs(y - y_ref).max() / np.abs(y_ref).max():.2e}")

    # the default kernel of both libraries, with default arguments: thin_plate_spline
    # (r² log r), degree 1
    ours_dfit, dwarp = best_of(lambda: sa.RbfWarp(src, dst), 2)
    theirs_dfit, dinterp = best_of(lambda: RBFInterpolator(src, dst), 2)
    report("RbfWarp() default kernel fit, 2,000 centres", ours_dfit, theirs_dfit, "scipy", "-")
    ours_deval, yd = best_of(lambda: dwarp(x), 3)
    theirs_deval, yd_ref = best_of(lambda: dinterp(x), 1)
    report(
        "RbfWarp() default kernel (thin_plate_spline) evaluate, 2,000 centres x 200,000 points",
        ours_deval,
        theirs_deval,
        "scipy RBFInterpolator() default",
        ">= 10x",
    )
    print(f"  max relative difference {np.abs(yd - yd_ref).max() / np.abs(yd_ref).max():.2e}")

    src5, dst5 = landmarks(5000, 2)
    ours5, w5 = best_of(lambda: sa.ThinPlateSpline(src5, dst5), 2)
    theirs5, i5 = best_of(lambda: RBFInterpolator(src5, dst5, kernel="linear", degree=1), 2)
    report("TPS fit, 5,000 centres", ours5, theirs5, "scipy", "no slower")
    xs = x[:5000]
    print(f"  max relative difference {np.abs(w5(xs) - i5(xs)).max() / np.abs(i5(xs)).max():.2e}")


if __name__ == "__main__":
    main()
