"""Reconstructing the VerSe L1 vertebrae from calibrated X-rays: accuracy over every
leave-one-out fold, and time.

For each of the 10 vertebrae: the atlas of the other 9 (``build_atlas``); the left-out raw
mesh voxelized into a CT phantom (``synth.ct_phantom``: 1.2 mm cortical shell at 1200 HU,
cancellous bone 250 HU, soft tissue 40 HU, 0.75 mm voxels); DRRs at 256² (0.5 mm detector
pixels, source–detector 1000 mm, source–isocentre 700 mm) with Poisson noise (10⁴ photons);
``reconstruct_from_xrays`` with the default options from 3 starts 10 mm / 10° away from the
model's best pose (its fit to the true surface):
- AP + lateral (90° apart);
- a harder pair 30° apart;
- AP alone (rigid pose; depth and the shape along the beam come from the prior);
- with ``--chest``: AP + lateral of the vertebra placed inside the real LIDC chest CT
  (``synth.ct_phantom(..., into=chest)``, 60 mm right of and 30 mm off the CT's centre, over
  the ribs, heart and lung, the real spine in the lateral view): real anatomy as clutter;
- with ``--only NAME``: that setup alone (and its intensity twin);
- with ``--intensity``: each of these also with ``method="intensity"`` (the pose refined by
  the DRR of the voxelized instance, the contours fitted again) from the same starts.
Errors: mean symmetric surface distance (mm) to the true raw mesh, by our BVH. Next to it:
the model's own limit on the fold (its fit to the whole true surface). 2 cores.

    python benchmarks/bench_reconstruct.py [--quick] [--chest] [--intensity] [--only AP+lateral]
"""

from __future__ import annotations

import os
import sys
import time
import warnings

import numpy as np
from _common import machine
from scipy.spatial.transform import Rotation

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]
STARTS = 3


def surface_distance(vertices, faces, target: sa.Mesh) -> float:
    a = target.closest_points(vertices).distance.mean()
    b = sa.Mesh(vertices, faces).closest_points(target.vertices).distance.mean()
    return 0.5 * (a + b)


def perturb(t: sa.SimilarityTransform, centre, seed: int, mm=10.0, deg=10.0):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    r = Rotation.from_rotvec(np.deg2rad(deg) * axis / np.linalg.norm(axis)).as_matrix()
    d = rng.normal(size=3)
    d *= mm / np.linalg.norm(d)
    return sa.SimilarityTransform(
        r @ t.rotation, t.scale, r @ (t.translation - centre) + centre + d
    )


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    print(machine())
    folder = os.path.join(DATA, "verse-l1-vertebrae")
    meshes = [os.path.join(folder, "raw", f"sub-verse{s}_segment_20.ply") for s in SUBJECTS]
    lms = [m[:-4] + ".json" for m in meshes]
    folds = range(len(SUBJECTS)) if "--quick" not in sys.argv else range(1)
    chest = None
    if "--chest" in sys.argv:
        chest = sa.Volume.from_nifti(os.path.join(DATA, "lidc-chest-ct-diffdrr", "cxr.nii.gz"))
        setups = {"AP+lateral in the chest CT": ((0.0, 90.0), {})}
    else:
        setups = {
            "AP+lateral": ((0.0, 90.0), {}),
            "30 deg pair": ((0.0, 30.0), {}),
            "AP only": ((0.0,), {}),
        }
    if "--intensity" in sys.argv:
        setups = {
            **setups,
            **{f"{k}, intensity": (a, {"method": "intensity"}) for k, (a, _) in setups.items()},
        }
    if "--only" in sys.argv:  # e.g. --only AP+lateral: the setups of that name (and intensity twin)
        only = sys.argv[sys.argv.index("--only") + 1]
        setups = {k: v for k, v in setups.items() if k.split(",")[0] == only}
    rows: dict[str, list[float]] = {k: [] for k in setups}
    times: dict[str, list[float]] = {k: [] for k in setups}
    limits = []
    for i in folds:
        keep = [j for j in range(len(SUBJECTS)) if j != i]
        atlas = sa.build_atlas(
            [meshes[j] for j in keep],
            os.path.join(folder, "ref_20.ply"),
            os.path.join(folder, "ref_20.json"),
            [lms[j] for j in keep],
            progress=False,
        )
        raw = sa.io.read_mesh(meshes[i])
        v = np.asarray(raw.vertices)
        if chest is not None:
            c = chest.index_to_world([np.array(chest.shape) / 2 - 0.5])[0]
            v = v - v.mean(axis=0) + c + [60.0, 30.0, 0.0]
        target = sa.Mesh(v, raw.faces)
        best = sa.fit(atlas, target)
        limit = surface_distance(best.model_vertices, atlas.faces, target)
        limits.append(limit)
        if chest is not None:
            ct = sa.synth.ct_phantom(target, into=chest)
        else:
            ct = sa.synth.ct_phantom(target, spacing=0.75)
        iso = target.vertices.mean(axis=0)
        centre = best.transform.apply(atlas.mean.reshape(-1, 3)).mean(axis=0)
        line = f"fold {SUBJECTS[i]}: model limit {limit:.2f} mm"
        for name, (angles, options) in setups.items():
            views = [
                sa.View.from_c_arm(1000.0, 700.0, 0.5, (256, 256), primary_angle=a, isocenter=iso)
                for a in angles
            ]
            images = [
                sa.synth.poisson_noise(sa.drr(ct, v), 1e4, seed=k) for k, v in enumerate(views)
            ]
            errs = []
            for s in range(STARTS):
                init = perturb(best.transform, centre, 100 * i + s)
                t = time.perf_counter()
                res = sa.reconstruct_from_xrays(
                    atlas,
                    images,
                    views,
                    init,
                    pose="rigid" if len(views) == 1 else "similarity",
                    **options,
                )
                times[name].append(time.perf_counter() - t)
                errs.append(surface_distance(res.vertices, atlas.faces, target))
            rows[name].extend(errs)
            line += f"; {name} {np.round(errs, 2).tolist()}"
        print(line, flush=True)
    print(f"model limit (fit to the whole true surface): mean {np.mean(limits):.3f} mm")
    for name in setups:
        e = np.array(rows[name])
        print(
            f"{name}: mean {e.mean():.3f} mm, median {np.median(e):.3f}, worst {e.max():.3f}, "
            f"{100 * np.mean(e < 1.5):.0f}% under 1.5 mm ({len(e)} starts); "
            f"{np.mean(times[name]):.2f} s per reconstruction"
        )


if __name__ == "__main__":
    main()
