"""shapeatlas.spatial: bad input gets a ValueError naming the argument."""

from __future__ import annotations

import numpy as np
import pytest

import shapeatlas as sa

RNG = np.random.default_rng(0)
PTS3 = RNG.uniform(-1, 1, (20, 3))


# ---------------------------------------------------------------- farthest point sampling
def test_farthest_point_sampling_checks():
    with pytest.raises(
        ValueError,
        match=r"Expected `k` to be an integer in \[1, 20\] \(at most the number of points\), got 21",
    ):
        sa.farthest_point_sampling(PTS3, 21)
