"""Reading and writing meshes, landmarks and shape models.

- Meshes: PLY/STL/OBJ/OFF/GLB through trimesh, VTK/VTU through meshio (when installed).
- Landmarks: Scalismo JSON (``[{"id", "coordinates"}, ...]``), 3D Slicer markups (``.mrk.json``,
  Slicer 5's default, and FCSV), CSV (``name,x,y,z`` or ``x,y,z``). Coordinates are returned in
  **LPS** (the system of ITK, Scalismo and DICOM): Slicer files declared RAS (and old FCSV
  files, which declare nothing and are RAS) have x and y negated on read; Slicer files are
  written declaring LPS.
- Shape models: Statismo HDF5 (the 0.9 layout, cells as int32 as Scalismo writes them; 0.8
  accepted when reading; a group of a file holding several models with ``group=``) and
  ``.npz`` (no pickle) — see :meth:`shapeatlas.ShapeModel.save`.

Every write is atomic: a temporary file next to the target, then a rename.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._core import ShapeatlasError

if TYPE_CHECKING:
    from .mesh import MeshLike

__all__ = [
    "read_mesh",
    "write_mesh",
    "read_landmarks",
    "write_landmarks",
    "atomic_path",
]


_HOST = socket.gethostname().replace(".", "_").replace("-", "_") or "host"


def _remove_stale_temporaries(target: Path) -> None:
    """Remove the temporary files of writes to ``target`` whose process died (a writer killed
    with SIGKILL cannot clean up): ``.NAME.HOST-PID.XXXX.tmp`` of this host, PID not alive."""
    prefix = f".{target.name}.{_HOST}-"
    with contextlib.suppress(OSError):
        for entry in os.scandir(target.parent):
            name = entry.name
            if not (name.startswith(prefix) and name.endswith(".tmp")):
                continue
            pid_text = name[len(prefix) :].split(".", 1)[0]
            if not pid_text.isdigit() or int(pid_text) == os.getpid():
                continue
            try:
                os.kill(int(pid_text), 0)
            except ProcessLookupError:
                with contextlib.suppress(OSError):
                    os.remove(entry.path)
            except OSError:
                pass  # alive, another user's


@contextlib.contextmanager
def atomic_path(path: Any) -> Iterator[str]:
    """A temporary path next to ``path``; renamed onto it when the block succeeds, removed
    when it fails (so a failed write never leaves a truncated file behind). Temporaries left
    by killed writers of the same file on this host are removed first.

    Examples
    --------
    >>> import os, tempfile, shapeatlas as sa
    >>> path = os.path.join(tempfile.mkdtemp(), "out.txt")
    >>> with sa.io.atomic_path(path) as tmp:
    ...     with open(tmp, "w") as f:
    ...         _ = f.write("done")
    >>> open(path).read()
    'done'
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(target)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.{_HOST}-{os.getpid()}.", suffix=".tmp", dir=target.parent
    )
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

    Examples
    --------
    >>> import os, tempfile, trimesh, shapeatlas as sa
    >>> path = os.path.join(tempfile.mkdtemp(), "box.stl")
    >>> sa.io.write_mesh(path, trimesh.creation.box())
    >>> box = sa.io.read_mesh(path)
    >>> type(box).__name__, len(box.faces)
    ('Trimesh', 12)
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


def write_mesh(path: Any, mesh: MeshLike) -> None:
    """Write a mesh (``Mesh``, ``trimesh.Trimesh`` or ``(vertices, faces)``) atomically, the
    format from the suffix (trimesh's writers; VTK/VTU through meshio).

    Examples
    --------
    >>> import os, tempfile, trimesh, shapeatlas as sa
    >>> path = os.path.join(tempfile.mkdtemp(), "ball.ply")
    >>> sa.io.write_mesh(path, trimesh.creation.icosphere(2))
    >>> sa.io.read_mesh(path).faces.shape
    (320, 3)
    """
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


_RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])


def _coordinate_system(value: Any, where: str) -> str:
    """``"RAS"`` or ``"LPS"`` from a Slicer declaration (a name, or 0 = RAS, 1 = LPS)."""
    text = str(value).strip().upper()
    system = {"0": "RAS", "RAS": "RAS", "1": "LPS", "LPS": "LPS"}.get(text)
    if system is None:
        raise ShapeatlasError(f"{where} declares coordinate system {value!r}: expected RAS or LPS")
    return system


