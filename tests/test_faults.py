"""Faults survived (issue 13 §3): a model writer killed (SIGKILL) while it overwrites the file,
shared objects used from 8 threads at once, and the CLI's answers to bad arguments."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")

_WRITER = textwrap.dedent(
    """
    import sys
    import shapeatlas as sa
    model = sa.ShapeModel.load(sys.argv[1])
    print("ready", flush=True)
    while True:
        model.save(sys.argv[2])
    """
)


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_writer_killed_mid_save_leaves_a_loadable_file(data_dir, tmp_path, suffix):
    """20 writers killed at random moments while they overwrite the model: the file always
    loads as the old or the new model, and the next save removes the killed writers'
    temporary files."""
    big = sa.ShapeModel.load(require(data_dir / "statismo-models" / "statismo-cpp_mandibles.h5"))
    new = tmp_path / f"new{suffix}"
    big.save(new)
    old = big.truncate(3)
    target = tmp_path / f"model{suffix}"
    old.save(target)
    rng = random.Random(13)
    outcomes = set()
    mid_write = 0
    for _ in range(20):
        child = subprocess.Popen(
            [sys.executable, "-c", _WRITER, str(new), str(target)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert child.stdout is not None and child.stdout.readline().strip() == "ready"
        time.sleep(rng.uniform(0.0, 0.15))
        child.send_signal(signal.SIGKILL)
        child.wait()
        # a temporary left behind: killed in the middle of a write (the next writer removes it)
        mid_write += any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
        m = sa.ShapeModel.load(target)
        assert m.n_modes in (old.n_modes, big.n_modes)
        ref = old if m.n_modes == old.n_modes else big
        np.testing.assert_array_equal(m.basis, ref.basis)
        outcomes.add(m.n_modes)
    assert big.n_modes in outcomes  # the writers did replace the file
    assert mid_write >= 1, "no writer was killed mid-write (the test did not test anything)"
    # the temporary of a writer that died (a PID that no longer runs) goes with the next save
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    host = sa.io._HOST
    stale = tmp_path / f".{target.name}.{host}-{int(dead.stdout)}.abcd.tmp"
    stale.write_bytes(b"half a model")
    old.save(target)
    assert [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    np.testing.assert_array_equal(sa.ShapeModel.load(target).basis, old.basis)


def test_shared_objects_from_eight_threads_are_bit_identical():
    sphere = trimesh.creation.icosphere(4, radius=20.0)
    mesh = sa.Mesh(sphere.vertices, sphere.faces)
    rng = np.random.default_rng(9)
    q = rng.normal(scale=25.0, size=(4000, 3))
    src = rng.normal(size=(300, 3))
    warp = sa.RbfWarp(src, src + 0.1 * np.sin(src))
    pop = sa.synth.femur_population(8, seed=2)
    model = sa.ShapeModel.build(pop.meshes)
    vol = sa.voxelize(mesh, shape=(48, 48, 48), spacing=1.0, origin=(-24.0, -24.0, -24.0))
    view = sa.View.from_c_arm(1000.0, 600.0, 0.8, (96, 96))

    jobs = {
        "closest_points": lambda: mesh.closest_points(q).points,
        "signed_distance": lambda: mesh.signed_distance(q),
        "warp": lambda: warp(q),
        "project": lambda: model.project(pop.vertices[3]),
        "drr": lambda: sa.drr(vol, view),
    }
    serial = {k: f() for k, f in jobs.items()}
    with ThreadPoolExecutor(8) as pool:
        futures = [(k, pool.submit(f)) for _ in range(4) for k, f in jobs.items()]
        for k, fut in futures:
            np.testing.assert_array_equal(fut.result(), serial[k], err_msg=k)


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    pop = sa.synth.femur_population(6, seed=1)
    sa.ShapeModel.build(pop.meshes).save(d / "model.h5")
    (d / "text.h5").write_text("not a model\n")
    (d / "a_file").write_text("")
    return d


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["sample", "{d}/model.h5", "-n", "0", "-o", "{d}/s"], "`n`"),
        (["sample", "{d}/model.h5", "-n", "-1", "-o", "{d}/s"], "`n`"),
        (["sample", "{d}/model.h5", "-n", "1000000000000", "-o", "{d}/s"], "fits in memory"),
        (["sample", "{d}/model.h5", "-n", "2", "-o", "{d}/a_file"], "a_file"),
        (["sample", "{d}/missing.h5", "-n", "2", "-o", "{d}/s"], "missing.h5"),
        (["info", "{d}/text.h5"], "text.h5"),
        (["validate", "{d}/text.h5"], "text.h5"),
        (["fit", "{d}/missing.h5", "{d}/x.ply", "-o", "{d}/y.ply"], "missing.h5"),
        (["build", "{d}/model.h5", "--template", "{d}/t.ply", "-o", "{d}/x.h5"], "at least 2"),
        (
            [
                "build",
                "{d}/a.ply",
                "{d}/b.ply",
                "--template",
                "{d}/t.ply",
                "--workers",
                "0",
                "-o",
                "{d}/x.h5",
            ],
            "--workers",
        ),
        (["info"], "required"),
        (["sample", "{d}/model.h5", "-n", "two", "-o", "{d}/s"], "invalid int"),
    ],
)
def test_cli_bad_arguments_give_one_line_and_no_traceback(cli_files, args, match):
    argv = [a.format(d=cli_files) for a in args]
    run = subprocess.run(
        [sys.executable, "-m", "shapeatlas", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MPLBACKEND": "Agg"},
        check=False,
    )
    assert run.returncode != 0
    assert "Traceback" not in run.stderr, run.stderr
    errors = [line for line in run.stderr.splitlines() if "error" in line]
    assert len(errors) == 1, run.stderr
    assert match in errors[0], run.stderr
