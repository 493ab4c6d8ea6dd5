"""Image volumes in world space, and mesh → volume sampling.

A ``Volume`` is an array with a grid geometry, NIfTI/ITK style: ``world = origin + direction
@ (index * spacing)``, voxel centres at integer indices. ``voxelize`` marks the voxel centres
inside a closed mesh exactly (scanline parity along grid columns), ``sample_inside`` gives the
intensities inside a mesh (the mesh-to-volume sampling that density atlases need),
``sample_profiles`` samples along vertex normals, and ``mesh_from_volume`` goes back
(marching cubes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_points, check_positive_int
from ._core import ShapeatlasError
from .mesh import Mesh, MeshLike, as_mesh


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


__all__ = [
    "Volume",
    "voxelize",
    "signed_distance_volume",
    "sample_inside",
    "InsideSample",
    "sample_profiles",
    "mesh_from_volume",
]


def _vec3(x: Any, name: str) -> NDArray[np.float64]:
    """A scalar broadcast to ``(3,)``; anything else as given (the core checks the shape)."""
    a = as_array(x, name)
    return np.full(3, float(a)) if a.ndim == 0 else a


class Volume:
    """A 3D image with its grid geometry. Immutable geometry; ``data`` is read-only.

    Parameters
    ----------
    data : (nx, ny, nz) array
        Voxel values, index ``(i, j, k)``.
    spacing : (3,) float, or a scalar
        Voxel size along each index axis (mm).
    origin : (3,) float
        World position of voxel ``(0, 0, 0)``.
    direction : (3, 3) float
        Columns are the world directions of the index axes (orthonormal for scanner images,
        any invertible matrix allowed).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> vol = sa.Volume(np.zeros((4, 5, 6)), spacing=(0.5, 0.5, 2.0), origin=(10.0, 0.0, 0.0))
    >>> vol.index_to_world([[1, 2, 3]])
    array([[10.5,  1. ,  6. ]])
    """

    __slots__ = ("_data", "_grid", "_spacing", "_origin", "_direction")

    def __init__(
        self,
        data: Any,
        spacing: Any = (1.0, 1.0, 1.0),
        origin: Any = (0.0, 0.0, 0.0),
        direction: Any = None,
    ) -> None:
        arr = np.asarray(data)
        if arr.ndim != 3:
            raise ShapeatlasError(f"Expected `data` to have shape (nx, ny, nz), got {arr.shape}")
        if 0 in arr.shape:
            raise ShapeatlasError(f"Expected `data` to have no empty axis, got {arr.shape}")
        if np.iscomplexobj(arr) or not (
            np.issubdtype(arr.dtype, np.number) or arr.dtype == np.bool_
        ):
            raise TypeError(f"Expected `data` to be real numbers, got dtype {arr.dtype}")
        arr = arr.view()
        arr.setflags(write=False)
        d = np.eye(3) if direction is None else as_array(direction, "direction")
        # the grid is made (and checked) once, in the core: positive spacing, finite origin,
        # invertible direction, no empty axis
        self._grid = _core.GridCore(
            list(arr.shape), _vec3(spacing, "spacing"), _vec3(origin, "origin"), d
        )
        self._data = arr
        self._spacing = _frozen(_vec3(spacing, "spacing"))
        self._origin = _frozen(_vec3(origin, "origin"))
        self._direction = _frozen(d)

    def __reduce__(self) -> Any:
        return (Volume, (self._data, self._spacing, self._origin, self._direction))

    def _voxels(self) -> NDArray[Any]:
        """The data as the core reads it in place: float32/float64 in C or Fortran order are
        passed as they are (no copy, as nibabel returns a CT); other dtypes or strided views
        are converted (float32 for integer and bool data up to 16 bits, float64 otherwise)."""
        a = self._data
        if (
            a.dtype in (np.float32, np.float64)
            and (a.flags.c_contiguous or a.flags.f_contiguous)
            and a.flags.aligned  # a buffer rebuilt by Dask / pickle 5 may start at any byte
        ):
            return a
        small = a.dtype == np.bool_ or (np.issubdtype(a.dtype, np.integer) and a.itemsize <= 2)
        return np.asarray(a, dtype=np.float32 if small else np.float64, order="K").copy(order="K")

    @classmethod
    def from_affine(cls, data: Any, affine: Any) -> Volume:
        """From a ``(4, 4)`` voxel-to-world matrix (as NIfTI's), ``world = A @ [i, j, k, 1]``."""
        a = as_array(affine, "affine")
        if a.shape != (4, 4):
            raise ShapeatlasError(f"Expected `affine` to have shape (4, 4), got {a.shape}")
        m = a[:3, :3]
        spacing = np.linalg.norm(m, axis=0)
        if not (spacing > 0).all():
            raise ShapeatlasError("Expected `affine` to have non-zero columns")
        return cls(data, spacing, a[:3, 3], m / spacing)

    @classmethod
    def from_nifti(cls, path: Any, dtype: Any = None) -> Volume:
        """Read a NIfTI file (``.nii``/``.nii.gz``) with nibabel; world = RAS+ mm."""
        import nibabel as nib

        p = Path(path)
        if not p.is_file():
            raise ShapeatlasError(f"Cannot read volume {str(p)!r}: no such file")
        try:
            img: Any = nib.load(str(p))
            data = np.asarray(img.dataobj)
        except (Exception, EOFError) as exc:  # nibabel: ImageFileError, EOFError, zlib, ...
            raise ShapeatlasError(
                f"Cannot read volume {str(p)!r}: {type(exc).__name__}: {exc}"
            ) from None
        if dtype is not None:
            data = data.astype(dtype)
        if data.ndim == 4 and data.shape[3] == 1:
            data = data[..., 0]
        return cls.from_affine(data, img.affine)

    @classmethod
    def from_sitk(cls, image: Any) -> Volume:
        """From a SimpleITK image (LPS world, as ITK has it)."""
        import SimpleITK as sitk  # noqa: N813

        arr = sitk.GetArrayFromImage(image).transpose(2, 1, 0)  # (z, y, x) → (i, j, k)
        d = np.asarray(image.GetDirection(), dtype=np.float64).reshape(3, 3)
        return cls(arr, image.GetSpacing(), image.GetOrigin(), d)

    @property
    def data(self) -> NDArray[Any]:
        """(nx, ny, nz) voxel values (read-only)."""
        return self._data

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid shape."""
        return tuple(int(s) for s in self._data.shape)  # type: ignore[return-value]

    @property
    def spacing(self) -> NDArray[np.float64]:
        """(3,) voxel size."""
        return self._spacing

    @property
    def origin(self) -> NDArray[np.float64]:
        """(3,) world position of voxel (0, 0, 0)."""
        return self._origin

    @property
    def direction(self) -> NDArray[np.float64]:
        """(3, 3) world directions of the index axes (columns)."""
        return self._direction

    @property
    def affine(self) -> NDArray[np.float64]:
        """(4, 4) voxel-to-world matrix."""
        a = np.eye(4)
        a[:3, :3] = self._direction * self._spacing
        a[:3, 3] = self._origin
        return a

    def with_data(self, data: Any) -> Volume:
        """A volume with the same geometry and other values."""
        arr = np.asarray(data)
        if arr.shape != self._data.shape:
            raise ShapeatlasError(
                f"Expected `data` to have shape {self._data.shape}, got {arr.shape}"
            )
        return Volume(arr, self._spacing, self._origin, self._direction)

    def index_to_world(self, index: Any) -> NDArray[np.float64]:
        """World positions of continuous indices ``(M, 3)``.

        Examples
        --------
        >>> import shapeatlas as sa
        >>> vol = sa.Volume(np.zeros((4, 4, 4)), spacing=2.0, origin=(10, 0, 0))
        >>> vol.index_to_world([[1.0, 0.0, 0.5]]).tolist()
        [[12.0, 0.0, 1.0]]
        """
        return self._grid.index_to_world(as_array(index, "index"))

    def world_to_index(self, points: Any) -> NDArray[np.float64]:
        """Continuous indices of world points ``(M, 3)``."""
        return self._grid.world_to_index(as_array(points, "points"))

    def voxel_centres(self) -> NDArray[np.float64]:
        """(nx·ny·nz, 3) world positions of every voxel centre, C-order."""
        idx = np.indices(self._data.shape).reshape(3, -1).T.astype(np.float64)
        return self.index_to_world(idx)

    def sample(self, points: Any, order: int = 1, fill: float = np.nan) -> NDArray[np.float64]:
        """Values at world ``points (M, 3)``: trilinear (``order=1``) or nearest (``order=0``);
        ``fill`` outside the grid, i.e. beyond the outermost voxel centres (as scipy's
        ``map_coordinates(mode="constant")``), for both orders."""
        p = as_points(points, "points", dim=3, min_points=0)
        if isinstance(order, bool) or order not in (0, 1):
            raise ShapeatlasError(
                f"Expected `order` to be 0 (nearest) or 1 (trilinear), got {order}"
            )
        return self._grid.sample(self._voxels(), p, int(order), float(fill))

    def __repr__(self) -> str:
        return (
            f"Volume(shape={self.shape}, spacing={np.round(self._spacing, 4).tolist()}, "
            f"origin={np.round(self._origin, 3).tolist()}, dtype={self._data.dtype})"
        )


def _grid_of(like: Volume | None, shape: Any, spacing: Any, origin: Any, direction: Any) -> Volume:
    if like is not None:
        if not isinstance(like, Volume):
            raise TypeError(f"Expected `like` to be a shapeatlas.Volume, got {type(like).__name__}")
        return like
    if shape is None:
        raise ShapeatlasError("Expected either `like` or `shape` (with `spacing` and `origin`)")
    sh = tuple(check_positive_int(s, "shape") for s in shape)
    if len(sh) != 3:
        raise ShapeatlasError(f"Expected `shape` to have 3 sizes, got {len(sh)}")
    return Volume(
        np.zeros(sh, dtype=np.uint8),
        1.0 if spacing is None else spacing,
        (0, 0, 0) if origin is None else origin,
        direction,
    )


def voxelize(
    mesh: MeshLike,
    like: Volume | None = None,
    *,
    shape: Any = None,
    spacing: Any = None,
    origin: Any = None,
    direction: Any = None,
) -> Volume:
    """Which voxel centres lie inside a closed mesh, exactly.

    Each triangle is rasterized onto the grid's column lines (with consistent tie-breaking on
    shared edges and vertices) and every column is filled by the parity of its crossings: a
    voxel centre is inside iff :meth:`Mesh.contains` says so.

    Parameters
    ----------
    mesh : Mesh or trimesh.Trimesh
        Closed and consistently oriented (a ``ValueError`` otherwise).
    like : Volume, optional
        Use this volume's grid; else give ``shape`` (and ``spacing``, ``origin``,
        ``direction``).

    Returns
    -------
    Volume
        Boolean data on the grid.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=10.0)
    >>> vol = sa.voxelize(ball, shape=(32, 32, 32), spacing=(1.0, 1.0, 1.0),
    ...                   origin=(-15.5, -15.5, -15.5))
    >>> inside = float(vol.data.sum())
    >>> bool(abs(inside - 4 / 3 * 3.14159 * 10**3) < 0.05 * inside)
    True
    """
    m = as_mesh(mesh)
    g = _grid_of(like, shape, spacing, origin, direction)
    occ = g._grid.voxelize(m._core)
    return Volume(occ, g.spacing, g.origin, g.direction)


def signed_distance_volume(
    mesh: MeshLike,
    like: Volume | None = None,
    *,
    shape: Any = None,
    spacing: Any = None,
    origin: Any = None,
    direction: Any = None,
) -> Volume:
    """Signed distance (negative inside) from every voxel centre to the mesh surface.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(4, radius=10.0)
    >>> sdf = sa.signed_distance_volume(ball, shape=(3, 3, 3), spacing=(10.0, 10.0, 10.0),
    ...                                 origin=(-10.0, -10.0, -10.0))
    >>> round(float(sdf.data[1, 1, 1]), 1), round(float(sdf.data[1, 1, 2]), 1)
    (-10.0, 0.0)
    """
    m = as_mesh(mesh)
    g = _grid_of(like, shape, spacing, origin, direction)
    sd = m.signed_distance(g.voxel_centres()).reshape(g.shape)
    return Volume(sd, g.spacing, g.origin, g.direction)


class InsideSample(NamedTuple):
    """Result of :func:`sample_inside`."""

    values: NDArray[Any]
    """(n,) values of the voxels whose centres are inside, C-order."""
    indices: NDArray[np.int64]
    """(n, 3) their voxel indices."""
    mean: float
    std: float
    histogram: tuple[NDArray[np.int64], NDArray[np.float64]]
    """``(counts, bin_edges)`` as ``numpy.histogram`` gives them."""


def sample_inside(volume: Volume, mesh: MeshLike, bins: Any = 64) -> InsideSample:
    """The values of ``volume`` at the voxels inside ``mesh`` (exact voxelization), with mean,
    standard deviation and histogram.

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> vol = sa.Volume(np.full((20, 20, 20), 300.0), origin=(-9.5, -9.5, -9.5))
    >>> s = sa.sample_inside(vol, trimesh.creation.icosphere(3, radius=5.0))
    >>> float(s.mean), bool(len(s.values) > 400)
    (300.0, True)
    """
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    occ = voxelize(mesh, like=volume).data
    idx = np.argwhere(occ)
    vals = volume.data[occ]
    if vals.size == 0:
        return InsideSample(
            vals, idx, float("nan"), float("nan"), np.histogram(np.zeros(0), bins=bins)
        )
    v = vals.astype(np.float64)
    return InsideSample(vals, idx, float(v.mean()), float(v.std()), np.histogram(v, bins=bins))


def sample_profiles(
    volume: Volume,
    mesh: MeshLike,
    length: float,
    n: int,
    order: int = 1,
    fill: float = np.nan,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Intensity profiles along the vertex normals (active-shape-model search).

    Parameters
    ----------
    volume : Volume
    mesh : Mesh or trimesh.Trimesh
    length : float
        Profile length (world units), centred on the vertex: from ``-length/2`` (inside) to
        ``+length/2`` (outside) along the outward normal.
    n : int
        Samples per profile (>= 2).

    Returns
    -------
    profiles : (V, n) float64
    offsets : (n,) float64
        Signed offsets along the normal of each sample.

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=8.0)
    >>> bright = sa.voxelize(ball, shape=(24, 24, 24), origin=(-11.5, -11.5, -11.5))
    >>> vol = bright.with_data(1000.0 * bright.data.astype(float))
    >>> profiles, offsets = sa.sample_profiles(vol, ball, length=6.0, n=7)
    >>> profiles.shape, offsets.tolist()
    ((642, 7), [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0])
    >>> bool(profiles[:, 0].mean() > 900 and profiles[:, -1].mean() < 100)
    True
    """
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    m = as_mesh(mesh)
    n = check_positive_int(n, "n", minimum=2)
    if not (np.isfinite(length) and length > 0):
        raise ShapeatlasError(f"Expected `length` to be a positive number, got {length}")
    offsets = np.linspace(-0.5 * length, 0.5 * length, n)
    pts = m.vertices[:, None, :] + offsets[None, :, None] * m.vertex_normals[:, None, :]
    prof = volume.sample(pts.reshape(-1, 3), order=order, fill=fill)
    return prof.reshape(len(m.vertices), n), offsets


