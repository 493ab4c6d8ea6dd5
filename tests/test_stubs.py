"""The hand-written stubs `_core.pyi` must match the compiled module (names and signatures)."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import shapeatlas
from shapeatlas import _core

STUB = Path(shapeatlas.__file__).with_name("_core.pyi")


def _params(node: ast.FunctionDef, drop_first: bool) -> list[tuple[str, str | None]]:
    args = node.args.args[1:] if drop_first else node.args.args
    defaults = [None] * (len(args) - len(node.args.defaults)) + [
        ast.unparse(d) for d in node.args.defaults
    ]
    return [(a.arg, d) for a, d in zip(args, defaults, strict=True)]


def _runtime_params(obj) -> list[tuple[str, str | None]]:
    sig = inspect.signature(obj)
    out = []
    for p in sig.parameters.values():
        d = None if p.default is inspect.Parameter.empty else repr(p.default)
        out.append((p.name, d))
    return out


def _stub_tree():
    return ast.parse(STUB.read_text())


def test_every_function_matches():
    tree = _stub_tree()
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    runtime = {
        name
        for name, obj in vars(_core).items()
        if callable(obj) and not name.startswith("_") and not inspect.isclass(obj)
    }
    assert set(funcs) == runtime
    for name, node in funcs.items():
        assert _params(node, False) == _runtime_params(getattr(_core, name)), name


def test_every_class_matches():
    tree = _stub_tree()
    classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    runtime = {n for n, o in vars(_core).items() if inspect.isclass(o) and not n.startswith("_")}
    assert set(classes) == runtime
    for cname, cnode in classes.items():
        cls = getattr(_core, cname)
        methods = {n.name: n for n in cnode.body if isinstance(n, ast.FunctionDef)}
        props = {
            n
            for n, m in methods.items()
            if any(isinstance(d, ast.Name) and d.id == "property" for d in m.decorator_list)
        }
        rt_props = {n for n, o in vars(cls).items() if inspect.isdatadescriptor(o)}
        rt_methods = {n for n, o in vars(cls).items() if callable(o) and not n.startswith("_")}
        assert props == rt_props, cname
        assert set(methods) - props - {"__new__"} == rt_methods, cname
        assert _params(methods["__new__"], True) == _runtime_params(cls), cname
        for m in rt_methods:
            assert _params(methods[m], True) == _runtime_params(getattr(cls, m))[1:] or (
                _params(methods[m], True) == _runtime_params(getattr(cls, m))
            ), f"{cname}.{m}"


def test_version_is_declared():
    assert "__version__" in STUB.read_text()
    assert isinstance(_core.__version__, str)
