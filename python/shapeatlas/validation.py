"""How good is a shape model: leave-k-out generalization, compactness and specificity
(Styner et al. 2003; Davies 2002), with leave-out plots.

All measures take the training shapes in the model's frame (``Atlas.aligned``, or shapes
aligned by generalized Procrustes) and report distances in their units (mm).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._checks import check_positive_int
from ._core import ShapeatlasError
from .model import ShapeModel, stack_shapes
from .procrustes import procrustes

__all__ = ["generalization", "compactness", "specificity", "validate", "plot_validation"]


def _surface_distances(
    a: NDArray[np.float64], b: NDArray[np.float64], faces: Any
) -> tuple[float, float]:
    """Symmetric mean and Hausdorff distance between two meshes of the same faces."""
    from .mesh import Mesh

    ma, mb = Mesh(a, faces), Mesh(b, faces)
    d1 = mb.closest_points(a).distance
    d2 = ma.closest_points(b).distance
    return float(0.5 * (d1.mean() + d2.mean())), float(max(d1.max(), d2.max()))


def _column_mean(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean of each column over its finite entries (NaN where there are none), quietly."""
    ok = np.isfinite(a)
    count = ok.sum(axis=0)
    total = np.where(ok, a, 0.0).sum(axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def generalization(
    shapes: Any,
    faces: Any = None,
    k: int = 1,
    max_modes: int | None = None,
    align: bool = True,
) -> dict[str, Any]:
    """Leave-``k``-out generalization: each fold's left-out shapes are reconstructed by a model
    built without them, with the first ``m`` modes, ``m = 1 … N − k − 1``.

    Parameters
    ----------
    shapes : (N, V, D) array or sequence of meshes in correspondence
    faces : (F, 3) int, optional
        For surface-to-surface distances (taken from the meshes when given meshes).
    k : int
        Shapes left out per fold (folds are consecutive groups).
    max_modes : int, optional
        Evaluate at most this many modes.
    align : bool
        Rigidly align each left-out shape to the fold model's mean before reconstructing it.

    Returns
    -------
    dict
        ``modes`` (M,), and per mode the mean over left-out shapes of ``vertex`` (mean
        vertex–vertex distance), ``surface`` (symmetric mean surface distance) and
        ``hausdorff``, plus the per-shape values ``vertex_per_shape`` (N, M), etc. A fold
        whose model has fewer than ``m`` modes (duplicate shapes) reconstructs with all of
        them: the missing modes have zero variance.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> from shapeatlas import validation
    >>> g = validation.generalization(sa.synth.femur_population(6, seed=1).meshes, max_modes=3)
    >>> g["modes"], bool(np.all(np.diff(g["vertex"]) <= 1e-9))
    ([1, 2, 3], True)
    """
    data, f = stack_shapes(shapes)
    faces = f if faces is None else np.asarray(faces)
    n = data.shape[0]
    k = check_positive_int(k, "k")
    if n - k < 2:
        raise ShapeatlasError(f"Expected at least {k + 2} shapes to leave {k} out, got {n}")
    m_max = n - k - 1
    if max_modes is not None:
        m_max = min(m_max, check_positive_int(max_modes, "max_modes"))
    modes = np.arange(1, m_max + 1)
    vv = np.full((n, m_max), np.nan)
    ss = np.full((n, m_max), np.nan)
    hd = np.full((n, m_max), np.nan)
    surf = faces is not None and data.shape[2] == 3  # surface distances need 3D meshes
    for start in range(0, n, k):
        out = list(range(start, min(start + k, n)))
        keep = [i for i in range(n) if i not in out]
        model = ShapeModel.build(data[keep])
        for i in out:
            x = data[i]
            if align:
                x = procrustes(x, model.mean, scaling=False).apply(x)
            beta = model.project(x)
            for j, m in enumerate(modes):
                # a fold of rank < m (duplicate shapes): its missing modes have zero variance,
                # so its m-mode reconstruction is its all-mode one
                rec = model.instance(beta[: min(int(m), model.n_modes)])
                vv[i, j] = np.linalg.norm(rec - x, axis=1).mean()
                if surf:
                    ss[i, j], hd[i, j] = _surface_distances(rec, x, faces)
    return {
        "modes": modes.tolist(),
        "vertex": _column_mean(vv).tolist(),
        "surface": _column_mean(ss).tolist(),
        "hausdorff": _column_mean(hd).tolist(),
        "vertex_per_shape": vv.tolist(),
        "surface_per_shape": ss.tolist(),
        "hausdorff_per_shape": hd.tolist(),
        "k": k,
    }


def compactness(model: ShapeModel) -> dict[str, Any]:
    """Cumulative explained variance (fraction and absolute) by number of modes.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> from shapeatlas import validation
    >>> model = sa.ShapeModel.build(sa.synth.femur_population(6, seed=1).meshes)
    >>> c = validation.compactness(model)
    >>> c["modes"], bool(np.isclose(c["cumulative_ratio"][-1], 1.0))
    ([1, 2, 3, 4, 5], True)
    """
    ratio = model.explained_variance_ratio
    return {
        "modes": list(range(1, model.n_modes + 1)),
        "cumulative_ratio": np.cumsum(ratio).tolist(),
        "cumulative_variance": np.cumsum(model.variance).tolist(),
    }


def specificity(
    model: ShapeModel,
    shapes: Any,
    n_samples: int = 100,
    seed: int | None = 0,
    max_modes: int | None = None,
) -> dict[str, Any]:
    """Specificity: the mean vertex distance of random model instances (``m`` modes) to their
    nearest training shape — low when the model only makes shapes like the training ones.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> from shapeatlas import validation
    >>> pop = sa.synth.femur_population(6, seed=1).meshes
    >>> s = validation.specificity(sa.ShapeModel.build(pop), pop, n_samples=10)
    >>> len(s["specificity"]), s["n_samples"]
    (5, 10)
    """
    data, _ = stack_shapes(shapes)
    if data.shape[1:] != model.mean.shape:
        raise ShapeatlasError(
            f"Expected `shapes` in correspondence with the model, shape (N, {model.mean.shape[0]}, "
            f"{model.mean.shape[1]}), got {data.shape}"
        )
    n_samples = check_positive_int(n_samples, "n_samples")
    m_max = (
        model.n_modes
        if max_modes is None
        else min(model.n_modes, check_positive_int(max_modes, "max_modes"))
    )
    rng = np.random.default_rng(seed)
    beta = rng.standard_normal((n_samples, model.n_modes))
    out = []
    for m in range(1, m_max + 1):
        b = beta.copy()
        b[:, m:] = 0.0
        samples = model.mean + ((b * model.std) @ model.basis.T).reshape(
            n_samples, *model.mean.shape
        )
        # nearest training shape of each sample, one training shape at a time: memory stays
        # at (S, V, D) whatever the population size
        nearest = np.full(n_samples, np.inf)
        for x in data:
            d = np.linalg.norm(samples - x[None], axis=2).mean(axis=1)  # (S,)
            np.minimum(nearest, d, out=nearest)
        out.append(float(nearest.mean()))
    return {"modes": list(range(1, m_max + 1)), "specificity": out, "n_samples": n_samples}


def plot_validation(results: dict[str, Any], path: Any) -> str:
    """A PNG with the generalization, compactness and specificity curves.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import os, tempfile, shapeatlas as sa
    >>> from shapeatlas import validation
    >>> pop = sa.synth.femur_population(6, seed=1).meshes
    >>> results = validation.validate(sa.ShapeModel.build(pop), pop, n_samples=10, max_modes=3)
    >>> path = validation.plot_validation(results, os.path.join(tempfile.mkdtemp(), "v.png"))
    >>> os.path.getsize(path) > 0
    True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    g = results.get("generalization")
    if g:
        ax = axes[0]
        # numbers from validate(), or from a validation.json read back (null for NaN)
        vertex = np.asarray(g["vertex"], dtype=float)
        surface = np.asarray(g["surface"], dtype=float)
        hausdorff = np.asarray(g["hausdorff"], dtype=float)
        ax.plot(g["modes"], vertex, "o-", label="vertex–vertex")
        if not np.all(np.isnan(surface)):
            ax.plot(g["modes"], surface, "s-", label="surface (symmetric mean)")
            ax.plot(g["modes"], hausdorff, "^--", label="Hausdorff")
        ax.set_xlabel("number of modes")
        ax.set_ylabel("distance (mm)")
        ax.set_title(f"leave-{g['k']}-out generalization")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    c = results.get("compactness")
    if c:
        ax = axes[1]
        ax.plot(c["modes"], np.asarray(c["cumulative_ratio"]) * 100, "o-")
        ax.set_xlabel("number of modes")
        ax.set_ylabel("cumulative variance (%)")
        ax.set_title("compactness")
        ax.grid(alpha=0.3)
    s = results.get("specificity")
    if s:
        ax = axes[2]
        ax.plot(s["modes"], s["specificity"], "o-")
        ax.set_xlabel("number of modes")
        ax.set_ylabel("distance to nearest training shape (mm)")
        ax.set_title(f"specificity ({s['n_samples']} samples)")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    from .io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return str(path)


def _strict_json(obj: Any) -> Any:
    """``obj`` with every NaN / infinity replaced by None (``null``: strict JSON)."""
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def validate(
    model: ShapeModel,
    shapes: Any = None,
    out_dir: Any = None,
    k: int = 1,
    n_samples: int = 100,
    max_modes: int | None = None,
    seed: int | None = 0,
) -> dict[str, Any]:
    """Generalization (leave-``k``-out), compactness and specificity of ``model`` on
    ``shapes`` (default: an Atlas's ``aligned`` training shapes); with ``out_dir``, writes
    ``validation.png`` and ``validation.json`` there (strict JSON: a value that is not a
    number — a surface distance without faces — is ``null``).

    Examples
    --------
    >>> import os, tempfile, shapeatlas as sa
    >>> from shapeatlas import validation
    >>> pop = sa.synth.femur_population(6, seed=1).meshes
    >>> out = tempfile.mkdtemp()
    >>> model = sa.ShapeModel.build(pop)
    >>> results = validation.validate(model, pop, out_dir=out, n_samples=10, max_modes=3)
    >>> sorted(results)[:3], sorted(os.listdir(out))
    (['compactness', 'generalization', 'n_shapes'], ['validation.json', 'validation.png'])
    """
    if shapes is None:
        shapes = getattr(model, "aligned", None)
        if shapes is None or len(shapes) == 0:
            raise ShapeatlasError(
                "Expected `shapes` (the training shapes) for a model that is not an Atlas"
            )
    data, f = stack_shapes(shapes)
    faces = model.faces if model.faces is not None else f
    results = {
        "n_shapes": int(data.shape[0]),
        "generalization": generalization(data, faces, k=k, max_modes=max_modes),
        "compactness": compactness(model),
        "specificity": specificity(
            model, data, n_samples=n_samples, seed=seed, max_modes=max_modes
        ),
    }
    if out_dir is not None:
        from .io import atomic_path

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        plot_validation(results, out / "validation.png")
        with atomic_path(out / "validation.json") as tmp, open(tmp, "w", encoding="utf-8") as fh:
            json.dump(_strict_json(results), fh, indent=1, allow_nan=False)
    return results
