"""Template fitting to depth scans (seed 001 §3.2): skeleton-driven initialization, the Allen
energy minimized by non-rigid ICP, and Loop subdivision of the result."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .._checks import as_points, check_real
from .._core import ShapeatlasError
from ..mesh import Mesh, MeshLike, as_mesh, is_mesh_like
from ..procrustes import procrustes
from ..registration import DEFAULT_STIFFNESS, _schedule_of, nonrigid_icp
from ..spatial import estimate_normals
from .skeleton import SMPL_N_VERTICES, Skeleton, _as_skeleton

__all__ = [
    "REINITIALIZE_STIFFNESS",
    "COARSE_STIFFNESS",
    "SYMMETRIC_CELL",
    "BodyFit",
    "Stage",
    "fit",
]

_COS_MATCH = float(np.cos(np.deg2rad(60.0)))

REINITIALIZE_STIFFNESS = ((50.0, 0.0, 3), (20.0, 0.0, 3), (5.0, 0.0, 3))
"""The short non-rigid schedule of each re-initialization round of :func:`fit`."""

#: With ``coarse``, the leading levels of the schedule with at least this stiffness (smooth
#: deformations) run on the coarse template (never the last level).
COARSE_STIFFNESS = 2.0
#: The symmetric term's bins (:func:`shapeatlas.nonrigid_icp`'s ``symmetric_cell``, in mean
#: template edge lengths): a scan's ~100k points pull as ~20–40k bins. On issue 12's posed
#: scan the symmetric term's time falls 3–6× and the errors move from 1.48 to 1.52 mm
#: (surface) and 13.5 to 13.7 mm (vertex correspondence).
SYMMETRIC_CELL = 0.5
#: Triangles of the SMPL template.
SMPL_N_FACES = 13776


class _Coarse:
    """The coarse mesh of the SMPL topology (``smpl_coarse.npz``, made by
    ``tools/make_smpl_coarse.py``): 3,002 vertices, each a barycentric combination of three
    SMPL vertices, and the way back (each SMPL vertex from three coarse ones)."""

    def __init__(self) -> None:
        with np.load(Path(__file__).with_name("smpl_coarse.npz"), allow_pickle=False) as z:
            self.faces = z["coarse_faces"].astype(np.int64)
            self._down = (z["coarse_vertices"].astype(np.int64), z["coarse_weights"].astype(float))
            self._up = (z["fine_vertices"].astype(np.int64), z["fine_weights"].astype(float))
        # the coarse faces on the first vertices given: later meshes share its topology
        self._base: Mesh | None = None

    def mesh(self, vertices: NDArray[np.float64]) -> Mesh:
        """The coarse mesh on ``vertices (C, 3)``."""
        if self._base is None:
            self._base = Mesh(vertices, self.faces)
            return self._base
        return self._base.with_vertices(vertices)

    def fits(self, faces: NDArray[np.int64]) -> bool:
        """Whether ``faces`` (F, 3) are the SMPL template's: their count, and every triangle the
        coarse vertices are placed on is one of them."""
        if len(faces) != SMPL_N_FACES:
            return False

        def keys(tri: NDArray[np.int64]) -> NDArray[np.int64]:
            # each triangle as one integer, its vertex indices sorted
            t = np.sort(np.asarray(tri, dtype=np.int64), axis=1)
            return (t[:, 0] * SMPL_N_VERTICES + t[:, 1]) * SMPL_N_VERTICES + t[:, 2]

        return bool(np.isin(keys(self._down[0]), keys(faces)).all())

    def down(self, vertices: NDArray[np.float64]) -> NDArray[np.float64]:
        """(C, 3): the coarse vertices of a mesh with the SMPL topology, ``vertices (6890, 3)``."""
        idx, w = self._down
        return np.einsum("nk,nkd->nd", w, vertices[idx])

    def up(self, displacement: NDArray[np.float64]) -> NDArray[np.float64]:
        """(6890, 3): the coarse vertices' ``displacement (C, 3)`` carried to the SMPL ones."""
        idx, w = self._up
        return np.einsum("nk,nkd->nd", w, displacement[idx])


@lru_cache(maxsize=1)
def _smpl_coarse() -> _Coarse:
    return _Coarse()


