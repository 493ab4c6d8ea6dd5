"""Headless figures (matplotlib, Agg): shaded renderings of meshes and model modes."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._core import ShapeatlasError

__all__ = ["draw_mesh", "plot_modes", "plot_appearance_modes"]

_VIEWS = {
    "front": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),  # screen x, screen y
    "side": (np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "top": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    # bodies with y up (SMPL): seen from the front (+z) and from their right (-x)
    "body_front": (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])),
    "body_side": (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),
}


def _save(fig: Any, path: Any) -> str:
    """Write a figure as PNG atomically, close it, and return the path."""
    import matplotlib.pyplot as plt

    from .io import atomic_path

    out = str(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return out


def draw_mesh(
    ax: Any,
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    view: str = "front",
    color: tuple[float, float, float] = (0.85, 0.8, 0.7),
    scalars: NDArray[np.float64] | None = None,
    cmap: str = "coolwarm",
    vlim: float | None = None,
) -> None:
    """Draw a shaded mesh on a 2D matplotlib axis (orthographic, painter's algorithm).

    Parameters
    ----------
    ax : matplotlib Axes
    vertices : (V, 3) float64
    faces : (F, 3) int
    view : {"front", "side", "top", "body_front", "body_side"}
        ``front``/``side``: z up (patient coordinates); ``body_*``: y up (SMPL bodies).
    color : RGB
        Base colour (ignored when ``scalars`` is given).
    scalars : (V,) float64, optional
        Per-vertex values to colour by (e.g. signed displacement along the normal).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import matplotlib.pyplot as plt, trimesh
    >>> from shapeatlas import plots
    >>> ball = trimesh.creation.icosphere(2)
    >>> fig, ax = plt.subplots()
    >>> plots.draw_mesh(ax, ball.vertices, ball.faces, view="front")
    >>> plt.close(fig)
    """
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection

    sx, sy = _VIEWS[view]
    depth_axis = np.cross(sx, sy)
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = 0.6 * depth_axis + 0.4 * sy + 0.3 * sx
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    facing = n @ depth_axis > 0
    depth = tri.mean(axis=1) @ depth_axis
    order = np.argsort(depth)
    order = order[facing[order]]
    xy = np.stack([tri @ sx, tri @ sy], axis=-1)[order]
    if scalars is not None:
        s = np.asarray(scalars)[faces].mean(axis=1)[order]
        lim = float(vlim if vlim is not None else max(np.abs(s).max(), 1e-9))
        base = colormaps[cmap](0.5 + 0.5 * np.clip(s / lim, -1, 1))[:, :3]
    else:
        base = np.tile(np.asarray(color, dtype=float), (len(order), 1))
    rgb = np.clip(base * shade[order, None], 0, 1)
    pc = PolyCollection(list(xy), facecolors=rgb, edgecolors="none", antialiased=False)
    ax.add_collection(pc)
    pad = 0.02 * float(max(np.ptp(xy[..., 0]), np.ptp(xy[..., 1]), 1e-12))
    ax.set_xlim(xy[..., 0].min() - pad, xy[..., 0].max() + pad)
    ax.set_ylim(xy[..., 1].min() - pad, xy[..., 1].max() + pad)
    ax.set_aspect("equal")
    ax.axis("off")


def plot_modes(
    model: Any, path: str, n_modes: int = 3, sd: float = 3.0, view: str = "front"
) -> str:
    """Write a PNG of the mean and ``mean ± sd·σ`` along the first modes of a mesh model.

    Each row is a mode: ``-sd`` | mean | ``+sd``, coloured by the displacement along the
    mean's vertex normals (mm).

    Parameters
    ----------
    model : ShapeModel
        A model with faces.
    path : str
        Output PNG path.
    n_modes : int
        Number of modes (rows).
    sd : float
        Standard deviations shown.

    Returns
    -------
    str
        ``path``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import os, tempfile, shapeatlas as sa
    >>> from shapeatlas import plots
    >>> model = sa.ShapeModel.build(sa.synth.femur_population(5, seed=1).meshes)
    >>> path = plots.plot_modes(model, os.path.join(tempfile.mkdtemp(), "modes.png"), n_modes=2)
    >>> os.path.getsize(path) > 0
    True
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if model.faces is None:
        raise ShapeatlasError("Expected a model with `faces` (built from meshes), got faces=None")
    k = min(n_modes, model.n_modes)
    mean = model.mean
    faces = model.faces
    # vertex normals of the mean
    tri = mean[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    vn = np.zeros_like(mean)
    for c in range(3):
        np.add.at(vn, faces[:, c], fn)
    vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)
    fig, axes = plt.subplots(k, 3, figsize=(7.5, 3.2 * k), squeeze=False)
    ratio = model.explained_variance_ratio
    for m in range(k):
        disp_lim = 0.0
        shapes = []
        for s in (-sd, 0.0, sd):
            beta = np.zeros(m + 1)
            beta[m] = s
            x = model.instance(beta)
            shapes.append(x)
            disp_lim = max(disp_lim, float(np.abs(((x - mean) * vn).sum(axis=1)).max()))
        for j, (x, s) in enumerate(zip(shapes, (-sd, 0.0, sd), strict=True)):
            ax = axes[m][j]
            disp = ((x - mean) * vn).sum(axis=1)
            draw_mesh(ax, x, faces, view=view, scalars=disp, vlim=max(disp_lim, 1e-6))
            label = "mean" if s == 0 else f"{s:+.0f} sd"
            ax.set_title(f"mode {m + 1} ({100 * ratio[m]:.1f}%): {label}", fontsize=9)
    fig.suptitle(f"Shape model: mean ± {sd:g} sd along the first modes", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fit(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    distance: NDArray[np.float64],
    std: NDArray[np.float64],
    path: Any,
) -> str:
    """A PNG of a fitted surface from the front and the side, coloured by the distance of
    each vertex to the data (mm) and by its posterior standard deviation (mm).

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int
    distance : (V,) float64
    std : (V,) float64
    path : str or path-like
        The PNG, written atomically.

    Returns
    -------
    str
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig, axes = plt.subplots(2, 2, figsize=(8, 8), dpi=100)
    for row, (values, title) in enumerate(
        [(distance, "distance to the data (mm)"), (std, "posterior std (mm)")]
    ):
        top = float(max(np.percentile(values, 99), 1e-9))
        centred = np.clip(values, 0, top) - 0.5 * top
        for col, view in enumerate(("front", "side")):
            draw_mesh(axes[row, col], vertices, faces, view, scalars=centred, vlim=0.5 * top)
        sm = ScalarMappable(norm=Normalize(0, top), cmap=colormaps["coolwarm"])
        fig.colorbar(sm, ax=list(axes[row]), shrink=0.8, label=title)
    return _save(fig, path)


def plot_xray_overlay(
    image: Any,
    view: Any,
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    path: Any,
    extracted: Any = None,
    title: str | None = None,
) -> str:
    """A PNG of an X-ray image with the projected outer silhouette of a surface (green) and
    the extracted contour points coloured by confidence (red = low, yellow = high) — how a
    person checks a 2D/3D reconstruction.

    Parameters
    ----------
    image : (H, W) array
    view : View
    vertices : (V, 3) float64
        The surface (e.g. ``XrayReconstruction.vertices``).
    faces : (F, 3) int
    path : str or path-like
        The PNG, written atomically.
    extracted : ExtractedContour, optional
        The contour extracted in this view.
    title : str, optional

    Returns
    -------
    str
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .mesh import Mesh
    from .xray import silhouette

    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    fig, ax = plt.subplots(figsize=(6, 6 * h / w), dpi=110)
    lo, hi = np.percentile(img, [1, 99.5])
    ax.imshow(img, cmap="gray", vmin=lo, vmax=hi, interpolation="nearest")
    for c in silhouette(Mesh(vertices, faces), view, outer_only=True):
        p = np.vstack([c.points, c.points[:1]]) if c.closed else c.points
        ax.plot(p[:, 0], p[:, 1], "-", color="lime", lw=1.0)
    if extracted is not None and len(extracted):
        ax.scatter(
            extracted.points[:, 0],
            extracted.points[:, 1],
            c=extracted.confidence,
            cmap="autumn",
            vmin=0,
            vmax=1,
            s=6,
        )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_body_fit(
    vertices: NDArray[np.float64],
    faces: NDArray[np.int64],
    scan_points: NDArray[np.float64],
    path: Any,
    max_points: int = 20000,
) -> str:
    """A PNG of a fitted body (y up) from the front and the side with the scan's points over
    it (at most ``max_points``, a seeded subsample), coloured by their distance to the body.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int
    scan_points : (N, 3) float64
    path : str or path-like
        The PNG, written atomically.

    Returns
    -------
    str
        The path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .mesh import Mesh

    pts = np.asarray(scan_points, dtype=np.float64)
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(0).choice(len(pts), max_points, replace=False)]
    dist = Mesh(vertices, faces).closest_points(pts).distance
    top = float(max(np.percentile(dist, 99), 1e-12))
    fig, axes = plt.subplots(1, 2, figsize=(9, 8), dpi=100)
    for ax, view in zip(axes, ("body_front", "body_side"), strict=True):
        draw_mesh(ax, vertices, faces, view)
        sx, sy = _VIEWS[view]
        sc = ax.scatter(pts @ sx, pts @ sy, c=dist, s=0.3, cmap="viridis", vmin=0, vmax=top)
    fig.colorbar(sc, ax=list(axes), shrink=0.8, label="scan point to body (mesh units)")
    return _save(fig, path)


def plot_appearance_modes(model: Any, path: Any, n_modes: int = 3, sd: float = 2.0) -> str:
    """Write a PNG of an appearance model's mean and ``mean ± sd·σ`` along its first combined
    modes (:meth:`shapeatlas.appearance.AppearanceModel.instance`): each row a mode,
    ``-sd`` | mean | ``+sd``, the texture drawn on the shape, the landmarks on top.

    Parameters
    ----------
    model : AppearanceModel
    path : str or path
        Output PNG path.
    n_modes : int
        Number of modes (rows).
    sd : float
        Standard deviations shown.

    Returns
    -------
    str
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .appearance import AppearanceModel

    if not isinstance(model, AppearanceModel):
        raise TypeError(f"Expected `model` to be an AppearanceModel, got {type(model).__name__}")
    k = max(1, min(int(n_modes), model.n_params))
    ref = model.reference(0)
    images: list[list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = []
    for m in range(k):
        row = []
        for s in (-sd, 0.0, sd):
            p = np.zeros(model.n_params)
            p[m] = s
            img = model.instance(p)
            pts = model.shape(p) + ref.points[0] - model.shape()[0]
            lo = np.floor(np.minimum(pts.min(axis=0), 0.0))
            row.append((img, pts - lo))
        images.append(row)
    finite = np.concatenate([np.ravel(im[np.isfinite(im)]) for row in images for im, _ in row])
    vmin, vmax = np.percentile(finite, [1, 99])
    ratio = model.combined_model(0).explained_variance_ratio
    fig, axes = plt.subplots(k, 3, figsize=(7.5, 2.8 * k), squeeze=False)
    for m, row in enumerate(images):
        for j, ((img, pts), s) in enumerate(zip(row, (-sd, 0.0, sd), strict=True)):
            ax = axes[m][j]
            ax.imshow(np.nan_to_num(img, nan=vmin), cmap="gray", vmin=vmin, vmax=vmax)
            ax.plot(pts[:, 0], pts[:, 1], ".", color="tab:red", ms=3)
            label = "mean" if s == 0 else f"{s:+g} sd"
            ax.set_title(f"mode {m + 1} ({100 * ratio[m]:.1f}%): {label}", fontsize=9)
            ax.set_axis_off()
    fig.suptitle(f"Appearance model: mean ± {sd:g} sd along the first modes", fontsize=11)
    fig.tight_layout()
    return _save(fig, path)
