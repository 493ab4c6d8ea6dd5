"""Patient-specific reconstruction: a shape model fitted to a surface, to points, or to part
of a bone, with the posterior that says where the result is uncertain.

:func:`fit` alternates, in Rust, closest points (both ways for a surface, target → model for
points) with a weighted similarity pose and the closed-form MAP update of the mode weights
under the model's prior (Chintalapani et al.; Albrecht et al. 2013). ``refine="rbf"`` adds the
last stage of the classic pipeline — a smooth local warp of the model fit onto the data
(thin-plate spline on a subset of centres) — and ``refine="nonrigid"`` the optimal-step
non-rigid ICP. :func:`complete` predicts a whole bone from an observed part: a trimmed fit on
the part, the posterior's prediction elsewhere, and a thin-plate extrapolation of the local
correction in between (Grupp et al. 2015), so there is no seam.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._checks import as_points, check_positive_int, check_real, is_mesh_like
from ._core import ShapeatlasError
from .mesh import Mesh, MeshLike, as_mesh
from .model import ShapeModel, check_surface_model
from .procrustes import SimilarityTransform, procrustes

__all__ = ["fit", "complete", "complete_noise_variance", "FitResult"]

#: ``{direction: {"mean" | "rms" | "hausdorff": value}}``
Distances = dict[str, dict[str, float]]


@dataclass(frozen=True)
class FitResult:
    """Result of :func:`fit` and :func:`complete`.

    Attributes
    ----------
    vertices : (V, 3) float64
        The fitted surface in the target's space (after ``refine``, if any).
    faces : (F, 3) int64
        The model's triangles.
    transform : SimilarityTransform
        Model space → target space.
    beta : (k,) float64
        Standardized mode weights of the model fit.
    model_vertices : (V, 3) float64
        The model-only fit in the target's space (before ``refine``).
    distance : dict
        (A property, computed on first access: ~5 ms for 20,000 target points.) ``mean``,
        ``rms``, ``hausdorff`` of the fitted surface to the data: ``"target_to_model"`` (every
        target point to the fitted surface: the closest point on the faces around its nearest
        fitted vertex, the fit's own matching) and, for a surface target,
        ``"model_to_target"`` (every fitted vertex) and ``"symmetric"`` (their mean); points on
        part of a surface say nothing about the model's distance elsewhere.
    posterior : ShapeModel
        (A property, computed on first access.) The model (in model space) conditioned on
        the final correspondences.
    vertex_std : (V,) float64
        (A property, computed on first access.) Per-vertex uncertainty of the result in the
        target's space (world units): the posterior's ``vertex_std()`` combined with the
        model's own error at each vertex — the leave-one-out reconstruction error of its
        training shapes where the model has them (an :class:`~shapeatlas.Atlas`), else its
        noise variance — since a model of a few shapes cannot represent a new one exactly.
    history : (n,) float64
        The objective after each iteration (with the pose prior's term, if any).
    iterations : int
    converged : bool
    refine : str or None
        The local refinement applied.
    extra : dict
        Further results. Of :func:`fit` (and ``fit_to_volume``: ``noise_variance``, with its
        own keys): ``noise_variance`` (the matches' noise variance used, squared world units:
        ``regularization``, or :func:`complete`'s default),
        ``correspondence_vertices`` / ``correspondence_points`` (the final matches),
        ``search`` (the global search's record, if any) and, with ``refine``,
        ``model_distance`` (the model-only fit's distances).
    model : ShapeModel
        The model that was fitted.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    transform: SimilarityTransform
    beta: NDArray[np.float64]
    model_vertices: NDArray[np.float64]
    history: NDArray[np.float64]
    iterations: int
    converged: bool
    refine: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    model: ShapeModel | None = field(default=None, repr=False)
    #: the posterior, or a function of no arguments that computes it
    _posterior: ShapeModel | Callable[[], ShapeModel] | None = field(default=None, repr=False)
    #: the distance statistics, or a function of no arguments that computes them
    _distance: Distances | Callable[[], Distances] | None = field(default=None, repr=False)
    #: the model's per-vertex error variance where already known (else computed on first
    #: access of ``vertex_std``)
    _error_variance: NDArray[np.float64] | None = field(default=None, repr=False)

    @cached_property
    def distance(self) -> Distances:
        """Distance statistics of the result to the data (computed on first access)."""
        d = self._distance
        if d is None:
            raise AttributeError("this FitResult was made without distances")
        return d if isinstance(d, dict) else d()

    @cached_property
    def posterior(self) -> ShapeModel:
        """The model conditioned on the final correspondences (computed on first access)."""
        p = self._posterior
        if isinstance(p, ShapeModel):
            return p
        if p is None:
            raise AttributeError("this FitResult was made without a posterior")
        return p()

    @cached_property
    def vertex_std(self) -> NDArray[np.float64]:
        """(V,) float64: the result's per-vertex uncertainty (computed on first access)."""
        if self._error_variance is not None:
            err = self._error_variance
        elif self.model is None:
            err = np.zeros(self.posterior.n_points)
        else:
            err = _model_error_variance(self.model)
        return np.sqrt(self.posterior.vertex_std() ** 2 + err) * self.transform.scale

    def mesh(self) -> Any:
        """The fitted surface as a ``trimesh.Trimesh``."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


def _stats(d: NDArray[np.float64]) -> dict[str, float]:
    return {
        "mean": float(d.mean()),
        "rms": float(np.sqrt((d**2).mean())),
        "hausdorff": float(d.max()),
    }


def _distances(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], target: Any
) -> dict[str, dict[str, float]]:
    """Distance statistics of a fitted surface to a mesh or points target: the fitted
    vertices to the target's surface (its BVH), and the target's points to the fitted surface
    (the faces around each point's nearest fitted vertex, as the fit matches them:
    ``_core.surface_distances``)."""
    f = np.ascontiguousarray(faces, dtype=np.uint32)
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    if isinstance(target, Mesh):
        fwd = target.closest_points(v).distance
        bwd = _core.surface_distances(v, f, np.ascontiguousarray(target.vertices))
        return _distance_stats(fwd, bwd)
    return {"target_to_model": _stats(_core.surface_distances(v, f, target))}


def _distance_stats(
    fwd: NDArray[np.float64] | None, bwd: NDArray[np.float64]
) -> dict[str, dict[str, float]]:
    """``model_to_target``, ``target_to_model`` and ``symmetric`` statistics (a point target:
    ``target_to_model`` only)."""
    if fwd is None:
        return {"target_to_model": _stats(bwd)}
    out = {"model_to_target": _stats(fwd), "target_to_model": _stats(bwd)}
    out["symmetric"] = {
        "mean": 0.5 * (out["model_to_target"]["mean"] + out["target_to_model"]["mean"]),
        "rms": float(np.sqrt(0.5 * ((fwd**2).mean() + (bwd**2).mean()))),
        "hausdorff": max(out["model_to_target"]["hausdorff"], out["target_to_model"]["hausdorff"]),
    }
    return out


def _model_error_variance(model: ShapeModel) -> NDArray[np.float64]:
    """Per-vertex, per-coordinate variance of what the model cannot represent: the
    leave-one-out reconstruction error of its training shapes (an Atlas's ``aligned``), or
    the model's isotropic noise variance when it has no training shapes."""
    shapes = getattr(model, "aligned", None)
    if shapes is None or len(shapes) < 3 or shapes.shape[1:] != model.mean.shape:
        return np.full(model.n_points, float(model.noise_variance))
    err = np.zeros(model.n_points)
    for j in range(len(shapes)):
        rest = ShapeModel.build(np.delete(shapes, j, axis=0))
        x = procrustes(shapes[j], rest.mean, scaling=False).apply(shapes[j])
        err += ((rest.reconstruct(x) - x) ** 2).sum(axis=1) / 3.0
    return err / len(shapes)


def _target_of(target: Any) -> Mesh | NDArray[np.float64]:
    if isinstance(target, Mesh) or is_mesh_like(target):
        return as_mesh(target, "target")
    return as_points(target, "target", dim=3, min_points=4)


def _landmarks_of(
    model: ShapeModel, landmarks: Any
) -> tuple[NDArray[np.uint32], NDArray[np.float64]] | None:
    """``(model vertex indices, target points)`` from a pair, or target points matched to an
    atlas's ``landmark_vertices``."""
    if landmarks is None:
        return None
    if isinstance(landmarks, tuple) and len(landmarks) == 2:
        idx = np.asarray(landmarks[0])
        pts = as_points(landmarks[1], "landmarks", dim=3)
    else:
        lv = getattr(model, "landmark_vertices", None)
        if lv is None:
            raise ShapeatlasError(
                "Expected `landmarks` as (model vertex indices, target points): this model "
                "has no landmark vertices of its own"
            )
        idx = np.asarray(lv)
        pts = as_points(landmarks, "landmarks", dim=3)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise TypeError("Expected the model landmarks of `landmarks` to be integer indices")
    if len(idx) != len(pts):
        raise ShapeatlasError(
            f"Expected `landmarks` to have {len(idx)} points (one per model landmark), got "
            f"{len(pts)}"
        )
    if idx.size and (idx.min() < 0 or idx.max() >= model.n_points):
        raise ShapeatlasError(
            f"Expected the model landmarks of `landmarks` to be vertex indices in "
            f"[0, {model.n_points}), got {idx[(idx < 0) | (idx >= model.n_points)][0]}"
        )
    return idx.astype(np.uint32), pts


def _pose_prior_of(pose_prior: Any) -> tuple[float, float]:
    """``(rotation sd in degrees, translation sd)`` as two floats (the core checks their
    domain)."""
    if not isinstance(pose_prior, (tuple, list, np.ndarray)) or len(pose_prior) != 2:
        raise TypeError(
            "Expected `pose_prior` to be (rotation sd in degrees, translation sd), got "
            f"{pose_prior!r}"
        )
    return (
        check_real(pose_prior[0], "pose_prior rotation"),
        check_real(pose_prior[1], "pose_prior translation"),
    )


def _landmarks_pose(lms: tuple[NDArray[np.uint32], NDArray[np.float64]] | None) -> bool:
    """Whether the landmarks give the start of the pose (at least 3 of them)."""
    return lms is not None and len(lms[0]) >= 3


def _initial_pose(
    model: ShapeModel,
    target: Mesh | NDArray[np.float64],
    init: SimilarityTransform | None,
    lms: tuple[NDArray[np.uint32], NDArray[np.float64]] | None,
    pose: str | None,
) -> SimilarityTransform:
    if init is not None:
        if not isinstance(init, SimilarityTransform) or init.dim != 3:
            raise TypeError("Expected `init` to be a 3D shapeatlas.SimilarityTransform")
        return init
    if _landmarks_pose(lms):
        assert lms is not None
        return procrustes(model.mean[lms[0]], lms[1], scaling=pose == "similarity")
    pts = target.vertices if isinstance(target, Mesh) else target
    # centroids aligned (partial data: the observed part's centroid is not the bone's, so a
    # landmark or `init` start is better there)
    return SimilarityTransform(np.eye(3), 1.0, pts.mean(axis=0) - model.mean.mean(axis=0))


def fit(
    model: ShapeModel,
    target: MeshLike | ArrayLike,
    *,
    landmarks: Any = None,
    init: SimilarityTransform | None = None,
    pose: str | None = "similarity",
    pose_prior: tuple[float, float] | None = None,
    n_modes: int | None = None,
    regularization: float = 1.0,
    robust: str | None = None,
    trim: float = 0.9,
    huber: float | None = None,
    refine: str | None = None,
    max_iter: int = 50,
    tolerance: float = 1e-3,
    max_distance: float | None = None,
    symmetric: bool = True,
    optimizer: str = "icp",
    search_modes: int = 5,
    seed: int | None = 0,
) -> FitResult:
    """Fit a shape model to a surface or to points.

    Parameters
    ----------
    model : ShapeModel
        A model of 3D points with faces (an :class:`~shapeatlas.Atlas`, a loaded Statismo file).
    target : Mesh, trimesh.Trimesh, or (M, 3) points
        A surface (distances both ways) or points on part of the surface (target → model only,
        for partial data).
    landmarks : (model vertex indices, (L, 3) points), or (L, 3) points, optional
        Pairs that pull the fit (and give the initial pose by Procrustes when ``init`` is not
        given); bare points are matched to an atlas's ``landmark_vertices``.
    init : SimilarityTransform, optional
        The initial model → target pose (default: from the landmarks, else centroids aligned).
    pose : {"similarity", "rigid", None}
        The pose fitted with the shape (None: ``init`` is kept).
    pose_prior : tuple of (float, float), optional
        A Gaussian prior on the pose about the start (``init``, or the landmarks' pose;
        one of them is required): standard deviations of the rotation angle about each axis
        (degrees) and of the model centre's displacement along each axis (world units).
        The objective gains ``‖φ‖²/σ_r² + ‖Δc‖²/σ_t²``
        (``φ`` the rotation from the start, ``Δc`` how far the model mean's centroid moved);
        the scale stays free. The middle between refining the pose from the data alone
        (``None``, the default) and keeping it (``pose=None``), for a part that fixes its
        pose poorly given a start of known accuracy. With a prior the first iterations do
        not take the pose in closed form (the start is trusted), and only ``optimizer="icp"``
        takes one. Unused with ``pose=None``; ``history`` includes its term.
    n_modes : int, optional
        Fit the first ``n_modes`` modes (default: all).
    regularization : float
        Observation noise variance ``σ²`` (squared world units) of the MAP update: larger keeps
        the shape nearer the mean.
    robust : {None, "trimmed", "huber"}
        ``"trimmed"`` keeps the ``trim`` fraction of the closest matches in each direction;
        ``"huber"`` weights matches beyond ``huber`` world units (default: 2 × the initial
        RMS distance) by ``huber / distance``.
    refine : {None, "rbf", "nonrigid"}
        After the model fit, a local deformation onto the data: a smooth thin-plate warp
        (least squares on up to 500 centres) or :func:`~shapeatlas.nonrigid_icp` (surface
        targets). ``model_vertices`` keeps the model-only fit.
    max_iter : int
    tolerance : float
        Stop when the objective changes by less than this fraction (matches keep switching
        near the optimum: the objective settles to about 1e-4 relative, not lower).
    max_distance : float, optional
        Ignore matches farther than this (world units).
    symmetric : bool
        For a surface target, also match its points to the model (both directions).
    optimizer : {"icp", "lm", "powell", "nelder-mead", "cma"}
        ``"icp"``: the closed-form alternation in Rust (closest points, then a regularized
        least-squares update of pose and β), which finds the local minimum nearest the start.
        The others first search the pose and the first ``search_modes`` weights on the same
        objective (:mod:`shapeatlas.fit_search`): Levenberg–Marquardt or Powell / Nelder–Mead
        (scipy) from the start, or CMA-ES (the ``cma`` package), which explores rotations of
        tens of degrees and translations of the target's size; the alternation then starts
        from the pose found (``extra["search"]`` reports the search).
    search_modes : int
        Mode weights searched along with the pose (the alternation fits them all).
    seed : int, optional
        CMA-ES seed.

    Returns
    -------
    FitResult

    Examples
    --------
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(10, seed=5)
    >>> model = sa.ShapeModel.build(pop.meshes[1:])
    >>> truth = pop.meshes[0]
    >>> moved = truth.copy().apply_translation([2.0, -1.0, 0.5])
    >>> res = sa.fit(model, moved)
    >>> bool(res.converged and res.distance["symmetric"]["mean"] < 0.5)
    True
    """
    model_faces = check_surface_model(model)
    from .fit_search import SEARCHES, search_pose

    if optimizer != "icp" and optimizer not in SEARCHES:
        raise ShapeatlasError(
            f"Expected `optimizer` to be one of {('icp', *SEARCHES)}, got {optimizer!r}"
        )
    if pose not in ("similarity", "rigid", None):
        raise ShapeatlasError(f"Expected `pose` to be 'similarity', 'rigid' or None, got {pose!r}")
    if robust not in (None, "trimmed", "huber"):
        raise ShapeatlasError(f"Expected `robust` to be None, 'trimmed' or 'huber', got {robust!r}")
    if refine not in (None, "rbf", "nonrigid"):
        raise ShapeatlasError(f"Expected `refine` to be None, 'rbf' or 'nonrigid', got {refine!r}")
    tgt = _target_of(target)
    if refine == "nonrigid" and not isinstance(tgt, Mesh):
        raise ShapeatlasError("Expected a surface `target` for refine='nonrigid' (points given)")
    lms = _landmarks_of(model, landmarks)
    prior = None if pose_prior is None else _pose_prior_of(pose_prior)
    if prior is not None and init is None and not _landmarks_pose(lms):
        raise ShapeatlasError(
            "Expected `init` or at least 3 `landmarks` with `pose_prior`: the prior holds the "
            "pose near a start of known accuracy, and the default start (centroids aligned, "
            "no rotation) is not one"
        )
    if prior is not None and optimizer != "icp":
        raise ShapeatlasError(
            f"Expected `pose_prior` only with optimizer='icp' (a prior trusts the start; "
            f"the searches are for starts far from the answer), got optimizer={optimizer!r}"
        )
    t0 = _initial_pose(model, tgt, init, lms, pose)
    if n_modes is not None:
        n_modes = check_positive_int(n_modes, "n_modes")
    max_iter = check_positive_int(max_iter, "max_iter")
    h = None
    if robust == "huber":
        if huber is None:
            start = t0.apply(model.mean)
            d0 = (
                tgt.closest_points(start).distance
                if isinstance(tgt, Mesh)
                else Mesh(start, model.faces).closest_points(tgt).distance
            )
            huber = 2.0 * float(np.sqrt((d0**2).mean()))
        h = check_real(huber, "huber")
    search = None
    if optimizer != "icp":
        k = min(n_modes or model.n_modes, model.n_modes, search_modes)
        t0, _, evaluations = search_pose(
            model,
            tgt,
            t0,
            optimizer=optimizer,
            pose=pose,
            n_modes=k,
            regularization=check_real(regularization, "regularization"),
            symmetric=bool(symmetric),
            seed=seed,
        )
        search = {"optimizer": optimizer, "modes": k, "evaluations": evaluations}
    faces = np.ascontiguousarray(model.faces, dtype=np.uint32)
    r = _core.fit(
        model._core,
        faces,
        target_mesh=tgt._core if isinstance(tgt, Mesh) else None,
        target_points=None if isinstance(tgt, Mesh) else tgt,
        init_rotation=np.ascontiguousarray(t0.rotation),
        init_scale=float(t0.scale),
        init_translation=np.ascontiguousarray(t0.translation),
        landmark_vertices=None if lms is None else lms[0],
        landmark_points=None if lms is None else lms[1],
        n_modes=n_modes,
        pose="fixed" if pose is None else pose,
        pose_prior=prior,
        regularization=check_real(regularization, "regularization"),
        trim=check_real(trim, "trim") if robust == "trimmed" else None,
        huber=h,
        max_distance=None if max_distance is None else check_real(max_distance, "max_distance"),
        symmetric=bool(symmetric),
        max_iterations=max_iter,
        tolerance=check_real(tolerance, "tolerance"),
    )
    transform = SimilarityTransform(r["rotation"], r["scale"], r["translation"])
    model_vertices = np.ascontiguousarray(r["vertices"])
    if not r["converged"]:
        warnings.warn(
            f"the fit did not converge in {max_iter} iterations (objective "
            f"{r['history'][-1]:.4g}); raise `max_iter` or check the initial pose",
            UserWarning,
            stacklevel=2,
        )
    cv = np.asarray(r["correspondence_vertices"], dtype=np.int64)
    # the posterior on first access (it costs as much as a few iterations of the fit)
    post = partial(
        model.posterior,
        np.asarray(r["correspondence_points"]),
        cv,
        noise_variance=float(regularization) / transform.scale**2,
    )
    vertices = model_vertices
    if refine == "rbf":
        vertices = _refine_rbf(model_vertices, model_faces, tgt)
    elif refine == "nonrigid":
        from .registration import nonrigid_icp

        assert isinstance(tgt, Mesh)
        vertices = nonrigid_icp(Mesh(model_vertices, model.faces), tgt, align=False).vertices
    extra: dict[str, Any] = {}
    if refine is not None:
        # the model-only fit's distances, next to the refined surface's
        extra["model_distance"] = _distances(model_vertices, model_faces, tgt)
    return FitResult(
        vertices=vertices,
        faces=np.asarray(model.faces, dtype=np.int64),
        transform=transform,
        beta=np.asarray(r["beta"]),
        model_vertices=model_vertices,
        history=np.asarray(r["history"]),
        iterations=int(r["iterations"]),
        converged=bool(r["converged"]),
        refine=refine,
        extra={
            **extra,
            "correspondence_vertices": cv,
            "correspondence_points": np.asarray(r["correspondence_points"]),
            "search": search,
            "noise_variance": float(regularization),
        },
        model=model,
        _posterior=post,
        # copies: the arrays the statistics are computed from must not change before
        _distance=partial(
            _distances,
            vertices.copy(),
            model_faces,
            tgt if isinstance(tgt, Mesh) else tgt.copy(),
        ),
    )


def _refine_rbf(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    target: Mesh | NDArray[np.float64],
    rounds: int = 3,
    centers: int = 500,
) -> NDArray[np.float64]:
    """A smooth local warp of the fitted surface onto the data: for a surface, every vertex
    to its closest target point; for points, the model surface point closest to each target
    point to that point. A least-squares thin-plate spline on up to ``centers`` well-spread
    centres, a few rounds.

    For points (part of a surface), the correction fades with the distance ``d`` of each
    vertex to the nearest target point, from all of it at the data to none at
    :data:`BLEND_WIDTH` × the shape's bounding-box diagonal (weight ``1 − s³(10 − 15s + 6s²)``,
    ``s = d / width``): near the data the surface follows it, far from it the model's
    prediction stands. (A thin-plate spline alone extrapolates its affine part and grows
    away from the data: on the VerSe vertebral body alone it moved the unobserved arch by
    millimetres, 3.3 → 2.6 mm off on fold 010.)"""
    from scipy.spatial import cKDTree

    from .rbf import RbfWarp

    v = vertices
    for _ in range(rounds):
        if isinstance(target, Mesh):
            src, dst = v, target.closest_points(v).points
        else:
            cp = Mesh(v, faces).closest_points(target)
            src, dst = cp.points, target
        n = min(centers, len(src))
        warp = RbfWarp(src, dst, kernel="thin_plate_spline", centers=n, smoothing=1e-3)
        v = warp(v)
    if not isinstance(target, Mesh):
        width = BLEND_WIDTH * float(np.linalg.norm(np.ptp(vertices, axis=0)))
        s = np.clip(cKDTree(target).query(vertices, workers=-1)[0] / max(width, 1e-300), 0, 1)
        w = 1.0 - s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        v = vertices + w[:, None] * (v - vertices)
    return np.ascontiguousarray(v)


#: The distance (a fraction of the shape's bounding-box diagonal) over which the local
#: correction of a completion fades from the data to the model's prediction (chosen on two
#: VerSe folds among 0.05–0.4: halves and the vertebral body alone).
BLEND_WIDTH = 0.2

#: The default noise variance of :func:`complete` is this many times the model's own mean
#: error variance (what its training shapes leave unexplained, as in ``vertex_std``; for a
#: model with no error, :func:`fit`'s 1): the matches of an observed part are not
#: independent observations (the model's error is smooth over the surface), so at 1 mm²
#: the modes chase the part (standardized ``‖β‖`` of 8–12 on the VerSe vertebral body)
#: and turn the prediction of the rest. Chosen on the 10 VerSe leave-one-out folds
#: (BENCHMARKS.md: 215–283 mm² there).
COMPLETE_NOISE_FACTOR = 160.0


def complete_noise_variance(model: ShapeModel) -> float:
    """The default noise variance of :func:`complete` for ``model`` (squared world units):
    ``COMPLETE_NOISE_FACTOR × the model's mean error variance`` (in the model's units). A
    model that represents its training shapes exactly (an error below 1e-9 of its mean
    variance per coordinate) or has no training shapes and no noise variance gets
    :func:`fit`'s 1. It costs one model build per training shape.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(10, seed=5)
    >>> sa.fitting.complete_noise_variance(sa.ShapeModel.build(pop.meshes[1:]))
    1.0
    """
    return _noise_variance_of(model, _model_error_variance(model))


def _noise_variance_of(model: ShapeModel, error_variance: NDArray[np.float64]) -> float:
    """:func:`complete_noise_variance` from the model's per-vertex error variance."""
    err = float(error_variance.mean())
    spread = float(np.sum(model.variance)) / model.mean.size
    return COMPLETE_NOISE_FACTOR * err if err > 1e-9 * spread else 1.0


def complete(
    model: ShapeModel,
    partial: Any,
    *,
    landmarks: Any = None,
    init: SimilarityTransform | None = None,
    pose: str | None = "rigid",
    regularization: float | None = None,
    trim: float = 0.95,
    blend: bool = True,
    **kwargs: Any,
) -> FitResult:
    """The whole shape from an observed part (a mesh patch, or points).

    The model is fitted to the part only (target → model matches, trimmed), the posterior
    predicts the rest, and (``blend``) a thin-plate warp fitted to the part's residuals makes
    the surface follow the data near it and fade to the prediction away from it — no seam.
    ``result.vertex_std`` says where the completion is uncertain.

    Parameters
    ----------
    model : ShapeModel
    partial : Mesh, trimesh.Trimesh or (M, 3) points
        The observed part (a mesh gives its vertices).
    landmarks, init, pose
        As :func:`fit`; the pose is rigid by default (a part alone constrains size poorly).
        ``pose=None`` keeps the pose of ``init``; ``pose_prior`` (passed to :func:`fit`)
        holds it near ``init`` within given deviations: use either for a part that does not
        fix the pose itself, given a reliable start (e.g. from landmarks). Over the 10 VerSe
        leave-one-out folds, the vertebral body alone gives 1.41 mm over the whole shape
        with the pose refined, 1.15 with ``pose_prior=(3, 2)`` about the 10 landmarks' pose
        and 1.09 with that pose kept (BENCHMARKS.md).
    regularization : float, optional
        Noise variance of a matched point (mm², squared world units). The default,
        :func:`complete_noise_variance`, is far above :func:`fit`'s 1 for a model with a
        real error (an atlas of real bones): :data:`COMPLETE_NOISE_FACTOR` × the model's own
        mean error variance, since the matches of one part are correlated, not independent,
        and a small value lets the modes chase the part and turn the prediction of the rest
        (VerSe: 215–283 mm²; the body alone 1.77 → 1.41 mm, the halves 0.90 → 0.83). The
        blend makes the surface follow the part anyway. A model that represents its
        training shapes exactly gets 1.
    trim : float
        Fraction of the part's matches kept (drops outliers, e.g. from another structure).
    blend : bool
        Apply the smooth local correction (else the posterior prediction alone).
    **kwargs
        Passed to :func:`fit`.

    Returns
    -------
    FitResult

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> pop = sa.synth.femur_population(10, seed=5)
    >>> model = sa.ShapeModel.build(pop.meshes[1:])
    >>> truth = pop.meshes[0]
    >>> part = truth.vertices[truth.vertices[:, 2] > truth.vertices[:, 2].mean()]
    >>> res = sa.complete(model, part, init=sa.SimilarityTransform.identity(3))
    >>> err = np.linalg.norm(res.vertices - truth.vertices, axis=1)
    >>> res.vertices.shape == truth.vertices.shape, bool(err.mean() < 2.0)
    (True, True)
    """
    pts = partial.vertices if (isinstance(partial, Mesh) or is_mesh_like(partial)) else partial
    pts = as_points(pts, "partial", dim=3, min_points=4)
    error_variance = None
    if regularization is None:
        # computed once: ``vertex_std`` needs it too
        error_variance = _model_error_variance(model)
        regularization = _noise_variance_of(model, error_variance)
    res = fit(
        model,
        pts,
        landmarks=landmarks,
        init=init,
        pose=pose,
        regularization=regularization,
        robust="trimmed",
        trim=trim,
        refine="rbf" if blend else None,
        **kwargs,
    )
    if error_variance is None:
        return res
    return replace(res, _error_variance=error_variance)
