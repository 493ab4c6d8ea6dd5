"""Generate ``python/shapeatlas/body/smpl_coarse.npz``: a coarse mesh of the SMPL template
topology for the early, stiff levels of :func:`shapeatlas.body.fit`, and its two maps.

The SMPL male template (T-pose, metres) is decimated by Open3D's quadric edge collapse to
``FACES`` triangles. Both maps are combinatorial (vertex indices and barycentric weights),
so they hold for any mesh with the SMPL topology (the female template, a posed or fitted body):

- ``coarse_vertices`` (C, 3) uint16 and ``coarse_weights`` (C, 3) float32: each coarse vertex
  as the barycentric combination of the three vertices of the SMPL face holding its closest
  point on the template;
- ``coarse_faces`` (F, 3) uint16: the coarse triangles;
- ``fine_vertices`` (6890, 3) uint16 and ``fine_weights`` (6890, 3) float32: each SMPL vertex
  as the barycentric combination of the three coarse vertices of the coarse face holding its
  closest point on the coarse mesh (used to carry the coarse fit's displacements back).

Run: ``python tools/make_smpl_coarse.py HUMAN_MAN_OBJ`` with the SMPL male template of
``../shared/data/body-templates-odedstein/human/`` (needs ``open3d``, a test dependency).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh

OUT = Path(__file__).resolve().parents[1] / "python" / "shapeatlas" / "body" / "smpl_coarse.npz"
#: triangles of the coarse mesh (3,002 vertices): measured on issue 12's posed scan, the
#: re-initialization on it gives the fine fit's errors (BENCHMARKS.md)
FACES = 6000


def barycentric_map(
    vertices: np.ndarray, faces: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the vertex indices (3,) of the face holding its closest point on the
    mesh and their barycentric weights (3,), clipped to the triangle and summing to 1."""
    tm = trimesh.Trimesh(vertices, faces, process=False)
    closest, _, tri = trimesh.proximity.closest_point(tm, points)
    w = trimesh.triangles.points_to_barycentric(tm.triangles[tri], closest)
    w = np.clip(w, 0.0, 1.0)
    w /= w.sum(axis=1, keepdims=True)
    return faces[tri], w


def main(path: str) -> None:
    m = trimesh.load(path, process=False)
    v = np.array(m.vertices, dtype=np.float64)
    f = np.array(m.faces, dtype=np.int64)
    assert len(v) == 6890, len(v)
    o = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    c = o.simplify_quadric_decimation(FACES)
    c.remove_unreferenced_vertices()
    cv, cf = np.asarray(c.vertices), np.asarray(c.triangles, dtype=np.int64)
    c_idx, c_w = barycentric_map(v, f, cv)
    placed = np.einsum("nk,nkd->nd", c_w, v[c_idx])
    f_idx, f_w = barycentric_map(placed, cf, v)
    back = np.einsum("nk,nkd->nd", f_w, placed[f_idx])
    print(
        f"{len(cv)} coarse vertices, {len(cf)} faces; coarse vertices moved by "
        f"{1e3 * np.abs(placed - cv).max():.2f} mm at most onto the template; the template "
        f"from the coarse mesh: mean {1e3 * np.linalg.norm(back - v, axis=1).mean():.2f} mm"
    )
    np.savez_compressed(
        OUT,
        coarse_vertices=c_idx.astype(np.uint16),
        coarse_weights=c_w.astype(np.float32),
        coarse_faces=cf.astype(np.uint16),
        fine_vertices=f_idx.astype(np.uint16),
        fine_weights=f_w.astype(np.float32),
    )
    print(f"wrote {OUT} ({OUT.stat().st_size:,} bytes)")


if __name__ == "__main__":
    main(sys.argv[1])
