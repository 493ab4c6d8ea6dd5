"""Statistical shape models: PCA of a population of shapes in correspondence.

A population of ``N`` shapes with ``V`` points in ``D`` dimensions is flattened to an
``(N, V·D)`` data matrix, point-interleaved (index ``v·D + d``, as Statismo stores it). The
model is the mean, an orthonormal basis ``(V·D, K)`` and the variances ``(K,)`` =
``σ²/(N−1)``. A shape is ``mean + basis @ (sqrt(variance) * beta)`` for standardized
coefficients ``beta`` (the ``S(Q)`` of Dong et al.'s femur reconstruction).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import (
    as_array,
    as_index_array,
    as_vector,
    check_positive_int,
    check_real,
    is_mesh_like,
)
from ._core import ShapeatlasError

__all__ = ["ShapeModel", "stack_shapes"]


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _check_faces(faces: Any, n_points: int) -> NDArray[np.int64]:
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise ShapeatlasError(f"Expected `faces` to be an (F, 3) integer array, got {f.shape}")
    if f.size and (f.min() < 0 or f.max() >= n_points):
        raise ShapeatlasError(
            f"Expected `faces` to index the {n_points} points, got index {f.max()}"
        )
    return _readonly(f.astype(np.int64))


def _rediagonalize(
    basis: NDArray[np.float64], variance: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An orthonormal basis and variances of the Gaussian ``B diag(λ) Bᵀ`` whose ``B`` is not
    orthonormal (Scalismo's files, the rows of one structure): thin QR of ``B diag(√λ)``, then
    the SVD of the small factor; directions of no variance dropped."""
    q, r = np.linalg.qr(basis * np.sqrt(variance))
    u, sv, _ = np.linalg.svd(r)
    keep = sv > (sv[0] if len(sv) else 0.0) * 1e-12
    return q @ u[:, keep], sv[keep] ** 2


_Components = tuple[tuple[str, int, int], ...] | None


def _check_components(components: Any, n_points: int) -> _Components:
    """``name → (start, stop)`` ranges that cover ``[0, n_points)`` in order, as a tuple."""
    if components is None:
        return None
    if isinstance(components, tuple):  # already the internal form (pickles)
        items = [(str(n), int(a), int(b)) for n, a, b in components]
    elif isinstance(components, Mapping):
        items = []
        for n, r in components.items():
            if len(r) != 2:
                raise ShapeatlasError(
                    f"Expected `components[{n!r}]` to be a (start, stop) range, got {r!r}"
                )
            items.append((str(n), int(r[0]), int(r[1])))
    else:
        raise TypeError(
            f"Expected `components` to be a mapping name → (start, stop), got "
            f"{type(components).__name__}"
        )
    at = 0
    for n, a, b in items:
        if a != at or not b > a:
            raise ShapeatlasError(
                f"Expected `components` to cover the {n_points} points in order with "
                f"non-empty ranges, got {n!r} = ({a}, {b}) after point {at}"
            )
        at = b
    if at != n_points or len({n for n, _, _ in items}) != len(items):
        raise ShapeatlasError(
            f"Expected `components` to cover the {n_points} points with unique names, got "
            f"{[(n, a, b) for n, a, b in items]}"
        )
    return tuple(items)


def _check_faces_within(
    faces: NDArray[np.int64], components: tuple[tuple[str, int, int], ...]
) -> None:
    """Every face within one structure."""
    starts = np.array([a for _, a, _ in components])
    which = np.searchsorted(starts, faces, side="right") - 1
    bad = np.nonzero((which != which[:, :1]).any(axis=1))[0]
    if len(bad):
        raise ShapeatlasError(
            f"Expected every face within one component, got face {int(bad[0])} = "
            f"{faces[bad[0]].tolist()} across two"
        )


