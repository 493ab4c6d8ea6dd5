"""Atlas construction: a template registered to every training shape, the corresponded shapes
aligned (generalized Procrustes) and analysed (PCA), and the mean becoming the template of the
next iteration (bootstrapping, Chintalapani et al. 2007).

Per shape: similarity alignment from landmarks (ICP when there are none) → a thin-plate spline
from the landmarks as the initial deformation → :func:`~shapeatlas.nonrigid_icp`. Shapes
register independently, in parallel by default (a thread pool: the work runs in Rust with the
GIL released); ``map=`` takes any executor's ``map`` — a process pool's, a Dask or Ray
client's — for cohorts that outgrow one machine. A shape that fails is
reported by name and left out; the others go on.
"""

from __future__ import annotations

import logging
import os
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._checks import as_points, check_positive_int, is_mesh_like
from ._core import ShapeatlasError
from .mesh import Mesh, MeshLike, as_mesh
from .model import ShapeModel
from .procrustes import generalized_procrustes, procrustes

logger = logging.getLogger("shapeatlas")

__all__ = ["Atlas", "RegistrationReport", "build_atlas", "register_template"]


@dataclass
class RegistrationReport:
    """How the template fitted one training shape."""

    name: str
    ok: bool
    error: str | None = None
    mean_distance: float = float("nan")
    """Mean distance of the fitted template's vertices to the shape's surface (mm)."""
    reverse_distance: float = float("nan")
    """Mean distance of the shape's vertices to the fitted template's surface (mm)."""
    hausdorff: float = float("nan")
    """Largest of both directions' distances (mm)."""
    landmark_error: float = float("nan")
    """Mean distance of the fitted template's landmarks to the shape's landmarks (mm)."""
    seconds: float = 0.0
    iteration: int = 0

    @property
    def surface_distance(self) -> float:
        """Symmetric mean surface distance (mm)."""
        return 0.5 * (self.mean_distance + self.reverse_distance)


def _load_mesh(obj: Any, name: str) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    if isinstance(obj, (str, Path)):
        from .io import read_mesh

        m = read_mesh(obj)
        return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    mm = as_mesh(obj, name)
    return np.array(mm.vertices), np.array(mm.faces)


def _load_landmarks(
    obj: Any, name: str
) -> tuple[list[str] | None, NDArray[np.float64] | NDArray[np.int64]]:
    """Landmark names (None when they carry none: arrays, or files with default ids) and
    points ``(L, 3)`` or vertex indices ``(L,)``."""
    if isinstance(obj, (str, Path)):
        from .io import read_landmarks

        names, pts = read_landmarks(obj)
        default = [str(i) for i in range(len(pts))]
        return (None if names == default else names), pts
    a = np.asarray(obj)
    if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
        return None, a.astype(np.int64)
    return None, as_points(a, name, dim=3)


def _match_landmark_names(
    template_names: list[str] | None, names: list[str] | None, pts: Any, where: str
) -> Any:
    """The shape's landmarks in the template's order (by name, when both have names)."""
    if template_names is None or names is None:
        return pts
    if sorted(template_names) != sorted(names) or len(set(names)) != len(names):
        missing = sorted(set(template_names) - set(names))
        extra = sorted(set(names) - set(template_names))
        raise ShapeatlasError(
            f"Expected the landmarks of {where} to be named as the template's "
            f"({', '.join(template_names)}), got {', '.join(names)}"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(extra)}" if extra else "")
        )
    order = [names.index(n) for n in template_names]
    return np.asarray(pts)[order]


