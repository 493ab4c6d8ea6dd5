"""Active appearance models (issue 14 §1) on radiographs of the 10 VerSe L1 vertebrae.

Data (``tests/aam_cases.py``): each vertebra as a CT-like phantom (cortical shell, cancellous
inside), lateral and AP DRRs of 256² pixels (1 mm at the detector, magnification 1.43), five
view rotations each; 31-32 points per image (the 10 landmarks and 30 surface points carried by
the registered template, projected). Accuracy: every leave-one-vertebra-out fold (45 training
images, 5 test images), the search starting from the mean placed 5 px off; the shape floor is
the best the fold's shape PCA can represent (the truth's own reconstruction). Speed: the
piecewise-affine warp of a 256² DRR onto the mean shape against scikit-image
(``PiecewiseAffineTransform`` + ``warp``, bilinear) in the same process, and the search.

Run: ``python benchmarks/bench_appearance.py`` (``SHAPEATLAS_DATA`` or ``../shared/data``).
"""

from __future__ import annotations

import os
import pathlib
import sys
import time

import numpy as np
import trimesh
from _common import best_of, machine

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))

from aam_cases import (  # noqa: E402
    correspondence_points,
    point_error,
    radiographs,
    start_points,
)

import shapeatlas as sa  # noqa: E402
from shapeatlas.appearance import AppearanceModel  # noqa: E402
from shapeatlas.procrustes import procrustes  # noqa: E402

SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def _data() -> tuple[list, list, list, np.ndarray]:
    root = pathlib.Path(os.environ.get("SHAPEATLAS_DATA", "../shared/data"))
    folder = root / "verse-l1-vertebrae"
    files = [folder / "raw" / f"sub-verse{s}_segment_20.ply" for s in SUBJECTS]
    t0 = time.perf_counter()
    atlas = sa.build_atlas(
        files,
        folder / "ref_20.ply",
        folder / "ref_20.json",
        [f.with_suffix(".json") for f in files],
        progress=False,
    )
    print(
        f"correspondence: template registered to the 10 vertebrae in {time.perf_counter() - t0:.1f} s"
    )
    ref = trimesh.load(folder / "ref_20.ply", process=False)
    _, ref_lms = sa.io.read_landmarks(folder / "ref_20.json")
    idx = correspondence_points(ref.vertices, atlas.landmark_vertices)
    meshes = []
    for f in files:
        m = trimesh.load(f, process=False)
        meshes.append(sa.Mesh(m.vertices, m.faces))
    lms = [np.asarray(sa.io.read_landmarks(f.with_suffix(".json"))[1]) for f in files]
    return meshes, [r[idx] for r in atlas.registered], lms, np.asarray(ref_lms)


def _floor(model: AppearanceModel, truth: np.ndarray) -> float:
    sm = model.shape_model
    t = procrustes(sm.mean, truth)
    return point_error(t(sm.reconstruct(t.inverse()(truth))), truth)


def _loo(images, points, subjects, method: str) -> None:
    rng = np.random.default_rng(0)
    start, end, floor, times, curves = [], [], [], [], []
    t_build = []
    for s in range(len(SUBJECTS)):
        train = np.flatnonzero(subjects != s)
        t0 = time.perf_counter()
        model = AppearanceModel.build(images[train], points[train])
        t_build.append(time.perf_counter() - t0)
        for i in np.flatnonzero(subjects == s):
            init = start_points(model, points[i], 5.0, rng)
            t0 = time.perf_counter()
            fit = model.fit(images[i], init, method=method)
            times.append(time.perf_counter() - t0)
            start.append(point_error(init, points[i]))
            end.append(point_error(fit.landmarks, points[i]))
            floor.append(_floor(model, points[i]))
            curves.append([point_error(x, points[i]) for x in fit.trajectory])
    start_a, end_a, floor_a = map(np.asarray, (start, end, floor))
    n = max(len(c) for c in curves)
    padded = np.array([c + [c[-1]] * (n - len(c)) for c in curves])
    curve = padded.mean(axis=0)
    print(
        f"  {method:11s}: start {start_a.mean():.2f} px -> {end_a.mean():.2f} px "
        f"(median {np.median(end_a):.2f}, max {end_a.max():.2f}); shape floor {floor_a.mean():.2f} "
        f"px; better than the start in {int((end_a < start_a).sum())}/{len(end_a)}; search "
        f"median {1000 * np.median(times):.1f} ms; build {np.median(t_build):.2f} s"
    )
    marks = [0, 1, 2, 4, 8, 16, 32, n - 1]
    print(
        "    convergence (mean point error by update): "
        + ", ".join(f"{k}: {curve[k]:.2f}" for k in sorted(set(m for m in marks if m < n)))
    )


