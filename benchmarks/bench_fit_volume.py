"""A shape model fitted to a CT image (issue 10 §5): the VerSe L1 atlas (all 10 vertebrae)
fitted to the T12 and L2 vertebrae of the chest CT in ``lidc-chest-ct-diffdrr`` (0.70 × 0.70 ×
2.5 mm voxels) from 10 starts each, 10 mm and 10° off (random axis and direction, seeded);
Dice of the voxelized fit against the TotalSegmentator label and the mean symmetric surface
distance to the label's surface; with one start at the coarsest level and with 7 (default).

Run: ``python benchmarks/bench_fit_volume.py`` (``SHAPEATLAS_DATA`` or ``../shared/data``).
"""

from __future__ import annotations

import os
import pathlib
import sys
import time

import numpy as np
from _common import machine

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "tests"))

from ct_fit_cases import scores, start_pose, true_pose  # noqa: E402
from density_cases import label_ids, vertebra_meshes  # noqa: E402

import shapeatlas as sa  # noqa: E402

SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def main() -> None:
    print(machine())
    root = pathlib.Path(os.environ.get("SHAPEATLAS_DATA", "../shared/data"))
    verse = root / "verse-l1-vertebrae"
    files = [verse / "raw" / f"sub-verse{s}_segment_20.ply" for s in SUBJECTS]
    atlas = sa.build_atlas(
        files,
        verse / "ref_20.ply",
        verse / "ref_20.json",
        [f.with_suffix(".json") for f in files],
        progress=False,
    )
    folder = root / "lidc-chest-ct-diffdrr"
    ct = sa.Volume.from_nifti(folder / "cxr.nii.gz")
    mask = sa.Volume.from_nifti(folder / "mask.nii.gz")
    ids = label_ids(folder)
    meshes = vertebra_meshes(mask, ids)
    for starts in (0.0, 6.0):
        print(
            f"starts={starts:g} ({'1' if starts == 0 else '7'} placements at the coarsest level):"
        )
        for name, mesh in (("T12", meshes[11]), ("L2", meshes[13])):
            label = ids[f"vertebrae_{name}"]
            pose = true_pose(atlas, mesh)
            msd_t, dice_t = scores(pose(atlas.mean), atlas.faces, mesh, mask, label)
            rng = np.random.default_rng(0)
            rows = []
            for _ in range(10):
                init = start_pose(atlas, pose, rng)
                t0 = time.perf_counter()
                res = sa.fit_to_volume(atlas, ct, init, starts=starts)
                sec = time.perf_counter() - t0
                rows.append(
                    [
                        *scores(init(atlas.mean), atlas.faces, mesh, mask, label),
                        *scores(res.model_vertices, res.faces, mesh, mask, label),
                        *scores(res.vertices, res.faces, mesh, mask, label),
                        sec,
                    ]
                )
            r = np.array(rows)
            ok = int(((r[:, 4] < 1.5) & (r[:, 5] >= 0.85)).sum())
            print(
                f"  {name}: mean shape at its best pose msd {msd_t:.2f} mm, Dice {dice_t:.3f}; "
                f"start msd {r[:, 0].mean():.2f} / Dice {r[:, 1].mean():.3f}; model fit msd "
                f"{r[:, 2].mean():.2f} / {r[:, 3].mean():.3f}; with the local deformation msd "
                f"{r[:, 4].mean():.2f} mm (max {r[:, 4].max():.2f}) / Dice {r[:, 5].mean():.3f} "
                f"(min {r[:, 5].min():.3f}); {ok}/10 meet msd < 1.5 mm and Dice >= 0.85; "
                f"{r[:, 6].mean():.1f} s each (max {r[:, 6].max():.1f})"
            )


if __name__ == "__main__":
    main()
