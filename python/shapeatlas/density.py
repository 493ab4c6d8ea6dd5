"""Shape + density atlases: a tetrahedral mesh of the atlas mean with Bernstein polynomial
densities (Yao 2002; Sadowsky 2008; Chintalapani 2010).

A :class:`DensityAtlas` is built from surfaces in correspondence (e.g. an :class:`Atlas`'s
``registered`` vertices), each in the coordinates of the CT it was segmented from:

1. the surfaces are aligned (generalized Procrustes) and the mean is filled with tetrahedra
   (:func:`tetrahedralize`: scipy's Delaunay of spread-out surface vertices and interior grid
   points, the tetrahedra whose centroid lies outside the surface dropped);
2. the tetrahedral mesh is carried to each shape: its surface nodes are template vertices (in
   correspondence), its interior nodes follow the thin-plate-spline warp of the surface;
3. in each carried mesh the CT is fitted, by least squares over the voxel centres inside, with
   a density ``Σ_α c_α B_α(λ)`` per tetrahedron: the Bernstein polynomials of degree ``d`` of
   the barycentric coordinates ``λ``, their control coefficients shared between neighbouring
   tetrahedra (the density is continuous) — Yao's representation;
4. a joint PCA of the aligned node positions and the density coefficients, the coefficients
   weighted by ``w`` so that both parts carry the same total variance (``density_weight=``
   sets it).

:meth:`DensityAtlas.instance_volume` renders any instance as a CT-like volume on a grid (for
:func:`shapeatlas.drr`); :meth:`DensityAtlas.predict_density` gives the expected density of a
new shape (the model conditioned on its nodes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import as_array, as_cells, as_points, check_positive_int, check_real, contiguous
from ._core import ShapeatlasError
from .mesh import Mesh, MeshLike, as_mesh
from .model import ShapeModel
from .procrustes import SimilarityTransform, generalized_procrustes, procrustes
from .rbf import ThinPlateSpline
from .spatial import farthest_point_sampling
from .volume import Volume

__all__ = [
    "TetMesh",
    "tetrahedralize",
    "DensityFit",
    "fit_density",
    "DensityAtlas",
]


def _readonly(a: Any) -> NDArray[Any]:
    b = np.array(a, copy=True)
    b.setflags(write=False)
    return b


@dataclass(frozen=True)
class TetMesh:
    """A tetrahedral mesh.

    Attributes
    ----------
    nodes : (N, 3) float64
    tets : (T, 4) int64
        Node indices of each tetrahedron.
    surface : (S,) int64
        The vertices of the surface mesh that are the first ``S`` nodes
        (``nodes[:S] == mesh.vertices[surface]``): they carry the mesh to other shapes in
        correspondence with it.
    """

    nodes: NDArray[np.float64]
    tets: NDArray[np.int64]
    surface: NDArray[np.int64]

    @property
    def volumes(self) -> NDArray[np.float64]:
        """(T,) signed volumes."""
        p = self.nodes[self.tets]
        return (
            np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
            / 6.0
        )


def _check_tets(tets: Any, n_nodes: int) -> NDArray[np.uint32]:
    return as_cells(tets, "tets", width=4, upper=n_nodes)


def tetrahedralize(mesh: MeshLike, spacing: float | None = None) -> TetMesh:
    """Fill a closed surface with tetrahedra.

    Spread-out surface vertices (farthest-point sampling, about ``spacing / 1.5`` apart) and
    the points of a ``spacing`` grid inside the surface and more than ``spacing / 3`` from it
    are triangulated (scipy's Delaunay); tetrahedra whose centroid is outside the surface
    (Delaunay fills concavities) and slivers (volume below ``spacing³ / 1000``) are dropped.

    Parameters
    ----------
    mesh : Mesh or trimesh.Trimesh
        Closed, consistently oriented.
    spacing : float, optional
        Interior node spacing (world units); default: 1/10 of the largest extent.

    Returns
    -------
    TetMesh

    Examples
    --------
    >>> import trimesh
    >>> from shapeatlas.density import tetrahedralize
    >>> ball = trimesh.creation.icosphere(2, radius=10.0)
    >>> tm = tetrahedralize(ball, spacing=4.0)
    >>> tm.tets.shape[1], bool(abs(tm.volumes.sum() - ball.volume) < 1e-6 * ball.volume)
    (4, True)
    """
    from scipy.spatial import Delaunay

    m = as_mesh(mesh)
    v = m.vertices
    ext = float(np.ptp(v, axis=0).max())
    h = ext / 10.0 if spacing is None else check_real(spacing, "spacing")
    if not h > 0:
        raise ShapeatlasError(f"Expected `spacing` to be > 0, got {h}")
    tri = v[m.faces]
    area = (
        0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    )
    n_surf = int(np.clip(area / (0.5 * (h / 1.5) ** 2), 4, len(v)))
    surface = np.sort(farthest_point_sampling(v, n_surf))
    lo, hi = v.min(axis=0), v.max(axis=0)
    axes = [np.arange(lo[d] + 0.5 * h, hi[d], h) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = grid[m.contains(grid)] if len(grid) else grid
    if len(inside):
        inside = inside[m.closest_points(inside).distance > h / 3.0]
    pts = np.concatenate([v[surface], inside])
    t = Delaunay(pts).simplices.astype(np.int64)
    p = pts[t]
    vol = (
        np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))
        / 6.0
    )
    keep = (np.abs(vol) > h**3 / 1000.0) & m.contains(p.mean(axis=1))
    t = t[keep]
    # positive orientation, unused nodes removed (surface nodes first, in order)
    neg = vol[keep] < 0
    t[neg] = t[neg][:, [0, 2, 1, 3]]
    used = np.unique(t)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    surf_used = used[used < len(surface)]
    return TetMesh(
        nodes=_readonly(pts[used]),
        tets=_readonly(remap[t]),
        surface=_readonly(surface[surf_used]),
    )


def _control_points(tets: NDArray[np.int64], degree: int) -> tuple[NDArray[np.int64], int]:
    """Global ids ``(T, m)`` of each tetrahedron's Bernstein control coefficients, shared
    between tetrahedra where they coincide (a coefficient is named by the multiset of the
    ``degree`` corners its multi-index repeats), and their count."""
    alpha = _core.bernstein_multi_indices(degree).astype(np.int64)  # (m, 4)
    t = tets.shape[0]
    m = alpha.shape[0]
    keys = np.empty((t, m, degree), dtype=np.int64)
    for j, a in enumerate(alpha):
        cols = np.repeat(np.arange(4), a)
        keys[:, j] = np.sort(tets[:, cols], axis=1)
    _, inv = np.unique(keys.reshape(-1, degree), axis=0, return_inverse=True)
    ids = inv.reshape(t, m)
    return ids, int(ids.max()) + 1


@dataclass(frozen=True)
class DensityFit:
    """A Bernstein density fitted to a volume in a tetrahedral mesh.

    Attributes
    ----------
    coefficients : (C,) float64
        The shared control coefficients (the volume's units, e.g. HU).
    rms : float
        Root-mean-square residual over the voxel centres inside the mesh.
    n_voxels : int
        Voxel centres inside the mesh.
    """

    coefficients: NDArray[np.float64]
    rms: float
    n_voxels: int


class _Layout:
    """A tetrahedral mesh's topology for one degree: its tetrahedra and control ids."""

    def __init__(self, tets: NDArray[np.int64], degree: int) -> None:
        self.tets = contiguous(tets, np.uint32)
        self.degree = degree
        self.ids, self.n_coefficients = _control_points(np.asarray(tets, np.int64), degree)

    def raster(self, grid: Volume, nodes: NDArray[np.float64], skip_degenerate: bool = True) -> Any:
        """Voxels of ``grid`` in the mesh at ``nodes``; a carried mesh may flatten a few
        tetrahedra (they then cover nothing)."""
        return _core.rasterize_tetrahedra(
            grid._grid, contiguous(nodes, np.float64), self.tets, skip_degenerate
        )

    def design(self, tet: NDArray[Any], bary: NDArray[np.float64]) -> Any:
        from scipy import sparse

        b = _core.bernstein_basis(bary, self.degree)
        cols = self.ids[tet]
        rows = np.repeat(np.arange(len(tet)), b.shape[1])
        return sparse.csr_matrix(
            (b.ravel(), (rows, cols.ravel())), shape=(len(tet), self.n_coefficients)
        )

    def evaluate(self, tet: NDArray[Any], bary: NDArray[np.float64], c: NDArray[np.float64]) -> Any:
        b = _core.bernstein_basis(bary, self.degree)
        return np.einsum("ij,ij->i", b, c[self.ids[tet]])


def _check_degree(degree: Any) -> int:
    d = check_positive_int(degree, "degree")
    if d > 3:
        raise ShapeatlasError(f"Expected `degree` to be 1, 2 or 3, got {d}")
    return d


def _voxel_values(volume: Volume, voxels: NDArray[np.uint64]) -> NDArray[np.float64]:
    idx = np.unravel_index(voxels.astype(np.int64), volume.shape)
    return np.asarray(volume.data[idx], dtype=np.float64)


def _fit(
    layout: _Layout,
    volume: Volume,
    nodes: NDArray[np.float64],
    regularization: float,
    skip_degenerate: bool = True,
) -> DensityFit:
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    vox, tet, bary = layout.raster(volume, nodes, skip_degenerate)
    if len(vox) == 0:
        raise ShapeatlasError(
            "Expected the tetrahedral mesh to cover voxel centres of `volume`, got none (is "
            "the shape in the volume's world coordinates?)"
        )
    values = _voxel_values(volume, vox)
    a = layout.design(tet, bary)
    c0 = float(values.mean())
    ata = (a.T @ a).tocsc()
    lam = regularization * float(ata.diagonal().mean())
    delta = spsolve(ata + lam * sparse.identity(ata.shape[0], format="csc"), a.T @ (values - c0))
    c = c0 + np.asarray(delta)
    r = values - a @ c
    return DensityFit(_readonly(c), float(np.sqrt(np.mean(r**2))), int(len(vox)))


def fit_density(
    volume: Volume,
    nodes: Any,
    tets: Any,
    degree: int = 2,
    regularization: float = 1e-3,
) -> DensityFit:
    """Least-squares Bernstein density of ``volume`` in a tetrahedral mesh.

    Parameters
    ----------
    volume : Volume
        The image (e.g. a CT in HU).
    nodes : (N, 3) float64
        The mesh's nodes in the volume's world coordinates.
    tets : (T, 4) int
        Tetrahedra, each of non-zero volume.
    degree : {1, 2, 3}
        Polynomial degree (1: linear between the nodes).
    regularization : float
        Ridge weight towards the mean value, relative to the normal matrix's mean diagonal
        (control coefficients no voxel constrains take the mean).

    Returns
    -------
    DensityFit

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> from shapeatlas.density import fit_density, tetrahedralize
    >>> ball = trimesh.creation.icosphere(2, radius=10.0)
    >>> tm = tetrahedralize(ball, spacing=4.0)
    >>> ct = sa.Volume(np.full((30, 30, 30), 700.0), origin=(-14.5, -14.5, -14.5))
    >>> fit = fit_density(ct, tm.nodes, tm.tets, degree=1)
    >>> bool(np.allclose(fit.coefficients, 700.0, atol=1.0))
    True
    """
    if not isinstance(volume, Volume):
        raise TypeError(f"Expected `volume` to be a shapeatlas.Volume, got {type(volume).__name__}")
    p = as_points(nodes, "nodes", dim=3, min_points=4)
    t = _check_tets(tets, p.shape[0])
    reg = check_real(regularization, "regularization")
    if reg < 0:
        raise ShapeatlasError(f"Expected `regularization` to be >= 0, got {reg}")
    return _fit(_Layout(t.astype(np.int64), _check_degree(degree)), volume, p, reg, False)


def _volumes(volumes: Any, n: int) -> list[Volume]:
    if isinstance(volumes, Volume):
        return [volumes] * n
    if isinstance(volumes, Sequence) and not isinstance(volumes, (str, bytes)):
        vs = list(volumes)
        if len(vs) != n:
            raise ShapeatlasError(
                f"Expected `volumes` to have one volume per shape ({n}), got {len(vs)}"
            )
        for i, v in enumerate(vs):
            if not isinstance(v, Volume):
                raise TypeError(
                    f"Expected `volumes[{i}]` to be a shapeatlas.Volume, got {type(v).__name__}"
                )
        return vs
    raise TypeError(
        f"Expected `volumes` to be a Volume or a sequence of them, got {type(volumes).__name__}"
    )


_DENSITY_FORMAT = "shapeatlas-density-atlas-1"


class DensityAtlas:
    """A statistical atlas of shape and density on a tetrahedral mesh. Immutable; build one
    with :meth:`build`.

    Attributes
    ----------
    tetmesh : TetMesh
        The mesh of the mean (model frame).
    faces : (F, 3) int64
        The surface's triangles.
    mean_surface : (V, 3) float64
        The mean surface (model frame).
    degree : int
    model : ShapeModel
        The joint PCA over ``[nodes (3N), w · coefficients (C)]`` (as ``(3N + C, 1)`` points).
    density_weight : float
        ``w``.
    fits : tuple of DensityFit
        Each training shape's density fit.
    poses : tuple of SimilarityTransform
        Model frame → each training shape's world coordinates.
    """

    def __init__(
        self,
        tetmesh: TetMesh,
        faces: NDArray[np.int64],
        mean_surface: NDArray[np.float64],
        degree: int,
        model: ShapeModel,
        density_weight: float,
        fits: Sequence[DensityFit],
        poses: Sequence[SimilarityTransform],
    ) -> None:
        self.tetmesh = tetmesh
        self.faces = _readonly(faces)
        self.mean_surface = _readonly(mean_surface)
        self.degree = int(degree)
        self.model = model
        self.density_weight = float(density_weight)
        self.fits = tuple(fits)
        self.poses = tuple(poses)
        self._layout = _Layout(np.asarray(tetmesh.tets), self.degree)

    def __reduce__(self) -> Any:
        return (
            DensityAtlas,
            (
                self.tetmesh,
                self.faces,
                self.mean_surface,
                self.degree,
                self.model,
                self.density_weight,
                self.fits,
                self.poses,
            ),
        )

    def __repr__(self) -> str:
        return (
            f"DensityAtlas({len(self.tetmesh.nodes)} nodes, {len(self.tetmesh.tets)} "
            f"tetrahedra, degree {self.degree}, {self.n_coefficients} coefficients, "
            f"{self.model.n_modes} modes)"
        )

    @property
    def n_coefficients(self) -> int:
        """Number of density coefficients ``C``."""
        return self._layout.n_coefficients

    @property
    def n_nodes(self) -> int:
        return len(self.tetmesh.nodes)

    @classmethod
    def build(
        cls,
        shapes: Any,
        faces: Any,
        volumes: Any,
        *,
        degree: int = 2,
        spacing: float | None = None,
        density_weight: float | None = None,
        variance_kept: float = 0.98,
        regularization: float = 1e-3,
    ) -> DensityAtlas:
        """A shape + density atlas.

        Parameters
        ----------
        shapes : (N, V, 3) array_like
            Surfaces in correspondence (e.g. ``Atlas.registered``), each in the world
            coordinates of its volume.
        faces : (F, 3) int
            Their triangles (closed).
        volumes : Volume or sequence of N Volumes
            The CT of each shape (one Volume: all shapes in the same CT).
        degree : {1, 2, 3}
            Bernstein degree.
        spacing : float, optional
            Interior node spacing of the tetrahedral mesh (default: 1/10 of the extent: a few
            voxels of a clinical CT in each tetrahedron).
        density_weight : float, optional
            ``w`` (default: equal total variance of the two parts).
        variance_kept : float
            Fraction of the joint variance the PCA keeps.
        regularization : float
            Of each density fit (:func:`fit_density`).
        """
        arr = as_array(shapes, "shapes")
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise ShapeatlasError(f"Expected `shapes` to have shape (N, V, 3), got {arr.shape}")
        n = arr.shape[0]
        if n < 2:
            raise ShapeatlasError(f"Expected `shapes` to have at least 2 shapes, got {n}")
        vols = _volumes(volumes, n)
        d = _check_degree(degree)
        reg = check_real(regularization, "regularization")
        gpa = generalized_procrustes(arr, scaling=True)
        mean = np.asarray(gpa.mean)
        surf = Mesh(mean, faces)
        tm = tetrahedralize(surf, spacing)
        layout = _Layout(np.asarray(tm.tets), d)
        fits, nodes_aligned, poses = [], [], []
        for i in range(n):
            nodes_w = _carry(tm, mean, arr[i])
            fits.append(_fit(layout, vols[i], nodes_w, reg))
            poses.append(procrustes(tm.nodes, nodes_w))  # model frame -> world
            nodes_aligned.append(poses[-1].inverse()(nodes_w))
        x_shape = np.stack(nodes_aligned).reshape(n, -1)
        x_dens = np.stack([f.coefficients for f in fits])
        if density_weight is None:
            vs = x_shape.var(axis=0).sum()
            vd = x_dens.var(axis=0).sum()
            # shapes that differ by similarities alone leave no shape variance: weight 1
            ext2 = float(np.ptp(tm.nodes, axis=0).max()) ** 2 * tm.nodes.size
            w = float(np.sqrt(vs / vd)) if vd > 0 and vs > 1e-12 * ext2 else 1.0
        else:
            w = check_real(density_weight, "density_weight")
            if not w > 0:
                raise ShapeatlasError(f"Expected `density_weight` to be > 0, got {w}")
        joint = np.concatenate([x_shape, w * x_dens], axis=1)
        model = ShapeModel.build(joint[:, :, None], variance_kept=float(variance_kept))
        return cls(tm, np.asarray(surf.faces, np.int64), mean, d, model, w, fits, poses)

    # -- files ---------------------------------------------------------------------------------

    def save(self, path: Any) -> None:
        """Write the atlas to ``path`` (``.npz``, no pickles; written atomically)."""
        from .io import write_tagged_npz

        m = self.model
        arrays: dict[str, Any] = {
            "nodes": self.tetmesh.nodes,
            "tets": self.tetmesh.tets,
            "surface": self.tetmesh.surface,
            "faces": self.faces,
            "mean_surface": self.mean_surface,
            "degree": np.array(self.degree),
            "density_weight": np.array(self.density_weight),
            "model/mean": m.mean,
            "model/basis": m.basis,
            "model/variance": m.variance,
            "model/total_variance": np.array(m.total_variance),
            "fits/coefficients": np.stack([f.coefficients for f in self.fits]),
            "fits/rms": np.array([f.rms for f in self.fits]),
            "fits/n_voxels": np.array([f.n_voxels for f in self.fits]),
            "poses": np.stack([p.matrix for p in self.poses]),
        }
        write_tagged_npz(path, _DENSITY_FORMAT, arrays)

    @classmethod
    def load(cls, path: Any) -> DensityAtlas:
        """An atlas written by :meth:`save`."""
        from .io import read_tagged_npz

        a = read_tagged_npz(path, _DENSITY_FORMAT, "DensityAtlas.save")
        model = ShapeModel(
            a["model/mean"],
            a["model/basis"],
            a["model/variance"],
            total_variance=float(a["model/total_variance"]),
        )
        fits = [
            DensityFit(_readonly(c), float(r), int(n))
            for c, r, n in zip(
                a["fits/coefficients"], a["fits/rms"], a["fits/n_voxels"], strict=True
            )
        ]
        poses = [SimilarityTransform.from_matrix(m) for m in a["poses"]]
        tm = TetMesh(
            _readonly(a["nodes"]), _readonly(a["tets"].astype(np.int64)), _readonly(a["surface"])
        )
        return cls(
            tm,
            a["faces"].astype(np.int64),
            a["mean_surface"],
            int(a["degree"]),
            model,
            float(a["density_weight"]),
            fits,
            poses,
        )

    # -- instances -----------------------------------------------------------------------------

    def _split(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k = 3 * self.n_nodes
        return x[:k].reshape(-1, 3), x[k:] / self.density_weight

    def _align(self, nodes: NDArray[np.float64]) -> NDArray[np.float64]:
        """Nodes in the model frame, aligned as the training shapes were (the inverse of the
        mean's similarity onto them: a scaled Procrustes fit is not symmetric)."""
        return procrustes(self.tetmesh.nodes, nodes).inverse()(nodes)

    def instance(self, beta: Any = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(nodes (N, 3) model frame, coefficients (C,))`` of standardized coefficients
        ``beta`` (default: the mean)."""
        return self._split(self.model.instance(beta)[:, 0])

    def project(self, nodes: Any, coefficients: Any) -> NDArray[np.float64]:
        """Standardized coefficients of a shape (its nodes, aligned to the model frame by a
        similarity first) and density."""
        p = as_points(nodes, "nodes", dim=3, n=self.n_nodes)
        c = as_array(coefficients, "coefficients").reshape(-1)
        if c.shape[0] != self.n_coefficients:
            raise ShapeatlasError(
                f"Expected `coefficients` to have shape ({self.n_coefficients},), got {c.shape}"
            )
        aligned = self._align(p)
        x = np.concatenate([aligned.ravel(), self.density_weight * c])
        return self.model.project(x[:, None])

    def nodes_for(self, surface: Any) -> NDArray[np.float64]:
        """(N, 3) the tetrahedral mesh carried onto a surface in correspondence with the
        atlas (``(V, 3)``, any coordinates): surface nodes from its vertices, interior nodes
        by the thin-plate-spline warp of the surface."""
        s = as_points(surface, "surface", dim=3, n=len(self.mean_surface))
        return _carry(self.tetmesh, self.mean_surface, s)

    def fit_density(self, volume: Volume, nodes: Any, regularization: float = 1e-3) -> DensityFit:
        """The density of ``volume`` in the atlas's mesh placed at ``nodes (N, 3)``."""
        p = as_points(nodes, "nodes", dim=3, n=self.n_nodes)
        return _fit(self._layout, volume, p, check_real(regularization, "regularization"))

    def predict_density(
        self, nodes: Any, noise_variance: float | None = None
    ) -> NDArray[np.float64]:
        """(C,) the expected density coefficients of a shape: the joint model conditioned on
        its nodes (aligned to the model frame by a similarity first).

        Parameters
        ----------
        nodes : (N, 3) float64
            E.g. :meth:`nodes_for` a new shape's surface.
        noise_variance : float, optional
            Of each node coordinate (squared world units). Default: the shape's own residual
            outside the model's span, per coordinate, times ``3N / K`` — the ``3N``
            coordinates are far from independent observations (they carry at most ``K``
            independent pieces of information), and treating them as independent makes the
            prediction follow 13 training shapes too closely (measured: worse than the mean
            density on the chest CT's vertebrae; BENCHMARKS.md).
        """
        p = as_points(nodes, "nodes", dim=3, n=self.n_nodes)
        aligned = self._align(p).ravel()
        k = 3 * self.n_nodes
        if noise_variance is None:
            basis = self.model.basis[:k] * self.model.std
            r = aligned - self.model.mean[:k, 0]
            b, *_ = np.linalg.lstsq(basis, r, rcond=None)
            resid = r - basis @ b
            nv = float(resid @ resid / k) * k / max(self.model.n_modes, 1)
            nv = max(nv, 1e-6)
        else:
            nv = check_real(noise_variance, "noise_variance")
            if not nv > 0:
                raise ShapeatlasError(f"Expected `noise_variance` to be > 0, got {nv}")
        post = self.model.posterior(aligned.reshape(-1, 1), np.arange(k), noise_variance=nv)
        return self._split(post.mean[:, 0])[1]

    def evaluate(
        self, like: Volume, nodes: Any, coefficients: Any
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(voxels (M,) flat C-order indices, values (M,))``: the density at the voxel
        centres of ``like``'s grid inside the mesh placed at ``nodes`` (world)."""
        p = as_points(nodes, "nodes", dim=3, n=self.n_nodes)
        c = as_array(coefficients, "coefficients").reshape(-1)
        if c.shape[0] != self.n_coefficients:
            raise ShapeatlasError(
                f"Expected `coefficients` to have shape ({self.n_coefficients},), got {c.shape}"
            )
        vox, tet, bary = self._layout.raster(like, p)
        return vox.astype(np.int64), self._layout.evaluate(tet, bary, c)

    def instance_volume(
        self,
        beta: Any = None,
        *,
        like: Volume,
        transform: SimilarityTransform | None = None,
        background: float = -1000.0,
    ) -> Volume:
        """An instance as a volume on ``like``'s grid (float32; ``background`` outside).

        Parameters
        ----------
        beta : (k,) array_like, optional
            Standardized coefficients (default: the mean).
        like : Volume
            The grid (e.g. a region of the CT around the bone, at its resolution).
        transform : SimilarityTransform, optional
            Model frame → ``like``'s world (e.g. ``poses[i]``); default: identity.
        background : float
            Value outside the bone (``-1000``: air in HU, what :func:`drr` makes transparent).
        """
        if not isinstance(like, Volume):
            raise TypeError(f"Expected `like` to be a shapeatlas.Volume, got {type(like).__name__}")
        nodes, c = self.instance(beta)
        if transform is not None:
            if not isinstance(transform, SimilarityTransform):
                raise TypeError(
                    "Expected `transform` to be a SimilarityTransform, got "
                    f"{type(transform).__name__}"
                )
            nodes = transform(nodes)
        vox, values = self.evaluate(like, nodes, c)
        out = np.full(like.shape, float(background), dtype=np.float32)
        out.reshape(-1)[vox] = values
        return Volume(out, like.spacing, like.origin, like.direction)


def _carry(
    tm: TetMesh, mean_surface: NDArray[np.float64], surface: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The mesh's nodes carried onto ``surface`` (in correspondence with ``mean_surface``):
    the thin-plate spline of the surface nodes, exact at them."""
    src = mean_surface[tm.surface]
    dst = surface[tm.surface]
    out = ThinPlateSpline(src, dst)(tm.nodes)
    out[: len(tm.surface)] = dst
    return out
