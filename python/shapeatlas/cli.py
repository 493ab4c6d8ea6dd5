"""The ``shapeatlas`` command line."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ._core import ShapeatlasError

__all__ = ["main"]


def _write_json_atomic(path: str, obj: Any) -> None:
    """Strict JSON (a value that is not a number is ``null``), written atomically."""
    from .io import atomic_path
    from .validation import _strict_json

    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        json.dump(_strict_json(obj), f, indent=2, allow_nan=False)
        f.write("\n")


def cmd_demo(args: argparse.Namespace) -> int:
    """Synthetic femurs with their own tessellations → atlas (template registration,
    bootstrapping) → validation → report (PNG + JSON) in ``--out``."""
    from . import synth
    from .atlas import build_atlas
    from .plots import plot_modes
    from .validation import validate

    out = args.out
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    meshes, params = synth.femur_scans(args.n, seed=args.seed)
    template = synth.femur_template(args.resolution)
    t_pop = time.perf_counter() - t0
    sizes = sorted({len(m.vertices) for m in meshes})
    print(
        f"generated {len(meshes)} synthetic proximal femurs, each with its own tessellation "
        f"({sizes[0]}–{sizes[-1]} vertices: not in correspondence) in {t_pop:.1f} s"
    )
    print(f"template: the mean femur, {len(template[0])} vertices")
    t0 = time.perf_counter()
    atlas = build_atlas(
        meshes,
        template,
        iterations=args.iterations,
        progress=False if args.quiet else None,
        names=[f"femur_{i:02d}" for i in range(len(meshes))],
    )
    t_atlas = time.perf_counter() - t0
    ratio = atlas.explained_variance_ratio
    cum = np.cumsum(ratio)
    dist = [r.surface_distance for r in atlas.report if r.ok]
    print(
        f"built {atlas!r} in {t_atlas:.1f} s; registration: symmetric mean surface distance "
        f"{np.mean(dist):.3f} mm (worst {np.max(dist):.3f} mm)"
    )
    print("explained variance by mode:")
    for i in range(min(8, atlas.n_modes)):
        print(f"  mode {i + 1:2d}: {100 * ratio[i]:6.2f}%   cumulative {100 * cum[i]:6.2f}%")
    t0 = time.perf_counter()
    val = validate(atlas, out_dir=out, n_samples=50, max_modes=min(8, atlas.n_modes))
    t_val = time.perf_counter() - t0
    g = val["generalization"]
    print(
        "leave-one-out generalization (mean vertex distance, mm) by modes: "
        + ", ".join(f"{m}: {v:.2f}" for m, v in zip(g["modes"], g["vertex"], strict=True))
    )
    png = plot_modes(atlas, os.path.join(out, "modes.png"), n_modes=3)
    atlas.save(os.path.join(out, "atlas.h5"))
    metrics = {
        "n_shapes": len(meshes),
        "n_registered": len(atlas.names),
        "template_vertices": int(atlas.n_points),
        "mesh_vertices": [int(len(m.vertices)) for m in meshes],
        "seed": args.seed,
        "iterations": args.iterations,
        "n_modes": atlas.n_modes,
        "explained_variance_ratio": [float(r) for r in ratio],
        "cumulative_explained_variance": [float(c) for c in cum],
        "mode_std_mm": [float(s) for s in atlas.std],
        "registration_surface_distance_mm": [float(d) for d in dist],
        "generalization_vertex_mm": g["vertex"],
        "generalization_surface_mm": g["surface"],
        "specificity_mm": val["specificity"]["specificity"],
        "parameters": {k: [float(x) for x in v] for k, v in params.items()},
        "timing_s": {"population": t_pop, "atlas": t_atlas, "validation": t_val},
    }
    t0 = time.perf_counter()
    xray = _demo_xray(atlas, args.seed, out)
    metrics["xray_reconstruction"] = xray
    metrics["timing_s"]["xray"] = time.perf_counter() - t0
    _write_json_atomic(os.path.join(out, "metrics.json"), metrics)
    atlas.mesh().export(os.path.join(out, "mean.ply"))
    print(
        f"wrote {png}, validation.png, validation.json, metrics.json, atlas.h5, mean.ply, "
        f"xray_ap.png, xray_lateral.png, xray_femur.ply to {out}"
    )
    return 0


def _demo_xray(atlas: Any, seed: int, out: str) -> dict[str, Any]:
    """A new synthetic femur (not in the atlas), placed off the C-arm's isocentre and
    rotated, voxelized into a CT phantom; two noisy DRRs (AP, lateral); the atlas
    reconstructed from them; overlays written."""
    from . import synth
    from .mesh import Mesh
    from .procrustes import SimilarityTransform
    from .reconstruct import reconstruct_from_xrays
    from .xray import View, drr

    femur = synth.femur_scans(1, seed=seed + 1000)[0][0]
    # the C-arm is centred on the hip: the femur is 8° and 7 mm off its isocentre
    a = np.deg2rad(8.0)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1.0, 0], [-np.sin(a), 0, np.cos(a)]])
    iso = np.asarray(femur.vertices).mean(axis=0)
    pose = SimilarityTransform(rot, 1.0, iso - rot @ iso + [4.0, -3.0, 5.0])
    patient = Mesh(pose.apply(femur.vertices), femur.faces)
    # soft tissue 40 mm around the bone (its box's edges stay out of the contour search)
    ct = synth.ct_phantom(patient, spacing=2.0, margin=40.0, shell=2.0)
    views = [
        View.from_c_arm(1000.0, 700.0, 1.2, (256, 256), primary_angle=angle, isocenter=iso)
        for angle in (0.0, 90.0)
    ]
    images = [synth.poisson_noise(drr(ct, v), 1e4, seed=i) for i, v in enumerate(views)]
    t0 = time.perf_counter()
    res = reconstruct_from_xrays(atlas, images, views)
    seconds = time.perf_counter() - t0
    d = 0.5 * (
        patient.closest_points(res.vertices).distance.mean()
        + res.mesh.closest_points(patient.vertices).distance.mean()
    )
    _write_xray_outputs(res, images, views, ["ap", "lateral"], os.path.join(out, "xray"))
    from .io import write_mesh

    write_mesh(os.path.join(out, "xray_femur.ply"), (res.vertices, res.faces))
    print(
        f"X-ray reconstruction of a new femur from two noisy DRRs (AP, lateral) in {seconds:.1f} s "
        f"({res.iterations} iterations): mean surface distance {d:.2f} mm to the true surface"
    )
    return {"surface_distance_mm": float(d), "seconds": seconds, **res.report()}


def _write_xray_outputs(
    res: Any, images: Sequence[Any], views: Sequence[Any], names: Sequence[str], base: str
) -> list[str]:
    """One overlay PNG per view, ``{base}_{name}.png``: the image, the final silhouette and the
    extracted contour (coloured by confidence), titled with the residuals."""
    from .plots import plot_xray_overlay

    written = []
    for i, (img, v, name) in enumerate(zip(images, views, names, strict=True)):
        rp = res.residuals_px[i][res.used[i]]
        title = (
            f"{name}: {int(res.used[i].sum())}/{len(res.used[i])} contour points used, "
            f"median residual {np.median(rp) if len(rp) else float('nan'):.2f} px"
        )
        written.append(
            plot_xray_overlay(
                img, v, res.vertices, res.faces, f"{base}_{name}.png", res.contours[i], title
            )
        )
    return written


_MESH_SUFFIXES = (".ply", ".stl", ".obj", ".off", ".glb", ".vtk", ".vtu", ".vtp")


def _expand(items: Sequence[str]) -> list[str]:
    """Mesh files from files, folders (their mesh files, any suffix case) and globs."""
    import glob

    out: list[str] = []
    for it in items:
        if os.path.isdir(it):
            found = sorted(
                os.path.join(it, f)
                for f in os.listdir(it)
                if f.lower().endswith(_MESH_SUFFIXES) and os.path.isfile(os.path.join(it, f))
            )
            if not found:
                raise ShapeatlasError(
                    f"no mesh files ({', '.join(_MESH_SUFFIXES)}) in folder {it!r}"
                )
            out.extend(found)
        elif any(c in it for c in "*?["):
            found = sorted(glob.glob(it))
            if not found:
                raise ShapeatlasError(f"no files match {it!r}")
            out.extend(found)
        else:
            out.append(it)
    return out


def _landmarks_for(mesh_path: str, where: str | None) -> str:
    stem = os.path.splitext(os.path.basename(mesh_path))[0]
    folder = where if where else os.path.dirname(mesh_path)
    for ext in (".json", ".fcsv", ".csv"):
        cand = os.path.join(folder, stem + ext)
        if os.path.isfile(cand):
            return cand
    raise ShapeatlasError(
        f"no landmark file for mesh {mesh_path!r} (looked for {stem}.json/.fcsv/.csv in {folder!r})"
    )


@contextlib.contextmanager
def _cluster_map(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client's ``map`` for ``--scheduler ADDRESS`` (a running cluster) or
    ``--workers N`` (a ``distributed.LocalCluster`` of N processes started here), else None
    (the default thread pool)."""
    if scheduler is None and workers is None:
        yield None
        return
    if scheduler is not None and workers is not None:
        raise ShapeatlasError("give --scheduler or --workers, not both")
    if workers is not None and workers < 1:
        raise ShapeatlasError(f"Expected --workers to be a positive integer, got {workers}")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ShapeatlasError(
            "--scheduler / --workers need Dask's `distributed` package (pip install distributed)"
        ) from None
    with contextlib.ExitStack() as stack:
        if workers is not None:
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
                )
            )
            client = stack.enter_context(Client(cluster))
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=30))
            except (OSError, TimeoutError) as exc:
                raise ShapeatlasError(
                    f"Cannot connect to the Dask scheduler {scheduler!r}: {exc}"
                ) from None
        print(f"registering on {len(client.scheduler_info()['workers'])} Dask workers")
        yield client.map


