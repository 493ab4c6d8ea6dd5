"""Shared helpers of the benchmark scripts: timing, peak memory, machine description."""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Callable
from typing import Any


def machine() -> str:
    """One line describing the machine (the figures depend on it)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {cpu}, Python {platform.python_version()}"


def best_of(fn: Callable[[], Any], repeat: int = 3) -> tuple[float, Any]:
    """Best wall time of ``repeat`` calls (seconds) and the last result."""
    best = float("inf")
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def reset_peak_rss() -> None:
    """Reset the kernel's peak-RSS counter of this process (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def peak_rss_mib() -> float:
    """Peak resident memory of this process since the last reset, MiB (Linux)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def rss_mib() -> float:
    """Current resident memory, MiB (Linux)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def report(name: str, ours: float, anchor: float, anchor_name: str, target: str) -> str:
    """A line with both timings and the ratio."""
    ratio = anchor / ours

    def fmt(t: float) -> str:
        return f"{t * 1e3:.3f} ms" if t < 0.1 else f"{t:.3f} s"

    line = (
        f"{name}: shapeatlas {fmt(ours)} | {anchor_name} {fmt(anchor)} | "
        f"ratio {ratio:.1f}x (target {target})"
    )
    print(line, flush=True)
    return line