def _stack_components(
    shapes: Mapping[str, Any],
) -> tuple[NDArray[np.float64], NDArray[np.int64] | None, tuple[tuple[str, int, int], ...]]:
    """A multi-structure population: each structure stacked, concatenated per subject."""
    if len(shapes) == 0:
        raise ShapeatlasError("Expected `shapes` to name at least one structure, got none")
    parts: list[NDArray[np.float64]] = []
    faces: list[NDArray[np.int64]] = []
    comps: list[tuple[str, int, int]] = []
    at = 0
    for name, pop in shapes.items():
        data, f = stack_shapes(pop, f"shapes[{name!r}]")
        if parts and data.shape[0] != parts[0].shape[0]:
            raise ShapeatlasError(
                f"Expected `shapes[{name!r}]` to hold the {parts[0].shape[0]} subjects of the "
                f"first structure, got {data.shape[0]}"
            )
        if parts and data.shape[2] != parts[0].shape[2]:
            raise ShapeatlasError(
                f"Expected `shapes[{name!r}]` to be {parts[0].shape[2]}D, got {data.shape[2]}D"
            )
        if f is not None:
            faces.append(f + at)
        comps.append((str(name), at, at + data.shape[1]))
        at += data.shape[1]
        parts.append(data)
    merged = np.concatenate(faces) if len(faces) == len(parts) else None
    return np.ascontiguousarray(np.concatenate(parts, axis=1)), merged, tuple(comps)


