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