def cmd_build(args: argparse.Namespace) -> int:
    """Build an atlas from a folder / glob of meshes and a template."""
    from .atlas import build_atlas

    files = _expand(args.meshes)
    if len(files) < 2:
        raise ShapeatlasError(f"Expected at least 2 meshes, found {len(files)} in {args.meshes}")
    landmarks = None
    if args.landmarks and not args.template_landmarks:
        raise ShapeatlasError("--landmarks needs --template-landmarks (the template's landmarks)")
    if args.template_landmarks:
        if args.landmarks:
            stems = [os.path.splitext(os.path.basename(f))[0] for f in files]
            dup = sorted({x for x in stems if stems.count(x) > 1})
            if dup:
                raise ShapeatlasError(
                    f"meshes with the same name ({', '.join(dup)}) cannot be matched to landmark "
                    f"files in {args.landmarks!r}: put each mesh's landmarks next to it instead"
                )
        landmarks = [_landmarks_for(f, args.landmarks) for f in files]
    print(f"building an atlas of {len(files)} meshes, template {args.template}")
    with _cluster_map(args.scheduler, args.workers) as mapper:
        atlas = build_atlas(
            files,
            args.template,
            args.template_landmarks,
            landmarks,
            iterations=args.iterations,
            n_modes=args.n_modes,
            progress=False if args.quiet else None,
            map=mapper,
        )
    atlas.save(args.output)
    from dataclasses import asdict

    report = os.path.splitext(args.output)[0] + "_report.json"
    _write_json_atomic(report, [asdict(r) for r in atlas.report])
    for r in atlas.report:
        status = (
            f"surface distance {r.surface_distance:.3f} mm, Hausdorff {r.hausdorff:.2f} mm"
            if r.ok
            else f"FAILED: {r.error}"
        )
        print(f"  {r.name}: {status}")
    print(f"wrote {args.output} ({atlas!r}) and {report}")
    return 0 if not atlas.failures else 1


