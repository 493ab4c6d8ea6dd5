"""Starts and scores of a shape model fitted to the chest CT's vertebrae (``fit_to_volume``):
the VerSe L1 atlas (LPS) placed on a label's surface (RAS), a start turned 10° and moved 10 mm
from it, and Dice / mean surface distance against the label."""

from __future__ import annotations

from typing import Any

import numpy as np
from density_cases import crop

import shapeatlas as sa
from shapeatlas.procrustes import SimilarityTransform, rotation_from_vector

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def true_pose(atlas: Any, mesh: Any) -> SimilarityTransform:
    """The atlas mean's best similarity onto the label's surface (ICP from the LPS → RAS turn)."""
    c = mesh.vertices.mean(axis=0) - LPS_TO_RAS @ atlas.mean.mean(axis=0)
    init = SimilarityTransform(LPS_TO_RAS, 1.0, c)
    return sa.icp(atlas.mean, mesh, init=init, scaling=True, max_iterations=100).transform


def start_pose(atlas: Any, pose: SimilarityTransform, rng: Any) -> SimilarityTransform:
    """``pose`` turned 10° about a random axis through the shape's centre and moved 10 mm."""
    axis = rng.normal(size=3)
    turn = rotation_from_vector(np.deg2rad(10.0) * axis / np.linalg.norm(axis))
    shift = rng.normal(size=3)
    shift *= 10.0 / np.linalg.norm(shift)
    c = pose(atlas.mean.mean(axis=0)[None])[0]
    return SimilarityTransform(
        turn @ pose.rotation, pose.scale, turn @ (pose.translation - c) + c + shift
    )


def scores(vertices: Any, faces: Any, mesh: Any, mask: Any, label: int) -> tuple[float, float]:
    """``(mean symmetric surface distance to the label's surface, Dice against the label)``."""
    fitted = sa.Mesh(vertices, faces)
    d1 = mesh.closest_points(vertices).distance.mean()
    d2 = fitted.closest_points(mesh.vertices).distance.mean()
    sub = crop(mask, mesh.vertices, 8.0)
    a = np.asarray(sa.voxelize(fitted, sub).data, dtype=bool)
    b = np.asarray(sub.data) == label
    return 0.5 * (d1 + d2), 2.0 * (a & b).sum() / (a.sum() + b.sum())
