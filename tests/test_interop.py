"""Files from the ecosystem (issue 13 §1): Statismo / Scalismo models as those tools write and
read them, 3D Slicer landmarks in their coordinate systems, scipy's RBFInterpolator
conventions, and pickling of every object a distributed engine ships to workers."""

from __future__ import annotations

import json
import pickle
import shutil
import warnings

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas import ShapeModel
from shapeatlas.io import read_landmarks, write_landmarks

h5py = pytest.importorskip("h5py")
trimesh = pytest.importorskip("trimesh")
scipy_interp = pytest.importorskip("scipy.interpolate")

MODELS = "statismo-models"


@pytest.fixture(scope="module")
def scalismo_file(data_dir):
    return require(data_dir / MODELS / "scalismo_asmData_model.h5")


@pytest.fixture(scope="module")
def mandibles_file(data_dir):
    return require(data_dir / MODELS / "statismo-cpp_mandibles.h5")


@pytest.fixture(scope="module")
def mandibles(mandibles_file):
    return ShapeModel.load(mandibles_file)


# ----------------------------------------------------------------------------- Scalismo's reader
# The datasets Scalismo's StatismoIO reads, with the type it casts them to: its HDF5 library hands
# unsigned 32-bit integers back as 64-bit ones, so `cells` must be signed 32-bit, as its own files
# have them.
_SCALISMO_READS = [
    "model/mean",
    "model/pcaBasis",
    "model/pcaVariance",
    "model/noiseVariance",
    "representer/points",
    "representer/cells",
    "version/majorVersion",
    "version/minorVersion",
]


def test_written_file_has_scalismo_dtypes(mandibles, scalismo_file, tmp_path):
    out = tmp_path / "m.h5"
    mandibles.save(out)
    with h5py.File(scalismo_file, "r") as theirs, h5py.File(out, "r") as ours:
        for key in _SCALISMO_READS:
            a, b = theirs[key], ours[key]
            assert (a.dtype.kind, a.dtype.itemsize) == (b.dtype.kind, b.dtype.itemsize), key
            assert a.ndim == b.ndim or a.size == b.size == 1, key
        assert ours["representer/cells"].dtype == np.int32
        for attr in ("name", "datasetType"):
            assert ours["representer"].attrs[attr].dtype.kind == "S"
        # Statismo reads cells as unsigned: int32 holds every index of a real model
        np.testing.assert_array_equal(ours["representer/cells"][()].T, mandibles.faces)


def test_written_file_reads_back_as_statismo_without_own_group(mandibles, tmp_path):
    """Another reader sees only the Statismo datasets: they alone give the same model (float32)."""
    out = tmp_path / "m.h5"
    mandibles.save(out)
    with h5py.File(out, "a") as h:
        del h["shapeatlas"]
    back = ShapeModel.load(out)
    np.testing.assert_allclose(back.mean, mandibles.mean, atol=1e-4)
    np.testing.assert_array_equal(back.faces, mandibles.faces)
    np.testing.assert_allclose(back.variance, mandibles.variance, rtol=1e-6)


# ----------------------------------------------------------------------------- versions
@pytest.mark.parametrize("shape", [(), (1,), (1, 1)])
def test_version_of_any_shape(mandibles_file, tmp_path, shape):
    path = tmp_path / "m.h5"
    shutil.copy(mandibles_file, path)
    with h5py.File(path, "a") as h:
        for k, v in (("majorVersion", 0), ("minorVersion", 9)):
            del h["version"][k]
            h["version"].create_dataset(k, data=np.full(shape, v, dtype=np.int32))
    m = ShapeModel.load(path)
    assert m.n_modes == 14


@pytest.mark.parametrize(("major", "minor"), [(0, 7), (2, 0), (1, 0)])
def test_unknown_versions_refused(mandibles_file, tmp_path, major, minor):
    path = tmp_path / "future.h5"
    shutil.copy(mandibles_file, path)
    with h5py.File(path, "a") as h:
        h["version/majorVersion"][()] = major
        h["version/minorVersion"][()] = minor
    with pytest.raises(ValueError, match=rf"future\.h5.*version {major}\.{minor} is not supported"):
        ShapeModel.load(path)