def register_template(
    template: MeshLike | str | os.PathLike[str],
    target: MeshLike | str | os.PathLike[str],
    template_landmarks: Any = None,
    target_landmarks: Any = None,
    *,
    name: str = "shape",
    nonrigid_options: dict[str, Any] | None = None,
    iteration: int = 0,
) -> tuple[NDArray[np.float64] | None, RegistrationReport]:
    """Fit ``template`` to ``target``: similarity from landmarks (or ICP), TPS initialization
    from the landmarks, non-rigid ICP. Returns the fitted vertices ``(V, 3)`` in the target's
    coordinates (None on failure) and the report; never raises for a failed fit.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> template = trimesh.creation.icosphere(3, radius=10.0)
    >>> target = template.copy()
    >>> target.vertices *= [1.2, 1.0, 0.8]
    >>> fitted, report = sa.register_template(template, target)
    >>> fitted.shape, bool(report.mean_distance < 0.1), report.error
    ((642, 3), True, None)
    """
    t0 = time.perf_counter()
    try:
        tv, tf = _load_mesh(template, "template")
        gv, gf = _load_mesh(target, "target")
        tmpl = Mesh(tv, tf)
        tgt = Mesh(gv, gf)
        lv = None
        lp = None
        if (template_landmarks is None) != (target_landmarks is None):
            raise ShapeatlasError(
                "Expected both `template_landmarks` and `target_landmarks`, or neither"
            )
        if template_landmarks is not None and target_landmarks is not None:
            tl = np.asarray(template_landmarks)
            if tl.ndim == 1:
                lv = tl.astype(np.int64)
            else:
                from .registration import _landmark_vertices

                lv = _landmark_vertices(tmpl, tl).astype(np.int64)
            lp = as_points(target_landmarks, "landmarks", dim=3)
            if len(lp) != len(lv):
                raise ShapeatlasError(
                    f"Expected {len(lv)} landmarks for {name!r} (as many as the template's), "
                    f"got {len(lp)}"
                )
        from .rbf import ThinPlateSpline
        from .registration import icp, nonrigid_icp

        if lv is not None and lp is not None and len(lv) >= 3:
            sim = procrustes(tv[lv], lp, scaling=True)
            moved = sim.apply(tv)
            if len(lv) >= 5:
                moved = ThinPlateSpline(moved[lv], lp)(moved)
        else:
            # no landmarks: centroids, then similarity ICP
            shift = gv.mean(axis=0) - tv.mean(axis=0)
            from .procrustes import SimilarityTransform

            init = SimilarityTransform(np.eye(3), 1.0, shift)
            sim, _ = icp(tv, tgt, init=init, scaling=True, max_iterations=100)
            moved = sim.apply(tv)
        opts = dict(nonrigid_options or {})
        fitted = nonrigid_icp(
            Mesh(moved, tf),
            tgt,
            None if lv is None else lv,
            None if lv is None else lp,
            align=False,
            **opts,
        ).vertices
        fm = Mesh(fitted, tf)
        d1 = tgt.closest_points(fitted).distance
        d2 = fm.closest_points(gv).distance
        lm_err = (
            float(np.linalg.norm(fitted[lv] - lp, axis=1).mean())
            if lv is not None and lp is not None
            else float("nan")
        )
        rep = RegistrationReport(
            name=name,
            ok=True,
            mean_distance=float(d1.mean()),
            reverse_distance=float(d2.mean()),
            hausdorff=float(max(d1.max(), d2.max())),
            landmark_error=lm_err,
            seconds=time.perf_counter() - t0,
            iteration=iteration,
        )
        return fitted, rep
    except Exception as exc:  # a failed shape is reported, the cohort goes on
        msg = f"{type(exc).__name__}: {exc}"
        if not isinstance(exc, (ValueError, TypeError)):
            msg += "\n" + traceback.format_exc(limit=3)
        return None, RegistrationReport(
            name=name, ok=False, error=msg, seconds=time.perf_counter() - t0, iteration=iteration
        )


def _register_job(job: tuple[Any, ...]) -> tuple[NDArray[np.float64] | None, RegistrationReport]:
    tmpl, target, tl, gl, name, opts, it = job
    return register_template(tmpl, target, tl, gl, name=name, nonrigid_options=opts, iteration=it)


def _default_map(n_jobs: int) -> tuple[Callable[..., Iterable[Any]], Any]:
    """A thread pool over the machine's cores: the registration runs in Rust with the GIL
    released, so threads register shapes in parallel without pickling meshes or re-importing
    the caller's script (which a process pool started with "spawn" would do). For a process
    pool or a cluster, pass its ``map``."""
    try:
        cores = len(os.sched_getaffinity(0))  # the cores this process may use (cgroups, taskset)
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    workers = min(n_jobs, cores)
    if workers <= 1:
        return map, None
    import concurrent.futures

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=workers)
    return pool.map, pool


