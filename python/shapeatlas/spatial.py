"""Point-set sampling (the Rust core's ``spatial`` module)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_points, check_positive_int

__all__ = ["farthest_point_sampling"]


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
