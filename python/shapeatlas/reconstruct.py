"""Reconstruction of a bone from calibrated X-ray images with its statistical shape model:
contour extraction guided by the model's projected silhouette (loopy belief propagation,
Dong et al. §V.B), triangulation of landmarks clicked on several views, and contour-based
non-rigid 2D/3D registration (Zheng & Nolte 2006; Dong et al., Algorithms 2 and 3).

The work runs in Rust (``shapeatlas._core``); this module checks the inputs once and wraps
the results.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_points, check_positive_int, check_real
from ._core import ShapeatlasError
from .mesh import Mesh
from .model import ShapeModel, check_surface_model
from .procrustes import SimilarityTransform, procrustes
from .xray import Contour, View, project_mask

__all__ = [
    "ExtractedContour",
    "XrayReconstruction",
    "extract_contour",
    "triangulate",
    "initialize_from_landmarks",
    "reconstruct_from_xrays",
    "read_image",
]

_POLARITIES = ("bright", "dark", "any")


@dataclass(frozen=True)
class ExtractedContour:
    """A contour extracted from an image along a template (the model's projected silhouette).

    Attributes
    ----------
    points : (M, 2) float64
        Extracted pixels (u = column, v = row), one per node.
    template : (M, 2) float64
        The template node each was searched from (a projected mesh vertex).
    normals : (M, 2) float64
        The template's unit normal at each node, pointing away from the bone.
    offsets : (M,) float64
        Signed offset of each extracted point along its normal (pixels).
    vertices : (M,) int64
        Mesh vertex of each node (the 2D–3D link).
    contour : (M,) int64
        Index of the template contour each node belongs to.
    confidence : (M,) float64
        Edge strength at the extracted point relative to the strongest candidate edge, in
        ``[0, 1]`` (0: no edge of the expected polarity there).
    """

    points: NDArray[np.float64]
    template: NDArray[np.float64]
    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    vertices: NDArray[np.int64]
    contour: NDArray[np.int64]
    confidence: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.points.shape[0])


def _image(image: Any, name: str, view: View | None = None) -> NDArray[np.float64]:
    img = as_array(image, name)
    if img.ndim != 2:
        raise ShapeatlasError(f"Expected `{name}` to be a 2D image (H, W), got shape {img.shape}")
    if view is not None and img.shape != view.shape:
        raise ShapeatlasError(
            f"Expected `{name}` to have shape {view.shape} (its view's height, width), got "
            f"{img.shape}"
        )
    return img


def _extract_kwargs(
    n_nodes: Any, search: Any, step: Any, smoothness: Any, polarity: Any, sweeps: Any
) -> dict[str, Any]:
    if polarity not in _POLARITIES:
        raise ShapeatlasError(
            f"Expected `polarity` to be 'bright', 'dark' or 'any', got {polarity!r}"
        )
    return {
        "n_nodes": check_positive_int(n_nodes, "n_nodes", minimum=3),
        "search": check_real(search, "search"),
        "step": check_real(step, "step"),
        "smoothness": check_real(smoothness, "smoothness"),
        "polarity": polarity,
        "sweeps": check_positive_int(sweeps, "sweeps"),
    }


def _extracted(d: dict[str, Any]) -> ExtractedContour:
    return ExtractedContour(**d)


def extract_contour(
    image: Any,
    view: View,
    contour: Contour | list[Contour],
    *,
    n_nodes: int = 200,
    search: float = 15.0,
    step: float = 1.0,
    smoothness: float = 0.3,
    polarity: str = "bright",
    sweeps: int = 4,
    sigma: float = 1.5,
) -> ExtractedContour:
    """Extract a bone's contour from an X-ray image along a template contour.

    ``n_nodes`` nodes are sampled along the template (all loops together, by arc length);
    each has candidates along its normal within ``± search`` pixels. The unary potential of a
    candidate is ``1 −`` the image gradient across the contour there (after Gaussian smoothing
    with ``sigma`` pixels; its sign must agree with ``polarity``), relative to the strongest
    candidate; the pairwise potential of two neighbouring nodes penalizes changes of their
    distance and direction from the template's. Max-product loopy belief propagation picks
    one candidate per node (then refined to sub-pixel by a parabola through the edge
    strengths).

    Parameters
    ----------
    image : (H, W) array
        The X-ray image (``view.shape``).
    view : View
    contour : Contour or list of Contour
        The template: usually ``silhouette(mesh, view, outer_only=True)`` of the model's
        current instance. Closed loops are oriented away from the bone (loops nested in
        another are holes); open ones accept edges of either polarity.
    n_nodes : int
        Nodes over all template loops.
    search, step : float
        Candidates every ``step`` pixels within ``± search`` pixels along the normal.
    smoothness : float
        Weight of the pairwise potentials (0: each node takes its strongest edge).
    polarity : {"bright", "dark", "any"}
        Which side of the edge is brighter: ``"bright"`` for bone brighter than its
        surroundings (a DRR, a radiograph as usually displayed), ``"dark"`` for raw transmitted
        intensity.
    sweeps : int
        Belief-propagation sweeps around each loop.
    sigma : float
        Gaussian smoothing of the image before its gradient (pixels).

    Returns
    -------
    ExtractedContour

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> view = sa.View.from_c_arm(1000.0, 700.0, 0.5, (128, 128))
    >>> import trimesh
    >>> ball = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    >>> image = sa.project_mask(ball, view).astype(float)
    >>> smaller = trimesh.creation.icosphere(subdivisions=3, radius=8.0)
    >>> template = sa.silhouette(smaller, view, outer_only=True)
    >>> e = sa.extract_contour(image, view, template, n_nodes=60)
    >>> r = np.linalg.norm(e.points - [63.5, 63.5], axis=1) * 0.5 * 700 / 1000
    >>> bool(abs(r.mean() - 10.0) < 0.3)
    True
    """
    if not isinstance(view, View):
        raise TypeError(f"Expected `view` to be a shapeatlas.View, got {type(view).__name__}")
    img = _image(image, "image", view)
    templates = [contour] if isinstance(contour, Contour) else list(contour)
    for c in templates:
        if not isinstance(c, Contour):
            raise TypeError(
                f"Expected `contour` to be a shapeatlas.Contour or a list of them, got "
                f"{type(c).__name__}"
            )
    tpl = [
        (
            np.ascontiguousarray(c.points, dtype=np.float64),
            np.ascontiguousarray(c.vertices, dtype=np.uint32),
            bool(c.closed),
        )
        for c in templates
    ]
    d = _core.extract_contour(
        img,
        tpl,
        sigma=check_real(sigma, "sigma"),
        **_extract_kwargs(n_nodes, search, step, smoothness, polarity, sweeps),
    )
    return _extracted(d)


def triangulate(pixels: Any, views: list[View]) -> NDArray[np.float64]:
    """3D points from their pixels in two or more calibrated views.

    Parameters
    ----------
    pixels : (n_views, L, 2) array, or a list of (L, 2) arrays
        The pixel (u = column, v = row) of each of ``L`` points in each view.
    views : list of View

    Returns
    -------
    (L, 3) float64
        For each point, the world point nearest (least squares) to its rays.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> ap = sa.View.from_c_arm(1000.0, 700.0, 0.5, (256, 256))
    >>> lat = sa.View.from_c_arm(1000.0, 700.0, 0.5, (256, 256), primary_angle=90.0)
    >>> x = [[10.0, -5.0, 20.0]]
    >>> sa.triangulate([ap.project(x), lat.project(x)], [ap, lat]).round(6).tolist()
    [[10.0, -5.0, 20.0]]
    """
    vs = _views(views)
    px = [as_points(p, "pixels", dim=2, min_points=1) for p in pixels]
    if len(px) != len(vs):
        raise ShapeatlasError(
            f"Expected one (L, 2) array of `pixels` per view ({len(vs)}), got {len(px)}"
        )
    n = len(px[0])
    if any(len(p) != n for p in px):
        raise ShapeatlasError(
            f"Expected the same number of points in every view, got {[len(p) for p in px]}"
        )
    cores = [v._core for v in vs]
    return np.array(
        [_core.triangulate(cores, np.ascontiguousarray([p[i] for p in px])) for i in range(n)]
    )


def _views(views: Any) -> list[View]:
    if isinstance(views, View):
        views = [views]
    vs = list(views)
    for v in vs:
        if not isinstance(v, View):
            raise TypeError(
                f"Expected `views` to be a list of shapeatlas.View, got {type(v).__name__}"
            )
    return vs


def initialize_from_landmarks(
    model: ShapeModel,
    vertices: Any,
    pixels: Any,
    views: list[View],
    *,
    scaling: bool = False,
) -> SimilarityTransform:
    """The model → world pose from landmarks clicked on two or more views.

    The landmarks are triangulated (:func:`triangulate`) and the model's mean at the landmark
    ``vertices`` is aligned to them by Procrustes (rigid, or a similarity with ``scaling``).

    Parameters
    ----------
    model : ShapeModel
    vertices : (L,) int
        Model vertex of each landmark (``L ≥ 3``; an :class:`~shapeatlas.Atlas` has
        ``landmark_vertices``).
    pixels : (n_views, L, 2) array
        The landmarks' pixels in each view.
    views : list of View

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> pop = sa.synth.femur_population(6, seed=2)
    >>> model = sa.ShapeModel.build(pop.meshes)
    >>> vertices = [0, 500, 1500, 3000, 5000]
    >>> views = [sa.View.from_c_arm(1000, 700, 0.5, (512, 512), a) for a in (0.0, 90.0)]
    >>> pixels = np.stack([v.project(model.mean[vertices]) for v in views])
    >>> pose = sa.initialize_from_landmarks(model, vertices, pixels, views)
    >>> bool(np.allclose(pose.apply(model.mean[vertices]), model.mean[vertices], atol=1e-6))
    True
    """
    idx = np.asarray(vertices)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise ShapeatlasError(
            f"Expected `vertices` to be (L,) integer vertex indices, got {idx.dtype} {idx.shape}"
        )
    mean = model.mean.reshape(-1, 3)
    if len(idx) < 3 or idx.min() < 0 or idx.max() >= len(mean):
        raise ShapeatlasError(
            f"Expected at least 3 `vertices` in [0, {len(mean)}), got {idx.tolist()}"
        )
    pts = triangulate(pixels, views)
    if len(pts) != len(idx):
        raise ShapeatlasError(
            f"Expected `pixels` for each of the {len(idx)} landmark vertices, got {len(pts)}"
        )
    return procrustes(mean[idx], pts, scaling=scaling)


@dataclass
class XrayReconstruction:
    """Result of :func:`reconstruct_from_xrays`.

    Attributes
    ----------
    vertices : (V, 3) float64
        The reconstructed surface in world space.
    faces : (F, 3) int64
        The model's triangles.
    transform : SimilarityTransform
        Model space → world.
    beta : (k,) float64
        Standardized mode weights.
    model_points : (V, 3) float64
        The reconstructed shape in model space.
    contours : list of ExtractedContour
        Per view, the contour extracted along the final silhouette.
    residuals_px, residuals_mm : list of (M,) float64
        Per view, per extracted node: the distance from the extracted point to its vertex's
        projection (pixels), and from the vertex to the point's back-projected ray (world
        units).
    used : list of (M,) bool
        Per view, the nodes confident enough to be used (``min_confidence``); the others found
        no edge of the expected polarity within the search length.
    history : (n,) float64
        Mean ray-to-vertex distance of the used nodes at each iteration.
    iterations : int
    converged : bool
        Whether the contours stopped moving (vertices moved less than ``tolerance``); when
        not, :func:`reconstruct_from_xrays` also warns.
    extra : dict
        ``init`` (the start), ``start`` (which of the multi-start was kept, 0 = ``init``) and
        ``start_scores`` (each start's final mean ray distance, None where it failed),
        ``centring`` ((3,) mm: the translation that moved the kept start onto the bone, zero
        where the start as given was kept or no centring was done; see ``centre_search``;
        with ``method="intensity"`` the final refit starts from the registered pose, not
        centred again, and the first fit's centring is in ``contour_only``); with
        ``method="intensity"`` also ``registrations`` (the :class:`VolumeRegistration` of
        each round: the rigid correction, model instance → world), ``contour_only`` (the
        :class:`XrayReconstruction` of the first contour fit) and ``refused`` (whether a
        correction was larger than ``max_correction`` and not applied).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    transform: SimilarityTransform
    beta: NDArray[np.float64]
    model_points: NDArray[np.float64]
    contours: list[ExtractedContour]
    residuals_px: list[NDArray[np.float64]]
    residuals_mm: list[NDArray[np.float64]]
    used: list[NDArray[np.bool_]]
    history: NDArray[np.float64]
    iterations: int
    converged: bool
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mesh(self) -> Mesh:
        """The reconstructed surface as a :class:`~shapeatlas.Mesh`."""
        return Mesh(self.vertices, self.faces)

    def report(self) -> dict[str, Any]:
        """A JSON-ready summary: iterations, convergence, and per view the number of nodes,
        how many were used, and the mean/max residuals of those (pixels and world units);
        with ``method="intensity"``, each round's pose correction (``registrations``: its
        rotation in degrees, translation, final similarity, DRR sets rendered, seconds)."""
        views = []
        for c, rp, rm, u in zip(
            self.contours, self.residuals_px, self.residuals_mm, self.used, strict=True
        ):
            rp, rm = rp[u], rm[u]
            views.append(
                {
                    "nodes": len(c),
                    "used": int(u.sum()),
                    "mean_confidence": float(c.confidence.mean()) if len(c) else None,
                    "residual_px": {
                        "mean": float(rp.mean()) if len(rp) else None,
                        "max": float(rp.max()) if len(rp) else None,
                    },
                    "residual_mm": {
                        "mean": float(rm.mean()) if len(rm) else None,
                        "max": float(rm.max()) if len(rm) else None,
                    },
                }
            )
        return {
            "iterations": self.iterations,
            "converged": self.converged,
            "transform": {
                "rotation": self.transform.rotation.tolist(),
                "scale": float(self.transform.scale),
                "translation": self.transform.translation.tolist(),
            },
            "beta": self.beta.tolist(),
            "start": self.extra.get("start"),
            "start_scores": self.extra.get("start_scores"),
            "views": views,
            "history": self.history.tolist(),
            "registrations": [
                {
                    "rotation_deg": float(np.degrees(g.transform.rotation_angle)),
                    "translation": g.transform.translation.tolist(),
                    "similarity": g.similarity,
                    "evaluations": g.evaluations,
                    "seconds": g.seconds,
                }
                for g in self.extra.get("registrations", [])
            ],
            "correction_refused": self.extra.get("refused", False),
        }


def _around(
    mesh: Mesh, images: list[NDArray[np.float64]], views: list[View], margin: float = 0.25
) -> tuple[list[NDArray[np.float64]], list[View]]:
    """Each image cropped to the bounding box of ``mesh``'s projection, grown by ``margin`` of
    its size on every side, and the view of the crop (its pixels shifted)."""
    crops, out = [], []
    for i, (im, v) in enumerate(zip(images, views, strict=True)):
        rows, cols = np.nonzero(project_mask(mesh, v))
        if not len(rows):
            raise ShapeatlasError(
                f"Expected view {i} to see the reconstructed instance, got no pixel of it"
            )
        pad = int(np.ceil(margin * max(np.ptp(rows), np.ptp(cols)))) + 2
        r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, v.height)
        c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, v.width)
        shift = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]])
        crops.append(np.ascontiguousarray(im[r0:r1, c0:c1]))
        out.append(View(shift @ v.matrix, int(c1 - c0), int(r1 - r0), mirrored=v.mirrored))
    return crops, out


