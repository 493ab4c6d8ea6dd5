"""Cohorts on a Dask cluster (issue 13 §2): ``build_atlas(..., map=client.map)`` on a real
``distributed.LocalCluster`` of worker processes, against the serial build of the same VerSe
meshes; a mesh failing on a worker is reported by name; a worker killed mid-build has its jobs
retried elsewhere. Also the arrays such workers hand back (unaligned buffers) and the CLI."""

from __future__ import annotations

import os
import shutil
import signal
import time

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas.cli import main as cli_main

distributed = pytest.importorskip("distributed")

SUBJECTS = ["010", "013", "016", "018"]


@pytest.fixture(scope="module")
def verse4(data_dir):
    folder = data_dir / "verse-l1-vertebrae"
    meshes = [require(folder / "raw" / f"sub-verse{s}_segment_20.ply") for s in SUBJECTS]
    return {
        "meshes": meshes,
        "landmarks": [require(m.with_suffix(".json")) for m in meshes],
        "template": require(folder / "ref_20.ply"),
        "template_landmarks": require(folder / "ref_20.json"),
    }


def _build(v, meshes=None, landmarks=None, **kw):
    return sa.build_atlas(
        meshes or v["meshes"],
        v["template"],
        v["template_landmarks"],
        landmarks or v["landmarks"],
        iterations=1,
        progress=False,
        **kw,
    )


@pytest.fixture(scope="module")
def serial(verse4):
    return _build(verse4)


@pytest.fixture(scope="module")
def client():
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as c,
    ):
        yield c


def _assert_same_atlas(a, b):
    assert a.names == b.names
    np.testing.assert_allclose(a.registered, b.registered, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.variance, b.variance, rtol=1e-9, atol=1e-12)


def test_build_on_local_cluster_equals_serial(verse4, serial, client):
    atlas = _build(verse4, map=client.map)
    assert atlas.failures == [] and len(atlas.names) == 4
    _assert_same_atlas(atlas, serial)


def test_failing_mesh_on_a_worker_is_reported_by_name(verse4, serial, client, tmp_path):
    bad = tmp_path / "sub-broken.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    shutil.copy(verse4["landmarks"][0], tmp_path / "sub-broken.json")
    meshes = [*verse4["meshes"][:3], bad]
    landmarks = [*verse4["landmarks"][:3], tmp_path / "sub-broken.json"]
    with pytest.warns(UserWarning, match="sub-broken"):
        atlas = _build(verse4, meshes, landmarks, map=client.map)
    assert [r.name for r in atlas.failures] == ["sub-broken"]
    assert atlas.failures[0].error  # the reader's message, from the worker
    assert atlas.names == [f"sub-verse{s}_segment_20" for s in SUBJECTS[:3]]
    np.testing.assert_allclose(atlas.registered, serial.registered[:3], rtol=0, atol=1e-10)


def test_cli_build_on_a_running_scheduler(verse4, client, tmp_path):
    out = tmp_path / "atlas.h5"
    rc = cli_main(
        [
            "build",
            *map(str, verse4["meshes"][:3]),
            "--template",
            str(verse4["template"]),
            "--template-landmarks",
            str(verse4["template_landmarks"]),
            "--iterations",
            "1",
            "--scheduler",
            client.scheduler.address,
            "-q",
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    atlas = sa.Atlas.load(out)
    assert len(atlas.names) == 3 and atlas.failures == []


def test_cli_cluster_arguments_checked(verse4, tmp_path, capsys):
    args = ["build", *map(str, verse4["meshes"][:2]), "--template", str(verse4["template"])]
    assert cli_main([*args, "--workers", "0", "-o", str(tmp_path / "a.h5")]) == 2
    assert "--workers" in capsys.readouterr().err
    assert (
        cli_main([*args, "--workers", "2", "--scheduler", "x", "-o", str(tmp_path / "a.h5")]) == 2
    )
    assert "not both" in capsys.readouterr().err


def test_worker_killed_mid_build_jobs_retried(verse4, serial, client):
    """SIGKILL of a worker process that is registering a mesh: the scheduler reruns its jobs on
    the other worker (and the nanny's replacement); the atlas is complete and equal."""
    pids = client.run(os.getpid)
    killed: dict[str, int] = {}

    def kill_a_busy_worker() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            busy = [w for w, tasks in client.processing().items() if tasks]
            if busy:
                killed[busy[0]] = pids[busy[0]]
                os.kill(pids[busy[0]], signal.SIGKILL)
                return
            time.sleep(0.05)

    import threading

    t = threading.Thread(target=kill_a_busy_worker, daemon=True)
    t.start()
    atlas = _build(verse4, map=client.map)
    t.join(timeout=5)
    assert killed, "no worker was busy: the kill did not happen"
    (pid,) = killed.values()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    assert atlas.failures == []
    _assert_same_atlas(atlas, serial)


# ----------------------------------------------------------------------------- unaligned buffers
def _unaligned(a):
    """A copy of ``a`` whose data starts at an odd address (as Dask rebuilds arrays)."""
    buf = np.zeros(a.nbytes + 1, dtype=np.uint8)
    out = np.frombuffer(buf.data, dtype=a.dtype, count=a.size, offset=1).reshape(a.shape)
    out[...] = a
    assert not out.flags.aligned
    return out


def test_unaligned_inputs_give_the_same_results():
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(3, radius=10.0)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    q = np.random.default_rng(1).normal(scale=12, size=(40, 3))
    a = sa.Mesh(v, f)
    b = sa.Mesh(_unaligned(v), _unaligned(f))
    np.testing.assert_array_equal(a.signed_distance(q), b.signed_distance(_unaligned(q)))

    x = np.random.default_rng(2).random((30, 3))
    w1, w2 = sa.RbfWarp(x, x**2), sa.RbfWarp(_unaligned(x), _unaligned(x**2))
    np.testing.assert_array_equal(w1(q), w2(_unaligned(q)))

    pop = np.random.default_rng(3).random((6, 50, 3))
    m1, m2 = sa.ShapeModel.build(pop), sa.ShapeModel.build(_unaligned(pop))
    np.testing.assert_array_equal(m1.basis, m2.basis)

    data = np.random.default_rng(4).random((16, 16, 16)).astype(np.float32)
    view = sa.View.from_c_arm(1000.0, 600.0, 1.0, (24, 24), isocenter=(8.0, 8.0, 8.0))
    d1 = sa.drr(sa.Volume(data), view)
    d2 = sa.drr(sa.Volume(_unaligned(data)), view)
    np.testing.assert_array_equal(d1, d2)


def test_dask_array_population_gram_on_the_workers(client):
    """A ``dask.array`` population: the Gram matrix is computed by the cluster (the client is
    the default scheduler here), the model equals the in-memory build."""
    da = pytest.importorskip("dask.array")
    rng = np.random.default_rng(8)
    pop = rng.normal(size=(60, 400, 3)) + rng.normal(size=(400, 3)) * 10
    lazy = da.from_array(pop, chunks=(15, 100, 3))
    m = sa.ShapeModel.build(lazy, n_modes=6, chunk_bytes=50_000)
    ref = sa.ShapeModel.build(pop, n_modes=6, method="gram")
    np.testing.assert_allclose(m.mean, ref.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.variance, ref.variance, rtol=1e-9)
    np.testing.assert_allclose(m.basis, ref.basis, rtol=0, atol=1e-8)
    assert m.total_variance == pytest.approx(ref.total_variance, rel=1e-10)
