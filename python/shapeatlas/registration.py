"""Rigid / similarity ICP and non-rigid template fitting (optimal-step non-rigid ICP)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._validation import as_array, as_points, check_positive_int, is_mesh_like
from .mesh import Mesh, as_mesh
from .procrustes import SimilarityTransform, procrustes

__all__ = ["icp", "nonrigid_icp", "DEFAULT_STIFFNESS"]

#: Default schedule of :func:`nonrigid_icp`: ``(stiffness, landmark weight, max iterations)``
#: per level. Stiffness is relative to the template's mean edge length (scale-free).
DEFAULT_STIFFNESS: tuple[tuple[float, float, int], ...] = (
    (50.0, 5.0, 6),
    (20.0, 3.0, 6),
    (5.0, 1.0, 6),
    (2.0, 0.5, 6),
    (0.5, 0.0, 6),
)


def icp(
    source_points: Any,
    target: Any,
    init: SimilarityTransform | None = None,
    scaling: bool = False,
    point_to_plane: bool = False,
    max_iterations: int = 50,
    trim: float | None = None,
    *,
    max_distance: float = np.inf,
    tolerance: float = 1e-10,
    target_normals: Any = None,
) -> tuple[SimilarityTransform, float]:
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
    max_iterations : int
    trim : float in (0, 1], optional
        Keep only this fraction of the matches (the closest) in each iteration.
    max_distance : float
        Ignore matches farther than this.
    tolerance : float
        Stop when the RMS changes by less than this fraction.

    Returns
    -------
    transform : SimilarityTransform
        Source → target; its ``rms`` is the final RMS distance of the kept matches.
    rms : float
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
    max_iterations = check_positive_int(max_iterations, "max_iterations")
    if trim is not None and not (0 < float(trim) <= 1):
        raise ValueError(f"Expected `trim` to be a fraction in (0, 1], got {trim}")
    r, s, t, rms, _it, _conv, _fit = _core.icp(
        src,
        mesh_core,
        tpts,
        tn,
        np.ascontiguousarray(t0.rotation),
        float(t0.scale),
        np.ascontiguousarray(t0.translation),
        bool(scaling),
        bool(point_to_plane),
        max_iterations,
        None if trim is None else float(trim),
        float(max_distance),
        float(tolerance),
    )
    tr = SimilarityTransform(r, s, t, rms)
    return tr, float(rms)


def _landmark_vertices(template: Mesh, landmarks: Any) -> NDArray[np.uint32]:
    """Template landmarks as vertex indices: given indices, or points snapped to the nearest
    template vertex of their closest surface point."""
    a = np.asarray(landmarks)
    if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
        if a.size and (a.min() < 0 or a.max() >= len(template.vertices)):
            raise ValueError(
                f"Expected `template_landmarks` to hold vertex indices in [0, "
                f"{len(template.vertices)}), got {a[(a < 0) | (a >= len(template.vertices))][0]}"
            )
        return a.astype(np.uint32)
    pts = as_points(landmarks, "template_landmarks", dim=3)
    cp = template.closest_points(pts)
    f = template.faces[cp.face_index]
    k = np.argmax(cp.barycentric, axis=1)
    return f[np.arange(len(f)), k].astype(np.uint32)


def nonrigid_icp(
    template: Any,
    target: Any,
    template_landmarks: Any = None,
    target_landmarks: Any = None,
    stiffness: Sequence[tuple[float, float, int]] = DEFAULT_STIFFNESS,
    landmark_weight: float | None = None,
    distance_threshold: float | None = None,
    normal_threshold: float = 60.0,
    exclude_boundary: bool = True,
    callback: Callable[[dict[str, Any]], Any] | None = None,
    *,
    align: bool = True,
    symmetric: bool = True,
    affine_iterations: int = 30,
    gamma: float = 1.0,
    tolerance: float = 1e-2,
) -> NDArray[np.float64]:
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
    template, target : Mesh or trimesh.Trimesh
    template_landmarks : (L, 3) points (snapped to the template) or (L,) vertex indices
    target_landmarks : (L, 3) points on the target
    stiffness : sequence of (stiffness, landmark weight, max iterations)
        The schedule (default :data:`DEFAULT_STIFFNESS`), relative to the template's mean edge
        length so it means the same in mm or m.
    landmark_weight : float, optional
        Multiplies the schedule's landmark weights.
    distance_threshold : float, optional
        World units; no limit by default.
    normal_threshold : float
        Degrees (>= 180: no normal test).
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
    affine_iterations : int
        Iterations of a global affine ICP (the limit of infinite stiffness) run before the
        first level, until it converges (0: none).
    gamma : float
        Weight of the translation part in the stiffness term.
    tolerance : float
        A level ends when the RMS vertex displacement of an iteration is below this fraction
        of the mean edge length.

    Returns
    -------
    (V, 3) float64
        The deformed template vertices (the template's faces still apply).
    """
    tm = as_mesh(template, "template")
    tg = as_mesh(target, "target")
    if len(tm.faces) > 1 and len(np.unique(tm.faces)) == 3 * len(tm.faces):
        raise ValueError(
            f"Expected `template` to be a connected surface, got {len(tm.faces)} triangles that "
            "share no vertex (a triangle soup, e.g. an STL read without merging: merge the "
            "duplicate vertices first, trimesh's `merge_vertices()`)"
        )
    if (template_landmarks is None) != (target_landmarks is None):
        raise ValueError("Expected both `template_landmarks` and `target_landmarks`, or neither")
    if template_landmarks is not None:
        lv = _landmark_vertices(tm, template_landmarks)
        lp = as_points(target_landmarks, "target_landmarks", dim=3)
        if lp.shape[0] != lv.shape[0]:
            raise ValueError(
                f"Expected `target_landmarks` to have shape ({lv.shape[0]}, 3) (one per template "
                f"landmark), got {lp.shape}"
            )
    else:
        lv = np.zeros(0, dtype=np.uint32)
        lp = np.zeros((0, 3))
    steps = as_array(stiffness, "stiffness")
    if steps.ndim != 2 or steps.shape[1] != 3 or steps.shape[0] == 0:
        raise ValueError(
            f"Expected `stiffness` to be a sequence of (stiffness, landmark weight, max "
            f"iterations), got shape {steps.shape}"
        )
    if (steps < 0).any():
        raise ValueError("Expected `stiffness` to hold non-negative values")
    steps = steps.copy()
    if landmark_weight is not None:
        steps[:, 1] *= float(landmark_weight)
    work = tm
    if align and len(lv) >= 3:
        t = procrustes(tm.vertices[lv], lp, scaling=True)
        work = Mesh(t.apply(tm.vertices), tm.faces)
    dist = np.inf if distance_threshold is None else float(distance_threshold)
    if not dist > 0:
        raise ValueError(f"Expected `distance_threshold` to be positive, got {distance_threshold}")
    verts, _iters, _stopped = _core.nonrigid_icp(
        work._core,
        tg._core,
        np.ascontiguousarray(lv, dtype=np.uint32),
        np.ascontiguousarray(lp),
        np.ascontiguousarray(steps),
        float(gamma),
        dist,
        float(normal_threshold),
        bool(exclude_boundary),
        bool(symmetric),
        int(affine_iterations),
        float(tolerance),
        callback,
    )
    return verts