class Atlas(ShapeModel):
    """A statistical shape atlas: a :class:`ShapeModel` of the template's faces, with the
    registration results.

    Attributes
    ----------
    registered : (N, V, 3) float64
        The template fitted to each training shape, in that shape's own coordinates.
    aligned : (N, V, 3) float64
        The same after generalized Procrustes alignment (the model's frame).
    names : list of str
        The training shapes that registered (in order).
    report : list of RegistrationReport
        Every shape's last registration, failures included.
    landmark_vertices : (L,) int64 or None
        The template's landmarks as vertex indices.
    """

    __slots__ = ("registered", "aligned", "names", "report", "landmark_vertices")

    def _post_init(self) -> None:
        empty = np.zeros((0, *self.mean.shape))
        self._attach(empty, empty, [], [], None)

    def _attach(
        self,
        registered: Any,
        aligned: Any,
        names: list[str],
        report: list[RegistrationReport],
        lv: Any,
    ) -> None:
        self.registered = np.asarray(registered)
        self.aligned = np.asarray(aligned)
        self.names = list(names)
        self.report = list(report)
        self.landmark_vertices = None if lv is None else np.asarray(lv, dtype=np.int64)

    def _extra_state(self) -> dict[str, Any]:
        return {**super()._extra_state(), **{k: getattr(self, k) for k in Atlas.__slots__}}

    def __repr__(self) -> str:
        return "Atlas" + super().__repr__()[len("ShapeModel") :] + f", {len(self.names)} shapes"

    @property
    def failures(self) -> list[RegistrationReport]:
        """Reports of the shapes that failed to register."""
        return [r for r in self.report if not r.ok]

    def save(self, path: Any) -> None:
        """Write the atlas (a Statismo-compatible model plus the registration results)."""
        import json

        from .io import save_model

        extras: dict[str, Any] = {
            "registered": self.registered,
            "aligned": self.aligned,
            "names": json.dumps(self.names),
            "report": json.dumps([asdict(r) for r in self.report]),
        }
        if self.landmark_vertices is not None:
            extras["landmark_vertices"] = self.landmark_vertices
        save_model(self, path, extras)

    @classmethod
    def load(cls, path: Any, group: str | None = None) -> Atlas:
        """Read an atlas written by :meth:`save` (a plain model file gives an atlas without
        registration results; ``group`` as in :meth:`ShapeModel.load`)."""
        import json

        from .io import load_model_arrays

        a, extras = load_model_arrays(path, group)
        atlas = cls._from_arrays(a)
        try:
            names = (
                [str(n) for n in json.loads(_text(extras["names"]))] if "names" in extras else []
            )
            report = (
                [RegistrationReport(**r) for r in json.loads(_text(extras["report"]))]
                if "report" in extras
                else []
            )
        except (ValueError, TypeError) as exc:
            raise ShapeatlasError(
                f"Cannot load an atlas from {str(path)!r}: its names / registration report are "
                f"damaged ({type(exc).__name__}: {exc})"
            ) from None
        atlas._attach(
            extras.get("registered", np.zeros((0, *a["mean"].shape))),
            extras.get("aligned", np.zeros((0, *a["mean"].shape))),
            names,
            report,
            extras.get("landmark_vertices"),
        )
        return atlas


def _text(value: Any) -> str:
    """A string stored in a model file (str, bytes, or a 0-d array of either)."""
    v = value.item() if isinstance(value, np.ndarray) else value
    return v.decode() if isinstance(v, bytes) else str(v)


def _progress_bar(total: int, label: str, enabled: bool | None) -> Any:
    """A ``tqdm`` bar on stderr (``enabled=None``: only when stderr is a terminal)."""
    from tqdm.auto import tqdm

    on = sys.stderr.isatty() if enabled is None else bool(enabled)
    return tqdm(total=total, desc=label, disable=not on, file=sys.stderr, leave=True)


def _check_sizes(
    shapes: list[tuple[NDArray[np.float64], NDArray[np.int64]]],
    names: list[str],
    template: NDArray[np.float64],
) -> None:
    diag = np.array([np.linalg.norm(v.max(axis=0) - v.min(axis=0)) for v, _ in shapes])
    ref = float(np.median(diag))
    tdiag = float(np.linalg.norm(template.max(axis=0) - template.min(axis=0)))
    for n, d in zip(names, diag, strict=True):
        if d > 3 * ref or d < ref / 3:
            warnings.warn(
                f"mesh {n!r} is {d:.3g} across, the others about {ref:.3g}: other units, or "
                f"another structure?",
                UserWarning,
                stacklevel=3,
            )
    if tdiag > 3 * ref or tdiag < ref / 3:
        warnings.warn(
            f"the template is {tdiag:.3g} across, the meshes about {ref:.3g}: other units?",
            UserWarning,
            stacklevel=3,
        )


