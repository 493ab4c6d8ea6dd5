"""``build_atlas`` behaviour on small synthetic femurs (each with its own tessellation): the
registration, bootstrapping, executors, failures reported by name, unit warnings, and bad
arguments; and the ``shapeatlas build / validate / sample / info`` commands."""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import require

import shapeatlas as sa
from shapeatlas import synth
from shapeatlas.cli import main
from shapeatlas.io import read_mesh, write_landmarks, write_mesh

trimesh = pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def scans():
    meshes, params = synth.femur_scans(5, seed=3, resolution=(3.0, 4.0))
    return meshes, params


@pytest.fixture(scope="module")
def template():
    return synth.femur_template(5.0)


@pytest.fixture(scope="module")
def atlas(scans, template):
    return sa.build_atlas(scans[0], template, iterations=2, progress=False)


def _oracle_mean_distance(mesh, points):
    return float(trimesh.proximity.closest_point(mesh, points)[1].mean())


def test_meshes_not_in_correspondence(scans):
    sizes = {len(m.vertices) for m in scans[0]}
    assert len(sizes) == len(scans[0])  # every scan has its own tessellation


def test_registered_fit_each_scan(atlas, scans, template):
    assert atlas.failures == []
    assert atlas.registered.shape == (5, len(template[0]), 3)
    np.testing.assert_array_equal(atlas.faces, template[1])
    for mesh, fitted, rep in zip(scans[0], atlas.registered, atlas.report, strict=True):
        d = _oracle_mean_distance(mesh, fitted)
        assert d < 0.3, d
        assert rep.mean_distance == pytest.approx(d, abs=1e-6)
        assert rep.ok and rep.iteration == 1 and rep.seconds > 0
        assert np.isnan(rep.landmark_error)  # no landmarks given


def test_model_captures_the_population(atlas, scans):
    """The synthetic femurs differ by a handful of parameters; most variance is in few modes,
    and every training shape is reconstructed by the model to well under a millimetre."""
    assert atlas.n_modes == 4
    for x in atlas.aligned:
        rec = atlas.reconstruct(x)
        assert np.abs(rec - x).max() < 1e-8  # training shapes lie in the model's span
    assert atlas.explained_variance_ratio[0] > 0.3


def test_bootstrapping_changes_the_template(scans, template):
    one = sa.build_atlas(scans[0], template, iterations=1, progress=False)
    two = sa.build_atlas(scans[0], template, iterations=2, progress=False)
    assert {r.iteration for r in one.report} == {0}
    assert {r.iteration for r in two.report} == {1}
    # both fit; the second round starts from the mean, so its fits differ from the first's
    assert not np.allclose(one.registered, two.registered, atol=1e-3)
    for a, b in zip(one.report, two.report, strict=True):
        assert a.mean_distance < 0.3 and b.mean_distance < 0.3


def test_custom_map_is_used(scans, template):
    calls = []

    def recording_map(fn, jobs):
        jobs = list(jobs)
        calls.append(len(jobs))
        return [fn(j) for j in jobs]

    a = sa.build_atlas(scans[0][:3], template, iterations=2, map=recording_map, progress=False)
    b = sa.build_atlas(scans[0][:3], template, iterations=2, map=map, progress=False)
    assert calls == [3, 3]
    np.testing.assert_allclose(a.registered, b.registered, atol=1e-9)


def test_process_pool_map(scans, template):
    """The jobs are picklable: a process pool's map gives the same atlas as the default."""
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        a = sa.build_atlas(scans[0][:3], template, iterations=1, map=pool.map, progress=False)
    b = sa.build_atlas(scans[0][:3], template, iterations=1, progress=False)
    np.testing.assert_allclose(a.registered, b.registered, atol=1e-9)
    assert a.names == b.names


def test_progress_bar(scans, template, capsys):
    sa.build_atlas(scans[0][:2], template, iterations=1, progress=True)
    err = capsys.readouterr().err
    assert "registering (iteration 1/1)" in err and "2/2" in err


def test_files_as_input(scans, template, tmp_path):
    paths = []
    for i, m in enumerate(scans[0][:3]):
        p = tmp_path / f"femur_{i}.ply"
        m.export(p)
        paths.append(p)
    tp = tmp_path / "template.stl"
    write_mesh(tp, template)
    a = sa.build_atlas(paths, tp, iterations=1, progress=False)
    assert a.names == ["femur_0", "femur_1", "femur_2"]
    assert a.failures == []


