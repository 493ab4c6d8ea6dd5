"""Multi-structure knee model (issue 10 §4): leave one subject out of the 12 knees of
``knee-ssm-synthetic`` (femur, tibia, patella in correspondence), the joint model of the other
11 conditioned on the held-out femur (``ShapeModel.conditional``), and the mean vertex error of
the predicted tibia and patella against the truth, next to the error of their mean shapes.

Run: ``python benchmarks/bench_knee.py``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh
from _common import machine

import shapeatlas as sa

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "knee-ssm-synthetic" / "meshes"
BONES = ("Femur", "Tibia", "Patella")


def main() -> None:
    print(machine())
    knees = {
        b.lower(): [trimesh.load(DATA / f"S{i:03d}_{b}.ply", process=False) for i in range(1, 13)]
        for b in BONES
    }
    rows = []
    t_build = t_cond = 0.0
    for k in range(12):
        train = {n: [m for i, m in enumerate(ms) if i != k] for n, ms in knees.items()}
        t0 = time.perf_counter()
        joint = sa.ShapeModel.build(train)
        t1 = time.perf_counter()
        given = joint.conditional({"femur": knees["femur"][k]}, noise_variance=1.0)
        t2 = time.perf_counter()
        t_build, t_cond = t_build + t1 - t0, t_cond + t2 - t1
        row = []
        for name in ("tibia", "patella"):
            truth = np.asarray(knees[name][k].vertices)
            pred = np.linalg.norm(given.component(name).mean - truth, axis=1).mean()
            prior = np.linalg.norm(joint.component(name).mean - truth, axis=1).mean()
            row += [pred, prior]
        rows.append(row)
    r = np.array(rows)
    print("mean vertex error over 12 folds (mm): predicted from the femur | the structure's mean")
    print(f"  tibia   {r[:, 0].mean():.2f} (max {r[:, 0].max():.2f}) | {r[:, 1].mean():.2f}")
    print(f"  patella {r[:, 2].mean():.2f} (max {r[:, 2].max():.2f}) | {r[:, 3].mean():.2f}")
    print(
        f"joint build {1000 * t_build / 12:.0f} ms, conditional on 7,313 points {1000 * t_cond / 12:.0f} ms (per fold)"
    )


if __name__ == "__main__":
    main()
