"""File formats: Statismo HDF5 / npz shape models, atlases, landmarks and meshes (``shapeatlas.io``).

Statismo files are checked with raw h5py against the 0.9 layout Scalismo and Statismo read;
foreign (hand-written) 0.9 and 0.8 files are read back; bad files must raise ``ValueError``
naming the file; writes are atomic.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import fields

import numpy as np
import pytest
from conftest import require

import shapeatlas
from shapeatlas import Atlas, Mesh, RegistrationReport, ShapeModel
from shapeatlas.io import (
    atomic_path,
    read_landmarks,
    read_mesh,
    write_landmarks,
    write_mesh,
)

h5py = pytest.importorskip("h5py")
trimesh = pytest.importorskip("trimesh")

N_VERTICES = 7313
N_FACES = 14622


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def femurs(data_dir):
    folder = data_dir / "knee-ssm-synthetic" / "meshes"
    paths = [require(folder / f"S{i:03d}_Femur.ply") for i in range(1, 6)]
    meshes = [trimesh.load(p, process=False) for p in paths]
    for m in meshes:
        assert np.asarray(m.vertices).shape == (N_VERTICES, 3)
    return meshes


@pytest.fixture(scope="module")
def model(femurs):
    m = ShapeModel.build(femurs)
    assert m.n_modes == 4 and m.faces.shape == (N_FACES, 3)
    return m


@pytest.fixture(scope="module")
def atlas(femurs):
    lv = np.array([0, 1234, 4000, 7312])
    at = shapeatlas.build_atlas(
        femurs[:4],
        femurs[0],
        template_landmarks=lv,
        landmarks=[np.asarray(m.vertices)[lv] for m in femurs[:4]],
        iterations=0,
        progress=False,
        names=["S001_Femur", "S002_Femur", "S003_Femur", "S004_Femur"],
    )
    assert at.registered.shape == (4, N_VERTICES, 3)
    return at


def _orthonormal_basis(rng, p, k):
    q, _ = np.linalg.qr(rng.standard_normal((p, k)))
    return q


def _small_model(seed=0, v=10, k=3, n=5):
    """A synthetic ShapeModel with faces and scores (V points, K modes, N training shapes)."""
    rng = np.random.default_rng(seed)
    mean = rng.standard_normal((v, 3)) * 10
    basis = _orthonormal_basis(rng, v * 3, k)
    variance = np.sort(rng.uniform(0.5, 5.0, k))[::-1]
    faces = np.array([[i, i + 1, i + 2] for i in range(v - 2)], dtype=np.int64)
    scores = rng.standard_normal((n, k))
    return ShapeModel(
        mean,
        basis,
        variance,
        faces=faces,
        total_variance=float(variance.sum()) + 1.5,
        noise_variance=0.125,
        scores=scores,
    )


def _write_statismo(
    path,
    mean,
    basis,
    variance,
    faces,
    *,
    minor=9,
    noise=0.5,
    noise_shape=(),
    scale_basis=False,
):
    """A Statismo file as another program writes it (no /shapeatlas group)."""
    stored = basis * np.sqrt(variance) if scale_basis else basis
    with h5py.File(path, "w") as h:
        ver = h.create_group("version")
        ver.create_dataset("majorVersion", data=np.int32(0))
        ver.create_dataset("minorVersion", data=np.int32(minor))
        m = h.create_group("model")
        m.create_dataset("mean", data=mean.reshape(-1).astype(np.float32))
        m.create_dataset("pcaBasis", data=stored.astype(np.float32))
        m.create_dataset("pcaVariance", data=variance.astype(np.float32))
        m.create_dataset("noiseVariance", data=np.full(noise_shape, noise, dtype=np.float32))
        r = h.create_group("representer")
        r.attrs["name"] = "itkStandardMeshRepresenter"
        r.attrs["datasetType"] = "POLYGON_MESH"
        r.create_dataset("points", data=mean.T.astype(np.float32))
        r.create_dataset("cells", data=np.asarray(faces).T.astype(np.uint32))


def _assert_models_equal(a, b):
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.basis, b.basis)
    np.testing.assert_array_equal(a.variance, b.variance)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert a.noise_variance == b.noise_variance
    assert a.total_variance == b.total_variance
    assert a.mean.dtype == b.mean.dtype == np.float64
    assert a.basis.dtype == np.float64 and b.faces.dtype == np.int64


def _tmp_leftovers(folder):
    return sorted(n for n in os.listdir(folder) if n.startswith(".") and n.endswith(".tmp"))


def _reports_equal(a, b):
    assert type(a) is type(b) is RegistrationReport
    for f in fields(RegistrationReport):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), f.name
        else:
            assert x == y, f.name


# ----------------------------------------------------------------------------- 1. Statismo layout
def test_statismo_09_layout(model, tmp_path):
    path = tmp_path / "femur.h5"
    model.save(path)
    v, k, n = N_VERTICES, model.n_modes, 5
    p = 3 * v
    with h5py.File(path, "r") as h:
        for key, want in (("majorVersion", 0), ("minorVersion", 9)):
            d = h["version"][key]
            assert d.shape == () and d.dtype == np.int32
            assert int(d[()]) == want

        mean = h["model/mean"]
        assert mean.dtype == np.float32 and mean.shape == (p,)
        # point-interleaved: x0 y0 z0 x1 ...
        np.testing.assert_allclose(mean[:], model.mean.reshape(-1), rtol=1e-6, atol=1e-4)
        np.testing.assert_array_equal(mean[:6], model.mean[:2].reshape(-1).astype(np.float32))

        b = h["model/pcaBasis"]
        assert b.dtype == np.float32 and b.shape == (p, k)
        bb = b[:].astype(np.float64)
        np.testing.assert_allclose(bb.T @ bb, np.eye(k), atol=1e-5)
        np.testing.assert_allclose(bb, model.basis, atol=1e-6)

        var = h["model/pcaVariance"]
        assert var.dtype == np.float32 and var.shape == (k,)
        np.testing.assert_allclose(var[:], model.variance, rtol=1e-6)

        noise = h["model/noiseVariance"]
        assert noise.dtype == np.float32 and noise.shape == ()
        assert float(noise[()]) == pytest.approx(model.noise_variance, rel=1e-6)

        rep = h["representer"]
        for attr in ("name", "version", "datasetType"):
            # fixed-length ASCII strings, as Statismo writes them
            info = h5py.check_string_dtype(rep.attrs.get_id(attr).dtype)
            assert info is not None and info.encoding == "ascii" and info.length, attr
        assert rep.attrs["datasetType"].decode() == "POLYGON_MESH"
        assert rep.attrs["name"].decode() == "itkStandardMeshRepresenter"
        builder = h["modelinfo/modelBuilder-0"]
        assert builder["builderName"][()].decode().startswith("shapeatlas")
        assert {"buildTime", "dataInfo", "parameters"} <= set(builder)
        pts = rep["points"]
        assert pts.dtype == np.float32 and pts.shape == (3, v)
        np.testing.assert_array_equal(pts[:], model.mean.T.astype(np.float32))
        cells = rep["cells"]
        assert cells.dtype == np.int32 and cells.shape == (3, N_FACES)
        np.testing.assert_array_equal(cells[:], model.faces.T)

        assert "build-time" in h["modelinfo"]
        bt = h["modelinfo/build-time"][()]
        assert len(bt.decode() if isinstance(bt, bytes) else bt) >= 19  # ISO date and time
        scores = h["modelinfo/scores"]
        assert scores.shape == (k, n)
        np.testing.assert_array_equal(scores[:], model.scores.T)


def test_statismo_part_alone_reads_back(model, tmp_path):
    """Without shapeatlas's float64 copy (as Scalismo sees the file) the model is the same to
    float32 precision."""
    path = tmp_path / "femur.h5"
    model.save(path)
    with h5py.File(path, "a") as h:
        del h["shapeatlas"]
    m = ShapeModel.load(path)
    np.testing.assert_allclose(m.mean, model.mean, rtol=1e-6, atol=1e-4)
    np.testing.assert_allclose(m.basis, model.basis, atol=1e-6)
    np.testing.assert_allclose(m.variance, model.variance, rtol=1e-6)
    np.testing.assert_array_equal(m.faces, model.faces)
    np.testing.assert_array_equal(m.scores, model.scores)
    assert m.noise_variance == pytest.approx(model.noise_variance, rel=1e-6)


# ----------------------------------------------------------------------------- 2. round trips
@pytest.mark.parametrize("suffix", [".h5", ".hdf5", ".npz"])
def test_round_trip_knee(model, tmp_path, suffix):
    path = tmp_path / f"femur{suffix}"
    model.save(path)
    m = ShapeModel.load(path)
    _assert_models_equal(model, m)
    beta = np.array([1.5, -0.75, 2.0, 0.3])
    np.testing.assert_array_equal(m.instance(beta), model.instance(beta))
    np.testing.assert_array_equal(m.instance(beta[:2]), model.instance(beta[:2]))


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_round_trip_synthetic(tmp_path, suffix):
    model = _small_model()
    path = tmp_path / f"m{suffix}"
    model.save(str(path))  # str paths too
    m = ShapeModel.load(str(path))
    _assert_models_equal(model, m)
    assert m.total_variance == float(model.variance.sum()) + 1.5
    assert m.noise_variance == 0.125


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_round_trip_without_faces_and_scores(tmp_path, suffix):
    rng = np.random.default_rng(3)
    model = ShapeModel(rng.standard_normal((8, 3)), _orthonormal_basis(rng, 24, 2), [3.0, 1.0])
    path = tmp_path / f"m{suffix}"
    model.save(path)
    m = ShapeModel.load(path)
    assert m.faces is None and m.scores is None
    np.testing.assert_array_equal(m.mean, model.mean)
    np.testing.assert_array_equal(m.basis, model.basis)
    np.testing.assert_array_equal(m.variance, [3.0, 1.0])


def test_npz_has_no_object_arrays(model, tmp_path):
    path = tmp_path / "femur.npz"
    model.save(path)
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}  # raises if anything needs pickle
    assert all(a.dtype != object for a in arrays.values())
    np.testing.assert_array_equal(arrays["mean"], model.mean)
    np.testing.assert_array_equal(arrays["basis"], model.basis)
    np.testing.assert_array_equal(arrays["faces"], model.faces)
    assert arrays["mean"].dtype == np.float64


def test_2d_model_npz_only(tmp_path):
    rng = np.random.default_rng(4)
    model = ShapeModel.build(rng.standard_normal((6, 12, 2)))
    model.save(tmp_path / "m.npz")
    m = ShapeModel.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(m.mean, model.mean)
    np.testing.assert_array_equal(m.basis, model.basis)
    with pytest.raises(ValueError, match="3D"):
        model.save(tmp_path / "m.h5")
    assert not (tmp_path / "m.h5").exists()


# ----------------------------------------------------------------------------- 3. foreign files
@pytest.fixture
def parts():
    rng = np.random.default_rng(7)
    v, k = 12, 3
    mean = rng.standard_normal((v, 3)).astype(np.float32).astype(np.float64) * 4
    basis = _orthonormal_basis(rng, 3 * v, k).astype(np.float32).astype(np.float64)
    variance = np.array([9.0, 4.0, 0.25])
    faces = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 11], [7, 8, 9], [9, 10, 6]])
    return mean, basis, variance, faces


def test_foreign_statismo_09(tmp_path, parts):
    mean, basis, variance, faces = parts
    path = tmp_path / "scalismo.h5"
    _write_statismo(path, mean, basis, variance, faces, noise=0.5)
    m = ShapeModel.load(path)
    np.testing.assert_array_equal(m.mean, mean)  # float32-exact values
    np.testing.assert_array_equal(m.basis, basis)
    np.testing.assert_array_equal(m.variance, variance)
    np.testing.assert_array_equal(m.faces, faces)
    assert m.faces.dtype == np.int64
    assert m.noise_variance == 0.5
    assert m.total_variance == pytest.approx(variance.sum())
    assert m.scores is None


def test_foreign_statismo_08_scaled_basis(tmp_path, parts):
    mean, basis, variance, faces = parts
    path = tmp_path / "statismo08.h5"
    _write_statismo(path, mean, basis, variance, faces, minor=8, scale_basis=True)
    with h5py.File(path, "r") as h:  # the file really holds the scaled basis
        norms = np.linalg.norm(h["model/pcaBasis"][:], axis=0)
        np.testing.assert_allclose(norms, np.sqrt(variance), rtol=1e-5)
    m = ShapeModel.load(path)
    np.testing.assert_allclose(m.basis.T @ m.basis, np.eye(3), atol=1e-6)
    np.testing.assert_allclose(m.basis, basis, atol=1e-6)
    np.testing.assert_array_equal(m.variance, variance)
    np.testing.assert_array_equal(m.mean, mean)
    np.testing.assert_array_equal(m.faces, faces)
    # the instance is what the 0.8 file means: mean + scaled basis @ beta
    beta = np.array([1.0, -2.0, 0.5])
    flat = mean.reshape(-1) + (basis * np.sqrt(variance)) @ beta
    np.testing.assert_allclose(m.instance(beta), flat.reshape(-1, 3), atol=1e-5)


def test_foreign_09_is_not_rescaled(tmp_path, parts):
    """0.9 stores the orthonormal basis: reading it must not divide by sqrt(variance)."""
    mean, basis, variance, faces = parts
    path = tmp_path / "s09.h5"
    _write_statismo(path, mean, basis, variance, faces, minor=9)
    m = ShapeModel.load(path)
    np.testing.assert_allclose(np.linalg.norm(m.basis, axis=0), 1.0, atol=1e-6)


def test_foreign_scalismo_noise_array(tmp_path, parts):
    mean, basis, variance, faces = parts
    path = tmp_path / "scalismo_noise.h5"
    _write_statismo(path, mean, basis, variance, faces, noise=0.25, noise_shape=(1,))
    with h5py.File(path, "r") as h:
        assert h["model/noiseVariance"].shape == (1,)
    m = ShapeModel.load(path)
    assert m.noise_variance == 0.25
    np.testing.assert_array_equal(m.mean, mean)
    np.testing.assert_array_equal(m.basis, basis)
    np.testing.assert_array_equal(m.faces, faces)


# ----------------------------------------------------------------------------- 4. bad files
def _raises_naming(path, fn=ShapeModel.load, match=None):
    with pytest.raises(ValueError, match=match) as exc:
        fn(path)
    assert str(path) in str(exc.value)
    return exc.value


def test_load_missing_file(tmp_path):
    _raises_naming(tmp_path / "nope.h5", match="no such file")
    _raises_naming(tmp_path / "nope.npz", match="no such file")


def test_load_truncated_h5(tmp_path):
    path = tmp_path / "trunc.h5"
    _small_model(v=200, k=4).save(path)
    size = path.stat().st_size
    with open(path, "r+b") as f:
        f.truncate(size // 2)
    assert path.stat().st_size == size // 2
    _raises_naming(path)


def test_load_truncated_npz(tmp_path):
    path = tmp_path / "trunc.npz"
    _small_model(v=200, k=4).save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _raises_naming(path)


def test_load_text_file_named_h5(tmp_path):
    path = tmp_path / "notes.h5"
    path.write_text("this is not an HDF5 file\n" * 20)
    _raises_naming(path)


def test_load_h5_without_model(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as h:
        h.create_dataset("image", data=np.zeros((4, 4)))
    _raises_naming(path, match="/model")


def test_load_npz_not_a_model(tmp_path):
    path = tmp_path / "arrays.npz"
    np.savez(path, x=np.arange(6.0), mean=np.zeros(3))
    _raises_naming(path, match="not a shapeatlas model")


def test_unknown_suffix(tmp_path):
    model = _small_model()
    path = tmp_path / "model.txt"
    with pytest.raises(ValueError) as exc:
        model.save(path)
    assert str(path) in str(exc.value)
    assert not path.exists()
    assert _tmp_leftovers(tmp_path) == []
    path.write_text("1 2 3\n")
    _raises_naming(path, match="suffix")


def test_inconsistent_sizes(tmp_path, parts):
    _, basis, variance, faces = parts
    path = tmp_path / "bad_sizes.h5"
    mean = np.arange(30.0).reshape(10, 3)  # 30 values, the basis has 27 rows
    _write_statismo(path, mean, basis[:27], variance, faces[:1])
    _raises_naming(path, match="inconsistent sizes")


def test_mean_not_multiple_of_three(tmp_path, parts):
    _, basis, variance, faces = parts
    path = tmp_path / "bad_mean.h5"
    _write_statismo(path, np.arange(28.0), basis[:28], variance, faces[:1])
    _raises_naming(path, match="28 values")


# ----------------------------------------------------------------------------- 5. atomic writes
def test_atomic_h5_write_failure_keeps_original(tmp_path, monkeypatch):
    good = _small_model(seed=1)
    path = tmp_path / "model.h5"
    good.save(path)
    before = path.read_bytes()

    original = h5py.Group.create_dataset
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(args[0] if args else kwargs.get("name"))
        if len(calls) > 3:
            raise RuntimeError("disk full")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    with pytest.raises(RuntimeError, match="disk full"):
        _small_model(seed=2).save(path)
    monkeypatch.undo()
    assert len(calls) == 4  # failed midway, after writing some datasets

    assert path.read_bytes() == before
    _assert_models_equal(ShapeModel.load(path), good)
    assert _tmp_leftovers(tmp_path) == []
    assert os.listdir(tmp_path) == ["model.h5"]


def test_atomic_npz_write_failure_keeps_original(tmp_path, monkeypatch):
    good = _small_model(seed=1)
    path = tmp_path / "model.npz"
    good.save(path)
    before = path.read_bytes()

    def failing(f, **arrays):
        f.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", failing)
    with pytest.raises(OSError, match="disk full"):
        _small_model(seed=2).save(path)
    monkeypatch.undo()

    assert path.read_bytes() == before
    _assert_models_equal(ShapeModel.load(path), good)
    assert os.listdir(tmp_path) == ["model.npz"]


def test_atomic_overwrite_succeeds(tmp_path):
    path = tmp_path / "model.h5"
    _small_model(seed=1).save(path)
    new = _small_model(seed=2)
    new.save(path)
    _assert_models_equal(ShapeModel.load(path), new)
    assert os.listdir(tmp_path) == ["model.h5"]


def test_atomic_path_success(tmp_path):
    target = tmp_path / "sub" / "dir" / "out.bin"  # missing parents are created
    with atomic_path(target) as tmp:
        name = os.path.basename(tmp)
        assert os.path.dirname(tmp) == str(target.parent)
        assert name.startswith(".out.bin.") and name.endswith(".tmp")
        assert os.path.exists(tmp) and not target.exists()
        with open(tmp, "wb") as f:
            f.write(b"\x00\x01payload")
    assert target.read_bytes() == b"\x00\x01payload"
    assert os.listdir(target.parent) == ["out.bin"]


def test_atomic_path_failure(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("original")
    with pytest.raises(KeyError):
        with atomic_path(str(target)) as tmp:
            with open(tmp, "w") as f:
                f.write("partial")
            raise KeyError("boom")
    assert target.read_text() == "original"
    assert os.listdir(tmp_path) == ["out.txt"]
    # a failure before anything is written leaves no file at all
    fresh = tmp_path / "fresh.txt"
    with pytest.raises(RuntimeError):
        with atomic_path(fresh):
            raise RuntimeError
    assert os.listdir(tmp_path) == ["out.txt"]


def test_atomic_write_keeps_usual_permissions(tmp_path):
    umask = os.umask(0o022)
    try:
        path = tmp_path / "m.npz"
        _small_model().save(path)
        assert path.stat().st_mode & 0o777 == 0o644
        os.chmod(path, 0o640)  # an existing file keeps its mode when written over
        _small_model().save(path)
        assert path.stat().st_mode & 0o777 == 0o640
    finally:
        os.umask(umask)


# ----------------------------------------------------------------------------- 6. atlas files
@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_atlas_round_trip(atlas, tmp_path, suffix):
    path = tmp_path / f"atlas{suffix}"
    atlas.save(path)
    a = Atlas.load(path)
    assert isinstance(a, Atlas)
    _assert_models_equal(atlas, a)
    np.testing.assert_array_equal(a.registered, atlas.registered)
    np.testing.assert_array_equal(a.aligned, atlas.aligned)
    assert a.registered.shape == a.aligned.shape == (4, N_VERTICES, 3)
    assert a.names == ["S001_Femur", "S002_Femur", "S003_Femur", "S004_Femur"]
    assert a.names == atlas.names
    assert len(a.report) == len(atlas.report) == 4
    for x, y in zip(atlas.report, a.report, strict=True):
        _reports_equal(x, y)
    assert [r.name for r in a.report] == atlas.names
    assert a.failures == []
    np.testing.assert_array_equal(a.landmark_vertices, [0, 1234, 4000, 7312])
    assert a.landmark_vertices.dtype == np.int64


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_atlas_file_loads_as_model(atlas, tmp_path, suffix):
    path = tmp_path / f"atlas{suffix}"
    atlas.save(path)
    m = ShapeModel.load(path)
    assert type(m) is ShapeModel
    np.testing.assert_array_equal(m.mean, atlas.mean)
    np.testing.assert_array_equal(m.basis, atlas.basis)
    np.testing.assert_array_equal(m.variance, atlas.variance)
    np.testing.assert_array_equal(m.faces, atlas.faces)


def test_atlas_h5_is_statismo(atlas, tmp_path):
    path = tmp_path / "atlas.h5"
    atlas.save(path)
    with h5py.File(path, "r") as h:
        assert int(h["version/minorVersion"][()]) == 9
        assert h["model/pcaBasis"].shape == (3 * N_VERTICES, atlas.n_modes)
        np.testing.assert_array_equal(h["representer/cells"][:], atlas.faces.T)


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_plain_model_loads_as_empty_atlas(model, tmp_path, suffix):
    path = tmp_path / f"model{suffix}"
    model.save(path)
    a = Atlas.load(path)
    assert a.names == [] and a.report == []
    assert a.registered.shape == (0, N_VERTICES, 3)
    assert a.aligned.shape == (0, N_VERTICES, 3)
    assert a.landmark_vertices is None
    np.testing.assert_array_equal(a.mean, model.mean)
    np.testing.assert_array_equal(a.basis, model.basis)


# ----------------------------------------------------------------------------- 7. landmarks
def _awkward_points(n=5, seed=11):
    rng = np.random.default_rng(seed)
    pts = rng.standard_normal((n, 3)) * 123.456789
    pts[0] = [0.1, 1 / 3, -2 / 7]  # floats that need all 17 digits
    pts[1] = [1e-300, -5e300, 0.0]
    return pts


@pytest.mark.parametrize("suffix", [".json", ".fcsv", ".csv"])
def test_landmarks_round_trip(tmp_path, suffix):
    pts = _awkward_points()
    names = ["A", "tip, medial", 'quote "q"', "ü", "5"]
    path = tmp_path / f"lm{suffix}"
    write_landmarks(path, pts, names)
    got_names, got = read_landmarks(path)
    assert got_names == names
    assert got.dtype == np.float64 and got.shape == (5, 3)
    np.testing.assert_array_equal(got, pts)  # exact: repr of floats
    assert os.listdir(tmp_path) == [f"lm{suffix}"]


@pytest.mark.parametrize("suffix", [".json", ".fcsv", ".csv"])
def test_landmarks_default_names(tmp_path, suffix):
    pts = _awkward_points(3)
    path = tmp_path / f"lm{suffix}"
    write_landmarks(path, pts)
    names, got = read_landmarks(path)
    assert names == ["0", "1", "2"]
    np.testing.assert_array_equal(got, pts)


def test_landmarks_json_is_scalismo(tmp_path):
    pts = _awkward_points(2)
    path = tmp_path / "lm.json"
    write_landmarks(path, pts, ["a", "b"])
    data = json.loads(path.read_text())
    assert [d["id"] for d in data] == ["a", "b"]
    np.testing.assert_array_equal([d["coordinates"] for d in data], pts)
    assert data[0]["uncertainty"]["stddevs"] == [1, 1, 1]


def test_landmarks_fcsv_is_slicer(tmp_path):
    pts = _awkward_points(3)
    path = tmp_path / "lm.fcsv"
    write_landmarks(path, pts, ["L1", "L2", "L3"])
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# Markups fiducial file version")
    assert any(line.startswith("# columns = id,x,y,z") for line in lines)
    rows = list(csv.reader(line for line in lines if not line.startswith("#")))
    assert len(rows) == 3
    assert all(len(r) == 14 for r in rows)
    assert [r[11] for r in rows] == ["L1", "L2", "L3"]
    np.testing.assert_array_equal([[float(x) for x in r[1:4]] for r in rows], pts)


def test_landmarks_real_scalismo_json(data_dir):
    path = require(data_dir / "verse-l1-vertebrae" / "ref_20.json")
    names, pts = read_landmarks(path)
    with open(path) as f:
        data = json.load(f)
    assert names == [str(d["id"]) for d in data]
    np.testing.assert_array_equal(pts, np.array([d["coordinates"] for d in data], dtype=float))
    assert pts.shape == (len(data), 3) and len(data) >= 3
    assert names[:2] == ["A", "B"]
    np.testing.assert_array_equal(
        pts[0], [30.556007385253906, 9.555087089538574, 6.153302192687988]
    )


def test_landmarks_hand_written_fcsv(tmp_path):
    path = tmp_path / "slicer.fcsv"
    path.write_text(
        "# Markups fiducial file version = 4.10\n"
        "# CoordinateSystem = 0\n"
        "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
        "vtkMRMLMarkupsFiducialNode_0,-12.5,30.25,7,0,0,0,1,1,1,0,F-1,femoral head,vtkMRMLModelNode4\n"
        "\n"
        'vtkMRMLMarkupsFiducialNode_1,1e-3,-0.5,120.125,0,0,0,1,1,1,0,"Lat, epicondyle",,\n'
        "vtkMRMLMarkupsFiducialNode_2,4,5,6,0,0,0,1,1,1,0,,,\n"
    )
    names, pts = read_landmarks(path)
    assert names == ["F-1", "Lat, epicondyle", "vtkMRMLMarkupsFiducialNode_2"]  # empty label: id
    # CoordinateSystem = 0 is RAS: returned in LPS (x and y negated)
    np.testing.assert_array_equal(pts, [[12.5, -30.25, 7.0], [-1e-3, 0.5, 120.125], [-4, -5, 6]])


def test_landmarks_csv_variants(tmp_path):
    expected = np.array([[1.0, 2.0, 3.0], [-4.5, 5.25, 6e-3]])
    cases = {
        "named_header.csv": "name,x,y,z\na,1,2,3\nb,-4.5,5.25,6e-3\n",
        "named.csv": "a,1,2,3\nb,-4.5,5.25,6e-3\n",
        "header.csv": "x,y,z\n1,2,3\n-4.5,5.25,6e-3\n",
        "plain.csv": "1,2,3\n-4.5,5.25,6e-3\n",
        "comment.csv": "# from a script\n\n1, 2, 3\n-4.5,5.25,6e-3\n",
    }
    for fname, text in cases.items():
        path = tmp_path / fname
        path.write_text(text)
        names, pts = read_landmarks(path)
        np.testing.assert_array_equal(pts, expected, err_msg=fname)
        want = ["a", "b"] if fname.startswith("named") else ["0", "1"]
        assert names == want, fname


@pytest.mark.parametrize(
    ("fname", "text", "match"),
    [
        ("empty.json", "", None),
        ("empty.csv", "", "no landmarks"),
        ("empty.fcsv", "# Markups fiducial file version = 4.11\n", "no landmarks"),
        ("empty_list.json", "[]", "no landmarks"),
        ("broken.json", '[{"id": "A", "coordinates": [1, 2, 3]', None),
        ("dict.json", '{"A": [1, 2, 3]}', "list"),
        ("lists.json", "[[1, 2, 3]]", None),
        ("no_coords.json", '[{"id": "A"}]', None),
        ("nan.json", '[{"id": "A", "coordinates": [NaN, 2, 3]}]', "non-finite"),
        ("inf.csv", "a,1,inf,3\n", "non-finite"),
        ("nan.fcsv", "id0,1,nan,3,0,0,0,1,1,1,0,L,,\n", "non-finite"),
        ("short.fcsv", "id0,1,2\n", None),
        ("points.xyz", "1 2 3\n", "suffix"),
    ],
)
def test_landmarks_bad_files(tmp_path, fname, text, match):
    path = tmp_path / fname
    path.write_text(text)
    _raises_naming(path, read_landmarks, match=match)


def test_landmarks_missing_file(tmp_path):
    _raises_naming(tmp_path / "none.json", read_landmarks, match="no such file")


def test_landmarks_2d_coordinates_rejected(tmp_path):
    path = tmp_path / "flat.json"
    path.write_text(json.dumps([{"id": c, "coordinates": [i, i + 1]} for i, c in enumerate("abc")]))
    _raises_naming(path, read_landmarks, match="2 coordinates, expected 3")
    csv_path = tmp_path / "flat.csv"
    csv_path.write_text("1,2\n3,4\n5,6\n")
    _raises_naming(csv_path, read_landmarks, match="expected x,y,z")


def test_write_landmarks_errors(tmp_path):
    pts = _awkward_points(3)
    with pytest.raises(ValueError, match="3 entries, got 2"):
        write_landmarks(tmp_path / "lm.json", pts, ["a", "b"])
    path = tmp_path / "lm.xyz"
    with pytest.raises(ValueError, match="suffix") as exc:
        write_landmarks(path, pts)
    assert str(path) in str(exc.value)
    with pytest.raises(ValueError):
        write_landmarks(tmp_path / "lm.csv", np.zeros((3, 2)))
    assert os.listdir(tmp_path) == []


def test_write_landmarks_over_existing_failure_keeps_original(tmp_path):
    path = tmp_path / "lm.json"
    pts = _awkward_points(3)
    write_landmarks(path, pts, ["a", "b", "c"])
    before = path.read_bytes()
    with pytest.raises(ValueError):
        write_landmarks(path, pts, ["only one"])
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["lm.json"]


# ----------------------------------------------------------------------------- 8. meshes
@pytest.fixture
def small_mesh():
    """Every vertex used, faces not in vertex order; float32-representable coordinates."""
    rng = np.random.default_rng(5)
    v = (rng.standard_normal((8, 3)) * 50).astype(np.float32).astype(np.float64)
    f = np.array([[7, 3, 1], [0, 2, 4], [1, 2, 3], [4, 5, 6], [6, 7, 0], [5, 1, 7]])
    return v, f


def _as_input(kind, v, f):
    if kind == "tuple":
        return (v, f)
    if kind == "trimesh":
        return trimesh.Trimesh(v, f, process=False)
    return Mesh(v, f)


@pytest.mark.parametrize("kind", ["tuple", "trimesh", "Mesh"])
@pytest.mark.parametrize(
    ("suffix", "atol"), [(".ply", 0.0), (".obj", 1e-7), (".vtk", 0.0), (".off", 1e-6)]
)
def test_mesh_round_trip_indexed(tmp_path, small_mesh, kind, suffix, atol):
    if suffix == ".vtk":
        pytest.importorskip("meshio")
    v, f = small_mesh
    path = tmp_path / f"m{suffix}"
    write_mesh(path, _as_input(kind, v, f))
    m = read_mesh(path)
    assert isinstance(m, trimesh.Trimesh)
    assert m.vertices.shape == v.shape  # nothing merged or dropped
    np.testing.assert_allclose(m.vertices, v, rtol=0, atol=atol)
    np.testing.assert_array_equal(m.faces, f)
    assert os.listdir(tmp_path) == [f"m{suffix}"]


def test_mesh_round_trip_vtk_float64(tmp_path):
    pytest.importorskip("meshio")
    rng = np.random.default_rng(6)
    v = rng.standard_normal((5, 3)) / 3  # float64 digits survive VTK
    f = np.array([[0, 1, 2], [2, 3, 4], [4, 0, 1]])
    write_mesh(tmp_path / "m.vtk", (v, f))
    m = read_mesh(tmp_path / "m.vtk")
    np.testing.assert_array_equal(m.vertices, v)
    np.testing.assert_array_equal(m.faces, f)


@pytest.mark.parametrize("kind", ["tuple", "trimesh", "Mesh"])
def test_mesh_round_trip_stl(tmp_path, small_mesh, kind):
    v, f = small_mesh
    path = tmp_path / "m.stl"
    write_mesh(path, _as_input(kind, v, f))
    m = read_mesh(path)
    assert m.faces.shape == f.shape
    # STL stores every triangle's corners apart (merged or not on reading): compare triangles,
    # in order, corner by corner (float32 coordinates: exact)
    np.testing.assert_array_equal(m.vertices[m.faces], v[f])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # trimesh: texture without image
def test_mesh_obj_keeps_stored_vertices(tmp_path):
    """Unreferenced vertices and per-corner texture coordinates must not renumber vertices."""
    path = tmp_path / "uv.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nv 0 0 1\n"
        "vt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\nvt 0.5 0.5\n"
        "f 1/1 2/2 3/3\nf 1/5 2/4 5/3\n"
    )
    m = read_mesh(path)
    np.testing.assert_array_equal(
        m.vertices, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [0, 0, 1]]
    )
    np.testing.assert_array_equal(m.faces, [[0, 1, 2], [0, 1, 4]])


def test_mesh_knee_ply_round_trip(femurs, tmp_path):
    src = femurs[0]
    write_mesh(tmp_path / "femur.ply", src)
    m = read_mesh(tmp_path / "femur.ply")
    np.testing.assert_array_equal(m.vertices, src.vertices)  # float32 data: exact in PLY
    np.testing.assert_array_equal(m.faces, src.faces)


def test_read_real_vertebra(data_dir):
    path = require(data_dir / "verse-l1-vertebrae" / "ref_20.ply")
    m = read_mesh(path)
    ref = trimesh.load(path, process=False)
    assert isinstance(m, trimesh.Trimesh)
    assert len(m.vertices) == len(ref.vertices) > 100
    np.testing.assert_array_equal(m.vertices, ref.vertices)
    np.testing.assert_array_equal(m.faces, ref.faces)


@pytest.mark.parametrize(
    ("fname", "content"),
    [
        ("garbage.ply", bytes(range(256)) * 4),
        ("empty.ply", b""),
        ("empty.stl", b""),
        ("empty.obj", b""),
        ("text.vtk", b"not a vtk file\n"),
        ("no_faces.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\n"),
    ],
)
def test_read_mesh_bad_files(tmp_path, fname, content):
    if fname.endswith(".vtk"):
        pytest.importorskip("meshio")
    path = tmp_path / fname
    path.write_bytes(content)
    _raises_naming(path, read_mesh)


def test_read_mesh_missing(tmp_path):
    _raises_naming(tmp_path / "none.ply", read_mesh, match="no such file")


def test_write_mesh_unknown_suffix(tmp_path, small_mesh):
    path = tmp_path / "mesh.xyz"
    with pytest.raises(ValueError, match="suffix") as exc:
        write_mesh(path, small_mesh)
    assert str(path) in str(exc.value)
    assert os.listdir(tmp_path) == []


def test_write_mesh_failure_keeps_original(tmp_path, small_mesh):
    v, f = small_mesh
    path = tmp_path / "m.ply"
    write_mesh(path, (v, f))
    before = path.read_bytes()
    with pytest.raises((ValueError, TypeError)):
        write_mesh(path, (v, f + 100))  # faces out of range: rejected before anything is written
    with pytest.raises(TypeError):
        write_mesh(path, "not a mesh")
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["m.ply"]


def test_statismo_without_faces_or_scores(tmp_path):
    """No faces: a POINT_SET representer without cells; no scores: Statismo's 1x1 zero
    dummy (HDF5 readers reject empty matrices); both read back as None."""
    h5py = pytest.importorskip("h5py")
    m = _small_model()
    bare = ShapeModel(m.mean, m.basis, m.variance)
    path = tmp_path / "bare.h5"
    bare.save(path)
    with h5py.File(path, "r") as h:
        assert h["representer"].attrs["datasetType"].decode() == "POINT_SET"
        assert "cells" not in h["representer"]
        assert h["modelinfo/scores"].shape == (1, 1) and h["modelinfo/scores"][0, 0] == 0.0
        for k in list(h):
            assert all(d.size > 0 for d in _datasets(h[k])), k
    back = ShapeModel.load(path)
    assert back.faces is None and back.scores is None
    np.testing.assert_array_equal(back.basis, bare.basis)


def _datasets(group):
    import h5py

    out = []
    if isinstance(group, h5py.Dataset):
        return [group]
    group.visititems(lambda _, obj: out.append(obj) if isinstance(obj, h5py.Dataset) else None)
    return out