# ----------------------------------------------------------------------------- several models
def _faces_like_file(path, mandibles_file, scalismo_file):
    """A scalismo-faces-like file: /shape and /color models, the version at the root."""
    with (
        h5py.File(path, "w") as out,
        h5py.File(mandibles_file, "r") as a,
        h5py.File(scalismo_file, "r") as b,
    ):
        a.copy("version", out)
        for name, src in (("shape", a), ("color", b)):
            g = out.create_group(name)
            src.copy("model", g)
            src.copy("representer", g)


def test_group_selects_one_model(mandibles_file, scalismo_file, tmp_path):
    path = tmp_path / "faces.h5"
    _faces_like_file(path, mandibles_file, scalismo_file)
    shape = ShapeModel.load(path, group="/shape")
    ref = ShapeModel.load(mandibles_file)
    np.testing.assert_array_equal(shape.mean, ref.mean)
    np.testing.assert_array_equal(shape.faces, ref.faces)
    color = ShapeModel.load(path, group="color")
    assert color.n_points == 1400
    with pytest.raises(ValueError, match=r"several models \(/color, /shape\).*group="):
        ShapeModel.load(path)
    with pytest.raises(ValueError, match=r"`group` '/texture' is not a group"):
        ShapeModel.load(path, group="/texture")
    with pytest.raises(TypeError, match="`group`"):
        ShapeModel.load(path, group=1)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- the reference
def test_reference_that_is_not_the_mean_survives_a_round_trip(mandibles_file, tmp_path):
    """Scalismo's `model.reference` is the file's representer: saving must not replace it by
    the mean."""
    path = tmp_path / "ref.h5"
    shutil.copy(mandibles_file, path)
    with h5py.File(path, "a") as h:
        pts = h["representer/points"][()]
        pts[0] += 5.0  # the reference 5 mm off the mean along x
        h["representer/points"][()] = pts
        reference = pts.T.astype(np.float64)
    m = ShapeModel.load(path)
    np.testing.assert_array_equal(m.reference, reference)
    assert np.abs(m.reference - m.mean).max() == pytest.approx(5.0, abs=1e-3)
    for suffix in (".h5", ".npz"):
        out = tmp_path / f"again{suffix}"
        m.save(out)
        back = ShapeModel.load(out)
        np.testing.assert_array_equal(back.reference, reference)
        np.testing.assert_array_equal(back.mean, m.mean)
    with h5py.File(tmp_path / "again.h5", "r") as h:
        np.testing.assert_array_equal(h["representer/points"][()], reference.T.astype(np.float32))
    assert np.array_equal(pickle.loads(pickle.dumps(m)).reference, reference)
    assert np.array_equal(m.truncate(3).reference, reference)


def test_reference_defaults_to_mean_and_is_checked(mandibles):
    assert mandibles.reference is mandibles.mean or np.array_equal(
        mandibles.reference, mandibles.mean
    )
    with pytest.raises(ValueError, match=r"Expected `reference` to have shape \(7516, 3\)"):
        ShapeModel(mandibles.mean, mandibles.basis, mandibles.variance, reference=np.zeros((3, 3)))


# ----------------------------------------------------------------------------- tetrahedra
def test_tetrahedral_model_refused_by_name(mandibles_file, tmp_path):
    path = tmp_path / "tetra.h5"
    shutil.copy(mandibles_file, path)
    with h5py.File(path, "a") as h:
        rep = h["representer"]
        rep.attrs["datasetType"] = np.bytes_(b"TETRAHEDRAL_MESH")
        del rep["cells"]
        rep.create_dataset("cells", data=np.zeros((4, 160), dtype=np.int32))
    with pytest.raises(ValueError, match=r"tetra\.h5.*TETRAHEDRAL_MESH \(cells \(4, 160\)\)"):
        ShapeModel.load(path)