def mesh_from_volume(
    volume: Volume, level: float = 0.5, step_size: int = 1, inside: str = "auto"
) -> Mesh:
    """The ``level`` isosurface of a volume (marching cubes, scikit-image) as a world-space
    :class:`Mesh`, closed, outward-oriented, degenerate faces removed.

    Parameters
    ----------
    volume : Volume
    level : float
        Iso-value. For a label mask, pass ``volume.with_data(mask == label)`` and 0.5.
    step_size : int
        Marching-cubes step (larger: coarser and faster).
    inside : {"auto", "above", "below"}
        Which side of ``level`` is the object: "above" for masks and intensities, "below" for
        signed distances (negative inside, as :func:`signed_distance_volume` gives); "auto"
        takes the side the grid's border voxels are not on.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=10.0)
    >>> vol = sa.voxelize(ball, shape=(32, 32, 32), origin=(-15.5, -15.5, -15.5))
    >>> surface = sa.mesh_from_volume(vol)
    >>> bool(surface.is_watertight and abs(surface.volume - ball.volume) < 0.05 * ball.volume)
    True
    """
    from skimage.measure import marching_cubes

    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    if inside not in ("auto", "above", "below"):
        raise ShapeatlasError(f"Expected `inside` to be 'auto', 'above' or 'below', got {inside!r}")
    data = np.asarray(volume.data, dtype=np.float64)
    if inside == "auto":
        border = np.concatenate(
            [
                a.ravel()
                for a in (data[0], data[-1], data[:, 0], data[:, -1], data[:, :, 0], data[:, :, -1])
            ]
        )
        inside = "below" if np.mean(border > level) > 0.5 else "above"
    if inside == "below":
        data = 2.0 * level - data  # mirror about the level: the object is above it
    if not (data.min() < level < data.max()):
        raise ShapeatlasError(
            f"Expected `level` strictly between the volume's minimum and maximum "
            f"({data.min()}, {data.max()}), got {level}"
        )
    # crop to the voxels above the level (plus a margin), then pad so the surface closes
    above = np.argwhere(data > level)
    lo = np.maximum(above.min(axis=0) - 1, 0)
    hi = np.minimum(above.max(axis=0) + 2, data.shape)
    crop = data[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    padded = np.pad(crop, 1, mode="constant", constant_values=min(data.min(), level - 1.0))
    step_size = check_positive_int(step_size, "step_size")
    try:
        verts, faces, _, _ = marching_cubes(padded, level=level, step_size=step_size)
    except (RuntimeError, ValueError) as exc:  # scikit-image: no surface at this sampling
        raise ShapeatlasError(
            f"Expected `step_size` small enough to sample the surface (the object spans "
            f"{crop.shape} voxels), got {step_size}: {exc}"
        ) from None
    verts = verts - 1.0 + lo  # undo the padding and the crop
    world = volume.index_to_world(verts)
    faces = faces.astype(np.int64)
    # drop zero-area faces (marching cubes makes some) and unused vertices
    tri = world[faces]
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    scale = np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1) ** 2 + 1e-300
    faces = faces[
        (area2 > 1e-12 * scale)
        & (faces[:, 0] != faces[:, 1])
        & (faces[:, 1] != faces[:, 2])
        & (faces[:, 0] != faces[:, 2])
    ]
    used, inverse = np.unique(faces, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    world = world[used]
    # outward orientation (positive volume); a left-handed grid flips marching cubes' order
    tri = world[faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if vol < 0:
        faces = faces[:, ::-1]
    return Mesh(world, faces)
