"""Bodies from depth scans (seed 001, issue 12): a depth camera and its Kinect-like noise
model, a skeleton with linear blend skinning, template fitting to scans, and position
specification (a laser spot located on the fitted body).

- :mod:`.depth_camera`: :class:`DepthCamera` (render, points, triangulated surface, noisy
  scans), :func:`merge_scans`, :func:`scan_mesh`;
- :mod:`.skeleton`: :class:`Skeleton` (the SMPL definition, skinning weights, posing, the
  per-bone transforms of the skeleton-driven initialization), :func:`smpl_landmarks`;
- :mod:`.fit`: :func:`fit` (skeleton initialization → non-rigid ICP → Loop subdivision);
- :mod:`.locate`: :func:`detect_spots`, :func:`locate`.
"""

from .depth_camera import DepthCamera, merge_scans, scan_mesh
from .fit import BodyFit, Stage, fit
from .locate import Location, Spot, detect_spots, locate, references
from .skeleton import (
    SMPL_N_VERTICES,
    SMPL_SIZES,
    PosedBody,
    Skeleton,
    example_pose,
    rotation,
    smpl_landmarks,
)

__all__ = [
    "SMPL_N_VERTICES",
    "SMPL_SIZES",
    "BodyFit",
    "DepthCamera",
    "Location",
    "PosedBody",
    "Skeleton",
    "Spot",
    "Stage",
    "detect_spots",
    "example_pose",
    "fit",
    "locate",
    "merge_scans",
    "references",
    "rotation",
    "scan_mesh",
    "smpl_landmarks",
]
