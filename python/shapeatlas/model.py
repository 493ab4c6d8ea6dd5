"""Statistical shape models: PCA of a population of shapes in correspondence.

A population of ``N`` shapes with ``V`` points in ``D`` dimensions is flattened to an
``(N, V·D)`` data matrix, point-interleaved (index ``v·D + d``, as Statismo stores it). The
model is the mean, an orthonormal basis ``(V·D, K)`` and the variances ``(K,)`` =
``σ²/(N−1)``. A shape is ``mean + basis @ (sqrt(variance) * beta)`` for standardized
coefficients ``beta`` (seed 002's ``S(Q)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._validation import as_array, as_vector, check_positive_int, is_mesh_like

__all__ = ["ShapeModel", "stack_shapes"]


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _check_faces(faces: Any, n_points: int) -> NDArray[np.int64]:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise ValueError(f"Expected `faces` to be an (F, 3) integer array, got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= n_points):
        raise ValueError(f"Expected `faces` to index the {n_points} points, got index {f.max()}")
    return _readonly(f.astype(np.int64))


def stack_shapes(
    shapes: Any, name: str = "shapes"
) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
    """Stack a population into an ``(N, V, D)`` float64 array.

    Parameters
    ----------
    shapes : (N, V, D) array_like, or sequence of (V, D) arrays or meshes
        Meshes are anything with ``.vertices`` and ``.faces`` (e.g. ``trimesh.Trimesh``).
    name : str
        Argument name for error messages.

    Returns
    -------
    stacked : (N, V, D) float64
    faces : (F, 3) int64 or None
        The faces of the first mesh, if meshes were given.
    """
    faces = None
    if isinstance(shapes, np.ndarray) and shapes.dtype != object:
        arr = as_array(shapes, name)
        if arr.ndim != 3:
            raise ValueError(f"Expected `{name}` to have shape (N, V, D), got {arr.shape}")
        return arr, None
    if not isinstance(shapes, Sequence) or isinstance(shapes, (str, bytes)):
        raise TypeError(
            f"Expected `{name}` to be an (N, V, D) array or a sequence of (V, D) arrays or "
            f"meshes, got {type(shapes).__name__}"
        )
    if len(shapes) == 0:
        raise ValueError(f"Expected `{name}` to hold at least 1 shape, got 0")
    items: list[NDArray[np.float64]] = []
    for i, s in enumerate(shapes):
        if is_mesh_like(s):
            if faces is None:
                faces = np.asarray(s.faces, dtype=np.int64)
            s = s.vertices
        a = as_array(s, f"{name}[{i}]")
        if a.ndim != 2:
            raise ValueError(f"Expected `{name}[{i}]` to have shape (V, D), got {a.shape}")
        if items and a.shape != items[0].shape:
            raise ValueError(
                f"Expected every shape in `{name}` to have shape {items[0].shape} (the shape of "
                f"`{name}[0]`; shapes must be in correspondence), got {a.shape} for `{name}[{i}]`"
            )
        items.append(a)
    return np.ascontiguousarray(np.stack(items)), faces


class ShapeModel:
    """A linear statistical shape model (PCA). Immutable.

    Build one with :meth:`ShapeModel.build`; the constructor assembles a model from its parts
    (e.g. read from a file).

    Parameters
    ----------
    mean : (V, D) float64
        Mean shape.
    basis : (V·D, K) float64
        Orthonormal modes, point-interleaved.
    variance : (K,) float64
        Variance of each mode, positive, decreasing.
    faces : (F, 3) int, optional
        Triangles of the mean mesh, if the shapes are meshes.
    total_variance : float, optional
        Total variance of the training population (default: ``variance.sum()``).
    noise_variance : float
        Isotropic noise variance (probabilistic PCA).
    scores : (N, K) float64, optional
        Standardized coefficients of the training shapes.
    """

    _faces: NDArray[np.int64] | None
    __slots__ = (
        "_mean",
        "_basis",
        "_variance",
        "_faces",
        "_total_variance",
        "_noise_variance",
        "_scores",
        "_method",
    )

    def __init__(
        self,
        mean: Any,
        basis: Any,
        variance: Any,
        *,
        faces: Any = None,
        total_variance: float | None = None,
        noise_variance: float = 0.0,
        scores: Any = None,
    ) -> None:
        mean_a = as_array(mean, "mean")
        if mean_a.ndim != 2:
            raise ValueError(f"Expected `mean` to have shape (V, D), got {mean_a.shape}")
        p = mean_a.size
        var = as_vector(variance, "variance")
        k = var.shape[0]
        basis_a = as_array(basis, "basis")
        if basis_a.shape != (p, k):
            raise ValueError(f"Expected `basis` to have shape ({p}, {k}), got {basis_a.shape}")
        if k and not (var > 0).all():
            raise ValueError(f"Expected `variance` to hold positive values, got {var.min()}")
        self._mean = _readonly(mean_a)
        self._basis = _readonly(basis_a)
        self._variance = _readonly(var)
        self._faces = None if faces is None else _check_faces(faces, mean_a.shape[0])
        self._total_variance = float(var.sum() if total_variance is None else total_variance)
        self._noise_variance = float(noise_variance)
        self._scores = None if scores is None else _readonly(as_array(scores, "scores"))
        self._method = "given"
        self._post_init()

    def _post_init(self) -> None:
        """Subclasses' own attributes (every constructor path ends here)."""

    # ------------------------------------------------------------------ building
    @classmethod
    def build(
        cls,
        shapes: Any,
        n_modes: int | None = None,
        variance_kept: float | None = None,
        *,
        method: str = "auto",
    ) -> ShapeModel:
        """Build the model of a population in correspondence.

        Parameters
        ----------
        shapes : (N, V, D) array_like, or sequence of N (V, D) arrays or meshes
            The training shapes, ``N >= 2``; meshes (``trimesh.Trimesh``) keep the first
            one's faces.
        n_modes : int, optional
            Keep at most this many modes.
        variance_kept : float, optional
            Keep the fewest modes explaining at least this fraction of the variance, in (0, 1].
        method : {"auto", "svd", "gram"}
            Thin SVD of the data, or the ``N × N`` Gram eigenproblem (fast when ``V·D ≫ N``);
            ``"auto"`` picks Gram when ``V·D >= 4 N``. Both give the same model up to the sign
            of each mode.

        Returns
        -------
        ShapeModel
        """
        data, faces = stack_shapes(shapes)
        n, v, d = data.shape
        if n < 2:
            raise ValueError(f"Expected `shapes` to hold at least 2 shapes, got {n}")
        if n_modes is not None:
            n_modes = check_positive_int(n_modes, "n_modes")
        if variance_kept is not None:
            vk = float(variance_kept)
            if not 0.0 < vk <= 1.0:
                raise ValueError(f"Expected `variance_kept` to be a fraction in (0, 1], got {vk}")
            variance_kept = vk
        if method not in ("auto", "svd", "gram"):
            raise ValueError(
                f"Expected `method` to be one of 'auto', 'svd', 'gram', got {method!r}"
            )
        r = _core.pca_fit(data.reshape(n, v * d), n_modes, variance_kept, method)
        # the core's arrays are valid by construction: no second validation pass
        model = cls.__new__(cls)
        model._mean = _readonly(r["mean"].reshape(v, d))
        model._basis = _readonly(r["basis"])
        model._variance = _readonly(r["variance"])
        model._faces = None if faces is None else _check_faces(faces, v)
        model._total_variance = float(r["total_variance"])
        model._noise_variance = float(r["noise_variance"])
        model._scores = _readonly(r["scores"])
        model._method = r["method"]
        model._post_init()
        return model

    # ------------------------------------------------------------------ attributes
    @property
    def mean(self) -> NDArray[np.float64]:
        """(V, D) float64: the mean shape."""
        return self._mean

    @property
    def basis(self) -> NDArray[np.float64]:
        """(V·D, K) float64: orthonormal modes, point-interleaved."""
        return self._basis

    @property
    def variance(self) -> NDArray[np.float64]:
        """(K,) float64: variance of each mode, decreasing."""
        return self._variance

    @property
    def std(self) -> NDArray[np.float64]:
        """(K,) float64: standard deviation of each mode."""
        return np.sqrt(self._variance)

    @property
    def explained_variance_ratio(self) -> NDArray[np.float64]:
        """(K,) float64: fraction of the training population's total variance per mode."""
        t = self._total_variance if self._total_variance > 0 else 1.0
        return self._variance / t

    @property
    def total_variance(self) -> float:
        """Total variance of the training population."""
        return self._total_variance

    @property
    def noise_variance(self) -> float:
        """Isotropic noise variance (probabilistic PCA: unexplained variance per dimension)."""
        return self._noise_variance

    @property
    def n_modes(self) -> int:
        """Number of modes ``K``."""
        return int(self._variance.shape[0])

    @property
    def n_points(self) -> int:
        """Number of points ``V``."""
        return int(self._mean.shape[0])

    @property
    def dim(self) -> int:
        """Dimension ``D`` of the points."""
        return int(self._mean.shape[1])

    @property
    def faces(self) -> NDArray[np.int64] | None:
        """(F, 3) int64 triangles of the mean mesh, or None."""
        return self._faces

    @property
    def scores(self) -> NDArray[np.float64] | None:
        """(N, K) standardized coefficients of the training shapes, or None."""
        return self._scores

    @property
    def method(self) -> str:
        """Decomposition used to build the model (``"svd"``, ``"gram"`` or ``"given"``)."""
        return self._method

    def __repr__(self) -> str:
        mesh = f", {self._faces.shape[0]} faces" if self._faces is not None else ""
        return (
            f"ShapeModel({self.n_points} points in {self.dim}D{mesh}, {self.n_modes} modes, "
            f"{100 * float(self.explained_variance_ratio.sum()):.1f}% of the variance)"
        )

    # ------------------------------------------------------------------ operations
    def _shape_array(self, shape: Any, name: str) -> NDArray[np.float64]:
        a = as_array(shape, name)
        v, d = self._mean.shape
        if a.shape == (v, d) or (a.ndim == 3 and a.shape[1:] == (v, d)):
            return a
        if a.shape == (v * d,):
            return a.reshape(v, d)
        raise ValueError(f"Expected `{name}` to have shape ({v}, {d}), got {a.shape}")

    def project(self, shape: Any) -> NDArray[np.float64]:
        """Standardized coefficients of a shape.

        Parameters
        ----------
        shape : (V, D) array_like or mesh, or (M, V, D) for several shapes

        Returns
        -------
        beta : (K,) float64, or (M, K)
            ``basis.T @ (shape - mean) / sqrt(variance)``.
        """
        a = self._shape_array(shape, "shape")
        flat = (a - self._mean).reshape(*a.shape[:-2], -1)
        return (flat @ self._basis) / np.sqrt(self._variance)

    def instance(self, beta: Any = None) -> NDArray[np.float64]:
        """The shape ``mean + basis @ (sqrt(variance) * beta)``.

        Parameters
        ----------
        beta : (k,) array_like with k <= K, optional
            Standardized coefficients of the first ``k`` modes (the rest are 0); default: the mean.

        Returns
        -------
        (V, D) float64
        """
        if beta is None:
            return self._mean.copy()
        b = as_vector(beta, "beta")
        if b.shape[0] > self.n_modes:
            raise ValueError(
                f"Expected `beta` to have shape (k,) with k <= {self.n_modes}, got {b.shape}"
            )
        k = b.shape[0]
        flat = self._basis[:, :k] @ (np.sqrt(self._variance[:k]) * b)
        return self._mean + flat.reshape(self._mean.shape)

    def reconstruct(self, shape: Any) -> NDArray[np.float64]:
        """The model's closest shape to ``shape``: ``instance(project(shape))``, ``(V, D)``."""
        a = self._shape_array(shape, "shape")
        beta = self.project(a)
        coef = beta * np.sqrt(self._variance)
        return self._mean + (coef @ self._basis.T).reshape(a.shape)

    def mahalanobis(self, shape: Any) -> float:
        """Mahalanobis distance ``||beta||`` of a ``(V, D)`` shape within the model space."""
        a = self._shape_array(shape, "shape")
        if a.ndim != 2:
            raise ValueError(f"Expected `shape` to have shape {self._mean.shape}, got {a.shape}")
        return float(np.linalg.norm(self.project(a)))

    def sample(
        self, n: int = 1, seed: int | np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """Random shapes with ``beta ~ N(0, I)``.

        Parameters
        ----------
        n : int
            Number of shapes.
        seed : int or numpy Generator, optional
            Seed for reproducible samples.

        Returns
        -------
        (n, V, D) float64
        """
        n = check_positive_int(n, "n")
        rng = np.random.default_rng(seed)
        beta = rng.standard_normal((n, self.n_modes))
        flat = (beta * np.sqrt(self._variance)) @ self._basis.T
        return self._mean + flat.reshape(n, *self._mean.shape)

    def truncate(self, k: int) -> ShapeModel:
        """The model restricted to its first ``k`` modes, ``1 <= k <= K``."""
        k = check_positive_int(k, "k")
        if k > self.n_modes:
            raise ValueError(f"Expected `k` to be an integer in [1, {self.n_modes}], got {k}")
        p = self._basis.shape[0]
        noise = (self._total_variance - float(self._variance[:k].sum())) / (p - k) if p > k else 0.0
        m = ShapeModel(
            self._mean,
            self._basis[:, :k],
            self._variance[:k],
            faces=self._faces,
            total_variance=self._total_variance,
            noise_variance=max(noise, 0.0),
            scores=None if self._scores is None else self._scores[:, :k],
        )
        m._method = self._method
        return m

    # ------------------------------------------------------------------ files
    def save(self, path: Any) -> None:
        """Write the model atomically; the format from the suffix: ``.h5``/``.hdf5`` Statismo
        0.9 (opens in Scalismo and Statismo; float32 there, with a float64 copy that
        shapeatlas reads back), ``.npz`` (float64, no pickle)."""
        from .io import save_model

        save_model(self, path)

    @classmethod
    def load(cls, path: Any) -> ShapeModel:
        """Read a model written by :meth:`save`, or a Statismo 0.8/0.9 / Scalismo HDF5 file.

        Raises
        ------
        ValueError
            Naming the file when it is missing, truncated or not a shape model.
        """
        from .io import load_model_arrays

        return cls._from_arrays(load_model_arrays(path)[0])

    @classmethod
    def _from_arrays(cls, a: dict[str, Any]) -> Any:
        """A model of the arrays :func:`shapeatlas.io.load_model_arrays` reads."""
        return cls(
            a["mean"],
            a["basis"],
            a["variance"],
            faces=a["faces"],
            total_variance=a["total_variance"],
            noise_variance=a["noise_variance"],
            scores=a["scores"],
        )

    def mesh(self, beta: Any = None) -> Any:
        """The instance for ``beta`` as a ``trimesh.Trimesh`` (needs faces)."""
        if self._faces is None:
            raise ValueError("This model has no `faces`: build it from meshes to get meshes back")
        import trimesh

        return trimesh.Trimesh(self.instance(beta), self._faces, process=False)
