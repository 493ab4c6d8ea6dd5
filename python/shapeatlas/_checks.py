"""Input validation at the Python boundary: one place, messages that name the argument.

Every public function converts its array arguments here, so that errors read like
``Expected `target` to have shape (2000, 3), got (2000, 2)`` and arrays reach the Rust core as
C-contiguous float64.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._core import ShapeatlasError

__all__ = [
    "contiguous",
    "as_array",
    "as_points",
    "as_vector",
    "as_index_array",
    "as_cells",
    "is_mesh_like",
    "fmt_shape",
]


def fmt_shape(shape: Sequence[int | None]) -> str:
    """Format a shape like numpy does, with ``None`` shown as a letter (``(n, 3)``)."""
    letters = iter("nmkpqr")
    parts = [str(s) if s is not None else next(letters) for s in shape]
    if len(parts) == 1:
        return f"({parts[0]},)"
    return "(" + ", ".join(parts) + ")"


def contiguous(x: Any, dtype: Any) -> NDArray[Any]:
    """``x`` as a C-contiguous, aligned array of ``dtype`` (copied only when needed).

    Aligned as well as contiguous: arrays that Dask or pickle protocol 5 rebuild from raw
    buffers on a worker can start at odd addresses, which the Rust core cannot read in place.
    """
    return np.require(x, dtype=dtype, requirements=["C_CONTIGUOUS", "ALIGNED"])


def is_mesh_like(obj: Any) -> bool:
    """Whether ``obj`` looks like a triangle mesh (``.vertices`` and ``.faces``, e.g. trimesh)."""
    return hasattr(obj, "vertices") and hasattr(obj, "faces") and not isinstance(obj, np.ndarray)


def as_array(x: Any, name: str, *, finite: bool = True) -> NDArray[np.float64]:
    """Convert ``x`` to a C-contiguous float64 array.

    Raises
    ------
    TypeError
        If ``x`` is not array-like or its values are not real numbers.
    ValueError
        If ``finite`` and ``x`` holds NaN or infinity.
    """
    if x is None or isinstance(x, (str, bytes, dict)):
        raise TypeError(f"Expected `{name}` to be an array of real numbers, got {type(x).__name__}")
    if is_mesh_like(x):
        x = x.vertices
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged lists and the like
        raise TypeError(
            f"Expected `{name}` to be an array of real numbers, got {type(x).__name__} ({exc})"
        ) from None
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating)
        or np.issubdtype(arr.dtype, np.integer)
        or arr.dtype == np.bool_
    ):
        raise TypeError(f"Expected `{name}` to be an array of real numbers, got dtype {arr.dtype}")
    out = contiguous(arr, np.float64)
    if finite and out.size and not np.isfinite(out).all():
        bad = np.argwhere(~np.isfinite(out))[0]
        # the core's wording (Error::NonFinite)
        where = f" in row {bad[0]}" if out.ndim >= 1 else ""
        raise ShapeatlasError(
            f"Expected `{name}` to contain only finite values, got a non-finite value{where}"
        )
    return out


def as_points(
    x: Any,
    name: str,
    *,
    dim: int | None = None,
    n: int | None = None,
    min_points: int = 1,
) -> NDArray[np.float64]:
    """Convert ``x`` to an ``(n, D)`` float64 point array and check its shape.

    Parameters
    ----------
    x : array_like or mesh
        Points (a mesh gives its vertices).
    name : str
        Argument name used in error messages.
    dim : int, optional
        Required number of columns ``D``.
    n : int, optional
        Required number of rows.
    min_points : int
        Minimum number of rows.
    """
    arr = as_array(x, name)
    rows = str(n) if n is not None else "n"
    cols = str(dim) if dim is not None else "D"
    expected = f"({rows}, {cols})"
    wrong_cols = dim is not None and arr.ndim == 2 and arr.shape[1] != dim
    wrong_rows = n is not None and arr.ndim == 2 and arr.shape[0] != n
    if arr.ndim != 2 or wrong_cols or wrong_rows:
        raise ShapeatlasError(f"Expected `{name}` to have shape {expected}, got {tuple(arr.shape)}")
    if arr.shape[1] == 0:
        raise ShapeatlasError(
            f"Expected `{name}` to have shape (n, D) with D >= 1, got {arr.shape}"
        )
    if arr.shape[0] < min_points:
        raise ShapeatlasError(
            f"Expected `{name}` to have at least {min_points} points, got {arr.shape[0]}"
        )
    return arr


def as_vector(x: Any, name: str, *, n: int | None = None) -> NDArray[np.float64]:
    """Convert ``x`` to a 1D float64 array of length ``n`` (any length if ``None``)."""
    arr = as_array(x, name)
    if arr.ndim != 1 or (n is not None and arr.shape[0] != n):
        raise ShapeatlasError(f"Expected `{name}` to have shape {fmt_shape([n])}, got {arr.shape}")
    return arr


def as_index_array(x: Any, name: str, *, upper: int) -> NDArray[np.uint64]:
    """Convert ``x`` to a 1D array of indices in ``[0, upper)``."""
    arr = np.asarray(x)
    if arr.size == 0:
        raise ShapeatlasError(f"Expected `{name}` to have at least one index, got none")
    if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(
            f"Expected `{name}` to be an array of integer indices, got dtype {arr.dtype}"
        )
    if arr.ndim != 1:
        raise ShapeatlasError(f"Expected `{name}` to have shape (m,), got {arr.shape}")
    if arr.size and (arr.min() < 0 or arr.max() >= upper):
        bad = arr[(arr < 0) | (arr >= upper)][0]
        raise ShapeatlasError(f"Expected `{name}` to hold indices in [0, {upper}), got {bad}")
    return contiguous(arr, np.uint64)


def as_cells(x: Any, name: str, *, width: int, upper: int, letter: str = "T") -> NDArray[np.uint32]:
    """Convert ``x`` to a non-empty ``(T, width)`` uint32 array of indices in ``[0, upper)``
    (triangles, tetrahedra)."""
    t = np.asarray(x)
    if t.dtype == np.bool_ or not np.issubdtype(t.dtype, np.integer):
        raise TypeError(f"Expected `{name}` to be integer indices, got dtype {t.dtype}")
    if t.ndim != 2 or t.shape[1] != width or t.shape[0] == 0:
        raise ShapeatlasError(f"Expected `{name}` to have shape ({letter}, {width}), got {t.shape}")
    if t.min() < 0 or t.max() >= upper:
        bad = int(t.min()) if t.min() < 0 else int(t.max())
        raise ShapeatlasError(f"Expected `{name}` to hold indices in [0, {upper}), got {bad}")
    return contiguous(t, np.uint32)


def check_positive_int(x: Any, name: str, *, minimum: int = 1) -> int:
    """Check that ``x`` is an integer ``>= minimum`` and return it."""
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise TypeError(f"Expected `{name}` to be an integer, got {type(x).__name__}")
    if x < minimum:
        raise ShapeatlasError(f"Expected `{name}` to be an integer >= {minimum}, got {x}")
    return int(x)


def check_real(x: Any, name: str) -> float:
    """Check that ``x`` is a finite real scalar and return it."""
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise TypeError(f"Expected `{name}` to be a real number, got {type(x).__name__}")
    v = float(x)
    if not np.isfinite(v):
        raise ShapeatlasError(f"Expected `{name}` to be a finite number, got {v}")
    return v
