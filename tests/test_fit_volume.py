"""A shape model fitted to a CT image (issue: patient-specific reconstruction, §5): the VerSe L1
atlas (9 vertebrae) fitted to the T12 and L2 vertebrae of the chest CT in
``lidc-chest-ct-diffdrr`` from a start 10 mm and 10° off, judged against their TotalSegmentator
labels (Dice of the voxelized fit, mean symmetric surface distance to the label's surface)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ct_fit_cases import LPS_TO_RAS, scores, start_pose, true_pose
from density_cases import vertebra_meshes

import shapeatlas as sa
from shapeatlas.procrustes import SimilarityTransform


@pytest.fixture(scope="module")
def ct_case(chest_vertebrae, verse_fold0):
    ct, mask, ids, _, _ = chest_vertebrae
    atlas = verse_fold0[0]
    meshes = vertebra_meshes(mask, ids)
    return ct, mask, ids, atlas, {"T12": meshes[11], "L2": meshes[13]}


@pytest.mark.parametrize("name", ["T12", "L2"])
def test_fit_to_ct_from_10mm_10deg(ct_case, name: str) -> None:
    ct, mask, ids, atlas, meshes = ct_case
    mesh = meshes[name]
    label = ids[f"vertebrae_{name}"]
    pose = true_pose(atlas, mesh)
    init = start_pose(atlas, pose, np.random.default_rng(7 if name == "T12" else 11))
    msd0, dice0 = scores(init(atlas.mean), atlas.faces, mesh, mask, label)
    res = sa.fit_to_volume(atlas, ct, init)
    msd, dice = scores(res.vertices, res.faces, mesh, mask, label)
    msd_m, dice_m = scores(res.model_vertices, res.faces, mesh, mask, label)
    # the thresholds (measured, 10 starts: msd 0.88-1.02 mm, Dice 0.87-0.89)
    assert msd < 1.5 and dice >= 0.85, (msd, dice, msd0, dice0)
    assert msd < msd_m and dice > dice_m  # the local deformation helps
    assert dice0 < 0.6  # the start was really off
    assert res.refine == "local" and res.transform.dim == 3
    assert res.distance["model_to_boundary"]["mean"] < 1.0
    assert res.extra["boundary_offset"].shape == (len(atlas.mean),)
    assert np.isfinite(res.vertex_std).all()


def test_fit_to_ct_cli(ct_case, data_dir, tmp_path) -> None:
    from shapeatlas import cli

    ct, mask, ids, atlas, meshes = ct_case
    pose = start_pose(atlas, true_pose(atlas, meshes["L2"]), np.random.default_rng(3))
    model = tmp_path / "atlas.h5"
    atlas.save(model)
    init = tmp_path / "init.json"
    init.write_text(json.dumps(pose.matrix.tolist()))
    out = tmp_path / "l2.ply"
    ct_path = data_dir / "lidc-chest-ct-diffdrr" / "cxr.nii.gz"
    argv = ["fit", str(model), str(ct_path), "--init", str(init), "-o", str(out)]
    assert cli.main(argv) == 0
    report = json.loads((tmp_path / "l2_fit.json").read_text())
    assert report["distance_mm"]["model_to_boundary"]["mean"] < 1.0
    assert report["noise_variance_mm2"] == 1.0
    assert (tmp_path / "l2_fit.png").stat().st_size > 10_000
    fitted = sa.io.read_mesh(out)
    msd, dice = scores(
        np.asarray(fitted.vertices),
        np.asarray(fitted.faces),
        meshes["L2"],
        mask,
        ids["vertebrae_L2"],
    )
    assert msd < 1.5 and dice >= 0.85
    assert cli.main(["fit", str(model), str(ct_path), "-o", str(out)]) != 0


def test_fit_to_volume_errors(ct_case) -> None:
    ct, _, _, atlas, _ = ct_case
    init = SimilarityTransform(LPS_TO_RAS, 1.0, np.zeros(3))
    with pytest.raises(TypeError, match="init"):
        sa.fit_to_volume(atlas, ct, np.eye(4))
    with pytest.raises(TypeError, match="volume"):
        sa.fit_to_volume(atlas, np.zeros((4, 4, 4)), init)
    with pytest.raises(ValueError, match="faces"):
        sa.fit_to_volume(sa.ShapeModel(atlas.mean, atlas.basis, atlas.variance), ct, init)
    with pytest.raises(ValueError, match="lengths"):
        sa.fit_to_volume(atlas, ct, init, lengths=(12.0, 6.0), iterations=(5,))
    with pytest.raises(ValueError, match="polarity"):
        sa.fit_to_volume(atlas, ct, init, polarity="up")
    with pytest.raises(ValueError, match="noise_variance"):
        sa.fit_to_volume(atlas, ct, init, noise_variance=0.0)