def build_atlas(
    meshes: Sequence[Any],
    template: MeshLike | str | os.PathLike[str],
    template_landmarks: Any = None,
    landmarks: Sequence[Any] | None = None,
    iterations: int = 2,
    n_modes: int | None = None,
    map: Callable[..., Iterable[Any]] | None = None,  # noqa: A002
    progress: bool | None = None,
    *,
    names: Sequence[str] | None = None,
    scaling: bool = False,
    nonrigid_options: dict[str, Any] | None = None,
) -> Atlas:
    """Build a statistical shape atlas from meshes that are not in correspondence.

    Parameters
    ----------
    meshes : sequence of meshes or paths
        The training shapes (``trimesh.Trimesh``, ``Mesh``, ``(vertices, faces)`` or files).
    template : mesh or path
        The reference surface registered to every shape.
    template_landmarks : (L, 3) points, (L,) vertex indices, or a landmark file, optional
    landmarks : sequence of (L, 3) points or landmark files, optional
        One set per mesh, the same landmarks in the same order as the template's.
    iterations : int
        Registration rounds: the first uses ``template``, each next one the previous round's
        mean (bootstrapping). ``0``: the meshes are taken as already in correspondence with
        each other (same vertex count) — no registration, just Procrustes and PCA.
    n_modes : int, optional
        Keep at most this many modes.
    map : callable, optional
        ``map(function, iterable)`` used to register the shapes (any executor's ``map``; the
        jobs are picklable); default: a thread pool over the machine's cores.
    progress : bool, optional
        A ``tqdm`` progress bar on stderr: ``None`` (default) when stderr is a terminal.
        Each shape's outcome is also logged (logger ``"shapeatlas"``: INFO, failures WARNING).
    names : sequence of str, optional
        Shape names for the report (default: file stems, or ``shape_<i>``).
    scaling : bool
        Generalized Procrustes with scaling (size removed from the model); default rigid.
    nonrigid_options : dict, optional
        Keyword arguments of :func:`~shapeatlas.nonrigid_icp`.

    Multi-structure atlases: give ``meshes`` and ``template`` (and ``template_landmarks``,
    ``landmarks`` if used) as mappings ``structure name → …`` with the same names, the
    subjects in the same order in each (e.g. ``{"femur": femurs, "tibia": tibias}``). Each
    structure is registered to its template as above; the subjects registered in every
    structure are then aligned together (one Procrustes of all their structures, so their
    relative positions are kept) and modelled by one joint PCA, whose
    :attr:`~ShapeModel.components` name each structure's points (``atlas.component("tibia")``,
    ``atlas.conditional({"femur": …})``). ``names`` are then the subjects' names.

    Returns
    -------
    Atlas

    Examples
    --------
    >>> import numpy as np, trimesh, shapeatlas as sa
    >>> template = trimesh.creation.icosphere(3, radius=10.0)
    >>> rng = np.random.default_rng(5)
    >>> shapes = [trimesh.Trimesh(template.vertices * rng.uniform(0.8, 1.2, size=3), template.faces)
    ...           for _ in range(6)]
    >>> atlas = sa.build_atlas(shapes, template, progress=False)
    >>> atlas.mean.shape, atlas.n_modes
    ((642, 3), 5)
    """
    if isinstance(meshes, Mapping):
        return _build_multi(
            meshes,
            template,
            template_landmarks,
            landmarks,
            iterations,
            n_modes,
            map,
            progress,
            names,
            scaling,
            nonrigid_options,
        )
    meshes, names = _check_arguments(
        meshes, iterations, n_modes, map, nonrigid_options, names, template_landmarks, landmarks
    )
    if n_modes is not None:
        n_modes = check_positive_int(n_modes, "n_modes")
    tv, tf, lv, tnames = _load_template(template, template_landmarks)
    shapes = _load_shapes(meshes, names, landmarks, lv, tnames)
    readable = [s for s in shapes if s.mesh is not None]
    if not readable:
        raise ShapeatlasError(
            "No mesh could be read: "
            + "; ".join(f"{s.name}: {s.report.error}" for s in shapes if s.report)
        )
    _check_sizes([s.mesh for s in readable if s.mesh], [s.name for s in readable], tv)
    if lv is not None:
        _check_landmarks_on_meshes(
            [s.mesh for s in readable if s.mesh],
            [s.landmarks for s in readable],
            [s.name for s in readable],
        )
    if iterations == 0:
        faces = _take_as_corresponding(readable)
    else:
        faces = tf
        _register_rounds(
            readable, (tv, tf), lv, iterations, map, nonrigid_options, progress, scaling
        )
    return _assemble(shapes, faces, lv, n_modes, scaling)


@dataclass
class _Shape:
    """One training shape on its way through :func:`build_atlas`."""

    name: str
    mesh: tuple[NDArray[np.float64], NDArray[np.int64]] | None = None
    landmarks: Any = None
    fit: NDArray[np.float64] | None = None
    report: RegistrationReport | None = None


