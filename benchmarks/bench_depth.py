"""Depth images of the SMPL body (issue 12 §1): ``DepthCamera.render`` (z-buffer rasterization
in Rust) against Open3D's ``RaycastingScene.cast_rays`` (Embree) on the same 640 x 480 rays,
in one process, with the rays built as a user would build them for Open3D.

Run: ``python benchmarks/bench_depth.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from _common import best_of, machine

import shapeatlas as sa

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "body-templates-odedstein"


def main() -> None:
    print(machine())
    m = trimesh.load(DATA / "human" / "human_man.obj", process=False, force="mesh")
    mesh = sa.Mesh(np.asarray(m.vertices), np.asarray(m.faces))
    centre = mesh.vertices.mean(axis=0)
    for dist in (2.2, 1.2):
        cam = sa.DepthCamera.looking_at(eye=centre + [0.0, 0.0, dist], target=centre)
        t_ours, depth = best_of(lambda cam=cam: cam.render(mesh), repeat=10)

        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)),
            o3d.core.Tensor(mesh.faces.astype(np.uint32)),
        )
        d = cam.directions()  # the pixel-centre rays, as a user would hand them to Open3D
        rays = o3d.core.Tensor(np.hstack([np.tile(cam.centre, (len(d), 1)), d]).astype(np.float32))
        t_o3d, hits = best_of(
            lambda rays=rays, scene=scene: scene.cast_rays(rays)["t_hit"].numpy(), repeat=10
        )
        covered = int(np.isfinite(depth).sum())
        print(
            f"640x480, 6,890-vertex body at {dist} m ({covered} pixels hit): "
            f"shapeatlas {t_ours * 1e3:6.2f} ms, Open3D cast_rays {t_o3d * 1e3:6.2f} ms "
            f"(rays prebuilt), ratio {t_o3d / t_ours:5.1f}x"
        )


if __name__ == "__main__":
    main()
