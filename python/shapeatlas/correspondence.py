"""Atlas construction: a template registered to every training shape, the corresponded shapes
aligned (generalized Procrustes) and analysed (PCA), and the mean becoming the template of the
next iteration (bootstrapping, Chintalapani et al. 2007; seed 000's atlas construction).

Per shape: similarity alignment from landmarks (ICP when there are none) → a thin-plate spline
from the landmarks as the initial deformation → :func:`~shapeatlas.nonrigid_icp`. Shapes
register independently, in parallel by default (a thread pool: the work runs in Rust with the
GIL released); ``map=`` takes any executor's ``map`` — a process pool's, a Dask or Ray
client's — for cohorts that outgrow one machine. A shape that fails is
reported by name and left out; the others go on.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._validation import as_points, is_mesh_like
from .mesh import Mesh, as_mesh
from .model import ShapeModel
from .procrustes import generalized_procrustes, procrustes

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


def _load_landmarks(obj: Any, name: str) -> NDArray[np.float64] | NDArray[np.int64]:
    if isinstance(obj, (str, Path)):
        from .io import read_landmarks

        return read_landmarks(obj)[1]
    a = np.asarray(obj)
    if a.ndim == 1 and np.issubdtype(a.dtype, np.integer):
        return a.astype(np.int64)
    return as_points(a, name, dim=3)


def register_template(
    template: Any,
    target: Any,
    template_landmarks: Any = None,
    target_landmarks: Any = None,
    *,
    name: str = "shape",
    nonrigid_options: dict[str, Any] | None = None,
    iteration: int = 0,
) -> tuple[NDArray[np.float64] | None, RegistrationReport]:
    """Fit ``template`` to ``target``: similarity from landmarks (or ICP), TPS initialization
    from the landmarks, non-rigid ICP. Returns the fitted vertices ``(V, 3)`` in the target's
    coordinates (None on failure) and the report; never raises for a failed fit."""
    t0 = time.perf_counter()
    try:
        tv, tf = _load_mesh(template, "template")
        gv, gf = _load_mesh(target, "target")
        tmpl = Mesh(tv, tf)
        tgt = Mesh(gv, gf)
        lv = None
        lp = None
        if template_landmarks is not None and target_landmarks is not None:
            tl = np.asarray(template_landmarks)
            if tl.ndim == 1:
                lv = tl.astype(np.int64)
            else:
                from .registration import _landmark_vertices

                lv = _landmark_vertices(tmpl, tl).astype(np.int64)
            lp = as_points(target_landmarks, "landmarks", dim=3)
            if len(lp) != len(lv):
                raise ValueError(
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
        )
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
    workers = min(n_jobs, os.cpu_count() or 1)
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
    def load(cls, path: Any) -> Atlas:
        """Read an atlas written by :meth:`save` (a plain model file gives an atlas without
        registration results)."""
        import json

        from .io import load_model_arrays

        a, extras = load_model_arrays(path)
        atlas = cls(
            a["mean"],
            a["basis"],
            a["variance"],
            faces=a["faces"],
            total_variance=a["total_variance"],
            noise_variance=a["noise_variance"],
            scores=a["scores"],
        )
        names = json.loads(str(extras["names"])) if "names" in extras else []
        report = (
            [RegistrationReport(**r) for r in json.loads(str(extras["report"]))]
            if "report" in extras
            else []
        )
        atlas._attach(
            extras.get("registered", np.zeros((0, *a["mean"].shape))),
            extras.get("aligned", np.zeros((0, *a["mean"].shape))),
            names,
            report,
            extras.get("landmark_vertices"),
        )
        return atlas


def _progress(done: int, total: int, label: str, enabled: bool) -> None:
    if not enabled:
        return
    width = 30
    fill = int(width * done / max(total, 1))
    sys.stderr.write(f"\r{label} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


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
    template: Any,
    template_landmarks: Any = None,
    landmarks: Sequence[Any] | None = None,
    iterations: int = 2,
    n_modes: int | None = None,
    map: Callable[..., Iterable[Any]] | None = None,  # noqa: A002
    progress: bool = True,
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
    progress : bool
        Show a progress bar on stderr.
    names : sequence of str, optional
        Shape names for the report (default: file stems, or ``shape_<i>``).
    scaling : bool
        Generalized Procrustes with scaling (size removed from the model); default rigid.
    nonrigid_options : dict, optional
        Keyword arguments of :func:`~shapeatlas.nonrigid_icp`.

    Returns
    -------
    Atlas
    """
    if isinstance(meshes, (str, Path)) or is_mesh_like(meshes):
        raise TypeError("Expected `meshes` to be a sequence of meshes or paths")
    meshes = list(meshes)
    if len(meshes) < 2:
        raise ValueError(f"Expected `meshes` to hold at least 2 meshes, got {len(meshes)}")
    if (
        isinstance(iterations, bool)
        or not isinstance(iterations, (int, np.integer))
        or iterations < 0
    ):
        raise ValueError(f"Expected `iterations` to be an integer >= 0, got {iterations!r}")
    if names is None:
        names = [
            Path(m).stem if isinstance(m, (str, Path)) else f"shape_{i}"
            for i, m in enumerate(meshes)
        ]
    names = [str(n) for n in names]
    if len(names) != len(meshes):
        raise ValueError(f"Expected `names` to have {len(meshes)} entries, got {len(names)}")
    if landmarks is not None and len(landmarks) != len(meshes):
        raise ValueError(
            f"Expected `landmarks` to hold one set per mesh ({len(meshes)}), got {len(landmarks)}"
        )
    if (template_landmarks is None) != (landmarks is None):
        raise ValueError("Expected both `template_landmarks` and `landmarks`, or neither")

    # read everything up front: unreadable files are reported by name
    loaded: list[tuple[NDArray[np.float64], NDArray[np.int64]] | None] = []
    report: dict[str, RegistrationReport] = {}
    for m, n in zip(meshes, names, strict=True):
        try:
            loaded.append(_load_mesh(m, n))
        except (ValueError, TypeError) as exc:
            loaded.append(None)
            report[n] = RegistrationReport(name=n, ok=False, error=str(exc))
    tv, tf = _load_mesh(template, "template")
    tl = (
        None
        if template_landmarks is None
        else _load_landmarks(template_landmarks, "template_landmarks")
    )
    lms: list[Any] = [None] * len(meshes)
    if landmarks is not None:
        for i, (lm, n) in enumerate(zip(landmarks, names, strict=True)):
            try:
                lms[i] = _load_landmarks(lm, f"landmarks[{i}]")
            except (ValueError, TypeError) as exc:
                loaded[i] = None
                report[n] = RegistrationReport(name=n, ok=False, error=str(exc))
    ok_idx = [i for i, x in enumerate(loaded) if x is not None]
    _check_sizes([loaded[i] for i in ok_idx], [names[i] for i in ok_idx], tv)  # type: ignore[misc]

    if iterations == 0:
        shapes = [loaded[i][0] for i in ok_idx]  # type: ignore[index]
        if len({s.shape for s in shapes}) != 1:
            raise ValueError(
                "Expected meshes with the same number of vertices for `iterations=0` (already "
                "in correspondence), got " + ", ".join(sorted({str(s.shape[0]) for s in shapes}))
            )
        registered = np.stack(shapes)
        kept = [names[i] for i in ok_idx]
        faces = loaded[ok_idx[0]][1]  # type: ignore[index]
        for i in ok_idx:
            report[names[i]] = RegistrationReport(
                name=names[i], ok=True, mean_distance=0.0, reverse_distance=0.0, hausdorff=0.0
            )
        lv = None if tl is None or np.asarray(tl).ndim != 1 else np.asarray(tl)
    else:
        template_v, faces = tv, tf
        lv = None
        if tl is not None:
            from .registration import _landmark_vertices

            lv = (
                np.asarray(tl, dtype=np.int64)
                if np.asarray(tl).ndim == 1
                else _landmark_vertices(Mesh(tv, tf), tl).astype(np.int64)
            )
        mapper = map
        pool = None
        if mapper is None:
            mapper, pool = _default_map(len(ok_idx))
        try:
            for it in range(iterations):
                jobs = [
                    (
                        (template_v, faces),
                        loaded[i],
                        lv,
                        lms[i] if lv is not None else None,
                        names[i],
                        nonrigid_options,
                        it,
                    )
                    for i in ok_idx
                ]
                results: list[tuple[NDArray[np.float64] | None, RegistrationReport]] = []
                _progress(0, len(jobs), f"registering (iteration {it + 1}/{iterations})", progress)
                for r in mapper(_register_job, jobs):
                    results.append(r)
                    _progress(
                        len(results),
                        len(jobs),
                        f"registering (iteration {it + 1}/{iterations})",
                        progress,
                    )
                for _, rep in results:
                    report[rep.name] = rep
                good = [
                    (i, v) for i, (v, rep) in zip(ok_idx, results, strict=True) if v is not None
                ]
                if len(good) < 2:
                    errs = "; ".join(f"{r.name}: {r.error}" for r in report.values() if not r.ok)
                    raise ValueError(f"Fewer than 2 meshes registered ({len(good)}): {errs}")
                registered = np.stack([v for _, v in good])
                kept = [names[i] for i, _ in good]
                if it + 1 < iterations:
                    # bootstrapping: the mean, in the first shape's pose, is the next template
                    gpa = generalized_procrustes(registered, scaling=scaling)
                    back = procrustes(gpa.mean, registered[0], scaling=True)
                    template_v = back.apply(gpa.mean)
        finally:
            if pool is not None:
                pool.shutdown()
    gpa = generalized_procrustes(registered, scaling=scaling)
    model = ShapeModel.build(gpa.aligned, n_modes=n_modes)
    atlas = Atlas(
        model.mean,
        model.basis,
        model.variance,
        faces=faces,
        total_variance=model.total_variance,
        noise_variance=model.noise_variance,
        scores=model.scores,
    )
    atlas._method = model.method
    atlas._attach(registered, gpa.aligned, kept, [report[n] for n in names], lv)
    failed = atlas.failures
    if failed:
        warnings.warn(
            f"{len(failed)} of {len(names)} meshes failed to register and were left out: "
            + "; ".join(f"{r.name} ({r.error.splitlines()[0] if r.error else ''})" for r in failed),
            UserWarning,
            stacklevel=2,
        )
    return atlas
