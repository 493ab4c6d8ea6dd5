"""Calibrated X-ray views, projected silhouettes with 2D–3D correspondence, DRRs and image
similarity — the engines of 2D/3D reconstruction from X-rays (Dong et al.; Yao and Taylor).

A view is a ``3 × 4`` projection matrix ``P = K [R | t]`` mapping homogeneous world points to
homogeneous pixels, with the image size. Pixels: ``u`` is the column, ``v`` the row, and pixel
``(0, 0)`` is the centre of the top-left pixel (so pixel ``(i, j)`` of an image array is at
``u = j, v = i``).
"""

from __future__ import annotations

import json
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_points, check_positive_int, check_real
from ._core import ShapeatlasError
from .mesh import MeshLike, as_mesh
from .volume import Volume

__all__ = [
    "View",
    "Contour",
    "Silhouette",
    "silhouette",
    "project_mask",
    "mesh_drr",
    "drr",
    "MU_WATER",
    "ncc",
    "gradient_correlation",
    "mutual_information",
]

#: Linear attenuation of water (per mm) used to turn Hounsfield units into attenuation.
MU_WATER = 0.02


def _frozen(a: Any) -> NDArray[np.float64]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _rot_x(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(a: float) -> NDArray[np.float64]:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


class View:
    """A calibrated view: projection matrix and image size. Immutable.

    Parameters
    ----------
    matrix : (3, 4) float64
        Maps homogeneous world points to homogeneous pixels; its sign is normalized so that
        points in front of the source have positive depth.
    width, height : int
        Image size in pixels.
    pixel_spacing : (2,) float, optional
        Detector pixel size (mm), kept for the record (``to_json``).
    mirrored : bool, optional
        The image is mirrored: ``det P[:, :3] < 0`` with the scene in front — pixels in
        ``(row, column)`` order, or an image seen from the detector's side, as a ``P`` fitted
        by DLT to a phantom or exported by another tool may be. Default: a standard camera.
    front : (3,) float, optional
        Instead of ``mirrored``: a world point known to be in front of the source (the
        phantom's centre); the matrix's sign and whether it is mirrored follow from it.

    A view that sees nothing of a mesh or volume (all of it behind the source) makes
    :func:`silhouette`, :func:`project_mask`, :func:`mesh_drr` and :func:`drr` raise rather
    than return an empty result: a mirrored ``P`` read as a standard one puts everything
    behind the source.

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> v = sa.View.from_c_arm(1000.0, 700.0, 0.5, (256, 200))
    >>> rc = v.matrix[[1, 0, 2]]                   # the same view, pixels as (row, column)
    >>> w = sa.View(rc, 200, 256, front=[0.0, 0.0, 0.0])
    >>> x = [[10.0, 0.0, 5.0]]
    >>> w.mirrored, np.allclose(w.project(x), v.project(x)[:, ::-1])
    (True, True)
    """

    __slots__ = ("_core", "_matrix", "_source", "_pixel_spacing")
    _pixel_spacing: tuple[float, ...] | None

    def __init__(
        self,
        matrix: Any,
        width: int,
        height: int,
        pixel_spacing: Any = None,
        *,
        mirrored: bool | None = None,
        front: Any = None,
    ) -> None:
        m = as_array(matrix, "matrix")
        if m.ndim != 2:
            raise ShapeatlasError(f"Expected `matrix` to have shape (3, 4), got {m.shape}")
        if mirrored is not None and not isinstance(mirrored, (bool, np.bool_)):
            raise TypeError(
                f"Expected `mirrored` to be a bool or None, got {type(mirrored).__name__}"
            )
        f = None if front is None else as_array(front, "front").reshape(-1)
        self._set(
            _core.ViewCore(
                m,
                check_positive_int(width, "width"),
                check_positive_int(height, "height"),
                mirrored=None if mirrored is None else bool(mirrored),
                front=f,
            ),
            pixel_spacing,
        )

    def _set(self, core: Any, pixel_spacing: Any) -> None:
        self._core = core
        self._matrix = _frozen(core.matrix)
        self._source = _frozen(core.source)
        self._pixel_spacing = (
            None if pixel_spacing is None else tuple(float(x) for x in pixel_spacing)
        )

    def __reduce__(self) -> Any:
        return (
            _view_from,
            (self._matrix, self.width, self.height, self._pixel_spacing, self.mirrored),
        )

    @classmethod
    def from_intrinsics(cls, K: Any, R: Any, t: Any, width: int, height: int) -> View:  # noqa: N803
        """``P = K [R | t]`` from intrinsics ``K (3, 3)``, rotation ``R (3, 3)`` and ``t (3,)``.

        Examples
        --------
        >>> import numpy as np
        >>> import shapeatlas as sa
        >>> K = [[1000.0, 0, 128], [0, 1000.0, 128], [0, 0, 1]]
        >>> view = sa.View.from_intrinsics(K, np.eye(3), [0, 0, 500.0], 256, 256)
        >>> view.project([[0.0, 0.0, 0.0]]).tolist()
        [[128.0, 128.0]]
        """
        view = cls.__new__(cls)
        view._set(
            _core.ViewCore.from_intrinsics(
                as_array(K, "K"),
                as_array(R, "R"),
                as_array(t, "t").reshape(-1),
                check_positive_int(width, "width"),
                check_positive_int(height, "height"),
            ),
            None,
        )
        return view

    @classmethod
    def from_c_arm(
        cls,
        source_to_detector: float,
        source_to_isocenter: float,
        pixel_spacing: Any,
        detector_size: Any,
        primary_angle: float = 0.0,
        secondary_angle: float = 0.0,
        isocenter: Any = (0.0, 0.0, 0.0),
    ) -> View:
        """A C-arm view.

        At zero angles the beam runs along world ``+y`` (anterior → posterior in LPS patient
        coordinates): the source sits ``source_to_isocenter`` mm before the isocentre, image
        columns run along world ``+x`` and rows along world ``−z`` (head up). The primary angle
        (degrees, LAO/RAO) rotates the C-arm about the patient's long axis ``z``, then the
        secondary angle (cranial/caudal) about ``x``. The principal point is the detector
        centre.

        Parameters
        ----------
        source_to_detector, source_to_isocenter : float
            Distances in mm (``source_to_detector > source_to_isocenter > 0``).
        pixel_spacing : float or (2,) float
            Detector pixel size (columns, rows) in mm.
        detector_size : (2,) int
            Detector size (width, height) in pixels.
        """
        sdd = check_real(source_to_detector, "source_to_detector")
        sid = check_real(source_to_isocenter, "source_to_isocenter")
        if sdd > 0 and sid > 0 and not sdd > sid:
            raise ShapeatlasError(
                f"Expected `source_to_detector` ({sdd}) to exceed `source_to_isocenter` ({sid}): "
                "the detector lies beyond the isocentre"
            )
        if not (sdd > 0 and sid > 0):
            raise ShapeatlasError(
                f"Expected positive `source_to_detector` and `source_to_isocenter`, got "
                f"{sdd}, {sid}"
            )
        ps_in = as_array(pixel_spacing, "pixel_spacing")
        if ps_in.size not in (1, 2):
            raise ShapeatlasError(
                f"Expected `pixel_spacing` to be a scalar or (2,) (columns, rows), got shape "
                f"{ps_in.shape}"
            )
        ps = np.broadcast_to(ps_in.reshape(-1), (2,)).astype(float)
        if not (ps > 0).all():
            raise ShapeatlasError(f"Expected `pixel_spacing` to be positive, got {ps.tolist()}")
        size = [
            check_positive_int(int(s) if float(s).is_integer() else s, "detector_size")
            for s in detector_size
        ]
        if len(size) != 2:
            raise ShapeatlasError(
                f"Expected `detector_size` to be (width, height), got {detector_size}"
            )
        w, h = size
        iso = as_array(isocenter, "isocenter")
        if iso.shape != (3,):
            raise ShapeatlasError(f"Expected `isocenter` to have shape (3,), got {iso.shape}")
        q = _rot_z(np.deg2rad(check_real(primary_angle, "primary_angle"))) @ _rot_x(
            np.deg2rad(check_real(secondary_angle, "secondary_angle"))
        )
        r0 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
        r = r0 @ q.T
        c = iso + q @ np.array([0.0, -sid, 0.0])
        t = -r @ c
        k = np.array([[sdd / ps[0], 0, (w - 1) / 2], [0, sdd / ps[1], (h - 1) / 2], [0, 0, 1.0]])
        view = cls.from_intrinsics(k, r, t, w, h)
        view._pixel_spacing = (float(ps[0]), float(ps[1]))
        return view

    @property
    def matrix(self) -> NDArray[np.float64]:
        """(3, 4) projection matrix (sign normalized: positive depth in front)."""
        return self._matrix

    @property
    def width(self) -> int:
        """Image width (columns)."""
        return int(self._core.width)

    @property
    def height(self) -> int:
        """Image height (rows)."""
        return int(self._core.height)

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)``, the shape of this view's images."""
        return (self.height, self.width)

    @property
    def source(self) -> NDArray[np.float64]:
        """(3,) X-ray source (camera centre) in world coordinates."""
        return self._source

    @property
    def mirrored(self) -> bool:
        """Whether the image is mirrored (``det P[:, :3] < 0`` with positive depth in front)."""
        return bool(self._core.mirrored)

    @property
    def pixel_spacing(self) -> tuple[float, ...] | None:
        """Detector pixel size (mm), if known."""
        return self._pixel_spacing

    def decompose(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(K, R, t)`` with ``P ∝ K [R | t]``: ``K`` upper triangular, positive diagonal,
        ``K[2, 2] = 1``; ``R`` a rotation."""
        k, r, t = self._core.decompose()
        return k, r, t

    def project(self, points: Any, *, distortion: Any = None) -> NDArray[np.float64]:
        """Pixels ``(M, 2)`` (u = column, v = row) of world ``points (M, 3)``; rows of NaN for
        points at or behind the source (see :meth:`depth`). With ``distortion`` (a
        :class:`shapeatlas.Distortion` of this view's image size) the pixels are where that
        C-arm's image shows the points."""
        p = as_points(points, "points", dim=3, min_points=0)
        d = _check_distortion(distortion, self)
        uv, w = self._core.project(p)
        behind = w <= 0
        if d is not None:
            uv[behind] = 0.0
            uv = d.distort_points(uv)
        uv[behind] = np.nan
        return uv

    def depth(self, points: Any) -> NDArray[np.float64]:
        """Depth ``(M,)`` of world points along the viewing direction (≤ 0 behind the source)."""
        p = as_points(points, "points", dim=3, min_points=0)
        return self._core.project(p)[1]

    def rays(
        self, pixels: Any, *, distortion: Any = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Back-projection rays through ``pixels (M, 2)``: ``(origins (M, 3), unit directions
        (M, 3))``, all origins at the source. With ``distortion``, ``pixels`` are positions
        in the distorted image (as detected in it) and are corrected first."""
        px = as_points(pixels, "pixels", dim=2, min_points=0)
        dist = _check_distortion(distortion, self)
        if dist is not None:
            px = dist.undistort_points(px)
        d = self._core.ray_directions(px)
        return np.tile(self._source, (len(px), 1)), d

    def to_json(self, path: Any = None) -> str:
        """The view as JSON (``matrix``, ``width``, ``height``, ``pixel_spacing``,
        ``mirrored``); written atomically to ``path`` if given."""
        text = json.dumps(
            {
                "matrix": self._matrix.tolist(),
                "width": self.width,
                "height": self.height,
                "pixel_spacing": None if self._pixel_spacing is None else list(self._pixel_spacing),
                "mirrored": self.mirrored,
            },
            indent=2,
        )
        if path is not None:
            from .io import atomic_path

            if Path(path).is_dir():
                raise ShapeatlasError(f"Cannot write the view to {str(path)!r}: it is a directory")
            with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
                f.write(text + "\n")
        return text

    @classmethod
    def from_json(cls, source: Any) -> View:
        """A view from a JSON string or file path written by :meth:`to_json`."""
        text = str(source)
        if not text.lstrip().startswith("{"):
            with open(text, encoding="utf-8") as f:
                text = f.read()
        try:
            d = json.loads(text)
            return cls(
                d["matrix"],
                d["width"],
                d["height"],
                d.get("pixel_spacing"),
                mirrored=bool(d.get("mirrored", False)),
            )
        except (KeyError, json.JSONDecodeError) as exc:
            raise ShapeatlasError(
                f"Expected a view JSON with matrix, width and height: {exc}"
            ) from None

    def __repr__(self) -> str:
        return f"View({self.width}×{self.height}, source={np.round(self._source, 2).tolist()})"


def _check_distortion(distortion: Any, view: View) -> Any:
    """``distortion`` (None or a Distortion of ``view``'s image size), or a clear error."""
    if distortion is None:
        return None
    from .distortion import Distortion

    if not isinstance(distortion, Distortion):
        raise TypeError(
            f"Expected `distortion` to be a shapeatlas.Distortion, got {type(distortion).__name__}"
        )
    if distortion.shape != (view.height, view.width):
        raise ShapeatlasError(
            "Expected `distortion` to have the view's image shape "
            f"{(view.height, view.width)}, got {distortion.shape}"
        )
    return distortion


def _view_from(matrix: Any, width: int, height: int, pixel_spacing: Any, mirrored: bool) -> View:
    return View(matrix, width, height, pixel_spacing, mirrored=mirrored)


@dataclass(frozen=True)
class Contour:
    """A projected silhouette contour, each point tied to its mesh vertex.

    Attributes
    ----------
    points : (M, 2) float64
        Pixels (u, v).
    points3d : (M, 3) float64
        World positions (the mesh vertices).
    vertices : (M,) int64
        Mesh vertex of each point.
    mesh_edges : (M, 2) int64
        For each point, the mesh edge to the next point (where ``gap`` is set: the two
        vertices the outer contour jumps between).
    closed : bool
        Whether the last point connects to the first.
    on_boundary : (S,) bool
        Per segment: a mesh boundary edge (an open end) rather than a front/back fold.
    gap : (S,) bool
        Per segment: a bridge between two pieces of an outer contour (``outer_only=True``),
        where the projected contour curves cross — not a mesh edge.
    """

    points: NDArray[np.float64]
    points3d: NDArray[np.float64]
    vertices: NDArray[np.int64]
    mesh_edges: NDArray[np.int64]
    closed: bool
    on_boundary: NDArray[np.bool_]
    gap: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.points.shape[0])


class Silhouette(Sequence[Contour]):
    """The contours of a projected silhouette, packed: a sequence of :class:`Contour` made on
    demand from flat arrays (thousands of fragments of a noisy surface cost a few arrays, not
    an object each). Immutable.

    Attributes
    ----------
    offsets : (n + 1,) int64
        Contour ``i`` holds the points ``offsets[i]:offsets[i + 1]`` of the flat arrays.
    points : (P, 2) float64
    points3d : (P, 3) float64
    vertices : (P,) int64
    mesh_edges : (P, 2) int64
        The flat arrays of every contour's points, in order (see :class:`Contour`).
    closed : (n,) bool
    segment_offsets : (n + 1,) int64
        Contour ``i`` holds the segments ``segment_offsets[i]:segment_offsets[i + 1]`` of
        ``on_boundary`` and ``gap``.
    on_boundary, gap : (S,) bool
    """

    __slots__ = (
        "offsets",
        "points",
        "points3d",
        "vertices",
        "mesh_edges",
        "closed",
        "segment_offsets",
        "on_boundary",
        "gap",
    )
    offsets: NDArray[np.int64]
    points: NDArray[np.float64]
    points3d: NDArray[np.float64]
    vertices: NDArray[np.int64]
    mesh_edges: NDArray[np.int64]
    closed: NDArray[np.bool_]
    segment_offsets: NDArray[np.int64]
    on_boundary: NDArray[np.bool_]
    gap: NDArray[np.bool_]

    def __init__(self, packed: dict[str, Any]) -> None:
        for name in self.__slots__:
            a = np.asarray(packed[name])
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Silhouette is immutable")

    def __len__(self) -> int:
        return int(self.closed.shape[0])

    def _contour(self, i: int) -> Contour:
        a, b = int(self.offsets[i]), int(self.offsets[i + 1])
        sa_, sb = int(self.segment_offsets[i]), int(self.segment_offsets[i + 1])
        return Contour(
            points=self.points[a:b],
            points3d=self.points3d[a:b],
            vertices=self.vertices[a:b],
            mesh_edges=self.mesh_edges[a:b],
            closed=bool(self.closed[i]),
            on_boundary=self.on_boundary[sa_:sb],
            gap=self.gap[sa_:sb],
        )

    @overload
    def __getitem__(self, index: int) -> Contour: ...
    @overload
    def __getitem__(self, index: slice) -> list[Contour]: ...
    def __getitem__(self, index: int | slice) -> Contour | list[Contour]:
        n = len(self)
        if isinstance(index, slice):
            return [self._contour(i) for i in range(*index.indices(n))]
        i = operator.index(index)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"contour index {index} out of range for {n} contours")
        return self._contour(i)

    def __repr__(self) -> str:
        return f"Silhouette({len(self)} contours, {len(self.points)} points)"


def silhouette(mesh: MeshLike, view: View, outer_only: bool = False) -> Silhouette:
    """The projected silhouette of ``mesh`` in ``view``.

    Contour edges are the mesh edges between a face that faces the source and one that faces
    away, plus the mesh's boundary edges (an open femoral shaft); they are chained into
    polylines (closed where the contour generator closes). ``outer_only=True`` keeps the
    outer boundary of the projected shape — the edges beside which a ray from the source
    misses the mesh — chained into closed loops (Dong et al.'s contour templates). A view that
    sees the mesh outside its image still gives its contours (pixels beyond the image); one
    with the whole mesh behind its source raises.

    The contours depend on the geometry alone, in a fixed order: open chains from their end
    and junction vertices in vertex order, then loops from their first edge in the mesh's
    edge order. The first few silhouettes of a mesh test every face (a fitting loop's
    instance from :meth:`Mesh.with_vertices` is seen once or twice); a mesh seen in more
    builds face patches with normal cones, which decide most faces a patch at a time. Both
    give the same result.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(4, radius=20.0)
    >>> view = sa.View.from_c_arm(1000, 700, 0.5, (256, 256))
    >>> s = sa.silhouette(ball, view)
    >>> len(s), bool(s[0].closed), s[0].points.shape[1], s[0].points3d.shape[1]
    (1, True, 2, 3)
    """
    if not isinstance(view, View):
        raise TypeError(f"Expected `view` to be a shapeatlas.View, got {type(view).__name__}")
    m = as_mesh(mesh)
    return Silhouette(_core.silhouette(m._core, view._core, bool(outer_only)))


def project_mask(mesh: MeshLike, view: View) -> NDArray[np.bool_]:
    """``(height, width)`` mask of the pixels whose centres fall inside a projected triangle.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(4, radius=20.0)
    >>> view = sa.View.from_c_arm(1000, 700, 0.5, (256, 256))
    >>> mask = sa.project_mask(ball, view)
    >>> mask.shape, bool(mask[128, 128]), bool(mask[0, 0])
    ((256, 256), True, False)
    """
    if not isinstance(view, View):
        raise TypeError(f"Expected `view` to be a shapeatlas.View, got {type(view).__name__}")
    m = as_mesh(mesh)
    return _core.project_mask(m._core, view._core)


def mesh_drr(mesh: MeshLike, view: View, mu: float = 1.0) -> NDArray[np.float32]:
    """The DRR of a uniform solid bounded by a closed mesh, without a volume: ``mu`` times
    the length of each pixel's ray inside the surface.

    The faces are rasterized at the pixel centres their projections cover (with the
    top-left rule of :func:`project_mask`, so a ray through a shared edge crosses one face of
    each sheet): a face turned away from the source adds its distance from the source along
    the ray, a face turned towards it subtracts it. The path length is exact for the
    polyhedron (no voxels, no sampling step), and costs a little more than
    :func:`project_mask` (3.0 against 2.4 ms for a 38k-face vertebra at 256², 2 cores; 18×
    less than voxelizing it for :func:`drr`): the image of a shape model's instance in a
    fitting loop. Outward-oriented components are solids and add; a component oriented
    inwards inside a solid is a cavity and subtracts. No detector distortion.

    Parameters
    ----------
    mesh : Mesh or trimesh.Trimesh
        A closed surface, consistently oriented across its edges (one oriented inwards as a
        whole gives the same image), wholly in front of the view's source.
    view : View
    mu : float
        The attenuation per world unit inside the surface, ≥ 0 (``MU_WATER * (1 + HU / 1000)`` for
        a bone of ``HU`` Hounsfield units in mm, as :func:`drr` converts them); 1 gives the path
        lengths themselves.

    Returns
    -------
    (height, width) float32
        Line integrals in attenuation × world units, as :func:`drr` returns (0 where a ray
        misses the solid).

    Raises
    ------
    ValueError
        For an open or inconsistently oriented mesh, a vertex at or behind the source's
        plane, components oriented against each other (a negative path length), or a
        negative or non-finite ``mu``.
    TypeError
        For a ``view`` that is not a :class:`View`, or a ``mu`` that is not a number.

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(5, radius=20.0)
    >>> view = sa.View.from_c_arm(1000, 700, 0.5, (128, 128))
    >>> image = sa.mesh_drr(ball, view)
    >>> round(float(image[64, 64]), 1), float(image[0, 0])   # the diameter, a miss
    (40.0, 0.0)
    """
    if not isinstance(view, View):
        raise TypeError(f"Expected `view` to be a shapeatlas.View, got {type(view).__name__}")
    m = as_mesh(mesh)
    return _core.mesh_drr(m._core, view._core, check_real(mu, "mu"))


def drr(
    volume: Volume,
    view: View,
    *,
    method: str = "siddon",
    attenuation: str | None = "hu",
    labels: Volume | None = None,
    label_ids: Any = None,
    step: float | None = None,
    mu_water: float = MU_WATER,
    distortion: Any = None,
) -> NDArray[np.float32]:
    """A digitally reconstructed radiograph: the line integral of attenuation along the ray
    of every pixel, in attenuation × mm.

    Parameters
    ----------
    volume : Volume
        The CT (its origin, spacing and direction — any, flips included — are respected).
    view : View
    method : {"siddon", "trilinear"}
        Exact path lengths through constant voxels (Siddon), or trilinear samples every
        ``step`` mm (default: half the smallest spacing).
    attenuation : {"hu", None}
        ``"hu"``: values are Hounsfield units, ``μ = mu_water · max(0, 1 + HU/1000)``;
        ``None``: integrate the values as they are.
    labels : Volume, optional
        A label map on the same grid: only voxels whose label is in ``label_ids`` (default:
        any non-zero label) are rendered (e.g. one bone).
    distortion : Distortion, optional
        The C-arm's image distortion (:class:`shapeatlas.Distortion`, of the view's image
        size): the DRR is rendered in the ideal geometry and then shown as that C-arm would
        (:meth:`Distortion.distort`; NaN where the distorted image sees outside the ideal one).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> ct = sa.Volume(np.full((40, 40, 40), 1000.0, dtype=np.float32),
    ...                origin=(-19.5, -19.5, -19.5))
    >>> view = sa.View.from_c_arm(1000, 700, 1.0, (64, 64))
    >>> image = sa.drr(ct, view)
    >>> image.shape, image.dtype, bool(image[32, 32] > image[0, 0])
    ((64, 64), dtype('float32'), True)
    """
    if _check_distortion(distortion, view) is not None:
        ideal = drr(
            volume,
            view,
            method=method,
            attenuation=attenuation,
            labels=labels,
            label_ids=label_ids,
            step=step,
            mu_water=mu_water,
        )
        return np.asarray(distortion.distort(ideal), dtype=np.float32)
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    if not isinstance(view, View):
        raise TypeError(f"Expected `view` to be a shapeatlas.View, got {type(view).__name__}")
    if method not in ("siddon", "trilinear"):
        raise ShapeatlasError(f"Expected `method` to be 'siddon' or 'trilinear', got {method!r}")
    if attenuation not in ("hu", None):
        raise ShapeatlasError(f"Expected `attenuation` to be 'hu' or None, got {attenuation!r}")
    include = None
    if labels is not None:
        if not isinstance(labels, Volume):
            raise TypeError(
                f"Expected `labels` to be a shapeatlas.Volume, got {type(labels).__name__}"
            )
        if labels.shape != volume.shape:
            raise ShapeatlasError(
                f"Expected `labels` to have shape {volume.shape}, got {labels.shape}"
            )
        if not np.allclose(labels.affine, volume.affine, rtol=0, atol=1e-6 * _extent(volume)):
            raise ShapeatlasError(
                "Expected `labels` to lie on the grid of `volume` (same spacing, origin and "
                f"direction), got affine {labels.affine[:3].round(6).tolist()} against "
                f"{volume.affine[:3].round(6).tolist()}"
            )
        lab = np.asarray(labels.data)
        include = lab != 0 if label_ids is None else np.isin(lab, np.asarray(label_ids))
    elif label_ids is not None:
        raise ShapeatlasError("Expected `labels` (a label Volume) together with `label_ids`")
    st = float(np.min(volume.spacing)) / 2 if step is None else check_real(step, "step")
    if not st > 0:
        raise ShapeatlasError(f"Expected `step` to be positive, got {st}")
    data = volume._voxels()
    if include is not None:
        fortran = data.flags.f_contiguous and not data.flags.c_contiguous
        include = np.asarray(include, dtype=np.bool_, order="F" if fortran else "C")
    return _core.drr(
        data,
        volume._grid,
        view._core,
        include=include,
        method=method,
        step=st,
        mu_water=None if attenuation is None else check_real(mu_water, "mu_water"),
    )


def _extent(volume: Volume) -> float:
    """A length scale of the volume's grid (for tolerances on its geometry)."""
    return float(np.abs(volume.affine[:3]).max()) or 1.0


def _pair(a: Any, b: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x = as_array(a, "a", finite=False)
    y = as_array(b, "b", finite=False)
    if x.shape != y.shape:
        raise ShapeatlasError(f"Expected `b` to have shape {x.shape} (as `a`), got {y.shape}")
    return x, y


def ncc(a: Any, b: Any, mask: Any = None) -> float:
    """Normalized cross-correlation of two images (same shape), over ``mask`` if given.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> a = np.random.default_rng(3).random((32, 32))
    >>> round(sa.ncc(a, 2.0 * a + 1.0), 9), round(sa.ncc(a, -a), 9)
    (1.0, -1.0)
    """
    x, y = _pair(a, b)
    m = None if mask is None else np.ascontiguousarray(np.asarray(mask, dtype=bool).reshape(-1))
    return float(_core.ncc(x.reshape(-1), y.reshape(-1), m))


def gradient_correlation(a: Any, b: Any) -> float:
    """Gradient correlation (Penney et al. 1998) of two 2D images: the mean NCC of their
    horizontal and vertical gradients.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> y, x = np.mgrid[0:32, 0:32]
    >>> a = np.sin(x / 4.0) + np.cos(y / 5.0)
    >>> round(sa.gradient_correlation(a, 3.0 * a + 2.0), 9)
    1.0
    """
    x, y = _pair(a, b)
    if x.ndim != 2:
        raise ShapeatlasError(f"Expected `a` to be a 2D image, got shape {x.shape}")
    return float(_core.gradient_correlation(x, y))


def mutual_information(a: Any, b: Any, bins: int = 32, mask: Any = None) -> float:
    """Mutual information (nats) of two images from a ``bins × bins`` joint histogram.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> rng = np.random.default_rng(4)
    >>> a = rng.random((64, 64))
    >>> bool(sa.mutual_information(a, 1.0 - a) > sa.mutual_information(a, rng.random((64, 64))))
    True
    """
    x, y = _pair(a, b)
    bins = check_positive_int(bins, "bins", minimum=2)
    m = None if mask is None else np.ascontiguousarray(np.asarray(mask, dtype=bool).reshape(-1))
    return float(_core.mutual_information(x.reshape(-1), y.reshape(-1), bins, m))
