"""Global searches for :func:`shapeatlas.fit` (issue 10 §2): Levenberg–Marquardt, Powell,
Nelder–Mead (scipy) and CMA-ES (the ``cma`` package) over the pose and the first mode weights,
for starts far from the answer, where the closed-form alternation (``optimizer="icp"``) falls
into the nearest local minimum. The search's pose and weights then start the alternation.

The objective is the fit's: mean squared distances between the model instance and the target
(target → model; model → target too for a surface target with ``symmetric``), plus the
Mahalanobis prior ``σ² |β|² / n``. Distances are to the nearest target point of a vertex and
to the nearest model vertex of a target point (k-d trees), on samples of 1,000 target points
and model vertices: the search needs the objective's shape, the alternation the precise
surface distances.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize
from scipy.spatial import cKDTree

from ._core import ShapeatlasError
from .mesh import Mesh
from .model import ShapeModel
from .procrustes import SimilarityTransform, rotation_angle, rotation_from_vector

__all__ = ["SEARCHES", "search_pose"]

SEARCHES = ("lm", "powell", "nelder-mead", "cma")
_SAMPLES = 1000  # points of the target and vertices of the model in the search objective
"""The global optimizers of :func:`shapeatlas.fit` (besides the default ``"icp"``)."""


def _cube_rotations() -> list[NDArray[np.float64]]:
    """Rotation vectors of the 24 rotations of the cube (the identity included)."""
    from itertools import permutations, product

    out = []
    for perm in permutations(range(3)):
        for signs in product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            for row, (col, sg) in enumerate(zip(perm, signs, strict=True)):
                m[row, col] = sg
            if np.linalg.det(m) > 0:
                angle = rotation_angle(m)
                if angle < 1e-9:
                    out.append(np.zeros(3))
                    continue
                if np.pi - angle < 1e-9:
                    # half turn: the axis from m + I
                    b = (m + np.eye(3)) / 2
                    axis = b[np.argmax(np.diag(b))]
                    axis = axis / np.linalg.norm(axis)
                else:
                    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
                    axis = axis / (2 * np.sin(angle))
                out.append(angle * axis)
    return out


def search_pose(
    model: ShapeModel,
    target: Mesh | NDArray[np.float64],
    init: SimilarityTransform,
    *,
    optimizer: str,
    pose: str | None,
    n_modes: int,
    regularization: float,
    symmetric: bool,
    seed: int | None = 0,
    max_evaluations: int | None = None,
    restarts: int = 3,
) -> tuple[SimilarityTransform, NDArray[np.float64], int]:
    """The pose (model → target) and the first ``n_modes`` standardized weights minimizing
    the fit objective from ``init`` by ``optimizer``; and the number of objective evaluations.

    The search space: a rotation vector about the model mean's centroid (radians), a
    translation (in units of the target's size), the log of a scale (similarity), and the
    weights. CMA-ES starts with a step of 1 in these units (a rotation of 57°, a translation
    of the target's size), so it explores far from ``init``.
    """
    if optimizer not in SEARCHES:
        raise ShapeatlasError(f"Expected `optimizer` among {('icp', *SEARCHES)}, got {optimizer!r}")
    rng = np.random.default_rng(0)
    pts = target.vertices if isinstance(target, Mesh) else target
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) > _SAMPLES:
        pts = pts[rng.choice(len(pts), _SAMPLES, replace=False)]
    size = float(np.linalg.norm(np.ptp(pts, axis=0))) or 1.0
    tree_t = cKDTree(pts)
    centroid = init.apply(model.mean).mean(axis=0)
    # a sample of the model's vertices: the objective's shape needs no more
    rows = np.arange(model.n_points)
    if len(rows) > _SAMPLES:
        rows = np.sort(rng.choice(len(rows), _SAMPLES, replace=False))
    k = int(min(n_modes, model.n_modes))
    both = isinstance(target, Mesh) and symmetric
    n_pose = 6 + (1 if pose == "similarity" else 0)
    if pose is None:
        n_pose = 0
    n_par = n_pose + k

    def transform(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
        if n_pose == 0:
            return np.eye(3), 1.0, np.zeros(3)
        r = rotation_from_vector(x[:3])
        s = float(np.exp(x[6])) if n_pose == 7 else 1.0
        t = centroid - s * r @ centroid + size * x[3:6]
        return r, s, t

    def vertices(x: NDArray[np.float64]) -> NDArray[np.float64]:
        beta = np.zeros(model.n_modes)
        beta[:k] = x[n_pose:]
        v = init.apply(model.instance(beta)[rows])
        r, s, t = transform(x)
        return np.asarray(s * v @ r.T + t)

    count = [0]

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        count[0] += 1
        v = vertices(x)
        parts = []
        # target → model (every target point has a model point near it)
        d_back, _ = cKDTree(v).query(pts, workers=-1)
        parts.append(d_back / np.sqrt(len(pts)))
        if both:
            d_fwd, _ = tree_t.query(v, workers=-1)
            parts.append(d_fwd / np.sqrt(len(v)))
        n_obs = len(pts) + (len(v) if both else 0)
        parts.append(np.sqrt(regularization / n_obs) * x[n_pose:])
        return np.concatenate(parts)

    def objective(x: NDArray[np.float64]) -> float:
        r = residuals(np.asarray(x, dtype=np.float64))
        return float(r @ r)

    x0 = np.zeros(n_par)
    budget = max_evaluations or (300 * n_par if optimizer == "cma" else 200 * n_par)
    if optimizer == "lm":
        # MINPACK counts the Jacobian's finite differences apart: budget / (n + 1) steps
        res = optimize.least_squares(
            residuals, x0, method="lm", max_nfev=max(budget // (n_par + 1), 10), diff_step=1e-4
        )
        x = res.x
    elif optimizer in ("powell", "nelder-mead"):
        opts: dict[str, Any] = {"maxfev": budget, "xatol": 1e-4, "fatol": 1e-10}
        if optimizer == "powell":
            opts = {"maxfev": budget, "xtol": 1e-4, "ftol": 1e-10}
        res = optimize.minimize(
            objective, x0, method="Powell" if optimizer == "powell" else "Nelder-Mead", options=opts
        )
        x = res.x
    else:
        try:
            import cma
        except ImportError as exc:  # pragma: no cover
            raise ImportError("optimizer='cma' needs the `cma` package: pip install cma") from exc
        # the objective of a near-symmetric bone has mirrored minima that one CMA-ES run
        # settles in: its means start from the best of the 24 rotations of the cube's
        # symmetry group (and the start itself), each run local (σ = 0.3)
        starts = [x0]
        if n_pose:
            for rv in _cube_rotations():
                xs = x0.copy()
                xs[:3] = rv
                starts.append(xs)
        scored = sorted(starts, key=objective)[: max(1, restarts)]
        stds = (
            np.r_[[1.0] * 3, [0.5] * 3, [0.3] * (n_pose - 6), [2.0] * k]
            if n_pose
            else 2 * np.ones(k)
        )
        best_x, best_f = scored[0], objective(scored[0])
        for i, xs in enumerate(scored):
            es = cma.CMAEvolutionStrategy(
                xs,
                0.3,
                {
                    "maxfevals": budget // len(scored),
                    "seed": (0 if seed is None else int(seed)) + 1 + i,
                    "verbose": -9,
                    "CMA_stds": stds,
                    "tolfun": 1e-12,
                },
            )
            es.optimize(objective)
            if es.result.fbest < best_f:
                best_x, best_f = np.asarray(es.result.xbest), float(es.result.fbest)
        x = best_x
    x = np.asarray(x, dtype=np.float64)
    r, s, t = transform(x)
    # compose: v ↦ s R (init(v)) + t
    m_init = init.matrix
    rot = r @ m_init[:3, :3] / init.scale
    out = SimilarityTransform(rot, s * init.scale, s * r @ m_init[:3, 3] + t)
    beta = np.zeros(model.n_modes)
    beta[:k] = x[n_pose:]
    return out, beta, count[0]
