"""Projected silhouette of an 81,920-face mesh: shapeatlas vs a trimesh + numpy implementation.

Issue 4's workload: the contour edges (between faces facing the source and faces facing away)
of an icosphere with 81,920 faces seen from a C-arm view. The trimesh + numpy side gets its
face adjacency, face normals and first vertices precomputed (cached, as trimesh caches them)
and finds the contour edges only; shapeatlas's time includes chaining them into polylines
with their 2D/3D points (target >= 10x faster). Both find the same edges.
"""

from __future__ import annotations

import numpy as np
from _common import best_of, machine, report

import shapeatlas as sa


def main() -> None:
    import trimesh

    print(machine())
    tm = trimesh.creation.icosphere(6, radius=30.0)
    mesh = sa.Mesh.from_trimesh(tm)
    view = sa.View.from_c_arm(1000, 600, 0.3, (512, 512), 20, 10, isocenter=(5, -3, 2))
    src = view.source
    adj, adj_edges, normals = tm.face_adjacency, tm.face_adjacency_edges, tm.face_normals
    v0 = tm.vertices[tm.faces[:, 0]]

    def numpy_contour_edges() -> np.ndarray:
        facing = np.einsum("ij,ij->i", normals, src - v0) > 0
        return adj_edges[facing[adj[:, 0]] != facing[adj[:, 1]]]

    sa.silhouette(mesh, view)
    ours, contours = best_of(lambda: sa.silhouette(mesh, view), 50)
    theirs, edges = best_of(numpy_contour_edges, 50)
    report(
        f"silhouette, {len(tm.faces):,}-face icosphere",
        ours,
        theirs,
        "trimesh + numpy (edges only)",
        ">= 10x",
    )
    ours_edges = {tuple(sorted(e)) for c in contours for e in c.mesh_edges}
    theirs_edges = {tuple(sorted(e)) for e in edges.tolist()}
    print(
        f"  {len(contours)} closed contour(s), {sum(len(c) for c in contours)} points; "
        f"same edges as numpy: {ours_edges == theirs_edges}"
    )
    outer, _ = best_of(lambda: sa.silhouette(mesh, view, outer_only=True), 20)
    print(f"  outer_only=True (one ray cast per side of every contour edge): {outer * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
