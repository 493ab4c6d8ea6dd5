"""The synthetic femur population and the `shapeatlas demo` command."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.metadata import entry_points

import numpy as np
import pytest
import trimesh

from shapeatlas import ShapeModel, synth
from shapeatlas.cli import main


@pytest.fixture(scope="module")
def pop():
    return synth.femur_population(6, seed=3)


def test_population_is_reproducible(pop):
    again = synth.femur_population(6, seed=3)
    assert np.array_equal(pop.vertices, again.vertices)
    other = synth.femur_population(6, seed=4)
    assert not np.allclose(pop.vertices, other.vertices)
    for k in synth.FEMUR_PARAMETERS:
        assert np.array_equal(pop.parameters[k], again.parameters[k])


def test_meshes_are_closed_oriented_and_in_correspondence(pop):
    v = pop.vertices.shape[1]
    assert pop.vertices.shape == (6, v, 3) and v > 3000
    for m in pop.meshes:
        assert isinstance(m, trimesh.Trimesh)
        assert m.is_watertight and m.is_winding_consistent
        assert m.volume > 0  # outward normals
        # no slivers: the relaxed template has well-shaped triangles
        assert m.area_faces.min() > 0.05
        angles = trimesh.triangles.angles(m.triangles)
        assert np.degrees(angles.min()) > 5.0
        assert m.euler_number == 2  # a sphere's topology


def test_vertices_lie_on_each_implicit_surface(pop):
    for i in range(len(pop)):
        p = {k: float(v[i]) for k, v in pop.parameters.items()}
        f = synth.femur_sdf(p)
        assert np.abs(f(pop.vertices[i])).max() < 1e-6


def test_head_radius_and_neck_geometry_are_the_parameters(pop):
    for i in range(len(pop)):
        p = {k: float(v[i]) for k, v in pop.parameters.items()}
        g = synth._geometry(p)
        rel = pop.vertices[i] - g.head
        d = np.linalg.norm(rel, axis=1)
        cap = (d < p["head_radius"] + 5.0) & (rel @ g.axis > 0.3 * p["head_radius"])
        # the far cap of the head is the sphere itself
        assert cap.sum() > 100
        assert np.abs(d[cap] - p["head_radius"]).max() < 0.01
        # neck-shaft angle: angle between the neck axis and the distal shaft axis
        ang = np.degrees(np.arccos(-g.axis[2]))
        assert abs(ang - p["neck_shaft_angle"]) < 1e-9


def test_parameter_distributions():
    p = synth.femur_parameters(4000, seed=0)
    for k, (mu, sd, _) in synth.FEMUR_PARAMETERS.items():
        assert abs(p[k].mean() - mu) < 0.1 * sd
        assert abs(p[k].std() - sd) < 0.1 * sd
        assert np.all(np.abs(p[k] - mu) <= 2.5 * sd * 1.42)
    # the common size factor correlates head and shaft radii
    assert np.corrcoef(p["head_radius"], p["shaft_radius"])[0, 1] > 0.4


def test_model_of_the_population_has_few_dominant_modes(pop):
    big = synth.femur_population(20, seed=1)
    m = ShapeModel.build(big.meshes)
    assert m.faces is not None and m.faces.shape == big.faces.shape
    # five anatomical parameters: five modes carry (almost) all of the variance
    assert m.explained_variance_ratio[:5].sum() > 0.99
    assert m.explained_variance_ratio[5:].sum() < 0.01


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"Expected `params` to give .*missing \['anteversion'\]"):
        synth.femur_sdf({k: v[0] for k, v in synth.FEMUR_PARAMETERS.items() if k != "anteversion"})
    with pytest.raises(
        ValueError, match=r"Expected `resolution` to be a positive number of mm, got 0"
    ):
        synth.femur_template(0)
    with pytest.raises(ValueError, match=r"Expected `n` to be a positive integer, got 0"):
        synth.femur_population(0)


def test_demo_writes_the_report(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "-n", "6", "--seed", "2", "--iterations", "1"]
    assert main([*args, "--resolution", "3.5", "-q"]) == 0
    text = capsys.readouterr().out
    assert "not in correspondence" in text and "explained variance by mode" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["n_shapes"] == 6 and metrics["n_registered"] == 6
    # every femur had its own tessellation, the atlas has the template's
    assert len(set(metrics["mesh_vertices"])) > 1
    assert max(metrics["registration_surface_distance_mm"]) < 0.5
    r = np.array(metrics["explained_variance_ratio"])
    assert np.all(np.diff(r) <= 1e-12) and 0.999 < r.sum() <= 1.0 + 1e-9
    g = metrics["generalization_vertex_mm"]
    assert g[0] > g[-1]
    import matplotlib.image as mpimg

    for name in ("modes.png", "validation.png"):
        img = mpimg.imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 300
        # not a blank figure
        assert (img[..., :3].std(axis=2) > 0.05).mean() > 0.01
    mean = trimesh.load(out / "mean.ply", process=False)
    assert mean.is_watertight and len(mean.vertices) == metrics["template_vertices"]
    from shapeatlas import Atlas

    atlas = Atlas.load(out / "atlas.h5")
    assert atlas.n_modes == metrics["n_modes"] and len(atlas.names) == 6


def test_demo_bad_output_is_an_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["demo", "--out", str(f / "sub"), "-n", "3", "-q"]) == 2
    assert "error" in capsys.readouterr().err


def test_console_script_is_installed():
    eps = entry_points(group="console_scripts")
    assert any(e.name == "shapeatlas" and e.value == "shapeatlas.cli:main" for e in eps)
    r = subprocess.run(
        [sys.executable, "-m", "shapeatlas", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert r.stdout.startswith("shapeatlas ")
