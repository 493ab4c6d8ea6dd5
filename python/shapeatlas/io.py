"""Reading and writing meshes, landmarks and shape models.

- Meshes: PLY/STL/OBJ/OFF/GLB through trimesh, VTK/VTU through meshio (when installed).
- Landmarks: Scalismo JSON (``[{"id", "coordinates"}, ...]``), 3D Slicer FCSV markups, CSV
  (``name,x,y,z`` or ``x,y,z``).
- Shape models: Statismo HDF5 (the 0.9 layout; Scalismo's reader does not open the files
  written here yet, its cells dtype differs; 0.8 accepted when
  reading) and ``.npz`` (no pickle) — see :meth:`shapeatlas.ShapeModel.save`.

Every write is atomic: a temporary file next to the target, then a rename.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._core import ShapeatlasError

__all__ = [
    "read_mesh",
    "write_mesh",
    "read_landmarks",
    "write_landmarks",
    "atomic_path",
]


@contextlib.contextmanager
def atomic_path(path: Any) -> Iterator[str]:
    """A temporary path next to ``path``; renamed onto it when the block succeeds, removed
    when it fails (so a failed write never leaves a truncated file behind)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    # mkstemp's file is private (0600): give it the mode a plain open() would (the target's
    # if it exists, else 0666 less the umask), so the rename does not change who can read it
    try:
        mode = target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    os.chmod(tmp, mode)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


_TRIMESH_SUFFIXES = {".ply", ".stl", ".obj", ".off", ".glb", ".gltf"}
_MESHIO_SUFFIXES = {".vtk", ".vtu", ".vtp"}


def read_mesh(path: Any) -> Any:
    """A ``trimesh.Trimesh`` read from ``path``: vertices and faces as stored (no merging, no
    reordering), except STL, whose triangles share no vertices: exact duplicates are merged.

    Raises
    ------
    ValueError
        Naming the file when it cannot be read, is not a triangle mesh, or is empty.
    """
    import trimesh

    p = Path(path)
    suffix = p.suffix.lower()
    if not p.is_file():
        raise ShapeatlasError(f"Cannot read mesh {str(p)!r}: no such file")
    mesh: Any
    try:
        if suffix in _MESHIO_SUFFIXES:
            import meshio

            m = meshio.read(p)
            tri = [c.data for c in m.cells if c.type == "triangle"]
            if not tri:
                raise ShapeatlasError("no triangle cells")
            mesh = trimesh.Trimesh(
                np.asarray(m.points, dtype=np.float64)[:, :3], np.vstack(tri), process=False
            )
        else:
            mesh = trimesh.load(p, process=False, force="mesh", maintain_order=True)
            if suffix == ".stl" and hasattr(mesh, "merge_vertices"):
                # STL stores every triangle's corners apart: unmerged, a template read from
                # STL has no connectivity (the registration's stiffness would tie nothing)
                mesh.merge_vertices()
    except ValueError as exc:
        raise ShapeatlasError(f"Cannot read mesh {str(p)!r}: {exc}") from None
    except (Exception, SystemExit) as exc:  # trimesh: many kinds; meshio: sys.exit(1)
        raise ShapeatlasError(f"Cannot read mesh {str(p)!r}: {type(exc).__name__}: {exc}") from None
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ShapeatlasError(f"Cannot read mesh {str(p)!r}: no triangles in it")
    return mesh


def write_mesh(path: Any, mesh: Any) -> None:
    """Write a mesh (``Mesh``, ``trimesh.Trimesh`` or ``(vertices, faces)``) atomically, the
    format from the suffix (trimesh's writers; VTK/VTU through meshio)."""
    import trimesh

    from .mesh import as_mesh

    m = as_mesh(mesh)
    p = Path(path)
    suffix = p.suffix.lower()
    with atomic_path(p) as tmp:
        if suffix in _MESHIO_SUFFIXES:
            import meshio

            meshio.write(
                tmp, meshio.Mesh(m.vertices, [("triangle", m.faces)]), file_format=suffix[1:]
            )
        elif suffix in _TRIMESH_SUFFIXES:
            trimesh.Trimesh(m.vertices, m.faces, process=False).export(tmp, file_type=suffix[1:])
        else:
            raise ShapeatlasError(f"Cannot write mesh {str(p)!r}: unknown suffix {suffix!r}")