def cmd_validate(args: argparse.Namespace) -> int:
    """Leave-out generalization, compactness and specificity of a model → PNG + JSON."""
    from .atlas import Atlas
    from .validation import validate

    atlas = Atlas.load(args.model)
    shapes: Any = None
    if args.meshes:
        from .io import read_mesh
        from .procrustes import procrustes

        shapes = []
        for f in _expand(args.meshes):
            v = np.asarray(read_mesh(f).vertices, dtype=np.float64)
            if v.shape != atlas.mean.shape:
                raise ShapeatlasError(
                    f"mesh {f!r} has {len(v)} vertices, the model {atlas.n_points}: not in "
                    "correspondence with it"
                )
            # into the model's frame: rigidly onto its mean (as the training shapes are)
            shapes.append(procrustes(v, atlas.mean, scaling=False).apply(v))
    res = validate(
        atlas,
        shapes,
        out_dir=args.out,
        k=args.k,
        n_samples=args.n_samples,
        max_modes=args.max_modes,
    )
    g = res["generalization"]
    print(f"{res['n_shapes']} shapes, leave-{g['k']}-out generalization (mm) by modes:")
    for m, v, s in zip(g["modes"], g["vertex"], g["surface"], strict=True):
        print(f"  {m:3d}: vertex {v:.3f}   surface {s:.3f}")
    print(f"wrote {os.path.join(args.out, 'validation.png')} and validation.json")
    return 0


