"""Point-set sampling and point-cloud normals (the Rust core's ``spatial`` module)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_points, check_positive_int
from ._core import ShapeatlasError

__all__ = ["estimate_normals", "farthest_point_sampling"]


def farthest_point_sampling(points: Any, k: int) -> NDArray[np.int64]:
    """Indices of ``k`` well-spread rows of ``points (n, D)`` (greedy farthest-point sampling).

    Starts from the point farthest from the centroid; each next point is the one farthest from
    those already chosen.

    Parameters
    ----------
    points : (n, D) array_like or mesh
    k : int
        ``1 <= k <= n``.

    Returns
    -------
    (k,) int64

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> pts = np.arange(10.0).reshape(-1, 1)
    >>> sorted(sa.farthest_point_sampling(pts, 3).tolist())
    [0, 4, 9]
    """
    x = as_points(points, "points")
    k = check_positive_int(k, "k")
    return _core.farthest_point_sampling(x, k).astype(np.int64)


def estimate_normals(points: Any, k: int = 10, *, outward_from: Any = None) -> NDArray[np.float64]:
    """Unit normals ``(n, 3)`` of a point cloud: the smallest principal direction of each
    point's ``k`` nearest points (Rust, parallel).

    Parameters
    ----------
    points : (n, 3) array_like
    k : int
        Neighbours, at least 3.
    outward_from : (3,) or (n, 3) array_like, optional
        Flip each normal to point away from this point (one for all, or one per point: e.g.
        the closest point of a skeleton inside a body). Otherwise the signs are arbitrary.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> g = np.stack(np.meshgrid(np.arange(5.0), np.arange(5.0)), -1).reshape(-1, 2)
    >>> n = sa.spatial.estimate_normals(np.c_[g, np.zeros(25)], outward_from=(0, 0, -1))
    >>> np.allclose(n, [0, 0, 1])
    True
    """
    p = as_points(points, "points", dim=3)
    kk = check_positive_int(k, "k", minimum=3)
    n = _core.estimate_normals(p, kk)
    if outward_from is not None:
        o = np.asarray(outward_from, dtype=np.float64)
        if o.shape not in ((3,), p.shape):
            raise ShapeatlasError(
                f"Expected `outward_from` to have shape (3,) or {p.shape}, got {o.shape}"
            )
        flip = np.einsum("ij,ij->i", n, p - o) < 0
        n[flip] *= -1
    return n
