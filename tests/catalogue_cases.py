"""The bad-input catalogue over the public API (issue 13 §3), run by ``test_catalogue.py``.

Each case is an expression evaluated against the fixtures of :func:`setup` and what it must
give:

- ``("raise", regex)``: a ``ValueError``, ``TypeError`` or ``OSError`` whose message matches
  ``regex`` (the argument or file it names);
- ``("ok", None)``: a result with no NaN and no empty array where a value is due;
- ``("same", expr)``: exactly the result of the reference expression ``expr`` (other memory
  layouts, dtypes and containers of the same values).

Run as a script (``python catalogue_cases.py NAME...``) it evaluates the named cases in order
and prints ``START name`` before and one JSON line after each, so that the parent can count a
case that kills the interpreter as a crash and go on in a fresh process.
"""

from __future__ import annotations

import json
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

RAISE, OK, SAME = "raise", "ok", "same"
ALLOWED = (ValueError, TypeError, OSError)


def setup() -> dict[str, Any]:
    import trimesh

    import shapeatlas as sa

    tmp = Path(tempfile.mkdtemp(prefix="catalogue-"))
    sphere = trimesh.creation.icosphere(3, radius=10.0)
    mesh = sa.Mesh(sphere.vertices, sphere.faces)
    half = sphere.faces[sphere.triangles_center[:, 2] > 0]  # an open hemisphere
    used = np.unique(half)
    remap = np.full(len(sphere.vertices), -1)
    remap[used] = np.arange(len(used))
    open_mesh = sa.Mesh(sphere.vertices[used], remap[half])
    rng = np.random.default_rng(0)
    q = rng.normal(scale=12.0, size=(200, 3))
    src = rng.normal(size=(40, 3))
    pop = sa.synth.femur_population(6, seed=1)
    model = sa.ShapeModel.build(pop.meshes)
    model_path = tmp / "model.h5"
    model.save(model_path)
    (tmp / "text.h5").write_text("not a model\n")
    (tmp / "garbage.ply").write_bytes(b"\x00\x01garbage")
    (tmp / "bad.json").write_text("{not json")
    (tmp / "bad.nii").write_bytes(b"junk" * 10)
    trunc = tmp / "trunc.h5"
    trunc.write_bytes(model_path.read_bytes()[:2000])
    ct = rng.normal(size=(24, 24, 24)).astype(np.float32) * 100
    vol = sa.Volume(ct, spacing=1.5, origin=(-18.0, -18.0, -18.0))
    view = sa.View.from_c_arm(1000.0, 600.0, 1.0, (32, 32))
    # the source 600 mm before an isocentre 5 m along the beam: everything near 0 is behind it
    behind = sa.View.from_c_arm(1000.0, 600.0, 1.0, (32, 32), isocenter=(0.0, 5000.0, 0.0))
    warp = sa.RbfWarp(src, src**2)
    femur_files = []
    for i, m in enumerate(pop.meshes[:4]):
        femur_files.append(tmp / f"femur{i}.ply")
        m.export(femur_files[-1])
    bad = pop.meshes[4].copy()
    bad.vertices[7] = np.nan
    femur_files.append(tmp / "nan_femur.ply")
    trimesh.Trimesh(bad.vertices, bad.faces, process=False).export(femur_files[-1])
    return {
        "sa": sa,
        "np": np,
        "tmp": tmp,
        "sphere": sphere,
        "mesh": mesh,
        "open_mesh": open_mesh,
        "V": np.asarray(sphere.vertices),
        "F": np.asarray(sphere.faces),
        "q": q,
        "qF": np.asfortranarray(q),
        "qneg": q[::-1].copy()[::-1],
        "q32": q.astype(np.float32),
        "src": src,
        "warp": warp,
        "femur_files": femur_files,
        "pop": pop,
        "model": model,
        "model_path": model_path,
        "ct": ct,
        "vol": vol,
        "view": view,
        "behind": behind,
        "P": view.matrix,
    }


