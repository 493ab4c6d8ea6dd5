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
"""

from . import synth
from ._core import __version__
from .model import ShapeModel
from .procrustes import GpaResult, SimilarityTransform, generalized_procrustes, procrustes
from .rbf import KERNELS, RbfWarp, ThinPlateSpline, farthest_point_sampling

__all__ = [
    "__version__",
    "ShapeModel",
    "SimilarityTransform",
    "GpaResult",
    "procrustes",
    "generalized_procrustes",
    "RbfWarp",
    "ThinPlateSpline",
    "KERNELS",
    "farthest_point_sampling",
    "synth",
]
