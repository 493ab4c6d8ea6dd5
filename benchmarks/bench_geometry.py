"""Mesh queries and registration: shapeatlas vs Open3D (and trimesh), side by side in one process.

Workloads (issue 3), on a non-convex, watertight 80,436-face mesh (the synthetic femur,
`shapeatlas.synth.femur_template(0.85)`) unless said otherwise:

- occupancy of every voxel centre of a 256³ grid around it vs Open3D
  `RaycastingScene.compute_occupancy` (target >= 10x faster);
- 100,000 closest points (uniform in its bounding box) vs Open3D `compute_closest_points`
  (target >= 1.5x faster);
- rigid point-to-point ICP of 20,000 surface points, 30 iterations at most, vs Open3D
  `registration_icp` (target: no slower).

The agreement of the results is printed with each line.
"""

from __future__ import annotations

import numpy as np
from _common import best_of, machine, report

import shapeatlas as sa


def main() -> None:
    import open3d as o3d
    import trimesh
    from scipy.spatial.transform import Rotation

    print(machine())
    v, f = sa.synth.femur_template(0.85)
    mesh = sa.Mesh(v, f)
    print(f"mesh: {len(v)} vertices, {len(f)} faces, watertight={mesh.is_watertight}")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))

    # occupancy of a 256³ grid
    lo, hi = v.min(axis=0) - 3.0, v.max(axis=0) + 3.0
    grid = sa.Volume(np.zeros((256, 256, 256), np.uint8), spacing=(hi - lo) / 255, origin=lo)
    centres = grid.voxel_centres()
    c32 = o3d.core.Tensor(centres.astype(np.float32))
    ours, occ = best_of(lambda: sa.voxelize(mesh, like=grid), 3)
    theirs, occ_o3d = best_of(lambda: scene.compute_occupancy(c32).numpy(), 1)
    report(
        "occupancy, 256^3 grid, 80k-face mesh", ours, theirs, "Open3D compute_occupancy", ">= 10x"
    )
    disagree = np.flatnonzero(occ.data.ravel() != (occ_o3d > 0.5))
    wn = mesh.winding_number(centres[disagree]) if disagree.size else np.zeros(0)
    ours_right = int(((wn > 0.5) == occ.data.ravel()[disagree]).sum())
    print(
        f"  {disagree.size} of {centres.shape[0]:,} voxels differ; the generalized winding number "
        f"sides with shapeatlas on {ours_right} of them"
    )

    # closest points
    rng = np.random.default_rng(0)
    q = rng.uniform(lo, hi, (100_000, 3))
    q32 = o3d.core.Tensor(q.astype(np.float32))
    mesh.closest_points(q[:10])
    ours, cp = best_of(lambda: mesh.closest_points(q), 3)
    theirs, ans = best_of(lambda: scene.compute_closest_points(q32), 3)
    report(
        "closest points, 100,000 queries, 80k-face mesh",
        ours,
        theirs,
        "Open3D compute_closest_points",
        ">= 1.5x",
    )
    d_o3d = np.linalg.norm(q - ans["points"].numpy(), axis=1)
    print(
        f"  max |distance difference| {np.abs(d_o3d - cp.distance).max():.1e} mm (float32 in Open3D)"
    )

    # rigid ICP of 20,000 points
    pts, _ = trimesh.sample.sample_surface(
        trimesh.Trimesh(*sa.synth.femur_template(1.5), process=False), 20_000, seed=0
    )
    rot = Rotation.from_euler("xyz", [4, -3, 5], degrees=True).as_matrix()
    src = (pts - pts.mean(axis=0)) @ rot.T + pts.mean(axis=0) + np.array([1.5, -1.0, 2.0])
    ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30)
    est = o3d.pipelines.registration.TransformationEstimationPointToPoint()
    ours, (tr, rms) = best_of(lambda: sa.icp(src, pts, max_iterations=30, tolerance=1e-6), 3)
    theirs, res = best_of(
        lambda: o3d.pipelines.registration.registration_icp(ps, pt, 5.0, np.eye(4), est, crit), 3
    )
    report("rigid ICP, 20,000 points", ours, theirs, "Open3D registration_icp", "no slower")
    print(
        f"  rms shapeatlas {rms:.1e} mm, Open3D {res.inlier_rmse:.1e} mm; "
        f"max |matrix difference| {np.abs(tr.matrix - res.transformation).max():.1e}"
    )


if __name__ == "__main__":
    main()