def _default_init(model: ShapeModel, views: list[View]) -> SimilarityTransform:
    """The model's mean centroid at the point nearest the views' central rays."""
    if len(views) < 2:
        raise ShapeatlasError(
            "Expected `init` (a SimilarityTransform, or landmarks through "
            "initialize_from_landmarks) with a single view: one view does not fix the depth"
        )
    centre = triangulate(
        [np.array([[(v.width - 1) / 2, (v.height - 1) / 2]]) for v in views], views
    )[0]
    c = model.mean.reshape(-1, 3).mean(axis=0)
    return SimilarityTransform(np.eye(3), 1.0, centre - c)


def reconstruct_from_xrays(
    model: ShapeModel,
    images: list[Any],
    views: list[View],
    init: SimilarityTransform | None = None,
    *,
    method: str = "contour",
    n_modes: int | None = None,
    pose: str | None = "similarity",
    regularization: float = 1.0,
    pose_iterations: int = 10,
    max_iter: int = 40,
    tolerance: float = 0.02,
    n_nodes: int = 200,
    search: float = 15.0,
    step: float = 1.0,
    smoothness: float = 0.3,
    polarity: str = "bright",
    sweeps: int = 4,
    sigma: float = 1.5,
    min_confidence: float = 0.05,
    n_starts: int = 1,
    start_spread: tuple[float, float] = (6.0, 4.0),
    centre_search: float = 40.0,
    similarity: str = "ncc",
    levels: tuple[int, ...] = (4, 2),
    rounds: int = 1,
    density: tuple[float, float, float] = (1000.0, 300.0, 1.0),
    max_correction: float = 10.0,
) -> XrayReconstruction:
    """Reconstruct a bone from calibrated X-ray images with its shape model.

    Each iteration takes the outer silhouette of the current instance in every view as the
    template, extracts the image contour along it (:func:`extract_contour`), back-projects
    each extracted point as a ray and pairs it with the silhouette vertex it came from; the
    pose (closed form for the first ``pose_iterations``), then pose and shape together, are
    fitted to those pairs by regularized least squares (the distance across the contour,
    plus ``‖β‖²`` weighted by ``regularization``) until the contours stop moving.

    Parameters
    ----------
    model : ShapeModel
        A surface model (3D points with faces) in world units (mm).
    images : list of (H, W) array
        One image per view (``view.shape``).
    views : list of View
    init : SimilarityTransform, optional
        Model → world start (e.g. :func:`initialize_from_landmarks`). Default: the model's
        mean, unrotated, centred where the views' central rays meet (two views or more).
    method : {"contour", "intensity"}
        ``"contour"``: silhouette-based registration alone. ``"intensity"``: then, for
        ``rounds`` rounds, the pose refined by the images' intensities and the contour fit
        run again from it (the shape re-fitted): the instance is voxelized with a bone density
        (``density``; air around it), and its rigid pose registered to the images by its DRRs
        (:func:`register_volume` on each image cropped to the instance's projection and a
        margin: CMA-ES steps of 5 mm and 10° about the contour fit's pose, then Powell;
        ``levels``, ``similarity``). The DRR shows what the outline does not,
        such as a vertebra's pedicles and processes: a turn about the axis both views are
        square to, which the outlines barely change, is seen there. The mode weights are
        fitted to the contours only. The images must be line integrals (bone bright: DRRs,
        or radiographs as ``-log(I / I0)``), and the model in mm. About 5 s more on 2 cores
        for a vertebra in two 256² views.
    n_modes : int, optional
        Fit the first ``n_modes`` modes (default: all).
    pose : {"similarity", "rigid", None}
        The pose fitted with the shape (None: ``init`` is kept).
    regularization : float
        ``σ²`` (mm²) of the shape update: larger keeps the shape nearer the mean.
    pose_iterations, max_iter : int
        Iterations with the pose only, and in all.
    tolerance : float
        Stop when the vertices move less than this (mean, mm) in an iteration.
    n_nodes, search, step, smoothness, polarity, sweeps, sigma
        Contour extraction in each view (:func:`extract_contour`).
    min_confidence : float
        Extracted nodes with a lower confidence are not used.
    n_starts : int
        The fit runs from ``init`` and from ``n_starts − 1`` jittered copies of it (in
        parallel); the one whose contours end closest to their rays is kept. The coarse stage
        can stop in a wrong pose, but a wrong pose can also fit the outlines as closely: on
        the VerSe folds 4 starts improved some starts and worsened others (BENCHMARKS.md),
        hence the default of 1.
    start_spread : (float, float)
        The jitter of the extra starts: degrees about a random axis through the model's
        centre, and mm.
    centre_search : float
        Before the fit, each start is moved onto the bone: in every view its projected mask
        is shifted (at most this many pixels) to a local maximum of the contrast between the
        image under it and in a 6-pixel band around it (steepest ascent from no shift), and
        the start translated so that its projections make those shifts
        (``extra["centring"]``, mm). The contour fit's first stage pulls the outline to the
        nearest edges, which from a start 10 mm away are often another part's; on the VerSe
        folds this took the mean from 1.53 to 1.31 mm (BENCHMARKS.md). The start as given is
        fitted too (in parallel) and kept only where its contours end more than twice closer
        to their rays (``extra["centring"]`` is then zero): from a start turned far off (a
        femur turned 40°), the mask's best shift can be another part's. Under 1 pixel
        (``0``), with ``pose=None`` and with ``polarity="any"`` (no bright side to move to)
        the start stays where it is (one fit).
    similarity : {"gc", "ncc"}
        ``method="intensity"``: the DRR similarity, NCC or gradient correlation. NCC by
        default: on the VerSe folds where the contours end in a wrong pose, gradient
        correlation moved some good fits away (BENCHMARKS.md).
    levels : tuple of int
        ``method="intensity"``: the image downsampling factors of the pose registration.
    rounds : int
        ``method="intensity"``: intensity pose refinements, each followed by a contour fit.
    density : (float, float, float)
        ``method="intensity"``: the instance's cortical HU, cancellous HU and cortical
        thickness (world units).
    max_correction : float
        ``method="intensity"``: a pose correction that moves the instance's vertices by more
        than this on average (world units) is refused, with a warning, and the contour fit
        before it returned (``extra["refused"]``): the registration was drawn to something
        else than the bone.

    Returns
    -------
    XrayReconstruction

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(12, seed=3)
    >>> model = sa.ShapeModel.build(pop.meshes[1:])
    >>> views = [sa.View.from_c_arm(1000.0, 700.0, 1.0, (300, 300), primary_angle=a,
    ...          isocenter=pop.meshes[0].vertices.mean(axis=0)) for a in (0.0, 90.0)]
    >>> images = [sa.project_mask(pop.meshes[0], v).astype(float) for v in views]
    >>> res = sa.reconstruct_from_xrays(model, images, views)
    >>> d = sa.Mesh(pop.meshes[0].vertices, pop.meshes[0].faces).closest_points(res.vertices)
    >>> bool(res.converged and d.distance.mean() < 1.0)
    True
    """
    check_surface_model(model)
    if method not in ("contour", "intensity"):
        raise ShapeatlasError(f"Expected `method` to be 'contour' or 'intensity', got {method!r}")
    if pose not in ("similarity", "rigid", None):
        raise ShapeatlasError(f"Expected `pose` to be 'similarity', 'rigid' or None, got {pose!r}")
    if method == "intensity" and pose is None:
        raise ShapeatlasError(
            "Expected `pose` to be 'similarity' or 'rigid' with method='intensity' (it refines "
            "the pose), got None"
        )
    vs = _views(views)
    if isinstance(images, np.ndarray) and images.ndim == 2:
        images = [images]
    ims = list(images)
    if len(ims) != len(vs):
        raise ShapeatlasError(
            f"Expected one image per view: {len(vs)} views, got {len(ims)} images"
        )
    if not vs:
        raise ShapeatlasError("Expected at least one image and its view, got none")
    pix = [_image(im, f"images[{i}]", v) for i, (im, v) in enumerate(zip(ims, vs, strict=True))]
    if init is None:
        t0 = _default_init(model, vs)
    elif isinstance(init, SimilarityTransform):
        if init.dim != 3:
            raise ShapeatlasError(f"Expected a 3D `init`, got a {init.dim}D transform")
        t0 = init
    else:
        raise TypeError(
            f"Expected `init` to be a shapeatlas.SimilarityTransform or None, got "
            f"{type(init).__name__}"
        )
    if n_modes is not None:
        n_modes = check_positive_int(n_modes, "n_modes")
    min_confidence = check_real(min_confidence, "min_confidence")
    options = {
        "n_modes": n_modes,
        "pose": "fixed" if pose is None else pose,
        "regularization": check_real(regularization, "regularization"),
        "pose_iterations": check_positive_int(pose_iterations, "pose_iterations", minimum=0),
        "max_iterations": check_positive_int(max_iter, "max_iter"),
        "tolerance": check_real(tolerance, "tolerance"),
        "sigma": check_real(sigma, "sigma"),
        "min_confidence": min_confidence,
        **_extract_kwargs(n_nodes, search, step, smoothness, polarity, sweeps),
        "n_starts": check_positive_int(n_starts, "n_starts"),
        "start_spread": (
            check_real(start_spread[0], "start_spread"),
            check_real(start_spread[1], "start_spread"),
        ),
        "centre_search": check_real(centre_search, "centre_search"),
    }
    if method == "intensity":
        rounds = check_positive_int(rounds, "rounds")
        if similarity not in ("gc", "ncc"):
            raise ShapeatlasError(f"Expected `similarity` to be 'gc' or 'ncc', got {similarity!r}")
        levels = tuple(check_positive_int(x, "levels") for x in levels)
        if not levels:
            raise ShapeatlasError("Expected `levels` to hold at least one factor, got none")
        if len(density) != 3:
            raise ShapeatlasError(
                f"Expected `density` to be (cortical HU, cancellous HU, thickness), got {density!r}"
            )
        cortical, cancellous, shell = (check_real(x, "density") for x in density)
        if not shell > 0:
            raise ShapeatlasError(f"Expected the `density` thickness to be positive, got {shell}")
        max_correction = check_real(max_correction, "max_correction")
        if not max_correction > 0:
            raise ShapeatlasError(f"Expected `max_correction` to be positive, got {max_correction}")
    faces32 = np.ascontiguousarray(model.faces, dtype=np.uint32)
    cores = [v._core for v in vs]

    def contour_fit(start: SimilarityTransform, centre: bool = True) -> XrayReconstruction:
        r = _core.reconstruct_from_contours(
            model._core,
            faces32,
            pix,
            cores,
            init_rotation=np.ascontiguousarray(start.rotation),
            init_scale=float(start.scale),
            init_translation=np.ascontiguousarray(start.translation),
            **(options if centre else {**options, "centre_search": 0.0}),
        )
        return XrayReconstruction(
            vertices=np.ascontiguousarray(r["vertices"]),
            faces=np.asarray(model.faces, dtype=np.int64),
            transform=SimilarityTransform(r["rotation"], r["scale"], r["translation"]),
            beta=np.asarray(r["beta"]),
            model_points=np.ascontiguousarray(r["model_points"]),
            contours=[_extracted(c) for c in r["contours"]],
            residuals_px=[np.asarray(x) for x in r["residuals_px"]],
            residuals_mm=[np.asarray(x) for x in r["residuals_mm"]],
            used=[np.asarray(c["confidence"]) >= min_confidence for c in r["contours"]],
            history=np.asarray(r["history"]),
            iterations=int(r["iterations"]),
            converged=bool(r["converged"]),
            extra={
                "init": start,
                "start": int(r["start"]),
                "start_scores": list(r["start_scores"]),
                "centring": np.asarray(r["centring"]),
            },
        )

    res = contour_fit(t0)
    if method == "intensity":
        from .intensity import register_volume
        from .synth import ct_phantom

        first, registrations, refused = res, [], None
        extent = float(np.ptp(res.vertices, axis=0).max())
        for _ in range(rounds):
            instance = Mesh(res.vertices, model.faces)
            # the instance as a CT: its bone density, air around it (-1000 HU: nothing drawn)
            ct = ct_phantom(
                instance,
                spacing=extent / 100.0,
                margin=3.0 * shell,
                cortical_hu=cortical,
                cancellous_hu=cancellous,
                shell=shell,
                tissue_hu=-1000.0,
            )
            crops, crop_views = _around(instance, pix, vs)
            reg = register_volume(
                ct, crops, crop_views, levels=levels, search=(5.0, 10.0), similarity=similarity
            )
            registrations.append(reg)
            shift = float(
                np.linalg.norm(reg.transform.apply(res.vertices) - res.vertices, axis=1).mean()
            )
            if shift > max_correction:
                refused = shift
                break
            # the registration placed it: not moved again before the fit
            res = contour_fit(reg.transform @ res.transform, centre=False)
        if refused is not None:
            warnings.warn(
                f"the intensity registration moved the instance by {refused:.3g} mm on average "
                f"(more than `max_correction` = {max_correction:g}): it was refused and the "
                "contour fit before it is returned (clutter around the bone in the images?)",
                UserWarning,
                stacklevel=2,
            )
        res.extra.update(
            init=t0,
            registrations=registrations,
            contour_only=first,
            refused=refused is not None,
        )
    if not res.converged:
        warnings.warn(
            f"the reconstruction did not converge in {res.iterations} iterations (the contours "
            f"still moved; mean ray distance {res.history[-1]:.3g} mm): raise `max_iter`, or "
            "check the start and the overlays",
            UserWarning,
            stacklevel=2,
        )
    return res


