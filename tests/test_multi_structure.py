"""Multi-structure models (issue 10 §4): one joint PCA over the knee's femur, tibia and patella
(`../shared/data/knee-ssm-synthetic`, in correspondence), each structure's marginal model
against the single-structure PCA (an exact oracle), predicting the tibia and patella from a
held-out femur, files (Statismo layout kept, ranges in ``modelinfo``), the multi-structure
``build_atlas``, and bad input."""

from __future__ import annotations

import pickle

import h5py
import numpy as np
import pytest
from conftest import require

import shapeatlas as sa

trimesh = pytest.importorskip("trimesh")
BONES = ("Femur", "Tibia", "Patella")


@pytest.fixture(scope="module")
def knees(data_dir):
    root = data_dir / "knee-ssm-synthetic" / "meshes"
    out = {}
    for b in BONES:
        out[b.lower()] = [
            trimesh.load(require(root / f"S{i:03d}_{b}.ply"), process=False) for i in range(1, 13)
        ]
    return out


@pytest.fixture(scope="module")
def model(knees):
    return sa.ShapeModel.build(knees)


def _cov(m):
    b = m.basis * np.sqrt(m.variance)
    return b @ b.T


def test_joint_model_has_named_structures(model, knees):
    assert list(model.components) == ["femur", "tibia", "patella"]
    assert model.components["tibia"] == (7313, 7313 + 5880)
    assert model.n_points == 7313 + 5880 + 1510
    assert "structures femur/tibia/patella" in repr(model)
    for name, meshes in knees.items():
        np.testing.assert_array_equal(model.component_faces(name), meshes[0].faces)


def test_marginal_equals_the_single_structure_model(model, knees):
    """With every mode kept, the joint model's marginal of a structure is that structure's
    own sample Gaussian: same mean, same covariance as its single-structure PCA."""
    for name in ("patella", "tibia"):
        own = sa.ShapeModel.build(knees[name])
        m = model.component(name)
        np.testing.assert_allclose(m.mean, own.mean, atol=1e-9)
        c1, c2 = _cov(m), _cov(own)
        np.testing.assert_allclose(c1, c2, atol=1e-9 * np.abs(c2).max())
        np.testing.assert_allclose(m.variance, own.variance[: len(m.variance)], rtol=1e-8)
        np.testing.assert_array_equal(m.faces, knees[name][0].faces)
        assert m.components == {}


def test_predict_tibia_and_patella_from_a_held_out_femur(knees):
    """Leave one subject out (3 folds here; benchmarks/ runs all 12): the joint model of the
    other 11 conditioned on the held-out femur predicts its tibia and patella much better than
    their mean."""
    rows = []
    for k in (0, 5, 11):
        train = {n: [m for i, m in enumerate(ms) if i != k] for n, ms in knees.items()}
        joint = sa.ShapeModel.build(train)
        given = joint.conditional({"femur": knees["femur"][k]}, noise_variance=1.0)
        for name in ("tibia", "patella"):
            truth = np.asarray(knees[name][k].vertices)
            pred = np.linalg.norm(given.component(name).mean - truth, axis=1).mean()
            prior = np.linalg.norm(joint.component(name).mean - truth, axis=1).mean()
            rows.append((k, name, pred, prior))
            assert pred < 0.5 * prior, (k, name, pred, prior)
        # the uncertainty of the predicted structures shrinks too
        assert (
            given.component("tibia").vertex_std().mean()
            < joint.component("tibia").vertex_std().mean()
        )
    for k, name, pred, prior in rows:
        print(f"subject {k + 1}: {name} from the femur {pred:.2f} mm (its mean: {prior:.2f} mm)")


