"""Procrustes, GPA and SimilarityTransform: bad input gets a ValueError/TypeError naming the
argument, the expectation and what came."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
PTS3 = RNG.uniform(-1, 1, (20, 3))
POP = RNG.normal(size=(6, 10, 3))


# ---------------------------------------------------------------- Procrustes
def test_procrustes_shapes():
    with pytest.raises(
        ValueError, match=r"Expected `target` to have shape \(20, 3\), got \(20, 2\)"
    ):
        sa.procrustes(PTS3, PTS3[:, :2])
    with pytest.raises(
        ValueError, match=r"Expected `target` to have shape \(20, 3\), got \(19, 3\)"
    ):
        sa.procrustes(PTS3, PTS3[:19])
    with pytest.raises(ValueError, match=r"Expected `source` to have at least 2 points, got 1"):
        sa.procrustes(PTS3[:1], PTS3[:1])
    with pytest.raises(ValueError, match=r"Expected `source` to have shape \(n, D\), got \(60,\)"):
        sa.procrustes(PTS3.ravel(), PTS3.ravel())


def test_procrustes_values():
    bad = PTS3.copy()
    bad[4, 0] = np.nan
    with pytest.raises(
        ValueError,
        match=r"Expected `target` to contain only finite values, got a non-finite value in row 4",
    ):
        sa.procrustes(PTS3, bad)
    with pytest.raises(
        ValueError,
        match=r"Expected `weights` to be finite non-negative values, got -1 at index 3",
    ):
        w = np.ones(20)
        w[3] = -1
        sa.procrustes(PTS3, PTS3, weights=w)
    with pytest.raises(ValueError, match=r"Expected `weights` to be at least one positive weight"):
        sa.procrustes(PTS3, PTS3, weights=np.zeros(20))
    with pytest.raises(ValueError, match=r"Expected `weights` to have shape \(20,\), got \(19,\)"):
        sa.procrustes(PTS3, PTS3, weights=np.ones(19))
    same = np.ones((5, 3))
    with pytest.raises(ValueError, match=r"Expected `source` to be points with non-zero spread"):
        sa.procrustes(same, PTS3[:5])


def test_gpa_errors():
    with pytest.raises(ValueError, match=r"Expected `shapes` to have at least 2 shapes, got 1"):
        sa.generalized_procrustes(POP[:1])
    with pytest.raises(ValueError, match=r"Expected `tol` to be positive, got -1.0"):
        sa.generalized_procrustes(POP, tol=-1)
    with pytest.raises(ValueError, match=r"Expected `max_iter` to be an integer >= 1, got 0"):
        sa.generalized_procrustes(POP, max_iter=0)
    flat = POP.copy()
    flat[2] = 1.0
    with pytest.raises(ValueError, match=r"shape 2 has all its points equal"):
        sa.generalized_procrustes(flat)


def test_gpa_warns_when_not_converged():
    with pytest.warns(RuntimeWarning, match=r"did not converge in 1 iterations"):
        sa.generalized_procrustes(POP, max_iter=1)


def test_similarity_transform_checks():
    t = sa.procrustes(PTS3, PTS3 * 2)
    with pytest.raises(ValueError, match=r"Expected `points` to have shape \(n, 3\), got \(4, 2\)"):
        t.apply(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"Expected `scale` to be positive, got -1"):
        sa.SimilarityTransform(np.eye(3), -1.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"Expected `rotation` to be an orthogonal matrix"):
        sa.SimilarityTransform(np.eye(3) * 1.1, 1.0, np.zeros(3))
    with pytest.raises(
        ValueError, match=r"Expected `rotation` to have shape \(3, 3\), got \(2, 2\)"
    ):
        sa.SimilarityTransform(np.eye(2), 1.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"Expected `matrix` to be a similarity"):
        sa.SimilarityTransform.from_matrix(np.diag([1.0, 2.0, 3.0, 1.0]))


def test_rotation_angle_of_2d_and_3d_rotations():
    from shapeatlas.procrustes import rotation_angle, rotation_from_vector

    rng = np.random.default_rng(5)
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, np.pi) / np.linalg.norm(w)
        r = rotation_from_vector(w)
        assert rotation_angle(r) == pytest.approx(np.linalg.norm(w), abs=1e-7)
        t = sa.SimilarityTransform(r, 2.0, rng.normal(size=3))
        assert t.rotation_angle == rotation_angle(r)
    a = 2.5
    r2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    assert rotation_angle(r2) == pytest.approx(a, abs=1e-12)
    assert rotation_angle(np.eye(3)) == 0.0
    with pytest.raises(ValueError, match=r"`rotation` to have shape \(2, 2\) or \(3, 3\)"):
        rotation_angle(np.eye(4))
