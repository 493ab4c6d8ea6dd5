"""Procrustes analysis: similarity and rigid fits, generalized Procrustes analysis (GPA)."""

from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_points, as_vector, check_positive_int, check_real
from ._core import ShapeatlasError

__all__ = ["SimilarityTransform", "procrustes", "generalized_procrustes", "GpaResult"]


def rotation_from_vector(vector: Any) -> NDArray[np.float64]:
    """(3, 3) the rotation of a rotation vector ``(3,)`` (axis × angle in radians; Rodrigues).

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.procrustes import rotation_from_vector
    >>> r = rotation_from_vector([0, 0, np.pi / 2])
    >>> np.allclose(r @ [1, 0, 0], [0, 1, 0])
    True
    """
    w = np.asarray(vector, dtype=np.float64).reshape(-1)
    if w.shape != (3,) or not np.isfinite(w).all():
        raise ShapeatlasError(f"Expected `vector` to be a finite (3,) rotation vector, got {w}")
    t = float(np.linalg.norm(w))
    if t < 1e-15:
        return np.eye(3)
    k = w / t
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.asarray(np.eye(3) + np.sin(t) * kx + (1 - np.cos(t)) * (kx @ kx))


def rotation_angle(rotation: Any) -> float:
    """The angle in radians, in [0, π], of a (2, 2) or (3, 3) rotation matrix: ``arccos(tr R / 2)``
    in 2D, ``arccos((tr R − 1) / 2)`` in 3D (clipped against rounding).

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.procrustes import rotation_angle, rotation_from_vector
    >>> round(float(np.degrees(rotation_angle(rotation_from_vector([0, 0.3, 0])))), 6)
    17.188734
    """
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape not in ((2, 2), (3, 3)):
        raise ShapeatlasError(f"Expected `rotation` to have shape (2, 2) or (3, 3), got {r.shape}")
    c = np.trace(r) / 2 if r.shape == (2, 2) else (np.trace(r) - 1) / 2
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