def read_landmarks(path: Any) -> tuple[list[str], NDArray[np.float64]]:
    """Landmark names and ``(L, 3)`` points from a Scalismo JSON, Slicer FCSV or CSV file.

    FCSV coordinates are returned as stored (their ``CoordinateSystem`` header says RAS or
    LPS).
    """
    p = Path(path)
    if not p.is_file():
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: no such file")
    suffix = p.suffix.lower()
    names: list[str] = []
    pts: list[list[float]] = []
    try:
        if suffix == ".json":
            data = json.loads(p.read_text())
            if not isinstance(data, list):
                raise ShapeatlasError("expected a list of {id, coordinates}")
            for i, item in enumerate(data):
                names.append(str(item.get("id", i)))
                xyz = [float(c) for c in item["coordinates"]]
                if len(xyz) != 3:
                    raise ShapeatlasError(f"landmark {i} has {len(xyz)} coordinates, expected 3")
                pts.append(xyz)
        elif suffix == ".fcsv":
            for line in p.read_text().splitlines():
                if not line.strip() or line.startswith("#"):
                    continue
                cols = next(csv.reader([line]))
                pts.append([float(cols[1]), float(cols[2]), float(cols[3])])
                names.append(cols[11] if len(cols) > 11 and cols[11] else cols[0])
        elif suffix in (".csv", ".txt"):
            with open(p, newline="", encoding="utf-8") as f:
                for row in csv.reader(f):
                    if not row or row[0].startswith("#"):
                        continue
                    if len(row) < 3:
                        raise ShapeatlasError(
                            f"row {len(pts) + 1} has {len(row)} columns, expected x,y,z "
                            "(or name,x,y,z)"
                        )
                    try:
                        vals = [float(x) for x in row[-3:]]
                    except ValueError:
                        continue  # a header
                    names.append(row[0] if len(row) > 3 else str(len(names)))
                    pts.append(vals)
        else:
            raise ShapeatlasError(f"unknown suffix {suffix!r} (expected .json, .fcsv or .csv)")
    except (KeyError, IndexError, TypeError, AttributeError, ValueError, OSError) as exc:
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: {exc}") from None
    arr = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if len(arr) == 0:
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: no landmarks in it")
    if not np.isfinite(arr).all():
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: non-finite coordinates")
    return names, arr


def write_landmarks(path: Any, points: Any, names: Any = None) -> None:
    """Write ``(L, 3)`` landmarks (with optional names) atomically as Scalismo JSON, FCSV or CSV."""
    from ._checks import as_points

    pts = as_points(points, "points", dim=3)
    ids = [str(i) for i in range(len(pts))] if names is None else [str(n) for n in names]
    if len(ids) != len(pts):
        raise ShapeatlasError(f"Expected `names` to have {len(pts)} entries, got {len(ids)}")
    p = Path(path)
    suffix = p.suffix.lower()
    with atomic_path(p) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        if suffix == ".json":
            json.dump(
                [
                    {
                        "id": n,
                        "coordinates": [float(c) for c in x],
                        "uncertainty": {
                            "stddevs": [1, 1, 1],
                            "pcvectors": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                        },
                    }
                    for n, x in zip(ids, pts, strict=True)
                ],
                f,
            )
        elif suffix == ".fcsv":
            f.write("# Markups fiducial file version = 4.11\n# CoordinateSystem = LPS\n")
            f.write("# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n")
            w = csv.writer(f)
            for i, (n, x) in enumerate(zip(ids, pts, strict=True)):
                w.writerow(
                    [
                        f"vtkMRMLMarkupsFiducialNode_{i}",
                        *map(repr, map(float, x)),
                        0,
                        0,
                        0,
                        1,
                        1,
                        1,
                        0,
                        n,
                        "",
                        "",
                    ]
                )
        elif suffix in (".csv", ".txt"):
            w = csv.writer(f)
            w.writerow(["name", "x", "y", "z"])
            for n, x in zip(ids, pts, strict=True):
                w.writerow([n, *map(repr, map(float, x))])
        else:
            raise ShapeatlasError(f"Cannot write landmarks {str(p)!r}: unknown suffix {suffix!r}")


# ----------------------------------------------------------------------------- shape models
def _model_arrays(model: Any) -> dict[str, Any]:
    return {
        "mean": np.asarray(model.mean, dtype=np.float64),
        "basis": np.asarray(model.basis, dtype=np.float64),
        "variance": np.asarray(model.variance, dtype=np.float64),
        "faces": None if model.faces is None else np.asarray(model.faces, dtype=np.int64),
        "total_variance": float(model.total_variance),
        "noise_variance": float(model.noise_variance),
        "scores": None if model.scores is None else np.asarray(model.scores, dtype=np.float64),
    }


