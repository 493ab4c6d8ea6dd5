"""Automatic initialization of a proximal femur from two calibrated X-rays (issue 11 §2):
accuracy of the geometric femur found with no initial guess, and what it buys the
reconstruction.

Part 1, primitives: synthetic femur scans (``synth.femur_scans``: each its own marching-cubes
tessellation) turned by a random rotation of up to 15° and shifted by up to 8 mm, in a
soft-tissue box (``synth.ct_phantom``, 1 mm voxels, 30 mm margin); AP + lateral DRRs at 256²
(1.2 mm pixels, source–detector 1000 mm, source–isocentre 700 mm, both views aimed at the
unmoved femur's centre) with Poisson noise (10⁴ photons). ``femur_primitives`` with the
default options; errors against the femur's own construction (head centre, head radius, neck
and shaft axes — seed 002 Table I reports head centre and axes).

Part 2, start: a femur of ``synth.femur_population`` (the model: the other 11) turned 40°
about a random axis and shifted 15 mm; the same imaging. ``reconstruct_from_xrays`` from the
default start (the mean where the central rays meet) and from
``initialize_from_primitives(model, femur_primitives(...))``: mean distance (mm) from the
result's vertices to the true surface, and whether it converged. 2 cores.

    python benchmarks/bench_femur_primitives.py [--quick]
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np
from _common import machine
from scipy.spatial.transform import Rotation

import shapeatlas as sa
from shapeatlas.synth import _turned_femur_scan


def _rotation(axis, degrees):
    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.deg2rad(degrees)).as_matrix()


def _angle(a, b):
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), -1.0, 1.0))))


def _images(mesh, centre):
    views = [
        sa.View.from_c_arm(1000.0, 700.0, 1.2, (256, 256), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]
    ct = sa.synth.ct_phantom(mesh, spacing=1.0, margin=30.0)
    imgs = [sa.synth.poisson_noise(sa.drr(ct, v), 1e4, seed=i) for i, v in enumerate(views)]
    return imgs, views


def primitives(seed):
    moved, centre, truth = _turned_femur_scan(seed)
    imgs, views = _images(moved, centre)
    t0 = time.perf_counter()
    g = sa.femur_primitives(imgs, views)
    dt = time.perf_counter() - t0
    return (
        float(np.linalg.norm(g.head_centre - truth["head"])),
        abs(g.head_radius - truth["head_radius"]),
        _angle(g.neck_axis, truth["neck"]),
        _angle(g.shaft_axis, truth["shaft"]),
        dt,
    )


def start(seed, degrees=40.0):
    pop = sa.synth.femur_population(12, seed=seed)
    model = sa.ShapeModel.build(pop.meshes[1:])
    m = pop.meshes[0]
    rng = np.random.default_rng(seed)
    rot = _rotation(rng.standard_normal(3), degrees)
    centre = m.vertices.mean(axis=0)
    shift = rng.standard_normal(3)
    shift *= 15.0 / np.linalg.norm(shift)
    patient = sa.Mesh((m.vertices - centre) @ rot.T + centre + shift, m.faces)
    imgs, views = _images(patient, centre)
    t0 = time.perf_counter()
    init = sa.initialize_from_primitives(model, sa.femur_primitives(imgs, views))
    dt = time.perf_counter() - t0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        default = sa.reconstruct_from_xrays(model, imgs, views)
        ours = sa.reconstruct_from_xrays(model, imgs, views, init)
    start_d = patient.closest_points(init.apply(model.mean.reshape(-1, 3))).distance.mean()
    return (
        float(start_d),
        float(patient.closest_points(default.vertices).distance.mean()),
        default.converged,
        float(patient.closest_points(ours.vertices).distance.mean()),
        ours.converged,
        dt,
    )


def main() -> None:
    quick = "--quick" in sys.argv
    print(machine())
    n1, n2 = (3, 2) if quick else (12, 12)
    rows = []
    print("part 1: femur_primitives on noisy DRRs (≤15°, ≤8 mm), default options")
    print(" seed  head(mm)  radius(mm)  neck(°)  shaft(°)  time(s)")
    for s in range(n1):
        r = primitives(s)
        rows.append(r)
        print(f" {s:4d}  {r[0]:8.2f}  {r[1]:10.2f}  {r[2]:7.2f}  {r[3]:8.2f}  {r[4]:7.1f}")
    a = np.array(rows)
    ok = (a[:, 0] < 1.0) & (a[:, 2] < 2.0) & (a[:, 3] < 2.0)
    print(
        f" median head {np.median(a[:, 0]):.2f} mm (max {a[:, 0].max():.2f}), neck "
        f"{np.median(a[:, 2]):.2f}° (max {a[:, 2].max():.2f}), shaft {np.median(a[:, 3]):.2f}° "
        f"(max {a[:, 3].max():.2f}); within (1 mm, 2°, 2°): {int(ok.sum())}/{len(a)}; "
        f"time {np.median(a[:, 4]):.1f} s"
    )
    print("part 2: reconstruct_from_xrays of a femur turned 40° and moved 15 mm")
    print(" seed  start(mm)  default(mm) conv  from primitives(mm) conv  init time(s)")
    rows = []
    for s in range(n2):
        r = start(s)
        rows.append(r)
        print(
            f" {s:4d}  {r[0]:9.2f}  {r[1]:11.2f} {str(r[2]):5s} {r[3]:19.2f} {str(r[4]):5s}"
            f"  {r[5]:11.1f}"
        )
    b = np.array([[r[0], r[1], r[3], r[5]] for r in rows])
    good_default = sum(1 for r in rows if r[2] and r[1] < 0.5)
    good_ours = sum(1 for r in rows if r[4] and r[3] < 0.5)
    print(
        f" recovered (converged, < 0.5 mm): default start {good_default}/{len(rows)}, from "
        f"primitives {good_ours}/{len(rows)}; median start {np.median(b[:, 0]):.2f} mm; "
        f"init time {np.median(b[:, 3]):.1f} s"
    )


if __name__ == "__main__":
    main()
