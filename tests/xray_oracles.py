"""Independent (numpy) oracles for the X-ray tests (issue 4).

Nothing here calls shapeatlas: the analytic chord of a ray through a voxel box, an exact
line integral through voxel-constant data by sorting all plane crossings (no incremental
traversal), a point-in-triangle rasterizer with an ambiguity band, the tangency circle of a
sphere seen from a point, and the similarity measures written out from their definitions.
"""

from __future__ import annotations

import numpy as np


# ------------------------------------------------------------------ geometry of a voxel grid
def grid_matrix(spacing, direction) -> np.ndarray:
    """``A`` with ``world = origin + A @ index`` (columns: direction scaled by spacing)."""
    return np.asarray(direction, dtype=float) * np.asarray(spacing, dtype=float)


def ray_in_index_space(origin, spacing, direction, source, dirs):
    """A world ray ``source + t · dirs`` in index space: ``p0 + t · dp`` (same ``t``)."""
    a_inv = np.linalg.inv(grid_matrix(spacing, direction))
    p0 = a_inv @ (np.asarray(source, float) - np.asarray(origin, float))
    dp = np.atleast_2d(dirs) @ a_inv.T
    return p0, dp


def slab_interval(p0, dp, lo, hi):
    """Parameter interval ``[t0, t1]`` (``t0 >= 0``) of ``p0 + t · dp`` inside the box
    ``[lo, hi]``, vectorized over the rows of ``dp``; ``t1 <= t0`` when it misses."""
    p0 = np.broadcast_to(np.asarray(p0, float), dp.shape)
    lo = np.broadcast_to(np.asarray(lo, float), dp.shape)
    hi = np.broadcast_to(np.asarray(hi, float), dp.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - p0) / dp
        tb = (hi - p0) / dp
    par = dp == 0
    inside = (p0 >= lo) & (p0 <= hi)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
    return np.maximum(tmin.max(axis=1), 0.0), tmax.min(axis=1)


def box_chords(shape, spacing, origin, direction, source, dirs) -> np.ndarray:
    """World length of each ray (unit ``dirs``, from ``source``, ``t >= 0``) inside the
    voxel box ``[-0.5, n - 0.5]`` of a grid."""
    p0, dp = ray_in_index_space(origin, spacing, direction, source, dirs)
    t0, t1 = slab_interval(p0, dp, -0.5, np.asarray(shape, float) - 0.5)
    return np.maximum(t1 - t0, 0.0)


def exact_line_integral(data, spacing, origin, direction, source, d) -> float:
    """∫ data along ``source + t · d`` (unit ``d``, ``t >= 0``) for voxel-constant data
    (voxel ``(i, j, k)`` spans ``± 0.5`` about its index): all plane crossings sorted, each
    piece's voxel found from its midpoint."""
    shape = np.asarray(data.shape)
    p0, dp = ray_in_index_space(origin, spacing, direction, source, d)
    dp = dp[0]
    t0, t1 = slab_interval(p0, dp[None], -0.5, shape - 0.5)
    t0, t1 = float(t0[0]), float(t1[0])
    if not t1 > t0:
        return 0.0
    ts = [np.array([t0, t1])]
    for a in range(3):
        if dp[a] != 0:
            planes = np.arange(shape[a] + 1) - 0.5
            t = (planes - p0[a]) / dp[a]
            ts.append(t[(t > t0) & (t < t1)])
    t = np.unique(np.concatenate(ts))
    mid = 0.5 * (t[:-1] + t[1:])
    idx = np.floor(p0[None] + mid[:, None] * dp[None] + 0.5).astype(int)
    idx = np.clip(idx, 0, shape - 1)
    vals = np.asarray(data, float)[idx[:, 0], idx[:, 1], idx[:, 2]]
    return float((vals * np.diff(t)).sum())


def pixel_grid(width: int, height: int) -> np.ndarray:
    """``(H·W, 2)`` pixel centres ``(u, v)`` in C order of an ``(H, W)`` image."""
    jj, ii = np.meshgrid(np.arange(width), np.arange(height))
    return np.column_stack([jj.ravel(), ii.ravel()]).astype(np.float64)


def hu_to_mu(hu, mu_water: float):
    """``μ = μ_water · max(0, 1 + HU / 1000)``."""
    return mu_water * np.maximum(0.0, 1.0 + np.asarray(hu, float) / 1000.0)