def _cases() -> dict[str, tuple[str, str, Any]]:
    c: dict[str, tuple[str, str, Any]] = {}

    def add(name: str, expr: str, kind: str, arg: Any = None) -> None:
        assert name not in c, name
        c[name] = (expr, kind, arg)

    # -- meshes: construction
    for tag, v in {
        "nan": "np.where(np.arange(len(V))[:, None] == 3, np.nan, V)",
        "inf": "V + np.inf * (np.arange(len(V))[:, None] == 0)",
        "huge": "V * 1e300",
        "2d": "V[:, :2]",
        "4d": "np.hstack([V, V[:, :1]])",
        "str": "'vertices'",
        "none": "None",
        "complex": "V + 1j",
        "ragged": "[[0, 0, 0], [1, 1]]",
        "empty": "np.zeros((0, 3))",
    }.items():
        add(f"Mesh.vertices_{tag}", f"sa.Mesh({v}, F)", RAISE, "vertices")
    for tag, f in {
        "out_of_range": "F + len(V)",
        "negative": "F - 1",
        "float": "F + 0.5",
        "2cols": "F[:, :2]",
        "empty": "np.zeros((0, 3), int)",
        "repeated_vertex": "np.array([[0, 0, 1]])",
        "str": "'faces'",
    }.items():
        add(f"Mesh.faces_{tag}", f"sa.Mesh(V, {f})", RAISE, "faces")
    add("Mesh.degenerate_face", "sa.Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]))", RAISE, "face")
    # -- meshes: queries
    for method in ("closest_points", "signed_distance", "contains", "winding_number"):
        for tag, pts in {
            "nan": "np.full((2, 3), np.nan)",
            "huge": "np.array([[1e300, 0.0, 0.0]])",
            "2d": "q[:, :2]",
            "3darray": "q[None]",
            "str": "'points'",
        }.items():
            add(f"Mesh.{method}_{tag}", f"mesh.{method}({pts})", RAISE, "points")
    for method in ("signed_distance", "winding_number", "contains"):
        for tag in ("qF", "qneg"):
            add(f"Mesh.{method}_layout_{tag}", f"mesh.{method}({tag})", SAME, f"mesh.{method}(q)")
        add(
            f"Mesh.{method}_float32",
            f"mesh.{method}(q32)",
            SAME,
            f"mesh.{method}(q32.astype(np.float64))",
        )
        add(f"Mesh.{method}_list", f"mesh.{method}(q.tolist())", SAME, f"mesh.{method}(q)")
    add(
        "Mesh.closest_points_empty",
        "mesh.closest_points(np.zeros((0, 3))).points.shape",
        SAME,
        "(0, 3)",
    )
    add(
        "Mesh.ray_cast_zero_direction",
        "mesh.ray_cast(q[:2], np.zeros((2, 3)))",
        RAISE,
        "directions",
    )
    add(
        "Mesh.ray_cast_huge_direction",
        "mesh.ray_cast(np.array([[-50.0, 0, 0]]), np.array([[1e300, 0, 0]]))[0]",
        SAME,
        "mesh.ray_cast(np.array([[-50.0, 0, 0]]), np.array([[1.0, 0, 0]]))[0]",
    )
    add("Mesh.ray_cast_mismatched", "mesh.ray_cast(q[:3], q[:2])", RAISE, "directions")
    # open meshes follow the winding-number rule (documented): inside = winding > 0.5
    add(
        "Mesh.open_contains_is_winding_rule",
        "bool((open_mesh.contains(q) == (open_mesh.winding_number(q) > 0.5)).all())",
        SAME,
        "True",
    )
    add(
        "Mesh.open_signed_distance_sign_is_winding_rule",
        "bool(((open_mesh.signed_distance(q) < 0) == open_mesh.contains(q)).all())",
        SAME,
        "True",
    )
    # voxelize's documented rule for open meshes: refused (its parity fill needs a closed one)
    add("voxelize.open_mesh_refused", "sa.voxelize(open_mesh, like=vol)", RAISE, "closed")
    add("Mesh.subdivide_negative", "mesh.subdivide(-1)", RAISE, "iterations")
    # -- volumes
    for tag, d in {
        "2d": "ct[0]",
        "complex": "ct + 1j",
        "str": "np.full((2, 2, 2), 'a')",
        "empty": "ct[:0]",
        "object": "np.empty((2, 2, 2), object)",
    }.items():
        add(f"Volume.data_{tag}", f"sa.Volume({d})", RAISE, "data")
    for tag, sp in {"zero": "0.0", "negative": "-1.0", "nan": "np.nan", "2": "(1.0, 1.0)"}.items():
        add(f"Volume.spacing_{tag}", f"sa.Volume(ct, spacing={sp})", RAISE, "spacing")
    add("Volume.origin_nan", "sa.Volume(ct, origin=(np.nan, 0, 0))", RAISE, "origin")
    add(
        "Volume.direction_singular", "sa.Volume(ct, direction=np.zeros((3, 3)))", RAISE, "direction"
    )
    add("Volume.from_nifti_garbage", "sa.Volume.from_nifti(tmp / 'bad.nii')", RAISE, "bad.nii")
    add(
        "Volume.from_nifti_missing",
        "sa.Volume.from_nifti(tmp / 'missing.nii')",
        RAISE,
        "missing.nii",
    )
    add("Volume.sample_order", "vol.sample(q, order=7)", RAISE, "order")
    add("Volume.sample_2d", "vol.sample(q[:, :2])", RAISE, "points")
    add("voxelize.no_grid", "sa.voxelize(mesh)", RAISE, "like|shape")
    add(
        "voxelize.shape_negative",
        "sa.voxelize(mesh, shape=(-1, 4, 4), spacing=1.0, origin=(0, 0, 0))",
        RAISE,
        "shape",
    )
    add(
        "mesh_from_volume.step_size_huge",
        "sa.mesh_from_volume(sa.voxelize(mesh, like=vol), step_size=100)",
        RAISE,
        "step_size",
    )
    add(
        "mesh_from_volume.level_outside",
        "sa.mesh_from_volume(sa.voxelize(mesh, like=vol), level=5.0)",
        RAISE,
        "level",
    )
    add(
        "Volume.layout_fortran_drr",
        "sa.drr(sa.Volume(np.asfortranarray(ct), spacing=1.5, origin=(-18.0, -18.0, -18.0)), view)",
        SAME,
        "sa.drr(vol, view)",
    )
    add(
        "Volume.layout_float64_drr",
        "sa.drr(sa.Volume(ct.astype(np.float64), spacing=1.5, origin=(-18.0, -18.0, -18.0)), view)",
        OK,
    )
    # -- views and X-ray rendering
    add("View.matrix_2x4", "sa.View(P[:2], 32, 32)", RAISE, "matrix")
    add("View.matrix_nan", "sa.View(P * np.nan, 32, 32)", RAISE, "matrix")
    add("View.width_zero", "sa.View(P, 0, 32)", RAISE, "width")
    add("View.height_negative", "sa.View(P, 32, -3)", RAISE, "height")
    add("View.width_float", "sa.View(P, 3.5, 32)", RAISE, "width")
    add("View.from_json_garbage", "sa.View.from_json('{not json')", RAISE, "JSON|json")
    add(
        "View.from_json_missing",
        "sa.View.from_json(str(tmp / 'missing.json'))",
        RAISE,
        "missing.json",
    )
    add("View.to_json_directory", "view.to_json(tmp)", RAISE, "directory")
    add(
        "View.from_c_arm_zero_distance",
        "sa.View.from_c_arm(0.0, 600.0, 1.0, (32, 32))",
        RAISE,
        "source_to_detector",
    )
    add(
        "View.from_c_arm_nan_angle",
        "sa.View.from_c_arm(1000.0, 600.0, 1.0, (32, 32), primary_angle=np.nan)",
        RAISE,
        "primary_angle",
    )
    add("View.project_2d", "view.project(q[:, :2])", RAISE, "points")
    add(
        "drr.nan_voxel",
        "sa.drr(sa.Volume(np.where(np.arange(24)[:, None, None] == 12, np.nan, "
        "ct), spacing=1.5, origin=(-18.0, -18.0, -18.0)), view)",
        RAISE,
        "volume",
    )
    add(
        "drr.inf_voxel",
        "sa.drr(sa.Volume(ct + np.float32(np.inf), spacing=1.5, "
        "origin=(-18.0, -18.0, -18.0)), view)",
        RAISE,
        "volume",
    )
    add("drr.behind_source", "sa.drr(vol, behind)", RAISE, "view")
    add(
        "drr.huge_view",
        "sa.drr(vol, sa.View.from_c_arm(1000.0, 600.0, 1e-3, (10**6, 10**6)))",
        RAISE,
        "width|memory",
    )
    add(
        "drr.labels_other_grid",
        "sa.drr(vol, view, labels=sa.Volume(np.ones((24, 24, 24), "
        "np.uint8), spacing=2.0), label_ids=[1])",
        RAISE,
        "labels",
    )
    add(
        "drr.labels_without_ids_means_nonzero",
        "sa.drr(vol, view, labels=sa.Volume(np.ones((24, 24, 24), "
        "np.uint8), spacing=1.5, origin=(-18.0, -18.0, -18.0)))",
        SAME,
        "sa.drr(vol, view)",
    )
    add("drr.label_ids_without_labels", "sa.drr(vol, view, label_ids=[1])", RAISE, "labels")
    # an open scan reaching behind the source keeps its visible part (clipped, not dropped)
    add(
        "project_mask.open_scan_around_the_source_clipped",
        "int(sa.project_mask(sa.Mesh(np.array([[-900.0, -900, 40], [900, -900, 40], "
        "[0, 900, 40]]), np.array([[0, 1, 2]])), sa.View.from_c_arm(1000.0, 600.0, 40.0, "
        "(32, 32))).sum() > 0)",
        SAME,
        "1",
    )
    add("drr.volume_not_volume", "sa.drr(ct, view)", RAISE, "volume")
    add("project_mask.behind_source", "sa.project_mask(mesh, behind)", RAISE, "view")
    add(
        "project_mask.huge_view",
        "sa.project_mask(mesh, sa.View.from_c_arm(1000.0, 600.0, 1e-3, (10**6, 10**6)))",
        RAISE,
        "width|memory",
    )
    add("silhouette.behind_source", "sa.silhouette(mesh, behind)", RAISE, "view")
    add("silhouette.not_a_mesh", "sa.silhouette('mesh', view)", RAISE, "mesh")
    add("ncc.shapes_differ", "sa.ncc(np.ones((4, 4)), np.ones((4, 5)))", RAISE, "shape")
    add(
        "mutual_information.bins_huge",
        "sa.mutual_information(ct[0], ct[1], bins=10**9)",
        RAISE,
        "bins",
    )
    add(
        "mutual_information.bins_zero", "sa.mutual_information(ct[0], ct[1], bins=0)", RAISE, "bins"
    )
    # -- RBF warps
    add(
        "RbfWarp.duplicate_points",
        "sa.RbfWarp(np.vstack([src, src[:1]]), np.vstack([src, src[:1]]))",
        RAISE,
        "distinct",
    )
    add("RbfWarp.kernel_unknown", "sa.RbfWarp(src, src, kernel='spline')", RAISE, "kernel")
    add(
        "RbfWarp.epsilon_negative",
        "sa.RbfWarp(src, src, kernel='gaussian', epsilon=-1.0)",
        RAISE,
        "epsilon",
    )
    add("RbfWarp.epsilon_missing", "sa.RbfWarp(src, src, kernel='gaussian')", RAISE, "epsilon")
    add("RbfWarp.degree_minus_two", "sa.RbfWarp(src, src, degree=-2)", RAISE, "degree")
    add("RbfWarp.target_rows", "sa.RbfWarp(src, src[:-1])", RAISE, "target")
    add("RbfWarp.smoothing_negative", "sa.RbfWarp(src, src, smoothing=-1.0)", RAISE, "smoothing")
    add("RbfWarp.call_wrong_dim", "warp(q[:, :2])", RAISE, "points")
    add("RbfWarp.call_nan", "warp(np.full((2, 3), np.nan))", RAISE, "points")
    add("RbfWarp.call_layout_fortran", "warp(qF)", SAME, "warp(q)")
    add("RbfWarp.call_layout_negative_stride", "warp(qneg)", SAME, "warp(q)")
    add("RbfWarp.call_float32", "warp(q32)", SAME, "warp(q32.astype(np.float64))")
    add("RbfWarp.centers_too_many", "sa.RbfWarp(src, src, centers=1000)", RAISE, "centers")
    # -- registration
    add("icp.nan_source", "sa.icp(np.full((5, 3), np.nan), mesh)", RAISE, "source")
    add("procrustes.mismatched", "sa.procrustes(src, src[:-1])", RAISE, "target|shape")
    add("procrustes.too_few", "sa.procrustes(src[:1], src[:1])", RAISE, "point|source")
    add(
        "procrustes.layout_fortran",
        "sa.procrustes(np.asfortranarray(src), src * 2).scale",
        SAME,
        "sa.procrustes(src, src * 2).scale",
    )
    add(
        "nonrigid_icp.template_vertex_on_no_face",
        "sa.nonrigid_icp((np.vstack([V, [[30.0, 30.0, 30.0]]]), F), sphere)",
        RAISE,
        "template.*on no face",
    )
    add("nonrigid_icp.gamma_nan", "sa.nonrigid_icp(sphere, sphere, gamma=np.nan)", RAISE, "gamma")
    add("nonrigid_icp.gamma_inf", "sa.nonrigid_icp(sphere, sphere, gamma=np.inf)", RAISE, "gamma")
    add(
        "nonrigid_icp.landmark_weight_nan",
        "sa.nonrigid_icp(sphere, sphere, landmark_weight=np.nan)",
        RAISE,
        "landmark_weight",
    )
    add(
        "nonrigid_icp.affine_iterations_negative",
        "sa.nonrigid_icp(sphere, sphere, affine_iterations=-1)",
        RAISE,
        "affine_iterations",
    )
    add(
        "nonrigid_icp.distance_threshold_zero",
        "sa.nonrigid_icp(sphere, sphere, distance_threshold=0.0)",
        RAISE,
        "distance_threshold",
    )
    add(
        "nonrigid_icp.stiffness_negative",
        "sa.nonrigid_icp(sphere, sphere, stiffness=[(-1.0, 0.0, 2)])",
        RAISE,
        "stiffness",
    )
    # -- models
    add("ShapeModel.build_one_shape", "sa.ShapeModel.build(pop.vertices[:1])", RAISE, "shapes")
    add(
        "ShapeModel.build_nan",
        "sa.ShapeModel.build(np.where(np.arange(6)[:, None, None] == 2, np.nan, pop.vertices))",
        RAISE,
        "shapes",
    )
    add(
        "ShapeModel.build_ragged",
        "sa.ShapeModel.build([pop.vertices[0], pop.vertices[1][:-1]])",
        RAISE,
        "shapes",
    )
    add(
        "ShapeModel.build_variance_kept_above_one",
        "sa.ShapeModel.build(pop.vertices, variance_kept=1.5)",
        RAISE,
        "variance_kept",
    )
    add(
        "ShapeModel.build_n_modes_zero",
        "sa.ShapeModel.build(pop.vertices, n_modes=0)",
        RAISE,
        "n_modes",
    )
    add(
        "ShapeModel.build_layout_fortran",
        "sa.ShapeModel.build(np.asfortranarray(pop.vertices)).variance",
        SAME,
        "sa.ShapeModel.build(pop.vertices).variance",
    )
    add(
        "ShapeModel.build_float32",
        "sa.ShapeModel.build(pop.vertices.astype(np.float32)).mean",
        SAME,
        "sa.ShapeModel.build(pop.vertices.astype(np.float32).astype(np.float64)).mean",
    )
    add("ShapeModel.project_wrong_shape", "model.project(pop.vertices[0][:-1])", RAISE, "shape")
    add(
        "ShapeModel.instance_wrong_length",
        "model.instance(np.ones(model.n_modes + 1))",
        RAISE,
        "beta",
    )
    add("ShapeModel.sample_zero", "model.sample(0)", RAISE, "n")
    add("ShapeModel.sample_huge", "model.sample(10**12)", RAISE, "n")
    add("ShapeModel.sample_bad_seed", "model.sample(2, seed=-1)", RAISE, "seed")
    add(
        "ShapeModel.posterior_index_out_of_range",
        "model.posterior(pop.vertices[0][:2], [0, 10**6])",
        RAISE,
        "indices",
    )
    add(
        "ShapeModel.posterior_noise_zero",
        "model.posterior(pop.vertices[0][:2], [0, 1], noise_variance=0.0)",
        RAISE,
        "noise_variance",
    )
    add("ShapeModel.truncate_zero", "model.truncate(0)", RAISE, "k")
    add("ShapeModel.load_missing", "sa.ShapeModel.load(tmp / 'missing.h5')", RAISE, "missing.h5")
    add("ShapeModel.load_text", "sa.ShapeModel.load(tmp / 'text.h5')", RAISE, "text.h5")
    add("ShapeModel.load_truncated", "sa.ShapeModel.load(tmp / 'trunc.h5')", RAISE, "trunc.h5")
    add("ShapeModel.load_bad_suffix", "sa.ShapeModel.load(tmp / 'bad.json')", RAISE, "bad.json")
    add("ShapeModel.save_bad_suffix", "model.save(tmp / 'model.txt')", RAISE, "model.txt")
    add("ShapeModel.save_to_directory", "model.save(tmp)", RAISE, "catalogue-")
    add("fit.nan_target", "sa.fit(model, np.full((10, 3), np.nan))", RAISE, "target")
    add("fit.bad_robust", "sa.fit(model, pop.vertices[0], robust='magic')", RAISE, "robust")
    add("fit.empty_target", "sa.fit(model, np.zeros((0, 3)))", RAISE, "target")
    # -- atlas
    for it in (0, 1):
        add(
            f"build_atlas.nan_vertex_file_named_iterations_{it}",
            "[r.name for r in "
            f"sa.build_atlas(femur_files, femur_files[0], iterations={it}, progress=False)"
            ".failures]",
            SAME,
            "['nan_femur']",
        )
    add(
        "build_atlas.iterations_negative",
        "sa.build_atlas(pop.meshes[:3], pop.meshes[0], iterations=-1, progress=False)",
        RAISE,
        "iterations",
    )
    add(
        "build_atlas.map_not_callable",
        "sa.build_atlas(pop.meshes[:3], pop.meshes[0], map=3, progress=False)",
        RAISE,
        "map",
    )
    # -- I/O
    add("read_mesh.garbage", "sa.io.read_mesh(tmp / 'garbage.ply')", RAISE, "garbage.ply")
    add("read_mesh.missing", "sa.io.read_mesh(tmp / 'missing.ply')", RAISE, "missing.ply")
    add("write_mesh.unknown_suffix", "sa.io.write_mesh(tmp / 'm.xyz', mesh)", RAISE, "m.xyz")
    add("read_landmarks.bad_json", "sa.io.read_landmarks(tmp / 'bad.json')", RAISE, "bad.json")
    add("read_landmarks.missing", "sa.io.read_landmarks(tmp / 'lm.fcsv')", RAISE, "lm.fcsv")
    add(
        "write_landmarks.names_mismatch",
        "sa.io.write_landmarks(tmp / 'lm.json', q[:3], ['a'])",
        RAISE,
        "names",
    )
    add("write_landmarks.2d", "sa.io.write_landmarks(tmp / 'lm.json', q[:3, :2])", RAISE, "points")
    return c


