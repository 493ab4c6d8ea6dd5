# Type stubs of the Rust extension module `shapeatlas._core` (rust/shapeatlas-py).
# tests/test_stubs.py runs mypy.stubtest: every name and signature must match the compiled
# module (and `__all__` list what it exports).

from typing import Any, final

import numpy as np
from numpy.typing import NDArray

__version__: str
__all__ = [
    "bernstein_basis",
    "bernstein_multi_indices",
    "rasterize_tetrahedra",
    "PiecewiseAffineCore",
    "GramAccumulator",
    "GridCore",
    "MeshCore",
    "NumericalError",
    "PcaModel",
    "RbfCore",
    "ShapeatlasError",
    "SimilarityCore",
    "StreamedModes",
    "ViewCore",
    "__version__",
    "drr",
    "extract_contour",
    "farthest_point_sampling",
    "estimate_normals",
    "fit",
    "surface_distances",
    "gpa",
    "gradient_correlation",
    "icp",
    "kernels",
    "limb_agreement",
    "mutual_information",
    "ncc",
    "nonrigid_default_schedule",
    "nonrigid_icp",
    "procrustes_fit",
    "project_mask",
    "mesh_drr",
    "reconstruct_from_contours",
    "render_depth",
    "depth_mesh",
    "skinning_weights",
    "blend_skinning",
    "silhouette",
    "triangulate",
    "tube_limbs",
    "inside_tubes",
]

class ShapeatlasError(ValueError): ...
class NumericalError(ShapeatlasError, np.linalg.LinAlgError): ...

@final
class GramAccumulator:
    def __new__(cls, n_shapes: int, n_coords: int) -> GramAccumulator: ...
    @staticmethod
    def from_gram(
        gram: NDArray[np.float64], mean: NDArray[np.float64], total_ss: float, max_abs: float
    ) -> GramAccumulator: ...
    def add_columns(self, block: NDArray[np.float64]) -> None: ...
    @property
    def columns_done(self) -> int: ...
    def finish(
        self, *, n_modes: int | None = None, variance_kept: float | None = None
    ) -> StreamedModes: ...

@final
class StreamedModes:
    def add_columns(self, block: NDArray[np.float64]) -> None: ...
    @property
    def n_modes(self) -> int: ...
    def finish(self) -> PcaModel: ...

