"""Reproducible synthetic populations (a parametric proximal femur), and CT phantoms and
X-ray noise for simulated reconstruction studies.

The femur is the smooth union of a head sphere, a neck (a truncated cone along the neck axis),
a shaft (a cylinder with rounded ends) and a greater-trochanter bulge, as an implicit
(signed-distance-like) function, following the geometric femur model of Dong et al.. The anatomical
parameters — head radius, neck length, neck–shaft angle, anteversion, shaft radius — are drawn
from normal distributions (with a common size factor), truncated at ±2.5 sd.

Meshes of a population are in correspondence by construction: a reference template (marching
cubes of the mean femur) is carried onto each instance by a blend of the per-part transforms,
then projected onto the instance's surface. All meshes are closed, consistently oriented
triangle meshes in millimetres; the shaft axis is ``+z`` (proximal), the neck points medially
towards ``+x`` and anteversion turns it towards ``+y`` (anterior).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._core import ShapeatlasError

if TYPE_CHECKING:
    from .mesh import MeshLike

__all__ = [
    "femur_scans",
    "FEMUR_PARAMETERS",
    "FemurPopulation",
    "femur_parameters",
    "femur_sdf",
    "femur_template",
    "femur_mesh",
    "femur_population",
    "ct_phantom",
    "poisson_noise",
    "LowRankPopulation",
    "CarmDistortion",
    "bead_grid",
    "bead_phantom_image",
]

#: name → (mean, standard deviation, unit): the anatomical parameter distributions.
FEMUR_PARAMETERS: dict[str, tuple[float, float, str]] = {
    "head_radius": (23.5, 2.0, "mm"),
    "neck_length": (52.0, 4.0, "mm"),
    "neck_shaft_angle": (127.0, 5.0, "deg"),
    "anteversion": (13.0, 7.0, "deg"),
    "shaft_radius": (13.5, 1.2, "mm"),
}
_SIZE_LOADING = {"head_radius": 0.8, "neck_length": 0.6, "shaft_radius": 0.7}
_SHAFT_LENGTH = 110.0  # mm below the neck junction
_SHAFT_TOP = 14.0  # mm above the neck junction
_BLEND = 7.0  # mm, smooth-union radius

Params = dict[str, float]


def femur_parameters(n: int, seed: int | None = 0) -> dict[str, NDArray[np.float64]]:
    """Draw ``n`` parameter sets.

    Parameters
    ----------
    n : int
        Number of femurs.
    seed : int, optional
        Seed (same seed, same population).

    Returns
    -------
    dict of name → (n,) float64
        Keys of :data:`FEMUR_PARAMETERS`.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> params = sa.synth.femur_parameters(3, seed=0)
    >>> all(len(v) == 3 for v in params.values())
    True
    """
    rng = np.random.default_rng(seed)
    size = np.clip(rng.standard_normal(n), -2.5, 2.5)
    out = {}
    for name, (mu, sd, _) in FEMUR_PARAMETERS.items():
        z = np.clip(rng.standard_normal(n), -2.5, 2.5)
        a = _SIZE_LOADING.get(name, 0.0)
        out[name] = mu + sd * (a * size + np.sqrt(1.0 - a * a) * z)
    return out


def _mean_params() -> Params:
    return {k: v[0] for k, v in FEMUR_PARAMETERS.items()}


@dataclass(frozen=True)
class _Geometry:
    junction: NDArray[np.float64]
    axis: NDArray[np.float64]
    head: NDArray[np.float64]
    head_radius: float
    neck_base_radius: float
    neck_radius: float
    neck_length: float
    shaft_radius: float
    troch_centre: NDArray[np.float64]
    troch_radius: float


def _geometry(p: Params) -> _Geometry:
    alpha = np.deg2rad(180.0 - p["neck_shaft_angle"])
    av = np.deg2rad(p["anteversion"])
    axis = np.array([np.sin(alpha) * np.cos(av), np.sin(alpha) * np.sin(av), np.cos(alpha)])
    rs = p["shaft_radius"]
    junction = np.array([0.25 * rs, 0.0, 0.0])
    head = junction + p["neck_length"] * axis
    return _Geometry(
        junction=junction,
        axis=axis,
        head=head,
        head_radius=p["head_radius"],
        neck_base_radius=1.05 * rs,
        neck_radius=0.62 * p["head_radius"],
        neck_length=p["neck_length"],
        shaft_radius=rs,
        troch_centre=np.array([-0.55 * rs, -0.15 * rs, _SHAFT_TOP - 0.2 * rs]),
        troch_radius=0.95 * rs,
    )


def _sd_capsule(x: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64], r: float):
    ba = b - a
    h = np.clip((x - a) @ ba / (ba @ ba), 0.0, 1.0)
    return np.linalg.norm(x - a - h[:, None] * ba, axis=1) - r


def _sd_round_cone(x, a, b, r1: float, r2: float):
    # Inigo Quilez's exact round-cone distance
    ba = b - a
    l2 = ba @ ba
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = x - a
    y = pa @ ba
    z = y - l2
    q = pa * l2 - np.outer(y, ba)
    x2 = np.einsum("ij,ij->i", q, q)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d3 = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - r1
    d1 = np.sqrt(x2 + z2) * il2 - r2
    d2 = np.sqrt(x2 + y2) * il2 - r1
    return np.where(np.sign(z) * a2 * z2 > k, d1, np.where(np.sign(y) * a2 * y2 < k, d2, d3))


def _smin(a, b, k: float):
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def _parts(g: _Geometry, x: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
    shaft = _sd_capsule(
        x,
        np.array([0.0, 0.0, -_SHAFT_LENGTH]),
        np.array([0.0, 0.0, _SHAFT_TOP - g.shaft_radius]),
        g.shaft_radius,
    )
    neck = _sd_round_cone(x, g.junction, g.head, g.neck_base_radius, g.neck_radius)
    head = np.linalg.norm(x - g.head, axis=1) - g.head_radius
    troch = np.linalg.norm(x - g.troch_centre, axis=1) - g.troch_radius
    return {"shaft": shaft, "neck": neck, "head": head, "troch": troch}


def femur_sdf(params: Params | None = None) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The implicit function of a femur: negative inside, zero on the surface.

    Parameters
    ----------
    params : dict, optional
        One value per key of :data:`FEMUR_PARAMETERS` (default: the means).

    Returns
    -------
    callable
        ``f(points (n, 3)) -> (n,)`` (a smooth union of distances, not an exact distance).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> sdf = sa.synth.femur_sdf()
    >>> verts, faces = sa.synth.femur_template(resolution=3.0)
    >>> bool(np.abs(sdf(verts)).max() < 1.0)
    True
    """
    g = _geometry(_mean_params() if params is None else _full(params))

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        p = _parts(g, x)
        d = _smin(p["shaft"], p["troch"], _BLEND)
        d = _smin(d, p["neck"], _BLEND)
        return _smin(d, p["head"], 0.5 * _BLEND)

    return f


