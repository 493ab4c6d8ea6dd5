"""Active appearance models of 2D images (Cootes, Edwards & Taylor 2001).

An :class:`AppearanceModel` is built from images with the same landmarks marked on each:

1. **shape**: generalized Procrustes alignment of the landmarks and a PCA of the aligned
   shapes (a 2D :class:`~shapeatlas.ShapeModel`, in the *model frame*: the mean shape's
   pixels, centred on the origin);
2. **texture**: each image warped piecewise-affinely onto the mean shape (the shape-free patch,
   the triangles of a Delaunay triangulation of the mean; the warp runs in Rust), normalized to
   zero mean and unit variance, and a PCA of those textures;
3. **combined**: a PCA of ``[W_s b_s; b_g]``, the shape and texture coefficients of each image,
   with the seed's weighting ``W_s``: the RMS change of the texture per unit change of each
   shape coefficient, measured by displacing it on the training images (Cootes et al. 1998);
   ``weighting="variance"`` uses ``W_s = r I`` with ``r^2 = Σλ_g / Σλ_s`` instead.

One combined model is built per level of an image pyramid (2×2 block means), coarse to fine.
The search (:meth:`AppearanceModel.fit`) moves the parameters ``p = (c, pose)`` by the learned
linear update ``δp = R r`` of the texture residual ``r``: ``R = (JᵀJ)⁻¹Jᵀ``, with ``J`` the
expected change of the residual per unit change of each parameter, averaged over the training
images and several displacements (Cootes & Taylor 2001, "Statistical models of appearance",
§8.3); each step is tried at 1, 0.5 and 0.25 of its length and kept if the residual drops.

Coordinates are ``(x, y) = (column, row)`` with pixel centres at integers, as in ``.pts`` files
and :meth:`shapeatlas.View.project`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_cells, as_points, check_positive_int, check_real, contiguous
from ._core import ShapeatlasError
from .model import ShapeModel
from .procrustes import SimilarityTransform, generalized_procrustes, procrustes

__all__ = [
    "PiecewiseAffineWarp",
    "piecewise_affine_warp",
    "AppearanceModel",
    "AppearanceFit",
]


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _image(x: Any, name: str) -> NDArray[Any]:
    """A 2D image as C-contiguous float32 (float64 kept as it is)."""
    a = np.asarray(x)
    if a.dtype.kind not in "biuf":
        raise TypeError(f"Expected `{name}` to be a real-valued image, got dtype {a.dtype}")
    if a.ndim != 2:
        raise ShapeatlasError(f"Expected `{name}` to have shape (H, W), got {a.shape}")
    if a.shape[0] < 2 or a.shape[1] < 2:
        raise ShapeatlasError(
            f"Expected `{name}` to have at least 2 rows and 2 columns, got {a.shape}"
        )
    out = contiguous(a, np.float64 if a.dtype == np.float64 else np.float32)
    if not np.isfinite(out).all():
        raise ShapeatlasError(f"Expected `{name}` to contain only finite values")
    return out


def _triangles(x: Any, n_points: int) -> NDArray[np.uint32]:
    return as_cells(x, "triangles", width=3, upper=n_points)


class PiecewiseAffineWarp:
    """The pixels of a triangulated reference shape, to sample images onto it. Immutable.

    Built once for the reference; :meth:`warp` then samples any image at the positions
    those pixels take when the triangles are moved onto the image's shape (one affine map
    per triangle, bilinear interpolation, the border repeated outside the image).

    Parameters
    ----------
    points : (L, 2) float64
        The reference shape in the frame's pixel coordinates ``(x, y)``.
    triangles : (T, 3) int
        Triangles over ``points``, each of non-zero area (e.g. a Delaunay triangulation).
    shape : (2,) int
        The frame ``(height, width)``.

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.appearance import PiecewiseAffineWarp
    >>> square = [[1.0, 1.0], [8.0, 1.0], [8.0, 8.0], [1.0, 8.0]]
    >>> w = PiecewiseAffineWarp(square, [[0, 1, 2], [0, 2, 3]], (10, 10))
    >>> w.size                       # pixel centres 1..8 in x and y
    64
    >>> image = np.add.outer(np.arange(20.0), 10 * np.arange(20.0))   # value = row + 10 col
    >>> patch = w.warp(image, np.asarray(square) + [2.0, 3.0])       # the square moved
    >>> float(patch[0])              # frame pixel (1, 1) read at image (x, y) = (3, 4)
    34.0
    """

    __slots__ = ("_core", "_points", "_triangles", "_shape", "_pixels")

    def __init__(self, points: Any, triangles: Any, shape: Any) -> None:
        p = as_points(points, "points", dim=2, min_points=3)
        t = _triangles(triangles, p.shape[0])
        sh = tuple(np.asarray(shape).reshape(-1).tolist())
        if len(sh) != 2:
            raise ShapeatlasError(f"Expected `shape` to be (height, width), got {shape!r}")
        h = check_positive_int(sh[0], "shape[0]")
        w = check_positive_int(sh[1], "shape[1]")
        self._core = _core.PiecewiseAffineCore(p, t, w, h)
        self._points = _readonly(p)
        self._triangles = _readonly(t.astype(np.int64))
        self._shape = (h, w)
        k = self._core.pixels.astype(np.int64)
        self._pixels = _readonly(np.stack([k % w, k // w], axis=1))

    def __reduce__(self) -> Any:
        return (PiecewiseAffineWarp, (self._points, self._triangles, self._shape))

    def __repr__(self) -> str:
        return (
            f"PiecewiseAffineWarp({self._points.shape[0]} points, {self._triangles.shape[0]} "
            f"triangles, {self.size} pixels of a {self._shape[0]}×{self._shape[1]} frame)"
        )

    @property
    def points(self) -> NDArray[np.float64]:
        """(L, 2) the reference shape."""
        return self._points

    @property
    def triangles(self) -> NDArray[np.int64]:
        """(T, 3) the triangles."""
        return self._triangles

    @property
    def shape(self) -> tuple[int, int]:
        """The frame ``(height, width)``."""
        return self._shape

    @property
    def size(self) -> int:
        """Number of sampled pixels ``P`` (the length of a texture vector)."""
        return int(self._core.size)

    @property
    def pixels(self) -> NDArray[np.int64]:
        """(P, 2) the sampled pixels ``(x, y)``, row by row."""
        return self._pixels

    @property
    def mask(self) -> NDArray[np.bool_]:
        """(height, width) bool: the sampled pixels."""
        m = np.zeros(self._shape, dtype=bool)
        m[self._pixels[:, 1], self._pixels[:, 0]] = True
        return m

    def warp(self, image: Any, points: Any) -> NDArray[np.float64]:
        """Sample ``image`` at the sampled pixels moved onto ``points``.

        Parameters
        ----------
        image : (H, W) array_like
            Any real dtype (float32 and float64 are read in place).
        points : (L, 2) float64
            The shape in ``image``'s pixel coordinates.

        Returns
        -------
        (P,) float64
            The shape-free patch, in the order of :attr:`pixels`.
        """
        img = _image(image, "image")
        p = as_points(points, "points", dim=2)  # the core checks the count
        return self._core.warp(img, p)

    def positions(self, points: Any) -> NDArray[np.float64]:
        """(P, 2): where each sampled pixel lies when the triangles are moved onto
        ``points (L, 2)``."""
        p = as_points(points, "points", dim=2)  # the core checks the count
        return self._core.positions(p)

    def image(self, values: Any, fill: float = float("nan")) -> NDArray[np.float64]:
        """The frame ``(height, width)`` with ``values (P,)`` at the sampled pixels and
        ``fill`` elsewhere."""
        v = as_array(values, "values", finite=False)
        if v.shape != (self.size,):
            raise ShapeatlasError(f"Expected `values` to have shape ({self.size},), got {v.shape}")
        return self._core.paint(v, float(fill))

    def __call__(self, image: Any, points: Any, fill: float = float("nan")) -> NDArray[np.float64]:
        """``image`` warped onto the frame: :meth:`warp` painted by :meth:`image`."""
        return self.image(self.warp(image, points), fill)


def delaunay(points: Any) -> NDArray[np.int64]:
    """(T, 3) a Delaunay triangulation of ``points (L, 2)`` (scipy), without the
    near-degenerate slivers of its convex hull."""
    from scipy.spatial import Delaunay

    p = as_points(points, "points", dim=2, min_points=3)
    t = Delaunay(p).simplices.astype(np.int64)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    extent = float(np.ptp(p, axis=0).max())
    keep = area > 1e-6 * extent * extent
    return t[keep]


def piecewise_affine_warp(
    image: Any,
    source: Any,
    target: Any,
    shape: Any,
    triangles: Any = None,
    fill: float = float("nan"),
) -> NDArray[np.float64]:
    """``image`` warped so that its points ``source`` land on ``target``.

    Parameters
    ----------
    image : (H, W) array_like
    source : (L, 2) float64
        Points in ``image`` (``(x, y)`` pixels).
    target : (L, 2) float64
        Where they go in the output.
    shape : (2,) int
        The output ``(height, width)``.
    triangles : (T, 3) int, optional
        Default: the Delaunay triangulation of ``target``.
    fill : float
        Value outside the triangles.

    Returns
    -------
    (height, width) float64

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.appearance import piecewise_affine_warp
    >>> image = np.add.outer(np.arange(32.0), np.zeros(32))
    >>> corners = np.array([[0.0, 0.0], [31.0, 0.0], [31.0, 31.0], [0.0, 31.0]])
    >>> warped = piecewise_affine_warp(image, corners, corners + [0.0, 2.0], (32, 32))
    >>> warped.shape
    (32, 32)
    """
    t = delaunay(target) if triangles is None else triangles
    return PiecewiseAffineWarp(target, t, shape)(image, source, fill)


# -- the model --------------------------------------------------------------------------------


def _pyramid(image: NDArray[Any], levels: int) -> list[NDArray[np.float32]]:
    """Level ``l`` is the mean of ``2^l × 2^l`` blocks; its pixel ``i`` is centred on
    full-resolution coordinate ``2^l i + (2^l - 1) / 2``."""
    out = [contiguous(image, np.float32)]
    for _ in range(1, levels):
        a = out[-1]
        h, w = (a.shape[0] // 2) * 2, (a.shape[1] // 2) * 2
        if h < 2 or w < 2:
            raise ShapeatlasError(
                f"Expected an image large enough for the pyramid's levels, got {image.shape}"
            )
        b = a[:h, :w].reshape(h // 2, 2, w // 2, 2).mean(axis=(1, 3), dtype=np.float32)
        out.append(contiguous(b, np.float32))
    return out


def _to_level(x: NDArray[np.float64], level: int) -> NDArray[np.float64]:
    s = 2.0**level
    return (x - (s - 1.0) / 2.0) / s


def _normalize(g: NDArray[np.float64]) -> NDArray[np.float64]:
    g = g - g.mean()
    sd = g.std()
    return g / sd if sd > 1e-12 else g


def _pose_matrix(pose: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(a, b, tx, ty)`` → ``x ↦ A x + t`` with ``A = [[1+a, -b], [b, 1+a]]``."""
    a, b, tx, ty = pose
    return np.array([[1.0 + a, -b], [b, 1.0 + a]]), np.array([tx, ty])


