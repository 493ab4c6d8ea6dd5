"""Triangle meshes with a BVH: closest points, rays, inside tests, signed distances, topology.

``Mesh`` is built once (the topology is computed at construction, the BVH on the first query
that needs it) and queried many times; it is immutable (:meth:`Mesh.with_vertices` makes the
same faces on new vertices, sharing the topology). Every function that takes a mesh also accepts a
``trimesh.Trimesh`` (or anything with ``vertices`` and ``faces``), converted on the fly — build
a ``Mesh`` once when you query the same surface repeatedly.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, TypeAlias, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._checks import as_array, as_points, contiguous, is_mesh_like
from ._core import ShapeatlasError

__all__ = ["Mesh", "MeshLike", "HasVerticesFaces", "as_mesh", "ClosestPoints", "WINDING_THRESHOLD"]

#: A point of a mesh with holes is inside when its generalized winding number is at least this.
WINDING_THRESHOLD = 0.5


class ClosestPoints(NamedTuple):
    """Result of :meth:`Mesh.closest_points`."""

    points: NDArray[np.float64]
    """(M, 3) closest surface points."""
    distance: NDArray[np.float64]
    """(M,) Euclidean distances."""
    face_index: NDArray[np.int64]
    """(M,) face of each closest point."""
    barycentric: NDArray[np.float64]
    """(M, 3) barycentric coordinates of each closest point in its face."""


def _faces_array(faces: Any, n_vertices: int, name: str = "faces") -> NDArray[np.uint32]:
    f = np.asarray(faces)
    if f.dtype == np.bool_ or not np.issubdtype(f.dtype, np.integer):
        raise TypeError(f"Expected `{name}` to be an integer array, got dtype {f.dtype}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise ShapeatlasError(f"Expected `{name}` to have shape (F, 3), got {f.shape}")
    if f.shape[0] == 0:
        raise ShapeatlasError(f"Expected `{name}` to have at least 1 face, got 0")
    if f.min() < 0 or f.max() >= n_vertices:
        bad = f[(f < 0) | (f >= n_vertices)][0]
        raise ShapeatlasError(
            f"Expected `{name}` to hold vertex indices in [0, {n_vertices}), got {bad}"
        )
    return contiguous(f, np.uint32)


def _own(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """A copy of ``v`` (converted from the caller's argument): a mesh's vertices are made
    read-only, and neither may the caller's array be frozen nor may its later changes show
    through (the conversion may have returned the caller's own array, or a view of it)."""
    return v.copy()


class Mesh:
    """An immutable triangle mesh with its BVH (parry3d-f64), float64 throughout.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int
        Vertex indices; faces must have three distinct vertices and non-zero area.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> tm = trimesh.creation.icosphere(3, radius=10.0)
    >>> m = sa.Mesh(tm.vertices, tm.faces)
    >>> m.is_watertight, round(float(m.closest_points([[0.0, 0.0, 20.0]]).distance[0]), 3)
    (True, 10.0)
    """

    __slots__ = ("_core", "_vertices", "_faces")

    def __init__(self, vertices: Any, faces: Any) -> None:
        v = _own(as_points(vertices, "vertices", dim=3, min_points=3))
        f = _faces_array(faces, v.shape[0])
        self._core = _core.MeshCore(v, f)
        v.setflags(write=False)
        self._vertices = v
        f64 = f.astype(np.int64)
        f64.setflags(write=False)
        self._faces = f64

    def with_vertices(self, vertices: Any) -> Mesh:
        """The same faces on new vertices: a deformed instance of this mesh (a model instance
        in a fitting loop, a registration's iterate).

        The faces and the topology are shared rather than recomputed, and so is the
        grouping of faces that :func:`shapeatlas.silhouette` builds for a mesh seen in many
        views (only its normal cones are recomputed); the BVH is built on the first query
        that needs it. On a 38,552-face VerSe vertebra this is ~0.4 ms against ~6 ms for
        ``Mesh(vertices, faces)`` (2 cores). Every query answers exactly as on
        ``Mesh(vertices, faces)``, silhouettes included (their chains depend on the geometry
        only).

        Parameters
        ----------
        vertices : (V, 3) float64
            As many as this mesh has; no face may have zero area on them.

        Returns
        -------
        Mesh

        Examples
        --------
        >>> import trimesh, shapeatlas as sa
        >>> m = sa.Mesh.from_trimesh(trimesh.creation.icosphere(3, radius=10.0))
        >>> big = m.with_vertices(2.0 * m.vertices)
        >>> round(big.area / m.area, 6), bool((big.faces == m.faces).all())
        (4.0, True)
        """
        v = _own(as_points(vertices, "vertices", dim=3, n=len(self._vertices)))
        out = object.__new__(Mesh)
        out._core = self._core.with_vertices(v)
        v.setflags(write=False)
        out._vertices = v
        out._faces = self._faces
        return out

    def __reduce__(self) -> Any:
        # picklable (for Dask and multiprocessing) by its arrays: the BVH is rebuilt
        return (type(self), (self._vertices, self._faces))

    @classmethod
    def from_trimesh(cls, mesh: HasVerticesFaces) -> Mesh:
        """A ``Mesh`` with the vertices and faces of a ``trimesh.Trimesh``."""
        if not is_mesh_like(mesh):
            raise TypeError(
                f"Expected `mesh` to be a trimesh.Trimesh (with vertices and faces), got "
                f"{type(mesh).__name__}"
            )
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces))

    def to_trimesh(self) -> Any:
        """The mesh as a ``trimesh.Trimesh`` (no processing)."""
        import trimesh

        return trimesh.Trimesh(self._vertices.copy(), self._faces.copy(), process=False)

    @property
    def vertices(self) -> NDArray[np.float64]:
        """(V, 3) float64 vertices (read-only)."""
        return self._vertices

    @property
    def faces(self) -> NDArray[np.int64]:
        """(F, 3) int64 faces (read-only)."""
        return self._faces

    @property
    def is_watertight(self) -> bool:
        """Whether every edge has two faces traversing it in opposite directions."""
        return bool(self._core.is_watertight)

    @property
    def is_winding_consistent(self) -> bool:
        """Whether neighbouring faces are oriented consistently."""
        return bool(self._core.is_consistently_oriented)

    @property
    def volume(self) -> float:
        """Signed enclosed volume (positive for outward-oriented closed meshes)."""
        return float(self._core.volume)

    @property
    def area(self) -> float:
        """Surface area."""
        return float(self._core.area)

    @property
    def bounds(self) -> NDArray[np.float64]:
        """(2, 3) axis-aligned bounds: min, max."""
        return np.stack([self._vertices.min(axis=0), self._vertices.max(axis=0)])

    def __repr__(self) -> str:
        return f"Mesh({len(self._vertices)} vertices, {len(self._faces)} faces)"

    # --------------------------------------------------------------- queries
    def closest_points(self, points: Any) -> ClosestPoints:
        """Closest surface point to each of ``points (M, 3)``.

        Returns
        -------
        ClosestPoints
            ``(points (M, 3), distance (M,), face_index (M,), barycentric (M, 3))``.
        """
        p = as_points(points, "points", dim=3, min_points=0)
        return ClosestPoints(*self._core.closest_points(p))

    def ray_cast(
        self,
        origins: Any,
        directions: Any,
        max_distance: float = np.inf,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """First hit of each ray.

        Parameters
        ----------
        origins, directions : (M, 3)
            Rays; directions need not be unit vectors.
        max_distance : float
            Hits farther than this are ignored.

        Returns
        -------
        distance : (M,) float64
            Euclidean distance to the first hit (``inf`` for a miss).
        face_index : (M,) int64
            Face hit (-1 for a miss).
        """
        o, d = self._rays(origins, directions)
        return self._core.ray_cast(o, d, float(max_distance))

    def ray_cast_all(
        self, origins: Any, directions: Any, max_distance: float = np.inf
    ) -> list[tuple[NDArray[np.float64], NDArray[np.int64]]]:
        """Every hit of each ray, sorted by distance: a list of ``(distance, face_index)``."""
        o, d = self._rays(origins, directions)
        offsets, dist, faces = self._core.ray_cast_all(o, d, float(max_distance))
        return [(dist[a:b], faces[a:b]) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]

    def _rays(
        self, origins: Any, directions: Any
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        o = as_points(origins, "origins", dim=3, min_points=0)
        d = as_points(directions, "directions", dim=3, n=o.shape[0], min_points=0)
        return o, d

    def contains(self, points: Any, exact: bool = False) -> NDArray[np.bool_]:
        """Whether each of ``points (M, 3)`` is inside.

        Exact for watertight meshes (parity of the crossings of a vertical line, with
        consistent tie-breaking on shared edges). For meshes with holes, the generalized
        winding number ``>= WINDING_THRESHOLD`` (0.5) — or a ``ValueError`` with ``exact=True``.
        """
        p = as_points(points, "points", dim=3, min_points=0)
        return self._core.contains_exact(p) if exact else self._core.contains(p)

    def winding_number(self, points: Any) -> NDArray[np.float64]:
        """Generalized winding number (Jacobson et al. 2013) at ``points (M, 3)``: 1 inside,
        0 outside a closed outward mesh, fractional near holes. O(F) per point."""
        p = as_points(points, "points", dim=3, min_points=0)
        return self._core.winding_number(p)

    def signed_distance(self, points: Any) -> NDArray[np.float64]:
        """Distance to the surface, negative inside (as :meth:`contains` decides), ``(M,)``."""
        p = as_points(points, "points", dim=3, min_points=0)
        return self._core.signed_distance(p)

    # --------------------------------------------------------------- geometry and topology
    @property
    def vertex_normals(self) -> NDArray[np.float64]:
        """(V, 3) unit normals, face normals weighted by the face angle at each vertex."""
        return self._core.vertex_normals()

    @property
    def face_normals(self) -> NDArray[np.float64]:
        """(F, 3) unit face normals (right-hand rule)."""
        return self._core.face_normals()

    @property
    def edges(self) -> NDArray[np.int64]:
        """(E, 2) unique edges ``(a, b)``, ``a < b``, sorted."""
        return self._core.edges()

    def adjacency(self) -> Any:
        """Vertex adjacency as a ``scipy.sparse.csr_array`` (V, V) of ones."""
        import scipy.sparse as sp

        indptr, indices = self._core.adjacency()
        n = len(self._vertices)
        return sp.csr_array((np.ones(len(indices)), indices, indptr), shape=(n, n))

    @property
    def boundary_loops(self) -> list[NDArray[np.int64]]:
        """Closed loops of boundary vertices (empty for a closed mesh)."""
        return self._core.boundary_loops()

    def subdivide(self, iterations: int = 1) -> Mesh:
        """Loop subdivision, ``iterations`` times (each: 4× the faces). The old vertices keep
        their indices (moved by the Loop rule); one new vertex per edge follows, in the order
        of :attr:`edges`. Boundaries are kept as B-spline curves."""
        from ._checks import check_positive_int

        iterations = check_positive_int(iterations, "iterations", minimum=0)
        m = self
        for _ in range(iterations):
            v, f = m._core.loop_subdivide()
            m = Mesh(v, f)
        return m


@runtime_checkable
class HasVerticesFaces(Protocol):
    """Anything with ``vertices (V, 3)`` and ``faces (F, 3)`` arrays, e.g. a
    ``trimesh.Trimesh``."""

    @property
    def vertices(self) -> Any: ...

    @property
    def faces(self) -> Any: ...


#: What every function that takes a mesh accepts: a :class:`Mesh`, anything with ``vertices``
#: and ``faces`` (:class:`HasVerticesFaces`, e.g. a ``trimesh.Trimesh``), or a
#: ``(vertices (V, 3), faces (F, 3))`` pair; :func:`as_mesh` converts them.
MeshLike: TypeAlias = Mesh | HasVerticesFaces | tuple[ArrayLike, ArrayLike]


def as_mesh(mesh: object, name: str = "mesh") -> Mesh:
    """A :class:`Mesh` from a :data:`MeshLike` (a ``Mesh``, a ``trimesh.Trimesh`` or a
    ``(vertices, faces)`` pair); a ``TypeError`` naming ``name`` for anything else.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> m = sa.as_mesh(trimesh.creation.icosphere(2))
    >>> type(m).__name__, m.faces.shape
    ('Mesh', (320, 3))
    """
    if isinstance(mesh, Mesh):
        return mesh
    if is_mesh_like(mesh):
        m: Any = mesh
        return Mesh(np.asarray(m.vertices), np.asarray(m.faces))
    if isinstance(mesh, tuple) and len(mesh) == 2:
        return Mesh(as_array(mesh[0], f"{name}[0]"), mesh[1])
    raise TypeError(
        f"Expected `{name}` to be a shapeatlas.Mesh, a trimesh.Trimesh or (vertices, faces), "
        f"got {type(mesh).__name__}"
    )