@dataclass(frozen=True, eq=False)
class Stage:
    """One stage of :func:`fit`: its wall time, and the distances of its surface to the scan
    (world units), computed on first access (they cost as much as a fit iteration or more,
    and are not part of the fit).

    Attributes
    ----------
    name : str
        ``"initial"`` (the skeleton-driven, or similarity, initialization),
        ``"reinitialized"`` (after the re-initialization rounds), ``"nonrigid"`` or
        ``"subdivided"``.
    seconds : float
        Wall time of the stage.
    surface : Mesh
        The stage's surface.
    """

    name: str
    seconds: float
    surface: Mesh = field(repr=False)
    _scan: _Scan = field(repr=False)
    _threshold: float = field(repr=False)

    @cached_property
    def _distances(self) -> tuple[float, float, float]:
        scan, surface = self._scan, self.surface
        back = surface.closest_points(scan.points).distance
        fwd, scan_normals = scan.matches(np.asarray(surface.vertices))
        facing = np.einsum("ij,ij->i", scan_normals, surface.vertex_normals)
        ok = (fwd <= self._threshold) & (facing > _COS_MATCH)
        return (
            float(back.mean()),
            float(fwd[ok].mean()) if ok.any() else float("nan"),
            float(ok.mean()),
        )

    @property
    def scan_to_surface(self) -> float:
        """Mean distance of the scan's vertices to the stage's surface (every measurement
        counts: the one-sided error of a partial scan)."""
        return self._distances[0]

    @property
    def surface_to_scan(self) -> float:
        """Mean distance to the scan of the surface's matched vertices (NaN if none is)."""
        return self._distances[1]

    @property
    def matched(self) -> float:
        """Fraction of the surface's vertices matched to the scan: within
        ``distance_threshold`` and facing the same way (normals less than 60° apart), as
        non-rigid ICP matches them (the side the sensors did not see is not matched)."""
        return self._distances[2]


@dataclass(frozen=True, eq=False)
class BodyFit:
    """Result of :func:`fit`.

    Attributes
    ----------
    vertices : (N, 3) float64
        The final surface (Loop-subdivided ``subdivide`` times; its first ``V`` vertices are
        the template's, moved).
    faces : (F, 3) int64
    fitted : Mesh
        The fit at the template's resolution (vertex ``i`` ↔ template vertex ``i``).
    initial : Mesh
        The template after the initialization, before the non-rigid stage.
    skeleton : Skeleton
        The fitted body's joints (the template skeleton's rings on ``fitted``, or the scan's
        joints for a skeleton without rings).
    stages : tuple of Stage
        Their distances to the scan are computed when first read.
    seconds : float
        Total wall time (without the stages' distances).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    fitted: Mesh
    initial: Mesh
    skeleton: Skeleton
    stages: tuple[Stage, ...]
    seconds: float

    @property
    def mesh(self) -> Mesh:
        """The final surface as a :class:`~shapeatlas.Mesh`."""
        return Mesh(self.vertices, self.faces)

    def stage(self, name: str) -> Stage:
        """The :class:`Stage` called ``name``."""
        for s in self.stages:
            if s.name == name:
                return s
        raise ShapeatlasError(
            f"Expected a stage among {[s.name for s in self.stages]}, got {name!r}"
        )


class _Scan:
    """A scan as a surface, or as points with outward normals."""

    def __init__(self, scan: Any, skeleton: Skeleton, normals: Any) -> None:
        self.mesh: Mesh | None = None
        if isinstance(scan, Mesh) or is_mesh_like(scan) or isinstance(scan, tuple):
            if normals is not None:
                raise ShapeatlasError("Expected `scan_normals` only with a point-cloud scan")
            self.mesh = as_mesh(scan, "scan")
            self.points = np.asarray(self.mesh.vertices)
            self.normals = None
        elif isinstance(scan, (np.ndarray, list)):
            self.points = as_points(scan, "scan", dim=3, min_points=10)
            if normals is None:
                # outwards: away from the nearest bone of the sensor's skeleton (inside the body)
                self.normals = estimate_normals(
                    self.points, outward_from=_nearest_on_bones(self.points, skeleton)
                )
            else:
                n = as_points(normals, "scan_normals", dim=3, n=len(self.points))
                self.normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            self._tree = cKDTree(self.points)
        else:
            raise TypeError(
                "Expected `scan` to be a triangulated scan (a shapeatlas.Mesh, a trimesh.Trimesh "
                f"or (vertices, faces)) or (N, 3) points, got {type(scan).__name__}"
            )

    @property
    def target(self) -> Any:
        return self.mesh if self.mesh is not None else self.points

    def matches(
        self, query: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Distance to the scan and the scan's normal there, per query point."""
        if self.mesh is not None:
            near = self.mesh.closest_points(query)
            return near.distance, self.mesh.face_normals[near.face_index]
        assert self.normals is not None
        d, j = self._tree.query(query, workers=-1)
        return d, self.normals[j]


