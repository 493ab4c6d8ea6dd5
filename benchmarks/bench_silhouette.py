"""Projected silhouettes: shapeatlas against trimesh + numpy contour edges, on the inputs users
have.

Workloads (issue 11): the 10 real VerSe L1 vertebrae (marching-cubes surfaces, 18–38k faces,
seen AP from a C-arm centred on each), an 81,920-face icosphere, and the same icosphere with
0.3 mm of vertex noise (thousands of contour fragments). The trimesh + numpy side gets its face
adjacency, face normals and first vertices precomputed (cached, as trimesh caches them) and
finds the contour edges only; shapeatlas's time includes chaining them into polylines with
their 2D/3D points and the Python result (target >= 10x faster). Both find the same edges.
Then the same in a fitting loop, where the vertices change on every call: shapeatlas makes
each instance with ``Mesh.with_vertices``, numpy recomputes the face normals. 2 cores.
"""

from __future__ import annotations

import os

import numpy as np
from _common import best_of, machine, report

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def compare(name: str, tm, view: sa.View, repeat: int = 30) -> tuple[float, float]:
    mesh = sa.Mesh.from_trimesh(tm)
    src = view.source
    adj, adj_edges, normals = tm.face_adjacency, tm.face_adjacency_edges, tm.face_normals
    v0 = tm.vertices[tm.faces[:, 0]]

    def numpy_contour_edges() -> np.ndarray:
        facing = np.einsum("ij,ij->i", normals, src - v0) > 0
        return adj_edges[facing[adj[:, 0]] != facing[adj[:, 1]]]

    sa.silhouette(mesh, view)
    ours, contours = best_of(lambda: sa.silhouette(mesh, view), repeat)
    theirs, edges = best_of(numpy_contour_edges, repeat)
    ours_edges = {tuple(sorted(e)) for e in contours.mesh_edges.tolist()}
    # an open contour repeats its last segment; boundary edges are not in face_adjacency
    theirs_edges = {tuple(sorted(e)) for e in edges.tolist()}
    same = theirs_edges <= ours_edges
    print(
        f"  {name}: {len(tm.faces):,} faces, {len(contours)} contours, "
        f"{len(contours.points)} points; ours {ours * 1e3:.3f} ms, numpy {theirs * 1e3:.3f} ms "
        f"({theirs / ours:.1f}x); same edges: {same}"
    )
    return ours, theirs


def compare_moving(name: str, tm, view: sa.View, repeat: int = 10) -> tuple[float, float]:
    """The silhouette in a fitting loop: new vertices on every call (eight scalings of the
    mesh about its centre, in turn). shapeatlas: ``Mesh.with_vertices`` (the topology and
    the grouping of faces shared) and ``silhouette``, chaining and the Python result included;
    trimesh + numpy: the face normals of the new vertices, the facing test and the contour
    edges (adjacency precomputed: the faces do not change)."""
    base = sa.Mesh.from_trimesh(tm)
    sa.silhouette(base, view)
    v0 = np.asarray(tm.vertices)
    c = v0.mean(axis=0)
    vs = [c + (v0 - c) * (1.0 + 0.01 * k) for k in range(8)]
    f = np.asarray(tm.faces)
    adj, adj_edges, src = tm.face_adjacency, tm.face_adjacency_edges, view.source
    k = [0]

    def ours() -> sa.Silhouette:
        k[0] += 1
        return sa.silhouette(base.with_vertices(vs[k[0] % 8]), view)

    def numpy_contour_edges() -> np.ndarray:
        k[0] += 1
        v = vs[k[0] % 8]
        a = v[f[:, 0]]
        n = np.cross(v[f[:, 1]] - a, v[f[:, 2]] - a)
        facing = np.einsum("ij,ij->i", n, src - a) > 0
        return adj_edges[facing[adj[:, 0]] != facing[adj[:, 1]]]

    t_ours, _ = best_of(ours, repeat)
    t_theirs, _ = best_of(numpy_contour_edges, repeat)
    fresh, _ = best_of(lambda: sa.silhouette(sa.Mesh(vs[3], f), view), max(3, repeat // 3))
    print(
        f"  {name}, new vertices each call: ours {t_ours * 1e3:.3f} ms "
        f"(with a new Mesh(vertices, faces) instead: {fresh * 1e3:.2f} ms), numpy "
        f"{t_theirs * 1e3:.3f} ms ({t_theirs / t_ours:.1f}x)"
    )
    return t_ours, t_theirs


def main() -> None:
    import trimesh

    print(machine())
    tm = trimesh.creation.icosphere(6, radius=30.0)
    view = sa.View.from_c_arm(1000, 600, 0.3, (512, 512), 20, 10, isocenter=(5, -3, 2))
    ours, theirs = compare("icosphere", tm, view)
    report(
        f"silhouette, {len(tm.faces):,}-face icosphere", ours, theirs, "trimesh + numpy", ">= 10x"
    )
    rng = np.random.default_rng(0)
    noisy = trimesh.Trimesh(tm.vertices + rng.normal(scale=0.3, size=tm.vertices.shape), tm.faces)
    ours, theirs = compare("icosphere + 0.3 mm noise", noisy, view, 10)
    report(
        "silhouette, noisy 81,920-face icosphere (many fragments)",
        ours,
        theirs,
        "trimesh + numpy",
        ">= 10x",
    )
    vertebrae = []
    for s in SUBJECTS:
        path = os.path.join(DATA, "verse-l1-vertebrae", "raw", f"sub-verse{s}_segment_20.ply")
        m = trimesh.load(path, process=False)
        v = sa.View.from_c_arm(1000, 700, 0.5, (256, 256), isocenter=m.vertices.mean(axis=0))
        vertebrae.append((s, m, v))
    for run, label, anchor in [
        (compare, "the 10 VerSe vertebrae", "trimesh + numpy"),
        (
            compare_moving,
            "with new vertices each call (a fitting loop), the 10 VerSe vertebrae",
            "trimesh + numpy (normals recomputed)",
        ),
    ]:
        times = [run(f"VerSe {s}", m, v) for s, m, v in vertebrae]
        report(
            f"silhouette {label} (total)",
            sum(t[0] for t in times),
            sum(t[1] for t in times),
            anchor,
            ">= 10x",
        )
    a, b = compare_moving("icosphere", tm, view)
    report(
        "silhouette with new vertices each call, 81,920-face icosphere",
        a,
        b,
        "trimesh + numpy (normals recomputed)",
        ">= 10x",
    )
    mesh = sa.Mesh.from_trimesh(tm)
    outer, _ = best_of(lambda: sa.silhouette(mesh, view, outer_only=True), 20)
    print(f"  outer_only=True, icosphere (a ray cast per side of every edge): {outer * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