# ------------------------------------------------------------------ rasterization
def raster_triangles(uv_tri: np.ndarray, width: int, height: int, eps: float = 1e-6):
    """Pixel centres inside projected triangles ``(F, 3, 2)``: ``(inner, outer)`` masks,
    ``inner`` where a centre is more than ``eps`` px inside some triangle, ``outer`` where it
    is at most ``eps`` px outside one; a correct rasterization lies between the two."""
    inner = np.zeros((height, width), bool)
    outer = np.zeros((height, width), bool)
    lo = np.maximum(np.ceil(uv_tri.min(axis=1) - eps).astype(int), 0)
    hi = np.minimum(np.floor(uv_tri.max(axis=1) + eps).astype(int), [width - 1, height - 1])
    for k in range(len(uv_tri)):
        if (lo[k] > hi[k]).any():
            continue
        uu, vv = np.meshgrid(np.arange(lo[k][0], hi[k][0] + 1), np.arange(lo[k][1], hi[k][1] + 1))
        uu, vv = uu.ravel(), vv.ravel()
        a, b, c = uv_tri[k]
        area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if area == 0:
            continue
        s = np.sign(area)
        dmin = np.full(len(uu), np.inf)
        for p, q in ((a, b), (b, c), (c, a)):
            e = q - p
            dist = s * (e[0] * (vv - p[1]) - e[1] * (uu - p[0])) / np.hypot(e[0], e[1])
            dmin = np.minimum(dmin, dist)
        inner[vv[dmin > eps], uu[dmin > eps]] = True
        outer[vv[dmin > -eps], uu[dmin > -eps]] = True
    return inner, outer


# ------------------------------------------------------------------ sphere seen from a point
def tangency_circle(source, centre, radius: float, n: int = 20000) -> np.ndarray:
    """``(n, 3)`` points of the circle where the cone from ``source`` touches the sphere."""
    s = np.asarray(source, float)
    c = np.asarray(centre, float)
    w = c - s
    d = np.linalg.norm(w)
    w = w / d
    a = np.cross(w, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 1e-3:
        a = np.cross(w, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(w, a)
    cc = s + w * (d - radius**2 / d)
    rho = radius * np.sqrt(d * d - radius**2) / d
    th = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return cc + rho * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)


def point_segments_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each 2D point to the nearest of the segments ``a[k] → b[k]``."""
    out = np.full(len(points), np.inf)
    ab = b - a
    ll = np.maximum((ab**2).sum(axis=1), 1e-300)
    for s in range(0, len(points), 2048):
        p = points[s : s + 2048, None, :]
        t = np.clip(((p - a[None]) * ab[None]).sum(axis=2) / ll[None], 0.0, 1.0)
        q = a[None] + t[..., None] * ab[None]
        out[s : s + 2048] = np.sqrt(((p - q) ** 2).sum(axis=2)).min(axis=1)
    return out


# ------------------------------------------------------------------ image similarity
def ncc_ref(a, b) -> float:
    """Pearson correlation of the pixel values."""
    x = np.asarray(a, float).ravel()
    y = np.asarray(b, float).ravel()
    x = x - x.mean()
    y = y - y.mean()
    return float((x * y).sum() / np.sqrt((x * x).sum() * (y * y).sum()))


def gradient_correlation_ref(a, b) -> float:
    """Mean NCC of the horizontal and vertical central-difference gradients (interior)."""

    def gx(im):
        return 0.5 * (im[1:-1, 2:] - im[1:-1, :-2])

    def gy(im):
        return 0.5 * (im[2:, 1:-1] - im[:-2, 1:-1])

    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return 0.5 * (ncc_ref(gx(a), gx(b)) + ncc_ref(gy(a), gy(b)))


def mutual_information_ref(a, b, bins: int) -> float:
    """MI (nats) from ``numpy.histogram2d`` with ``bins`` equal bins over each range."""
    h, _, _ = np.histogram2d(np.ravel(a), np.ravel(b), bins=bins)
    p = h / h.sum()
    pa = p.sum(axis=1)
    pb = p.sum(axis=0)
    nz = p > 0
    return float((p[nz] * np.log(p[nz] / np.outer(pa, pb)[nz])).sum())


def entropy_ref(a, bins: int) -> float:
    """Shannon entropy (nats) of the ``bins``-bin histogram over the image's range."""
    h, _ = np.histogram(np.ravel(a), bins=bins)
    p = h[h > 0] / h.sum()
    return float(-(p * np.log(p)).sum())