def _leave_one_view_out(images, points) -> None:
    errs = []
    for i in range(0, len(images), 5):
        train = [j for j in range(len(images)) if j != i]
        model = AppearanceModel.build(images[train], points[train])
        init = start_points(model, points[i], 5.0, np.random.default_rng(i))
        errs.append(point_error(model.fit(images[i], init).landmarks, points[i]))
    e = np.asarray(errs)
    print(
        f"  leave-one-view-out (the vertebra's other 4 views in training), 10 images: mean "
        f"{e.mean():.2f} px, max {e.max():.2f} px (issue: < 1.5 px)"
    )


def _speed(images, points) -> None:
    from skimage.transform import PiecewiseAffineTransform, warp

    model = AppearanceModel.build(images[5:], points[5:])
    ref = model.reference(0)
    img = images[0]  # float32, as drr() returns it
    src = points[0]
    t_ours, g = best_of(lambda: ref.warp(img, src), repeat=50)

    def skimage_warp() -> np.ndarray:
        tf = PiecewiseAffineTransform()
        tf.estimate(ref.points, src)
        return warp(img, tf, output_shape=ref.shape, order=1, mode="edge", preserve_range=True)

    tf = PiecewiseAffineTransform()
    tf.estimate(ref.points, src)
    t_sk, out = best_of(skimage_warp, repeat=5)
    t_sk_warp, _ = best_of(
        lambda: warp(img, tf, output_shape=ref.shape, order=1, mode="edge", preserve_range=True),
        repeat=5,
    )
    mask = ref.mask
    diff = np.abs(ref.image(g)[mask] - out[mask]).max()
    print(
        f"warp of a 256² float32 DRR onto the mean shape ({ref.size} pixels): shapeatlas "
        f"{1000 * t_ours:.3f} ms; skimage estimate+warp {1000 * t_sk:.1f} ms "
        f"({t_sk / t_ours:.0f}x), skimage warp alone {1000 * t_sk_warp:.1f} ms "
        f"({t_sk_warp / t_ours:.0f}x); max difference {diff:.2e}"
    )
    init = start_points(model, points[0], 5.0, np.random.default_rng(0))
    t_fit, fit = best_of(lambda: model.fit(img, init), repeat=5)
    print(
        f"search on 256² (3 levels, {fit.iterations} updates): {1000 * t_fit:.1f} ms "
        "(issue: < 50 ms)"
    )


def main() -> None:
    print(machine())
    meshes, pts3d, lms, ref = _data()
    for view in ("lateral", "ap"):
        t0 = time.perf_counter()
        images, points, subjects = radiographs(meshes, pts3d, lms, ref, view)
        print(
            f"{view}: {len(images)} DRRs of 256², {points.shape[1]} points "
            f"({time.perf_counter() - t0:.1f} s to make)"
        )
        if view == "lateral":
            _speed(images, points)
        print(" leave-one-vertebra-out, 10 folds x 5 images:")
        for method in ("combined", "project-out"):
            _loo(images, points, subjects, method)
        _leave_one_view_out(images, points)


if __name__ == "__main__":
    main()
