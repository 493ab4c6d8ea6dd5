"""Rigid / similarity ICP and non-rigid template fitting (optimal-step non-rigid ICP)."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._checks import as_array, as_points, check_positive_int, check_real, is_mesh_like
from ._core import ShapeatlasError
from .mesh import Mesh, MeshLike, as_mesh
from .procrustes import SimilarityTransform, procrustes
from .spatial import estimate_normals

__all__ = ["icp", "nonrigid_icp", "IcpResult", "NonrigidResult", "DEFAULT_STIFFNESS"]

#: Default schedule of :func:`nonrigid_icp` (the Rust core's): ``(stiffness, landmark weight,
#: max iterations)`` per level. Stiffness is relative to the template's mean edge length
#: (scale-free).
DEFAULT_STIFFNESS: tuple[tuple[float, float, int], ...] = tuple(
    (float(s), float(w), int(n)) for s, w, n in _core.nonrigid_default_schedule()
)


@dataclass(frozen=True)
class IcpResult:
    """Result of :func:`icp`; unpacks as ``transform, rms = icp(...)``.

    Attributes
    ----------
    transform : SimilarityTransform
        Source → target.
    rms : float
        RMS distance of the kept matches after the last iteration.
    iterations : int
        Iterations performed.
    converged : bool
        Whether the RMS change fell below ``tolerance`` (False: ``max_iterations`` ran out).
    fitness : float
        Fraction of the source points matched (kept) in the last iteration.
    """

    transform: SimilarityTransform
    rms: float
    iterations: int
    converged: bool
    fitness: float

    def __iter__(self) -> Iterator[Any]:
        return iter((self.transform, self.rms))


@dataclass(frozen=True)
class NonrigidResult:
    """Result of :func:`nonrigid_icp`; ``np.asarray(result)`` is ``result.vertices``.

    Attributes
    ----------
    vertices : (V, 3) float64
        The deformed template vertices (the template's faces still apply).
    iterations : int
        Iterations performed over all stiffness levels.
    converged : bool
        Whether the last level ended by its convergence test rather than its iteration cap.
    stopped : bool
        Whether the callback stopped the fit.
    mean_distance : float
        Mean distance of the matched template vertices to the target in the last iteration.
    matched : float
        Fraction of template vertices with a reliable match in the last iteration.
    """

    vertices: NDArray[np.float64]
    iterations: int
    converged: bool
    stopped: bool
    mean_distance: float
    matched: float

    def __array__(self, dtype: Any = None, copy: Any = None) -> NDArray[Any]:
        return self.vertices if dtype is None else self.vertices.astype(dtype)


def _opt_float(x: Any) -> float | None:
    """``None`` (the core's default) or a float."""
    return None if x is None else float(x)


def icp(
    source_points: Any,
    target: MeshLike | ArrayLike,
    init: SimilarityTransform | None = None,
    scaling: bool = False,
    point_to_plane: bool = False,
    max_iterations: int | None = None,
    trim: float | None = None,
    *,
    max_distance: float | None = None,
    tolerance: float | None = None,
    target_normals: Any = None,
) -> IcpResult:
    """Iterative closest point registration of points to a surface or a point cloud.

    Parameters
    ----------
    source_points : (n, 3) array_like or mesh (its vertices)
    target : Mesh, trimesh.Trimesh, or (m, 3) points
        Closest points on the surface, or nearest points of the cloud.
    init : SimilarityTransform, optional
        Initial transform (identity).
    scaling : bool
        Also fit an isotropic scale.
    point_to_plane : bool
        Minimize distances along the target normals (face normals of a mesh; for a cloud,
        ``target_normals`` or normals estimated from 10 neighbours). Converges in far fewer
        iterations than point-to-point from a close start; with ``scaling`` it needs a close
        start (far away it can shrink the source), so point-to-point is the safer choice
        there.
    max_iterations : int, optional
        Default: the core's (50).
    trim : float in (0, 1], optional
        Keep only this fraction of the matches (the closest) in each iteration.
    max_distance : float, optional
        Ignore matches farther than this (default: no limit).
    tolerance : float, optional
        Stop when the RMS changes by less than this fraction (default: the core's, 1e-10).

    Returns
    -------
    IcpResult
        ``transform`` (source → target; its ``rms`` is the final RMS distance of the kept
        matches), ``rms``, ``iterations``, ``converged``, ``fitness``; unpacks as
        ``transform, rms``.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> femur = sa.Mesh(*sa.synth.femur_template(5.0))
    >>> res = sa.icp(femur.vertices + [1.0, -0.5, 0.25], femur, point_to_plane=True)
    >>> bool(res.converged and res.rms < 1e-9), res.iterations, res.fitness
    (True, 2, 1.0)
    >>> transform, rms = res
    """
    src = as_points(source_points, "source_points", dim=3, min_points=3)
    mesh_core = None
    tpts = None
    tn = None
    if isinstance(target, Mesh) or is_mesh_like(target):
        mesh_core = as_mesh(target, "target")._core
    else:
        tpts = as_points(target, "target", dim=3, min_points=1)
        if target_normals is not None:
            tn = as_points(target_normals, "target_normals", dim=3, n=tpts.shape[0])
    t0 = SimilarityTransform.identity(3) if init is None else init
    if not isinstance(t0, SimilarityTransform) or t0.dim != 3:
        raise TypeError("Expected `init` to be a 3D shapeatlas.SimilarityTransform")
    if max_iterations is not None:
        max_iterations = check_positive_int(max_iterations, "max_iterations")
    if trim is not None and not (0 < float(trim) <= 1):
        raise ShapeatlasError(f"Expected `trim` to be a fraction in (0, 1], got {trim}")
    r, s, t, rms, iterations, converged, fitness = _core.icp(
        src,
        target_mesh=mesh_core,
        target_points=tpts,
        target_normals=tn,
        init_rotation=np.ascontiguousarray(t0.rotation),
        init_scale=float(t0.scale),
        init_translation=np.ascontiguousarray(t0.translation),
        scaling=bool(scaling),
        point_to_plane=bool(point_to_plane),
        max_iterations=max_iterations,
        trim=None if trim is None else float(trim),
        max_distance=_opt_float(max_distance),
        tolerance=_opt_float(tolerance),
    )
    tr = SimilarityTransform(r, s, t, rms)
    return IcpResult(tr, float(rms), int(iterations), bool(converged), float(fitness))


def _landmark_vertices(template: Mesh, landmarks: Any) -> NDArray[np.uint32]:
    """Template landmarks as vertex indices: given indices, or points snapped to the nearest
    template vertex of their closest surface point."""
    a = np.asarray(landmarks)
    if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
        if a.size and (a.min() < 0 or a.max() >= len(template.vertices)):
            raise ShapeatlasError(
                f"Expected `template_landmarks` to hold vertex indices in [0, "
                f"{len(template.vertices)}), got {a[(a < 0) | (a >= len(template.vertices))][0]}"
            )
        return a.astype(np.uint32)
    pts = as_points(landmarks, "template_landmarks", dim=3)
    cp = template.closest_points(pts)
    f = template.faces[cp.face_index]
    k = np.argmax(cp.barycentric, axis=1)
    return f[np.arange(len(f)), k].astype(np.uint32)


def _schedule_of(stiffness: Any) -> NDArray[np.float64]:
    """A non-rigid ICP schedule as an ``(L, 3)`` float64 array of ``(stiffness, landmark
    weight, max iterations)`` rows, checked (at least one level, non-negative values).

    Examples
    --------
    >>> from shapeatlas.registration import _schedule_of
    >>> _schedule_of([(50, 5, 6), (2, 0, 6)]).shape
    (2, 3)
    """
    steps = as_array(stiffness, "stiffness")
    if steps.ndim != 2 or steps.shape[1] != 3 or steps.shape[0] == 0:
        raise ShapeatlasError(
            f"Expected `stiffness` to be a sequence of (stiffness, landmark weight, max "
            f"iterations), got shape {steps.shape}"
        )
    if (steps < 0).any():
        raise ShapeatlasError("Expected `stiffness` to hold non-negative values")
    return steps.copy()


def nonrigid_icp(
    template: MeshLike,
    target: MeshLike | ArrayLike,
    template_landmarks: Any = None,
    target_landmarks: Any = None,
    stiffness: Sequence[tuple[float, float, int]] = DEFAULT_STIFFNESS,
    landmark_weight: float | None = None,
    distance_threshold: float | None = None,
    normal_threshold: float | None = None,
    exclude_boundary: bool = True,
    callback: Callable[[dict[str, Any]], Any] | None = None,
    *,
    align: bool = True,
    symmetric: bool = True,
    symmetric_cell: float = 0.0,
    affine_iterations: int | None = None,
    gamma: float | None = None,
    tolerance: float | None = None,
    target_normals: Any = None,
) -> NonrigidResult:
    """Fit a template mesh to a target surface with per-vertex affine transforms.

    The energy of Allen, Curless & Popović (2003) — data term (closest target points), stiffness
    over the template's edges, landmark term — minimized the optimal-step way of Amberg et al.
    (2007): for each level of the stiffness schedule, correspondences and the exact minimizer
    (a sparse least-squares problem, faer's Cholesky) alternate until the template stops
    moving. Matches get weight 0 when farther than ``distance_threshold``, when the normals
    differ by more than ``normal_threshold`` degrees, or (``exclude_boundary``) when they lie on
    the target's boundary.

    Parameters
    ----------
    template : Mesh or trimesh.Trimesh
    target : Mesh, trimesh.Trimesh, or (n, 3) ndarray
        A surface, or a point cloud (nearest points, the normals of ``target_normals``, no
        boundary).
    template_landmarks : (L, 3) points (snapped to the template) or (L,) vertex indices
    target_landmarks : (L, 3) points on the target
    stiffness : sequence of (stiffness, landmark weight, max iterations)
        The schedule (default :data:`DEFAULT_STIFFNESS`), relative to the template's mean edge
        length so it means the same in mm or m.
    landmark_weight : float, optional
        Multiplies the schedule's landmark weights.
    distance_threshold : float, optional
        World units; no limit by default.
    normal_threshold : float, optional
        Degrees (>= 180: no normal test); default: the core's, 60.
    exclude_boundary : bool
    callback : callable, optional
        Called after each iteration with a dict ``step, iteration, stiffness, mean_distance,
        matched``; returning ``False`` stops the fit.
    align : bool
        With landmarks, first move the template by the similarity that best maps its
        landmarks onto the target's.
    symmetric : bool
        Also pull each target vertex's closest template vertex towards it (weighted so both
        directions count equally), so that parts of the target far from every template vertex
        get covered.
    symmetric_cell : float
        With ``symmetric``, the target's vertices are binned in cubes of this side (in mean
        template edge lengths) and the vertices of a cube pull as one (their count, at their
        centroid, with their mean normal). 0 (the default): every vertex pulls on its own.
        For a target far denser than the template (a depth scan): 0.5 makes the symmetric
        term several times cheaper (:func:`shapeatlas.body.fit` uses it).
    affine_iterations : int, optional
        Iterations of a global affine ICP (the limit of infinite stiffness) run before the
        first level, until it converges (0: none); default: the core's, 30.
    gamma : float, optional
        Weight of the translation part in the stiffness term (default: the core's, 1).
    target_normals : (n, 3) array_like, optional
        Outward unit normals of a point-cloud target (default: estimated from 10 neighbours
        and turned away from the cloud's centroid, which suits a convex-ish object only:
        pass them, e.g. turned towards the sensor).
    tolerance : float, optional
        A level ends when the RMS vertex displacement of an iteration is below this fraction
        of the mean edge length (default: the core's, 0.01).

    Returns
    -------
    NonrigidResult
        ``vertices (V, 3)`` (the deformed template; its faces still apply), ``iterations``,
        ``converged``, ``stopped``, ``mean_distance``, ``matched``.

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> template = trimesh.creation.icosphere(3, radius=10.0)
    >>> target = template.copy()
    >>> target.vertices *= [1.2, 1.0, 0.8]
    >>> res = sa.nonrigid_icp(template, target)
    >>> bool(res.mean_distance < 0.1), res.vertices.shape
    (True, (642, 3))
    """
    tm = as_mesh(template, "template")
    if isinstance(target, (np.ndarray, list)):  # a point cloud ((vertices, faces) is a mesh)
        tp = as_points(target, "target", dim=3)
        if target_normals is None:
            tn = estimate_normals(tp, outward_from=tp.mean(axis=0))
        else:
            tn = as_points(target_normals, "target_normals", dim=3, n=tp.shape[0])
            tn = tn / np.maximum(np.linalg.norm(tn, axis=1, keepdims=True), 1e-300)
        target_arg: Any = np.ascontiguousarray(tp)
        normals_arg: Any = np.ascontiguousarray(tn)
    else:
        if target_normals is not None:
            raise ShapeatlasError(
                "Expected `target_normals` only with a point-cloud target, got a mesh target"
            )
        target_arg = as_mesh(target, "target")._core
        normals_arg = None
    if len(tm.faces) > 1 and len(np.unique(tm.faces)) == 3 * len(tm.faces):
        raise ShapeatlasError(
            f"Expected `template` to be a connected surface, got {len(tm.faces)} triangles that "
            "share no vertex (a triangle soup, e.g. an STL read without merging: merge the "
            "duplicate vertices first, trimesh's `merge_vertices()`)"
        )
    if (template_landmarks is None) != (target_landmarks is None):
        raise ShapeatlasError(
            "Expected both `template_landmarks` and `target_landmarks`, or neither"
        )
    if template_landmarks is not None:
        lv = _landmark_vertices(tm, template_landmarks)
        lp = as_points(target_landmarks, "target_landmarks", dim=3)
        if lp.shape[0] != lv.shape[0]:
            raise ShapeatlasError(
                f"Expected `target_landmarks` to have shape ({lv.shape[0]}, 3) (one per template "
                f"landmark), got {lp.shape}"
            )
    else:
        lv = np.zeros(0, dtype=np.uint32)
        lp = np.zeros((0, 3))
    steps = _schedule_of(stiffness)
    if landmark_weight is not None:
        lw = check_real(landmark_weight, "landmark_weight")
        if lw < 0:
            raise ShapeatlasError(
                f"Expected `landmark_weight` to be a finite non-negative number, got {lw}"
            )
        steps[:, 1] *= lw
    if affine_iterations is not None:
        affine_iterations = check_positive_int(affine_iterations, "affine_iterations", minimum=0)
    work = tm
    if align and len(lv) >= 3:
        t = procrustes(tm.vertices[lv], lp, scaling=True)
        work = tm.with_vertices(t.apply(tm.vertices))
    dist = np.inf if distance_threshold is None else float(distance_threshold)
    if not dist > 0:
        raise ShapeatlasError(
            f"Expected `distance_threshold` to be positive, got {distance_threshold}"
        )
    verts, iterations, stopped, converged, mean_distance, matched = _core.nonrigid_icp(
        work._core,
        target_arg,
        target_normals=normals_arg,
        template_landmarks=np.ascontiguousarray(lv, dtype=np.uint32),
        target_landmarks=np.ascontiguousarray(lp),
        stiffness=[(float(a), float(b), int(c)) for a, b, c in steps],
        gamma=_opt_float(gamma),
        distance_threshold=dist,
        normal_threshold=_opt_float(normal_threshold),
        exclude_boundary=bool(exclude_boundary),
        symmetric=bool(symmetric),
        symmetric_cell=check_real(symmetric_cell, "symmetric_cell"),
        affine_iterations=None if affine_iterations is None else int(affine_iterations),
        tolerance=_opt_float(tolerance),
        callback=callback,
    )
    return NonrigidResult(
        verts, int(iterations), bool(converged), bool(stopped), float(mean_distance), float(matched)
    )