# ----------------------------------------------------------------------------- failures
def test_unreadable_file_reported_by_name(scans, template, tmp_path):
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n")
    missing = tmp_path / "missing.ply"
    with pytest.warns(UserWarning, match="2 of 5 meshes failed") as rec:
        a = sa.build_atlas([*scans[0][:3], bad, missing], template, iterations=1, progress=False)
    assert "broken" in str(rec[0].message) and "missing" in str(rec[0].message)
    assert a.names == ["shape_0", "shape_1", "shape_2"]
    assert [r.name for r in a.report] == ["shape_0", "shape_1", "shape_2", "broken", "missing"]
    failed = {r.name: r.error for r in a.failures}
    assert set(failed) == {"broken", "missing"}
    assert str(bad) in failed["broken"] and "no such file" in failed["missing"]
    assert a.registered.shape[0] == 3


def test_failed_registration_reported_and_rest_go_on(scans, template, monkeypatch, tmp_path):
    """A fit that raises inside the registration (not a bad argument) is reported with its
    traceback; the other shapes are fitted and kept, and the report survives a save."""
    import shapeatlas.registration as reg

    real = reg.nonrigid_icp
    victim = len(scans[0][1].vertices)

    def flaky(template_mesh, target, *args, **kwargs):
        if len(target.vertices) == victim:
            raise RuntimeError("solver exploded")
        return real(template_mesh, target, *args, **kwargs)

    monkeypatch.setattr(reg, "nonrigid_icp", flaky)
    with pytest.warns(UserWarning, match=r"1 of 4 meshes failed.*shape_1"):
        a = sa.build_atlas(scans[0][:4], template, iterations=2, progress=False)
    assert a.names == ["shape_0", "shape_2", "shape_3"]
    (f,) = a.failures
    assert f.name == "shape_1" and "RuntimeError: solver exploded" in f.error
    assert "Traceback" in f.error
    assert a.n_modes == 2
    path = tmp_path / "a.npz"
    a.save(path)
    back = sa.Atlas.load(path)
    assert [r.name for r in back.failures] == ["shape_1"]
    assert back.names == a.names


def test_too_few_registered_is_an_error(scans, template, monkeypatch):
    import shapeatlas.registration as reg

    def broken(*args, **kwargs):
        raise RuntimeError("no")

    monkeypatch.setattr(reg, "nonrigid_icp", broken)
    with pytest.raises(ValueError, match=r"Fewer than 2 meshes registered \(0\).*shape_0"):
        sa.build_atlas(scans[0][:3], template, iterations=1, progress=False)


def test_units_warning_names_the_mesh(scans, template):
    metres = trimesh.Trimesh(scans[0][2].vertices / 1000.0, scans[0][2].faces, process=False)
    meshes = [*scans[0][:2], metres, scans[0][3]]
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sa.build_atlas(meshes, template, iterations=1, progress=False)
    msgs = [str(w.message) for w in rec]
    assert any("'shape_2'" in m and "other units" in m for m in msgs), msgs
    assert not any("'shape_0'" in m or "'shape_1'" in m for m in msgs)