@final
class PcaModel:
    @staticmethod
    def fit(
        data: NDArray[np.float64],
        *,
        n_modes: int | None = None,
        variance_kept: float | None = None,
        method: str = "auto",
    ) -> PcaModel: ...
    @staticmethod
    def from_parts(
        mean: NDArray[np.float64],
        basis: NDArray[np.float64],
        variance: NDArray[np.float64],
        *,
        total_variance: float | None = None,
        noise_variance: float = 0.0,
        scores: NDArray[np.float64] | None = None,
    ) -> PcaModel: ...
    @property
    def mean(self) -> NDArray[np.float64]: ...
    @property
    def basis(self) -> NDArray[np.float64]: ...
    @property
    def variance(self) -> NDArray[np.float64]: ...
    @property
    def scores(self) -> NDArray[np.float64]: ...
    @property
    def total_variance(self) -> float: ...
    @property
    def noise_variance(self) -> float: ...
    @property
    def method(self) -> str: ...
    @property
    def n_modes(self) -> int: ...
    @property
    def dim(self) -> int: ...
    def project(self, shapes: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def instance(self, beta: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def sample(self, n: int, seed: int) -> NDArray[np.float64]: ...
    def truncate(self, k: int) -> PcaModel: ...
    def posterior(
        self,
        indices: NDArray[np.uint64],
        points: NDArray[np.float64],
        dim: int,
        noise_variance: float,
    ) -> PcaModel: ...
    def point_std(self, dim: int) -> NDArray[np.float64]: ...
    def point_covariance(self, index: int, dim: int) -> NDArray[np.float64]: ...

@final
class SimilarityCore:
    def __new__(
        cls, rotation: NDArray[np.float64], scale: float, translation: NDArray[np.float64]
    ) -> SimilarityCore: ...
    @staticmethod
    def from_matrix(matrix: NDArray[np.float64]) -> SimilarityCore: ...
    @property
    def rotation(self) -> NDArray[np.float64]: ...
    @property
    def scale(self) -> float: ...
    @property
    def translation(self) -> NDArray[np.float64]: ...
    @property
    def matrix(self) -> NDArray[np.float64]: ...
    def apply(self, points: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def inverse(self) -> SimilarityCore: ...
    def compose(self, other: SimilarityCore) -> SimilarityCore: ...

def procrustes_fit(
    source: NDArray[np.float64],
    target: NDArray[np.float64],
    weights: NDArray[np.float64] | None = None,
    scaling: bool = True,
    reflection: bool = False,
) -> tuple[NDArray[np.float64], float, NDArray[np.float64], float]: ...
def gpa(
    shapes: NDArray[np.float64],
    scaling: bool = True,
    tol: float = 1e-10,
    max_iter: int = 100,
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.float64],
    int,
    bool,
]: ...
def kernels() -> list[tuple[str, bool, int]]: ...
def farthest_point_sampling(points: NDArray[np.float64], k: int) -> NDArray[np.uint64]: ...
def estimate_normals(points: NDArray[np.float64], k: int) -> NDArray[np.float64]: ...

@final
class RbfCore:
    def __new__(
        cls,
        source: NDArray[np.float64],
        target: NDArray[np.float64],
        kernel: str,
        epsilon: float | None,
        smoothing: NDArray[np.float64],
        degree: int,
        center_indices: NDArray[np.uint64] | None = None,
        n_centers: int | None = None,
        chunk_rows: int = 0,
    ) -> RbfCore: ...
    def evaluate(self, points: NDArray[np.float64]) -> NDArray[np.float64]: ...
    @property
    def kernel(self) -> str: ...
    @property
    def epsilon(self) -> float: ...
    @property
    def dim(self) -> int: ...
    @property
    def out_dim(self) -> int: ...
    @property
    def centers(self) -> NDArray[np.float64]: ...
    @property
    def center_indices(self) -> NDArray[np.uint64] | None: ...
    @property
    def coefficients(self) -> NDArray[np.float64]: ...
    @property
    def polynomial_coefficients(self) -> NDArray[np.float64]: ...
    @property
    def powers(self) -> NDArray[np.float64]: ...
    @property
    def shift(self) -> NDArray[np.float64]: ...
    @property
    def scale(self) -> NDArray[np.float64]: ...
    @property
    def affine(self) -> NDArray[np.float64]: ...

_F64 = NDArray[np.float64]
_I64 = NDArray[np.int64]

@final
class MeshCore:
    def __new__(cls, vertices: _F64, faces: NDArray[np.uint32]) -> MeshCore: ...
    def with_vertices(self, vertices: _F64) -> MeshCore: ...
    def closest_points(self, points: _F64) -> tuple[_F64, _F64, _I64, _F64]: ...
    def ray_cast(
        self, origins: _F64, directions: _F64, max_distance: float
    ) -> tuple[_F64, _I64]: ...
    def ray_cast_all(
        self, origins: _F64, directions: _F64, max_distance: float
    ) -> tuple[_I64, _F64, _I64]: ...
    def contains(self, points: _F64) -> NDArray[np.bool_]: ...
    def contains_exact(self, points: _F64) -> NDArray[np.bool_]: ...
    def winding_number(self, points: _F64) -> _F64: ...
    def signed_distance(self, points: _F64) -> _F64: ...
    def vertex_normals(self) -> _F64: ...
    def face_normals(self) -> _F64: ...
    def edges(self) -> _I64: ...
    def adjacency(self) -> tuple[_I64, _I64]: ...
    def boundary_loops(self) -> list[_I64]: ...
    def loop_subdivide(self) -> tuple[_F64, _I64]: ...
    @property
    def is_watertight(self) -> bool: ...
    @property
    def is_consistently_oriented(self) -> bool: ...
    @property
    def volume(self) -> float: ...
    @property
    def area(self) -> float: ...
    @property
    def n_vertices(self) -> int: ...
    @property
    def n_faces(self) -> int: ...

@final
class GridCore:
    def __new__(
        cls, shape: tuple[int, int, int] | list[int], spacing: _F64, origin: _F64, direction: _F64
    ) -> GridCore: ...
    def index_to_world(self, index: _F64) -> _F64: ...
    def world_to_index(self, points: _F64) -> _F64: ...
    def sample(self, data: NDArray[Any], points: _F64, order: int, fill: float) -> _F64: ...
    def voxelize(self, mesh: MeshCore) -> NDArray[np.bool_]: ...

def icp(
    source: _F64,
    *,
    target_mesh: MeshCore | None = None,
    target_points: _F64 | None = None,
    target_normals: _F64 | None = None,
    init_rotation: _F64 | None = None,
    init_scale: float = 1.0,
    init_translation: _F64 | None = None,
    scaling: bool | None = None,
    point_to_plane: bool | None = None,
    max_iterations: int | None = None,
    trim: float | None = None,
    max_distance: float | None = None,
    tolerance: float | None = None,
) -> tuple[_F64, float, _F64, float, int, bool, float]: ...
def nonrigid_icp(
    template: MeshCore,
    target: MeshCore | _F64,
    *,
    target_normals: _F64 | None = None,
    template_landmarks: NDArray[np.uint32] | None = None,
    target_landmarks: _F64 | None = None,
    stiffness: list[tuple[float, float, int]] | None = None,
    gamma: float | None = None,
    distance_threshold: float | None = None,
    normal_threshold: float | None = None,
    exclude_boundary: bool | None = None,
    symmetric: bool | None = None,
    symmetric_cell: float | None = None,
    affine_iterations: int | None = None,
    tolerance: float | None = None,
    callback: Any = None,
) -> tuple[_F64, int, bool, bool, float, float]: ...
def nonrigid_default_schedule() -> list[tuple[float, float, int]]: ...
def rasterize_tetrahedra(
    grid: GridCore, nodes: _F64, tets: NDArray[np.uint32], skip_degenerate: bool
) -> tuple[NDArray[np.uint64], NDArray[np.uint32], _F64]: ...
def bernstein_basis(barycentric: _F64, degree: int) -> _F64: ...
def bernstein_multi_indices(degree: int) -> NDArray[np.uint8]: ...

@final
class PiecewiseAffineCore:
    def __new__(
        cls, points: _F64, triangles: NDArray[np.uint32], width: int, height: int
    ) -> PiecewiseAffineCore: ...
    @property
    def size(self) -> int: ...
    @property
    def n_points(self) -> int: ...
    @property
    def pixels(self) -> NDArray[np.uint32]: ...
    def positions(self, points: _F64) -> _F64: ...
    def warp(self, image: NDArray[Any], points: _F64) -> _F64: ...
    def paint(self, values: _F64, fill: float) -> _F64: ...

@final
class ViewCore:
    def __new__(
        cls,
        matrix: _F64,
        width: int,
        height: int,
        *,
        mirrored: bool | None = None,
        front: _F64 | None = None,
    ) -> ViewCore: ...
    @property
    def mirrored(self) -> bool: ...
    @staticmethod
    def from_intrinsics(K: _F64, R: _F64, t: _F64, width: int, height: int) -> ViewCore: ...  # noqa: N803
    @property
    def matrix(self) -> _F64: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def source(self) -> _F64: ...
    def decompose(self) -> tuple[_F64, _F64, _F64]: ...
    def project(self, points: _F64) -> tuple[_F64, _F64]: ...
    def ray_directions(self, pixels: _F64) -> _F64: ...

def surface_distances(
    vertices: NDArray[np.float64], faces: NDArray[np.uint32], points: NDArray[np.float64]
) -> NDArray[np.float64]: ...
def fit(
    model: PcaModel,
    faces: NDArray[np.uint32],
    *,
    target_mesh: MeshCore | None = None,
    target_points: _F64 | None = None,
    init_rotation: _F64 | None = None,
    init_scale: float = 1.0,
    init_translation: _F64 | None = None,
    landmark_vertices: NDArray[np.uint32] | None = None,
    landmark_points: _F64 | None = None,
    n_modes: int | None = None,
    pose: str = "similarity",
    pose_prior: tuple[float, float] | None = None,
    regularization: float | None = None,
    trim: float | None = None,
    huber: float | None = None,
    max_distance: float | None = None,
    symmetric: bool | None = None,
    landmark_weight: float | None = None,
    max_target_points: int | None = None,
    max_iterations: int | None = None,
    tolerance: float | None = None,
) -> dict[str, Any]: ...
def silhouette(mesh: MeshCore, view: ViewCore, outer_only: bool) -> dict[str, Any]: ...
def project_mask(mesh: MeshCore, view: ViewCore) -> NDArray[np.bool_]: ...
def mesh_drr(mesh: MeshCore, view: ViewCore, mu: float = 1.0) -> NDArray[np.float32]: ...
def drr(
    data: NDArray[Any],
    grid: GridCore,
    view: ViewCore,
    *,
    include: NDArray[np.bool_] | None = None,
    method: str = "siddon",
    step: float = 1.0,
    mu_water: float | None = None,
) -> NDArray[np.float32]: ...
def render_depth(
    mesh: MeshCore,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    rotation: NDArray[np.float64],
    centre: NDArray[np.float64],
) -> tuple[NDArray[np.float32], NDArray[np.uint32]]: ...
def depth_mesh(
    depth: NDArray[np.float32],
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    width: int,
    height: int,
    rotation: NDArray[np.float64],
    centre: NDArray[np.float64],
    max_jump: float,
) -> tuple[NDArray[np.float64], NDArray[np.uint32], NDArray[np.uint32]]: ...
def skinning_weights(
    mesh: MeshCore,
    heads: NDArray[np.float64],
    tails: NDArray[np.float64],
    head_radii: NDArray[np.float64],
    tail_radii: NDArray[np.float64],
    open_ends: NDArray[np.bool_],
    smoothing: int,
) -> NDArray[np.float64]: ...
def blend_skinning(
    vertices: NDArray[np.float64],
    weights: NDArray[np.float64],
    transforms: NDArray[np.float64],
) -> NDArray[np.float64]: ...
def extract_contour(
    image: _F64,
    templates: list[tuple[_F64, NDArray[np.uint32], bool]],
    *,
    n_nodes: int,
    search: float,
    step: float,
    smoothness: float,
    polarity: str,
    sweeps: int,
    sigma: float,
) -> dict[str, Any]: ...
def triangulate(views: list[ViewCore], pixels: _F64) -> _F64: ...
def reconstruct_from_contours(
    model: PcaModel,
    faces: NDArray[np.uint32],
    images: list[_F64],
    views: list[ViewCore],
    *,
    init_rotation: _F64,
    init_scale: float,
    init_translation: _F64,
    n_modes: int | None,
    pose: str,
    regularization: float,
    pose_iterations: int,
    max_iterations: int,
    tolerance: float,
    sigma: float,
    min_confidence: float,
    n_nodes: int,
    search: float,
    step: float,
    smoothness: float,
    polarity: str,
    sweeps: int,
    n_starts: int,
    start_spread: tuple[float, float],
    centre_search: float,
) -> dict[str, Any]: ...
def ncc(a: _F64, b: _F64, mask: NDArray[np.bool_] | None = None) -> float: ...
def gradient_correlation(a: _F64, b: _F64) -> float: ...
def mutual_information(
    a: _F64, b: _F64, bins: int, mask: NDArray[np.bool_] | None = None
) -> float: ...
def limb_agreement(
    view: ViewCore,
    gx: _F64,
    gy: _F64,
    limbs: _F64,
    inner: _F64,
    keep: NDArray[np.bool_],
    samples: int,
    sign: float,
    max_weight: float,
) -> tuple[_F64, _F64]: ...
def tube_limbs(
    source: _F64, points: _F64, directions: _F64, stations: _F64, radii: _F64
) -> tuple[_F64, _F64]: ...
def inside_tubes(
    points: _F64,
    samples: int,
    starts: _F64,
    directions: _F64,
    lengths: _F64,
    start_radii: _F64,
    end_radii: _F64,
    margin: float,
) -> NDArray[np.bool_]: ...