class SimilarityTransform:
    """A similarity transform ``y = scale * R @ x + t`` in D dimensions. Immutable.

    Parameters
    ----------
    rotation : (D, D) float64
        Orthogonal matrix ``R``.
    scale : float
        Isotropic scale, positive.
    translation : (D,) float64
        Translation ``t``.
    rms : float
        Root-mean-square residual of the fit that produced it (NaN if none).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> t = sa.SimilarityTransform(np.eye(3), 2.0, [1.0, 2.0, 3.0])
    >>> t.apply([[1.0, 1.0, 1.0]])
    array([[3., 4., 5.]])
    >>> t.inverse().apply(t.apply([[0.5, 0.0, 0.0]]))
    array([[0.5, 0. , 0. ]])
    """

    __slots__ = ("_core", "_rotation", "_translation", "_rms")

    def __init__(self, rotation: Any, scale: float, translation: Any, rms: float = float("nan")):
        r = as_array(rotation, "rotation")
        if r.ndim != 2:
            raise ShapeatlasError(f"Expected `rotation` to have shape (D, D), got {r.shape}")
        self._set(
            _core.SimilarityCore(
                r, check_real(scale, "scale"), as_array(translation, "translation").reshape(-1)
            ),
            rms,
        )

    def _set(self, core: Any, rms: float) -> None:
        self._core = core
        self._rotation = _frozen(core.rotation)
        self._translation = _frozen(core.translation)
        self._rms = float(rms)

    @classmethod
    def _wrap(cls, core: Any, rms: float = float("nan")) -> SimilarityTransform:
        t = cls.__new__(cls)
        t._set(core, rms)
        return t

    def __reduce__(self) -> Any:
        return (SimilarityTransform, (self._rotation, self.scale, self._translation, self._rms))

    @classmethod
    def identity(cls, dim: int = 3) -> SimilarityTransform:
        """The identity in ``dim`` dimensions."""
        return cls(np.eye(dim), 1.0, np.zeros(dim), 0.0)

    @classmethod
    def from_matrix(cls, matrix: Any) -> SimilarityTransform:
        """From a ``(D+1, D+1)`` homogeneous matrix ``[[s R, t], [0, 1]]``.

        Examples
        --------
        >>> import numpy as np
        >>> import shapeatlas as sa
        >>> t = sa.SimilarityTransform.from_matrix(np.diag([2.0, 2.0, 2.0, 1.0]))
        >>> t.scale, t.apply([[1.0, 0.0, 0.0]]).tolist()
        (2.0, [[2.0, 0.0, 0.0]])
        """
        m = as_array(matrix, "matrix")
        if m.ndim != 2:
            raise ShapeatlasError(f"Expected `matrix` to have shape (D+1, D+1), got {m.shape}")
        return cls._wrap(_core.SimilarityCore.from_matrix(m))

    @property
    def rotation(self) -> NDArray[np.float64]:
        """(D, D) orthogonal matrix."""
        return self._rotation

    @property
    def rotation_angle(self) -> float:
        """The angle of :attr:`rotation` in radians, in [0, π] (see
        :func:`shapeatlas.procrustes.rotation_angle`)."""
        return rotation_angle(self._rotation)

    @property
    def scale(self) -> float:
        """Isotropic scale."""
        return float(self._core.scale)

    @property
    def translation(self) -> NDArray[np.float64]:
        """(D,) translation."""
        return self._translation

    @property
    def rms(self) -> float:
        """RMS residual of the fit (NaN when not from a fit)."""
        return self._rms

    @property
    def dim(self) -> int:
        """Dimension D."""
        return int(self._translation.shape[0])

    @property
    def matrix(self) -> NDArray[np.float64]:
        """(D+1, D+1) homogeneous matrix ``[[s R, t], [0, 1]]``."""
        return self._core.matrix

    def apply(self, points: Any) -> NDArray[np.float64]:
        """Transform ``points`` (n, D); returns (n, D). A mesh gives its vertices."""
        p = as_points(points, "points", dim=self.dim, min_points=0)
        return np.ascontiguousarray(self._core.apply(p))

    __call__ = apply

    def inverse(self) -> SimilarityTransform:
        """The inverse transform ``x = R.T @ (y - t) / s``."""
        return SimilarityTransform._wrap(self._core.inverse())

    def __matmul__(self, other: SimilarityTransform) -> SimilarityTransform:
        """Composition ``self @ other``: apply ``other`` first."""
        if not isinstance(other, SimilarityTransform):
            return NotImplemented
        return SimilarityTransform._wrap(self._core.compose(other._core))

    def __repr__(self) -> str:
        return (
            f"SimilarityTransform(dim={self.dim}, scale={self.scale:.6g}, "
            f"translation={np.array2string(self._translation, precision=4)}, rms={self._rms:.4g})"
        )


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def procrustes(
    source: Any,
    target: Any,
    scaling: bool = True,
    reflection: bool = False,
    weights: Any = None,
) -> SimilarityTransform:
    """Least-squares similarity (or rigid) transform of ``source`` onto ``target``.

    Minimizes ``sum_i w_i ||s R source_i + t - target_i||^2`` (Umeyama 1991).

    Parameters
    ----------
    source, target : (n, D) array_like or meshes
        Corresponding points, ``n >= 2``.
    scaling : bool
        Fit the scale (otherwise ``scale = 1``: a rigid fit).
    reflection : bool
        Allow ``R`` to be a reflection when that fits better (never otherwise).
    weights : (n,) array_like, optional
        Non-negative weights, not all zero.

    Returns
    -------
    SimilarityTransform
        With ``rms`` the weighted root-mean-square residual.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> rng = np.random.default_rng(0)
    >>> a = rng.normal(size=(20, 3))
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    >>> moved = sa.SimilarityTransform(rot, 2.0, [1.0, 0.0, -1.0]).apply(a)
    >>> t = sa.procrustes(a, moved)
    >>> round(t.scale, 6), bool(np.allclose(t.apply(a), moved))
    (2.0, True)
    """
    src = as_points(source, "source", min_points=2)
    tgt = as_points(target, "target", dim=src.shape[1], n=src.shape[0])
    w = None if weights is None else as_vector(weights, "weights", n=src.shape[0])
    r, s, t, rms = _core.procrustes_fit(src, tgt, w, bool(scaling), bool(reflection))
    return SimilarityTransform(r, s, t, rms)


