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
