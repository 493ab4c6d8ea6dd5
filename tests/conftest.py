"""Shared fixtures for the shapeatlas test-suite."""

from __future__ import annotations

import os
import pathlib

import numpy as np
import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parent.parent


def _missing(msg: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(msg, pytrace=False)
    pytest.skip(msg)


@pytest.fixture(scope="session")
def data_dir() -> pathlib.Path:
    """Root of the third-party test data (``$SHAPEATLAS_DATA`` or ``<repo>/../shared/data``)."""
    env = os.environ.get("SHAPEATLAS_DATA")
    path = pathlib.Path(env) if env else REPO_ROOT.parent / "shared" / "data"
    if not path.is_dir():
        _missing(f"test data folder not found: {path} (set SHAPEATLAS_DATA)")
    return path


def load_r_array(path: pathlib.Path, key: str = "x") -> np.ndarray:
    """Load an R-layout (k, m, n) landmark array from an .npz file as (n, k, m)."""
    with np.load(path, allow_pickle=False) as d:
        return np.ascontiguousarray(np.transpose(d[key], (2, 0, 1)).astype(np.float64))


def require(path: pathlib.Path) -> pathlib.Path:
    """Return ``path`` if it exists; otherwise skip (or fail on CI)."""
    if not path.exists():
        _missing(f"test data file not found: {path}")
    return path


VERSE_SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


@pytest.fixture(scope="session")
def verse_fold0(data_dir):
    """Leave-one-out fold 0 of the VerSe L1 vertebrae: ``(atlas of the other 9, the left-out
    raw mesh as a shapeatlas.Mesh, its 10 landmarks (10, 3))`` — built once per session (the
    atlas takes ~17 s on 2 cores)."""
    import trimesh

    import shapeatlas as sa

    folder = data_dir / "verse-l1-vertebrae"
    meshes = [require(folder / "raw" / f"sub-verse{s}_segment_20.ply") for s in VERSE_SUBJECTS]
    lms = [require(m.with_suffix(".json")) for m in meshes]
    keep = list(range(1, len(VERSE_SUBJECTS)))
    atlas = sa.build_atlas(
        [meshes[j] for j in keep],
        require(folder / "ref_20.ply"),
        require(folder / "ref_20.json"),
        [lms[j] for j in keep],
        progress=False,
    )
    raw = trimesh.load(meshes[0], process=False)
    _, landmarks = sa.io.read_landmarks(lms[0])
    return atlas, sa.Mesh(raw.vertices, raw.faces), np.asarray(landmarks)


@pytest.fixture(scope="session")
def verse_correspondence(data_dir, verse_fold0):
    """All 10 VerSe L1 vertebrae with 40 points in correspondence each (the template's 10
    landmarks and 30 spread-out vertices, carried by the registrations of ``verse_fold0``'s
    atlas and one more registration of the left-out subject): ``(meshes, points (10, 40, 3),
    landmarks (10, 10, 3), reference landmarks (10, 3))``."""
    import trimesh
    from aam_cases import correspondence_points

    import shapeatlas as sa

    folder = data_dir / "verse-l1-vertebrae"
    atlas, raw0, lms0 = verse_fold0
    ref = trimesh.load(require(folder / "ref_20.ply"), process=False)
    _, ref_lms = sa.io.read_landmarks(require(folder / "ref_20.json"))
    reg0, report = sa.register_template(
        ref, raw0, np.asarray(atlas.landmark_vertices), lms0, name=VERSE_SUBJECTS[0]
    )
    assert reg0 is not None, report
    assert len(atlas.names) == len(VERSE_SUBJECTS) - 1, atlas.names
    idx = correspondence_points(ref.vertices, atlas.landmark_vertices)
    registered = np.concatenate([reg0[None], np.asarray(atlas.registered)])
    meshes, landmarks = [raw0], [np.asarray(lms0)]
    for s in VERSE_SUBJECTS[1:]:
        f = folder / "raw" / f"sub-verse{s}_segment_20.ply"
        m = trimesh.load(require(f), process=False)
        meshes.append(sa.Mesh(m.vertices, m.faces))
        landmarks.append(np.asarray(sa.io.read_landmarks(f.with_suffix(".json"))[1]))
    return meshes, registered[:, idx], np.stack(landmarks), np.asarray(ref_lms)


@pytest.fixture(scope="session")
def verse_radiographs(verse_correspondence):
    """``view → (images (50, 256, 256), points (50, L, 2), subject (50,))``: lateral and AP
    DRRs of the 10 vertebrae, 5 view rotations each (``aam_cases.radiographs``)."""
    from aam_cases import radiographs

    meshes, points, landmarks, ref = verse_correspondence
    cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def get(view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if view not in cache:
            cache[view] = radiographs(meshes, list(points), list(landmarks), ref, view)
        return cache[view]

    return get


@pytest.fixture(scope="session")
def chest_vertebrae(data_dir):
    """The chest CT, its label map, the label ids, and the 14 vertebrae T1-L2 in
    correspondence: ``(ct, mask, ids, registered (14, V, 3), faces)`` (``density_cases``;
    ~25 s on 2 cores)."""
    from density_cases import label_ids, vertebra_meshes, vertebra_template

    import shapeatlas as sa

    folder = data_dir / "lidc-chest-ct-diffdrr"
    ct = sa.Volume.from_nifti(require(folder / "cxr.nii.gz"))
    mask = sa.Volume.from_nifti(require(folder / "mask.nii.gz"))
    ids = label_ids(require(folder / "structures.csv").parent)
    meshes = vertebra_meshes(mask, ids)
    template = vertebra_template(require(data_dir / "verse-l1-vertebrae" / "ref_20.ply").parent)
    atlas = sa.build_atlas(meshes, template, progress=False)
    assert len(atlas.names) == len(meshes), [r for r in atlas.report if not r.ok]
    return ct, mask, ids, np.asarray(atlas.registered), np.asarray(atlas.faces)