@pytest.mark.parametrize("suffix", [".h5", ".npz"])
def test_files_keep_the_structures(model, tmp_path, suffix):
    path = tmp_path / f"knee{suffix}"
    model.save(path)
    back = sa.ShapeModel.load(path)
    assert back.components == model.components
    np.testing.assert_allclose(back.component("patella").mean, model.component("patella").mean)
    if suffix == ".h5":
        with h5py.File(path, "r") as h:
            # Statismo's layout: one representer with the merged faces; ranges in modelinfo
            assert h["representer"]["cells"].shape == (3, len(model.faces))
            assert h["representer"]["points"].shape == (3, model.n_points)
            assert [n.decode() for n in h["modelinfo"]["components"]["names"]] == list(
                model.components
            )
        # a reader of the Statismo datasets alone (no shapeatlas group) still gets the model
        with h5py.File(path, "a") as h:
            del h["shapeatlas"]
        plain = sa.ShapeModel.load(path)
        assert plain.n_points == model.n_points and plain.components == model.components
        np.testing.assert_allclose(plain.mean, model.mean, atol=1e-3)


def test_pickle_truncate_posterior_keep_the_structures(model, knees):
    assert pickle.loads(pickle.dumps(model)).components == model.components
    assert model.truncate(3).components == model.components
    femur = np.asarray(knees["femur"][0].vertices)
    post = model.posterior(femur[:10], np.arange(10), 1.0)
    assert post.components == model.components


def test_multi_structure_build_atlas(data_dir, tmp_path):
    root = data_dir / "knee-ssm-synthetic"
    subjects = [f"S{i:03d}" for i in range(1, 5)]
    meshes = {
        b.lower(): [root / "meshes" / f"{s}_{b}.ply" for s in subjects]
        for b in ("Femur", "Patella")
    }
    template = {
        "femur": root / "reference_model" / "mean_Femur.ply",
        "patella": root / "reference_model" / "mean_Patella.ply",
    }
    atlas = sa.build_atlas(meshes, template, iterations=1, names=subjects)
    assert atlas.components == {"femur": (0, 7313), "patella": (7313, 8823)}
    assert atlas.names == subjects and atlas.aligned.shape == (4, 8823, 3)
    assert len(atlas.report) == 8 and not atlas.failures
    # the registrations are close to the meshes (which are in correspondence with the template)
    for i, s in enumerate(subjects):
        truth = trimesh.load(root / "meshes" / f"{s}_Patella.ply", process=False)
        err = np.linalg.norm(atlas.registered[i, 7313:] - truth.vertices, axis=1).mean()
        assert err < 2.0, (s, err)  # vertex correspondence (non-rigid ICP slides a little)
    np.testing.assert_array_equal(
        atlas.component_faces("patella"), trimesh.load(template["patella"], process=False).faces
    )
    path = tmp_path / "knee_atlas.h5"
    atlas.save(path)
    back = sa.Atlas.load(path)
    assert back.components == atlas.components and back.names == subjects


def test_bad_input_names_the_argument(model, knees):
    with pytest.raises(ValueError, match="component among"):
        model.component("fibula")
    with pytest.raises(ValueError, match="observed\\['femur'\\]"):
        model.conditional({"femur": np.zeros((10, 3))})
    with pytest.raises(ValueError, match="subjects"):
        sa.ShapeModel.build({"femur": knees["femur"], "tibia": knees["tibia"][:5]})
    single = sa.ShapeModel.build(knees["patella"])
    with pytest.raises(ValueError, match="multi-structure"):
        single.component("patella")
    m = single
    with pytest.raises(ValueError, match="cover"):
        sa.ShapeModel(m.mean, m.basis, m.variance, components={"a": (0, 100), "b": (200, 1510)})
    with pytest.raises(ValueError, match="across two"):
        sa.ShapeModel(
            m.mean, m.basis, m.variance, faces=m.faces, components={"a": (0, 700), "b": (700, 1510)}
        )
    with pytest.raises(ValueError, match="structures"):
        sa.build_atlas({"femur": ["a.ply", "b.ply"]}, {"tibia": "t.ply"})