class GpaResult(NamedTuple):
    """Result of :func:`generalized_procrustes` (unpacks as ``aligned, mean, transforms``)."""

    aligned: NDArray[np.float64]
    """(N, V, D) the shapes in the common frame."""
    mean: NDArray[np.float64]
    """(V, D) the Procrustes mean."""
    transforms: list[SimilarityTransform]
    """For each shape, the transform onto its aligned version (``rms`` to the mean)."""


def generalized_procrustes(
    shapes: Any,
    scaling: bool = True,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> GpaResult:
    """Generalized Procrustes analysis: align a population to its converged mean.

    Shapes are centred (and, with ``scaling``, scaled to unit centroid size), then aligned in
    turn to the current mean, which is recomputed until the Procrustes sum of squares changes
    by less than ``tol`` (relative). With ``scaling`` this is full GPA (Gower 1975; Dryden &
    Mardia's ``procGPA``), whose mean is the full Procrustes mean. Results are expressed in the
    input's units: the mean has the average centroid size of the inputs, the orientation of the
    first shape, and its centroid at the origin.

    Parameters
    ----------
    shapes : (N, V, D) array_like or sequence of (V, D) arrays or meshes
        ``N >= 2`` shapes in correspondence.
    scaling : bool
        Fit a scale per shape (otherwise rotations and translations only).
    tol : float
        Relative tolerance on the Procrustes sum of squares.
    max_iter : int
        Maximum number of iterations (a ``RuntimeWarning`` if reached without converging).

    Returns
    -------
    GpaResult
        ``(aligned (N, V, D), mean (V, D), transforms)``.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> rng = np.random.default_rng(1)
    >>> base = rng.normal(size=(30, 3))
    >>> shapes = [base + rng.normal(scale=0.01, size=base.shape) + rng.normal(size=3)
    ...           for _ in range(5)]
    >>> gpa = sa.generalized_procrustes(shapes)
    >>> gpa.aligned.shape, bool(np.abs(gpa.aligned - gpa.mean).max() < 0.1)
    ((5, 30, 3), True)
    """
    from .model import stack_shapes

    data, _ = stack_shapes(shapes)
    n = data.shape[0]
    if n < 2:
        raise ShapeatlasError(f"Expected `shapes` to have at least 2 shapes, got {n}")
    if data.shape[1] < 2:
        raise ShapeatlasError(
            f"Expected `shapes` to have at least 2 points per shape, got {data.shape}"
        )
    tol = check_real(tol, "tol")
    if tol <= 0:
        raise ShapeatlasError(f"Expected `tol` to be positive, got {tol}")
    max_iter = check_positive_int(max_iter, "max_iter")
    aligned, mean, rots, scales, trans, iters, converged = _core.gpa(
        data, bool(scaling), tol, max_iter
    )
    if not converged:
        warnings.warn(
            f"generalized_procrustes did not converge in {iters} iterations (tol={tol})",
            RuntimeWarning,
            stacklevel=2,
        )
    rms = np.sqrt(((aligned - mean) ** 2).sum(axis=2).mean(axis=1))
    transforms = [
        SimilarityTransform(rots[i], float(scales[i]), trans[i], float(rms[i])) for i in range(n)
    ]
    return GpaResult(aligned, mean, transforms)