def _full(params: Params) -> Params:
    missing = set(FEMUR_PARAMETERS) - set(params)
    if missing:
        raise ShapeatlasError(
            f"Expected `params` to give {sorted(FEMUR_PARAMETERS)}, missing {sorted(missing)}"
        )
    return {k: float(params[k]) for k in FEMUR_PARAMETERS}


def _marching_cubes(f, lo, hi, spacing: float, offset: NDArray[np.float64] | None = None):
    from skimage.measure import marching_cubes

    lo = np.asarray(lo, dtype=np.float64)
    if offset is not None:
        lo = lo + offset
    shape = np.ceil((np.asarray(hi) - lo) / spacing).astype(int) + 1
    axes = [lo[i] + spacing * np.arange(shape[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    vol = -f(grid).reshape(shape)  # positive inside
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(spacing,) * 3)
    verts = verts + lo
    faces = faces.astype(np.int64)
    # outward orientation: the signed volume must be positive
    v0, v1, v2 = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def _bounds(g: _Geometry, margin: float = 6.0):
    lo = np.minimum(
        [-g.shaft_radius, -g.shaft_radius, -_SHAFT_LENGTH - g.shaft_radius],
        g.head - g.head_radius,
    )
    lo = np.minimum(lo, g.troch_centre - g.troch_radius)
    hi = np.maximum([g.shaft_radius, g.shaft_radius, _SHAFT_TOP], g.head + g.head_radius)
    return lo - margin, hi + margin


def femur_template(
    resolution: float = 2.0, params: Params | None = None, offset: Any = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """A femur surface by marching cubes of its implicit function.

    Parameters
    ----------
    resolution : float
        Grid spacing in mm (smaller: more triangles; 2 mm gives about 5,000 vertices).
    params : dict, optional
        Femur parameters (default: the means).
    offset : (3,) array_like, optional
        Shift of the sampling grid (different offsets give different tessellations).

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        Closed, outward-oriented.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> verts, faces = sa.synth.femur_template(resolution=3.0)
    >>> verts.shape[1], faces.shape[1], bool(len(faces) > 1000)
    (3, 3, True)
    """
    if not (np.isfinite(resolution) and resolution > 0):
        raise ShapeatlasError(
            f"Expected `resolution` to be a positive number of mm, got {resolution}"
        )
    p = _mean_params() if params is None else _full(params)
    g = _geometry(p)
    lo, hi = _bounds(g)
    off = None if offset is None else np.asarray(offset, dtype=np.float64).reshape(3)
    f = femur_sdf(p)
    verts, faces = _marching_cubes(f, lo, hi, float(resolution), off)
    return _relax(f, verts, faces), faces


def _project(f, x: NDArray[np.float64], iterations: int) -> NDArray[np.float64]:
    """Newton steps onto the zero level set of ``f``."""
    for _ in range(iterations):
        val = f(x)
        grad = _gradient(f, x)
        x = x - (val / np.maximum(np.einsum("ij,ij->i", grad, grad), 1e-12))[:, None] * grad
    return x


def _relax(f, verts, faces, iterations: int = 12, step: float = 0.5):
    """Tangential Laplacian smoothing, re-projected onto the surface: evens out the slivers
    that marching cubes leaves, without moving the surface."""
    import scipy.sparse as sp

    n = verts.shape[0]
    i = np.concatenate(
        [faces[:, 0], faces[:, 1], faces[:, 2], faces[:, 1], faces[:, 2], faces[:, 0]]
    )
    j = np.concatenate(
        [faces[:, 1], faces[:, 2], faces[:, 0], faces[:, 0], faces[:, 1], faces[:, 2]]
    )
    adj = sp.csr_matrix((np.ones(i.size), (i, j)), shape=(n, n))
    adj.data[:] = 1.0
    deg = np.asarray(adj.sum(axis=1)).ravel()
    x = verts.copy()
    for _ in range(iterations):
        g = _gradient(f, x)
        g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
        lap = adj @ x / deg[:, None] - x
        lap -= np.einsum("ij,ij->i", lap, g)[:, None] * g
        x = _project(f, x + step * lap, 3)
    return _project(f, x, 4)


def _rotation_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    v = np.cross(a, b)
    c = float(a @ b)
    s = np.linalg.norm(v)
    if s < 1e-12:
        return np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * ((1 - c) / (s * s))


def _gradient(f, x: NDArray[np.float64], h: float = 1e-4) -> NDArray[np.float64]:
    g = np.empty_like(x)
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        g[:, d] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def femur_mesh(
    params: Params,
    template: tuple[NDArray[np.float64], NDArray[np.int64]] | None = None,
    *,
    iterations: int = 8,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The femur with ``params``, tessellated like ``template`` (vertex i ↔ vertex i).

    Parameters
    ----------
    params : dict
        One value per key of :data:`FEMUR_PARAMETERS`.
    template : (vertices, faces), optional
        A mesh of the *mean* femur (default: ``femur_template()``).
    iterations : int
        Newton steps projecting the carried vertices onto the surface.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
        The template's faces.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> template = sa.synth.femur_template(resolution=3.0)
    >>> params = {k: v[0] for k, v in sa.synth.femur_parameters(1, seed=2).items()}
    >>> verts, faces = sa.synth.femur_mesh(params, template)
    >>> verts.shape == template[0].shape, bool((faces == template[1]).all())
    (True, True)
    """
    p = _full(params)
    ref = _geometry(_mean_params())
    g = _geometry(p)
    tv, tf = femur_template() if template is None else template
    x = np.asarray(tv, dtype=np.float64)
    parts = _parts(ref, x)
    names = ["shaft", "neck", "head", "troch"]
    d = np.stack([parts[k] for k in names], axis=1)
    tau = 2.0
    w = np.exp(-(d - d.min(axis=1, keepdims=True)) / tau)
    w /= w.sum(axis=1, keepdims=True)

    s_xy = g.shaft_radius / ref.shaft_radius
    shaft_map = x * np.array([s_xy, s_xy, 1.0])
    troch_map = g.troch_centre + (x - ref.troch_centre) * s_xy
    rot = _rotation_between(ref.axis, g.axis)
    rel = x - ref.junction
    axial = rel @ ref.axis
    radial = rel - np.outer(axial, ref.axis)
    s_ax = g.neck_length / ref.neck_length
    s_rad = g.neck_radius / ref.neck_radius
    neck_map = g.junction + (np.outer(axial * s_ax, ref.axis) + radial * s_rad) @ rot.T
    head_map = g.head + ((x - ref.head) * (g.head_radius / ref.head_radius)) @ rot.T
    maps = np.stack([shaft_map, neck_map, head_map, troch_map], axis=1)
    y = np.einsum("nk,nkd->nd", w, maps)

    y = _project(femur_sdf(p), y, iterations)
    return y, np.asarray(tf, dtype=np.int64)


@dataclass(frozen=True)
class FemurPopulation:
    """A synthetic femur population.

    Attributes
    ----------
    vertices : (N, V, 3) float64
        The meshes' vertices, in correspondence (vertex i is the same point on every femur).
    faces : (F, 3) int64
        The shared triangles.
    parameters : dict of name → (N,) float64
        The anatomical parameters of each femur.
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    parameters: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def meshes(self) -> list[Any]:
        """The femurs as ``trimesh.Trimesh`` objects."""
        import trimesh

        return [trimesh.Trimesh(v, self.faces, process=False) for v in self.vertices]


def femur_population(n: int = 20, seed: int | None = 0, resolution: float = 2.0) -> FemurPopulation:
    """A reproducible population of ``n`` proximal femurs in correspondence.

    Parameters
    ----------
    n : int
        Number of femurs.
    seed : int, optional
        Seed of the parameter draw.
    resolution : float
        Template grid spacing in mm.

    Returns
    -------
    FemurPopulation

    Examples
    --------
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(5, seed=1)
    >>> len(pop.meshes), pop.meshes[0].vertices.shape == pop.meshes[4].vertices.shape
    (5, True)
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ShapeatlasError(f"Expected `n` to be a positive integer, got {n!r}")
    params = femur_parameters(int(n), seed)
    template = femur_template(resolution)
    verts = np.stack(
        [
            femur_mesh({k: float(v[i]) for k, v in params.items()}, template)[0]
            for i in range(int(n))
        ]
    )
    return FemurPopulation(verts, template[1], params)


def femur_scans(
    n: int = 16, seed: int | None = 0, resolution: tuple[float, float] = (1.6, 2.4)
) -> tuple[list[Any], dict[str, NDArray[np.float64]]]:
    """``n`` synthetic femurs each with its own tessellation (NOT in correspondence), as a
    segmentation pipeline would give them: marching cubes of each femur's implicit surface on
    its own grid (spacing drawn in ``resolution`` mm, random offset).

    Returns
    -------
    meshes : list of trimesh.Trimesh
    parameters : dict of name → (n,) float64

    Examples
    --------
    >>> import shapeatlas as sa
    >>> scans, truth = sa.synth.femur_scans(3, seed=0)
    >>> len(scans), len({len(m.vertices) for m in scans}) > 1
    (3, True)
    """
    import trimesh

    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ShapeatlasError(f"Expected `n` to be a positive integer, got {n!r}")
    params = femur_parameters(int(n), seed)
    rng = np.random.default_rng(None if seed is None else seed + 1)
    meshes = []
    for i in range(int(n)):
        p = {k: float(v[i]) for k, v in params.items()}
        h = float(rng.uniform(*resolution))
        v, f = femur_template(h, params=p, offset=rng.uniform(0, h, 3))
        meshes.append(trimesh.Trimesh(v, f, process=False))
    return meshes, params


def _turned_femur_scan(
    seed: int, degrees: float = 15.0, shift: float = 8.0
) -> tuple[Any, Any, dict]:
    """One femur scan (:func:`femur_scans`, seed ``100 + seed``) turned about its centroid by
    a random rotation of up to ``degrees`` and moved by up to ``shift`` mm per axis; returns
    the moved :class:`shapeatlas.Mesh`, the scan's centroid before the move, and its true
    primitives after it (``head`` centre, ``head_radius``, ``neck`` and ``shaft`` axes,
    ``neck_shaft_angle``), for the tests and benchmarks of :mod:`shapeatlas.primitives`."""
    from scipy.spatial.transform import Rotation

    from .mesh import Mesh

    scans, params = femur_scans(1, seed=100 + seed)
    p = {k: float(v[0]) for k, v in params.items()}
    geo = _geometry(p)
    rng = np.random.default_rng(seed)
    axis = rng.standard_normal(3)
    angle = np.deg2rad(rng.uniform(0.0, degrees))
    rot = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    move = rng.uniform(-shift, shift, 3)
    v = scans[0].vertices
    centre = v.mean(axis=0)
    moved = Mesh((v - centre) @ rot.T + centre + move, scans[0].faces)
    truth = {
        "head": (geo.head - centre) @ rot.T + centre + move,
        "head_radius": geo.head_radius,
        "neck": rot @ geo.axis,
        "shaft": rot @ np.array([0.0, 0.0, -1.0]),
        "neck_shaft_angle": p["neck_shaft_angle"],
    }
    return moved, centre, truth


def ct_phantom(
    mesh: MeshLike,
    *,
    spacing: float = 0.5,
    margin: float = 20.0,
    cortical_hu: float = 1200.0,
    cancellous_hu: float = 250.0,
    shell: float = 1.0,
    tissue_hu: float = 40.0,
    into: Any = None,
) -> Any:
    """A CT-like volume of a bone surface: a cortical shell and cancellous interior in a box of
    soft tissue — the phantom of simulated X-ray studies — or placed inside a real CT.

    Parameters
    ----------
    mesh : Mesh or trimesh.Trimesh
        A closed bone surface (mm).
    spacing : float
        Isotropic voxel size (mm).
    margin : float
        Soft tissue around the bone's bounding box (mm).
    cortical_hu, cancellous_hu, tissue_hu : float
        Hounsfield units of the shell (the voxels within ``shell`` mm inside the surface), of
        the bone inside it, and of the surroundings.
    shell : float
        Cortical thickness (mm).
    into : Volume, optional
        A CT (HU) to place the bone in, on its own grid (``spacing``, ``margin`` and
        ``tissue_hu`` are then not used): the voxels inside the surface take the bone's values,
        the others keep the CT's — the clutter of real anatomy around a known shape.

    Returns
    -------
    Volume
        float32 HU: axis-aligned, or on the grid of ``into``.

    Examples
    --------
    >>> import trimesh
    >>> import shapeatlas as sa
    >>> ct = sa.synth.ct_phantom(trimesh.creation.icosphere(3, radius=10.0), spacing=1.0)
    >>> ct.shape, float(ct.data.max())
    ((61, 61, 61), 1200.0)
    """
    from .mesh import as_mesh
    from .volume import Volume

    m = as_mesh(mesh)
    for name, value in (("spacing", spacing), ("margin", margin), ("shell", shell)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"Expected `{name}` to be a real number, got {type(value).__name__}")
    if not (spacing > 0 and margin >= 0 and shell >= 0):
        raise ShapeatlasError(
            f"Expected `spacing` > 0, `margin` >= 0 and `shell` >= 0, got {spacing}, {margin}, "
            f"{shell}"
        )
    if into is not None:
        if not isinstance(into, Volume):
            raise TypeError(f"Expected `into` to be a shapeatlas.Volume, got {type(into).__name__}")
        # the bone's index box in the CT, then the signed distance there only
        corners = np.array(
            [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64
        )
        box = m.vertices.min(axis=0) + corners * np.ptp(m.vertices, axis=0)
        idx = into.world_to_index(box)
        lo_i = np.maximum(np.floor(idx.min(axis=0)).astype(int) - 1, 0)
        hi_i = np.minimum(np.ceil(idx.max(axis=0)).astype(int) + 2, np.array(into.shape))
        if np.any(hi_i <= lo_i):
            raise ShapeatlasError("Expected the mesh to lie inside `into`'s grid, got no overlap")
        sub = np.indices(tuple(hi_i - lo_i)).reshape(3, -1).T + lo_i
        sd = m.signed_distance(into.index_to_world(sub.astype(np.float64)))
        out = np.array(
            into.data, dtype=np.float32, order="F" if into.data.flags.f_contiguous else "C"
        )
        region = out[lo_i[0] : hi_i[0], lo_i[1] : hi_i[1], lo_i[2] : hi_i[2]]
        sdr = sd.reshape(region.shape)
        region[sdr <= 0] = cancellous_hu
        region[(sdr <= 0) & (sdr > -shell)] = cortical_hu
        return into.with_data(out)
    lo = m.vertices.min(axis=0) - margin
    hi = m.vertices.max(axis=0) + margin
    shape = tuple(int(np.ceil((h - lo_) / spacing)) + 1 for lo_, h in zip(lo, hi, strict=True))
    from scipy import ndimage

    from .volume import voxelize

    grid = Volume(np.zeros(shape, dtype=np.float32), spacing, lo)
    inside = np.asarray(voxelize(m, grid).data, dtype=bool)
    # the exact distance only where the shell can be: an inside voxel centre within `shell`
    # of the surface is within `shell` + 2 voxels of an outside voxel centre
    edt = ndimage.distance_transform_edt(inside) * spacing
    band = np.nonzero(inside & (edt <= shell + 2.0 * spacing))
    hu = np.full(shape, tissue_hu, dtype=np.float32)
    hu[inside] = cancellous_hu
    if band[0].size:
        centres = grid.index_to_world(np.stack(band, axis=1).astype(np.float64))
        near = m.closest_points(centres).distance < shell
        hu[tuple(b[near] for b in band)] = cortical_hu
    return Volume(hu, spacing, lo)


def poisson_noise(line_integrals: Any, photons: float = 1e4, seed: int | None = 0) -> Any:
    """A DRR (line integrals of attenuation) with the quantum noise of an X-ray exposure:
    ``I ~ Poisson(photons · e^{−L})`` per pixel, returned as ``−log(I / photons)`` (zero
    counts clipped to one).

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> img = sa.synth.poisson_noise(np.full((64, 64), 2.0), photons=1e5, seed=1)
    >>> bool(abs(img.mean() - 2.0) < 0.01)
    True
    """
    line = np.asarray(line_integrals, dtype=np.float64)
    if not np.isfinite(line).all():
        raise ShapeatlasError("Expected `line_integrals` to be finite")
    if not photons > 0:
        raise ShapeatlasError(f"Expected `photons` to be positive, got {photons}")
    rng = np.random.default_rng(seed)
    counts = rng.poisson(photons * np.exp(-line)).astype(np.float64)
    return -np.log(np.maximum(counts, 1.0) / photons)


class LowRankPopulation:
    """A reproducible population of ``K``-mode Gaussian shapes with isotropic noise, made one
    shape at a time (for cohorts too large to hold: pass :meth:`shapes` to
    :meth:`shapeatlas.ShapeModel.build`).

    Shape ``i`` is ``mean + modes @ (sqrt(variance) * z_i) + noise_std * e_i`` with ``z_i``,
    ``e_i`` standard normal, seeded by ``seed`` and ``i``.

    Parameters
    ----------
    n_vertices : int
        Points per shape (3D).
    n_modes : int
        ``K``, the generating modes: orthonormal ``(3 V, K)``, variances ``100 / (k + 1)²``.
    noise_std : float
        Standard deviation of the per-coordinate noise.
    seed : int
    """

    def __init__(
        self, n_vertices: int, n_modes: int = 10, noise_std: float = 0.01, seed: int = 5
    ) -> None:
        rng = np.random.default_rng(seed)
        self.n_vertices = int(n_vertices)
        self.modes = np.linalg.qr(rng.normal(size=(3 * self.n_vertices, n_modes)))[0]
        self.variance = 100.0 / (1 + np.arange(n_modes)) ** 2
        self.mean = rng.normal(size=3 * self.n_vertices) * 10
        self.noise_std = float(noise_std)
        self._seed = int(seed)

    def shape(self, i: int) -> NDArray[np.float64]:
        """Shape ``i``, ``(V, 3)``."""
        r = np.random.default_rng([self._seed, i])
        z = r.normal(size=len(self.variance))
        e = r.normal(size=3 * self.n_vertices)
        return (self.mean + self.modes @ (np.sqrt(self.variance) * z) + self.noise_std * e).reshape(
            self.n_vertices, 3
        )

    def shapes(self, n: int, start: int = 0) -> Iterator[NDArray[np.float64]]:
        """Shapes ``start .. start + n - 1``, one at a time."""
        return (self.shape(i) for i in range(start, start + n))


class CarmDistortion:
    """A simulated C-arm image intensifier's distortion at the propeller angle ``angle``
    (degrees), for tests and benchmarks: a pincushion (radial, fixed), an S-distortion (a
    rotation growing with the radius, from the Earth's field: its strength goes with the
    angle) and a sag of the image centre (gravity on the intensifier, turning with the angle).
    The default amplitudes give about 2.1 mm mean and 4.9 mm maximum displacement over a
    512² image of 0.5 mm pixels (the seed's C-arm: 2.14 and 4.60 mm).

    ``forward(ideal (N, 2)) → distorted (N, 2)`` in pixels ``(u, v)``; ``inverse`` by
    fixed-point iteration.
    """

    def __init__(
        self,
        angle: float,
        shape: tuple[int, int] = (512, 512),
        *,
        pincushion: float = 4.0,
        s_strength: float = 0.7,
        sag: float = 5.0,
    ) -> None:
        self.shape = shape
        t = np.deg2rad(angle)
        self._k = pincushion  # pixels of radial displacement at the corner
        self._phi = np.deg2rad(s_strength) * np.cos(t + 0.4)  # rotation at the corner, rad
        self._shift = sag * np.array([np.sin(t), 0.6 * np.cos(2 * t)])  # pixels

    def forward(self, ideal: Any) -> NDArray[np.float64]:
        p = np.asarray(ideal, dtype=np.float64)
        h, w = self.shape
        c = np.array([(w - 1) / 2, (h - 1) / 2])
        big_r = float(np.hypot(*c))
        d = p - c
        r = np.linalg.norm(d, axis=1, keepdims=True) / big_r
        d = d * (1 + self._k / big_r * r**2)
        a = self._phi * r[:, 0] ** 2
        rot = np.stack(
            [d[:, 0] * np.cos(a) - d[:, 1] * np.sin(a), d[:, 0] * np.sin(a) + d[:, 1] * np.cos(a)],
            1,
        )
        return c + rot + self._shift

    def inverse(self, distorted: Any, iterations: int = 30) -> NDArray[np.float64]:
        q = np.asarray(distorted, dtype=np.float64)
        x = q.copy()
        for _ in range(iterations):
            x = x - (self.forward(x) - q)
        return x


def bead_grid(
    shape: tuple[int, int] = (512, 512), n: int = 16, margin: float = 24.0
) -> NDArray[np.float64]:
    """(n², 2) the ideal pixel positions ``(u, v)`` of an ``n × n`` calibration bead grid
    spanning the image inside ``margin`` pixels.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> beads = sa.synth.bead_grid((256, 256), n=8)
    >>> beads.shape, bool(beads.min() >= 0 and beads.max() < 256)
    ((64, 2), True)
    """
    h, w = shape
    u = np.linspace(margin, w - 1 - margin, n)
    v = np.linspace(margin, h - 1 - margin, n)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu.ravel(), vv.ravel()], axis=1)


def bead_phantom_image(
    beads: Any,
    shape: tuple[int, int] = (512, 512),
    *,
    radius: float = 2.5,
    noise: float = 0.02,
    seed: int | None = 0,
) -> NDArray[np.float64]:
    """An X-ray of a bead phantom: dark discs (radio-opaque steel beads, soft-edged, of
    ``radius`` pixels) at the pixel positions ``beads (N, 2)`` on a bright background, with
    seeded Gaussian noise of ``noise`` (the background is 1).

    Examples
    --------
    >>> import shapeatlas as sa
    >>> beads = sa.synth.bead_grid((128, 128), n=4)
    >>> image = sa.synth.bead_phantom_image(beads, (128, 128), noise=0.0)
    >>> u, v = beads[0].round().astype(int)
    >>> image.shape, bool(image[v, u] < image[0, 0])
    ((128, 128), True)
    """
    h, w = shape
    img = np.ones(shape)
    v, u = np.indices(shape, dtype=np.float64)
    for bu, bv in np.asarray(beads, dtype=np.float64):
        r0, r1 = int(max(bv - 3 * radius, 0)), int(min(bv + 3 * radius + 1, h))
        c0, c1 = int(max(bu - 3 * radius, 0)), int(min(bu + 3 * radius + 1, w))
        d = np.hypot(u[r0:r1, c0:c1] - bu, v[r0:r1, c0:c1] - bv)
        img[r0:r1, c0:c1] -= 0.6 / (1 + np.exp((d - radius) / 0.5))
    return img + np.random.default_rng(seed).normal(scale=noise, size=shape)
