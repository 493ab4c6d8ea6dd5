"""A shape model fitted to a CT image: the atlas as a 3D active shape model (seed 000,
"Deformable Atlas/CT Registration").

At every vertex of the current instance the intensity profile along the normal
(:func:`~shapeatlas.sample_profiles`) is searched for the expected boundary — the strongest
fall of intensity outwards for a bone brighter than its surroundings — each vertex's scores
averaged with its neighbours' (so that a candidate is scored together with its neighbours',
the seed's template matching), and the boundary points found pull the model: first the pose
alone (rigid, long profiles), then pose and scale by Procrustes and the mode weights by the
model's posterior given the boundary points (a model-constrained update), with shorter
profiles level by level; last, a local deformation moves the vertices onto the boundary,
smoothed over the mesh.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._checks import check_positive_int, check_real
from ._core import ShapeatlasError
from .fitting import FitResult
from .mesh import Mesh
from .model import ShapeModel, check_surface_model
from .procrustes import SimilarityTransform, procrustes
from .volume import Volume, sample_profiles

__all__ = ["fit_to_volume"]


class _Search:
    """The boundary search of one model on one volume."""

    def __init__(
        self, model: ShapeModel, volume: Volume, step: float, sign: float, trim: float
    ) -> None:
        from scipy import sparse

        self.model, self.volume, self.step, self.sign, self.trim = model, volume, step, sign, trim
        # the model's faces on its mean: every iterate is made from it (the topology shared)
        self._base = Mesh(model.mean, np.asarray(model.faces))
        adj = self._base.adjacency()
        deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1.0)
        self.average = sparse.diags(1.0 / deg) @ adj

    def boundary(
        self, vertices: NDArray[np.float64], length: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """``(offsets (V,), normals (V, 3), strength (V,), kept (V,))``: the best boundary
        along each vertex normal within ``±length / 2``."""
        mesh = self._base.with_vertices(vertices)
        n = int(round(length / self.step)) + 1
        prof, off = sample_profiles(self.volume, mesh, length, max(n, 3), fill=np.nan)
        grad = -self.sign * np.gradient(prof, off, axis=1)
        score = np.nan_to_num(np.maximum(grad, 0.0), nan=0.0)
        score = 0.5 * score + 0.5 * (self.average @ score)
        score = score * (1.0 - 0.5 * np.abs(off) / (0.5 * length))[None, :]
        j = score.argmax(axis=1)
        strength = score[np.arange(len(score)), j]
        kept = strength > max(np.quantile(strength, self.trim), 0.0)
        return off[j], mesh.vertex_normals, strength, kept

    def quality(self, vertices: NDArray[np.float64]) -> float:
        """Mean edge strength within ±1.5 mm of the surface (a fit on the bone's boundary
        scores higher than one beside it)."""
        mesh = self._base.with_vertices(vertices)
        prof, off = sample_profiles(self.volume, mesh, 3.0, 7, fill=np.nan)
        g = np.nan_to_num(-self.sign * np.gradient(prof, off, axis=1), nan=0.0)
        return float(np.maximum(g, 0.0).max(axis=1).mean())

    def level(
        self,
        pose: SimilarityTransform,
        beta: NDArray[np.float64],
        length: float,
        iterations: int,
        *,
        scaling: bool,
        modes: bool,
        noise_variance: float,
        history: list[float],
    ) -> tuple[SimilarityTransform, NDArray[np.float64], Any]:
        post = None
        for _ in range(iterations):
            xm = self.model.instance(beta) if beta.size else self.model.mean
            xw = pose(xm)
            off, normals, strength, kept = self.boundary(xw, length)
            if kept.sum() < 4:
                break
            target = xw + off[:, None] * normals
            history.append(float(np.abs(off[kept]).mean()))
            pose = procrustes(xm[kept], target[kept], scaling=scaling)
            if modes and beta.size:
                idx = np.flatnonzero(kept)
                post = self.model.posterior(
                    pose.inverse()(target[idx]), idx, noise_variance=noise_variance / pose.scale**2
                )
                beta = np.clip(self.model.project(post.mean)[: beta.size], -3.0, 3.0)
        return pose, beta, post


def fit_to_volume(
    model: ShapeModel,
    volume: Volume,
    init: SimilarityTransform,
    *,
    n_modes: int | None = None,
    lengths: Sequence[float] = (24.0, 12.0, 6.0, 3.0),
    iterations: Sequence[int] = (10, 8, 8, 6),
    step: float = 0.5,
    polarity: str = "bright",
    noise_variance: float = 1.0,
    trim: float = 0.2,
    local: int = 3,
    local_smoothing: int = 3,
    starts: float = 6.0,
) -> FitResult:
    """Fit a shape model to the boundary of an object in a volume (a bone in a CT).

    Parameters
    ----------
    model : ShapeModel
        With faces (the vertex normals carry the search).
    volume : Volume
        The image (e.g. a CT as :meth:`Volume.from_nifti` loads it).
    init : SimilarityTransform
        Model frame → the volume's world: a first placement (a few mm and degrees off).
    n_modes : int, optional
        Modes used (default: all).
    lengths : sequence of float
        Profile length per level (world units, centred on the surface), coarse to fine; the
        first level fits the rigid pose alone, the others pose, scale and modes.
    iterations : sequence of int
        Iterations per level.
    step : float
        Spacing of the profile samples.
    polarity : {"bright", "dark"}
        The object is brighter (bone in CT) or darker than its surroundings.
    noise_variance : float
        Of the boundary points in the posterior update (squared world units).
    trim : float
        Fraction of the vertices with the weakest boundary left out of each update.
    local : int
        Rounds of the final local deformation (0: the model fit alone).
    local_smoothing : int
        Averaging rounds of the local displacements over the mesh neighbours.
    starts : float
        If > 0, the first level also starts from ``init`` moved by ``±starts`` along each
        world axis and keeps the placement with the strongest boundary (7 starts; measured on
        the chest CT's vertebrae: 9 of 10 starts 10 mm / 10° off converge with one start, 10 of
        10 with 7). 0: the first level from ``init`` alone (3× faster).

    Returns
    -------
    FitResult
        ``vertices`` (after the local deformation), ``model_vertices``, ``transform``,
        ``beta``, ``posterior``, ``history`` (mean boundary offset per iteration) and
        ``distance["model_to_boundary"]`` (the final offsets to the boundary found);
        ``extra["boundary_offset"] (V,)`` the signed offset of each vertex's boundary and
        ``extra["boundary_kept"] (V,)`` whether it was strong enough to be used.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> pop = sa.synth.femur_population(8, seed=1)
    >>> model = sa.ShapeModel.build(pop.meshes[1:])
    >>> truth = pop.meshes[0]
    >>> ct = sa.synth.ct_phantom(truth, spacing=1.5, margin=8.0)
    >>> start = sa.SimilarityTransform(np.eye(3), 1.0, [2.0, -1.0, 1.0])
    >>> res = sa.fit_to_volume(model, ct, init=start, lengths=(12.0, 6.0), iterations=(6, 4))
    >>> d = sa.Mesh(truth.vertices, truth.faces).closest_points(res.vertices).distance
    >>> bool(d.mean() < 1.5)
    True
    """
    check_surface_model(model)
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    if not isinstance(init, SimilarityTransform) or init.dim != 3:
        raise TypeError(
            f"Expected `init` to be a 3D SimilarityTransform, got {type(init).__name__}"
        )
    lens = [check_real(x, "lengths") for x in lengths]
    its = [check_positive_int(x, "iterations", minimum=0) for x in iterations]
    if not lens or len(lens) != len(its) or min(lens) <= 0:
        raise ShapeatlasError(
            f"Expected `lengths` (positive) and `iterations` of the same length >= 1, got "
            f"{len(lens)} and {len(its)}"
        )
    st = check_real(step, "step")
    if not 0 < st < min(lens) / 2:
        raise ShapeatlasError(f"Expected `step` in (0, {min(lens) / 2}), got {st}")
    if polarity not in ("bright", "dark"):
        raise ShapeatlasError(f"Expected `polarity` to be 'bright' or 'dark', got {polarity!r}")
    nv = check_real(noise_variance, "noise_variance")
    if not nv > 0:
        raise ShapeatlasError(f"Expected `noise_variance` to be > 0, got {nv}")
    tr = check_real(trim, "trim")
    if not 0 <= tr < 1:
        raise ShapeatlasError(f"Expected `trim` in [0, 1), got {tr}")
    k = model.n_modes if n_modes is None else check_positive_int(n_modes, "n_modes", minimum=0)
    k = min(k, model.n_modes)
    n_local = check_positive_int(local, "local", minimum=0)
    n_smooth = check_positive_int(local_smoothing, "local_smoothing", minimum=0)
    spread = check_real(starts, "starts")

    search = _Search(model, volume, st, 1.0 if polarity == "bright" else -1.0, tr)
    history: list[float] = []
    beta = np.zeros(k)
    offsets = [np.zeros(3)]
    if spread > 0:
        offsets += [s * spread * np.eye(3)[a] for a in range(3) for s in (-1.0, 1.0)]
    best: tuple[float, SimilarityTransform, list[float]] | None = None
    for dv in offsets:
        start = SimilarityTransform(init.rotation, init.scale, init.translation + dv)
        h: list[float] = []
        pose, _, _ = search.level(
            start, beta, lens[0], its[0], scaling=False, modes=False, noise_variance=nv, history=h
        )
        q = search.quality(pose(model.mean))
        if best is None or q > best[0]:
            best = (q, pose, h)
    assert best is not None
    pose, history = best[1], list(best[2])
    post = None
    for length, n_it in zip(lens[1:], its[1:], strict=True):
        pose, beta, p = search.level(
            pose, beta, length, n_it, scaling=True, modes=True, noise_variance=nv, history=history
        )
        post = p if p is not None else post
    model_vertices = pose(model.instance(beta) if k else model.mean)
    vertices = model_vertices.copy()
    for _ in range(n_local):
        off, normals, strength, kept = search.boundary(vertices, min(lens[-1], 4.0))
        d = off[:, None] * normals
        d[~kept] = 0.0
        for _ in range(n_smooth):
            d = 0.5 * d + 0.5 * (search.average @ d)
        vertices = vertices + d
    off, _, _, kept = search.boundary(vertices, min(lens[-1], 4.0))
    a = np.abs(off[kept])
    dist = {
        "model_to_boundary": {
            "mean": float(a.mean()),
            "rms": float(np.sqrt(np.mean(a**2))),
            "hausdorff": float(a.max()),
        }
    }
    if post is None:  # no level updated the modes: nothing conditions the model
        post = model
    converged = len(history) >= 2 and abs(history[-1] - history[-2]) < 0.1 * st
    return FitResult(
        vertices=vertices,
        faces=np.asarray(model.faces, dtype=np.int64),
        transform=pose,
        beta=beta,
        model_vertices=model_vertices,
        history=np.asarray(history),
        iterations=len(history),
        converged=bool(converged),
        refine="local" if n_local else None,
        extra={
            "boundary_strength": search.quality(vertices),
            "boundary_offset": off,
            "boundary_kept": kept,
            "starts": len(offsets),
            "noise_variance": nv,
        },
        model=model,
        _distance=dist,
        _posterior=post,
    )