def _check_arguments(
    meshes: Any,
    iterations: Any,
    n_modes: Any,
    map: Any,  # noqa: A002
    nonrigid_options: dict[str, Any] | None,
    names: Sequence[str] | None,
    template_landmarks: Any,
    landmarks: Sequence[Any] | None,
) -> tuple[list[Any], list[str]]:
    """Every argument, before any registration (a typo must not cost a cohort's fits)."""
    if isinstance(meshes, (str, Path)) or is_mesh_like(meshes):
        raise TypeError("Expected `meshes` to be a sequence of meshes or paths")
    meshes = list(meshes)
    if len(meshes) < 2:
        raise ShapeatlasError(f"Expected `meshes` to have at least 2 meshes, got {len(meshes)}")
    if (
        isinstance(iterations, bool)
        or not isinstance(iterations, (int, np.integer))
        or iterations < 0
    ):
        raise ShapeatlasError(f"Expected `iterations` to be an integer >= 0, got {iterations!r}")
    if n_modes is not None:
        check_positive_int(n_modes, "n_modes")
    if map is not None and not callable(map):
        raise TypeError(
            f"Expected `map` to be callable (an executor's map), got {type(map).__name__}"
        )
    _check_nonrigid_options(nonrigid_options)
    names = [str(n) for n in (_default_names(meshes) if names is None else names)]
    if len(names) != len(meshes):
        raise ShapeatlasError(f"Expected `names` to have {len(meshes)} entries, got {len(names)}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ShapeatlasError(
            f"Expected distinct `names`, got {', '.join(_strs(dup))} more than once"
        )
    if landmarks is not None and len(landmarks) != len(meshes):
        raise ShapeatlasError(
            f"Expected `landmarks` to hold one set per mesh ({len(meshes)}), got {len(landmarks)}"
        )
    if (template_landmarks is None) != (landmarks is None):
        raise ShapeatlasError("Expected both `template_landmarks` and `landmarks`, or neither")
    return meshes, names


def _load_template(
    template: Any, template_landmarks: Any
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64] | None, list[str] | None]:
    """The template and its landmarks: errors here concern every shape, so they raise."""
    try:
        tv, tf = _load_mesh(template, "template")
    except ValueError as exc:
        raise ShapeatlasError(f"Invalid `template`: {exc}") from None
    if template_landmarks is None:
        return tv, tf, None, None
    try:
        tnames, tl = _load_landmarks(template_landmarks, "template_landmarks")
    except (ValueError, TypeError, OSError) as exc:
        raise ShapeatlasError(f"Invalid `template_landmarks`: {exc}") from None
    return tv, tf, _template_landmark_vertices(Mesh(tv, tf), tl), tnames


def _load_shapes(
    meshes: list[Any],
    names: list[str],
    landmarks: Sequence[Any] | None,
    lv: NDArray[np.int64] | None,
    tnames: list[str] | None,
) -> list[_Shape]:
    """Every shape read up front: unreadable files are reported by name, the rest go on."""
    shapes = [_Shape(nm) for nm in names]
    for i, (m, shape) in enumerate(zip(meshes, shapes, strict=True)):
        nm = shape.name
        try:
            shape.mesh = _load_mesh(m, nm)
        except (ValueError, TypeError, OSError) as exc:
            shape.report = RegistrationReport(name=nm, ok=False, error=str(exc))
            continue
        if landmarks is None or lv is None:
            continue
        try:
            where = repr(str(landmarks[i])) if isinstance(landmarks[i], (str, Path)) else nm
            lnames, pts = _load_landmarks(landmarks[i], f"landmarks[{i}]")
            if np.asarray(pts).ndim != 2:
                raise ShapeatlasError(f"Expected the landmarks of {nm!r} to be (L, 3) points")
            if len(pts) != len(lv):
                raise ShapeatlasError(
                    f"Expected {len(lv)} landmarks for {nm!r} (as many as the template's), "
                    f"got {len(pts)} in {where}"
                )
            shape.landmarks = _match_landmark_names(tnames, lnames, pts, where)
        except (ValueError, TypeError, OSError) as exc:
            shape.mesh = None
            shape.report = RegistrationReport(name=nm, ok=False, error=str(exc))
    return shapes