def _nearest_on_bones(points: NDArray[np.float64], skeleton: Skeleton) -> NDArray[np.float64]:
    """(N, 3) the closest point of the skeleton's bones (segments) to each point."""
    b = skeleton.bones
    a, c = skeleton.joints[b[:, 0]], skeleton.joints[b[:, 1]]
    best = np.full(len(points), np.inf)
    out = np.zeros_like(points)
    for h, t in zip(a, c, strict=True):
        d = t - h
        u = np.clip((points - h) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        q = h + u[:, None] * d
        dist = np.linalg.norm(points - q, axis=1)
        closer = dist < best
        best[closer], out[closer] = dist[closer], q[closer]
    return out


def _stage(name: str, t0: float, surface: Mesh, scan: _Scan, threshold: float) -> Stage:
    return Stage(name, time.perf_counter() - t0, surface, scan, threshold)


def _markers(
    template_skeleton: Skeleton, scan_skeleton: Skeleton, start: Mesh
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The marker term of the Allen energy: the ring vertices of each joint, pulled so that
    their centroid lands on the scan's joint (their shape around it kept as initialized)."""
    if template_skeleton.rings is None:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    idx, pts = [], []
    v = start.vertices
    for r, target in zip(template_skeleton.rings, scan_skeleton.joints, strict=True):
        idx.append(r)
        pts.append(v[r] + (target - v[r].mean(axis=0)))
    return np.concatenate(idx), np.concatenate(pts)


def fit(
    template: MeshLike,
    scan: Any,
    template_skeleton: Skeleton,
    scan_skeleton: Skeleton,
    *,
    initialize: bool = True,
    weights: Any = None,
    stiffness: Sequence[tuple[float, float, int]] = DEFAULT_STIFFNESS,
    marker_weight: float = 0.0,
    reinitialize: int = 2,
    distance_threshold: float | None = None,
    normal_threshold: float | None = None,
    subdivide: int = 1,
    scan_normals: Any = None,
    coarse: bool | None = None,
) -> BodyFit:
    """Fit a template body to a depth scan (seed 001, after Allen et al. 2003).

    1. **Initialization.** Each bone of ``template_skeleton`` is mapped onto the same bone of
       ``scan_skeleton`` (rotation, translation, scale along the bone: the seed's eqs 5–10,
       :meth:`Skeleton.bone_transforms`) and the template is carried by the blend of those
       maps with its skinning weights (:meth:`Skeleton.deform`). With ``initialize=False`` the
       template is only moved by the similarity that best maps its joints onto the scan's.
       **Re-initialization** (``reinitialize`` rounds, for skeletons defined by rings): a short
       non-rigid fit (:data:`REINITIALIZE_STIFFNESS`), the joints measured on it (its rings'
       centroids), and the initialization redone from those. A sensor's joints are a few
       centimetres off (Kinect: σ ≈ 2 cm), which turns the short bones of the hands and feet
       by tens of degrees; the joints of a fitted surface are better (on the posed SMPL woman
       scanned front and back: 26 mm off for the sensor's, 8 mm after two rounds), and the
       vertex correspondence with them (18.5 → 13.3 mm).
    2. **Non-rigid ICP** (:func:`shapeatlas.nonrigid_icp`): the data term on the scan (matches
       farther than ``distance_threshold``, on the scan's boundary or with normals more than
       ``normal_threshold`` apart get weight 0, so the side no sensor saw is left to the
       stiffness term), the stiffness schedule, and optionally the joints as markers (each
       joint's ring of template vertices pulled towards the joint, with the schedule's
       landmark weights times ``marker_weight``).
       By default for an SMPL template without markers (``coarse``), the
       re-initialization rounds and the leading schedule levels of
       stiffness at least :data:`COARSE_STIFFNESS` run on a coarse mesh of the SMPL topology
       (3,002 vertices, quadric decimation of the male template, shipped as barycentric
       maps), whose displacements are carried back to the template's vertices; the other
       levels run on the template itself (with the default schedule: stiffness 50, 20, 5
       and 2 coarse, 0.5 on the template). On issue 12's posed scan (2 cores): the whole fit
       4.5–4.8 → 1.7–2.0 s at about the same errors (surface 1.44 → 1.37 mm, correspondence
       13.3 → 13.9 mm; BENCHMARKS.md).
    3. **Loop subdivision** of the result, ``subdivide`` times (the seed raises the
       resolution of the fitted model; it uses Catmull–Clark, the triangle meshes here Loop).

    Parameters
    ----------
    template : Mesh or trimesh.Trimesh
        The template body, e.g. the SMPL male template.
    scan : Mesh, trimesh.Trimesh or (N, 3) points
        The scan in the sensor frame: triangulated (:meth:`DepthCamera.mesh`,
        :func:`scan_mesh`; its outline and holes are then left out of the data term), or its
        points (:func:`merge_scans`), matched to their nearest point.
    template_skeleton : Skeleton
        The template's skeleton (e.g. ``Skeleton.smpl(template)``).
    scan_skeleton : Skeleton
        The sensor's joints, same names and tree.
    initialize : bool
        Use the skeleton-driven initialization (step 1).
    weights : (V, B) array_like, optional
        Skinning weights of the template (default :meth:`Skeleton.weights`).
    stiffness : sequence of (stiffness, landmark weight, iterations)
        The non-rigid ICP schedule.
    marker_weight : float
        Multiplies the schedule's landmark weights for the joint markers (0, the default: no
        markers). Markers help with accurate joints; with a Kinect's (σ = 2 cm) they pull
        the fit off (correspondence 18.1 instead of 14.6 mm in the test above), so they are
        off unless asked for.
    reinitialize : int
        Re-initialization rounds (0: the seed's single initialization).
    distance_threshold : float, optional
        World units; default 5 % of the template's bounding-box diagonal.
    normal_threshold : float, optional
        Degrees (default the core's, 60).
    subdivide : int
        Loop subdivision steps of the result (0: none).
    scan_normals : (N, 3) array_like, optional
        Outward normals of a point scan (default: estimated from 10 neighbours and turned
        away from the nearest bone of ``scan_skeleton``).
    coarse : bool, optional
        Run the smooth levels on the coarse SMPL mesh (see step 2). Default: when the
        template is the SMPL template's topology (its 6,890 vertices and 13,776 triangles, not
        subdivided) and no markers are used; ``True`` requires that.

    Returns
    -------
    BodyFit
    """
    t_start = time.perf_counter()
    m = as_mesh(template, "template")
    ts = _as_skeleton(template_skeleton, "template_skeleton")
    ss = _as_skeleton(scan_skeleton, "scan_skeleton")
    ts.check_matches(ss)
    s = _Scan(scan, ss, scan_normals)
    mw = check_real(marker_weight, "marker_weight")
    if not mw >= 0:
        raise ShapeatlasError(f"Expected `marker_weight` to be >= 0, got {marker_weight}")
    if isinstance(subdivide, bool) or not isinstance(subdivide, (int, np.integer)):
        raise TypeError(f"Expected `subdivide` to be an int, got {type(subdivide).__name__}")
    if isinstance(reinitialize, bool) or not isinstance(reinitialize, (int, np.integer)):
        raise TypeError(f"Expected `reinitialize` to be an int, got {type(reinitialize).__name__}")
    if not 0 <= reinitialize <= 10:
        raise ShapeatlasError(f"Expected `reinitialize` in [0, 10], got {reinitialize}")
    if not 0 <= subdivide <= 3:
        raise ShapeatlasError(f"Expected `subdivide` in [0, 3], got {subdivide}")
    if distance_threshold is None:
        dt = 0.05 * float(np.linalg.norm(np.ptp(m.vertices, axis=0)))
    else:
        dt = check_real(distance_threshold, "distance_threshold")
        if not dt > 0:
            raise ShapeatlasError(
                f"Expected `distance_threshold` to be positive, got {distance_threshold}"
            )
    schedule = _schedule_of(stiffness)
    if coarse is not None and not isinstance(coarse, (bool, np.bool_)):
        raise TypeError(f"Expected `coarse` to be a bool or None, got {type(coarse).__name__}")
    smpl = (
        coarse is not False
        and len(m.vertices) == SMPL_N_VERTICES
        and _smpl_coarse().fits(np.asarray(m.faces))
    )
    if coarse and not (smpl and mw == 0):
        raise ShapeatlasError(
            f"Expected a `template` with the SMPL template's topology ({SMPL_N_VERTICES} "
            f"vertices and {SMPL_N_FACES} triangles, not subdivided) and no markers "
            f"(marker_weight=0) for coarse=True, got {len(m.vertices)} vertices, "
            f"{len(m.faces)} triangles and marker_weight={marker_weight}"
        )
    use_coarse = bool(smpl and mw == 0)
    stages = []

    def nonrigid(
        start: Mesh, joints: Skeleton, schedule: Any, on_coarse: bool = False, affine: bool = True
    ) -> Mesh:
        idx, pts = _markers(ts, joints, start)
        use_markers = mw > 0 and len(idx) > 0
        c = _smpl_coarse() if on_coarse else None
        mesh = start if c is None else c.mesh(c.down(np.asarray(start.vertices)))
        res = nonrigid_icp(
            mesh,
            s.target,
            idx if use_markers else None,
            pts if use_markers else None,
            stiffness=schedule,
            landmark_weight=mw if use_markers else None,
            distance_threshold=dt,
            normal_threshold=normal_threshold,
            align=False,
            symmetric=True,
            symmetric_cell=SYMMETRIC_CELL,
            affine_iterations=None if (affine and not initialize) else 0,
            target_normals=s.normals,
        )
        if c is not None:
            moved = np.asarray(res.vertices) - np.asarray(mesh.vertices)
            return m.with_vertices(np.asarray(start.vertices) + c.up(moved))
        return m.with_vertices(res.vertices)

    t0 = time.perf_counter()
    if initialize:
        w = ts.weights(m) if weights is None else ts._check_weights(weights, m)
        start = ts.deform(m, ss, weights=w)
    else:
        sim = procrustes(ts.joints, ss.joints)
        start = m.with_vertices(sim.apply(m.vertices))
    stages.append(_stage("initial", t0, start, s, dt))

    rounds = reinitialize if (initialize and ts.rings is not None) else 0
    if rounds:
        t0 = time.perf_counter()
        joints = ss
        for _ in range(rounds):
            joints = ts.at(nonrigid(start, joints, REINITIALIZE_STIFFNESS, on_coarse=use_coarse))
            start = ts.deform(m, joints, weights=w)
        stages.append(_stage("reinitialized", t0, start, s, dt))
    else:
        joints = ss

    t0 = time.perf_counter()
    n_coarse = 0
    if use_coarse:
        while n_coarse < len(schedule) - 1 and schedule[n_coarse][0] >= COARSE_STIFFNESS:
            n_coarse += 1
    fitted = start
    if n_coarse:
        fitted = nonrigid(fitted, joints, schedule[:n_coarse], on_coarse=True)
    fitted = nonrigid(fitted, joints, schedule[n_coarse:], affine=n_coarse == 0)
    stages.append(_stage("nonrigid", t0, fitted, s, dt))

    final = fitted
    if subdivide:
        t0 = time.perf_counter()
        final = fitted.subdivide(int(subdivide))
        stages.append(_stage("subdivided", t0, final, s, dt))
    skeleton = ts.at(fitted) if ts.rings is not None else ss
    return BodyFit(
        np.asarray(final.vertices),
        np.asarray(final.faces),
        fitted,
        start,
        skeleton,
        tuple(stages),
        time.perf_counter() - t_start,
    )