def cmd_sample(args: argparse.Namespace) -> int:
    """Random instances of a model as meshes."""
    from .io import write_mesh
    from .model import ShapeModel

    model = ShapeModel.load(args.model)
    if model.faces is None:
        raise ShapeatlasError(f"the model in {args.model!r} has no faces: cannot write meshes")
    os.makedirs(args.out, exist_ok=True)
    shapes = model.sample(args.n, seed=args.seed)
    for i, s in enumerate(shapes):
        write_mesh(os.path.join(args.out, f"sample_{i:03d}.{args.format}"), (s, model.faces))
    print(f"wrote {args.n} samples to {args.out}")
    return 0


def _read_target(path: str, read_mesh: Any) -> tuple[Any, Any]:
    """A mesh's vertices and faces, or points (a point-cloud PLY, ``.npy``, or a text file of
    ``x y z`` rows) with no faces."""
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npy":
        pts = np.load(path, allow_pickle=False)
    elif ext in (".csv", ".txt", ".xyz", ".pts"):
        pts = np.loadtxt(path, delimiter="," if ext == ".csv" else None, ndmin=2)
    else:
        try:
            m = read_mesh(path)
            return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
        except ValueError as exc:
            if "no triangles" not in str(exc):
                raise
            import trimesh

            cloud: Any = trimesh.load(path)
            pts = np.asarray(cloud.vertices)
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeatlasError(f"Expected {path!r} to hold (M, 3) points, got shape {pts.shape}")
    return pts, np.zeros((0, 3), dtype=np.int64)


def cmd_fit(args: argparse.Namespace) -> int:
    """Fit an atlas to a patient's surface or points: the fitted mesh, ``fit.json`` and a PNG
    coloured by distance to the data and by the posterior's uncertainty."""
    from .atlas import Atlas
    from .fitting import complete, fit
    from .io import read_landmarks, read_mesh, write_mesh
    from .mesh import Mesh
    from .plots import plot_fit

    atlas = Atlas.load(args.model)
    if atlas.faces is None:
        raise ShapeatlasError(f"the model in {args.model!r} has no faces: it cannot be fitted")
    if args.target.lower().endswith((".nii", ".nii.gz")):
        return _fit_ct(args, atlas)
    v, f = _read_target(args.target, read_mesh)
    target: Any = Mesh(v, f) if (len(f) and not args.partial) else v
    landmarks = None
    if args.landmarks:
        _, pts = read_landmarks(args.landmarks)
        if atlas.landmark_vertices is None:
            raise ShapeatlasError(
                f"the model in {args.model!r} has no landmark vertices: --landmarks needs an "
                "atlas built with landmarks"
            )
        landmarks = (atlas.landmark_vertices, np.asarray(pts))
    t0 = time.perf_counter()
    if args.partial:
        res = complete(
            atlas,
            v,
            landmarks=landmarks,
            regularization=args.regularization,
        )
    else:
        res = fit(
            atlas,
            target,
            landmarks=landmarks,
            refine=args.refine,
            n_modes=args.n_modes,
            regularization=_fit_noise_variance(args),
        )
    seconds = time.perf_counter() - t0
    write_mesh(args.output, (res.vertices, res.faces))
    base = os.path.splitext(args.output)[0]
    if isinstance(target, Mesh):
        dist = target.closest_points(res.vertices).distance
    else:
        from scipy.spatial import cKDTree

        dist = cKDTree(v).query(res.vertices)[0]
    std = res.vertex_std
    png = plot_fit(res.vertices, res.faces, dist, std, base + "_fit.png")
    report = {
        "model": str(args.model),
        "target": str(args.target),
        "partial": bool(args.partial),
        "refine": "rbf" if args.partial else args.refine,
        "distance_mm": res.distance,
        "model_only_distance_mm": res.extra.get("model_distance", res.distance),
        "beta": res.beta.tolist(),
        "transform": res.transform.matrix.tolist(),
        "iterations": res.iterations,
        "converged": res.converged,
        "noise_variance_mm2": res.extra["noise_variance"],
        "seconds": seconds,
        "vertex_std_mm": {"mean": float(std.mean()), "max": float(std.max())},
    }
    _write_json_atomic(base + "_fit.json", report)
    d = res.distance.get("symmetric", res.distance["target_to_model"])
    print(
        f"fitted in {seconds:.2f} s ({res.iterations} iterations): mean distance "
        f"{d['mean']:.3f} mm; wrote {args.output}, {base}_fit.json and {png}"
    )
    return 0


def _fit_noise_variance(args: argparse.Namespace) -> float:
    """``--regularization``, or ``fit``'s and ``fit_to_volume``'s default of 1 mm² (a partial
    surface gets ``complete``'s own default instead)."""
    return 1.0 if args.regularization is None else float(args.regularization)