def _pose_of(m: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([m[0, 0] - 1.0, m[1, 0], t[0], t[1]])


def _compose_inverse(pose: NDArray[np.float64], delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``T ∘ δT⁻¹``: the pose that a displacement ``δ`` applied to it would have come from."""
    m, t = _pose_matrix(pose)
    dm, dt = _pose_matrix(delta)
    di = np.linalg.inv(dm)
    return _pose_of(m @ di, t - m @ di @ dt)


def _compose(pose: NDArray[np.float64], delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """``T ∘ δT``."""
    m, t = _pose_matrix(pose)
    dm, dt = _pose_matrix(delta)
    return _pose_of(m @ dm, m @ dt + t)


def _apply(pose: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    m, t = _pose_matrix(pose)
    return x @ m.T + t


@dataclass(frozen=True)
class _Level:
    """One resolution: the reference frame, the texture and combined models and the update."""

    level: int
    warp: PiecewiseAffineWarp
    offset: NDArray[np.float64]
    texture: ShapeModel
    weights: NDArray[np.float64]
    combined: ShapeModel
    shape_of_c: NDArray[np.float64] = field(repr=False)  # (2L, Kc): model-frame shape per c
    texture_of_c: NDArray[np.float64] = field(repr=False)  # (P, Kc): texture per c
    update: NDArray[np.float64] = field(repr=False)  # (Kc + 4, P): R
    pose_steps: NDArray[np.float64] = field(repr=False)  # (4,) scale of the pose displacements
    # project-out: J (P, Ks + 4) of the residual with the texture subspace projected out,
    # per standardized shape coefficient and pose parameter, and the training residual energy
    shape_jacobian: NDArray[np.float64] = field(repr=False)
    residual_energy: float = 0.0


@dataclass(frozen=True)
class AppearanceFit:
    """An :meth:`AppearanceModel.fit` result.

    Attributes
    ----------
    landmarks : (L, 2) float64
        The fitted landmarks in the image.
    params : (Kc,) float64
        Standardized combined coefficients at full resolution (of the fitted shape and the
        texture under it, for ``method="project-out"``): :meth:`AppearanceModel.instance`
        renders them.
    shape_params : (Ks,) float64
        Standardized coefficients of the fitted shape in :attr:`AppearanceModel.shape_model`.
    pose : SimilarityTransform
        Model frame → image.
    residual : float
        Final RMS texture residual (normalized intensity units).
    iterations : int
        Accepted updates, all levels together.
    converged : bool
        Whether the last level stopped because no step lowered the residual (rather than at
        ``max_iter``).
    history : (n,) float64
        RMS texture residual after each accepted update (and the start of each level).
    history_level : (n,) int
        The pyramid level of each entry of ``history``.
    trajectory : (n, L, 2) float64
        The landmarks at each entry of ``history`` (the convergence curve in pixels, when
        the true landmarks are known).
    """

    landmarks: NDArray[np.float64]
    params: NDArray[np.float64]
    shape_params: NDArray[np.float64]
    pose: SimilarityTransform
    residual: float
    iterations: int
    converged: bool
    history: NDArray[np.float64]
    history_level: NDArray[np.int64]
    trajectory: NDArray[np.float64]


def _check_training(images: Any, landmarks: Any) -> tuple[list[NDArray[Any]], NDArray[np.float64]]:
    if isinstance(images, np.ndarray) and images.ndim == 3:
        imgs = list(images)
    elif isinstance(images, Sequence) and not isinstance(images, (str, bytes)):
        imgs = list(images)
    else:
        raise TypeError(
            f"Expected `images` to be a sequence of 2D images, got {type(images).__name__}"
        )
    if isinstance(landmarks, np.ndarray) and landmarks.ndim == 3:
        lms_in = list(landmarks)
    elif isinstance(landmarks, Sequence) and not isinstance(landmarks, (str, bytes)):
        lms_in = list(landmarks)
    else:
        raise TypeError(
            "Expected `landmarks` to be a sequence of (L, 2) arrays, got "
            f"{type(landmarks).__name__}"
        )
    if len(imgs) != len(lms_in):
        raise ShapeatlasError(
            f"Expected `landmarks` to have one shape per image ({len(imgs)}), got {len(lms_in)}"
        )
    if len(imgs) < 2:
        raise ShapeatlasError(f"Expected `images` to have at least 2 images, got {len(imgs)}")
    out: list[NDArray[Any]] = []
    for i, im in enumerate(imgs):
        a = _image(im, f"images[{i}]")
        if out and a.shape != out[0].shape:
            raise ShapeatlasError(
                f"Expected `images[{i}]` to have the shape of `images[0]` {out[0].shape}, "
                f"got {a.shape}"
            )
        out.append(a)
    first = as_points(lms_in[0], "landmarks[0]", dim=2, min_points=3)
    lms = [first]
    for i, lm in enumerate(lms_in[1:], start=1):
        lms.append(as_points(lm, f"landmarks[{i}]", dim=2, n=first.shape[0]))
    return out, np.stack(lms)


_AAM_FORMAT = "shapeatlas-aam-1"


class AppearanceModel:
    """A multi-resolution active appearance model. Immutable; build one with :meth:`build`.

    Attributes
    ----------
    shape_model : ShapeModel
        The 2D shape PCA in the model frame (mean centred on the origin, in pixels).
    triangles : (T, 3) int64
        The triangles of the mean shape.
    image_shape : tuple[int, int]
        The training images' ``(height, width)``.
    n_levels : int
        Pyramid levels (0 is full resolution).
    """

    def __init__(
        self,
        shape_model: ShapeModel,
        triangles: NDArray[np.int64],
        levels: Sequence[_Level],
        image_shape: tuple[int, int],
    ) -> None:
        self._shape = shape_model
        self._triangles = _readonly(triangles)
        self._levels = tuple(levels)
        self._image_shape = image_shape

    def __reduce__(self) -> Any:
        return (AppearanceModel, (self._shape, self._triangles, self._levels, self._image_shape))

    def __repr__(self) -> str:
        lv = self._levels[0]
        return (
            f"AppearanceModel({self._shape.n_points} landmarks, {self._shape.n_modes} shape / "
            f"{lv.texture.n_modes} texture / {lv.combined.n_modes} combined modes, "
            f"{lv.warp.size} pixels, {self.n_levels} levels)"
        )

    @property
    def shape_model(self) -> ShapeModel:
        return self._shape

    @property
    def triangles(self) -> NDArray[np.int64]:
        return self._triangles

    @property
    def image_shape(self) -> tuple[int, int]:
        return self._image_shape

    @property
    def n_levels(self) -> int:
        return len(self._levels)

    @property
    def n_params(self) -> int:
        """Number of combined modes at full resolution (the length of ``params``)."""
        return self._levels[0].combined.n_modes

    def texture_model(self, level: int = 0) -> ShapeModel:
        """The texture PCA of ``level`` (``(P, 1)`` points: one per sampled pixel)."""
        return self._levels[self._level_index(level)].texture

    def combined_model(self, level: int = 0) -> ShapeModel:
        """The combined PCA of ``level``, over ``[W_s b_s; b_g]``."""
        return self._levels[self._level_index(level)].combined

    def shape_weights(self, level: int = 0) -> NDArray[np.float64]:
        """(Ks,) the weights ``W_s`` of the shape coefficients at ``level``."""
        return self._levels[self._level_index(level)].weights

    def reference(self, level: int = 0) -> PiecewiseAffineWarp:
        """The reference frame (mean shape, triangles, sampled pixels) of ``level``."""
        return self._levels[self._level_index(level)].warp

    def _level_index(self, level: int) -> int:
        lv = check_positive_int(level, "level", minimum=0)
        if lv >= self.n_levels:
            raise ShapeatlasError(f"Expected `level` to be in [0, {self.n_levels}), got {lv}")
        return lv

    # -- build --------------------------------------------------------------------------------

    @classmethod
    def build(
        cls,
        images: Any,
        landmarks: Any,
        *,
        triangles: Any = None,
        levels: int = 3,
        shape_variance: float = 0.98,
        texture_variance: float = 0.98,
        combined_variance: float = 0.98,
        weighting: str = "displacement",
        max_jacobian_images: int = 24,
    ) -> AppearanceModel:
        """An appearance model of ``images`` with their ``landmarks``.

        Parameters
        ----------
        images : sequence of (H, W) arrays, or (N, H, W)
            Grey-level training images, all of the same size.
        landmarks : sequence of (L, 2) arrays, or (N, L, 2)
            The same ``L`` points on every image, ``(x, y)`` pixels.
        triangles : (T, 3) int, optional
            Triangles over the landmarks; default: Delaunay of the mean shape.
        levels : int
            Pyramid levels (each halves the resolution).
        shape_variance, texture_variance, combined_variance : float
            Fraction of the variance each PCA keeps, in (0, 1].
        weighting : {"displacement", "variance"}
            ``W_s`` from displaced shape coefficients (the seed's, Cootes et al. 1998), or
            ``sqrt(Σλ_g / Σλ_s)`` (Cootes et al. 2001).
        max_jacobian_images : int
            Training images used to estimate the update matrix and the weights (the first
            ones in a fixed, spread-out order).
        """
        imgs, lms = _check_training(images, landmarks)
        n_levels = check_positive_int(levels, "levels")
        fracs = {
            "shape_variance": shape_variance,
            "texture_variance": texture_variance,
            "combined_variance": combined_variance,
        }
        for k, v in fracs.items():
            f = check_real(v, k)
            if not 0.0 < f <= 1.0:
                raise ShapeatlasError(f"Expected `{k}` to be in (0, 1], got {f}")
        if weighting not in ("displacement", "variance"):
            raise ShapeatlasError(
                f"Expected `weighting` to be 'displacement' or 'variance', got {weighting!r}"
            )
        n_jac = check_positive_int(max_jacobian_images, "max_jacobian_images")

        # shape: GPA, then the model frame = the mean's pixels, centred on the origin
        gpa = generalized_procrustes(lms, scaling=True)
        aligned = np.asarray(gpa.aligned)
        aligned = aligned - aligned.mean(axis=1, keepdims=True)
        shape_model = ShapeModel.build(aligned, variance_kept=float(shape_variance))
        mean = shape_model.mean
        tri = delaunay(mean) if triangles is None else _triangles(triangles, mean.shape[0])
        tri = np.asarray(tri, dtype=np.int64)
        poses = np.stack([_pose_from(mean, lm) for lm in lms])
        b_s = (
            shape_model.project(
                np.stack([_apply_inverse(p, lm) for p, lm in zip(poses, lms, strict=True)])
            )
            * shape_model.std
        )
        order = np.linspace(0, len(imgs) - 1, min(n_jac, len(imgs))).round().astype(int)
        order = np.unique(order)

        all_pyramids = [_pyramid(im, n_levels) for im in imgs]
        built = []
        for level in range(n_levels):
            pyramids = [p[level] for p in all_pyramids]
            ref = mean / 2.0**level
            lo = ref.min(axis=0)
            offset = 1.0 - lo
            size = np.ceil(ref.max(axis=0) - lo).astype(int) + 3
            if (size < 4).any():
                raise ShapeatlasError(
                    f"Expected `levels` to leave the shape at least a few pixels wide at the "
                    f"coarsest level, got {n_levels} levels for a shape "
                    f"{np.ptp(mean, axis=0).round(1).tolist()} pixels across"
                )
            warp = PiecewiseAffineWarp(ref + offset, tri, (int(size[1]), int(size[0])))
            if warp.size < 8:
                raise ShapeatlasError(
                    f"Expected `levels` to leave at least 8 pixels in the shape at level "
                    f"{level}, got {warp.size}"
                )
            textures = np.stack(
                [
                    _normalize(warp.warp(im, _to_level(lm, level)))
                    for im, lm in zip(pyramids, lms, strict=True)
                ]
            )
            texture = ShapeModel.build(textures[:, :, None], variance_kept=float(texture_variance))
            b_g = texture.project(textures[:, :, None]) * texture.std

            if weighting == "variance":
                r = np.sqrt(texture.variance.sum() / shape_model.variance.sum())
                weights = np.full(shape_model.n_modes, r)
            else:
                weights = _displacement_weights(
                    shape_model,
                    warp,
                    [pyramids[i] for i in order],
                    poses[order],
                    b_s[order],
                    textures[order],
                    level,
                )
            joint = np.concatenate([b_s * weights, b_g], axis=1)
            combined = ShapeModel.build(joint[:, :, None], variance_kept=float(combined_variance))
            lvl = _make_level(level, warp, offset, texture, weights, combined, shape_model)
            c_train = combined.project(joint[:, :, None])
            train = [pyramids[i] for i in order]
            jac = _jacobian(
                lambda im, c, pose, lvl=lvl: _residual(lvl, shape_model.mean, im, c, pose)[0],
                train,
                poses[order],
                c_train[order],
                lvl.pose_steps,
            )
            beta_train = b_s[order] / shape_model.std
            jac_po = _jacobian(
                lambda im, b, pose, lvl=lvl: _residual_po(lvl, shape_model, im, b, pose)[0],
                train,
                poses[order],
                beta_train,
                lvl.pose_steps,
            )
            energy = np.mean(
                [
                    float(np.sum(_residual_po(lvl, shape_model, im, b, pose)[0] ** 2))
                    for im, b, pose in zip(train, beta_train, poses[order], strict=True)
                ]
            )
            built.append(
                replace(
                    lvl,
                    update=_readonly(np.linalg.pinv(jac)),
                    shape_jacobian=_readonly(jac_po),
                    residual_energy=float(energy),
                )
            )
        return cls(shape_model, tri, built, imgs[0].shape)

    # -- files ------------------------------------------------------------------------------

    def save(self, path: Any) -> None:
        """Write the model to ``path`` (``.npz``, no pickles; written atomically)."""
        from .io import write_tagged_npz

        arrays: dict[str, Any] = {
            "triangles": self._triangles,
            "image_shape": np.asarray(self._image_shape, dtype=np.int64),
            "n_levels": np.array(self.n_levels),
        }
        _put_model(arrays, "shape", self._shape)
        for lv in self._levels:
            k = f"level{lv.level}"
            arrays[f"{k}/points"] = lv.warp.points
            arrays[f"{k}/frame"] = np.asarray(lv.warp.shape, dtype=np.int64)
            arrays[f"{k}/offset"] = lv.offset
            arrays[f"{k}/weights"] = lv.weights
            arrays[f"{k}/update"] = lv.update
            arrays[f"{k}/pose_steps"] = lv.pose_steps
            arrays[f"{k}/shape_jacobian"] = lv.shape_jacobian
            arrays[f"{k}/residual_energy"] = np.array(lv.residual_energy)
            _put_model(arrays, f"{k}/texture", lv.texture)
            _put_model(arrays, f"{k}/combined", lv.combined)
        write_tagged_npz(path, _AAM_FORMAT, arrays)

    @classmethod
    def load(cls, path: Any) -> AppearanceModel:
        """A model written by :meth:`save`."""
        from .io import read_tagged_npz

        a = read_tagged_npz(path, _AAM_FORMAT, "AppearanceModel.save")
        shape_model = _get_model(a, "shape")
        tri = a["triangles"].astype(np.int64)
        levels = []
        for level in range(int(a["n_levels"])):
            k = f"level{level}"
            frame = tuple(int(x) for x in a[f"{k}/frame"])
            levels.append(
                _make_level(
                    level,
                    PiecewiseAffineWarp(a[f"{k}/points"], tri, frame),
                    a[f"{k}/offset"],
                    _get_model(a, f"{k}/texture"),
                    a[f"{k}/weights"],
                    _get_model(a, f"{k}/combined"),
                    shape_model,
                    update=a[f"{k}/update"],
                    pose_steps=a[f"{k}/pose_steps"],
                    shape_jacobian=a[f"{k}/shape_jacobian"],
                    residual_energy=float(a[f"{k}/residual_energy"]),
                )
            )
        shape = tuple(int(x) for x in a["image_shape"])
        return cls(shape_model, tri, levels, (shape[0], shape[1]))

    # -- instances ----------------------------------------------------------------------------

    def _check_params(self, params: Any, level: int) -> NDArray[np.float64]:
        k = self._levels[level].combined.n_modes
        if params is None:
            return np.zeros(k)
        c = as_array(params, "params").reshape(-1)
        if c.shape[0] > k:
            raise ShapeatlasError(f"Expected `params` to have at most {k} values, got {c.shape[0]}")
        return np.concatenate([c, np.zeros(k - c.shape[0])])

    def shape(self, params: Any = None, level: int = 0) -> NDArray[np.float64]:
        """(L, 2) the model-frame shape of standardized combined ``params`` (default: the
        mean)."""
        lv = self._levels[self._level_index(level)]
        c = self._check_params(params, lv.level)
        return self._shape.mean + (lv.shape_of_c @ c).reshape(-1, 2)

    def texture(self, params: Any = None, level: int = 0) -> NDArray[np.float64]:
        """(P,) the shape-free texture of ``params`` at ``level`` (normalized intensities)."""
        lv = self._levels[self._level_index(level)]
        c = self._check_params(params, lv.level)
        return lv.texture.mean[:, 0] + lv.texture_of_c @ c

    def instance(self, params: Any = None, level: int = 0) -> NDArray[np.float64]:
        """The image of ``params``: its texture drawn on its shape, in the reference frame
        of ``level`` (NaN outside the shape).

        Parameters
        ----------
        params : (k,) array_like, optional
            Standardized combined coefficients of the first ``k`` modes (the rest 0).
        """
        lv = self._levels[self._level_index(level)]
        ref = lv.warp
        frame = ref.image(
            self.texture(params, lv.level), fill=float(np.mean(self.texture(None, lv.level)))
        )
        pts = self.shape(params, lv.level) / 2.0**lv.level + lv.offset
        t = self._triangles
        # the instance's frame, large enough for the moved shape
        lo = np.floor(np.minimum(pts.min(axis=0), 0.0))
        hi = np.ceil(np.maximum(pts.max(axis=0), np.array(ref.shape[::-1]) - 1.0))
        size = (hi - lo + 1).astype(int)
        out = PiecewiseAffineWarp(pts - lo, t, (int(size[1]), int(size[0])))
        return out(frame, ref.points)

    # -- search -------------------------------------------------------------------------------

    def _params_at(
        self,
        lv: _Level,
        image: NDArray[np.float32],
        shape: NDArray[np.float64],
        pose: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Standardized combined coefficients of a model-frame ``shape`` and the texture under
        it."""
        sm = self._shape
        b_s = sm.project(shape) * sm.std
        pts = _apply(pose, shape)
        g = _normalize(lv.warp._core.warp(image, _to_level(pts, lv.level)))
        b_g = lv.texture.project(g[:, None]) * lv.texture.std
        c = lv.combined.project(np.concatenate([b_s * lv.weights, b_g])[:, None])
        return np.clip(c, -3.0, 3.0)

    def fit(
        self,
        image: Any,
        init: Any,
        *,
        method: str = "combined",
        max_iter: int = 30,
        tol: float = 1e-4,
        shape_prior: float = 0.1,
    ) -> AppearanceFit:
        """Fit the model to ``image``, coarse to fine.

        Parameters
        ----------
        image : (H, W) array_like
            Of the training images' size.
        init : (L, 2) array_like or SimilarityTransform
            A first guess of the landmarks (e.g. the mean shape placed near the object; its
            pose and shape start the search), or the model frame → image transform (the
            search starts from the mean shape).
        method : {"project-out", "combined"}
            ``"combined"``: Cootes et al.'s search of the combined coefficients ``c`` and the
            pose by the learned update ``δp = R r`` (``R`` the pseudo-inverse of the averaged
            training Jacobian). ``"project-out"``: the shape coefficients and the pose alone,
            with the texture model's subspace projected out of the residual (texture
            variation the model knows does not move the shape; Matthews & Baker 2004) and the
            same learned Jacobian, as Gauss–Newton steps on
            ``|r|² + shape_prior · E₀ · |β|²`` (``E₀`` the training residual energy): it
            generalizes better to shapes outside the training set.
        max_iter : int
            Most accepted updates per level.
        tol : float
            A level ends when an update lowers the objective by less than this fraction.
        shape_prior : float
            Weight of the Gaussian shape prior of ``"project-out"`` (0: none).

        Returns
        -------
        AppearanceFit
        """
        img = _image(image, "image")
        if img.shape != self._image_shape:
            raise ShapeatlasError(
                f"Expected `image` to have the training images' shape {self._image_shape}, "
                f"got {img.shape}"
            )
        if method not in ("project-out", "combined"):
            raise ShapeatlasError(
                f"Expected `method` to be 'project-out' or 'combined', got {method!r}"
            )
        iters = check_positive_int(max_iter, "max_iter")
        tol_f = check_real(tol, "tol")
        prior = check_real(shape_prior, "shape_prior")
        if prior < 0:
            raise ShapeatlasError(f"Expected `shape_prior` to be >= 0, got {prior}")
        sm = self._shape
        if isinstance(init, SimilarityTransform):
            if init.dim != 2:
                raise ShapeatlasError(f"Expected `init` to be a 2D transform, got {init.dim}D")
            m = init.scale * init.rotation
            pose = _pose_of(m, init.translation)
            shape = sm.mean
        else:
            pts0 = as_points(init, "init", dim=2, n=sm.n_points)
            pose = _pose_from(sm.mean, pts0)
            shape = _apply_inverse(pose, pts0)
        pyr = _pyramid(img, self.n_levels)
        history: list[float] = []
        hist_level: list[int] = []
        traj: list[NDArray[np.float64]] = []
        total = 0
        converged = False
        coef = np.zeros(0)
        for li in range(self.n_levels - 1, -1, -1):
            lv = self._levels[li]
            im = pyr[li]
            search: _Search
            if method == "combined":
                search = _CombinedSearch(lv, sm, im)
                coef = self._params_at(lv, im, shape, pose)
            else:
                search = _ProjectOutSearch(lv, sm, im, prior)
                coef = np.clip(sm.project(shape), -3.0, 3.0)
            r, pts, e = search.evaluate(coef, pose)
            history.append(float(np.sqrt(r @ r / r.size)))
            hist_level.append(li)
            traj.append(pts)
            converged = False
            for _ in range(iters):
                dp = search.step(r, coef)
                for k in (1.0, 0.5, 0.25):
                    c2 = np.clip(coef - k * dp[:-4], -3.0, 3.0)
                    p2 = _compose_inverse(pose, k * dp[-4:])
                    r2, pts2, e2 = search.evaluate(c2, p2)
                    if e2 < e:
                        break
                else:
                    converged = True
                    break
                gain = (e - e2) / e if e > 0 else 0.0
                coef, pose, r, e, pts = c2, p2, r2, e2, pts2
                total += 1
                history.append(float(np.sqrt(r @ r / r.size)))
                hist_level.append(li)
                traj.append(pts)
                if gain < tol_f:
                    converged = True
                    break
            shape = search.shape(coef)
        lv0 = self._levels[0]
        if method == "combined":
            params, shape_params = coef, sm.project(shape)
        else:
            params, shape_params = self._params_at(lv0, pyr[0], shape, pose), coef
        m, t = _pose_matrix(pose)
        scale = float(np.sqrt(abs(np.linalg.det(m))))
        return AppearanceFit(
            landmarks=_readonly(traj[-1]),
            params=_readonly(params),
            shape_params=_readonly(shape_params),
            pose=SimilarityTransform(m / scale, scale, t),
            residual=float(history[-1]),
            iterations=total,
            converged=converged,
            history=_readonly(np.asarray(history)),
            history_level=_readonly(np.asarray(hist_level, dtype=np.int64)),
            trajectory=_readonly(np.stack(traj)),
        )


class _Search:
    """One level's search: the objective of the parameters and the update's step."""

    def __init__(self, lv: _Level, shape_model: ShapeModel, image: NDArray[np.float32]) -> None:
        self.lv, self.sm, self.image = lv, shape_model, image

    def evaluate(
        self, c: NDArray[np.float64], pose: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        raise NotImplementedError

    def step(self, r: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError

    def shape(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        raise NotImplementedError


class _CombinedSearch(_Search):
    """Combined coefficients and pose, ``δp = R r`` (Cootes et al. 2001)."""

    def evaluate(
        self, c: NDArray[np.float64], pose: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        r, pts = _residual(self.lv, self.sm.mean, self.image, c, pose)
        return r, pts, float(r @ r)

    def step(self, r: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.lv.update @ r

    def shape(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.sm.mean + (self.lv.shape_of_c @ c).reshape(-1, 2)


class _ProjectOutSearch(_Search):
    """Shape coefficients and pose, texture projected out, Gauss–Newton with a shape prior."""

    def __init__(
        self, lv: _Level, shape_model: ShapeModel, image: NDArray[np.float32], prior: float
    ) -> None:
        super().__init__(lv, shape_model, image)
        jac = lv.shape_jacobian
        self.mu = prior * lv.residual_energy
        reg = np.zeros(jac.shape[1])
        reg[: shape_model.n_modes] = self.mu
        self.hess = jac.T @ jac + np.diag(reg)

    def evaluate(
        self, c: NDArray[np.float64], pose: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        r, pts = _residual_po(self.lv, self.sm, self.image, c, pose)
        return r, pts, float(r @ r) + self.mu * float(c @ c)

    def step(self, r: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
        g = self.lv.shape_jacobian.T @ r
        g[: c.size] += self.mu * c
        return np.linalg.solve(self.hess, g)

    def shape(self, c: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.sm.mean + (self.sm.basis @ (self.sm.std * c)).reshape(-1, 2)


def _residual(
    lv: _Level,
    mean: NDArray[np.float64],
    image: NDArray[np.float32],
    c: NDArray[np.float64],
    pose: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The texture residual ``r = g_image - g_model`` of parameters ``(c, pose)`` at a level,
    and the landmarks ``(L, 2)`` in the image."""
    x = mean + (lv.shape_of_c @ c).reshape(-1, 2)
    pts = _apply(pose, x)
    g = _normalize(lv.warp._core.warp(image, _to_level(pts, lv.level)))
    return g - (lv.texture.mean[:, 0] + lv.texture_of_c @ c), pts


def _residual_po(
    lv: _Level,
    shape_model: ShapeModel,
    image: NDArray[np.float32],
    beta: NDArray[np.float64],
    pose: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The texture residual with the texture subspace projected out (independent shape
    coefficients ``beta``, standardized), and the landmarks ``(L, 2)`` in the image."""
    x = shape_model.mean + (shape_model.basis @ (shape_model.std * beta)).reshape(-1, 2)
    pts = _apply(pose, x)
    g = _normalize(lv.warp._core.warp(image, _to_level(pts, lv.level))) - lv.texture.mean[:, 0]
    b = lv.texture.basis
    return g - b @ (b.T @ g), pts


def _make_level(
    level: int,
    warp: PiecewiseAffineWarp,
    offset: NDArray[np.float64],
    texture: ShapeModel,
    weights: NDArray[np.float64],
    combined: ShapeModel,
    shape_model: ShapeModel,
    *,
    update: Any = None,
    pose_steps: Any = None,
    shape_jacobian: Any = None,
    residual_energy: float = 0.0,
) -> _Level:
    q = combined.basis * combined.std  # per standardized c
    ks = shape_model.n_modes
    return _Level(
        level=level,
        warp=warp,
        offset=_readonly(offset),
        texture=texture,
        weights=_readonly(weights),
        combined=combined,
        shape_of_c=_readonly(shape_model.basis @ (q[:ks] / weights[:, None])),
        texture_of_c=_readonly(texture.basis @ q[ks:]),
        update=_readonly(np.zeros((0, 0)) if update is None else update),
        pose_steps=_readonly(
            np.array([0.02, 0.02, 2.0**level, 2.0**level]) if pose_steps is None else pose_steps
        ),
        shape_jacobian=_readonly(np.zeros((0, 0)) if shape_jacobian is None else shape_jacobian),
        residual_energy=float(residual_energy),
    )


def _put_model(arrays: dict[str, Any], key: str, m: ShapeModel) -> None:
    arrays[f"{key}/mean"] = m.mean
    arrays[f"{key}/basis"] = m.basis
    arrays[f"{key}/variance"] = m.variance
    arrays[f"{key}/total_variance"] = np.array(m.total_variance)


def _get_model(a: dict[str, Any], key: str) -> ShapeModel:
    return ShapeModel(
        a[f"{key}/mean"],
        a[f"{key}/basis"],
        a[f"{key}/variance"],
        total_variance=float(a[f"{key}/total_variance"]),
    )


def _pose_from(mean: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.float64]:
    """The pose ``(a, b, tx, ty)`` of the similarity best mapping ``mean`` onto ``points``."""
    t = procrustes(mean, points, scaling=True)
    return _pose_of(t.scale * t.rotation, t.translation)


def _apply_inverse(pose: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    m, t = _pose_matrix(pose)
    return (x - t) @ np.linalg.inv(m).T


def _displacement_weights(
    shape_model: ShapeModel,
    warp: PiecewiseAffineWarp,
    images: Sequence[NDArray[np.float32]],
    poses: NDArray[np.float64],
    b_s: NDArray[np.float64],
    textures: NDArray[np.float64],
    level: int,
) -> NDArray[np.float64]:
    """``w_k``: the RMS change of the normalized texture per unit change of ``b_s[k]``,
    over the training images, ``b_s[k]`` displaced by ±0.5 standard deviations."""
    basis = shape_model.basis
    mean = shape_model.mean
    out = np.zeros(shape_model.n_modes)
    for k in range(shape_model.n_modes):
        d = 0.5 * shape_model.std[k]
        acc = 0.0
        n = 0
        for im, pose, b, g in zip(images, poses, b_s, textures, strict=True):
            for sgn in (-1.0, 1.0):
                bb = b.copy()
                bb[k] += sgn * d
                x = mean + (basis @ bb).reshape(-1, 2)
                g2 = _normalize(warp._core.warp(im, _to_level(_apply(pose, x), level)))
                acc += float(np.sum((g2 - g) ** 2)) / d**2
                n += 1
        out[k] = np.sqrt(acc / n)
    return np.maximum(out, 1e-12)


def _jacobian(
    residual: Any,
    images: Sequence[NDArray[np.float32]],
    poses: NDArray[np.float64],
    coefs: NDArray[np.float64],
    pose_steps: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``J (P, K + 4)``: the change of ``residual(image, coef, pose)`` per unit of each
    coefficient and pose parameter, averaged over the training images and displacements of
    ±0.25 and ±0.5 (coefficients, in standard deviations) or ±0.5 and ±1 ``pose_steps``."""
    k = coefs.shape[1]
    steps = np.concatenate([np.full(k, 1.0), 2.0 * pose_steps])
    jac: NDArray[np.float64] | None = None
    for im, pose, c in zip(images, poses, coefs, strict=True):
        r0 = residual(im, c, pose)
        if jac is None:
            jac = np.zeros((r0.size, k + 4))
        for j in range(k + 4):
            for mult in (-0.5, -0.25, 0.25, 0.5):
                d = mult * steps[j]
                dc = c.copy()
                dpose = np.zeros(4)
                if j < k:
                    dc[j] += d
                else:
                    dpose[j - k] = d
                jac[:, j] += (residual(im, dc, _compose(pose, dpose)) - r0) / (4.0 * d)
    assert jac is not None
    return jac / len(images)
