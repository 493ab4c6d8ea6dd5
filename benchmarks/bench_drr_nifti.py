"""DRR of the chest CT loaded the way a user loads it: `Volume.from_nifti` (nibabel's array,
Fortran-ordered; float64 for this file, float32 where the header says so), default arguments
(Siddon, HU attenuation).

The volume is read in place by the Rust core: no conversion per call. This script times the
DRR at 256² and 512² for the volume as nibabel gives it and for a C-ordered float64 copy, and
the per-call conversion that the earlier binding paid (``np.ascontiguousarray(data,
dtype=float64)`` on every `drr` call, +540 MB): the difference is what a user saw.
DiffDRR's time on the same CT is in `bench_drr.py` (needs torch).
"""

from __future__ import annotations

import os

import numpy as np
from _common import best_of, machine

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)


def main() -> None:
    print(machine())
    ct = sa.Volume.from_nifti(os.path.join(DATA, "lidc-chest-ct-diffdrr", "cxr.nii.gz"))
    d = ct.data
    print(
        f"CT {ct.shape}, dtype {d.dtype}, C-contiguous {d.flags.c_contiguous}, "
        f"F-contiguous {d.flags.f_contiguous}"
    )
    c64 = ct.with_data(np.ascontiguousarray(d, dtype=np.float64))
    centre = ct.index_to_world((np.array(ct.shape, dtype=float)[None] - 1) / 2)[0]
    t_conv, _ = best_of(lambda: np.ascontiguousarray(d, dtype=np.float64), 3)
    for px in (256, 512):
        view = sa.View.from_c_arm(1020, 850, 2.0 * 512 / px, (px, px), isocenter=centre)
        t_nib, img_nib = best_of(lambda view=view: sa.drr(ct, view), 3)
        t_c64, img_c64 = best_of(lambda view=view: sa.drr(c64, view), 3)
        same = np.abs(img_nib - img_c64).max() / np.abs(img_c64).max()
        print(
            f"DRR {px}x{px}: nibabel volume (F, {d.dtype}) {t_nib * 1e3:.1f} ms | C float64 copy "
            f"{t_c64 * 1e3:.1f} ms | earlier per-call conversion alone {t_conv * 1e3:.1f} ms "
            f"(at least that much slower before) | max rel. difference {same:.1e}"
        )


if __name__ == "__main__":
    main()
