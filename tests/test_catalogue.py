"""The bad-input catalogue (issue 13 §3): every case of ``catalogue_cases.CASES`` runs in a
subprocess (one process for the lot; a case that kills the interpreter is counted as a crash and
the rest go on in a fresh one). Asserted: 0 crashes, 0 panics, 0 silent NaN/empty results,
every error a ValueError/TypeError/OSError naming the argument or file, and the other memory
layouts giving the same results."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import catalogue_cases

HERE = Path(__file__).parent


def _run_all(names: list[str]) -> dict[str, dict[str, str]]:
    results: dict[str, dict[str, str]] = {}
    todo = list(names)
    while todo:
        proc = subprocess.run(
            [sys.executable, str(HERE / "catalogue_cases.py"), *todo],
            capture_output=True,
            text=True,
            timeout=900,
            env={**os.environ, "MPLBACKEND": "Agg"},
            check=False,
        )
        started = None
        for line in proc.stdout.splitlines():
            if line.startswith("START "):
                started = line[6:]
            elif line.startswith("{"):
                r = json.loads(line)
                results[r["name"]] = r
                started = None
        if started is not None or proc.returncode != 0:
            crashed = started or todo[len([n for n in todo if n in results])]
            results[crashed] = {
                "name": crashed,
                "status": "crash",
                "detail": f"exit {proc.returncode}: {proc.stderr[-500:]}",
            }
        todo = [n for n in todo if n not in results]
    return results


def test_catalogue_of_bad_inputs():
    names = list(catalogue_cases.CASES)
    assert len(names) >= 100
    results = _run_all(names)
    counts = Counter(r["status"] for r in results.values())
    bad = {n: f"{r['status']}: {r['detail']}" for n, r in results.items() if r["status"] != "pass"}
    assert not bad, f"{dict(counts)}\n" + "\n".join(f"{k}: {v}" for k, v in sorted(bad.items()))
    assert counts["pass"] == len(names)