# ----------------------------------------------------------------------------- landmarks
def test_slicer_ras_fcsv_comes_back_in_lps(data_dir, tmp_path):
    path = require(data_dir / MODELS / "landmarks" / "SlicerIGT_ModelLandmarks.fcsv")
    raw = [
        line.split(",")
        for line in path.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    names, pts = read_landmarks(path)
    assert "# CoordinateSystem = 0" in path.read_text()  # RAS
    assert names == [r[11] for r in raw] and names[:2] == ["T1L", "T1R"]
    ras = np.array([[float(x) for x in r[1:4]] for r in raw])
    np.testing.assert_array_equal(pts, ras * [-1, -1, 1])
    # written back declaring LPS, read back the same
    out = tmp_path / "lps.fcsv"
    write_landmarks(out, pts, names)
    assert "# CoordinateSystem = LPS" in out.read_text()
    n2, p2 = read_landmarks(out)
    assert n2 == names
    np.testing.assert_array_equal(p2, pts)


def test_slicer3_fcsv_without_header_is_ras(data_dir):
    path = require(data_dir / MODELS / "landmarks" / "Slicer_slicer3.fcsv")
    names, pts = read_landmarks(path)
    assert len(names) == 56 and names[0] == "midsag2"  # label first, per its `columns` header
    np.testing.assert_array_equal(pts[0], [-12.5, 93.5, 7.5])


def test_mrk_json_round_trip_declares_lps(tmp_path):
    pts = np.array([[1.5, -2.25, 3.0], [10.0, 20.0, -30.125]])
    out = tmp_path / "F.mrk.json"
    write_landmarks(out, pts, ["nasion", "sella"])
    doc = json.loads(out.read_text())
    assert doc["@schema"].endswith("markups-schema-v1.0.3.json#")
    (markup,) = doc["markups"]
    assert markup["type"] == "Fiducial" and markup["coordinateSystem"] == "LPS"
    assert [cp["label"] for cp in markup["controlPoints"]] == ["nasion", "sella"]
    names, back = read_landmarks(out)
    assert names == ["nasion", "sella"]
    np.testing.assert_array_equal(back, pts)


def test_mrk_json_in_ras_is_converted_and_unplaced_points_skipped(tmp_path):
    doc = {
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
        "Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [
            {
                "type": "Fiducial",
                "coordinateSystem": "RAS",
                "controlPoints": [
                    {"id": "1", "label": "A", "position": [1.0, 2.0, 3.0]},
                    {"id": "2", "label": "B", "position": [0, 0, 0], "positionStatus": "undefined"},
                    {"id": "3", "label": "", "position": [-4.0, 5.0, 6.0]},
                ],
            }
        ],
    }
    path = tmp_path / "ras.mrk.json"
    path.write_text(json.dumps(doc))
    names, pts = read_landmarks(path)
    assert names == ["A", "3"]
    np.testing.assert_array_equal(pts, [[-1.0, -2.0, 3.0], [4.0, -5.0, 6.0]])
    doc["markups"][0]["coordinateSystem"] = "IJK"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"ras\.mrk\.json.*coordinate system 'IJK'"):
        read_landmarks(path)


# ----------------------------------------------------------------------------- scipy's RBF
@pytest.fixture(scope="module")
def rbf_data():
    rng = np.random.default_rng(7)
    return rng.random((40, 3)), rng.random((40, 3)), rng.random((25, 3))


@pytest.mark.parametrize("kernel", ["gaussian", "inverse_multiquadric", "inverse_quadratic"])
def test_degree_minus_one_does_not_warn_where_scipy_does_not(rbf_data, kernel):
    x, y, q = rbf_data
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ours = sa.RbfWarp(x, y, kernel=kernel, epsilon=2.0, degree=-1)
        theirs = scipy_interp.RBFInterpolator(x, y, kernel=kernel, epsilon=2.0, degree=-1)
    np.testing.assert_allclose(ours(q), theirs(q), atol=1e-8)


@pytest.mark.parametrize("kernel", ["linear", "thin_plate_spline", "cubic", "quintic"])
def test_default_degree_never_warns(rbf_data, kernel):
    x, y, q = rbf_data
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ours = sa.RbfWarp(x, y, kernel=kernel)
    assert ours.degree == (2 if kernel == "quintic" else 1)
    theirs = scipy_interp.RBFInterpolator(x, y, kernel=kernel, degree=ours.degree)
    np.testing.assert_allclose(ours(q), theirs(q), atol=1e-7)


def test_degree_below_minimum_warns_as_scipy(rbf_data):
    x, y, _ = rbf_data
    with pytest.warns(UserWarning, match="at least 2"):
        sa.RbfWarp(x, y, kernel="quintic", degree=1)