def stack_shapes(
    shapes: Any, name: str = "shapes", *, finite: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
    """Stack a population into an ``(N, V, D)`` float64 array.

    Parameters
    ----------
    shapes : (N, V, D) array_like, or sequence of (V, D) arrays or meshes
        Meshes are anything with ``.vertices`` and ``.faces`` (e.g. ``trimesh.Trimesh``).
    name : str
        Argument name for error messages.
    finite : bool
        Check that an array population is finite (False where the core checks it).

    Returns
    -------
    stacked : (N, V, D) float64
    faces : (F, 3) int64 or None
        The faces of the first mesh, if meshes were given.

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> from shapeatlas.model import stack_shapes
    >>> balls = [trimesh.creation.icosphere(1, radius=r) for r in (1.0, 2.0)]
    >>> x, faces = stack_shapes(balls)
    >>> x.shape, faces.shape
    ((2, 42, 3), (80, 3))
    """
    faces = None
    if isinstance(shapes, np.ndarray) and shapes.dtype != object:
        arr = as_array(shapes, name, finite=finite)
        if arr.ndim != 3:
            raise ShapeatlasError(f"Expected `{name}` to have shape (N, V, D), got {arr.shape}")
        return arr, None
    if not isinstance(shapes, Sequence) or isinstance(shapes, (str, bytes)):
        raise TypeError(
            f"Expected `{name}` to be an (N, V, D) array or a sequence of (V, D) arrays or "
            f"meshes, got {type(shapes).__name__}"
        )
    if len(shapes) == 0:
        raise ShapeatlasError(f"Expected `{name}` to have at least 1 shape, got 0")
    items: list[NDArray[np.float64]] = []
    for i, s in enumerate(shapes):
        a, f = shape_item(s, i, name, items[0].shape if items else None)
        if faces is None:
            faces = f
        items.append(a)
    return np.ascontiguousarray(np.stack(items)), faces


def shape_item(
    s: Any, i: int, name: str, first: tuple[int, ...] | None
) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
    """Shape ``i`` of a population as a ``(V, D)`` float64 array (and its faces if a mesh),
    checked against the shape ``first`` of shape 0 (in correspondence)."""
    faces = None
    if is_mesh_like(s):
        faces = np.asarray(s.faces, dtype=np.int64)
        s = s.vertices
    a = as_array(s, f"{name}[{i}]")
    if a.ndim != 2:
        raise ShapeatlasError(f"Expected `{name}[{i}]` to have shape (V, D), got {a.shape}")
    if first is not None and a.shape != first:
        raise ShapeatlasError(
            f"Expected every shape in `{name}` to have shape {first} (the shape of "
            f"`{name}[0]`; shapes must be in correspondence), got {a.shape} for `{name}[{i}]`"
        )
    return a, faces


class ShapeModel:
    """A linear statistical shape model (PCA). Immutable.

    Build one with :meth:`ShapeModel.build`; the constructor assembles a model from its parts
    (e.g. read from a file). The model itself lives in the Rust core (``_core.PcaModel``);
    every operation (``project``, ``instance``, ``reconstruct``, ``mahalanobis``, ``sample``,
    ``truncate``) runs there, and the arrays below are read-only copies made once.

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
    reference : (V, D) float64, optional
        The reference shape the model's points are defined on (Statismo's and Scalismo's
        ``representer``; default: the mean). A file's reference is kept when the model is
        loaded and saved again.
    components : mapping name → (start, stop), optional
        A multi-structure model (e.g. femur, tibia, patella of a knee): the points
        ``start:stop`` of each named structure, together covering all the points in order.
        One joint PCA models them together; :meth:`component` is one structure's marginal
        model and :meth:`conditional` predicts some structures from others.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(6, seed=1)
    >>> model = sa.ShapeModel.build(pop.meshes)
    >>> model.n_modes, model.mean.shape == pop.vertices[0].shape
    (5, True)
    >>> beta = model.project(pop.vertices[0])
    >>> bool(abs(model.instance(beta) - pop.vertices[0]).max() < 1e-6)
    True
    """

    _faces: NDArray[np.int64] | None
    __slots__ = ("_core", "_shape", "_faces", "_cache", "_reference", "_components")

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
        reference: Any = None,
        components: Mapping[str, tuple[int, int]] | None = None,
    ) -> None:
        mean_a = as_array(mean, "mean")
        if mean_a.ndim != 2:
            raise ShapeatlasError(f"Expected `mean` to have shape (V, D), got {mean_a.shape}")
        core = _core.PcaModel.from_parts(
            mean_a.reshape(-1),
            as_array(basis, "basis"),
            as_vector(variance, "variance"),
            total_variance=None if total_variance is None else float(total_variance),
            noise_variance=float(noise_variance),
            scores=None if scores is None else as_array(scores, "scores"),
        )
        ref = None
        if reference is not None:
            ref = as_array(reference, "reference")
            if ref.shape != mean_a.shape:
                raise ShapeatlasError(
                    f"Expected `reference` to have shape {mean_a.shape}, got {ref.shape}"
                )
            ref = _readonly(ref.copy())
        self._init(core, mean_a.shape, faces, ref, _check_components(components, mean_a.shape[0]))

    def _init(
        self,
        core: Any,
        shape: tuple[int, ...],
        faces: Any,
        reference: Any = None,
        components: _Components = None,
    ) -> None:
        self._core = core
        self._shape = (int(shape[0]), int(shape[1]))
        self._faces = None if faces is None else _check_faces(faces, self._shape[0])
        self._cache: dict[str, NDArray[np.float64]] = {}
        self._reference = reference
        self._components = components
        if components is not None and self._faces is not None:
            _check_faces_within(self._faces, components)
        self._post_init()

    @classmethod
    def _wrap(
        cls,
        core: Any,
        shape: tuple[int, ...],
        faces: Any,
        reference: Any = None,
        components: _Components = None,
    ) -> Any:
        """A model around a core ``PcaModel`` (valid by construction)."""
        model = cls.__new__(cls)
        ShapeModel._init(model, core, shape, faces, reference, components)
        return model

    def _post_init(self) -> None:
        """Subclasses' own attributes (every constructor path ends here)."""

    def __reduce__(self) -> Any:
        # picklable (for Dask and multiprocessing) from the arrays, never from Rust memory
        return (
            _rebuild,
            (
                type(self),
                self.mean,
                self.basis,
                self.variance,
                self._faces,
                self.total_variance,
                self.noise_variance,
                self.scores,
                self._core.method,
                self._extra_state(),
            ),
        )

    def _extra_state(self) -> dict[str, Any]:
        """Attributes beyond the core's arrays, for pickling (subclasses add theirs)."""
        return {"_reference": self._reference, "_components": self._components}

    # ------------------------------------------------------------------ building
    @classmethod
    def build(
        cls,
        shapes: Any,
        n_modes: int | None = None,
        variance_kept: float | None = None,
        *,
        method: str = "auto",
        chunk_bytes: int | None = None,
        spool_dir: Any = None,
    ) -> ShapeModel:
        """Build the model of a population in correspondence.

        Parameters
        ----------
        shapes : (N, V, D) array_like, sequence or iterator of shapes, folder, or mapping
            The training shapes, ``N >= 2``; meshes (``trimesh.Trimesh``) keep the first
            one's faces. A mapping ``name → shapes`` (each an ``(N, V_c, D)`` array or a
            sequence of meshes, the same ``N`` subjects in the same order) builds a
            multi-structure model: the structures are concatenated per subject, in the
            mapping's order, and modelled jointly (see ``components``). Populations that
            need not fit in memory are built from column blocks (:mod:`shapeatlas.streamed`,
            the Gram route, memory ``O(N² + chunk)``): an iterator or generator of shapes,
            a folder of meshes (``str`` or ``Path``, sorted by name), a ``numpy.memmap`` or
            ``h5py`` dataset ``(N, V, D)``, or a ``dask.array`` (whose Gram matrix is
            computed on the workers).
        n_modes : int, optional
            Keep at most this many modes.
        variance_kept : float, optional
            Keep the fewest modes explaining at least this fraction of the variance, in (0, 1].
        method : {"auto", "svd", "gram"}
            Thin SVD of the data, or the ``N × N`` Gram eigenproblem (fast when ``V·D ≫ N``);
            ``"auto"`` picks Gram when ``V·D >= 4 N``. Both give the same model up to the sign
            of each mode. Streamed populations always take the Gram route.
        chunk_bytes : int, optional
            Streamed populations: memory of one column block (default 64 MiB; blocks of
            iterators are sized for up to 4,096 shapes, larger cohorts make them larger).
        spool_dir : str or Path, optional
            Iterators and folders: where the shapes are spooled to disk (default: the
            system's temporary folder); removed afterwards.

        Returns
        -------
        ShapeModel

        Examples
        --------
        >>> import shapeatlas as sa
        >>> pop = sa.synth.femur_population(8, seed=2)
        >>> sa.ShapeModel.build(pop.vertices, n_modes=3).n_modes
        3
        """
        from .streamed import DEFAULT_CHUNK_BYTES, build_streamed, is_streamed

        if n_modes is not None:
            n_modes = check_positive_int(n_modes, "n_modes")
        if isinstance(shapes, Mapping):
            data, faces, components = _stack_components(shapes)
            n, v, d = data.shape
            core = _core.PcaModel.fit(
                data.reshape(n, v * d),
                n_modes=n_modes,
                variance_kept=None if variance_kept is None else float(variance_kept),
                method=method,
            )
            return cls._wrap(core, (v, d), faces, None, components)
        if is_streamed(shapes):
            if method not in ("auto", "gram"):
                raise ShapeatlasError(
                    f"Expected `method` to be 'auto' or 'gram' for a streamed population, "
                    f"got {method!r}"
                )
            chunk = (
                DEFAULT_CHUNK_BYTES
                if chunk_bytes is None
                else check_positive_int(chunk_bytes, "chunk_bytes")
            )
            core, shape, faces = build_streamed(shapes, n_modes, variance_kept, chunk, spool_dir)
            return cls._wrap(core, shape, faces)
        # the core checks that the shapes are finite (and names the first bad one)
        data, faces = stack_shapes(shapes, finite=False)
        n, v, d = data.shape
        core = _core.PcaModel.fit(
            data.reshape(n, v * d),
            n_modes=n_modes,
            variance_kept=None if variance_kept is None else float(variance_kept),
            method=method,
        )
        return cls._wrap(core, (v, d), faces)

    # ------------------------------------------------------------------ attributes
    def _array(self, name: str) -> NDArray[np.float64]:
        a = self._cache.get(name)
        if a is None:
            a = _readonly(getattr(self._core, name))
            if name == "mean":
                a = _readonly(a.reshape(self._shape))
            self._cache[name] = a
        return a

    @property
    def mean(self) -> NDArray[np.float64]:
        """(V, D) float64: the mean shape."""
        return self._array("mean")

    @property
    def basis(self) -> NDArray[np.float64]:
        """(V·D, K) float64: orthonormal modes, point-interleaved."""
        return self._array("basis")

    @property
    def variance(self) -> NDArray[np.float64]:
        """(K,) float64: variance of each mode, decreasing."""
        return self._array("variance")

    @property
    def std(self) -> NDArray[np.float64]:
        """(K,) float64: standard deviation of each mode."""
        return np.sqrt(self.variance)

    @property
    def explained_variance_ratio(self) -> NDArray[np.float64]:
        """(K,) float64: fraction of the training population's total variance per mode."""
        t = self.total_variance if self.total_variance > 0 else 1.0
        return self.variance / t

    @property
    def total_variance(self) -> float:
        """Total variance of the training population."""
        return float(self._core.total_variance)

    @property
    def noise_variance(self) -> float:
        """Isotropic noise variance (probabilistic PCA: unexplained variance per dimension)."""
        return float(self._core.noise_variance)

    @property
    def n_modes(self) -> int:
        """Number of modes ``K``."""
        return int(self._core.n_modes)

    @property
    def n_points(self) -> int:
        """Number of points ``V``."""
        return self._shape[0]

    @property
    def dim(self) -> int:
        """Dimension ``D`` of the points."""
        return self._shape[1]

    @property
    def faces(self) -> NDArray[np.int64] | None:
        """(F, 3) int64 triangles of the mean mesh, or None."""
        return self._faces

    @property
    def reference(self) -> NDArray[np.float64]:
        """(V, D) the reference shape of the model's points (the file's ``representer``;
        the mean unless given)."""
        return self.mean if self._reference is None else self._reference

    @property
    def scores(self) -> NDArray[np.float64] | None:
        """(N, K) standardized coefficients of the training shapes, or None."""
        s = self._array("scores")
        return s if s.shape[0] else None

    @property
    def method(self) -> str:
        """Decomposition used to build the model (``"svd"``, ``"gram"`` or ``"given"``)."""
        return str(self._core.method)

    def __repr__(self) -> str:
        mesh = f", {self._faces.shape[0]} faces" if self._faces is not None else ""
        if self._components:
            mesh += ", structures " + "/".join(n for n, _, _ in self._components)
        return (
            f"ShapeModel({self.n_points} points in {self.dim}D{mesh}, {self.n_modes} modes, "
            f"{100 * float(self.explained_variance_ratio.sum()):.1f}% of the variance)"
        )

    # ------------------------------------------------------------------ operations
    def _rows(self, shape: Any, name: str) -> tuple[NDArray[np.float64], bool]:
        """``shape`` as rows ``(M, V·D)`` for the core, and whether one shape was given."""
        a = as_array(shape, name)
        v, d = self._shape
        if a.shape == (v, d) or a.shape == (v * d,):
            return a.reshape(1, v * d), True
        if a.ndim == 3 and a.shape[1:] == (v, d):
            return a.reshape(a.shape[0], v * d), False
        raise ShapeatlasError(f"Expected `{name}` to have shape ({v}, {d}), got {a.shape}")

    def project(self, shape: Any) -> NDArray[np.float64]:
        """Standardized coefficients of a shape.

        Parameters
        ----------
        shape : (V, D) array_like or mesh, or (M, V, D) for several shapes

        Returns
        -------
        beta : (K,) float64, or (M, K)
            ``basis.T @ (shape - mean) / sqrt(variance)``.

        Examples
        --------
        >>> import shapeatlas as sa
        >>> model = sa.ShapeModel.build(sa.synth.femur_population(6, seed=1).vertices)
        >>> model.project(model.mean).tolist() == [0.0] * model.n_modes
        True
        """
        rows, one = self._rows(shape, "shape")
        beta = np.ascontiguousarray(self._core.project(rows))
        return beta[0] if one else beta

    def instance(self, beta: Any = None) -> NDArray[np.float64]:
        """The shape ``mean + basis @ (sqrt(variance) * beta)``.

        Parameters
        ----------
        beta : (k,) array_like with k <= K, or (M, k) for several shapes, optional
            Standardized coefficients of the first ``k`` modes (the rest are 0); default: the mean.

        Returns
        -------
        (V, D) float64, or (M, V, D)

        Examples
        --------
        >>> import shapeatlas as sa
        >>> model = sa.ShapeModel.build(sa.synth.femur_population(6, seed=1).vertices)
        >>> model.instance([2.0]).shape == model.mean.shape
        True
        """
        if beta is None:
            return self.mean.copy()
        b = as_array(beta, "beta")
        if b.ndim not in (1, 2):
            raise ShapeatlasError(
                f"Expected `beta` to have shape (k,) with k <= {self.n_modes}, got {b.shape}"
            )
        rows = self._core.instance(b.reshape(-1, b.shape[-1]) if b.size else b.reshape(1, 0))
        out = np.ascontiguousarray(rows).reshape(-1, *self._shape)
        return out[0] if b.ndim == 1 else out

    def reconstruct(self, shape: Any) -> NDArray[np.float64]:
        """The model's closest shape to ``shape``: ``instance(project(shape))``, ``(V, D)``
        (or ``(M, V, D)`` for several shapes)."""
        return self.instance(self.project(shape))

    def mahalanobis(self, shape: Any) -> float:
        """Mahalanobis distance ``||beta||`` of a ``(V, D)`` shape within the model space."""
        rows, one = self._rows(shape, "shape")
        if not one:
            raise ShapeatlasError(
                f"Expected `shape` to have shape {self._shape}, got {np.shape(shape)}"
            )
        return float(np.linalg.norm(self._core.project(rows)[0]))

    def sample(
        self, n: int = 1, seed: int | np.random.Generator | None = None
    ) -> NDArray[np.float64]:
        """Random shapes with ``beta ~ N(0, I)``, drawn in the Rust core.

        Parameters
        ----------
        n : int
            Number of shapes.
        seed : int or numpy Generator, optional
            Seed for reproducible samples: an integer in ``[0, 2**64)`` gives the same shapes
            as the Rust ``PcaModel::sample(n, seed)``; a ``numpy.random.Generator`` draws that
            integer from its stream; ``None`` takes fresh entropy.

        Returns
        -------
        (n, V, D) float64

        Examples
        --------
        >>> import shapeatlas as sa
        >>> model = sa.ShapeModel.build(sa.synth.femur_population(6, seed=1).vertices)
        >>> bool((model.sample(2, seed=5) == model.sample(2, seed=5)).all())
        True
        """
        n = check_positive_int(n, "n")
        if seed is None or isinstance(seed, np.random.Generator):
            rng = seed if seed is not None else np.random.default_rng()
            s = int(rng.integers(0, 2**63, dtype=np.int64))
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            s = int(seed)
            if not 0 <= s < 2**64:
                raise ShapeatlasError(f"Expected `seed` to be in [0, 2**64), got {s}")
        else:
            raise TypeError(
                f"Expected `seed` to be an integer or a numpy Generator, got {type(seed).__name__}"
            )
        flat = np.ascontiguousarray(self._core.sample(n, s))
        return flat.reshape(n, *self._shape)

    def posterior(self, points: Any, indices: Any, noise_variance: float = 1.0) -> ShapeModel:
        """The model conditioned on observed positions of some of its points.

        The Gaussian posterior of the low-rank model (Albrecht et al. 2013; Lüthi et al. 2018),
        in closed form in the ``K × K`` coefficient space: its ``mean`` is the MAP
        reconstruction of the whole shape, its modes and variances the uncertainty that is
        left (small near the observed points, the prior's far from them).

        Parameters
        ----------
        points : (M, D) array_like
            Observed positions (world units).
        indices : (M,) int array_like
            The model points they are observations of, distinct, in ``[0, V)``.
        noise_variance : float
            Variance of the observation noise per coordinate (squared world units), > 0.

        Returns
        -------
        ShapeModel
            The posterior model (same points and faces; no training scores).

        Examples
        --------
        >>> import shapeatlas as sa
        >>> pop = sa.synth.femur_population(8, seed=4)
        >>> model = sa.ShapeModel.build(pop.vertices)
        >>> idx = sa.farthest_point_sampling(pop.vertices[0], 30)
        >>> post = model.posterior(pop.vertices[0][idx], idx, noise_variance=0.01)
        >>> bool(post.vertex_std().mean() < model.vertex_std().mean())
        True
        """
        idx = as_index_array(indices, "indices", upper=self.n_points)
        pts = as_array(points, "points")
        post = self._core.posterior(
            idx, pts, self.dim, check_real(noise_variance, "noise_variance")
        )
        return ShapeModel._wrap(post, self._shape, self._faces, self._reference, self._components)

    def vertex_std(self) -> NDArray[np.float64]:
        """(V,) standard deviation of each point under the model: ``sqrt(trace(C_i) / D)``
        with ``C_i`` the point's ``(D, D)`` covariance (noise excluded), i.e. the RMS of its
        per-coordinate standard deviations (world units)."""
        return np.asarray(self._core.point_std(self.dim))

    def vertex_covariance(self, i: int) -> NDArray[np.float64]:
        """(D, D) covariance of point ``i`` under the model (noise excluded)."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"Expected `i` to be an integer, got {type(i).__name__}")
        if not 0 <= int(i) < self.n_points:
            raise ShapeatlasError(
                f"Expected `i` to be a point index in [0, {self.n_points}), got {i}"
            )
        return np.asarray(self._core.point_covariance(int(i), self.dim))

    def truncate(self, k: int) -> ShapeModel:
        """The model restricted to its first ``k`` modes, ``1 <= k <= K``."""
        k = check_positive_int(k, "k")
        return ShapeModel._wrap(
            self._core.truncate(k), self._shape, self._faces, self._reference, self._components
        )

    # ------------------------------------------------------------------ structures
    @property
    def components(self) -> dict[str, tuple[int, int]]:
        """Named structures of a multi-structure model: ``name → (start, stop)`` point
        ranges (empty for a single-structure model)."""
        return {n: (a, b) for n, a, b in (self._components or ())}

    def _component(self, name: str) -> tuple[int, int]:
        c = self.components
        if name not in c:
            raise ShapeatlasError(
                f"Expected a component among {list(c)}, got {name!r}"
                if c
                else "Expected a multi-structure model (built from a mapping of structures), "
                "got a model without components"
            )
        return c[name]

    def component_faces(self, name: str) -> NDArray[np.int64] | None:
        """(F_c, 3) the faces of structure ``name``, indexing its own points (None without
        faces)."""
        a, b = self._component(name)
        if self._faces is None:
            return None
        inside = (self._faces >= a).all(axis=1) & (self._faces < b).all(axis=1)
        return _readonly(self._faces[inside] - a)

    def component(self, name: str) -> ShapeModel:
        """The marginal model of structure ``name``: its points' mean and the Gaussian of the
        joint model restricted to them (the rows of the basis, re-diagonalized: thin QR of
        ``B_c diag(√λ)`` and the SVD of its small factor)."""
        a, b = self._component(name)
        d = self.dim
        rows = slice(a * d, b * d)
        basis, var = _rediagonalize(self.basis[rows], self.variance)
        return ShapeModel(
            self.mean[a:b],
            basis,
            var,
            faces=self.component_faces(name),
            total_variance=float(var.sum()),
            noise_variance=self.noise_variance,
            reference=self.reference[a:b],
        )

    def conditional(self, observed: Mapping[str, Any], noise_variance: float = 1.0) -> ShapeModel:
        """The model given the whole of some structures: the posterior (:meth:`posterior`)
        on all their points. Its :meth:`component` of another structure predicts that
        structure from the observed ones (e.g. the tibia and patella from a femur).

        Parameters
        ----------
        observed : mapping name → (V_c, D) array_like or mesh
            Observed structures, each with all its points (in the model's frame).
        noise_variance : float
            Observation noise variance per coordinate (squared world units), > 0.
        """
        if not isinstance(observed, Mapping) or not observed:
            raise ShapeatlasError(
                "Expected `observed` to be a non-empty mapping name → (V_c, D) points"
            )
        idx, pts = [], []
        for name, shape in observed.items():
            a, b = self._component(name)
            p = as_array(shape.vertices if is_mesh_like(shape) else shape, f"observed[{name!r}]")
            if p.shape != (b - a, self.dim):
                raise ShapeatlasError(
                    f"Expected `observed[{name!r}]` to have shape ({b - a}, {self.dim}), got "
                    f"{p.shape}"
                )
            idx.append(np.arange(a, b))
            pts.append(p)
        return self.posterior(np.concatenate(pts), np.concatenate(idx), noise_variance)

    # ------------------------------------------------------------------ files
    def save(self, path: Any) -> None:
        """Write the model atomically; the format from the suffix: ``.h5``/``.hdf5`` Statismo
        0.9 layout (float32 there, with a float64 copy that
        shapeatlas reads back), ``.npz`` (float64, no pickle)."""
        from .io import save_model

        save_model(self, path)

    @classmethod
    def load(cls, path: Any, group: str | None = None) -> ShapeModel:
        """Read a model written by :meth:`save`, or a Statismo 0.8/0.9 / Scalismo HDF5 file.

        Parameters
        ----------
        path : str or Path
            The file (``.h5``/``.hdf5`` or ``.npz``).
        group : str, optional
            In an HDF5 file holding several models, the group of the one to read (the group
            that holds ``model`` and ``representer``, e.g. ``"/shape"`` in scalismo-faces).

        Raises
        ------
        ValueError
            Naming the file when it is missing, truncated, not a shape model, of an unknown
            format version, or a tetrahedral model.
        """
        from .io import load_model_arrays

        return cls._from_arrays(load_model_arrays(path, group)[0])

    @classmethod
    def _from_arrays(cls, a: dict[str, Any]) -> Any:
        """A model of the arrays :func:`shapeatlas.io.load_model_arrays` reads.

        Scalismo writes the basis of its low-rank Gaussian process as it is (eigenfunctions
        sampled at the reference points, not orthonormal vectors): such a file's covariance
        ``B diag(λ) Bᵀ`` is diagonalized again (thin QR of ``B diag(√λ)``, then the SVD of
        the small factor), which gives the same Gaussian with an orthonormal basis; the
        training scores, relative to the old modes, are dropped, and the total variance is
        that of the modes.
        """
        basis = np.asarray(a["basis"], dtype=np.float64)
        variance = np.asarray(a["variance"], dtype=np.float64)
        scores = a["scores"]
        total = a["total_variance"]
        if basis.ndim == 2 and basis.size and variance.shape == (basis.shape[1],):
            norms = (basis**2).sum(axis=0)
            if np.abs(norms - 1.0).max() > 1e-3 and (variance > 0).all():
                basis, variance = _rediagonalize(basis, variance)
                scores, total = None, float(variance.sum())
        return cls(
            a["mean"],
            basis,
            variance,
            faces=a["faces"],
            total_variance=total,
            noise_variance=a["noise_variance"],
            scores=scores,
            reference=None if a["reference"] is a["mean"] else a["reference"],
            components=a.get("components"),
        )

    def mesh(self, beta: Any = None) -> Any:
        """The instance for ``beta`` as a ``trimesh.Trimesh`` (needs faces)."""
        if self._faces is None:
            raise ShapeatlasError(
                "This model has no `faces`: build it from meshes to get meshes back"
            )
        import trimesh

        return trimesh.Trimesh(self.instance(beta), self._faces, process=False)


def check_surface_model(model: object) -> NDArray[np.int64]:
    """The faces of ``model`` if it is a :class:`ShapeModel` of 3D points with faces (what
    fitting to a surface, a CT or X-rays needs): a ``TypeError`` for anything else, a
    ``ValueError`` (:class:`ShapeatlasError`) for a model without faces or of other
    dimension."""
    if not isinstance(model, ShapeModel):
        raise TypeError(
            f"Expected `model` to be a shapeatlas.ShapeModel, got {type(model).__name__}"
        )
    if model.dim != 3 or model.faces is None:
        raise ShapeatlasError(
            "Expected `model` to be a surface model (3D points with faces): build it from "
            "meshes, or load a mesh model"
        )
    return model.faces


def _rebuild(
    cls: type[ShapeModel],
    mean: Any,
    basis: Any,
    variance: Any,
    faces: Any,
    total_variance: float,
    noise_variance: float,
    scores: Any,
    method: str,
    extra: dict[str, Any],
) -> ShapeModel:
    """Unpickle a model (see ``ShapeModel.__reduce__``)."""
    model = cls.__new__(cls)
    ShapeModel.__init__(
        model,
        mean,
        basis,
        variance,
        faces=faces,
        total_variance=total_variance,
        noise_variance=noise_variance,
        scores=scores,
    )
    for k, v in extra.items():
        object.__setattr__(model, k, v)
    return model