def _read_fcsv(p: Path, names: list[str], pts: list[list[float]]) -> None:
    system = "RAS"  # Slicer 3 / 4.0 files declare nothing: Slicer's world is RAS
    columns = ["id", "x", "y", "z", "ow", "ox", "oy", "oz", "vis", "sel", "lock", "label"]
    for line in p.read_text().splitlines():
        if not line.strip():
            continue
        if line.startswith("#"):
            key, _, value = line[1:].partition("=")
            key = key.strip().lower()
            if key == "coordinatesystem":
                system = _coordinate_system(value, "the CoordinateSystem header")
            elif key == "columns":
                columns = [c.strip().lower() for c in value.split(",")]
            continue
        cols = next(csv.reader([line]))
        at = {c: i for i, c in enumerate(columns)}
        x, y, z = (float(cols[at[c]]) for c in ("x", "y", "z"))
        label = cols[at["label"]] if "label" in at and at["label"] < len(cols) else ""
        names.append(label or cols[0])
        pts.append([x, y, z])
    if system == "RAS":
        pts[:] = [list(np.asarray(x) * _RAS_TO_LPS) for x in pts]


def _read_mrk_json(data: Any, names: list[str], pts: list[list[float]]) -> None:
    if not isinstance(data, dict) or not isinstance(data.get("markups"), list):
        raise ShapeatlasError("expected a Slicer markups file ({'markups': [...]})")
    for markup in data["markups"]:
        system = _coordinate_system(markup.get("coordinateSystem", "LPS"), "a markup")
        for i, cp in enumerate(markup.get("controlPoints", [])):
            if cp.get("positionStatus", "defined") != "defined":
                continue  # placeholders Slicer keeps for points not placed yet
            xyz = [float(c) for c in cp["position"]]
            if len(xyz) != 3:
                raise ShapeatlasError(f"control point {i} has {len(xyz)} coordinates, expected 3")
            names.append(str(cp.get("label") or cp.get("id") or len(names)))
            pts.append(list(np.asarray(xyz) * (_RAS_TO_LPS if system == "RAS" else 1.0)))


