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


def test_mesh_parameters_are_annotated_mesh_like():
    """Every public function and method whose parameter is a mesh (``mesh``, ``template``)
    says so with ``MeshLike`` (a Mesh, a trimesh.Trimesh or (vertices, faces)), not ``Any``."""
    import inspect

    import shapeatlas as sa
    import shapeatlas.body  # noqa: F401

    # a converter of anything (TypeError otherwise), and a synthetic template given as arrays
    EXEMPT = {sa.mesh.as_mesh, sa.synth.femur_mesh}
    modules = [
        m for name, m in vars(sa).items() if inspect.ismodule(m) and not name.startswith("_")
    ]
    modules += [sa.body.fit, sa.body.skeleton, sa.body.depth_camera]
    checked, wrong = 0, []
    for mod in modules:
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name, None)
            if obj is None:
                continue
            fns = [obj] if inspect.isfunction(obj) else []
            if inspect.isclass(obj):
                fns = [f for n, f in vars(obj).items() if inspect.isfunction(f) and n[0] != "_"]
                fns += [f.__func__ for f in vars(obj).values() if isinstance(f, classmethod)]
            for fn in fns:
                for p in inspect.signature(fn).parameters.values():
                    if p.name in ("mesh", "template") and fn.__module__.startswith("shapeatlas"):
                        if fn in EXEMPT:
                            continue
                        checked += 1
                        if not any(
                            t in str(p.annotation) for t in ("MeshLike", "HasVerticesFaces")
                        ):
                            wrong.append(
                                f"{fn.__module__}.{fn.__qualname__}({p.name}: {p.annotation})"
                            )
    assert checked >= 15, checked
    assert not wrong, wrong
