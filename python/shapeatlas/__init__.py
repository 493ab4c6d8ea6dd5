"""shapeatlas: statistical shape atlases and deformable registration of anatomy.

The numeric work runs in Rust (``shapeatlas._core``); this package holds the workflows.

Main entry points
-----------------
ShapeModel
    PCA statistical shape model of a population in correspondence.
procrustes, generalized_procrustes, SimilarityTransform
    Similarity fits and generalized Procrustes analysis.
RbfWarp, ThinPlateSpline
    Radial-basis-function warps (scipy's kernels, Wendland with a sparse solver).
synth
    Reproducible synthetic populations (a parametric proximal femur).
Mesh, Volume
    Triangle meshes with a BVH; image volumes in world space.
voxelize, signed_distance_volume, sample_inside, sample_profiles, mesh_from_volume
    Mesh ↔ volume.
icp, nonrigid_icp
    Rigid/similarity ICP and non-rigid template fitting.
fit, complete, fit_to_volume, ShapeModel.posterior
    A shape model fitted to a patient's surface, points or part of a bone, with its
    uncertainty.
View, silhouette, project_mask, drr, mesh_drr
    Calibrated X-ray views, projected silhouettes, DRRs of volumes and of meshes (and image
    similarity measures).
extract_contour, triangulate, initialize_from_landmarks, reconstruct_from_xrays
    A bone reconstructed from calibrated X-ray images with its shape model.
femur_primitives, initialize_from_primitives, mean_shape_primitives
    Automatic initialization: a geometric femur (head sphere, neck cone, shaft cylinder)
    fitted to calibrated X-rays with no initial guess, and a femur model aligned to it.
register_volume
    A CT's rigid pose from calibrated X-ray images (its DRRs; CMA-ES, multi-resolution).
DepthCamera, body
    Pinhole depth cameras, Kinect-like scans, a skinned SMPL skeleton, template bodies fitted
    to scans, and laser spots located on them.
AppearanceModel, appearance
    Active appearance models of 2D images (piecewise-affine warps in Rust, shape / texture /
    combined PCA, multi-resolution search).
DensityAtlas, density
    Shape + density atlases: tetrahedral meshes with Bernstein polynomial densities fitted to
    CT, a joint PCA, instances rendered as volumes.
Distortion, DistortionModel
    C-arm image distortion: Bernstein fields from bead phantoms, and their model over poses.
"""

import numpy as _np

from . import appearance, body, density, distortion, io, synth, validation
from ._core import NumericalError, ShapeatlasError, __version__

# A singular system is also numpy's LinAlgError (what scipy raises, so `except LinAlgError`
# written for scipy.interpolate.RBFInterpolator or numpy.linalg catches it); the class is made
# in the Rust module, which cannot name a Python base, so the base is added here.
if not issubclass(NumericalError, _np.linalg.LinAlgError):
    NumericalError.__bases__ = (ShapeatlasError, _np.linalg.LinAlgError)
from .appearance import AppearanceModel
from .atlas import Atlas, RegistrationReport, build_atlas, register_template
from .body import DepthCamera
from .density import DensityAtlas
from .distortion import Distortion, DistortionModel
from .fit_volume import fit_to_volume
from .fitting import FitResult, complete, fit
from .intensity import VolumeRegistration, register_volume
from .mesh import Mesh, as_mesh
from .model import ShapeModel
from .primitives import (
    FemurPrimitives,
    femur_primitives,
    initialize_from_primitives,
    mean_shape_primitives,
)
from .procrustes import GpaResult, SimilarityTransform, generalized_procrustes, procrustes
from .rbf import KERNELS, RbfWarp, ThinPlateSpline
from .reconstruct import (
    ExtractedContour,
    XrayReconstruction,
    extract_contour,
    initialize_from_landmarks,
    reconstruct_from_xrays,
    triangulate,
)
from .registration import IcpResult, NonrigidResult, icp, nonrigid_icp
from .spatial import farthest_point_sampling
from .volume import (
    Volume,
    mesh_from_volume,
    sample_inside,
    sample_profiles,
    signed_distance_volume,
    voxelize,
)
from .xray import (
    Contour,
    Silhouette,
    View,
    drr,
    gradient_correlation,
    mesh_drr,
    mutual_information,
    ncc,
    project_mask,
    silhouette,
)

__all__ = [
    "__version__",
    "AppearanceModel",
    "appearance",
    "DensityAtlas",
    "density",
    "DepthCamera",
    "Distortion",
    "DistortionModel",
    "body",
    "distortion",
    "ShapeatlasError",
    "NumericalError",
    "ShapeModel",
    "SimilarityTransform",
    "GpaResult",
    "procrustes",
    "generalized_procrustes",
    "RbfWarp",
    "ThinPlateSpline",
    "KERNELS",
    "farthest_point_sampling",
    "ExtractedContour",
    "XrayReconstruction",
    "extract_contour",
    "triangulate",
    "initialize_from_landmarks",
    "reconstruct_from_xrays",
    "FemurPrimitives",
    "femur_primitives",
    "initialize_from_primitives",
    "mean_shape_primitives",
    "synth",
    "io",
    "validation",
    "Atlas",
    "RegistrationReport",
    "build_atlas",
    "register_template",
    "Mesh",
    "as_mesh",
    "Volume",
    "voxelize",
    "signed_distance_volume",
    "sample_inside",
    "sample_profiles",
    "mesh_from_volume",
    "fit",
    "fit_to_volume",
    "complete",
    "FitResult",
    "VolumeRegistration",
    "register_volume",
    "icp",
    "nonrigid_icp",
    "IcpResult",
    "NonrigidResult",
    "View",
    "Contour",
    "Silhouette",
    "silhouette",
    "project_mask",
    "drr",
    "mesh_drr",
    "ncc",
    "gradient_correlation",
    "mutual_information",
]
