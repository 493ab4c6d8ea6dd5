"""Shape + density atlas (issue 14 §2) of the 14 vertebrae T1-L2 of the chest CT in
``lidc-chest-ct-diffdrr`` (0.70 × 0.70 × 2.5 mm voxels, HU).

Per Bernstein degree 1-3: the density fit residual (RMS HU over the voxel centres inside each
vertebra's carried tetrahedral mesh; the voxels' own standard deviation is the residual of a
constant). Leave one vertebra out (all 14 folds, degree 2): the left-out vertebra's density
predicted from its shape (its registered surface carries the mesh) by the atlas's mean density
and by the model conditioned on the shape, against its CT; DRRs (lateral and AP) of the
predicted instance and of the vertebra's own fit against the DRR of the real vertebra (the CT
restricted to its label), NCC. Speed: an instance rendered as a volume at the CT's resolution
around one vertebra.

Run: ``python benchmarks/bench_density.py`` (``SHAPEATLAS_DATA`` or ``../shared/data``).
"""

from __future__ import annotations

import os
import pathlib
import sys
import time

import numpy as np
from _common import best_of, machine

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))

from density_cases import (  # noqa: E402
    VERTEBRAE,
    crop,
    label_ids,
    vertebra_meshes,
    vertebra_template,
)

import shapeatlas as sa  # noqa: E402
from shapeatlas.density import DensityAtlas  # noqa: E402


def _voxels(da: DensityAtlas, sub: sa.Volume, nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vox, _ = da.evaluate(sub, nodes, np.zeros(da.n_coefficients))
    return vox, np.asarray(sub.data, dtype=np.float64).reshape(-1)[vox]


def _paint(sub: sa.Volume, vox: np.ndarray, values: np.ndarray) -> sa.Volume:
    out = np.full(sub.shape, -1000.0, dtype=np.float32)
    out.reshape(-1)[vox] = values
    return sub.with_data(out)


def _rms(truth: np.ndarray):  # noqa: ANN202
    return lambda v: float(np.sqrt(np.mean((v - truth) ** 2)))


def main() -> None:
    print(machine())
    root = pathlib.Path(os.environ.get("SHAPEATLAS_DATA", "../shared/data"))
    folder = root / "lidc-chest-ct-diffdrr"
    ct = sa.Volume.from_nifti(folder / "cxr.nii.gz")
    mask = sa.Volume.from_nifti(folder / "mask.nii.gz")
    ids = label_ids(folder)
    t0 = time.perf_counter()
    meshes = vertebra_meshes(mask, ids)
    template = vertebra_template(root / "verse-l1-vertebrae")
    atlas = sa.build_atlas(meshes, template, progress=False)
    reg, faces = np.asarray(atlas.registered), np.asarray(atlas.faces)
    print(
        f"14 vertebra surfaces + template registered in {time.perf_counter() - t0:.1f} s "
        f"(mean surface distance {np.mean([r.mean_distance for r in atlas.report]):.2f} mm)"
    )

    print("density fit residual over each vertebra's voxels (RMS HU; all 14 in the model):")
    models = {}
    for degree in (1, 2, 3):
        t0 = time.perf_counter()
        da = DensityAtlas.build(reg, faces, ct, degree=degree)
        t_build = time.perf_counter() - t0
        models[degree] = da
        rms = np.array([f.rms for f in da.fits])
        print(
            f"  degree {degree}: {rms.mean():.1f} HU mean ({rms.min():.0f}-{rms.max():.0f}); "
            f"{da.n_coefficients} coefficients, {len(da.tetmesh.tets)} tetrahedra, "
            f"{da.model.n_modes} modes; build {t_build:.1f} s"
        )
    stds = []
    for i in range(len(reg)):
        sub = crop(ct, reg[i])
        _, truth = _voxels(models[1], sub, models[1].nodes_for(reg[i]))
        stds.append(truth.std())
    print(f"  constant per vertebra (the voxels' std): {np.mean(stds):.1f} HU mean")

    print("leave one vertebra out (degree 2, 14 folds):")
    rows = []
    for i, name in enumerate(VERTEBRAE):
        keep = [j for j in range(len(reg)) if j != i]
        da = DensityAtlas.build(reg[keep], faces, ct, degree=2)
        nodes = da.nodes_for(reg[i])
        sub = crop(ct, reg[i])
        msub = crop(mask, reg[i])
        vox, truth = _voxels(da, sub, nodes)
        _, mean_c = da.instance()
        _, v_mean = da.evaluate(sub, nodes, mean_c)
        _, v_pred = da.evaluate(sub, nodes, da.predict_density(nodes))
        own = da.fit_density(sub, nodes)
        _, v_own = da.evaluate(sub, nodes, own.coefficients)
        ncc = []
        for angle in (90.0, 0.0):
            view = sa.View.from_c_arm(1000.0, 700.0, 0.5, (200, 200), angle, 0.0, reg[i].mean(0))
            real = sa.drr(sub, view, labels=msub, label_ids=[ids[name]])
            ncc.append(
                [sa.ncc(sa.drr(_paint(sub, vox, v), view), real) for v in (v_mean, v_pred, v_own)]
            )
        rms = _rms(truth)
        rows.append([truth.std(), rms(v_mean), rms(v_pred), own.rms, *np.ravel(ncc)])
        print(
            f"  {name:14s} std {truth.std():5.0f}  mean density {rms(v_mean):5.0f}  "
            f"conditioned on shape {rms(v_pred):5.0f}  own fit {own.rms:4.0f} HU;  DRR NCC "
            f"lateral {ncc[0][0]:.3f}/{ncc[0][1]:.3f}/{ncc[0][2]:.3f}, AP "
            f"{ncc[1][0]:.3f}/{ncc[1][1]:.3f}/{ncc[1][2]:.3f}"
        )
    r = np.array(rows)
    print(
        f"  mean: std {r[:, 0].mean():.0f}, mean density {r[:, 1].mean():.0f}, conditioned "
        f"{r[:, 2].mean():.0f}, own fit {r[:, 3].mean():.0f} HU; NCC lateral "
        f"{r[:, 4].mean():.3f}/{r[:, 5].mean():.3f}/{r[:, 6].mean():.3f}, AP "
        f"{r[:, 7].mean():.3f}/{r[:, 8].mean():.3f}/{r[:, 9].mean():.3f} "
        "(mean density / conditioned / own fit)"
    )

    da = models[2]
    like = crop(ct, reg[6])
    t, vol = best_of(lambda: da.instance_volume(like=like, transform=da.poses[6]), repeat=5)
    print(
        f"instance -> volume at the CT's resolution around T7 ({like.shape}, "
        f"{int((vol.data > -1000).sum())} voxels inside): {1000 * t:.0f} ms (issue: < 500 ms)"
    )


if __name__ == "__main__":
    main()
