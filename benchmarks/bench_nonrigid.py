"""Non-rigid template fitting: shapeatlas `nonrigid_icp` vs `trimesh.registration.nricp_amberg`.

Issue 3's workload: the 6,890-vertex SMPL male template fitted to the female template
(`../shared/data/body-templates-odedstein/human`, metres), both methods with their default
schedules, no landmarks. Reported: time, and the mean surface distance both ways
(template→target closest-point distance of the fitted vertices; target vertices → fitted
surface), in mm. Target: >= 10x faster at equal or lower distance.
"""

from __future__ import annotations

import os
import time

import numpy as np
from _common import machine, report

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)


def main() -> None:
    import trimesh

    print(machine())
    d = os.path.join(DATA, "body-templates-odedstein", "human")
    man = trimesh.load(os.path.join(d, "human_man.obj"), process=False)
    woman = trimesh.load(os.path.join(d, "human_woman.obj"), process=False)
    target = sa.Mesh.from_trimesh(woman)

    def distances(v: np.ndarray) -> tuple[float, float]:
        fwd = target.closest_points(v).distance.mean() * 1000
        back = sa.Mesh(v, man.faces).closest_points(woman.vertices).distance.mean() * 1000
        return float(fwd), float(back)

    t = time.perf_counter()
    ours_v = sa.nonrigid_icp(man, woman).vertices
    ours = time.perf_counter() - t
    t = time.perf_counter()
    theirs_v = trimesh.registration.nricp_amberg(man, woman)
    theirs = time.perf_counter() - t
    report(
        "non-rigid fit, SMPL male -> female (6,890 vertices)",
        ours,
        theirs,
        "trimesh nricp_amberg",
        ">= 10x",
    )
    a, b = distances(ours_v), distances(theirs_v)
    print(f"  mean distance template->target: shapeatlas {a[0]:.3f} mm, trimesh {b[0]:.3f} mm")
    print(f"  mean distance target->template: shapeatlas {a[1]:.3f} mm, trimesh {b[1]:.3f} mm")


if __name__ == "__main__":
    main()
