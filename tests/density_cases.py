"""The thoracic and lumbar vertebrae T1-L2 of the chest CT in ``lidc-chest-ct-diffdrr``, for the
shape + density atlas tests and benchmark (issue: appearance and intensity, §2).

Each vertebra's surface is the marching-cubes isosurface of its TotalSegmentator label; the
template registered to all 14 is the VerSe L1 reference (``verse-l1-vertebrae/ref_20``) turned
from LPS to the CT's RAS axes (x and y negated: a rotation by 180° about z) and re-meshed from
its signed distance at 2 mm (3,000 vertices, so that 14 registrations take ~20 s on 2 cores).
"""

from __future__ import annotations

import csv
import pathlib
from typing import Any

import numpy as np

import shapeatlas as sa

VERTEBRAE = [f"vertebrae_T{k}" for k in range(1, 13)] + ["vertebrae_L1", "vertebrae_L2"]


def label_ids(folder: pathlib.Path) -> dict[str, int]:
    with open(folder / "structures.csv") as f:
        return {r["structure"]: int(r["id"]) for r in csv.DictReader(f)}


def crop(volume: sa.Volume, points: Any, margin: float = 5.0) -> sa.Volume:
    """The part of ``volume`` around ``points (n, 3)`` (world), ``margin`` mm wider."""
    idx = volume.world_to_index(np.asarray(points))
    pad = margin / np.asarray(volume.spacing)
    lo = np.maximum(np.floor(idx.min(axis=0) - pad).astype(int), 0)
    hi = np.minimum(np.ceil(idx.max(axis=0) + pad).astype(int) + 1, volume.shape)
    data = np.ascontiguousarray(volume.data[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]])
    origin = volume.index_to_world(lo[None].astype(np.float64))[0]
    return sa.Volume(data, volume.spacing, origin, volume.direction)


def vertebra_meshes(mask: sa.Volume, ids: dict[str, int]) -> list[sa.Mesh]:
    """The 14 surfaces T1-L2 from the label map (each from its own bounding box)."""
    from scipy import ndimage

    labels = np.asarray(mask.data).astype(np.int32)
    boxes = ndimage.find_objects(labels)
    out = []
    for name in VERTEBRAE:
        i = ids[name]
        sl = boxes[i - 1]
        lo = np.array([max(s.start - 2, 0) for s in sl])
        hi = np.array([min(s.stop + 2, n) for s, n in zip(sl, labels.shape, strict=True)])
        sub = (labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] == i).astype(np.float32)
        origin = mask.index_to_world(lo[None].astype(np.float64))[0]
        out.append(sa.mesh_from_volume(sa.Volume(sub, mask.spacing, origin, mask.direction), 0.5))
    return out


def vertebra_template(verse_folder: pathlib.Path) -> sa.Mesh:
    import trimesh

    ref = trimesh.load(verse_folder / "ref_20.ply", process=False)
    v = ref.vertices * np.array([-1.0, -1.0, 1.0])
    lo = v.min(axis=0) - 4.0
    shape = tuple(int(n) for n in np.ceil((np.ptp(v, axis=0) + 8.0) / 2.0))
    sd = sa.signed_distance_volume(sa.Mesh(v, ref.faces), shape=shape, spacing=2.0, origin=lo)
    return sa.mesh_from_volume(sd, 0.0, inside="below")