def test_template_units_warning(scans, template):
    big = (template[0] * 25.4, template[1])
    with pytest.warns(UserWarning, match="the template is .* across"):
        sa.build_atlas(scans[0][:2], big, iterations=1, progress=False)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"iterations": -1}, "`iterations`"),
        ({"iterations": 1.5}, "`iterations`"),
        ({"iterations": True}, "`iterations`"),
        ({"names": ["a"]}, "`names` to have 3"),
        ({"template_landmarks": np.arange(5)}, "both `template_landmarks` and `landmarks`"),
        ({"landmarks": [np.zeros((5, 3))] * 3}, "both `template_landmarks` and `landmarks`"),
        (
            {"template_landmarks": np.arange(5), "landmarks": [np.zeros((5, 3))] * 2},
            "one set per mesh",
        ),
    ],
)
def test_bad_arguments(scans, template, kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.build_atlas(scans[0][:3], template, progress=False, **kwargs)


def test_meshes_must_be_a_sequence(scans, template):
    with pytest.raises(TypeError, match="`meshes`"):
        sa.build_atlas(scans[0][0], template)
    with pytest.raises(TypeError, match="`meshes`"):
        sa.build_atlas("folder/*.ply", template)
    with pytest.raises(ValueError, match="at least 2"):
        sa.build_atlas(scans[0][:1], template)


# --------------------------------------------------------------------------- landmarks
@pytest.fixture(scope="module")
def verse3(data_dir):
    folder = data_dir / "verse-l1-vertebrae"
    subjects = ["010", "013", "016"]
    return {
        "meshes": [require(folder / "raw" / f"sub-verse{s}_segment_20.ply") for s in subjects],
        "template": require(folder / "ref_20.ply"),
        "template_landmarks": require(folder / "ref_20.json"),
    }


def test_mismatched_landmarks_reported_by_name(verse3, tmp_path):
    """A shape whose landmark file holds the wrong number of points fails by name."""
    lms = [m.with_suffix(".json") for m in verse3["meshes"]]
    names, pts = sa.io.read_landmarks(lms[1])
    short = tmp_path / "short.json"
    write_landmarks(short, pts[:7], names[:7])
    with pytest.warns(UserWarning, match="sub-verse013_segment_20"):
        a = sa.build_atlas(
            verse3["meshes"],
            verse3["template"],
            verse3["template_landmarks"],
            [lms[0], short, lms[2]],
            iterations=1,
            progress=False,
        )
    (f,) = a.failures
    assert f.name == "sub-verse013_segment_20"
    assert "Expected 10 landmarks" in f.error and "got 7" in f.error
    assert len(a.names) == 2


def test_unreadable_landmarks_reported_by_name(verse3, tmp_path):
    lms = [m.with_suffix(".json") for m in verse3["meshes"]]
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.warns(UserWarning, match="sub-verse016_segment_20"):
        a = sa.build_atlas(
            verse3["meshes"],
            verse3["template"],
            verse3["template_landmarks"],
            [lms[0], lms[1], bad],
            iterations=1,
            progress=False,
        )
    (f,) = a.failures
    assert f.name == "sub-verse016_segment_20" and str(bad) in f.error


# -------------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def scan_folder(scans, template, tmp_path_factory):
    d = tmp_path_factory.mktemp("scans")
    for i, m in enumerate(scans[0][:4]):
        write_mesh(d / f"femur_{i}.ply", m)
    write_mesh(d.parent / "template.ply", template)
    return d


def test_cli_build_validate_sample_info(scan_folder, tmp_path, capsys):
    out = tmp_path / "atlas.h5"
    tmpl = scan_folder.parent / "template.ply"
    rc = main(["build", str(scan_folder), "--template", str(tmpl), "-o", str(out), "-q"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "femur_0: surface distance" in text
    atlas = sa.Atlas.load(out)
    assert atlas.names == [f"femur_{i}" for i in range(4)]
    assert atlas.n_modes == 3
    report = json.loads((tmp_path / "atlas_report.json").read_text())
    assert [r["name"] for r in report] == atlas.names and all(r["ok"] for r in report)
    assert all(r["mean_distance"] < 0.3 for r in report)

    # a glob gives the same meshes
    out2 = tmp_path / "glob.npz"
    rc = main(["build", str(scan_folder / "femur_*.ply"), "--template", str(tmpl), "-o", str(out2)])
    assert rc == 0
    np.testing.assert_allclose(sa.Atlas.load(out2).mean, atlas.mean, atol=1e-9)
    # progress bars only on a terminal (captured stderr is not one)
    assert "registering (iteration" not in capsys.readouterr().err

    rep = tmp_path / "report"
    assert main(["validate", str(out), "--out", str(rep), "--n-samples", "20"]) == 0
    text = capsys.readouterr().out
    assert "leave-1-out generalization" in text
    assert (rep / "validation.png").read_bytes()[:4] == b"\x89PNG"
    res = json.loads((rep / "validation.json").read_text())
    assert res["n_shapes"] == 4 and res["generalization"]["modes"] == [1, 2]
    ref = sa.validation.generalization(atlas.aligned, atlas.faces)
    np.testing.assert_allclose(res["generalization"]["vertex"], ref["vertex"], rtol=1e-6)

    samples = tmp_path / "samples"
    assert main(["sample", str(out), "-n", "3", "-o", str(samples), "--seed", "1"]) == 0
    files = sorted(samples.glob("*.ply"))
    assert [f.name for f in files] == ["sample_000.ply", "sample_001.ply", "sample_002.ply"]
    expected = atlas.sample(3, seed=1)
    for f, e in zip(files, expected, strict=True):
        m = read_mesh(f)
        np.testing.assert_array_equal(m.faces, atlas.faces)
        np.testing.assert_allclose(m.vertices, e, atol=1e-4)  # PLY stores float32

    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 modes" in text and "mode  3: sd" in text and "mode  4" not in text
    assert "trained on 4 shapes: femur_0, femur_1, femur_2, femur_3" in text


def test_cli_validate_with_meshes(scan_folder, tmp_path, capsys, template):
    """``validate atlas.h5 <meshes>``: meshes in correspondence with the model."""
    atlas_path = tmp_path / "a.h5"
    assert (
        main(
            [
                "build",
                str(scan_folder),
                "--template",
                str(scan_folder.parent / "template.ply"),
                "-o",
                str(atlas_path),
                "-q",
                "--iterations",
                "1",
            ]
        )
        == 0
    )
    atlas = sa.Atlas.load(atlas_path)
    reg = tmp_path / "registered"
    rng = np.random.default_rng(7)
    # the registered shapes as another pipeline would hand them over: in their own poses
    # (rotated, moved) and in another order
    for i, v in enumerate(atlas.registered[::-1]):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        write_mesh(reg / f"shape_{i}.vtk", (v @ q.T + rng.normal(size=3) * 50, atlas.faces))
    rep = tmp_path / "val"
    assert main(["validate", str(atlas_path), str(reg), "--out", str(rep)]) == 0
    res = json.loads((rep / "validation.json").read_text())
    ref = sa.validation.validate(atlas, n_samples=100)
    assert res["n_shapes"] == 4
    np.testing.assert_allclose(
        res["generalization"]["vertex"], ref["generalization"]["vertex"], rtol=1e-5
    )
    np.testing.assert_allclose(
        res["specificity"]["specificity"], ref["specificity"]["specificity"], rtol=1e-5
    )
    # k=2 and a mode limit
    assert main(["validate", str(atlas_path), str(reg), "--out", str(rep), "-k", "2"]) == 0
    assert json.loads((rep / "validation.json").read_text())["generalization"]["k"] == 2
    assert main(["validate", str(atlas_path), "--out", str(rep), "--max-modes", "1"]) == 0
    assert json.loads((rep / "validation.json").read_text())["generalization"]["modes"] == [1]
    # a mesh of another size is named
    write_mesh(reg / "zz_other.ply", synth.femur_template(8.0))
    capsys.readouterr()
    assert main(["validate", str(atlas_path), str(reg), "--out", str(rep)]) == 2
    assert "zz_other.ply" in capsys.readouterr().err


def test_cli_build_with_landmarks(verse3, tmp_path, capsys):
    out = tmp_path / "v.h5"
    rc = main(
        [
            "build",
            *map(str, verse3["meshes"]),
            "--template",
            str(verse3["template"]),
            "--template-landmarks",
            str(verse3["template_landmarks"]),
            "--iterations",
            "1",
            "-o",
            str(out),
            "-q",
        ]
    )
    assert rc == 0
    a = sa.Atlas.load(out)
    assert len(a.names) == 3
    assert all(r.landmark_error < 3.0 and r.surface_distance < 0.5 for r in a.report)
    np.testing.assert_array_equal(a.landmark_vertices.shape, (10,))


def test_cli_errors(scan_folder, tmp_path, capsys):
    tmpl = str(scan_folder.parent / "template.ply")
    # no landmark files next to the meshes
    rc = main(
        ["build", str(scan_folder), "--template", tmpl, "--template-landmarks", tmpl, "-o", "x.h5"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "no landmark file for mesh" in err and "femur_0" in err
    # a glob that matches nothing, a folder without meshes, too few meshes
    rc = main(["build", str(tmp_path / "*.ply"), "--template", tmpl, "-o", "x.h5"])
    assert rc == 2 and f"no files match {str(tmp_path / '*.ply')!r}" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    rc = main(["build", str(empty), "--template", tmpl, "-o", "x.h5"])
    assert rc == 2 and "no mesh files" in capsys.readouterr().err
    one = tmp_path / "one"
    one.mkdir()
    write_mesh(one / "A.PLY", read_mesh(tmpl))  # suffixes in any case
    rc = main(["build", str(one), "--template", tmpl, "-o", "x.h5"])
    assert rc == 2 and "at least 2 meshes, found 1" in capsys.readouterr().err
    # --landmarks without the template's
    rc = main(
        ["build", str(scan_folder), "--template", tmpl, "--landmarks", str(one), "-o", "x.h5"]
    )
    assert rc == 2 and "--landmarks needs --template-landmarks" in capsys.readouterr().err
    # unreadable model files, named
    missing = tmp_path / "nope.h5"
    for cmd in ("info", "validate", "sample"):
        argv = [cmd, str(missing)] + (["-o", str(tmp_path / "s")] if cmd == "sample" else [])
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert f"shapeatlas {cmd}: error" in err and str(missing) in err
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"\x00" * 100)
    assert main(["info", str(garbage)]) == 2
    assert str(garbage) in capsys.readouterr().err


def test_cli_sample_needs_faces(tmp_path, capsys):
    model = sa.ShapeModel.build(np.random.default_rng(0).normal(size=(5, 10, 3)))
    p = tmp_path / "m.npz"
    model.save(p)
    assert main(["sample", str(p), "-o", str(tmp_path / "s")]) == 2
    assert "has no faces" in capsys.readouterr().err


def test_console_script_runs():
    r = subprocess.run(
        [sys.executable, "-m", "shapeatlas", "info", "/nonexistent/atlas.h5"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2
    assert "/nonexistent/atlas.h5" in r.stderr and "Traceback" not in r.stderr


# ------------------------------------------------------------- checks before any registration
def _never_called(fn, jobs):
    raise AssertionError("registration started although an argument was bad")


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"n_modes": 0}, ValueError, "`n_modes`"),
        (
            {"nonrigid_options": {"stifness": 1}},
            ValueError,
            "Unknown `nonrigid_options` 'stifness'",
        ),
        ({"nonrigid_options": {"align": True}}, ValueError, "Unknown `nonrigid_options` 'align'"),
        ({"names": ["a", "b", "a"]}, ValueError, "distinct `names`, got a more than once"),
        ({"template": ("nope.ply")}, ValueError, "Invalid `template`: Cannot read mesh"),
    ],
)
def test_bad_arguments_fail_before_registering(scans, template, kwargs, exc, match):
    kw = {"template": template, **kwargs}
    with pytest.raises(exc, match=match):
        sa.build_atlas(scans[0][:3], map=_never_called, progress=False, **kw)


def test_map_must_be_callable(scans, template):
    with pytest.raises(TypeError, match="`map` to be callable"):
        sa.build_atlas(scans[0][:3], template, map=4, progress=False)


def test_futures_returning_map(scans, template):
    """A client's ``map`` that returns futures (as Dask's does) is resolved."""
    with concurrent.futures.ThreadPoolExecutor(2) as pool:

        def futures_map(fn, jobs):
            return [pool.submit(fn, j) for j in jobs]

        a = sa.build_atlas(scans[0][:3], template, iterations=1, map=futures_map, progress=False)
    b = sa.build_atlas(scans[0][:3], template, iterations=1, map=map, progress=False)
    np.testing.assert_allclose(a.registered, b.registered, atol=1e-9)


def test_default_names_unique_from_folders(scans, template, tmp_path):
    """``case*/mesh.ply``: the stems repeat, so the names take their folder; a failure in one
    of them is not hidden by another of the same stem."""
    paths = []
    for i, m in enumerate(scans[0][:3]):
        (tmp_path / f"case{i}").mkdir()
        paths.append(tmp_path / f"case{i}" / "mesh.ply")
        m.export(paths[-1])
    (tmp_path / "case3").mkdir()
    bad = tmp_path / "case3" / "mesh.ply"
    bad.write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="case3/mesh"):
        a = sa.build_atlas([*paths, bad], template, iterations=1, progress=False)
    assert a.names == ["case0/mesh", "case1/mesh", "case2/mesh"]
    assert [r.name for r in a.failures] == ["case3/mesh"]


def test_earlier_round_fit_kept(scans, template, monkeypatch):
    """A shape that fits in round 1 but fails in round 2 keeps its round-1 fit (warned)."""
    import threading

    import shapeatlas.registration as reg

    real = reg.nonrigid_icp
    victim = len(scans[0][1].vertices)
    calls = {"n": 0}
    lock = threading.Lock()

    def second_round_fails(template_mesh, target, *args, **kwargs):
        if len(target.vertices) == victim:
            with lock:
                calls["n"] += 1
                if calls["n"] == 2:
                    raise RuntimeError("diverged")
        return real(template_mesh, target, *args, **kwargs)

    monkeypatch.setattr(reg, "nonrigid_icp", second_round_fails)
    with pytest.warns(UserWarning, match="shape_1 failed in round 2.*round 1 fit is kept"):
        a = sa.build_atlas(scans[0][:3], template, iterations=2, progress=False)
    assert a.names == ["shape_0", "shape_1", "shape_2"] and a.failures == []
    assert [r.iteration for r in a.report] == [1, 0, 1]
    assert a.report[1].mean_distance < 0.3


# ---------------------------------------------------------------- template landmarks checks
def test_template_landmark_checks(verse3, tmp_path):
    lms = [m.with_suffix(".json") for m in verse3["meshes"]]
    names, tpts = sa.io.read_landmarks(verse3["template_landmarks"])
    common = {"map": _never_called, "progress": False}
    with pytest.raises(
        ValueError, match=r"`template_landmarks` to hold vertex indices in \[0, 5000\)"
    ):
        sa.build_atlas(verse3["meshes"], verse3["template"], np.arange(9990, 10000), lms, **common)
    close = tpts.copy()
    close[4] = close[3] + 0.01
    with pytest.raises(ValueError, match=r"distinct template vertices.*\[3, 4\]"):
        sa.build_atlas(verse3["meshes"], verse3["template"], close, lms, **common)
    far = tpts.copy()
    far[2] += 500.0
    with pytest.raises(ValueError, match=r"on the template's surface.*\[2\]"):
        sa.build_atlas(verse3["meshes"], verse3["template"], far, lms, **common)
    bad = tmp_path / "t.json"
    bad.write_text("[")
    with pytest.raises(ValueError, match="Invalid `template_landmarks`"):
        sa.build_atlas(verse3["meshes"], verse3["template"], bad, lms, **common)


def test_landmarks_matched_by_name(verse3, tmp_path):
    """A landmark file listing the same landmarks in another order is reordered by name; one
    with other names fails by name."""
    lms = [m.with_suffix(".json") for m in verse3["meshes"]]
    names, pts = sa.io.read_landmarks(lms[0])
    order = np.random.default_rng(0).permutation(len(names))
    shuffled = tmp_path / "shuffled.json"
    write_landmarks(shuffled, pts[order], [names[i] for i in order])
    renamed = tmp_path / "renamed.json"
    write_landmarks(renamed, pts, [*names[:-1], "Z"])
    kw = {"iterations": 1, "progress": False}
    ref = sa.build_atlas(
        verse3["meshes"][:2], verse3["template"], verse3["template_landmarks"], lms[:2], **kw
    )
    with pytest.warns(UserWarning, match="sub-verse013_segment_20"):
        a = sa.build_atlas(
            verse3["meshes"],
            verse3["template"],
            verse3["template_landmarks"],
            [shuffled, renamed, lms[2]],
            **kw,
        )
    assert a.report[0].landmark_error == pytest.approx(ref.report[0].landmark_error, rel=1e-9)
    np.testing.assert_allclose(a.registered[0], ref.registered[0], atol=1e-9)
    err = a.report[1].error
    assert "named as the template's" in err and "missing J" in err and "unknown Z" in err


def test_landmarks_far_from_their_mesh_warn(verse3):
    lms = [sa.io.read_landmarks(m.with_suffix(".json"))[1] for m in verse3["meshes"]]
    flipped = lms[1] * np.array([-1.0, -1.0, 1.0])  # RAS instead of LPS
    with pytest.warns(
        UserWarning, match=r"landmarks of 'sub-verse013_segment_20' are .*RAS vs LPS"
    ):
        sa.build_atlas(
            verse3["meshes"],
            verse3["template"],
            verse3["template_landmarks"],
            [lms[0], flipped, lms[2]],
            iterations=1,
            progress=False,
        )


def test_atlas_constructed_directly():
    x = np.random.default_rng(0).normal(size=(5, 8, 3))
    a = sa.Atlas.build(x)
    assert "0 shapes" in repr(a) and a.failures == [] and a.registered.shape == (0, 8, 3)


def test_each_shape_is_logged(scans, template, caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="shapeatlas"):
        sa.build_atlas(scans[0][:2], template, iterations=1, progress=False)
    done = [r for r in caplog.records if r.name == "shapeatlas" and "registered" in r.message]
    assert len(done) == 2 and all(r.levelno == logging.INFO for r in done)


def test_progress_off_when_stderr_is_not_a_terminal(scans, template, capsys):
    sa.build_atlas(scans[0][:2], template, iterations=1)
    assert "registering" not in capsys.readouterr().err