def read_landmarks(path: Any) -> tuple[list[str], NDArray[np.float64]]:
    """Landmark names and ``(L, 3)`` points, in LPS, from a Scalismo JSON, Slicer markups
    (``.mrk.json`` or ``.fcsv``) or CSV file.

    Slicer coordinates declared RAS (``"coordinateSystem": "RAS"``, ``# CoordinateSystem = 0``
    or ``RAS``, and FCSV files without the header, which Slicer reads as RAS) are converted
    to LPS (x and y negated); Scalismo JSON and CSV are returned as stored.

    Examples
    --------
    >>> import os, tempfile, shapeatlas as sa
    >>> path = os.path.join(tempfile.mkdtemp(), "points.json")
    >>> sa.io.write_landmarks(path, [[0.0, 0.0, 1.0]])
    >>> sa.io.read_landmarks(path)[1].shape
    (1, 3)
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
            if p.name.lower().endswith(".mrk.json") or (
                isinstance(data, dict) and "markups" in data
            ):
                _read_mrk_json(data, names, pts)
            elif not isinstance(data, list):
                raise ShapeatlasError(
                    "expected a list of {id, coordinates} (Scalismo) or a Slicer markups "
                    "document ({'markups': [...]})"
                )
            else:
                for i, item in enumerate(data):
                    names.append(str(item.get("id", i)))
                    xyz = [float(c) for c in item["coordinates"]]
                    if len(xyz) != 3:
                        raise ShapeatlasError(
                            f"landmark {i} has {len(xyz)} coordinates, expected 3"
                        )
                    pts.append(xyz)
        elif suffix == ".fcsv":
            _read_fcsv(p, names, pts)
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
            raise ShapeatlasError(
                f"unknown suffix {suffix!r} (expected .json, .mrk.json, .fcsv or .csv)"
            )
    except (KeyError, IndexError, TypeError, AttributeError, ValueError, OSError) as exc:
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: {exc}") from None
    arr = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if len(arr) == 0:
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: no landmarks in it")
    if not np.isfinite(arr).all():
        raise ShapeatlasError(f"Cannot read landmarks {str(p)!r}: non-finite coordinates")
    return names, arr


def write_landmarks(path: Any, points: Any, names: Any = None) -> None:
    """Write ``(L, 3)`` landmarks in LPS (with optional names) atomically: Scalismo JSON
    (``.json``), Slicer markups (``.mrk.json``, Slicer 5's format, or ``.fcsv``), both declaring
    LPS, or CSV.

    Examples
    --------
    >>> import os, tempfile, shapeatlas as sa
    >>> path = os.path.join(tempfile.mkdtemp(), "landmarks.json")
    >>> sa.io.write_landmarks(path, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], names=["a", "b"])
    >>> names, points = sa.io.read_landmarks(path)
    >>> names, points.tolist()
    (['a', 'b'], [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    """
    from ._checks import as_points

    pts = as_points(points, "points", dim=3)
    ids = [str(i) for i in range(len(pts))] if names is None else [str(n) for n in names]
    if len(ids) != len(pts):
        raise ShapeatlasError(f"Expected `names` to have {len(pts)} entries, got {len(ids)}")
    p = Path(path)
    suffix = p.suffix.lower()
    with atomic_path(p) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        if p.name.lower().endswith(".mrk.json"):
            json.dump(_mrk_json(ids, pts), f, indent=2)
        elif suffix == ".json":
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


def _mrk_json(ids: list[str], pts: NDArray[np.float64]) -> dict[str, Any]:
    """A Slicer 5 markups document (schema 1.0.3) of one fiducial list, in LPS."""
    schema = (
        "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/"
        "Resources/Schema/markups-schema-v1.0.3.json#"
    )
    points = [
        {
            "id": str(i + 1),
            "label": n,
            "description": "",
            "associatedNodeID": "",
            "position": [float(c) for c in x],
            "orientation": [-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0],
            "selected": True,
            "locked": False,
            "visibility": True,
            "positionStatus": "defined",
        }
        for i, (n, x) in enumerate(zip(ids, pts, strict=True))
    ]
    markup = {
        "type": "Fiducial",
        "coordinateSystem": "LPS",
        "coordinateUnits": "mm",
        "locked": False,
        "fixedNumberOfControlPoints": False,
        "labelFormat": "%N-%d",
        "lastUsedControlPointNumber": len(points),
        "controlPoints": points,
        "measurements": [],
    }
    return {"@schema": schema, "markups": [markup]}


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
        "reference": np.asarray(model.reference, dtype=np.float64),
        "components": dict(model.components),
    }


def _components_of(names: Any, ranges: Any) -> dict[str, tuple[int, int]] | None:
    """The components saved as names and ``(C, 2)`` ranges (None if not saved)."""
    if names is None:
        return None
    ns = [n.decode() if isinstance(n, bytes) else str(n) for n in np.asarray(names).reshape(-1)]
    r = np.asarray(ranges, dtype=np.int64).reshape(-1, 2)
    return {n: (int(a), int(b)) for n, (a, b) in zip(ns, r, strict=True)}


def _fixed(text: str) -> np.bytes_:
    """``text`` as a fixed-length ASCII HDF5 string."""
    return np.bytes_(text.encode("ascii", "replace"))


def write_tagged_npz(path: Any, tag: str, arrays: dict[str, Any]) -> None:
    """Write ``arrays`` to ``path`` as ``.npz`` (no pickles) with a ``format`` tag, atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, format=np.array(tag), **arrays)


def read_tagged_npz(path: Any, tag: str, writer: str) -> dict[str, Any]:
    """The arrays of a file :func:`write_tagged_npz` wrote with ``tag`` (``writer`` names the
    method that writes such files, for the error message)."""
    with np.load(path, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    if str(a.pop("format", "")) != tag:
        raise ShapeatlasError(
            f"Expected `path` to be a file written by {writer}, got a file without its format "
            f"tag: {path}"
        )
    return a


def save_model(model: Any, path: Any, extras: dict[str, Any] | None = None) -> None:
    """Write a :class:`~shapeatlas.ShapeModel` atomically; the format from the suffix.

    ``.h5``/``.hdf5``: Statismo 0.9 (``/version``, ``/model/{mean, pcaBasis, pcaVariance,
    noiseVariance}`` float32, ``/representer`` with the reference ``points (3, V)`` float32 and
    ``cells (3, F)`` int32 (as Scalismo writes them; Statismo reads them as unsigned),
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
            r.create_dataset("points", data=a["reference"].T.astype(np.float32))
            if a["faces"] is not None and len(a["faces"]):
                r.attrs["datasetType"] = _fixed("POLYGON_MESH")
                # int32, not uint32: Scalismo's HDF5 library hands unsigned 32-bit data back
                # as 64-bit integers and its reader fails on them
                r.create_dataset("cells", data=a["faces"].T.astype(np.int32))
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
            if a["components"]:
                # a multi-structure model: one representer with the merged faces, each
                # structure's point range here (Statismo and Scalismo ignore the group)
                comp = info.create_group("components")
                comp.create_dataset("names", data=np.array([_fixed(n) for n in a["components"]]))
                comp.create_dataset(
                    "ranges", data=np.array(list(a["components"].values()), dtype=np.int64)
                )
            own = h.create_group("shapeatlas")
            own.attrs["format"] = "shapeatlas-model-1"
            own.create_dataset("mean", data=a["mean"])
            own.create_dataset("basis", data=a["basis"])
            own.create_dataset("variance", data=a["variance"])
            own.create_dataset("reference", data=a["reference"])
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
        if a["components"]:
            arrays["component_names"] = np.array(list(a["components"]))
            arrays["component_ranges"] = np.array(list(a["components"].values()), dtype=np.int64)
        if np.array_equal(a["reference"], a["mean"]):
            del arrays["reference"]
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


def load_model_arrays(path: Any, group: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The arrays of a saved model (``mean (V, 3)``, ``basis``, ``variance``, ``faces``,
    ``total_variance``, ``noise_variance``, ``scores``, ``reference (V, 3)``) and its extras.

    Reads shapeatlas's own files and Statismo 0.9 / 0.8 HDF5 (0.8 stores the basis scaled by
    ``sqrt(variance)``; Scalismo's 1-element ``noiseVariance`` and MATLAB's 1-element version
    numbers are accepted; other format versions are refused, as Statismo and Scalismo do).
    ``group`` names the HDF5 group holding ``model`` and ``representer`` in files with
    several models (scalismo-faces: ``"/shape"``, ``"/color"``, ``"/expression"``).
    """
    p = Path(path)
    if not p.is_file():
        raise ShapeatlasError(f"Cannot load a model from {str(p)!r}: no such file")
    suffix = p.suffix.lower()
    if group is not None and not isinstance(group, str):
        raise TypeError(f"Expected `group` to be a string, got {type(group).__name__}")
    try:
        if suffix in (".h5", ".hdf5"):
            return _load_h5(p, group)
        if group is not None:
            raise ShapeatlasError("`group` applies to HDF5 files only")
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
                    "reference": z["reference"] if "reference" in z else z["mean"],
                    "components": _components_of(
                        z["component_names"] if "component_names" in z else None,
                        z["component_ranges"] if "component_ranges" in z else None,
                    ),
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


_KNOWN_VERSIONS = {(0, 8), (0, 9)}


def _scalar(ds: Any) -> Any:
    """The one value of a dataset or attribute of any shape (``()``, ``(1,)``, ``(1, 1)``)."""
    a = np.asarray(ds).reshape(-1)
    if a.size != 1:
        raise ShapeatlasError(f"expected one value, got {a.size}")
    v = a[0]
    return v.decode("ascii", "replace") if isinstance(v, bytes) else v


def _version(h: Any) -> tuple[int, int]:
    if "version" not in h:
        return (0, 8)  # Statismo 0.8 wrote no version group
    try:
        major = int(float(_scalar(h["version"]["majorVersion"])))
        minor = int(float(_scalar(h["version"]["minorVersion"])))
    except (KeyError, ValueError, TypeError) as exc:
        raise ShapeatlasError(f"unreadable /version ({exc})") from None
    if (major, minor) not in _KNOWN_VERSIONS:
        raise ShapeatlasError(
            f"Statismo format version {major}.{minor} is not supported (0.8 and 0.9 are)"
        )
    return major, minor


def _load_h5(p: Path, group: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    import h5py

    with h5py.File(p, "r") as f:
        h = f
        if group is not None:
            if group not in f or not isinstance(f[group], h5py.Group):
                raise ShapeatlasError(f"`group` {group!r} is not a group of the file")
            h = f[group]
        if "model" not in h or "mean" not in h["model"]:
            models = sorted(
                f"/{k}" for k, g in f.items() if isinstance(g, h5py.Group) and "model" in g
            )
            if group is None and models:
                raise ShapeatlasError(
                    f"the file holds several models ({', '.join(models)}): pass `group=` "
                    "to choose one"
                )
            raise ShapeatlasError(f"no {h.name.rstrip('/')}/model/mean: not a Statismo model")
        extras: dict[str, Any] = {}
        rep_group = h["representer"] if "representer" in h else None
        if rep_group is not None:
            kind = rep_group.attrs.get("datasetType", b"")
            kind = _scalar(kind) if np.size(kind) else ""
            cells = rep_group.get("cells")
            if str(kind).upper() in ("TETRAHEDRAL_MESH", "VOLUME_MESH") or (
                cells is not None and cells.ndim == 2 and 4 in cells.shape and 3 not in cells.shape
            ):
                raise ShapeatlasError(
                    f"its representer is a {kind or 'tetrahedral mesh'} (cells "
                    f"{tuple(cells.shape) if cells is not None else '?'}): shapeatlas loads "
                    "surface (POLYGON_MESH) and point-set models only"
                )
        reference = None
        if rep_group is not None and "points" in rep_group:
            pts = np.asarray(rep_group["points"], dtype=np.float64)
            if pts.ndim == 2 and pts.shape[0] == 3:
                reference = pts.T
        if "shapeatlas" in h:
            own = h["shapeatlas"]
            mean = np.asarray(own["mean"], dtype=np.float64)
            basis = np.asarray(own["basis"], dtype=np.float64)
            variance = np.asarray(own["variance"], dtype=np.float64)
            total = float(own.attrs["total_variance"])
            noise = float(own.attrs["noise_variance"])
            if "reference" in own:
                reference = np.asarray(own["reference"], dtype=np.float64)
            for k in own:
                if k not in ("mean", "basis", "variance", "reference"):
                    extras[k] = np.asarray(own[k])
            for k, val in own.attrs.items():
                if k not in ("format", "total_variance", "noise_variance", "has_faces"):
                    extras[k] = val
        else:
            major, minor = _version(h if "version" in h else f)
            flat = np.asarray(h["model"]["mean"], dtype=np.float64).reshape(-1)
            if flat.size % 3:
                raise ShapeatlasError(f"/model/mean has {flat.size} values, not 3 per point")
            mean = flat.reshape(-1, 3)
            basis = np.asarray(h["model"]["pcaBasis"], dtype=np.float64)
            variance = np.asarray(h["model"]["pcaVariance"], dtype=np.float64).reshape(-1)
            if (major, minor) < (0, 9):
                basis = basis / np.sqrt(np.where(variance > 0, variance, 1.0))
            noise = (
                float(_scalar(h["model"]["noiseVariance"]))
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
        components = None
        if "modelinfo" in h and "components" in h["modelinfo"]:
            g = h["modelinfo"]["components"]
            components = _components_of(np.asarray(g["names"]), np.asarray(g["ranges"]))
    if basis.shape != (mean.size, variance.size):
        raise ShapeatlasError(
            f"inconsistent sizes: mean {mean.shape}, basis {basis.shape}, variance {variance.shape}"
        )
    if reference is None or reference.shape != mean.shape:
        reference = mean
    return (
        {
            "mean": mean,
            "basis": basis,
            "variance": variance,
            "faces": faces,
            "total_variance": total,
            "noise_variance": noise,
            "scores": scores,
            "reference": reference,
            "components": components,
        },
        extras,
    )