def _init_matrix(path: str | None, what: str) -> Any:
    """A SimilarityTransform from a JSON 4 × 4 matrix file, or None."""
    from .procrustes import SimilarityTransform

    if not path:
        return None
    with open(path, encoding="utf-8") as f:
        m = np.asarray(json.load(f), dtype=np.float64)
    if m.shape != (4, 4):
        raise ShapeatlasError(f"Expected a 4 × 4 {what} matrix in {path!r}, got {m.shape}")
    return SimilarityTransform.from_matrix(m)


def _fit_ct(args: argparse.Namespace, atlas: Any) -> int:
    """``shapeatlas fit atlas.h5 ct.nii.gz --init init.json -o bone.ply``."""
    from .fit_volume import fit_to_volume
    from .io import write_mesh
    from .plots import plot_fit
    from .volume import Volume

    if args.partial or args.landmarks or args.refine:
        raise ShapeatlasError(
            "Expected no --partial, --landmarks or --refine with a CT target (its fit has its "
            "own local deformation)"
        )
    init = _init_matrix(args.init, "model → CT world")
    if init is None:
        raise ShapeatlasError(
            "Expected --init (a JSON 4 × 4 model → CT world matrix, a few mm and degrees from "
            "the bone) for a CT target"
        )
    ct = Volume.from_nifti(args.target)
    t0 = time.perf_counter()
    res = fit_to_volume(
        atlas,
        ct,
        init,
        n_modes=args.n_modes,
        noise_variance=_fit_noise_variance(args),
    )
    seconds = time.perf_counter() - t0
    write_mesh(args.output, (res.vertices, res.faces))
    base = os.path.splitext(args.output)[0]
    std = res.vertex_std
    png = plot_fit(
        res.vertices, res.faces, np.abs(res.extra["boundary_offset"]), std, base + "_fit.png"
    )
    report = {
        "model": str(args.model),
        "target": str(args.target),
        "distance_mm": res.distance,
        "beta": res.beta.tolist(),
        "transform": res.transform.matrix.tolist(),
        "iterations": res.iterations,
        "converged": res.converged,
        "boundary_strength": res.extra["boundary_strength"],
        "noise_variance_mm2": res.extra["noise_variance"],
        "seconds": seconds,
        "vertex_std_mm": {"mean": float(std.mean()), "max": float(std.max())},
    }
    _write_json_atomic(base + "_fit.json", report)
    d = res.distance["model_to_boundary"]
    print(
        f"fitted to the CT in {seconds:.2f} s ({res.iterations} iterations): mean offset to the "
        f"boundary {d['mean']:.3f} mm; wrote {args.output}, {base}_fit.json and {png}"
    )
    return 0


def cmd_reconstruct(args: argparse.Namespace) -> int:
    """Reconstruct a bone from calibrated X-ray images with an atlas: the mesh, a JSON report
    and one overlay PNG per view."""
    from .atlas import Atlas
    from .io import write_mesh
    from .reconstruct import read_image, reconstruct_from_xrays
    from .xray import View

    if len(args.view) != len(args.image):
        raise ShapeatlasError(
            f"Expected one --image per --view: {len(args.view)} views, {len(args.image)} images"
        )
    atlas = Atlas.load(args.model)
    if atlas.faces is None:
        raise ShapeatlasError(f"the model in {args.model!r} has no faces: it cannot be fitted")
    views = [View.from_json(p) for p in args.view]
    images = [read_image(p) for p in args.image]
    init = _init_matrix(args.init, "model → world")
    t0 = time.perf_counter()
    res = reconstruct_from_xrays(
        atlas,
        images,
        views,
        init,
        n_modes=args.n_modes,
        regularization=args.regularization,
        search=args.search,
        polarity=args.polarity,
        method=args.method,
    )
    seconds = time.perf_counter() - t0
    write_mesh(args.output, (res.vertices, res.faces))
    base = os.path.splitext(args.output)[0]
    names = [os.path.splitext(os.path.basename(p))[0] for p in args.image]
    if len(set(names)) != len(names):
        names = [f"view{i}" for i in range(len(names))]
    pngs = _write_xray_outputs(res, images, views, names, base)
    report = {
        "model": str(args.model),
        "views": [str(p) for p in args.view],
        "images": [str(p) for p in args.image],
        "seconds": seconds,
        **res.report(),
    }
    _write_json_atomic(base + "_reconstruct.json", report)
    state = "converged" if res.converged else "did NOT converge"
    print(
        f"reconstructed in {seconds:.2f} s ({res.iterations} iterations, {state}); wrote "
        f"{args.output}, {base}_reconstruct.json and {', '.join(pngs)}"
    )
    return 0