def _take_as_corresponding(shapes: list[_Shape]) -> NDArray[np.int64]:
    """``iterations=0``: the meshes are already in correspondence (same vertices and faces);
    each is its own fit. Returns the shared faces."""
    meshes = [s.mesh for s in shapes if s.mesh is not None]
    sizes = sorted({v.shape[0] for v, _ in meshes})
    if len(sizes) != 1:
        raise ShapeatlasError(
            "Expected meshes with the same number of vertices for `iterations=0` (already "
            "in correspondence), got " + ", ".join(_strs(sizes))
        )
    faces = meshes[0][1]
    for shape, (v, f) in zip(shapes, meshes, strict=True):
        if not np.array_equal(f, faces):
            raise ShapeatlasError(
                f"Expected meshes with the same faces for `iterations=0`, but {shape.name!r} "
                f"has other faces than {shapes[0].name!r}"
            )
        bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
        if bad.size:  # reported by name and left out, as a failed registration would be
            shape.report = RegistrationReport(
                name=shape.name,
                ok=False,
                error=f"non-finite coordinates at vertex {int(bad[0])} ({bad.size} vertices)",
            )
            continue
        shape.fit = v
        shape.report = RegistrationReport(
            name=shape.name, ok=True, mean_distance=0.0, reverse_distance=0.0, hausdorff=0.0
        )
    if sum(s.fit is not None for s in shapes) < 2:
        raise ShapeatlasError(
            "Fewer than 2 meshes with finite coordinates: "
            + "; ".join(
                f"{s.name}: {s.report.error}" for s in shapes if s.report and not s.report.ok
            )
        )
    return faces


def _register_rounds(
    shapes: list[_Shape],
    template: tuple[NDArray[np.float64], NDArray[np.int64]],
    lv: NDArray[np.int64] | None,
    iterations: int,
    map: Callable[..., Iterable[Any]] | None,  # noqa: A002
    nonrigid_options: dict[str, Any] | None,
    progress: bool | None,
    scaling: bool,
) -> None:
    """Register the template to every shape, ``iterations`` rounds, the mean of each round
    becoming the next round's template (bootstrapping). Fills ``fit`` and ``report``."""
    mapper, pool = (map, None) if map is not None else _default_map(len(shapes))
    notes: list[str] = []
    template_v, faces = template
    try:
        for it in range(iterations):
            _register_round(
                shapes,
                (template_v, faces),
                lv,
                it,
                iterations,
                mapper,
                nonrigid_options,
                progress,
                notes,
            )
            good = [s.fit for s in shapes if s.fit is not None]
            if len(good) < 2:
                errs = "; ".join(
                    f"{s.name}: {s.report.error}" for s in shapes if s.report and not s.report.ok
                )
                raise ShapeatlasError(f"Fewer than 2 meshes registered ({len(good)}): {errs}")
            if it + 1 < iterations:
                template_v = _bootstrap_template(np.stack(good), scaling)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    for note in notes:
        warnings.warn(note, UserWarning, stacklevel=3)


def _register_round(
    shapes: list[_Shape],
    template: tuple[NDArray[np.float64], NDArray[np.int64]],
    lv: NDArray[np.int64] | None,
    it: int,
    iterations: int,
    mapper: Callable[..., Iterable[Any]],
    nonrigid_options: dict[str, Any] | None,
    progress: bool | None,
    notes: list[str],
) -> None:
    """One round: every shape's registration through ``mapper``; a shape that fails keeps
    an earlier round's fit (with a note) or is reported."""
    label = f"registering (iteration {it + 1}/{iterations})"
    jobs = [
        (
            template,
            s.mesh,
            lv,
            s.landmarks if lv is not None else None,
            s.name,
            nonrigid_options,
            it,
        )
        for s in shapes
    ]
    results: list[tuple[NDArray[np.float64] | None, RegistrationReport]] = []
    with _progress_bar(len(jobs), label, progress) as bar:
        for r in mapper(_register_job, jobs):
            if hasattr(r, "result") and callable(r.result):
                r = r.result()  # a client's map returning futures (Dask)
            results.append(r)
            bar.update(1)
            rep_ = r[1]
            if rep_.ok:
                logger.info(
                    "%s: registered in %.1f s, surface distance %.3f (round %d/%d)",
                    rep_.name,
                    rep_.seconds,
                    rep_.mean_distance,
                    it + 1,
                    iterations,
                )
            else:
                logger.warning(
                    "%s: failed in round %d/%d: %s", rep_.name, it + 1, iterations, rep_.error
                )
    if len(results) != len(jobs):
        raise ShapeatlasError(
            f"Expected `map` to return one result per shape ({len(jobs)}), got {len(results)}"
        )
    for shape, (v, rep) in zip(shapes, results, strict=True):
        if v is not None:
            shape.fit, shape.report = v, rep
        elif shape.fit is not None and shape.report is not None:
            # a shape that fitted in an earlier round keeps that fit: nothing lost
            why = (rep.error or "").splitlines()[0] if rep.error else "?"
            notes.append(
                f"{shape.name} failed in round {it + 1} ({why}); its round "
                f"{shape.report.iteration + 1} fit is kept"
            )
        else:
            shape.report = rep