def read_image(path: Any) -> NDArray[np.float64]:
    """An X-ray image as a float64 ``(H, W)`` array: PNG/TIFF/JPEG (colour converted to grey),
    NumPy ``.npy``, or a 2D NIfTI (``.nii``, ``.nii.gz``; a singleton third axis is dropped;
    NIfTI's first axis is taken as the column).

    Examples
    --------
    >>> import os, tempfile, numpy as np, imageio.v3 as iio
    >>> from shapeatlas.reconstruct import read_image
    >>> path = os.path.join(tempfile.mkdtemp(), "xray.png")
    >>> iio.imwrite(path, np.full((4, 6), 200, dtype=np.uint8))
    >>> image = read_image(path)
    >>> image.shape, image.dtype, float(image[0, 0])
    ((4, 6), dtype('float64'), 200.0)
    """
    p = os.fspath(path)
    low = p.lower()
    if low.endswith(".npy"):
        arr = np.load(p, allow_pickle=False)
    elif low.endswith((".nii", ".nii.gz")):
        import nibabel as nib

        img: Any = nib.load(p)
        arr = np.asarray(img.dataobj)
        arr = np.squeeze(arr)
        if arr.ndim == 2:
            arr = arr.T
    else:
        from skimage import io as skio

        arr = skio.imread(p)
        if arr.ndim == 3:
            rgb = arr[..., :3].astype(np.float64)
            arr = rgb @ np.array([0.2125, 0.7154, 0.0721])
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2:
        raise ShapeatlasError(f"Expected a 2D image in {p!r}, got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def write_report(path: Any, result: XrayReconstruction) -> None:
    """The result's :meth:`~XrayReconstruction.report` as JSON, written atomically."""
    text = json.dumps(result.report(), indent=2)
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text + "\n")
    os.replace(tmp, path)