_TEMPLATES = {"smpl-male": "human_man.obj", "smpl-female": "human_woman.obj"}


def _body_template(name: str) -> str:
    """The path of a named body template (SMPL templates from ``$SHAPEATLAS_DATA``) or of a
    mesh file."""
    if name not in _TEMPLATES:
        return name
    root = os.environ.get("SHAPEATLAS_DATA")
    if not root:
        raise ShapeatlasError(
            f"--template {name} is read from $SHAPEATLAS_DATA/body-templates-odedstein/human/ "
            f"(the SMPL templates are not shipped in the package); set SHAPEATLAS_DATA or pass "
            "the template's path"
        )
    return os.path.join(root, "body-templates-odedstein", "human", _TEMPLATES[name])


def _read_joints(path: str, skeleton: Any) -> Any:
    """A sensor skeleton from a JSON object ``{joint name: [x, y, z]}`` with the template
    skeleton's names."""
    with open(path, encoding="utf-8") as f:
        d = json.load(f)
    if not isinstance(d, dict):
        raise ShapeatlasError(f"Expected {path!r} to hold an object {{joint name: [x, y, z]}}")
    missing = [n for n in skeleton.names if n not in d]
    if missing:
        raise ShapeatlasError(f"Expected {path!r} to give the joints {missing}")
    return skeleton.with_joints(np.array([d[n] for n in skeleton.names], dtype=np.float64))


def cmd_body_fit(args: argparse.Namespace) -> int:
    """Fit a body template to a triangulated depth scan: the fitted mesh, a JSON report (the
    stages' distances and times, the fitted joints) and a PNG of the body over the scan."""
    from .body import Skeleton, fit
    from .io import read_mesh, write_mesh
    from .mesh import Mesh
    from .plots import plot_body_fit

    tm = read_mesh(_body_template(args.template))
    template = Mesh(np.asarray(tm.vertices), np.asarray(tm.faces))
    sm = read_mesh(args.scan)
    scan = Mesh(np.asarray(sm.vertices), np.asarray(sm.faces))
    skeleton = Skeleton.smpl(template)
    joints = _read_joints(args.joints, skeleton)
    res = fit(
        template,
        scan,
        skeleton,
        joints,
        initialize=not args.no_initialize,
        subdivide=args.subdivide,
    )
    write_mesh(args.output, (res.vertices, res.faces))
    base = os.path.splitext(args.output)[0]
    png = plot_body_fit(res.vertices, res.faces, scan.vertices, base + "_fit.png")
    report = {
        "template": args.template,
        "scan": str(args.scan),
        "seconds": res.seconds,
        "stages": [
            {
                "name": st.name,
                "seconds": st.seconds,
                "scan_to_surface": st.scan_to_surface,
                "surface_to_scan": st.surface_to_scan,
                "matched": st.matched,
            }
            for st in res.stages
        ],
        "joints": {
            n: j.tolist() for n, j in zip(res.skeleton.names, res.skeleton.joints, strict=True)
        },
    }
    _write_json_atomic(base + "_fit.json", report)
    last = res.stages[-1]
    print(
        f"fitted in {res.seconds:.2f} s: scan to body {last.scan_to_surface:.4g} (mean, mesh "
        f"units), {100 * last.matched:.0f}% of the body matched; wrote {args.output}, "
        f"{base}_fit.json and {png}"
    )
    return 0


def _read_frames(paths: Sequence[str]) -> list[Any]:
    if len(paths) == 1 and paths[0].endswith(".npy"):
        return list(np.load(paths[0], allow_pickle=False))
    import matplotlib.image as mpimg

    frames = []
    for p in paths:
        a = np.asarray(mpimg.imread(p))
        frames.append(a * 255.0 if np.issubdtype(a.dtype, np.floating) and a.max() <= 1.0 else a)
    return frames