def _fixed(text: str) -> np.bytes_:
    """``text`` as a fixed-length ASCII HDF5 string."""
    return np.bytes_(text.encode("ascii", "replace"))


def save_model(model: Any, path: Any, extras: dict[str, Any] | None = None) -> None:
    """Write a :class:`~shapeatlas.ShapeModel` atomically; the format from the suffix.

    ``.h5``/``.hdf5``: Statismo 0.9 (``/version``, ``/model/{mean, pcaBasis, pcaVariance,
    noiseVariance}`` float32, ``/representer`` with ``points (3, V)`` and ``cells (3, F)``,
    ``/modelinfo/{build-time, scores (K, N)}``); shapeatlas's own float64 copy and any
    ``extras`` go to ``/shapeatlas``, which Statismo and Scalismo ignore. ``.npz``: float64
    arrays, no pickle.
    """
    import datetime

    a = _model_arrays(model)
    p = Path(path)
    suffix = p.suffix.lower()
    extras = extras or {}
    if suffix in (".h5", ".hdf5"):
        import h5py

        v, d = a["mean"].shape
        if d != 3:
            raise ShapeatlasError(
                f"Statismo HDF5 stores 3D meshes: the model's points are {d}D (use .npz)"
            )
        with atomic_path(p) as tmp, h5py.File(tmp, "w") as h:
            ver = h.create_group("version")
            ver.create_dataset("majorVersion", data=np.int32(0))
            ver.create_dataset("minorVersion", data=np.int32(9))
            m = h.create_group("model")
            m.create_dataset("mean", data=a["mean"].reshape(-1).astype(np.float32))
            m.create_dataset("pcaBasis", data=a["basis"].astype(np.float32))
            m.create_dataset("pcaVariance", data=a["variance"].astype(np.float32))
            m.create_dataset("noiseVariance", data=np.float32(a["noise_variance"]))
            # strings as fixed-length ASCII, as Statismo's HDF5Utils writes them (readers built
            # on older HDF5 Java bindings do not take variable-length strings)
            r = h.create_group("representer")
            r.attrs["name"] = _fixed("itkStandardMeshRepresenter")
            r.attrs["version"] = _fixed("0.1")
            r.create_dataset("points", data=a["mean"].T.astype(np.float32))
            if a["faces"] is not None and len(a["faces"]):
                r.attrs["datasetType"] = _fixed("POLYGON_MESH")
                r.create_dataset("cells", data=a["faces"].T.astype(np.uint32))
            else:  # no faces: a point set (Scalismo reads POLYGON_MESH only with cells)
                r.attrs["datasetType"] = _fixed("POINT_SET")
            info = h.create_group("modelinfo")
            now = _fixed(datetime.datetime.now().strftime("%a %b %d %H:%M:%S %Y"))
            info.create_dataset("build-time", data=now)
            # HDF5 readers choke on empty matrices: Statismo writes a 1x1 zero for "no scores"
            scores = a["scores"].T if a["scores"] is not None else np.zeros((1, 1))
            info.create_dataset("scores", data=scores)
            builder = info.create_group("modelBuilder-0")
            from . import __version__

            builder.create_dataset("builderName", data=_fixed(f"shapeatlas {__version__} PCA"))
            builder.create_dataset("buildTime", data=now)
            builder.create_group("dataInfo")
            params = builder.create_group("parameters")
            params.create_dataset("NoiseVariance", data=_fixed(repr(a["noise_variance"])))
            own = h.create_group("shapeatlas")
            own.attrs["format"] = "shapeatlas-model-1"
            own.create_dataset("mean", data=a["mean"])
            own.create_dataset("basis", data=a["basis"])
            own.create_dataset("variance", data=a["variance"])
            own.attrs["total_variance"] = a["total_variance"]
            own.attrs["noise_variance"] = a["noise_variance"]
            own.attrs["has_faces"] = a["faces"] is not None
            for k, val in extras.items():
                if isinstance(val, str):
                    own.attrs[k] = val
                else:
                    own.create_dataset(k, data=np.asarray(val))
    elif suffix == ".npz":
        arrays = {k: v for k, v in a.items() if isinstance(v, np.ndarray)}
        arrays["total_variance"] = np.float64(a["total_variance"])
        arrays["noise_variance"] = np.float64(a["noise_variance"])
        arrays["format"] = np.array("shapeatlas-model-1")
        for k, val in extras.items():
            arrays[f"extra_{k}"] = np.asarray(val)
        with atomic_path(p) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)  # type: ignore[arg-type]
    else:
        raise ShapeatlasError(
            f"Cannot save a model to {str(p)!r}: expected a .h5, .hdf5 or .npz suffix"
        )


