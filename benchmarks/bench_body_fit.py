"""Body template fitting (issue 12 §4): ``shapeatlas.body.fit`` (skeleton initialization,
re-initialization, non-rigid ICP in Rust, Loop subdivision) against
``trimesh.registration.nricp_amberg`` on the same target and the same start, in one process.

Target: the SMPL woman posed by the skinning (arms 40° down, left knee 30°, torso 20°),
scanned front and back by portrait Kinects at 1.6 m with the Kinect noise model (~108k scan
points); template: the SMPL man; sensor joints: the woman's, 2 cm off. trimesh gets the scan
mesh and our skeleton-initialized template (the start its users would need), with its
default schedule. Errors against the ground truth (shared SMPL topology).

Run: ``python benchmarks/bench_body_fit.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh
from _common import machine

import shapeatlas as sa
from shapeatlas.body import Skeleton

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "body-templates-odedstein"
CENTRE = np.array([0.0, 0.85, 0.0])


def _load(who: str) -> sa.Mesh:
    m = trimesh.load(DATA / "human" / f"human_{who}.obj", process=False, force="mesh")
    return sa.Mesh(np.asarray(m.vertices), np.asarray(m.faces))


def _errors(v: np.ndarray, target: sa.Mesh) -> tuple[float, float]:
    return (
        1000 * float(target.closest_points(v).distance.mean()),
        1000 * float(np.linalg.norm(v - target.vertices, axis=1).mean()),
    )


def main() -> None:
    print(machine())
    man, woman = _load("man"), _load("woman")
    posed = Skeleton.smpl(woman).pose(woman, sa.body.example_pose())
    cams = [
        sa.DepthCamera.looking_at(eye=CENTRE + [0, 0, s * 1.6], target=CENTRE, up=(1, 0, 0))
        for s in (1.0, -1.0)
    ]
    depths = [c.scan(posed.mesh, seed=i) for i, c in enumerate(cams)]
    scan = sa.body.scan_mesh(cams, depths)
    joints = posed.skeleton.with_noise(0.02, seed=1)
    print(f"scan: {len(scan.vertices)} points, {len(scan.faces)} triangles")
    sm = Skeleton.smpl(man)

    t0 = time.perf_counter()
    fit = sa.body.fit(man, scan, sm, joints)
    t_ours = time.perf_counter() - t0
    s, c = _errors(fit.fitted.vertices, posed.mesh)
    print(f"shapeatlas.body.fit: {t_ours:.2f} s; surface {s:.2f} mm, correspondence {c:.1f} mm")
    for st in fit.stages:
        print(
            f"  {st.name:14s} {st.seconds:6.2f} s  scan->surface {1000 * st.scan_to_surface:6.2f} mm"
        )
    plain = sa.body.fit(man, scan, sm, joints, initialize=False)
    s0, c0 = _errors(plain.fitted.vertices, posed.mesh)
    print(f"  without skeleton initialization: surface {s0:.2f} mm, correspondence {c0:.1f} mm")

    start = sm.deform(man, joints)  # the same skeleton-driven start
    src = trimesh.Trimesh(start.vertices, start.faces, process=False)
    tgt = trimesh.Trimesh(scan.vertices, scan.faces, process=False)
    t0 = time.perf_counter()
    out = trimesh.registration.nricp_amberg(src, tgt)
    t_tm = time.perf_counter() - t0
    s1, c1 = _errors(np.asarray(out), posed.mesh)
    print(
        f"trimesh nricp_amberg (same start): {t_tm:.2f} s; surface {s1:.2f} mm, correspondence {c1:.1f} mm"
    )
    print(f"ratio: {t_tm / t_ours:.1f}x faster (target >= 10x at a smaller error)")


if __name__ == "__main__":
    main()