def test_singular_system_is_linalgerror(rbf_data):
    x, y, _ = rbf_data
    x = x.copy()
    x[5] = x[2]
    with pytest.raises(np.linalg.LinAlgError, match="rows 2 and 5"):
        sa.RbfWarp(x, y)
    with pytest.raises(ValueError):
        sa.RbfWarp(x, y)
    assert issubclass(sa.NumericalError, sa.ShapeatlasError)


@pytest.mark.parametrize("shape", [(40,), (40, 2)])
def test_complex_targets_as_scipy(rbf_data, shape):
    x, _, q = rbf_data
    rng = np.random.default_rng(3)
    y = rng.normal(size=shape) + 1j * rng.normal(size=shape)
    ours = sa.RbfWarp(x, y, kernel="thin_plate_spline")
    theirs = scipy_interp.RBFInterpolator(x, y, kernel="thin_plate_spline", degree=1)
    got = ours(q)
    assert np.iscomplexobj(got) and got.shape == (25, *shape[1:])
    np.testing.assert_allclose(got, theirs(q), atol=1e-8)
    np.testing.assert_allclose(ours(x), y, atol=1e-8)
    assert np.iscomplexobj(ours.coefficients) and ours.coefficients.shape[1] == (
        shape[1] if len(shape) > 1 else 1
    )


# ----------------------------------------------------------------------------- pickling
def _roundtrip(obj):
    return pickle.loads(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"kernel": "quintic"},
        {"kernel": "gaussian", "epsilon": 3.0, "degree": -1},
        {"kernel": "wendland", "epsilon": 1.5, "smoothing": 1e-3},
        {"centers": 12},
        {"smoothing": np.linspace(0, 1e-2, 40)},
    ],
)
def test_rbf_pickles_to_the_same_warp(rbf_data, kwargs):
    x, y, q = rbf_data
    w = sa.RbfWarp(x, y, **kwargs)
    w2 = _roundtrip(w)
    assert type(w2) is sa.RbfWarp
    np.testing.assert_array_equal(w2(q), w(q))
    np.testing.assert_array_equal(w2.centers, w.centers)
    assert (w2.kernel, w2.degree, w2.epsilon) == (w.kernel, w.degree, w.epsilon)


def test_rbf_pickle_is_immune_to_later_edits_of_the_inputs(rbf_data):
    x, y, q = (a.copy() for a in rbf_data)
    w = sa.RbfWarp(x, y)
    before = w(q)
    x += 1.0
    y *= 3.0
    np.testing.assert_array_equal(_roundtrip(w)(q), before)


def test_tps_and_complex_warps_pickle(rbf_data):
    x, y, q = rbf_data
    t = sa.ThinPlateSpline(x, y)
    t2 = _roundtrip(t)
    assert type(t2) is sa.ThinPlateSpline
    np.testing.assert_array_equal(t2(q), t(q))
    c = sa.RbfWarp(x, y[:, 0] + 1j * y[:, 1])
    np.testing.assert_array_equal(_roundtrip(c)(q), c(q))


def test_mesh_volume_view_model_atlas_pickle(mandibles):
    sphere = trimesh.creation.icosphere(3, radius=20.0)
    mesh = sa.Mesh(sphere.vertices, sphere.faces)
    m2 = _roundtrip(mesh)
    np.testing.assert_array_equal(m2.vertices, mesh.vertices)
    np.testing.assert_array_equal(m2.faces, mesh.faces)
    q = np.random.default_rng(0).normal(scale=30, size=(50, 3))
    np.testing.assert_array_equal(m2.signed_distance(q), mesh.signed_distance(q))

    vol = sa.voxelize(mesh, shape=(24, 24, 24), spacing=2.0, origin=(-23.0, -23.0, -23.0))
    v2 = _roundtrip(vol)
    np.testing.assert_array_equal(v2.data, vol.data)
    np.testing.assert_array_equal(v2.affine, vol.affine)

    c_arm = sa.View.from_c_arm(1000.0, 600.0, 0.5, (64, 48))
    view = sa.View(c_arm.matrix, 64, 48, mirrored=True)
    np.testing.assert_array_equal(_roundtrip(view).matrix, view.matrix)
    assert _roundtrip(view).mirrored

    m = _roundtrip(mandibles)
    np.testing.assert_array_equal(m.basis, mandibles.basis)
    np.testing.assert_array_equal(m.faces, mandibles.faces)
