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