def _bootstrap_template(fits: NDArray[np.float64], scaling: bool) -> NDArray[np.float64]:
    """The next round's template: the Procrustes mean, in the first shape's pose."""
    gpa = generalized_procrustes(fits, scaling=scaling)
    return procrustes(gpa.mean, fits[0], scaling=True).apply(gpa.mean)


def _assemble(
    shapes: list[_Shape],
    faces: NDArray[np.int64],
    lv: NDArray[np.int64] | None,
    n_modes: int | None,
    scaling: bool,
) -> Atlas:
    """GPA and PCA of the fits; the atlas with every shape's report (failures warned)."""
    kept = [s for s in shapes if s.fit is not None]
    registered = np.stack([s.fit for s in kept if s.fit is not None])
    gpa = generalized_procrustes(registered, scaling=scaling)
    model = ShapeModel.build(gpa.aligned, n_modes=n_modes)
    atlas: Atlas = Atlas._wrap(model._core, model.mean.shape, faces)
    full_report = [
        s.report
        if s.report is not None
        else RegistrationReport(name=s.name, ok=False, error="not registered")
        for s in shapes
    ]
    atlas._attach(registered, gpa.aligned, [s.name for s in kept], full_report, lv)
    failed = atlas.failures
    if failed:
        warnings.warn(
            f"{len(failed)} of {len(shapes)} meshes failed to register and were left out: "
            + "; ".join(f"{r.name} ({r.error.splitlines()[0] if r.error else ''})" for r in failed),
            UserWarning,
            stacklevel=3,
        )
    return atlas


def _build_multi(
    meshes: Mapping[str, Any],
    template: Any,
    template_landmarks: Any,
    landmarks: Any,
    iterations: int,
    n_modes: int | None,
    map: Callable[..., Iterable[Any]] | None,  # noqa: A002
    progress: bool | None,
    names: Sequence[str] | None,
    scaling: bool,
    nonrigid_options: dict[str, Any] | None,
) -> Atlas:
    """:func:`build_atlas` of several structures of the same subjects (one joint model)."""
    structures = list(meshes)
    if not structures:
        raise ShapeatlasError("Expected `meshes` to name at least one structure, got none")

    def per(arg: Any, name: str) -> Mapping[str, Any]:
        if arg is None:
            return dict.fromkeys(structures)
        if not isinstance(arg, Mapping) or set(arg) != set(structures):
            raise ShapeatlasError(
                f"Expected `{name}` to be a mapping with the structures {structures}, got "
                f"{sorted(arg) if isinstance(arg, Mapping) else type(arg).__name__}"
            )
        return arg

    templates = per(template, "template")
    t_landmarks, s_landmarks = (
        per(template_landmarks, "template_landmarks"),
        per(landmarks, "landmarks"),
    )
    counts = {k: len(list(v)) for k, v in meshes.items()}
    n = counts[structures[0]]
    if any(c != n for c in counts.values()):
        raise ShapeatlasError(
            f"Expected the same subjects (as many meshes) in every structure, got {counts}"
        )
    subjects = [f"subject_{i}" for i in range(n)] if names is None else [str(x) for x in names]
    if len(subjects) != n:
        raise ShapeatlasError(f"Expected `names` to name the {n} subjects, got {len(subjects)}")
    parts = {}
    for k in structures:
        parts[k] = build_atlas(
            list(meshes[k]),
            templates[k],
            t_landmarks[k],
            s_landmarks[k],
            iterations,
            None,
            map,
            progress,
            names=[f"{k}:{x}" for x in subjects],
            scaling=False,
            nonrigid_options=nonrigid_options,
        )
    kept = [x for x in subjects if all(f"{k}:{x}" in parts[k].names for k in structures)]
    if len(kept) < 2:
        raise ShapeatlasError(
            f"Expected at least 2 subjects registered in every structure, got {len(kept)}"
        )
    registered = np.concatenate(
        [
            np.stack([parts[k].registered[parts[k].names.index(f"{k}:{x}")] for x in kept])
            for k in structures
        ],
        axis=1,
    )
    gpa = generalized_procrustes(registered, scaling=scaling)
    ranges = _ranges([len(parts[k].mean) for k in structures])
    model = ShapeModel.build(
        {k: gpa.aligned[:, a:b] for k, (a, b) in zip(structures, ranges, strict=True)},
        n_modes=n_modes,
    )
    faces = np.concatenate(
        [np.asarray(parts[k].faces) + a for k, (a, _) in zip(structures, ranges, strict=True)]
    )
    atlas: Atlas = Atlas._wrap(model._core, model.mean.shape, faces, None, model._components)
    report = [r for k in structures for r in parts[k].report]
    atlas._attach(registered, gpa.aligned, kept, report, None)
    return atlas


