"""Radial-basis-function warps: thin-plate splines, scipy's kernels, compact Wendland functions.

``RbfWarp`` is fitted once and called many times; evaluation runs in parallel in Rust with
the GIL released. For the same inputs (including ``degree``: shapeatlas defaults to an affine
part, ``degree=1``, for every kernel, while scipy defaults to the kernel's minimum degree) it
equals ``scipy.interpolate.RBFInterpolator`` (same kernel names and formulas, ``epsilon``
multiplies distances), plus:

* ``kernel="wendland"``: Wendland's compactly supported ψ3,1 ``(1 - r)^4 (4 r + 1)`` with
  ``r = distance / epsilon`` (``epsilon`` is the support radius), solved with a sparse
  Cholesky factorization so that 10⁵ centres fit in seconds;
* ``centers=``: only a subset of the source points carry basis functions, fitted to all
  points in least squares (for very many points).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_index_array, as_points, check_positive_int, is_mesh_like
from ._core import ShapeatlasError
from .spatial import farthest_point_sampling

__all__ = ["RbfWarp", "ThinPlateSpline", "KERNELS", "farthest_point_sampling"]

#: The kernels' names (the Rust core's table, in scipy's order, then ``wendland``).
KERNELS: tuple[str, ...] = tuple(name for name, _, _ in _core.kernels())
_SCALE_INVARIANT = {name for name, invariant, _ in _core.kernels() if invariant}
_MIN_DEGREE = {name: int(deg) for name, _, deg in _core.kernels()}


class RbfWarp:
    """A radial-basis-function interpolant (or warp) of ``target`` values at ``source`` points.

    ``f(x) = sum_j phi(||x - c_j||) w_j + p(x)`` with ``p`` a polynomial of degree ``degree``.

    Parameters
    ----------
    source : (n, D) array_like or mesh
        Points where the values are known (a warp's landmarks in the source space).
    target : (n, k) or (n,) array_like, real or complex
        Values at ``source`` (a warp's landmarks in the target space, ``k = D``). Complex
        values are interpolated as their real and imaginary parts (as scipy does), and the
        warp then returns complex values.
    kernel : str
        One of ``KERNELS``: scipy's ``thin_plate_spline`` (``r² log r``), ``linear`` (``-r``),
        ``cubic`` (``r³``), ``quintic`` (``-r⁵``), ``gaussian`` (``exp(-r²)``),
        ``multiquadric`` (``-sqrt(1 + r²)``), ``inverse_multiquadric``, ``inverse_quadratic``,
        with ``r = epsilon * distance``; and ``wendland`` with ``r = distance / epsilon``.
    epsilon : float, optional
        Shape parameter (support radius for ``wendland``); required except for the
        scale-invariant kernels (thin_plate_spline, linear, cubic, quintic), where it is 1.
    smoothing : float or (n,) array_like
        Added to the diagonal of the kernel matrix; 0 interpolates exactly. With ``centers``,
        a scalar weighting the bending energy of the weights.
    degree : int, optional
        Degree of the polynomial part (-1 for none). Default: 1 (an affine part), or the
        kernel's minimum degree where that is higher (2 for ``quintic``). A ``UserWarning`` if
        it is below the kernel's minimum degree (the problem may be ill-posed), as scipy
        warns: not for ``gaussian``, ``inverse_multiquadric``, ``inverse_quadratic`` and
        ``wendland``, which are positive definite.
    centers : int or (m,) int array_like, optional
        Use only these rows of ``source`` as centres (an int: that many, chosen by
        farthest-point sampling), fitted to all source points in least squares.
    chunk_size : int, optional
        Rows of the least-squares design matrix held in memory at once (default: 256 MiB worth).

    Raises
    ------
    NumericalError
        When the interpolation system is singular (e.g. repeated source points): a subclass
        of both ``ValueError`` and ``numpy.linalg.LinAlgError`` (what scipy raises).

    Attributes
    ----------
    coefficients : (m, k) float64
        Kernel weights ``w``.
    affine : (D+1, k) float64
        The affine part of the polynomial: first row the constant ``b``, then ``A`` such that
        ``p(x) = b + x @ A`` for degree 1.
    centers : (m, D) float64
        The centres.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> rng = np.random.default_rng(2)
    >>> src = rng.uniform(-1, 1, size=(50, 3))
    >>> dst = src + 0.1 * np.sin(src)
    >>> warp = sa.RbfWarp(src, dst)
    >>> bool(np.allclose(warp(src), dst))
    True
    """

    __slots__ = (
        "_core",
        "_kernel",
        "_degree",
        "_scalar_output",
        "_dim",
        "_smoothing",
        "_complex",
        "_args",
    )

    def __init__(
        self,
        source: Any,
        target: Any,
        kernel: str = "thin_plate_spline",
        epsilon: float | None = None,
        smoothing: Any = 0.0,
        degree: int | None = None,
        centers: Any = None,
        *,
        chunk_size: int | None = None,
    ) -> None:
        src = as_points(source, "source")
        n, d = src.shape
        try:
            values = target if is_mesh_like(target) else np.asarray(target)
        except Exception:  # ragged and the like: as_array says what is wrong
            values = target
        is_complex = isinstance(values, np.ndarray) and np.iscomplexobj(values)
        tgt_in = as_array(values.real if is_complex else target, "target")
        scalar = tgt_in.ndim == 1
        tgt = tgt_in.reshape(-1, 1) if scalar else tgt_in
        if tgt.ndim != 2 or tgt.shape[0] != n:
            raise ShapeatlasError(
                f"Expected `target` to have shape ({n}, {d}) (or ({n}, k) / ({n},)), "
                f"got {tgt_in.shape}"
            )
        if is_complex:  # real and imaginary parts side by side (the kernel matrix is real)
            tgt = np.concatenate([tgt, as_array(values.imag, "target").reshape(tgt.shape)], axis=1)
        if not isinstance(kernel, str):
            raise TypeError(f"Expected `kernel` to be a string, got {type(kernel).__name__}")
        if kernel not in KERNELS:
            raise ShapeatlasError(
                f"Expected `kernel` to be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}"
            )
        if epsilon is None:
            if kernel not in _SCALE_INVARIANT:
                what = "support radius" if kernel == "wendland" else "shape parameter"
                raise ShapeatlasError(
                    f"Expected `epsilon` (the {what}) to be given for the {kernel!r} kernel"
                )
        else:
            if isinstance(epsilon, bool) or not isinstance(
                epsilon, (int, float, np.integer, np.floating)
            ):
                raise TypeError(f"Expected `epsilon` to be a number, got {type(epsilon).__name__}")
            epsilon = float(epsilon)
            if not (np.isfinite(epsilon) and epsilon > 0):
                raise ShapeatlasError(f"Expected `epsilon` to be a positive number, got {epsilon}")
        min_deg = _MIN_DEGREE.get(kernel, -1)
        if degree is None:
            degree = max(1, min_deg)
        if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)):
            raise TypeError(f"Expected `degree` to be an integer, got {type(degree).__name__}")
        degree = int(degree)
        if degree < -1:
            raise ShapeatlasError(f"Expected `degree` to be an integer >= -1, got {degree}")
        if degree < min_deg:
            warnings.warn(
                f"`degree` should be at least {min_deg} for the {kernel!r} kernel, got "
                f"{degree}; the interpolant may not be well-posed",
                UserWarning,
                stacklevel=2,
            )
        sm = as_array(smoothing, "smoothing")
        if sm.ndim == 0:
            sm = sm.reshape(1)
        elif sm.shape != (n,):
            raise ShapeatlasError(
                f"Expected `smoothing` to be a scalar or have shape ({n},), got {sm.shape}"
            )
        if (sm < 0).any():
            raise ShapeatlasError(f"Expected `smoothing` to be non-negative, got {sm.min()}")
        if sm.shape == (1,) and sm[0] == 0.0:
            sm = np.zeros(0)
        center_idx = None
        n_centers = None
        if centers is not None:
            if isinstance(centers, (int, np.integer)) and not isinstance(centers, bool):
                n_centers = check_positive_int(centers, "centers")
                if n_centers > n:
                    raise ShapeatlasError(
                        f"Expected `centers` to be at most the number of source points ({n}), "
                        f"got {n_centers}"
                    )
            else:
                center_idx = as_index_array(centers, "centers", upper=n)
                if len(np.unique(center_idx)) != len(center_idx):
                    raise ShapeatlasError(
                        "Expected `centers` to hold distinct indices, got repeats"
                    )
            if sm.size > 1:
                raise ShapeatlasError(
                    f"Expected `smoothing` to be a scalar when `centers` is given, got {sm.shape}"
                )
        chunk = 0 if chunk_size is None else check_positive_int(chunk_size, "chunk_size")
        self._core = _core.RbfCore(
            src, tgt, kernel, epsilon, sm, degree, center_idx, n_centers, chunk
        )
        self._kernel = kernel
        self._degree = degree
        self._scalar_output = scalar
        self._dim = d
        self._smoothing = sm
        self._complex = is_complex
        # what pickling refits from (the centres as the indices the fit chose, so that an
        # unpickled warp equals this one); read-only copies, immune to the caller's edits
        frozen = [np.array(a) for a in (src, tgt)]
        for a in frozen:
            a.setflags(write=False)
        idx = self._core.center_indices
        self._args = (frozen[0], frozen[1], kernel, epsilon, sm, degree, idx, chunk)

    def __reduce__(self) -> Any:
        # picklable (for Dask and multiprocessing) by its inputs: the Rust fit is redone,
        # which is deterministic
        return (_rebuild, (type(self), self._args, self._scalar_output, self._complex))

    def _values(self, y: NDArray[np.float64]) -> Any:
        """Core output columns as the caller's values (complex parts joined, (M,) if scalar)."""
        if self._complex:
            k = y.shape[1] // 2
            y = y[:, :k] + 1j * y[:, k:]
        return y[:, 0] if self._scalar_output else y

    def __call__(self, points: Any) -> NDArray[Any]:
        """Evaluate at ``points`` (M, D) (a mesh gives its vertices); returns (M, k) or (M,),
        complex if ``target`` was."""
        x = as_points(points, "points", dim=self._dim, min_points=0)
        return self._values(self._core.evaluate(x))

    def _columns(self, c: NDArray[np.float64]) -> Any:
        """Coefficient columns with complex parts joined."""
        if not self._complex:
            return c
        k = c.shape[1] // 2
        return c[:, :k] + 1j * c[:, k:]

    @property
    def kernel(self) -> str:
        """Kernel name."""
        return self._kernel

    @property
    def epsilon(self) -> float:
        """Shape parameter in use (support radius for ``wendland``)."""
        return float(self._core.epsilon)

    @property
    def degree(self) -> int:
        """Degree of the polynomial part."""
        return self._degree

    @property
    def dim(self) -> int:
        """Input dimension D."""
        return self._dim

    @property
    def coefficients(self) -> NDArray[np.float64]:
        """(m, k) kernel weights."""
        return self._columns(self._core.coefficients)

    @property
    def affine(self) -> NDArray[np.float64]:
        """(D+1, k) affine part of the polynomial: constant row, then the linear map."""
        return self._columns(self._core.affine)

    @property
    def polynomial_coefficients(self) -> NDArray[np.float64]:
        """(q, k) polynomial coefficients in the normalized monomial basis (see ``powers``)."""
        return self._columns(self._core.polynomial_coefficients)

    @property
    def powers(self) -> NDArray[np.int64]:
        """(q, D) monomial exponents of the polynomial part."""
        return self._core.powers.astype(np.int64)

    @property
    def centers(self) -> NDArray[np.float64]:
        """(m, D) centres of the basis functions."""
        return self._core.centers

    @property
    def center_indices(self) -> NDArray[np.int64] | None:
        """Indices of the centres into ``source`` when ``centers`` was given, else None."""
        c = self._core.center_indices
        return None if c is None else c.astype(np.int64)

    def __repr__(self) -> str:
        return (
            f"RbfWarp(kernel={self._kernel!r}, {self.centers.shape[0]} centres in {self._dim}D, "
            f"degree={self._degree})"
        )


class ThinPlateSpline(RbfWarp):
    """The thin-plate spline of the points' dimension, with an affine part.

    Uses the true polyharmonic kernel: ``r² log r`` in 2D (Bookstein), ``|r|`` in 3D (up to
    the sign, scipy's ``linear``), ``|r|³`` in 1D. Interpolates exactly when ``smoothing=0``.

    Parameters
    ----------
    source, target : (n, D) array_like, D in {1, 2, 3}
        Corresponding points (landmarks).
    smoothing : float or (n,) array_like
        Regularization (0: exact interpolation).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> src = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    >>> tps = sa.ThinPlateSpline(src, src + [0.0, 0.0, 2.0])
    >>> tps(np.array([[0.5, 0.5, 0.5]]))
    array([[0.5, 0.5, 2.5]])
    """

    def __init__(self, source: Any, target: Any, smoothing: Any = 0.0) -> None:
        src = as_points(source, "source")
        d = src.shape[1]
        kernel = {1: "cubic", 2: "thin_plate_spline", 3: "linear"}.get(d)
        if kernel is None:
            raise ShapeatlasError(
                f"Expected `source` to have shape (n, D) with D in 1..3 for a thin-plate spline, "
                f"got {src.shape}; use RbfWarp for other dimensions"
            )
        super().__init__(src, target, kernel=kernel, smoothing=smoothing, degree=1)


def _rebuild(cls: type[RbfWarp], args: tuple[Any, ...], scalar: bool, is_complex: bool) -> Any:
    """Unpickle a warp (see ``RbfWarp.__reduce__``): the same fit of the same inputs."""
    src, tgt, kernel, epsilon, sm, degree, idx, chunk = args
    warp = cls.__new__(cls)
    warp._core = _core.RbfCore(src, tgt, kernel, epsilon, sm, degree, idx, None, chunk)
    warp._kernel, warp._degree, warp._dim, warp._smoothing = kernel, degree, src.shape[1], sm
    warp._scalar_output, warp._complex, warp._args = scalar, is_complex, args
    return warp
