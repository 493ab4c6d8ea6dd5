"""Radiographs of the VerSe L1 vertebrae with known 2D landmarks, for the appearance-model
tests and benchmark (issue: active appearance models).

Each vertebra is turned into a CT-like volume (``synth.ct_phantom``: cortical shell, cancellous
inside, air around), rendered as DRRs by a C-arm with a 10-inch (256 mm) detector of 256²
pixels, lateral or AP, at five small view rotations and a random table offset, and the 3D
points (its 10 landmarks plus 30 well-spread surface points, in correspondence through the
registered template) projected into each image; points that fall within 4 px of another in
the population's mean projection are dropped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import shapeatlas as sa
from shapeatlas.procrustes import procrustes

ROTATIONS = [(0.0, 0.0), (4.0, 0.0), (-4.0, 0.0), (0.0, 4.0), (0.0, -4.0)]
PIXEL = 1.0  # mm at the detector; 256 px = 256 mm


def correspondence_points(template_vertices: Any, landmark_vertices: Any, n_extra: int = 30) -> Any:
    """Vertex indices of the template: its landmarks and ``n_extra`` spread-out vertices."""
    extra = sa.farthest_point_sampling(template_vertices, n_extra)
    return np.concatenate([np.asarray(landmark_vertices, dtype=np.int64), extra])


def radiographs(
    meshes: list[Any],
    points: list[Any],
    landmarks: list[Any],
    reference_landmarks: Any,
    view: str = "lateral",
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(images (N·5, 256, 256) float32, points2d (N·5, L', 2), subject (N·5,))``.

    ``meshes[i]`` (a Mesh), ``points[i] (L, 3)`` and ``landmarks[i] (10, 3)`` in subject
    ``i``'s own coordinates; each subject is first moved rigidly onto
    ``reference_landmarks`` so that "lateral" and "AP" mean the same for all.
    """
    rng = np.random.default_rng(seed)
    primary = {"lateral": 90.0, "ap": 0.0}[view]
    images, pts2d, subject = [], [], []
    for i, (mesh, pts, lms) in enumerate(zip(meshes, points, landmarks, strict=True)):
        t = procrustes(lms, reference_landmarks, scaling=False)
        m = sa.Mesh(t(mesh.vertices), mesh.faces)
        p = t(pts)
        ct = sa.synth.ct_phantom(m, spacing=0.6, margin=2.0, tissue_hu=-1000.0)
        centre = t(lms).mean(axis=0)
        for a, b in ROTATIONS:
            iso = centre + rng.uniform(-6.0, 6.0, 3)
            v = sa.View.from_c_arm(1000.0, 700.0, PIXEL, (256, 256), primary + a, b, iso)
            img = sa.drr(ct, v)
            img = img + rng.normal(0.0, 0.02 * float(img.max()), img.shape).astype(np.float32)
            images.append(img)
            pts2d.append(v.project(p))
            subject.append(i)
    pts2d_a = np.stack(pts2d)
    mean = pts2d_a.mean(axis=0)
    keep: list[int] = []
    for j in range(mean.shape[0]):
        if all(np.linalg.norm(mean[j] - mean[k]) >= 4.0 for k in keep):
            keep.append(j)
    return np.stack(images), pts2d_a[:, keep], np.asarray(subject)


def start_points(model: Any, truth: Any, offset: float, rng: Any) -> Any:
    """The model's mean shape placed on ``truth`` (its best similarity) and moved ``offset``
    pixels in a random direction: the search's starting landmarks."""
    mean = model.shape_model.mean
    t = procrustes(mean, truth)
    ang = rng.uniform(0.0, 2.0 * np.pi)
    return t(mean) + offset * np.array([np.cos(ang), np.sin(ang)])


def point_error(a: Any, b: Any) -> float:
    """Mean Euclidean distance between corresponding points (px)."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1).mean())