def _ranges(sizes: Sequence[int]) -> list[tuple[int, int]]:
    """Consecutive ``(start, stop)`` ranges of the given sizes."""
    ends = np.cumsum([0, *sizes])
    return [(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True)]


def _strs(items: Iterable[Any]) -> list[str]:
    """``str`` of each item (for messages)."""
    return [str(x) for x in items]


def _default_names(meshes: Sequence[Any]) -> list[str]:
    """File stems (made unique with their folders when stems repeat, as in ``case*/mesh.ply``),
    else ``shape_<i>``."""
    names = [
        Path(m).stem if isinstance(m, (str, Path)) else f"shape_{i}" for i, m in enumerate(meshes)
    ]
    if len(set(names)) == len(names):
        return names
    paths = [Path(m) if isinstance(m, (str, Path)) else None for m in meshes]
    depth = 1
    while depth < 8:
        cand = [
            "/".join([*p.parent.parts[-depth:], p.stem]) if p is not None else names[i]
            for i, p in enumerate(paths)
        ]
        if len(set(cand)) == len(cand):
            return cand
        depth += 1
    return [f"{nm}_{i}" for i, nm in enumerate(names)]


def _check_nonrigid_options(options: dict[str, Any] | None) -> None:
    if options is None:
        return
    if not isinstance(options, dict):
        raise TypeError(f"Expected `nonrigid_options` to be a dict, got {type(options).__name__}")
    import inspect

    from .registration import nonrigid_icp

    params = inspect.signature(nonrigid_icp).parameters
    reserved = {"template", "target", "template_landmarks", "target_landmarks", "align"}
    bad = [k for k in options if k not in params or k in reserved]
    if bad:
        allowed = sorted(k for k in params if k not in reserved)
        raise ShapeatlasError(
            f"Unknown `nonrigid_options` {', '.join(map(repr, bad))}: expected keyword "
            f"arguments of nonrigid_icp ({', '.join(allowed)})"
        )


def _template_landmark_vertices(template: Mesh, tl: Any) -> NDArray[np.int64]:
    """The template's landmarks as distinct vertex indices, checked once for the cohort."""
    from .registration import _landmark_vertices

    lv = _landmark_vertices(template, tl).astype(np.int64)
    if len(lv) < 3:
        raise ShapeatlasError(f"Expected at least 3 `template_landmarks`, got {len(lv)}")
    a = np.asarray(tl)
    if a.ndim == 2:
        diag = float(np.linalg.norm(template.vertices.max(axis=0) - template.vertices.min(axis=0)))
        d = np.linalg.norm(template.vertices[lv] - a, axis=1)
        far = np.flatnonzero(d > 0.1 * diag)
        if far.size:
            raise ShapeatlasError(
                f"Expected `template_landmarks` on the template's surface, but landmarks "
                f"{far.tolist()} are {d[far].max():.3g} from it (the template is {diag:.3g} "
                f"across): another frame or other units?"
            )
    u, counts = np.unique(lv, return_counts=True)
    if (counts > 1).any():
        which = [int(i) for i, v in enumerate(lv) if v in set(u[counts > 1].tolist())]
        raise ShapeatlasError(
            f"Expected `template_landmarks` on distinct template vertices, but landmarks "
            f"{which} fall on the same vertex (too close together for this tessellation)"
        )
    return lv


def _check_landmarks_on_meshes(
    shapes: list[tuple[NDArray[np.float64], NDArray[np.int64]]],
    lms: list[Any],
    names: list[str],
) -> None:
    """Warn about shapes whose landmarks lie far from their own surface (another frame, other
    units, the wrong file, or Slicer's RAS against LPS meshes)."""
    for (v, f), pts, nm in zip(shapes, lms, names, strict=True):
        if pts is None:
            continue
        diag = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        d = Mesh(v, f).closest_points(np.asarray(pts, dtype=np.float64)).distance
        if np.median(d) > 0.1 * diag:
            warnings.warn(
                f"the landmarks of {nm!r} are {np.median(d):.3g} from its surface (median; the "
                f"mesh is {diag:.3g} across): another coordinate frame (RAS vs LPS?), other "
                f"units, or the wrong file?",
                UserWarning,
                stacklevel=3,
            )
