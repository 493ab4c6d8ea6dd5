"""Independent (numpy) oracles and data loaders for the geometry tests.

Nothing here calls shapeatlas: these are the brute-force references the package is checked
against (point-triangle distances, ray-triangle intersections), and loaders for the real meshes.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

VERSE_SUBJECTS = ("010", "013", "016", "018", "022", "023", "024", "026", "030", "041")


def verse_paths(data_dir: pathlib.Path, subject: str) -> tuple[pathlib.Path, pathlib.Path]:
    """The ``.ply`` mesh and ``.json`` landmarks of one raw VerSe L1 vertebra."""
    base = data_dir / "verse-l1-vertebrae" / "raw" / f"sub-verse{subject}_segment_20"
    return base.with_suffix(".ply"), base.with_suffix(".json")


def load_landmarks(path: pathlib.Path) -> np.ndarray:
    """Scalismo landmark JSON → (L, 3) float64, in the order of the ids (A, B, ...)."""
    items = json.loads(path.read_text())
    items = sorted(items, key=lambda d: d["id"])
    return np.array([d["coordinates"] for d in items], dtype=np.float64)


def load_trimesh(path: pathlib.Path):
    import trimesh

    return trimesh.load(str(path), process=False)


# ------------------------------------------------------------------ point-triangle distance
def closest_point_triangles(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point to ``p`` on each triangle ``(a, b, c)`` (Ericson, Real-Time Collision
    Detection, 5.1.5), vectorized over broadcastable leading axes.

    Returns the closest points ``(..., 3)`` and their barycentric coordinates ``(..., 3)``.
    """

    def dot(x, y):
        return np.einsum("...i,...i->...", x, y)

    ab = b - a
    ac = c - a
    ap = p - a
    bp = p - b
    cp = p - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = va + vb + vc
        v_in = vb / den
        w_in = vc / den
    shape = np.broadcast_shapes(d1.shape, d3.shape, d5.shape)
    zeros = np.zeros(shape)
    ones = np.ones(shape)
    conds = [
        (d1 <= 0) & (d2 <= 0),  # vertex a
        (d3 >= 0) & (d4 <= d3),  # vertex b
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),  # edge ab
        (d6 >= 0) & (d5 <= d6),  # vertex c
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),  # edge ac
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),  # edge bc
    ]
    conds = [np.broadcast_to(cnd, shape) for cnd in conds]
    # barycentric (u, v, w) for each region
    v = np.select(conds, [zeros, ones, t_ab, zeros, zeros, 1 - t_bc], default=v_in)
    w = np.select(conds, [zeros, zeros, zeros, ones, t_ac, t_bc], default=w_in)
    u = 1.0 - v - w
    bary = np.stack([u, v, w], axis=-1)
    q = a + v[..., None] * ab + w[..., None] * ac
    return q, bary


def brute_force_closest(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, chunk: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact closest surface distance of each point by checking every face.

    Returns ``(distance (M,), closest point (M, 3), per-face distances of the last chunk)``;
    the last value is only there for debugging.
    """
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    dist = np.empty(len(points))
    closest = np.empty((len(points), 3))
    d_all = None
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk, None, :]
        q, _ = closest_point_triangles(p, a[None], b[None], c[None])
        d_all = np.linalg.norm(q - p, axis=-1)
        k = np.argmin(d_all, axis=1)
        dist[s : s + chunk] = d_all[np.arange(len(k)), k]
        closest[s : s + chunk] = q[np.arange(len(k)), k]
    return dist, closest, d_all


def point_face_distance(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, face_index: np.ndarray
) -> np.ndarray:
    """Distance of each point to one given face."""
    tri = vertices[faces[face_index]]
    q, _ = closest_point_triangles(points, tri[:, 0], tri[:, 1], tri[:, 2])
    return np.linalg.norm(q - points, axis=-1)


# ------------------------------------------------------------------ ray-triangle intersection
def brute_force_ray_hits(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    direction: np.ndarray,
    eps: float = 1e-12,
) -> tuple[np.ndarray, np.ndarray]:
    """Every intersection of one ray with every face (Möller–Trumbore), sorted by distance.

    Returns the Euclidean distances along the ray and the faces hit.
    """
    d = direction / np.linalg.norm(direction)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    e1 = b - a
    e2 = c - a
    pv = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - a
    u = np.einsum("ij,ij->i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = (qv @ d) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    idx = np.flatnonzero(hit)
    order = np.argsort(t[idx])
    return t[idx][order], idx[order]


# ------------------------------------------------------------------ small synthetic meshes
def grid_mesh(n: int = 6, size: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """An open, flat (n+1)×(n+1) vertex grid in the z=0 plane, 2·n² faces, normals +z."""
    xs = np.linspace(0.0, size, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    verts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    faces = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            b = (i + 1) * (n + 1) + j
            faces.append([a, b, b + 1])
            faces.append([a, b + 1, a + 1])
    return verts, np.array(faces, dtype=np.int64)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# ------------------------------------------------------------------ generalized winding number
def brute_force_winding_number(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, chunk: int = 64
) -> np.ndarray:
    """Sum of the signed solid angles of all faces over 4π (Van Oosterom & Strackee 1983)."""
    out = np.empty(len(points))
    tri = vertices[faces]
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk, None, None, :]
        r = tri[None] - p  # (m, F, 3, 3)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("...i,...i->...", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("...i,...i->...", a, b) * lc
            + np.einsum("...i,...i->...", a, c) * lb
            + np.einsum("...i,...i->...", b, c) * la
        )
        out[s : s + chunk] = (2 * np.arctan2(det, den)).sum(axis=-1) / (4 * np.pi)
    return out
