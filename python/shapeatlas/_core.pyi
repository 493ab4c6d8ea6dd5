# Type stubs of the Rust extension module `shapeatlas._core` (rust/shapeatlas-py).
# tests/test_stubs.py checks that these signatures match the compiled module.

from typing import Any

import numpy as np
from numpy.typing import NDArray

__version__: str

def pca_fit(
    data: NDArray[np.float64],
    n_modes: int | None = None,
    variance_kept: float | None = None,
    method: str = "auto",
) -> dict[str, Any]: ...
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
def farthest_point_sampling(points: NDArray[np.float64], k: int) -> NDArray[np.uint64]: ...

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

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

class MeshCore:
    def __new__(cls, vertices: F64, faces: NDArray[np.uint32]) -> MeshCore: ...
    def closest_points(self, points: F64) -> tuple[F64, F64, I64, F64]: ...
    def ray_cast(self, origins: F64, directions: F64, max_distance: float) -> tuple[F64, I64]: ...
    def ray_cast_all(
        self, origins: F64, directions: F64, max_distance: float
    ) -> tuple[I64, F64, I64]: ...
    def contains(self, points: F64) -> NDArray[np.bool_]: ...
    def contains_exact(self, points: F64) -> NDArray[np.bool_]: ...
    def winding_number(self, points: F64) -> F64: ...
    def signed_distance(self, points: F64) -> F64: ...
    def vertex_normals(self) -> F64: ...
    def face_normals(self) -> F64: ...
    def edges(self) -> I64: ...
    def adjacency(self) -> tuple[I64, I64]: ...
    def boundary_loops(self) -> list[I64]: ...
    def loop_subdivide(self) -> tuple[F64, I64]: ...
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

def grid_sample(
    data: F64, spacing: F64, origin: F64, direction: F64, points: F64, order: int, fill: float
) -> F64: ...
def voxelize(
    mesh: MeshCore, shape: list[int], spacing: F64, origin: F64, direction: F64
) -> NDArray[np.bool_]: ...
def icp(
    source: F64,
    target_mesh: MeshCore | None,
    target_points: F64 | None,
    target_normals: F64 | None,
    init_rotation: F64,
    init_scale: float,
    init_translation: F64,
    scaling: bool,
    point_to_plane: bool,
    max_iterations: int,
    trim: float | None,
    max_distance: float,
    tolerance: float,
) -> tuple[F64, float, F64, float, int, bool, float]: ...
def nonrigid_icp(
    template: MeshCore,
    target: MeshCore,
    landmark_vertices: NDArray[np.uint32],
    landmark_points: F64,
    steps: F64,
    gamma: float,
    distance_threshold: float,
    normal_threshold: float,
    exclude_boundary: bool,
    symmetric: bool,
    affine_iterations: int,
    tolerance: float,
    callback: Any = None,
) -> tuple[F64, int, bool]: ...
def view_info(matrix: F64, width: int, height: int) -> tuple[F64, F64, F64, F64, F64]: ...
def project(matrix: F64, width: int, height: int, points: F64) -> tuple[F64, F64]: ...
def ray_directions(matrix: F64, width: int, height: int, pixels: F64) -> F64: ...
def silhouette(
    mesh: MeshCore, matrix: F64, width: int, height: int, outer_only: bool
) -> list[dict[str, Any]]: ...
def project_mask(mesh: MeshCore, matrix: F64, width: int, height: int) -> NDArray[np.bool_]: ...
def drr(
    data: F64,
    spacing: F64,
    origin: F64,
    direction: F64,
    include: NDArray[np.bool_] | None,
    matrix: F64,
    width: int,
    height: int,
    method: str,
    step: float,
    mu_water: float | None,
) -> NDArray[np.float32]: ...
def ncc(a: F64, b: F64, mask: NDArray[np.bool_] | None = None) -> float: ...
def gradient_correlation(a: F64, b: F64) -> float: ...
def mutual_information(
    a: F64, b: F64, bins: int, mask: NDArray[np.bool_] | None = None
) -> float: ...
