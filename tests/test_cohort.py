"""Large cohorts (issue 13 §2): ``ShapeModel.build`` from iterators, folders, arrays on disk and
dask arrays, by column blocks (``shapeatlas::pca::GramAccumulator``), equal to the in-memory
build; and 4,000 shapes × 10,000 vertices (0.96 GB as float64) built in a subprocess whose
peak memory is measured."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import shapeatlas as sa

h5py = pytest.importorskip("h5py")
trimesh = pytest.importorskip("trimesh")


def _population(n=40, v=300, seed=0):
    rng = np.random.default_rng(seed)
    modes = np.linalg.qr(rng.normal(size=(v * 3, 6)))[0]
    z = rng.normal(size=(n, 6)) * [9, 7, 5, 3, 2, 1]
    return (
        rng.normal(size=v * 3) * 20 + 100 + z @ modes.T + 0.05 * rng.normal(size=(n, v * 3))
    ).reshape(n, v, 3)


def _same_model(a, b, atol=1e-9):
    assert a.n_modes == b.n_modes
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=atol)
    np.testing.assert_allclose(a.variance, b.variance, rtol=1e-9)
    np.testing.assert_allclose(a.basis, b.basis, rtol=0, atol=1e-7)  # same signs (svd_flip)
    np.testing.assert_allclose(a.scores, b.scores, rtol=0, atol=1e-6)
    assert a.total_variance == pytest.approx(b.total_variance, rel=1e-10)
    assert a.noise_variance == pytest.approx(b.noise_variance, rel=1e-8, abs=1e-14)


@pytest.fixture(scope="module")
def pop():
    return _population()


@pytest.fixture(scope="module")
def in_memory(pop):
    return sa.ShapeModel.build(pop, method="gram")


@pytest.mark.parametrize("chunk_bytes", [None, 5_000])
def test_iterator_and_generator(pop, in_memory, chunk_bytes, tmp_path):
    gen = (x for x in pop)
    m = sa.ShapeModel.build(gen, chunk_bytes=chunk_bytes, spool_dir=tmp_path)
    _same_model(m, in_memory)
    assert list(tmp_path.iterdir()) == []  # the spool is removed
    m2 = sa.ShapeModel.build(iter(list(pop)), n_modes=3, chunk_bytes=chunk_bytes)
    _same_model(m2, sa.ShapeModel.build(pop, n_modes=3, method="gram"))


def test_memmap_and_h5py(pop, in_memory, tmp_path):
    np.save(tmp_path / "pop.npy", pop)
    mm = np.load(tmp_path / "pop.npy", mmap_mode="r")
    _same_model(sa.ShapeModel.build(mm, chunk_bytes=20_000), in_memory)
    with h5py.File(tmp_path / "pop.h5", "w") as h:
        h["shapes"] = pop
    with h5py.File(tmp_path / "pop.h5", "r") as h:
        _same_model(sa.ShapeModel.build(h["shapes"], chunk_bytes=20_000), in_memory)


def test_folder_of_meshes_keeps_faces(tmp_path):
    sphere = trimesh.creation.icosphere(2, radius=10.0)
    rng = np.random.default_rng(4)
    shapes = [sphere.vertices * (1 + 0.1 * rng.normal(size=3)) for _ in range(7)]
    for i, v in enumerate(shapes):
        trimesh.Trimesh(v, sphere.faces, process=False).export(tmp_path / f"s{i:02d}.ply")
    m = sa.ShapeModel.build(tmp_path, chunk_bytes=2_000)
    ref = sa.ShapeModel.build([sa.io.read_mesh(tmp_path / f"s{i:02d}.ply") for i in range(7)])
    np.testing.assert_array_equal(m.faces, sphere.faces)
    np.testing.assert_allclose(m.mean, ref.mean, atol=1e-12)
    np.testing.assert_allclose(m.variance, ref.variance, rtol=1e-9)
    np.testing.assert_allclose(np.abs((m.basis * ref.basis).sum(0)), 1.0, atol=1e-9)


def test_streamed_errors(pop, tmp_path):
    def ragged():
        yield pop[0]
        yield pop[1][:-1]

    with pytest.raises(
        ValueError, match=r"`shapes\[1\]` .*\(299, 3\)|shape \(300, 3\).*shapes\[1\]"
    ):
        sa.ShapeModel.build(ragged())
    with pytest.raises(ValueError, match="at least 1 shape"):
        sa.ShapeModel.build(iter([]))
    with pytest.raises(ValueError, match="at least 2 shapes"):
        sa.ShapeModel.build(iter([pop[0]]))
    with pytest.raises(ValueError, match="mesh files"):
        sa.ShapeModel.build(tmp_path)
    with pytest.raises(ValueError, match="'auto' or 'gram'"):
        sa.ShapeModel.build(iter(pop), method="svd")
    bad = pop.copy()
    bad[3, 10, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        sa.ShapeModel.build(iter(bad))
    with pytest.raises(ValueError, match="`chunk_bytes`"):
        sa.ShapeModel.build(iter(pop), chunk_bytes=0)


_BIG = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import shapeatlas as sa

    def peak_mb():
        # this process's own high-water mark (VmHWM): ru_maxrss also counts the RSS of the
        # process it was forked from (Linux keeps it across exec)
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
        raise RuntimeError("no VmHWM")

    N, V, K = int(sys.argv[1]), int(sys.argv[2]), 10
    pop = sa.synth.LowRankPopulation(V, K)
    E, lam = pop.modes, pop.variance

    m = sa.ShapeModel.build(pop.shapes(N), n_modes=K)
    cos = np.linalg.svd(E.T @ m.basis, compute_uv=False)
    small = sa.ShapeModel.build(pop.shapes(300), n_modes=K)
    np.save(sys.argv[3], small.basis)
    print(json.dumps({
        "peak_mb": peak_mb(),
        "min_cos": float(cos.min()),
        "variance_ratio": (m.variance / lam).tolist(),
    }))
    """
)


def test_4000_shapes_of_10000_vertices_in_bounded_memory(tmp_path):
    """0.96 GB of float64 shapes, built with a peak resident memory under 600 MB.

    Measured as the child's own peak resident set size (VmHWM): an address-space cap
    (``setrlimit(RLIMIT_AS)``) cannot be used, because faer's matrix multiply reserves a
    buffer of twice the L3 size per thread as untouched virtual memory (960 MiB per thread on
    this CI machine), which such a cap refuses whatever the data."""
    out = tmp_path / "basis.npy"
    run = subprocess.run(
        [sys.executable, "-c", _BIG, "4000", "10000", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    r = json.loads(run.stdout.strip().splitlines()[-1])
    assert r["peak_mb"] < 600, r
    assert r["min_cos"] > 0.999, r  # the 10 generating modes are recovered
    np.testing.assert_allclose(r["variance_ratio"], 1.0, atol=0.1)
    # the same generator's first 300 shapes, in memory: the streamed build equals it
    shapes = np.stack(list(sa.synth.LowRankPopulation(10000, 10).shapes(300)))
    ref = sa.ShapeModel.build(shapes, n_modes=10, method="gram")
    np.testing.assert_allclose(np.load(out), ref.basis, rtol=0, atol=1e-7)
