"""Intensity-based 2D/3D registration (issue 11 §4; seed 000's 2D/3D registration, after
xreg): the rigid pose of a CT that makes its DRRs match one or more calibrated X-ray images.

The pose is searched by CMA-ES (the ``cma`` package) over its six parameters on downsampled
images and a downsampled CT, then refined by Powell's method on finer levels
(multi-resolution). The similarity is gradient correlation (default) or NCC, averaged over
the views. Moving the CT by ``T`` and rendering it through a view ``P`` is rendering the CT
itself through ``P · T``, so no volume is ever resampled in the search.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ._checks import as_array, check_positive_int, check_real
from ._core import ShapeatlasError
from .procrustes import SimilarityTransform, rotation_from_vector
from .volume import Volume
from .xray import View, drr, gradient_correlation, ncc

__all__ = ["VolumeRegistration", "register_volume"]


@dataclass(frozen=True)
class VolumeRegistration:
    """Result of :func:`register_volume`.

    Attributes
    ----------
    transform : SimilarityTransform
        Rigid, CT (world coordinates of the volume as given) → its pose in the views' world.
    similarity : float
        Mean similarity of the final DRRs and the images at full resolution (1: identical).
    evaluations : int
        DRR sets rendered in all.
    converged : bool
        Whether the last level's optimizer met its tolerance.
    history : list of dict
        Per level: ``level`` (downsampling factor), ``optimizer``, ``evaluations``,
        ``similarity``, ``seconds``.
    seconds : float
    """

    transform: SimilarityTransform
    similarity: float
    evaluations: int
    converged: bool
    history: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0


def _downsample_volume(volume: Volume, factor: int) -> Volume:
    """The CT block-averaged by ``factor`` along its in-plane axes (the two with the finest
    spacing), voxel centres kept consistent with the affine."""
    if factor == 1:
        return volume
    sp = volume.spacing
    f = np.ones(3, dtype=int)
    fine = np.argsort(sp)[:2]
    f[fine] = factor
    d = np.asarray(volume.data, dtype=np.float32)
    n = (np.array(d.shape) // f) * f
    d = d[: n[0], : n[1], : n[2]]
    d = d.reshape(n[0] // f[0], f[0], n[1] // f[1], f[1], n[2] // f[2], f[2]).mean(axis=(1, 3, 5))
    scale = np.eye(4)
    scale[:3, :3] = np.diag(f.astype(float))
    scale[:3, 3] = (f - 1) / 2.0
    return Volume.from_affine(np.asfortranarray(d, dtype=np.float32), volume.affine @ scale)


def _downsample_image(image: NDArray[np.float64], factor: int) -> NDArray[np.float64]:
    if factor == 1:
        return image
    h, w = (np.array(image.shape) // factor) * factor
    im = image[:h, :w]
    return im.reshape(h // factor, factor, w // factor, factor).mean(axis=(1, 3))


def _downsample_view(view: View, factor: int) -> NDArray[np.float64]:
    """The 3 × 4 matrix of ``view`` for images downsampled by block averages of ``factor``."""
    a = np.array(
        [
            [1 / factor, 0, -(factor - 1) / (2 * factor)],
            [0, 1 / factor, -(factor - 1) / (2 * factor)],
            [0, 0, 1],
        ]
    )
    return np.asarray(a @ view.matrix)


def _level_cost(
    pose: Any,
    volume: Volume,
    labels: Volume | None,
    mats: list[NDArray[np.float64]],
    mirrored: list[bool],
    sizes: list[tuple[int, int]],
    targets: list[NDArray[np.float64]],
    score: Any,
    counter: list[int],
) -> Any:
    """The cost of one level: minus the mean similarity of the DRRs and the images."""

    def cost(x: NDArray[np.float64]) -> float:
        counter[0] += 1
        m = pose(np.asarray(x, dtype=np.float64))
        s = 0.0
        for p, flip, (w, h), target in zip(mats, mirrored, sizes, targets, strict=True):
            try:
                img = drr(volume, View(p @ m, w, h, mirrored=flip), labels=labels)
            except ShapeatlasError:
                return 1.0  # the CT behind the source: the worst score
            s += score(img, target)
        return -s / len(targets)

    return cost


def register_volume(
    volume: Volume,
    images: Sequence[Any],
    views: Sequence[View],
    init: Any = None,
    *,
    similarity: str = "gc",
    levels: Sequence[int] = (8, 4),
    search: tuple[float, float] = (20.0, 10.0),
    population: int | None = None,
    max_evaluations: int = 600,
    seed: int | None = 0,
    labels: Volume | None = None,
) -> VolumeRegistration:
    """Register a CT to calibrated X-ray images by its DRRs.

    Parameters
    ----------
    volume : Volume
        The CT (HU).
    images : sequence of (H, W) array_like
        The X-ray images, one per view, as line integrals (a DRR's units; for radiographs,
        ``-log(I / I0)``). Gradient correlation is invariant to their scale and offset, NCC too.
    views : sequence of View
        The calibrated views (same world frame), one per image, of the image's size.
    init : SimilarityTransform or (4, 4) array_like, optional
        The starting pose (CT → world); default: the identity.
    similarity : {"gc", "ncc"}
        Gradient correlation (Penney et al. 1998) or normalized cross-correlation.
    levels : sequence of int
        Downsampling factors, coarse to fine (images by block averages, and the CT in-plane
        by half as much). CMA-ES runs on the first, Powell on the others. The default (8, 4)
        registers the chest CT to two 256² DRRs from 20 mm / 10° off to 0.25–0.75 mm in
        about 8 s on 2 cores; (8, 4, 2) or (4, 2) reach about 0.1 mm in 30–50 s.
    search : (mm, degrees)
        The CMA-ES step sizes: how far from ``init`` the pose may be (translation, rotation).
    population : int, optional
        CMA-ES population (default: ``cma``'s, 4 + 3 ln 6 = 9).
    max_evaluations : int
        CMA-ES evaluation budget.
    seed : int, optional
        CMA-ES seed.
    labels : Volume, optional
        A label map on the CT's grid: only its non-zero voxels are rendered (e.g. one bone).

    Returns
    -------
    VolumeRegistration

    Raises
    ------
    ImportError
        Without the ``cma`` package (``pip install cma``).
    ValueError
        Naming the argument: images and views of different counts or sizes, NaN pixels,
        a start from which no view sees the CT.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> femur = sa.synth.femur_population(2, seed=1).meshes[0]
    >>> ct = sa.synth.ct_phantom(femur, spacing=1.5, margin=10.0)
    >>> c = femur.vertices.mean(axis=0)
    >>> views = [sa.View.from_c_arm(1000, 700, 1.0, (128, 128), a, isocenter=c)
    ...          for a in (0.0, 90.0)]
    >>> images = [sa.drr(ct, v) for v in views]
    >>> start = sa.SimilarityTransform(np.eye(3), 1.0, [3.0, -2.0, 1.0])
    >>> reg = sa.register_volume(ct, images, views, init=start)
    >>> moved = reg.transform.apply(femur.vertices) - femur.vertices
    >>> bool(np.linalg.norm(moved, axis=1).max() < 2.0)
    True
    """
    t_start = time.perf_counter()
    try:
        import cma
    except ImportError as exc:  # pragma: no cover - exercised without the package
        raise ImportError(
            "register_volume needs the `cma` package (CMA-ES): pip install cma"
        ) from exc
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    if len(images) != len(views) or not views:
        raise ShapeatlasError(
            f"Expected one image per view and at least one view, got {len(images)} images and "
            f"{len(views)} views"
        )
    imgs = []
    for i, (im, v) in enumerate(zip(images, views, strict=True)):
        if not isinstance(v, View):
            raise TypeError(
                f"Expected `views[{i}]` to be a shapeatlas.View, got {type(v).__name__}"
            )
        a = as_array(im, f"images[{i}]")
        if a.shape != (v.height, v.width):
            raise ShapeatlasError(
                f"Expected `images[{i}]` to have the shape {(v.height, v.width)} of `views[{i}]`, "
                f"got {a.shape}"
            )
        imgs.append(a)
    if similarity not in ("gc", "ncc"):
        raise ShapeatlasError(f"Expected `similarity` to be 'gc' or 'ncc', got {similarity!r}")
    score = gradient_correlation if similarity == "gc" else ncc
    lv = [check_positive_int(x, "levels") for x in levels]
    if not lv:
        raise ShapeatlasError("Expected at least one level")
    s_mm, s_deg = (check_real(x, "search") for x in search)
    if not (s_mm > 0 and s_deg > 0):
        raise ShapeatlasError(f"Expected `search` to be positive (mm, degrees), got {search}")
    budget = check_positive_int(max_evaluations, "max_evaluations", minimum=10)
    if init is None:
        t0 = np.eye(4)
    elif isinstance(init, SimilarityTransform):
        t0 = init.matrix
    else:
        t0 = as_array(init, "init")
        if t0.shape != (4, 4):
            raise ShapeatlasError(f"Expected `init` to have shape (4, 4), got {t0.shape}")
    # rotations about the CT's centre as placed by init (decoupled from translations)
    centre_ct = volume.index_to_world((np.array(volume.shape, dtype=float)[None] - 1) / 2)[0]
    pivot = t0[:3, :3] @ centre_ct + t0[:3, 3]
    scale = np.array([s_mm] * 3 + [np.deg2rad(s_deg)] * 3)

    def pose(x: NDArray[np.float64]) -> NDArray[np.float64]:
        """CT → world for the normalized parameters ``x`` (6,) about ``init``."""
        p = x * scale
        r = rotation_from_vector(p[3:])
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = pivot - r @ pivot + p[:3]
        return np.asarray(m @ t0)

    total = 0
    history: list[dict[str, Any]] = []
    x_best = np.zeros(6)
    converged = False
    for li, f in enumerate(lv):
        t_level = time.perf_counter()
        vol_l = _downsample_volume(volume, max(1, f // 2))
        lab_l = None if labels is None else _downsample_volume(labels, max(1, f // 2))
        targets = [_downsample_image(a, f) for a in imgs]
        mats = [_downsample_view(v, f) for v in views]
        sizes = [(t.shape[1], t.shape[0]) for t in targets]
        counter = [0]
        flips = [v.mirrored for v in views]
        cost = _level_cost(pose, vol_l, lab_l, mats, flips, sizes, targets, score, counter)

        if li == 0:
            es = cma.CMAEvolutionStrategy(
                x_best,
                1.0,
                {
                    "popsize": population or 4 + int(3 * np.log(6)),
                    "maxfevals": budget,
                    "seed": 0 if seed is None else int(seed) + 1,
                    "verbose": -9,
                    "tolx": 1e-3,
                },
            )
            es.optimize(cost)
            x_best = np.asarray(es.result.xbest, dtype=np.float64)
            best = float(es.result.fbest)
            converged = bool(es.stop().get("tolx") or es.stop().get("tolfun"))
            name = "cma-es"
        else:
            res = optimize.minimize(
                cost,
                x_best,
                method="Powell",
                options={"xtol": 5e-3, "ftol": 1e-5, "maxfev": 150, "direc": 0.05 * np.eye(6)},
            )
            x_best = np.asarray(res.x, dtype=np.float64)
            best = float(res.fun)
            converged = bool(res.success)
            name = "powell"
        total += counter[0]
        history.append(
            {
                "level": f,
                "optimizer": name,
                "evaluations": counter[0],
                "similarity": -best,
                "seconds": time.perf_counter() - t_level,
            }
        )
    m = pose(x_best)
    transform = SimilarityTransform(m[:3, :3], 1.0, m[:3, 3])
    return VolumeRegistration(
        transform,
        float(history[-1]["similarity"]),
        total,
        converged,
        history,
        time.perf_counter() - t_start,
    )