CASES = _cases()


def _nan_or_empty(x: Any) -> str | None:
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "fc" and np.isnan(x).any():
            return "NaN in the result"
        return None
    if isinstance(x, float) and np.isnan(x):
        return "NaN result"
    if isinstance(x, (tuple, list)):
        for v in x:
            bad = _nan_or_empty(v)
            if bad:
                return bad
    return None


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.shape(a) == np.shape(b) and np.array_equal(a, b))
    return bool(a == b)


def run(name: str, ns: dict[str, Any]) -> dict[str, Any]:
    expr, kind, arg = CASES[name]
    try:
        out = eval(expr, ns)  # noqa: S307 - the table above, not input
    except ALLOWED as exc:
        msg = f"{type(exc).__name__}: {exc}"
        if "internal error" in str(exc):
            return {"name": name, "status": "panic", "detail": msg}
        if kind != RAISE:
            return {"name": name, "status": "wrong", "detail": f"raised {msg}"}
        if not re.search(arg, str(exc)):
            return {"name": name, "status": "wrong", "detail": f"message lacks {arg!r}: {msg}"}
        return {"name": name, "status": "pass", "detail": msg}
    except BaseException as exc:  # noqa: BLE001 - anything else is a failure to report
        return {"name": name, "status": "wrong", "detail": f"{type(exc).__name__}: {exc}"}
    if kind == RAISE:
        return {"name": name, "status": "silent", "detail": f"returned {str(out)[:200]}"}
    bad = _nan_or_empty(out)
    if bad:
        return {"name": name, "status": "silent", "detail": bad}
    if kind == SAME:
        ref = eval(arg, ns)  # noqa: S307
        if not _equal(out, ref):
            return {"name": name, "status": "wrong", "detail": "differs from the reference"}
    return {"name": name, "status": "pass", "detail": ""}


if __name__ == "__main__":
    namespace = setup()
    for case in sys.argv[1:]:
        print(f"START {case}", flush=True)
        print(json.dumps(run(case, namespace)), flush=True)
