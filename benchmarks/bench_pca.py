"""PCA of 200 shapes x 30,000 vertices: shapeatlas vs numpy.linalg.svd and sklearn PCA.

Issue 2's anchor: numpy.linalg.svd(X - mean, full_matrices=False) (target >= 10x faster). The
models are compared (variances, and basis vectors up to sign).
"""

from __future__ import annotations

import numpy as np
from _common import best_of, machine, report

import shapeatlas as sa


def population(n: int, v: int, seed: int) -> np.ndarray:
    """n shapes of v points: a mean surface plus 12 smooth modes and small noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, v)
    mean = np.stack([np.cos(6 * t) * 40, np.sin(6 * t) * 40, 100 * t], axis=1)
    modes = np.stack(
        [np.stack([np.sin((k + 1) * np.pi * t + d) for d in range(3)], axis=1) for k in range(12)]
    )
    coef = rng.standard_normal((n, 12)) * (10.0 / (1 + np.arange(12)))
    return mean + np.einsum("nk,kvd->nvd", coef, modes) + 0.05 * rng.standard_normal((n, v, 3))


def main() -> None:
    print(machine())
    shapes = population(200, 30_000, 0)
    x = shapes.reshape(200, -1)
    ours, model = best_of(lambda: sa.ShapeModel.build(shapes), 3)

    def numpy_pca():
        xc = x - x.mean(axis=0)
        return np.linalg.svd(xc, full_matrices=False)

    theirs, (_, s, vt) = best_of(numpy_pca, 1)
    report("PCA, 200 shapes x 30,000 vertices", ours, theirs, "numpy.linalg.svd", ">= 10x")

    def numpy_gram():
        # the seed's formula, the way a numpy user writes it: X Xᵀ, eigh, U = Xᵀ W Σ⁻¹
        xc = x - x.mean(axis=0)
        w, v = np.linalg.eigh(xc @ xc.T)
        keep = w > w[-1] * 1e-12
        w, v = w[keep][::-1], v[:, keep][:, ::-1]
        return xc.T @ (v / np.sqrt(w)), w / (len(x) - 1)

    t_gram, (_, var_gram) = best_of(numpy_gram, 3)
    report(
        "PCA, 200 shapes x 30,000 vertices", ours, t_gram, "numpy Gram trick (X Xᵀ + eigh)", ">= 3x"
    )
    t_basis, _ = best_of(lambda: model.basis, 1)  # first access copies the basis out of Rust
    print(f"  + first access of model.basis (copy to numpy): {t_basis * 1e3:.1f} ms")
    var = s**2 / (200 - 1)
    k = model.n_modes
    print(
        f"  modes {k}; max relative variance difference "
        f"{np.abs(model.variance - var[:k]).max() / var[0]:.1e}; "
        f"min |cos| of first 12 modes {np.abs(np.einsum('ij,ji->i', vt[:12], model.basis[:, :12])).min():.12f}"
    )
    try:
        from sklearn.decomposition import PCA
    except ImportError:
        return
    t_sk, _ = best_of(lambda: PCA().fit(x), 1)
    report("PCA, 200 shapes x 30,000 vertices", ours, t_sk, "sklearn PCA", ">= 10x")


if __name__ == "__main__":
    main()