def cmd_body_locate(args: argparse.Namespace) -> int:
    """Locate laser spots of RGB frames on a fitted body (SMPL topology): a JSON of the
    locations and a line per frame."""
    from .body import DepthCamera, locate
    from .io import read_mesh
    from .mesh import Mesh

    with open(args.camera, encoding="utf-8") as f:
        camera = DepthCamera.from_dict(json.load(f))
    depth = np.load(args.depth, allow_pickle=False)
    fm = read_mesh(args.fitted)
    body = Mesh(np.asarray(fm.vertices), np.asarray(fm.faces))
    frames = _read_frames(args.frames)
    out = locate(frames, depth, camera, body, threshold=args.threshold)
    rows: list[dict[str, Any]] = []
    for k, loc in enumerate(out):
        if loc is None:
            print(f"frame {k}: no spot")
            rows.append({"frame": k, "found": False})
            continue
        print(
            f"frame {k}: {loc.distance:.4g} from {loc.reference} (offset left/up/forward "
            f"{np.round(loc.offset, 4).tolist()}), at {np.round(loc.point, 4).tolist()}"
        )
        rows.append(
            {
                "frame": k,
                "found": True,
                "pixel": loc.spot.pixel.tolist(),
                "point": loc.point.tolist(),
                "reference": loc.reference,
                "offset": loc.offset.tolist(),
                "distance": loc.distance,
            }
        )
    if args.output:
        _write_json_atomic(args.output, {"locations": rows})
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """What is in a model file."""
    from .atlas import Atlas

    atlas = Atlas.load(args.model)
    print(f"{args.model}: {atlas!r}")
    print(f"  total variance {atlas.total_variance:.4g}, noise variance {atlas.noise_variance:.3g}")
    cum = np.cumsum(atlas.explained_variance_ratio)
    for i in range(min(10, atlas.n_modes)):
        print(f"  mode {i + 1:2d}: sd {atlas.std[i]:8.3f}   cumulative {100 * cum[i]:6.2f}%")
    if atlas.names:
        more = " …" if len(atlas.names) > 8 else ""
        print(f"  trained on {len(atlas.names)} shapes: {', '.join(atlas.names[:8])}{more}")
    if atlas.failures:
        print(f"  {len(atlas.failures)} failed: {', '.join(r.name for r in atlas.failures)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``shapeatlas`` command."""
    p = argparse.ArgumentParser(
        prog="shapeatlas",
        description="Statistical shape atlases and deformable registration of anatomy.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"shapeatlas {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser(
        "demo", help="build and validate an atlas of synthetic femurs, write a report"
    )
    d.add_argument("--out", default="demo-output", help="output folder (default: demo-output)")
    d.add_argument("-n", "--n", type=int, default=16, help="number of femurs (default: 16)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    d.add_argument("--iterations", type=int, default=2, help="registration rounds (default: 2)")
    d.add_argument(
        "--resolution", type=float, default=2.5, help="template grid spacing in mm (default: 2.5)"
    )
    d.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    d.set_defaults(func=cmd_demo)

    b = sub.add_parser("build", help="build an atlas from meshes not in correspondence")
    b.add_argument("meshes", nargs="+", help="mesh files, folders or globs")
    b.add_argument("--template", required=True, help="template mesh")
    b.add_argument("--template-landmarks", help="template landmarks (Scalismo JSON, FCSV, CSV)")
    b.add_argument(
        "--landmarks",
        help="folder of the meshes' landmark files, matched by name (default: next to each mesh)",
    )
    b.add_argument("--iterations", type=int, default=2, help="registration rounds (default: 2)")
    b.add_argument("--n-modes", type=int, default=None, help="keep at most this many modes")
    b.add_argument("-o", "--output", required=True, help="atlas file (.h5 Statismo, or .npz)")
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    b.add_argument(
        "--workers",
        type=int,
        default=None,
        help="register on a Dask LocalCluster of N worker processes (needs `distributed`)",
    )
    b.add_argument(
        "--scheduler",
        default=None,
        help="register on the Dask cluster at this scheduler address (tcp://host:8786)",
    )
    b.set_defaults(func=cmd_build)

    v = sub.add_parser("validate", help="leave-out generalization, compactness, specificity")
    v.add_argument("model", help="atlas / model file")
    v.add_argument(
        "meshes",
        nargs="*",
        help="meshes in correspondence with the model (default: its training shapes)",
    )
    v.add_argument("--out", default="validation", help="report folder (default: validation)")
    v.add_argument("-k", type=int, default=1, help="shapes left out per fold (default: 1)")
    v.add_argument("--n-samples", type=int, default=100, help="samples for specificity")
    v.add_argument("--max-modes", type=int, default=None, help="evaluate at most this many modes")
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("sample", help="random instances of a model as meshes")
    s.add_argument("model", help="model file")
    s.add_argument("-n", type=int, default=10, help="number of samples (default: 10)")
    s.add_argument("-o", "--out", required=True, help="output folder")
    s.add_argument("--seed", type=int, default=None, help="random seed")
    s.add_argument("--format", default="ply", help="mesh format (default: ply)")
    s.set_defaults(func=cmd_sample)

    ft = sub.add_parser("fit", help="fit an atlas to a patient's surface, points or part of a bone")
    ft.add_argument("model", help="atlas / model file (.h5 or .npz)")
    ft.add_argument(
        "target",
        help="the patient's surface or points (any mesh or point file), or a CT (.nii/.nii.gz)",
    )
    ft.add_argument("-o", "--output", required=True, help="fitted mesh (e.g. fitted.ply)")
    ft.add_argument(
        "--partial", action="store_true", help="the target covers part of the bone: complete it"
    )
    ft.add_argument("--landmarks", help="the target's landmarks (Scalismo JSON, FCSV, CSV)")
    ft.add_argument("--refine", choices=["rbf", "nonrigid"], default=None, help="local refinement")
    ft.add_argument("--n-modes", type=int, default=None, help="fit at most this many modes")
    ft.add_argument(
        "--regularization",
        type=float,
        default=None,
        help="noise variance, mm² (default: 1; with --partial from the model's own error, "
        "see shapeatlas.complete)",
    )
    ft.add_argument(
        "--init",
        help="a CT target (.nii/.nii.gz): JSON 4 × 4 model → CT world matrix of a first placement",
    )
    ft.set_defaults(func=cmd_fit)

    r = sub.add_parser(
        "reconstruct", help="reconstruct a bone from calibrated X-ray images with an atlas"
    )
    r.add_argument("model", help="atlas / model file (.h5 or .npz)")
    r.add_argument(
        "--view", action="append", required=True, help="a view JSON (View.to_json); repeat"
    )
    r.add_argument(
        "--image",
        action="append",
        required=True,
        help="its image (PNG/TIFF, .npy, 2D NIfTI), in the order of the views; repeat",
    )
    r.add_argument("-o", "--output", required=True, help="reconstructed mesh (e.g. bone.ply)")
    r.add_argument("--init", help="JSON 4 × 4 model → world matrix (default: centred in the views)")
    r.add_argument("--n-modes", type=int, default=None, help="fit at most this many modes")
    r.add_argument(
        "--regularization", type=float, default=1.0, help="noise variance, mm² (default: 1)"
    )
    r.add_argument(
        "--search", type=float, default=15.0, help="contour search length, pixels (default: 15)"
    )
    r.add_argument(
        "--polarity",
        choices=["bright", "dark", "any"],
        default="bright",
        help="bone brighter (default, DRRs and displayed radiographs) or darker than around it",
    )
    r.add_argument(
        "--method",
        choices=["contour", "intensity"],
        default="contour",
        help="contours only (default), or then the pose refined by the DRR of the voxelized "
        "instance and the contours fitted again (images as line integrals)",
    )
    r.set_defaults(func=cmd_reconstruct)

    bd = sub.add_parser("body", help="body templates fitted to depth scans; laser spots on them")
    bsub = bd.add_subparsers(dest="body_command", required=True)
    bf = bsub.add_parser("fit", help="fit a body template to a triangulated depth scan")
    bf.add_argument("scan", help="the scan as a mesh (e.g. DepthCamera.mesh / scan_mesh, saved)")
    bf.add_argument(
        "--joints", required=True, help="the sensor's joints: JSON {name: [x, y, z]} (SMPL names)"
    )
    bf.add_argument(
        "--template",
        default="smpl-male",
        help="smpl-male (default), smpl-female ($SHAPEATLAS_DATA) or a mesh with SMPL topology",
    )
    bf.add_argument("-o", "--output", required=True, help="fitted mesh (e.g. fitted.ply)")
    bf.add_argument("--subdivide", type=int, default=1, help="Loop subdivisions (default: 1)")
    bf.add_argument(
        "--no-initialize", action="store_true", help="skip the skeleton-driven initialization"
    )
    bf.set_defaults(func=cmd_body_fit)
    bl = bsub.add_parser("locate", help="locate laser spots of RGB frames on a fitted body")
    bl.add_argument("frames", nargs="+", help="RGB frames (PNG), or one .npy (N, H, W, 3)")
    bl.add_argument("--depth", required=True, help="the depth image (.npy, H x W)")
    bl.add_argument("--camera", required=True, help="camera JSON (DepthCamera.to_dict)")
    bl.add_argument("--fitted", required=True, help="the fitted body (SMPL topology)")
    bl.add_argument("--threshold", type=float, default=40.0, help="red rise, 0-255 (default: 40)")
    bl.add_argument("-o", "--output", help="JSON of the locations")
    bl.set_defaults(func=cmd_body_locate)

    i = sub.add_parser("info", help="what is in a model file")
    i.add_argument("model", help="model file")
    i.set_defaults(func=cmd_info)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shapeatlas`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError, RuntimeError, KeyError, MemoryError) as exc:
        print(f"shapeatlas {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
