"""The hand-written stubs `_core.pyi` must match the compiled module: mypy's stubtest compares
every name, signature (positional and keyword-only parameters, defaults) and class member."""

from __future__ import annotations

import subprocess
import sys

from shapeatlas import _core


def test_stubtest_is_clean():
    r = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "shapeatlas._core", "--concise"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_version_is_declared():
    assert isinstance(_core.__version__, str)
