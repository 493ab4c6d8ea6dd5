"""Shape models of populations too large for memory: the Gram matrix over column blocks.

:meth:`shapeatlas.ShapeModel.build` comes here when ``shapes`` is not an in-memory array: an
iterator or generator of shapes, a folder of meshes, a ``numpy.memmap``, an ``h5py`` dataset
or a ``dask.array``. The Rust core (``shapeatlas::pca::GramAccumulator``) accumulates
``X Xᵀ = Σ_b X_b X_bᵀ`` over column blocks ``X_b (N, c)`` (every shape's coordinates
``lo..hi``, whose means are known from the block alone), then computes the modes block by block
in a second pass: memory ``O(N² + N·c + p·K)`` instead of ``O(N·p)``, and the same model as
the in-memory Gram build.

- arrays on disk (memmap, h5py) are read block by block, twice;
- iterators and folders are read once, each shape spooled to one file per column block in a
  temporary folder (``spool_dir``), and those files read twice;
- a ``dask.array``: the Gram matrix, mean and sums are computed on the workers, and the
  second pass computes each column block there.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, contiguous
from ._core import ShapeatlasError
from .model import shape_item

__all__ = ["is_streamed", "build_streamed", "DEFAULT_CHUNK_BYTES"]

#: Default memory of one column block (all shapes × some coordinates).
DEFAULT_CHUNK_BYTES = 64 << 20

_MESH_SUFFIXES = {".ply", ".stl", ".obj", ".off", ".vtk", ".vtp", ".vtu", ".glb"}


def _is_dask(x: Any) -> bool:
    return hasattr(x, "__dask_graph__") and hasattr(x, "shape") and hasattr(x, "compute")


def _is_on_disk(x: Any) -> bool:
    if isinstance(x, np.memmap):
        return True
    mod = type(x).__module__ or ""
    return mod.startswith("h5py") and hasattr(x, "shape") and hasattr(x, "__getitem__")


def is_streamed(shapes: Any) -> bool:
    """Whether ``ShapeModel.build`` takes the streamed route for ``shapes``.

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.streamed import is_streamed
    >>> is_streamed(np.zeros((5, 10, 3))), is_streamed(iter([np.zeros((10, 3))] * 5))
    (False, True)
    """
    if isinstance(shapes, (str, os.PathLike)):
        return Path(shapes).is_dir()
    if _is_dask(shapes) or _is_on_disk(shapes):
        return True
    return isinstance(shapes, Iterator)


def _blocks(p: int, n: int, dim: int, chunk_bytes: int) -> list[tuple[int, int]]:
    """Column ranges of whole points, each about ``chunk_bytes`` for ``n`` shapes."""
    pts = max(1, chunk_bytes // (8 * n * dim))
    step = pts * dim
    return [(lo, min(lo + step, p)) for lo in range(0, p, step)]


def _finish(
    acc: Any, blocks: Iterable[NDArray[np.float64]], n_modes: int | None, variance_kept: Any
) -> Any:
    modes = acc.finish(
        n_modes=n_modes, variance_kept=None if variance_kept is None else float(variance_kept)
    )
    for b in blocks:
        modes.add_columns(b)
    return modes.finish()


def build_streamed(
    shapes: Any,
    n_modes: int | None,
    variance_kept: Any,
    chunk_bytes: int,
    spool_dir: Any = None,
) -> tuple[Any, tuple[int, int], NDArray[np.int64] | None]:
    """The core model of a streamed population, its ``(V, D)`` and the faces (if meshes)."""
    if isinstance(shapes, (str, os.PathLike)):
        return _from_iterator(
            _folder_meshes(Path(shapes)), n_modes, variance_kept, chunk_bytes, spool_dir
        )
    if _is_dask(shapes):
        return _from_dask(shapes, n_modes, variance_kept, chunk_bytes)
    if _is_on_disk(shapes):
        return _from_array(shapes, n_modes, variance_kept, chunk_bytes)
    return _from_iterator(shapes, n_modes, variance_kept, chunk_bytes, spool_dir)


def _shape_of(x: Any) -> tuple[int, int, int]:
    shape = tuple(int(s) for s in x.shape)
    if len(shape) != 3:
        raise ShapeatlasError(f"Expected `shapes` to have shape (N, V, D), got {shape}")
    return shape


def _from_array(
    x: Any, n_modes: int | None, variance_kept: Any, chunk_bytes: int
) -> tuple[Any, tuple[int, int], None]:
    """A memmap or h5py dataset ``(N, V, D)``, read by blocks of points, twice."""
    n, v, d = _shape_of(x)
    blocks = _blocks(v * d, n, d, chunk_bytes)

    def read() -> Iterator[NDArray[np.float64]]:
        for lo, hi in blocks:
            yield as_array(x[:, lo // d : hi // d, :], "shapes").reshape(n, hi - lo)

    acc = _core.GramAccumulator(n, v * d)
    for b in read():
        acc.add_columns(b)
    del b  # not held through the eigendecomposition
    return _finish(acc, read(), n_modes, variance_kept), (v, d), None


def _from_dask(
    x: Any, n_modes: int | None, variance_kept: Any, chunk_bytes: int
) -> tuple[Any, tuple[int, int], None]:
    """A ``dask.array`` ``(N, V, D)``: the Gram matrix computed blockwise on the workers."""
    import dask

    n, v, d = _shape_of(x)
    p = v * d
    flat = x.reshape(n, p).astype(np.float64)
    mean = flat.mean(axis=0)
    centred = flat - mean
    gram = centred @ centred.T
    ss = (centred**2).sum()
    max_abs = abs(flat).max()
    mean_v, gram_v, ss_v, max_v = dask.compute(mean, gram, ss, max_abs)
    if not (np.isfinite(ss_v) and np.isfinite(max_v)):
        raise ShapeatlasError("Expected `shapes` to contain only finite values")
    acc = _core.GramAccumulator.from_gram(
        contiguous(gram_v, np.float64), contiguous(mean_v, np.float64), float(ss_v), float(max_v)
    )
    blocks = (
        contiguous(flat[:, lo:hi].compute(), np.float64) for lo, hi in _blocks(p, n, d, chunk_bytes)
    )
    return _finish(acc, blocks, n_modes, variance_kept), (v, d), None


def _folder_meshes(folder: Path) -> Iterator[Any]:
    from .io import read_mesh

    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in _MESH_SUFFIXES)
    if not files:
        raise ShapeatlasError(f"Expected mesh files in `shapes` folder {str(folder)!r}, got none")
    for f in files:
        yield read_mesh(f)


def _from_iterator(
    shapes: Iterable[Any],
    n_modes: int | None,
    variance_kept: Any,
    chunk_bytes: int,
    spool_dir: Any,
) -> tuple[Any, tuple[int, int], NDArray[np.int64] | None]:
    """Shapes one at a time: each spooled to one file per column block, then two passes."""
    faces: NDArray[np.int64] | None = None
    shape: tuple[int, int] | None = None
    with tempfile.TemporaryDirectory(prefix="shapeatlas-spool-", dir=spool_dir) as tmp:
        files: list[Any] = []
        bounds: list[tuple[int, int]] = []
        n = 0
        try:
            for i, s in enumerate(shapes):
                a, f = shape_item(s, i, "shapes", shape)
                if faces is None:
                    faces = f
                if shape is None:
                    shape = (a.shape[0], a.shape[1])
                    # blocks sized for ~4096 shapes (the count is not known yet)
                    bounds = _blocks(a.size, 4096, a.shape[1], chunk_bytes)
                    files = [open(os.path.join(tmp, f"b{k}.f64"), "wb") for k in range(len(bounds))]
                flat = a.reshape(-1)
                for f, (lo, hi) in zip(files, bounds, strict=True):
                    f.write(flat[lo:hi].tobytes())
                n += 1
        finally:
            for f in files:
                f.close()
        if shape is None:
            raise ShapeatlasError("Expected `shapes` to have at least 1 shape, got 0")

        def read() -> Iterator[NDArray[np.float64]]:
            for k, (lo, hi) in enumerate(bounds):
                yield np.fromfile(os.path.join(tmp, f"b{k}.f64"), dtype=np.float64).reshape(
                    n, hi - lo
                )

        acc = _core.GramAccumulator(n, shape[0] * shape[1])
        for b in read():
            acc.add_columns(b)
        del b  # not held through the eigendecomposition
        core = _finish(acc, read(), n_modes, variance_kept)
    return core, shape, faces