def load_model_arrays(path: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The arrays of a saved model (``mean (V, 3)``, ``basis``, ``variance``, ``faces``,
    ``total_variance``, ``noise_variance``, ``scores``) and its extras.

    Reads shapeatlas's own files and Statismo 0.9 / 0.8 HDF5 (0.8 stores the basis scaled by
    ``sqrt(variance)``; Scalismo's 1-element ``noiseVariance`` is accepted).
    """
    p = Path(path)
    if not p.is_file():
        raise ShapeatlasError(f"Cannot load a model from {str(p)!r}: no such file")
    suffix = p.suffix.lower()
    try:
        if suffix in (".h5", ".hdf5"):
            return _load_h5(p)
        if suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                if "format" not in z or "mean" not in z:
                    raise ShapeatlasError("not a shapeatlas model file")
                a = {
                    "mean": z["mean"],
                    "basis": z["basis"],
                    "variance": z["variance"],
                    "faces": z["faces"] if "faces" in z else None,
                    "total_variance": float(z["total_variance"]),
                    "noise_variance": float(z["noise_variance"]),
                    "scores": z["scores"] if "scores" in z else None,
                }
                extras = {k[6:]: z[k] for k in z.files if k.startswith("extra_")}
            return a, extras
    except ValueError as exc:
        raise ShapeatlasError(f"Cannot load a model from {str(p)!r}: {exc}") from None
    except Exception as exc:  # truncated / foreign files: h5py, zipfile errors
        raise ShapeatlasError(
            f"Cannot load a model from {str(p)!r}: {type(exc).__name__}: {exc}"
        ) from None
    raise ShapeatlasError(
        f"Cannot load a model from {str(p)!r}: expected a .h5, .hdf5 or .npz suffix"
    )


def _load_h5(p: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    import h5py

    with h5py.File(p, "r") as h:
        if "model" not in h or "mean" not in h["model"]:
            raise ShapeatlasError("no /model/mean: not a Statismo model")
        extras: dict[str, Any] = {}
        if "shapeatlas" in h:
            own = h["shapeatlas"]
            mean = np.asarray(own["mean"], dtype=np.float64)
            basis = np.asarray(own["basis"], dtype=np.float64)
            variance = np.asarray(own["variance"], dtype=np.float64)
            total = float(own.attrs["total_variance"])
            noise = float(own.attrs["noise_variance"])
            for k in own:
                if k not in ("mean", "basis", "variance"):
                    extras[k] = np.asarray(own[k])
            for k, val in own.attrs.items():
                if k not in ("format", "total_variance", "noise_variance", "has_faces"):
                    extras[k] = val
        else:
            major = int(np.asarray(h["version"]["majorVersion"])) if "version" in h else 0
            minor = int(np.asarray(h["version"]["minorVersion"])) if "version" in h else 8
            flat = np.asarray(h["model"]["mean"], dtype=np.float64).reshape(-1)
            if flat.size % 3:
                raise ShapeatlasError(f"/model/mean has {flat.size} values, not 3 per point")
            mean = flat.reshape(-1, 3)
            basis = np.asarray(h["model"]["pcaBasis"], dtype=np.float64)
            variance = np.asarray(h["model"]["pcaVariance"], dtype=np.float64).reshape(-1)
            if (major, minor) < (0, 9):
                basis = basis / np.sqrt(np.where(variance > 0, variance, 1.0))
            noise = (
                float(np.asarray(h["model"]["noiseVariance"]).reshape(-1)[0])
                if "noiseVariance" in h["model"]
                else 0.0
            )
            total = float(variance.sum())
        faces = None
        if "representer" in h and "cells" in h["representer"]:
            cells = np.asarray(h["representer"]["cells"])
            if cells.size:
                faces = (cells.T if cells.shape[0] == 3 else cells).astype(np.int64)
        scores = None
        if "modelinfo" in h and "scores" in h["modelinfo"]:
            s = np.asarray(h["modelinfo"]["scores"], dtype=np.float64)
            if s.shape == (1, 1) and s[0, 0] == 0.0:
                s = s[:0]  # Statismo's dummy for "no scores"
            if s.size:
                scores = s.T
    if basis.shape != (mean.size, variance.size):
        raise ShapeatlasError(
            f"inconsistent sizes: mean {mean.shape}, basis {basis.shape}, variance {variance.shape}"
        )
    return (
        {
            "mean": mean,
            "basis": basis,
            "variance": variance,
            "faces": faces,
            "total_variance": total,
            "noise_variance": noise,
            "scores": scores,
        },
        extras,
    )
