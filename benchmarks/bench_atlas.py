"""Atlas building on the 10 VerSe L1 vertebrae (issue 5's real-data workload).

``build_atlas`` from the 5,000-vertex template ``ref_20.ply`` and its 10 landmarks, 2 rounds
(the second registers the first round's mean: bootstrapping), then leave-one-out
generalization. Printed: time, per-shape registration figures, the LOO curve.

Anchor, side by side: the same first round with trimesh's ``nricp_amberg`` as the
registration step (same landmark similarity start, landmarks passed to it), timed on every
shape; its distances are printed next to ours. Scalismo / ShapeWorks need a JVM / their own
binaries and are not run here.

    python benchmarks/bench_atlas.py            # ~40 s + the anchor (~minutes)
    python benchmarks/bench_atlas.py --no-anchor
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from _common import machine, report

import shapeatlas as sa
from shapeatlas.io import read_landmarks, read_mesh
from shapeatlas.validation import generalization

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def main() -> None:
    import trimesh

    print(machine())
    d = os.path.join(DATA, "verse-l1-vertebrae")
    meshes = [os.path.join(d, "raw", f"sub-verse{s}_segment_20.ply") for s in SUBJECTS]
    lms = [m[:-4] + ".json" for m in meshes]
    tmpl, tmpl_lm = os.path.join(d, "ref_20.ply"), os.path.join(d, "ref_20.json")

    t = time.perf_counter()
    atlas = sa.build_atlas(meshes, tmpl, tmpl_lm, lms, iterations=2, progress=False)
    t_build = time.perf_counter() - t
    t = time.perf_counter()
    sa.build_atlas(meshes, tmpl, tmpl_lm, lms, iterations=1, progress=False)
    t_round = time.perf_counter() - t
    t = time.perf_counter()
    sa.build_atlas(meshes, tmpl, tmpl_lm, lms, iterations=1, progress=False, map=map)
    t_serial = time.perf_counter() - t
    print(
        f"build_atlas, 10 meshes (8,810-24,112 vertices), 2 rounds: {t_build:.1f} s "
        f"(one round {t_round:.1f} s with the default thread pool, {t_serial:.1f} s serial)"
    )
    print(f"  {atlas!r}")
    print("  shape                     fwd mm  back mm  Hausdorff  landmarks mm")
    for r in atlas.report:
        print(
            f"  {r.name:24s} {r.mean_distance:7.3f} {r.reverse_distance:8.3f} "
            f"{r.hausdorff:9.2f} {r.landmark_error:12.2f}"
        )
    g = generalization(atlas.aligned, atlas.faces)
    print("  leave-one-out generalization by modes (vertex / surface mm):")
    for m, v, s in zip(g["modes"], g["vertex"], g["surface"], strict=True):
        print(f"    {m}: {v:.3f} / {s:.3f}")
    cum = np.cumsum(atlas.explained_variance_ratio)
    print("  compactness: " + ", ".join(f"{i + 1}: {100 * c:.1f}%" for i, c in enumerate(cum)))

    if "--no-anchor" in sys.argv:
        return
    # the anchor: round 1 with trimesh's non-rigid ICP in place of ours
    tm = read_mesh(tmpl)
    tv = np.asarray(tm.vertices)
    lv = atlas.landmark_vertices
    t_ours = t_theirs = 0.0
    rows = []
    for mesh_path, lm_path in zip(meshes, lms, strict=True):
        target = read_mesh(mesh_path)
        pts = read_landmarks(lm_path)[1]
        sim = sa.procrustes(tv[lv], pts, scaling=True)
        start = trimesh.Trimesh(sim.apply(tv), tm.faces, process=False)
        t = time.perf_counter()
        ours_v, rep = sa.register_template(start, target, lv, pts)
        t_ours += time.perf_counter() - t
        t = time.perf_counter()
        theirs_v = trimesh.registration.nricp_amberg(start, target, lv, pts)
        t_theirs += time.perf_counter() - t
        tgt = sa.Mesh.from_trimesh(target)
        dt = tgt.closest_points(theirs_v).distance.mean()
        db = sa.Mesh(theirs_v, tm.faces).closest_points(target.vertices).distance.mean()
        rows.append((rep.mean_distance, rep.reverse_distance, dt, db))
    report(
        "VerSe round 1, 10 template fits (serial)",
        t_ours,
        t_theirs,
        "trimesh nricp_amberg",
        "faster, at <= the distance",
    )
    r = np.asarray(rows)
    print(
        f"  mean distance fwd/back: shapeatlas {r[:, 0].mean():.3f}/{r[:, 1].mean():.3f} mm "
        f"(worst {r[:, 0].max():.3f}/{r[:, 1].max():.3f}), trimesh "
        f"{r[:, 2].mean():.3f}/{r[:, 3].mean():.3f} mm "
        f"(worst {r[:, 2].max():.3f}/{r[:, 3].max():.3f})"
    )


if __name__ == "__main__":
    main()
