"""Cohorts beyond one machine (issue 13 §2): the VerSe atlas build serial vs on a Dask
``LocalCluster`` of 1 and 2 worker processes, and a 4,000-shape x 10,000-vertex population
built streamed (column blocks) vs in memory: time and peak resident memory, each in its own
subprocess so the peaks are the builds' own.

Run: ``python benchmarks/bench_cohort.py [--quick]`` (``--quick``: 1,000 shapes).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _common import machine

import shapeatlas as sa

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "verse-l1-vertebrae"
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]

_POPULATION = """
import json, sys, time
import numpy as np
import shapeatlas as sa
def peak_mb():  # VmHWM: ru_maxrss would include the parent's RSS at fork (kept across exec)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
N, V, K, mode = int(sys.argv[1]), int(sys.argv[2]), 10, sys.argv[3]
pop = sa.synth.LowRankPopulation(V, K)
t = time.perf_counter()
if mode == "streamed":
    m = sa.ShapeModel.build(pop.shapes(N), n_modes=K)
else:
    m = sa.ShapeModel.build(np.stack(list(pop.shapes(N))), n_modes=K)
print(json.dumps({"seconds": time.perf_counter() - t,
                  "peak_mb": peak_mb(),
                  "variance": m.variance.tolist()}))
"""


def verse_build(mapper):
    meshes = [DATA / "raw" / f"sub-verse{s}_segment_20.ply" for s in SUBJECTS]
    t = time.perf_counter()
    atlas = sa.build_atlas(
        meshes,
        DATA / "ref_20.ply",
        DATA / "ref_20.json",
        [m.with_suffix(".json") for m in meshes],
        iterations=2,
        progress=False,
        map=mapper,
    )
    return time.perf_counter() - t, atlas


def main() -> None:
    quick = "--quick" in sys.argv
    print(machine())
    print("\n## VerSe L1 atlas build (10 meshes, 2 rounds): serial vs Dask LocalCluster")
    t0, ref = verse_build(None)
    print(f"  default (thread pool, 2 threads): {t0:6.1f} s")
    from distributed import Client, LocalCluster

    for n in (1, 2):
        with (
            LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            t, atlas = verse_build(client.map)
        same = float(np.abs(atlas.mean - ref.mean).max())
        print(f"  Dask, {n} worker process(es):     {t:6.1f} s  (mean differs by {same:.1e} mm)")

    n = 1000 if quick else 4000
    print(f"\n## {n} shapes x 10,000 vertices (float64: {n * 30000 * 8 / 1e9:.2f} GB), 10 modes")
    for mode in ("streamed", "in_memory"):
        run = subprocess.run(
            [sys.executable, "-c", _POPULATION, str(n), "10000", mode],
            capture_output=True,
            text=True,
            check=True,
        )
        r = json.loads(run.stdout.strip().splitlines()[-1])
        print(f"  {mode:9s}: {r['seconds']:6.1f} s, peak resident {r['peak_mb']:6.0f} MB")


if __name__ == "__main__":
    main()
