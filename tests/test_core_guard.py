"""Guard of the Rust boundary: every public callable of ``shapeatlas._core`` is called with bad
arguments, and only ordinary ``ValueError`` / ``TypeError`` (``ShapeatlasError`` is a
``ValueError``), and pyo3's ``OverflowError`` for an int out of range of a Rust integer type,
may escape.

The walk is discovered from ``dir(_core)`` and the stubs ``_core.pyi``: module functions, class
constructors (``MeshCore``), static methods (``PcaModel.fit``) and methods
(``MeshCore.closest_points``); exception classes are left out. Every callable needs an entry in
``SPECS`` (its valid arguments, an output check and its bad-argument recipes): a new one without
fails ``test_every_callable_has_a_recipe`` and its own ``<name>-NO_RECIPE`` case; a name in the
stubs that the compiled module lacks fails as ``<name>-STUB_ONLY``.

What must not escape: ``pyo3_runtime.PanicException`` (a ``BaseException``: a Rust panic crossed
the boundary), an exception whose message says ``internal error`` (the bindings' panic catcher:
a panic, not validation), any ``BaseException`` that is not an ``Exception``, or any other
exception type. A call that succeeds on an invalid input is a failure too: each recipe says
whether the bad input must raise (``RAISE``), may succeed with a well-formed output (``OK``: no
NaN, the lengths its inputs imply) or may succeed only with exactly the valid call's output
(``SAME``: the same values in another memory layout or container).

Recipes that could abort the interpreter (huge allocations) run in a subprocess under a memory
limit; so do the cases listed in ``CRASHES`` (found to kill the interpreter); such a run must
exit 0 with no ``PanicException`` on stderr.
"""

from __future__ import annotations

import ast
import builtins
import inspect
import math
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import shapeatlas as sa
from shapeatlas import _core

STUB = Path(sa.__file__).with_name("_core.pyi")

RAISE = "raise"  # the bad input must raise an allowed exception
OK = "ok"  # may raise, or succeed with a well-formed output (no NaN, right lengths)
SAME = "same"  # may raise, or succeed with exactly the valid call's output

# (callable, recipe) pairs that killed the interpreter (signal) when run in-process: always run
# in a subprocess so the rest of the run survives.
CRASHES: set[tuple[str, str]] = set()


@dataclass(frozen=True)
class Recipe:
    mutate: Callable[[dict[str, Any]], dict[str, Any]]
    expect: str
    overflow: bool = False  # an int out of the Rust type's range: OverflowError allowed too
    allow_nan: bool = False  # NaN in the output is a correct answer here
    isolate: bool = False  # run in a subprocess (could abort the interpreter)


@dataclass(frozen=True)
class Spec:
    base: Callable[[], dict[str, Any]]  # valid arguments by name, in signature order
    check: Callable[[Any, dict[str, Any]], None]  # asserts the output fits the arguments
    recipes: dict[str, Recipe]
    fingerprint: Callable[[Any], Any] = lambda out: out  # comparable/NaN-checkable view


# --------------------------------------------------------------------------------------------
# valid inputs, built through the package's own code paths

RNG_SEED = 1234


def _rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


@cache
def _femur() -> tuple[np.ndarray, np.ndarray]:
    v, f = sa.synth.femur_template(8.0)
    return np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(f, dtype=np.uint32)


@cache
def _mesh() -> Any:
    return sa.Mesh(*_femur())._core


OCTA_V = np.array(
    [[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
OCTA_F = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]],
    dtype=np.uint32,
)


@cache
def _open_mesh() -> Any:
    """The upper half of an octahedron: a square pyramid without its base (open)."""
    return sa.Mesh(OCTA_V[:5], OCTA_F[:4])._core


@cache
def _single_triangle() -> Any:
    return sa.Mesh(OCTA_V[[0, 2, 4]], np.array([[0, 1, 2]]))._core


@cache
def _unreferenced_vertex_mesh() -> Any:
    """A closed octahedron plus one vertex that no face uses."""
    v = np.vstack([OCTA_V, [[3.0, 3.0, 3.0]]])
    return _core.MeshCore(v, OCTA_F)


@cache
def _sphere(scale: float = 1.0) -> Any:
    m = sa.Mesh(OCTA_V * scale + [0.05, 0.0, 0.0], OCTA_F).subdivide(1)
    return m._core


@cache
def _sphere_vertices(scale: float) -> np.ndarray:
    return sa.Mesh(OCTA_V * scale + [0.05, 0.0, 0.0], OCTA_F).subdivide(1).vertices.copy()


def _rot_z(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


W, H = 16, 12


@cache
def _c_arm(iso: tuple[float, float, float]) -> Any:
    """A small C-arm view (W x H pixels) centred on ``iso``, through the package."""
    return sa.View.from_c_arm(1000.0, 600.0, 8.0, (W, H), primary_angle=10.0, isocenter=iso)


def _femur_iso() -> tuple[float, float, float]:
    return tuple(float(x) for x in _femur()[0].mean(axis=0))


def _femur_view() -> Any:
    return _c_arm(_femur_iso())._core


def _femur_matrix() -> np.ndarray:
    return np.ascontiguousarray(_c_arm(_femur_iso()).matrix)


VOL_SHAPE = (5, 4, 3)
VOL_SPACING = np.array([1.0, 1.5, 2.0])
VOL_ORIGIN = np.array([0.5, -1.0, 2.0])
VOL_DIRECTION = _rot_z(30.0)


def _vol_data() -> np.ndarray:
    return _rng().uniform(-200.0, 800.0, VOL_SHAPE)


def _vol_points() -> np.ndarray:
    idx = np.array([[1.2, 0.5, 1.0], [3.7, 2.2, 0.3], [0.0, 0.0, 0.0], [2.5, 1.5, 1.9]])
    return VOL_ORIGIN + (idx * VOL_SPACING) @ VOL_DIRECTION.T


GRID_SHAPES: dict[int, tuple[int, ...]] = {}  # id(GridCore) -> its shape (not exposed)


def _grid(shape: Any, spacing: Any, origin: Any, direction: Any) -> Any:
    g = _core.GridCore(list(shape), np.asarray(spacing), np.asarray(origin), direction)
    GRID_SHAPES[id(g)] = tuple(int(x) for x in shape)
    return g


@cache
def _vol_grid() -> Any:
    g = sa.Volume(_vol_data(), VOL_SPACING, VOL_ORIGIN, VOL_DIRECTION)._grid
    GRID_SHAPES[id(g)] = VOL_SHAPE
    return g


@cache
def _vol_view() -> Any:
    centre = VOL_ORIGIN + VOL_DIRECTION @ ((np.array(VOL_SHAPE) - 1) / 2 * VOL_SPACING)
    return _c_arm(tuple(float(x) for x in centre))._core


def _femur_grid_args() -> dict[str, Any]:
    """A grid over the femur's bounding box."""
    v = _femur()[0]
    lo, hi = v.min(axis=0) - 4.0, v.max(axis=0) + 4.0
    shape = [6, 5, 9]
    return {
        "shape": shape,
        "spacing": (hi - lo) / (np.array(shape) - 1),
        "origin": lo,
        "direction": np.eye(3),
    }


@cache
def _femur_grid() -> Any:
    return _grid(**_femur_grid_args())


@cache
def _huge_grid() -> Any:
    """A valid geometry of 2**60 voxels (no allocation until something is computed on it)."""
    a = _femur_grid_args()
    return _grid([2**20] * 3, a["spacing"] / 2**17, a["origin"], a["direction"])


def _huge_view(side: int) -> Any:
    return _core.ViewCore(_femur_matrix(), side, side)


PCA_N, PCA_P = 6, 9


def _pca_data() -> np.ndarray:
    return _rng().normal(size=(PCA_N, PCA_P))


@cache
def _pca() -> Any:
    return sa.ShapeModel.build(_pca_data().reshape(PCA_N, 3, 3))._core


@cache
def _rbf() -> Any:
    a = _rbf_args()
    return _core.RbfCore(*a.values())


def _rbf_args() -> dict[str, Any]:
    rng = _rng()
    src = rng.normal(size=(12, 3))
    return {
        "source": src,
        "target": np.ascontiguousarray(np.c_[src[:, 0] ** 2, src[:, 1] + src[:, 2]]),
        "kernel": "thin_plate_spline",
        "epsilon": None,
        "smoothing": np.zeros(0),
        "degree": 1,
        "center_indices": None,
        "n_centers": None,
        "chunk_rows": 0,
    }


# --------------------------------------------------------------------------------------------
# argument mutations


def _set(name: str, make: Callable[[], Any]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """Replace argument ``name`` with ``make()`` (built when the case runs)."""

    def mutate(args: dict[str, Any]) -> dict[str, Any]:
        out = dict(args)
        out[name] = make()
        return out

    return mutate


def _val(name: str, value: Any) -> Callable[[dict[str, Any]], dict[str, Any]]:
    return _set(name, lambda: value)


def _mod(name: str, fn: Callable[[Any], Any]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """Replace argument ``name`` with ``fn(old value)``."""

    def mutate(args: dict[str, Any]) -> dict[str, Any]:
        out = dict(args)
        out[name] = fn(args[name])
        return out

    return mutate


def _many(**makes: Callable[[dict[str, Any]], Any]) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """Replace several arguments at once; each factory gets the valid arguments."""

    def mutate(args: dict[str, Any]) -> dict[str, Any]:
        out = dict(args)
        for k, make in makes.items():
            out[k] = make(args)
        return out

    return mutate


def _extra(args: dict[str, Any]) -> dict[str, Any]:
    return {**args, "__extra__": 1}


def _poke(a: np.ndarray, value: float) -> np.ndarray:
    b = np.array(a, dtype=np.float64, copy=True)
    b.flat[min(1, b.size - 1)] = value
    return b


def _empty(a: np.ndarray) -> np.ndarray:
    return np.zeros((0,) + np.shape(a)[1:], dtype=np.asarray(a).dtype)


def _strided(a: np.ndarray) -> np.ndarray:
    """The same values, not contiguous (every other element of a doubled last axis)."""
    b = np.repeat(a, 2, axis=-1)[..., ::2]
    assert not b.flags.c_contiguous and np.array_equal(b, a)
    return b


def _fortran(a: np.ndarray) -> np.ndarray:
    b = np.asfortranarray(a)
    assert not b.flags.c_contiguous
    return b


def _array_recipes(
    name: str,
    ndim: int,
    wrong: dict[str, Callable[[np.ndarray], Any]],
    *,
    nan: str = RAISE,
    inf: str = RAISE,
    empty: str = RAISE,
    none: str = RAISE,
    nan_ok: bool = False,
) -> dict[str, Recipe]:
    """Bad float64 arrays for argument ``name``: wrong shapes (must raise), NaN, inf, empty,
    wrong dtypes, other layouts, a list, and None (``none=OK`` where None means a default)."""
    r = {f"{name}_{tag}": Recipe(_mod(name, fn), RAISE) for tag, fn in wrong.items()}
    r[f"{name}_nan"] = Recipe(_mod(name, partial(_poke, value=np.nan)), nan, allow_nan=nan_ok)
    r[f"{name}_inf"] = Recipe(_mod(name, partial(_poke, value=np.inf)), inf, allow_nan=nan_ok)
    r[f"{name}_empty"] = Recipe(_mod(name, _empty), empty)
    r[f"{name}_int64"] = Recipe(_mod(name, lambda a: np.round(a).astype(np.int64)), OK)
    r[f"{name}_float32"] = Recipe(_mod(name, lambda a: a.astype(np.float32)), OK)
    r[f"{name}_strided"] = Recipe(_mod(name, _strided), SAME)
    if ndim >= 2:
        r[f"{name}_fortran"] = Recipe(_mod(name, _fortran), SAME)
    r[f"{name}_list"] = Recipe(_mod(name, lambda a: a.tolist()), SAME)
    r[f"{name}_none"] = Recipe(_val(name, None), none)
    return r


def _points_recipes(name: str, d: int = 3, *, empty: str = RAISE, **kw: Any) -> dict[str, Recipe]:
    """Bad ``(n, d)`` point arrays."""
    other = (4, 2) if d != 2 else (4, 3)
    wrong = {
        f"{other[0]}x{other[1]}": lambda a: np.ones(other),
        f"nx{d + 1}": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "3d": lambda a: np.ascontiguousarray(a)[None],
    }
    return _array_recipes(name, 2, wrong, empty=empty, **kw)


def _vec3_recipes(name: str, *, positive: bool = False, none: str = RAISE) -> dict[str, Recipe]:
    wrong = {
        "2_elements": lambda a: np.ascontiguousarray(a[:2]),
        "4_elements": lambda a: np.r_[a, 1.0],
        "2d": lambda a: np.ascontiguousarray(a)[None],
    }
    r = _array_recipes(name, 1, wrong, none=none)
    if positive:
        r[f"{name}_zero"] = Recipe(_mod(name, lambda a: _poke(a, 0.0)), RAISE)
        r[f"{name}_negative"] = Recipe(_mod(name, lambda a: -a), RAISE)
    return r


def _direction_recipes(name: str = "direction") -> dict[str, Recipe]:
    wrong = {
        "3x4": lambda a: np.ascontiguousarray(np.c_[a, np.zeros(3)]),
        "2x2": lambda a: np.ascontiguousarray(a[:2, :2]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "singular": lambda a: np.zeros((3, 3)),
    }
    return _array_recipes(name, 2, wrong)


def _matrix_recipes(name: str = "matrix") -> dict[str, Recipe]:
    """Bad ``(3, 4)`` projection matrices."""
    wrong = {
        "3x3": lambda a: np.ascontiguousarray(a[:, :3]),
        "4x3": lambda a: np.ascontiguousarray(a.T),
        "4x4": lambda a: np.ascontiguousarray(np.r_[a, [[0, 0, 0, 1.0]]]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "zeros": lambda a: np.zeros((3, 4)),
        "singular_3x3": lambda a: np.ascontiguousarray(np.c_[a[:, :2], a[:, :1], a[:, 3:]]),
    }
    return _array_recipes(name, 2, wrong)


def _uint_recipes(
    name: str, *, zero: str | None = RAISE, none: str | None = RAISE
) -> dict[str, Recipe]:
    """Bad values of an unsigned Rust integer argument."""
    r = {
        f"{name}_negative": Recipe(_val(name, -1), RAISE, overflow=True),
        f"{name}_2pow64": Recipe(_val(name, 2**64), RAISE, overflow=True),
        f"{name}_float": Recipe(_val(name, 2.5), RAISE),
        f"{name}_str": Recipe(_val(name, "3"), RAISE),
    }
    if zero:
        r[f"{name}_zero"] = Recipe(_val(name, 0), zero)
    if none:
        r[f"{name}_none"] = Recipe(_val(name, None), none)
    return r


def _float_recipes(
    name: str,
    *,
    nan: str | None = RAISE,
    inf: str | None = RAISE,
    zero: str | None = None,
    negative: str | None = None,
    none: str | None = RAISE,
    nan_ok: bool = False,
) -> dict[str, Recipe]:
    r = {f"{name}_str": Recipe(_val(name, "1.0"), RAISE)}
    if nan:
        r[f"{name}_nan"] = Recipe(_val(name, math.nan), nan, allow_nan=nan_ok)
    if inf:
        r[f"{name}_inf"] = Recipe(_val(name, math.inf), inf, allow_nan=nan_ok)
    if zero:
        r[f"{name}_zero"] = Recipe(_val(name, 0.0), zero)
    if negative:
        r[f"{name}_negative"] = Recipe(_val(name, -1.0), negative)
    if none:
        r[f"{name}_none"] = Recipe(_val(name, None), none)
    return r


def _mesh_arg_recipes(name: str, *, open_mesh: str = OK) -> dict[str, Recipe]:
    return {
        f"{name}_none": Recipe(_val(name, None), RAISE),
        f"{name}_ndarray": Recipe(_set(name, lambda: np.zeros((3, 3))), RAISE),
        f"{name}_open_mesh": Recipe(_set(name, _open_mesh), open_mesh),
        f"{name}_single_triangle": Recipe(_set(name, _single_triangle), open_mesh),
    }


def _view_arg_recipes(name: str) -> dict[str, Recipe]:
    """Bad ``ViewCore`` arguments (None, a bare matrix)."""
    return {
        f"{name}_none": Recipe(_val(name, None), RAISE),
        f"{name}_matrix_instead": Recipe(_set(name, _femur_matrix), RAISE),
    }


def _huge_image_recipes(name: str, expect: str) -> dict[str, Recipe]:
    """Views whose image does not fit in memory (2**62 pixels) or whose pixel count overflows
    usize (2**80): rendering into them must raise, not abort or wrap."""
    return {
        f"{name}_huge_image": Recipe(_set(name, partial(_huge_view, 2**31)), expect, isolate=True),
        f"{name}_image_size_overflow": Recipe(
            _set(name, partial(_huge_view, 2**40)), expect, isolate=True
        ),
    }


def _grid_arg_recipes(name: str) -> dict[str, Recipe]:
    return {
        f"{name}_none": Recipe(_val(name, None), RAISE),
        f"{name}_ndarray": Recipe(_set(name, partial(np.eye, 3)), RAISE),
    }


# --------------------------------------------------------------------------------------------
# output checks


def _arr(x: Any, shape: tuple[int, ...], what: str, dtype: Any = None) -> np.ndarray:
    assert isinstance(x, np.ndarray), f"{what}: expected an ndarray, got {type(x).__name__}"
    assert x.shape == tuple(shape), f"{what}: expected shape {tuple(shape)}, got {x.shape}"
    if dtype is not None:
        assert x.dtype == dtype, f"{what}: expected dtype {np.dtype(dtype)}, got {x.dtype}"
    return x


def _shape_of(args: dict[str, Any], name: str) -> tuple[int, ...]:
    return np.shape(args[name])


def _rows(args: dict[str, Any], name: str, d: int) -> int:
    """Rows of the ``(n, d)`` point argument ``name``; fails if the argument was not (n, d)."""
    sh = _shape_of(args, name)
    assert len(sh) == 2 and sh[1] == d, (
        f"the call succeeded although `{name}` has shape {sh}, not (n, {d})"
    )
    return sh[0]


def _finite(x: Any, what: str) -> None:
    assert isinstance(x, (float, int)) and math.isfinite(x), f"{what}: expected finite, got {x!r}"


def _has_nan(x: Any) -> bool:
    if isinstance(x, np.ndarray):
        return x.dtype.kind in "fc" and bool(np.isnan(x).any())
    if isinstance(x, float):
        return math.isnan(x)
    if isinstance(x, dict):
        return any(_has_nan(v) for v in x.values())
    if isinstance(x, (tuple, list)):
        return any(_has_nan(v) for v in x)
    return False


def _summary(x: Any) -> str:
    if isinstance(x, np.ndarray):
        return f"ndarray{x.shape}:{x.dtype}{' with NaN' if _has_nan(x) else ''}"
    if isinstance(x, (tuple, list)):
        inner = ", ".join(_summary(v) for v in x[:8])
        return f"({inner})" if isinstance(x, tuple) else f"[{inner}{', ...' if len(x) > 8 else ''}]"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {_summary(v)}" for k, v in x.items()) + "}"
    if isinstance(x, (float, int, bool, str)) or x is None:
        return repr(x)
    return type(x).__name__


def _assert_same(a: Any, b: Any, path: str = "output") -> None:
    if isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray), f"{path}: {type(a).__name__} instead of ndarray"
        assert a.shape == b.shape, f"{path}: shape {a.shape} instead of {b.shape}"
        if b.dtype.kind in "fc":
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=path)
        else:
            np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(b, (tuple, list)):
        assert isinstance(a, (tuple, list)) and len(a) == len(b), f"{path}: {_summary(a)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{path}[{i}]")
    elif isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), f"{path}: {_summary(a)}"
        for k in b:
            _assert_same(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-9, nan_ok=True), f"{path}: {a} != {b}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def _mesh_fp(m: Any) -> tuple[Any, ...]:
    return (m.n_vertices, m.n_faces, float(m.volume), float(m.area))


def _rbf_fp(r: Any) -> tuple[Any, ...]:
    return (r.dim, r.out_dim, r.coefficients, r.polynomial_coefficients, r.centers)


def _pca_fp(m: Any) -> tuple[Any, ...]:
    return (m.mean, m.basis, m.variance, m.scores, m.total_variance, m.noise_variance)


def _view_fp(v: Any) -> tuple[Any, ...]:
    return (v.matrix, v.source, v.width, v.height)


def _grid_fp(g: Any) -> Any:
    return g.index_to_world(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]))


def _check_pca_model(m: Any, n: int, p: int) -> None:
    k = m.n_modes
    assert m.dim == p, f"dim {m.dim}, expected {p}"
    assert 0 <= k <= min(n, p) if n else k <= p, f"{k} modes from data {n}x{p}"
    _arr(m.mean, (p,), "mean")
    _arr(m.basis, (p, k), "basis")
    _arr(m.variance, (k,), "variance")
    _arr(m.scores, (n, k), "scores")
    assert (m.variance >= 0).all(), m.variance
    _finite(float(m.total_variance), "total_variance")
    _finite(float(m.noise_variance), "noise_variance")


def _check_pca_fit(m: Any, a: dict[str, Any]) -> None:
    n, p = _shape_of(a, "data")
    _check_pca_model(m, n, p)
    if a["n_modes"] is not None:
        assert m.n_modes <= a["n_modes"]


def _check_pca_from_parts(m: Any, a: dict[str, Any]) -> None:
    (p,) = _shape_of(a, "mean")
    (k,) = _shape_of(a, "variance")
    assert _shape_of(a, "basis") == (p, k), "succeeded with a basis of the wrong shape"
    n = 0 if a["scores"] is None else _shape_of(a, "scores")[0]
    if a["scores"] is not None:
        assert _shape_of(a, "scores")[1] == k, "succeeded with scores of the wrong width"
    assert m.n_modes == k
    _check_pca_model(m, n, p)


def _check_pca_project(out: Any, a: dict[str, Any]) -> None:
    m = a["self"]
    _arr(out, (_rows(a, "shapes", m.dim), m.n_modes), "coefficients")


def _check_pca_instance(out: Any, a: dict[str, Any]) -> None:
    m = a["self"]
    rows, k = _shape_of(a, "beta")
    assert k <= m.n_modes, f"succeeded with {k} coefficients for {m.n_modes} modes"
    _arr(out, (rows, m.dim), "shapes")


def _check_pca_sample(out: Any, a: dict[str, Any]) -> None:
    _arr(out, (a["n"], a["self"].dim), "samples")


def _check_pca_truncate(out: Any, a: dict[str, Any]) -> None:
    assert 1 <= a["k"] <= a["self"].n_modes, f"succeeded with k={a['k']}"
    assert out.n_modes == a["k"]
    _check_pca_model(out, a["self"].scores.shape[0], a["self"].dim)


def _check_procrustes(out: Any, a: dict[str, Any]) -> None:
    n, d = _shape_of(a, "source")
    assert _shape_of(a, "target") == (n, d), "succeeded with source/target of different shapes"
    if a["weights"] is not None:
        assert _shape_of(a, "weights") == (n,), "succeeded with weights of the wrong length"
    r, s, t, rms = out
    _arr(r, (d, d), "rotation")
    _arr(t, (d,), "translation")
    _finite(s, "scale")
    _finite(rms, "rms")


def _check_gpa(out: Any, a: dict[str, Any]) -> None:
    n, v, d = _shape_of(a, "shapes")
    aligned, mean, rots, scales, trans, iters, conv = out
    _arr(aligned, (n, v, d), "aligned")
    _arr(mean, (v, d), "mean")
    _arr(rots, (n, d, d), "rotations")
    _arr(scales, (n,), "scales")
    _arr(trans, (n, d), "translations")
    assert isinstance(iters, int) and isinstance(conv, bool)


def _check_surface_distances(out: Any, a: dict[str, Any]) -> None:
    d = _arr(out, (_shape_of(a, "points")[0],), "distances")
    assert np.isfinite(d).all() and (d >= 0).all(), d
    # never less than the exact distance (brute force over every face's closest point)
    if len(d):
        m = sa.Mesh(np.asarray(a["vertices"], dtype=float), np.asarray(a["faces"]))
        exact = m.closest_points(np.asarray(a["points"], dtype=float)).distance
        assert (d >= exact - 1e-12).all(), (d, exact)


def _check_fps(out: Any, a: dict[str, Any]) -> None:
    n = _shape_of(a, "points")[0]
    _arr(out, (a["k"],), "indices", np.uint64)
    assert (out < n).all(), f"index out of range: {out}"
    assert len(np.unique(out)) == len(out), f"repeated indices: {out}"


def _check_rbf(r: Any, a: dict[str, Any]) -> None:
    n, d = _shape_of(a, "source")
    nt, k = _shape_of(a, "target")
    assert nt == n, f"succeeded with {n} source and {nt} target rows"
    assert (r.dim, r.out_dim) == (d, k), (r.dim, r.out_dim)
    m = r.centers.shape[0]
    _arr(r.centers, (m, d), "centers")
    _arr(r.coefficients, (m, k), "coefficients")
    assert 1 <= m <= n


def _check_evaluate(out: Any, a: dict[str, Any]) -> None:
    rbf = a["self"]
    m = _rows(a, "points", rbf.dim)
    _arr(out, (m, rbf.out_dim), "values")


def _check_mesh_new(m: Any, a: dict[str, Any]) -> None:
    nv = _rows(a, "vertices", 3)
    nf = _rows(a, "faces", 3)
    assert (m.n_vertices, m.n_faces) == (nv, nf)
    _finite(float(m.area), "area")


def _check_with_vertices(m: Any, a: dict[str, Any]) -> None:
    nv = _rows(a, "vertices", 3)
    assert (m.n_vertices, m.n_faces) == (nv, a["self"].n_faces)
    _finite(float(m.area), "area")


def _check_closest(out: Any, a: dict[str, Any]) -> None:
    m = _rows(a, "points", 3)
    p, dist, face, bary = out
    _arr(p, (m, 3), "points")
    _arr(dist, (m,), "distances")
    _arr(face, (m,), "faces")
    _arr(bary, (m, 3), "barycentric")
    assert ((face >= 0) & (face < a["self"].n_faces)).all(), f"face index out of range: {face}"


def _check_per_row(name: str, d: int, width: int | None, dtype: Any = None) -> Any:
    """Output ``(m,)`` (``width=None``) or ``(m, width)`` for the ``(m, d)`` argument ``name``."""

    def check(out: Any, a: dict[str, Any]) -> None:
        m = _rows(a, name, d)
        _arr(out, (m,) if width is None else (m, width), "output", dtype)

    return check


def _check_ray_cast(out: Any, a: dict[str, Any]) -> None:
    m = _rows(a, "origins", 3)
    assert _rows(a, "directions", 3) == m, "succeeded with different numbers of origins/directions"
    t, f = out
    _arr(t, (m,), "distances")
    _arr(f, (m,), "faces")
    assert ((f >= -1) & (f < a["self"].n_faces)).all(), f


def _check_ray_cast_all(out: Any, a: dict[str, Any]) -> None:
    m = _rows(a, "origins", 3)
    assert _rows(a, "directions", 3) == m, "succeeded with different numbers of origins/directions"
    off, dist, faces = out
    _arr(off, (m + 1,), "offsets")
    assert off[0] == 0 and (np.diff(off) >= 0).all(), off
    _arr(dist, (off[-1],), "distances")
    _arr(faces, (off[-1],), "faces")


def _check_noarg(method: str) -> Callable[[Any, dict[str, Any]], None]:
    def check(out: Any, a: dict[str, Any]) -> None:
        m = a["self"]
        nv, nf = m.n_vertices, m.n_faces
        if method == "vertex_normals":
            _arr(out, (nv, 3), "normals")
        elif method == "face_normals":
            _arr(out, (nf, 3), "normals")
            np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-9)
        elif method == "edges":
            assert out.ndim == 2 and out.shape[1] == 2 and (out < nv).all()
        elif method == "adjacency":
            _arr(out[0], (nv + 1,), "indptr")
            _arr(out[1], (out[0][-1],), "indices")
        elif method == "boundary_loops":
            assert isinstance(out, list)
            for loop in out:
                assert loop.ndim == 1 and (loop < nv).all()
        elif method == "loop_subdivide":
            v, f = out
            assert v.ndim == 2 and v.shape[1] == 3 and v.shape[0] > nv
            _arr(f, (4 * nf, 3), "faces")
            assert (f < v.shape[0]).all()

    return check


def _check_grid_new(g: Any, a: dict[str, Any]) -> None:
    assert len(a["shape"]) == 3 and all(int(s) >= 1 for s in a["shape"]), a["shape"]
    _arr(_grid_fp(g), (2, 3), "index_to_world")


def _check_sample(out: Any, a: dict[str, Any]) -> None:
    shape = GRID_SHAPES.get(id(a["self"]))
    if shape is not None:
        assert np.shape(a["data"]) == shape, (
            f"succeeded with data {np.shape(a['data'])} on a {shape} grid"
        )
    _arr(out, (_rows(a, "points", 3),), "values")


def _check_voxelize(out: Any, a: dict[str, Any]) -> None:
    shape = GRID_SHAPES.get(id(a["self"]))
    assert isinstance(out, np.ndarray) and out.ndim == 3 and out.dtype == np.bool_, _summary(out)
    if shape is not None:
        _arr(out, shape, "occupancy")


def _check_icp(out: Any, a: dict[str, Any]) -> None:
    _rows(a, "source", 3)
    r, s, t, rms, iters, conv, fit = out
    _arr(r, (3, 3), "rotation")
    _arr(t, (3,), "translation")
    _finite(s, "scale")
    _finite(rms, "rms")
    assert isinstance(iters, int) and (a["max_iterations"] is None or iters <= a["max_iterations"])
    assert isinstance(conv, bool)
    _finite(fit, "fitness")


def _check_nonrigid(out: Any, a: dict[str, Any]) -> None:
    v, iters, stopped, converged, mean_distance, matched = out
    _arr(v, (a["template"].n_vertices, 3), "vertices")
    assert np.isfinite(v).all(), "non-finite vertices"
    assert isinstance(iters, int) and isinstance(stopped, bool) and isinstance(converged, bool)
    assert isinstance(mean_distance, float) and isinstance(matched, float)


def _check_schedule(out: Any, a: dict[str, Any]) -> None:
    assert isinstance(out, list) and out, out
    for step in out:
        s, w, n = step
        assert s >= 0 and w >= 0 and isinstance(n, int) and n >= 1, step


def _check_kernels(out: Any, a: dict[str, Any]) -> None:
    assert isinstance(out, list) and out, out
    for k in out:
        name, flag, degree = k
        assert isinstance(name, str) and isinstance(flag, bool) and isinstance(degree, int), k


def _check_view_new(v: Any, a: dict[str, Any]) -> None:
    _arr(v.matrix, (3, 4), "matrix")
    _arr(v.source, (3,), "source")
    assert (v.width, v.height) == (a["width"], a["height"])


def _check_decompose(out: Any, a: dict[str, Any]) -> None:
    k, r, t = out
    _arr(k, (3, 3), "K")
    _arr(r, (3, 3), "R")
    _arr(t, (3,), "t")


def _check_project(out: Any, a: dict[str, Any]) -> None:
    m = _rows(a, "points", 3)
    uv, w = out
    _arr(uv, (m, 2), "pixels")
    _arr(w, (m,), "depths")


def _check_ray_directions(out: Any, a: dict[str, Any]) -> None:
    m = _rows(a, "pixels", 2)
    _arr(out, (m, 3), "directions")
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-9)


def _check_silhouette(out: Any, a: dict[str, Any]) -> None:
    assert isinstance(out, dict)
    nv = a["mesh"].n_vertices
    k = len(out["vertices"])
    n = len(out["closed"])
    _arr(out["points"], (k, 2), "points")
    _arr(out["points3d"], (k, 3), "points3d")
    _arr(out["mesh_edges"], (k, 2), "mesh_edges")
    assert len(out["offsets"]) == n + 1 and out["offsets"][-1] == k
    assert len(out["segment_offsets"]) == n + 1
    assert out["segment_offsets"][-1] == len(out["gap"]) == len(out["on_boundary"])
    assert ((out["vertices"] >= 0) & (out["vertices"] < nv)).all()


def _check_mask(out: Any, a: dict[str, Any]) -> None:
    _arr(out, (a["view"].height, a["view"].width), "mask", np.bool_)


def _check_mesh_drr(out: Any, a: dict[str, Any]) -> None:
    x = _arr(out, (a["view"].height, a["view"].width), "image", np.float32)
    assert np.isfinite(x).all() and (x >= 0).all(), "a path length that is NaN or negative"
    assert (x > 0).any(), "the valid call's image is empty"


def _check_drr(out: Any, a: dict[str, Any]) -> None:
    shape = GRID_SHAPES.get(id(a["grid"]))
    if shape is not None:
        assert np.shape(a["data"]) == shape, (
            f"succeeded with data {np.shape(a['data'])} on a {shape} grid"
        )
        if a["include"] is not None:
            assert np.shape(a["include"]) == shape, (
                "succeeded with an include mask of another shape"
            )
    _arr(out, (a["view"].height, a["view"].width), "image", np.float32)


def _check_similarity(lo: float, hi: float) -> Callable[[Any, dict[str, Any]], None]:
    def check(out: Any, a: dict[str, Any]) -> None:
        sa_, sb = _shape_of(a, "a"), _shape_of(a, "b")
        assert sa_ == sb, f"succeeded with images of shapes {sa_} and {sb}"
        if a.get("mask") is not None:
            assert _shape_of(a, "mask") == sa_, "succeeded with a mask of the wrong length"
        assert isinstance(out, float), type(out)
        if not math.isnan(out):
            assert lo - 1e-9 <= out <= hi + 1e-9, out

    return check


# --------------------------------------------------------------------------------------------
# base arguments (valid), by parameter name in signature order ("self" first for methods)


def _base_procrustes() -> dict[str, Any]:
    src = _rng().normal(size=(5, 3))
    tgt = 1.3 * src @ _rot_z(25.0).T + [1.0, -2.0, 0.5]
    return {"source": src, "target": tgt, "weights": None, "scaling": True, "reflection": False}


def _base_gpa() -> dict[str, Any]:
    rng = _rng()
    mean = rng.normal(size=(6, 3))
    shapes = np.stack(
        [
            (1 + 0.1 * i) * (mean + 0.05 * rng.normal(size=(6, 3))) @ _rot_z(20.0 * i).T + i
            for i in range(4)
        ]
    )
    return {"shapes": shapes, "scaling": True, "tol": 1e-10, "max_iter": 100}


def _base_fps() -> dict[str, Any]:
    return {"points": _rng().normal(size=(20, 3)), "k": 5}


def _stream_block() -> np.ndarray:
    return np.ascontiguousarray(_rng().normal(size=(6, 30)) + 50.0)


def _full_accumulator() -> Any:
    acc = _core.GramAccumulator(6, 30)
    acc.add_columns(_stream_block())
    return acc


def _half_accumulator() -> Any:
    acc = _core.GramAccumulator(6, 30)
    acc.add_columns(np.ascontiguousarray(_stream_block()[:, :12]))
    return acc


def _streamed_modes_filled() -> dict[str, Any]:
    modes = _full_accumulator().finish()
    modes.add_columns(_stream_block())
    return {"self": modes}


def _base_from_gram() -> dict[str, Any]:
    x = _stream_block()
    c = x - x.mean(axis=0)
    return {
        "gram": np.ascontiguousarray(c @ c.T),
        "mean": x.mean(axis=0),
        "total_ss": float((c**2).sum()),
        "max_abs": float(np.abs(x).max()),
    }


def _check_columns_done(acc: Any, expected: int) -> None:
    assert acc.columns_done == expected, f"{acc.columns_done} columns, expected {expected}"


def _check_block_added(out: Any, a: dict[str, Any]) -> None:
    assert out is None
    sh = np.shape(a["block"])
    assert sh == (6, 30), f"succeeded with a block of shape {sh}"


def _check_streamed_modes(modes: Any, n_modes: Any) -> None:
    assert 1 <= modes.n_modes <= 5, f"{modes.n_modes} modes of 6 shapes"
    if n_modes is not None:
        assert modes.n_modes <= n_modes


def _base_render_depth() -> dict[str, Any]:
    v, _ = _femur()
    c = v.mean(axis=0)
    return {
        "mesh": _mesh(),
        "fx": 40.0,
        "fy": 40.0,
        "cx": 15.5,
        "cy": 11.5,
        "width": 32,
        "height": 24,
        "rotation": np.eye(3),
        "centre": np.array([c[0], c[1], c[2] - 4.0 * np.ptp(v, axis=0).max()]),
    }


def _check_render_depth(out: Any, a: dict[str, Any]) -> None:
    depth, face = out
    shape = (a["height"], a["width"])
    assert depth.shape == shape and face.shape == shape, f"{depth.shape}, {face.shape}"
    assert depth.dtype == np.float32 and face.dtype == np.uint32
    hit = face != np.iinfo(np.uint32).max
    assert np.isfinite(depth[hit]).all() and np.isnan(depth[~hit]).all()


def _base_depth_mesh() -> dict[str, Any]:
    a = _base_render_depth()
    depth, _ = _core.render_depth(**a)
    a.pop("mesh")
    return {"depth": depth, **a, "max_jump": 0.02}


def _check_depth_mesh(out: Any, a: dict[str, Any]) -> None:
    v, f, px = out
    assert v.shape[1] == 3 and f.shape[1] == 3 and px.shape == (len(v),)
    assert f.dtype == np.uint32 and px.dtype == np.uint32
    assert len(f) > 0 and f.max() < len(v) and np.isfinite(v).all()
    assert (np.diff(px.astype(np.int64)) > 0).all() and px.max() < a["width"] * a["height"]


def _base_skinning() -> dict[str, Any]:
    v, _ = _femur()
    lo, hi = v.min(axis=0), v.max(axis=0)
    mid = (lo + hi) / 2
    axis = np.argmax(hi - lo)
    ends = np.tile(mid, (3, 1))
    ends[0, axis], ends[1, axis], ends[2, axis] = lo[axis], mid[axis], hi[axis]
    return {
        "mesh": _mesh(),
        "heads": np.ascontiguousarray(ends[:2]),
        "tails": np.ascontiguousarray(ends[1:]),
        "head_radii": np.array([1.0, 1.0]),
        "tail_radii": np.array([1.0, 1.0]),
        "open_ends": np.array([False, True]),
        "smoothing": 3,
    }


def _check_skinning(out: Any, a: dict[str, Any]) -> None:
    assert out.shape == (a["mesh"].n_vertices, len(a["heads"]))
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-9)


def _base_blend() -> dict[str, Any]:
    v, _ = _femur()
    t = np.zeros((2, 3, 4))
    t[:, :, :3] = np.eye(3)
    t[1, :, 3] = [1.0, 2.0, 3.0]
    return {"vertices": v, "weights": np.full((len(v), 2), 0.5), "transforms": t}


def _check_blend(out: Any, a: dict[str, Any]) -> None:
    assert out.shape == a["vertices"].shape and np.isfinite(out).all()


def _base_pca_fit() -> dict[str, Any]:
    return {"data": _pca_data(), "n_modes": None, "variance_kept": None, "method": "auto"}


def _base_pca_from_parts() -> dict[str, Any]:
    m = _pca()
    return {
        "mean": m.mean.copy(),
        "basis": np.ascontiguousarray(m.basis),
        "variance": m.variance.copy(),
        "total_variance": float(m.total_variance),
        "noise_variance": float(m.noise_variance),
        "scores": np.ascontiguousarray(m.scores),
    }


def _base_mesh_new() -> dict[str, Any]:
    v, f = _femur()
    return {"vertices": v.copy(), "faces": f.copy()}


def _query_points() -> np.ndarray:
    v = _femur()[0]
    return np.ascontiguousarray(np.r_[v[:4] * 1.05, v.mean(axis=0, keepdims=True), v[10:11]])


def _base_points_method() -> dict[str, Any]:
    return {"self": _mesh(), "points": _query_points()}


def _base_rays() -> dict[str, Any]:
    v = _femur()[0]
    c = v.mean(axis=0)
    o = c + np.array([[200.0, 0, 0], [0, 200.0, 0], [0, 0, 300.0], [150.0, 150.0, 0]])
    d = c - o
    return {
        "self": _mesh(),
        "origins": o,
        "directions": d / np.linalg.norm(d, axis=1, keepdims=True),
        "max_distance": math.inf,
    }


def _base_grid_new() -> dict[str, Any]:
    return {
        "shape": list(VOL_SHAPE),
        "spacing": VOL_SPACING.copy(),
        "origin": VOL_ORIGIN.copy(),
        "direction": VOL_DIRECTION.copy(),
    }


def _base_sample() -> dict[str, Any]:
    return {
        "self": _vol_grid(),
        "data": _vol_data(),
        "points": _vol_points(),
        "order": 1,
        "fill": 0.0,
    }


def _base_icp() -> dict[str, Any]:
    v = _femur()[0]
    src = np.ascontiguousarray((v[::6] - v.mean(0)) @ _rot_z(4.0).T + v.mean(0) + [1.0, 0.5, -0.5])
    return {
        "source": src,
        "target_mesh": _mesh(),
        "target_points": None,
        "target_normals": None,
        "init_rotation": _rot_z(-2.0),
        "init_scale": 1.0,
        "init_translation": np.array([0.2, 0.1, 0.0]),
        "scaling": False,
        "point_to_plane": False,
        "max_iterations": 10,
        "trim": None,
        "max_distance": math.inf,
        "tolerance": 1e-6,
    }


def _base_nonrigid() -> dict[str, Any]:
    lv = np.array([0, 1, 2], dtype=np.uint32)
    return {
        "template": _sphere(1.0),
        "target": _sphere(1.2),
        "target_normals": None,
        "template_landmarks": lv,
        "target_landmarks": np.ascontiguousarray(_sphere_vertices(1.2)[lv]),
        "stiffness": [(10.0, 1.0, 3), (2.0, 1.0, 3)],
        "gamma": 1.0,
        "distance_threshold": math.inf,
        "normal_threshold": 60.0,
        "exclude_boundary": True,
        "symmetric": True,
        "symmetric_cell": 0.0,
        "affine_iterations": 3,
        "tolerance": 1e-2,
        "callback": None,
    }


def _base_view_new() -> dict[str, Any]:
    return {"matrix": _femur_matrix(), "width": W, "height": H, "mirrored": None, "front": None}


def _base_from_intrinsics() -> dict[str, Any]:
    k, r, t = _femur_view().decompose()
    return {"K": k, "R": r, "t": t, "width": W, "height": H}


def _base_drr() -> dict[str, Any]:
    return {
        "data": _vol_data(),
        "grid": _vol_grid(),
        "view": _vol_view(),
        "include": None,
        "method": "siddon",
        "step": 0.5,
        "mu_water": 0.02,
    }


def _images(shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    rng = _rng()
    a = rng.normal(size=shape)
    return a, 0.7 * a + 0.3 * rng.normal(size=shape)


def _base_ncc() -> dict[str, Any]:
    a, b = _images((30,))
    return {"a": a, "b": b, "mask": None}


def _base_gc() -> dict[str, Any]:
    a, b = _images((8, 9))
    return {"a": a, "b": b}


def _base_mi() -> dict[str, Any]:
    a, b = _images((30,))
    return {"a": a, "b": b, "bins": 8, "mask": None}


CUBE_TETS = np.array(
    [[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]],
    dtype=np.uint32,
)


def _base_raster() -> dict[str, Any]:
    """A cube of 6 tetrahedra filling the middle of the guard's volume grid."""
    c = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64)
    c = c[[0, 1, 3, 2, 4, 5, 7, 6]]  # corners in the order of CUBE_TETS
    idx = 0.5 + c * (np.array(VOL_SHAPE) - 2.0)
    nodes = VOL_ORIGIN + (idx * VOL_SPACING) @ VOL_DIRECTION.T
    return {"grid": _vol_grid(), "nodes": nodes, "tets": CUBE_TETS.copy(), "skip_degenerate": False}


def _check_raster(out: Any, a: dict[str, Any]) -> None:
    vox, tet, bary = out
    assert tet.shape == vox.shape and bary.shape == (len(vox), 4)
    assert (vox < np.prod(VOL_SHAPE)).all() and (tet < len(a["tets"])).all()
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-9)


def _check_basis(out: Any, a: dict[str, Any]) -> None:
    d = a["degree"]
    assert out.shape == (len(a["barycentric"]), (d + 1) * (d + 2) * (d + 3) // 6)
    np.testing.assert_allclose(out.sum(axis=1), 1.0, atol=1e-9)


SQUARE = np.array([[1.0, 1.0], [9.0, 1.0], [9.0, 7.0], [1.0, 7.0]])
SQUARE_T = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32)


@cache
def _piecewise_affine() -> Any:
    return _core.PiecewiseAffineCore(SQUARE, SQUARE_T, 12, 10)


def _base_pwa_new() -> dict[str, Any]:
    return {"points": SQUARE.copy(), "triangles": SQUARE_T.copy(), "width": 12, "height": 10}


def _check_pwa_new(out: Any, a: dict[str, Any]) -> None:
    assert out.n_points == len(a["points"]) and out.size > 0
    assert out.pixels.max() < a["width"] * a["height"]


def _base_pwa_warp() -> dict[str, Any]:
    img = np.add.outer(np.arange(20.0), 2.0 * np.arange(24.0))
    return {"self": _piecewise_affine(), "image": img, "points": SQUARE * 1.5 + 2.0}


def _check_pwa_warp(out: Any, a: dict[str, Any]) -> None:
    assert out.shape == (a["self"].size,) and np.isfinite(out).all()


# --------------------------------------------------------------------------------------------
# recipes per callable


def _extra_arg() -> dict[str, Recipe]:
    return {"extra_arg": Recipe(_extra, RAISE)}


def _recipes_procrustes() -> dict[str, Recipe]:
    r = _points_recipes("source")
    r.update(_points_recipes("target"))
    r["target_fewer_rows"] = Recipe(_mod("target", lambda a: np.ascontiguousarray(a[:4])), RAISE)
    # weights: the base passes None; these start from uniform weights (the same fit)
    ones = partial(np.ones, 5)
    for tag, make, expect in [
        ("wrong_length", partial(np.ones, 4), RAISE),
        ("2d", partial(np.ones, (5, 1)), RAISE),
        ("negative", lambda: np.array([1.0, -1.0, 1.0, 1.0, 1.0]), RAISE),
        ("all_zero", partial(np.zeros, 5), RAISE),
        ("nan", lambda: _poke(ones(), np.nan), RAISE),
        ("inf", lambda: _poke(ones(), np.inf), RAISE),
        ("empty", partial(np.zeros, 0), RAISE),
        ("int64", lambda: np.ones(5, dtype=np.int64), SAME),
        ("float32", lambda: np.ones(5, dtype=np.float32), SAME),
        ("strided", lambda: _strided(ones()), SAME),
        ("list", lambda: [1.0] * 5, SAME),
        ("uniform", ones, SAME),
    ]:
        r[f"weights_{tag}"] = Recipe(_set("weights", make), expect)
    r["single_point"] = Recipe(
        _many(source=lambda a: a["source"][:1].copy(), target=lambda a: a["target"][:1].copy()),
        OK,
    )
    r["coincident_source"] = Recipe(_mod("source", lambda a: np.ones_like(a)), OK)
    r["scaling_none"] = Recipe(_val("scaling", None), RAISE)
    return r


def _recipes_gpa() -> dict[str, Recipe]:
    r = _array_recipes(
        "shapes",
        3,
        {
            "2d": lambda a: np.ascontiguousarray(a[0]),
            "4d": lambda a: np.ascontiguousarray(a)[None],
            "one_shape": lambda a: np.ascontiguousarray(a[:1]),
            "one_point": lambda a: np.ascontiguousarray(a[:, :1]),
            "zero_dim": lambda a: np.zeros(a.shape[:2] + (0,)),
        },
    )
    r["shapes_identical_points"] = Recipe(_mod("shapes", np.ones_like), OK)
    r.update(_float_recipes("tol", zero=RAISE, negative=RAISE))
    r.update(_uint_recipes("max_iter"))
    return r


def _recipes_fps() -> dict[str, Recipe]:
    r = _points_recipes("points")
    # farthest-point sampling works in any dimension: other column counts are valid points
    r["points_nx4"] = Recipe(r["points_nx4"].mutate, OK)
    r["points_4x2"] = Recipe(r["points_4x2"].mutate, OK)
    r["points_zero_cols"] = Recipe(_val("points", np.zeros((20, 0))), RAISE)
    r.update(_uint_recipes("k", zero=OK))
    r["k_more_than_points"] = Recipe(_val("k", 21), RAISE)
    r["k_huge"] = Recipe(_val("k", 2**62), RAISE, isolate=True)
    return r


def _recipes_pca_fit() -> dict[str, Recipe]:
    r = _array_recipes(
        "data",
        2,
        {
            "1d": lambda a: np.ascontiguousarray(a).ravel(),
            "3d": lambda a: np.ascontiguousarray(a)[None],
            "one_row": lambda a: np.ascontiguousarray(a[:1]),
            "zero_cols": lambda a: np.zeros((a.shape[0], 0)),
        },
    )
    r["data_constant"] = Recipe(_mod("data", np.zeros_like), OK)
    r.update(_uint_recipes("n_modes", none=None))
    r["n_modes_huge"] = Recipe(_val("n_modes", 10**9), OK)
    r.update(_float_recipes("variance_kept", zero=RAISE, negative=RAISE, none=None))
    r["variance_kept_1.5"] = Recipe(_val("variance_kept", 1.5), RAISE)
    r["method_bogus"] = Recipe(_val("method", "bogus"), RAISE)
    r["method_none"] = Recipe(_val("method", None), RAISE)
    return r


def _recipes_pca_from_parts() -> dict[str, Recipe]:
    r = _array_recipes(
        "mean",
        1,
        {
            "short": lambda a: np.ascontiguousarray(a[:-1]),
            "2d": lambda a: np.ascontiguousarray(a).reshape(3, 3),
        },
    )
    r.update(
        _array_recipes(
            "basis",
            2,
            {
                "fewer_rows": lambda a: np.ascontiguousarray(a[:-1]),
                "extra_column": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
                "1d": lambda a: np.ascontiguousarray(a).ravel(),
                "not_orthonormal": lambda a: 2.0 * a,
                "zeros": np.zeros_like,
            },
        )
    )
    r.update(
        _array_recipes(
            "variance",
            1,
            {
                "short": lambda a: np.ascontiguousarray(a[:-1]),
                "zero": lambda a: _poke(a, 0.0),
                "negative": lambda a: -a,
                "2d": lambda a: np.ascontiguousarray(a)[None],
            },
        )
    )
    r.update(_float_recipes("total_variance", negative=RAISE, none=OK))
    r.update(_float_recipes("noise_variance", negative=RAISE))
    r.update(
        _array_recipes(
            "scores",
            2,
            {
                "extra_column": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
                "1d": lambda a: np.ascontiguousarray(a).ravel(),
            },
            empty=OK,
            none=OK,
        )
    )
    return r


def _recipes_pca_project() -> dict[str, Recipe]:
    r = _array_recipes(
        "shapes",
        2,
        {
            "fewer_cols": lambda a: np.ascontiguousarray(a[:, :-1]),
            "more_cols": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
            "1d": lambda a: np.ascontiguousarray(a).ravel(),
            "3d": lambda a: np.ascontiguousarray(a)[None],
        },
        empty=OK,
    )
    r.update(_extra_arg())
    return r


def _recipes_pca_instance() -> dict[str, Recipe]:
    r = _array_recipes(
        "beta",
        2,
        {
            "too_many_modes": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
            "1d": lambda a: np.ascontiguousarray(a).ravel(),
            "3d": lambda a: np.ascontiguousarray(a)[None],
        },
        empty=OK,
    )
    r["beta_fewer_modes"] = Recipe(_mod("beta", lambda a: np.ascontiguousarray(a[:, :-1])), OK)
    r["beta_zero_modes"] = Recipe(_mod("beta", lambda a: np.zeros((a.shape[0], 0))), OK)
    r["beta_huge"] = Recipe(_mod("beta", lambda a: np.full_like(a, 1e300)), OK)
    return r


def _recipes_pca_sample() -> dict[str, Recipe]:
    r = _uint_recipes("n")
    r["n_huge"] = Recipe(_val("n", 2**62), RAISE, isolate=True)
    r.update(_uint_recipes("seed", zero=OK))
    r["seed_max"] = Recipe(_val("seed", 2**64 - 1), OK)
    return r


def _base_pca_posterior() -> dict[str, Any]:
    # 3 points of 3 coordinates (PCA_P = 9): observe points 0 and 2
    mean = _pca().mean.reshape(3, 3)
    return {
        "self": _pca(),
        "indices": np.array([0, 2], dtype=np.uint64),
        "points": np.ascontiguousarray(mean[[0, 2]] + 0.1),
        "dim": 3,
        "noise_variance": 0.5,
    }


def _check_pca_posterior(m: Any, a: dict[str, Any]) -> None:
    _check_pca_model(m, 0, PCA_P)


def _recipes_pca_posterior() -> dict[str, Recipe]:
    r: dict[str, Recipe] = {
        "indices_repeated": Recipe(_val("indices", np.array([0, 0], dtype=np.uint64)), RAISE),
        "indices_out_of_range": Recipe(_val("indices", np.array([0, 3], dtype=np.uint64)), RAISE),
        "indices_huge": Recipe(_val("indices", np.array([0, 2**63], dtype=np.uint64)), RAISE),
        "indices_int64": Recipe(_val("indices", np.array([0, 2], dtype=np.int64)), RAISE),
        "indices_none": Recipe(_val("indices", None), RAISE),
        "indices_more_than_points": Recipe(
            _val("indices", np.array([0, 1, 2], dtype=np.uint64)), RAISE
        ),
    }
    r.update(_points_recipes("points"))
    r.update(_uint_recipes("dim"))
    r["dim_not_dividing"] = Recipe(_val("dim", 2), RAISE)
    r.update(_float_recipes("noise_variance", zero=RAISE, negative=RAISE))
    return r


def _check_point_std(out: Any, a: dict[str, Any]) -> None:
    _arr(out, (PCA_P // a["dim"],), "std")
    assert (out >= 0).all()


def _recipes_point_std() -> dict[str, Recipe]:
    r = _uint_recipes("dim")
    r["dim_not_dividing"] = Recipe(_val("dim", 2), RAISE)
    r["dim_one"] = Recipe(_val("dim", 1), OK)
    return r


def _check_point_covariance(out: Any, a: dict[str, Any]) -> None:
    d = a["dim"]
    _arr(out, (d, d), "covariance")
    np.testing.assert_allclose(out, out.T)


def _recipes_point_covariance() -> dict[str, Recipe]:
    r = _uint_recipes("index", zero=OK)
    r["index_out_of_range"] = Recipe(_val("index", 3), RAISE)
    r.update(_uint_recipes("dim"))
    r["dim_not_dividing"] = Recipe(_val("dim", 2), RAISE)
    return r


def _recipes_pca_truncate() -> dict[str, Recipe]:
    r = _uint_recipes("k")
    r["k_more_than_modes"] = Recipe(_set("k", lambda: _pca().n_modes + 1), RAISE)
    r["k_all_modes"] = Recipe(_set("k", lambda: _pca().n_modes), OK)
    return r


def _recipes_rbf() -> dict[str, Recipe]:
    r = _points_recipes("source")
    # the target may have any number of columns (outputs): only its rows must match
    target_wrong = {
        "fewer_rows_4x2": lambda a: np.ones((4, 2)),
        "1d": lambda a: np.ascontiguousarray(a[:, 0]),
        "3d": lambda a: np.ascontiguousarray(a)[None],
        "zero_cols": lambda a: np.zeros((a.shape[0], 0)),
    }
    r.update(_array_recipes("target", 2, target_wrong))
    r["target_3_outputs"] = Recipe(
        _mod("target", lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]])), OK
    )
    r["target_fewer_rows"] = Recipe(_mod("target", lambda a: np.ascontiguousarray(a[:11])), RAISE)
    r["kernel_bogus"] = Recipe(_val("kernel", "bogus"), RAISE)
    r["kernel_none"] = Recipe(_val("kernel", None), RAISE)
    r.update(_float_recipes("epsilon", zero=RAISE, negative=RAISE, none=None))
    r["gaussian_without_epsilon"] = Recipe(_val("kernel", "gaussian"), RAISE)
    r["smoothing_wrong_length"] = Recipe(_val("smoothing", np.ones(5)), RAISE)
    r["smoothing_2d"] = Recipe(_val("smoothing", np.zeros((12, 1))), RAISE)
    r["smoothing_negative"] = Recipe(_val("smoothing", np.array([-1.0])), RAISE)
    r["smoothing_nan"] = Recipe(_val("smoothing", np.array([np.nan])), RAISE)
    r["smoothing_inf"] = Recipe(_val("smoothing", np.array([np.inf])), RAISE)
    r["smoothing_int64"] = Recipe(_val("smoothing", np.zeros(12, dtype=np.int64)), OK)
    r["smoothing_none"] = Recipe(_val("smoothing", None), RAISE)
    r["smoothing_per_point"] = Recipe(_val("smoothing", np.full(12, 0.1)), OK)
    r["degree_minus2"] = Recipe(_val("degree", -2), RAISE)
    r["degree_50"] = Recipe(_val("degree", 50), RAISE)
    r["degree_2pow40"] = Recipe(_val("degree", 2**40), RAISE, overflow=True)
    r["degree_none"] = Recipe(_val("degree", None), RAISE)
    u64 = partial(np.array, dtype=np.uint64)
    r["center_indices_out_of_range"] = Recipe(_val("center_indices", u64([0, 99])), RAISE)
    r["center_indices_2pow63"] = Recipe(_val("center_indices", u64([0, 2**63])), RAISE)
    r["center_indices_repeats"] = Recipe(_val("center_indices", u64([0, 0, 1])), RAISE)
    r["center_indices_empty"] = Recipe(_val("center_indices", u64([])), RAISE)
    r["center_indices_int64"] = Recipe(_val("center_indices", np.array([0, 3, 5])), OK)
    r["center_indices_2d"] = Recipe(_val("center_indices", u64([[0, 3, 5]])), RAISE)
    r["center_indices_strided"] = Recipe(_val("center_indices", _strided(u64([0, 3, 5]))), OK)
    r.update(_uint_recipes("n_centers", none=None))
    r["n_centers_more_than_points"] = Recipe(_val("n_centers", 13), RAISE)
    r["n_centers_huge"] = Recipe(_val("n_centers", 2**62), RAISE, isolate=True)
    r.update(_uint_recipes("chunk_rows", zero=None))
    return r


def _recipes_mesh_new() -> dict[str, Recipe]:
    r = _points_recipes("vertices")
    faces = {
        "Fx2": lambda a: np.ascontiguousarray(a[:, :2]),
        "Fx4": lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "out_of_range": lambda a: np.r_[a, [[0, 1, len(_femur()[0])]]].astype(np.uint32),
        "u32_max": lambda a: np.r_[a, [[0, 1, 2**32 - 1]]].astype(np.uint32),
        "repeated_vertex": lambda a: np.r_[a, [[0, 0, 1]]].astype(np.uint32),
        "empty": lambda a: np.zeros((0, 3), dtype=np.uint32),
    }
    r.update({f"faces_{k}": Recipe(_mod("faces", fn), RAISE) for k, fn in faces.items()})
    r["zero_area_face"] = Recipe(
        _many(
            vertices=lambda a: np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]),
            faces=lambda a: np.array([[0, 1, 2]], dtype=np.uint32),
        ),
        RAISE,
    )
    r["faces_int64"] = Recipe(_mod("faces", lambda a: a.astype(np.int64)), SAME)
    r["faces_int32"] = Recipe(_mod("faces", lambda a: a.astype(np.int32)), SAME)
    r["faces_float64"] = Recipe(_mod("faces", lambda a: a.astype(np.float64)), SAME)
    r["faces_strided"] = Recipe(_mod("faces", _strided), SAME)
    r["faces_fortran"] = Recipe(_mod("faces", _fortran), SAME)
    r["faces_none"] = Recipe(_val("faces", None), RAISE)
    return r


def _self_recipes() -> dict[str, Recipe]:
    return {
        "self_open_mesh": Recipe(_set("self", _open_mesh), OK),
        "self_single_triangle": Recipe(_set("self", _single_triangle), OK),
        "self_unreferenced_vertex": Recipe(_set("self", _unreferenced_vertex_mesh), OK),
    }


def _recipes_points_method(method: str) -> dict[str, Recipe]:
    r = _points_recipes("points", empty=OK)
    r.update(_self_recipes())
    if method == "contains_exact":
        r["self_open_mesh"] = Recipe(_set("self", _open_mesh), RAISE)
        r["self_single_triangle"] = Recipe(_set("self", _single_triangle), RAISE)
    r.update(_extra_arg())
    return r


def _recipes_rays() -> dict[str, Recipe]:
    r = {}
    for name in ("origins", "directions"):
        rr = _points_recipes(name)
        rr.pop(f"{name}_empty")
        r.update(rr)
        r[f"{name}_fewer_rows"] = Recipe(_mod(name, lambda a: np.ascontiguousarray(a[:3])), RAISE)
    r["directions_zero_vector"] = Recipe(
        _mod("directions", lambda a: np.r_[np.zeros((1, 3)), a[1:]]), RAISE
    )
    r["both_empty"] = Recipe(
        _many(origins=lambda a: np.zeros((0, 3)), directions=lambda a: np.zeros((0, 3))), OK
    )
    r.update(_float_recipes("max_distance", inf=None, zero=OK, negative=RAISE))
    r.update(_self_recipes())
    return r


def _recipes_noarg() -> dict[str, Recipe]:
    return {**_extra_arg(), **_self_recipes()}


def _volume_data_recipes(name: str) -> dict[str, Recipe]:
    """Bad voxel arrays for a grid of VOL_SHAPE (float32/float64, C or Fortran order: valid)."""
    r = _array_recipes(
        name,
        3,
        {
            "2d": lambda a: np.ascontiguousarray(a[0]),
            "4d": lambda a: np.ascontiguousarray(a)[None],
            "grid_mismatch": lambda a: np.ascontiguousarray(a[:, :, :-1]),
            "transposed": lambda a: np.ascontiguousarray(a.transpose(2, 1, 0)),
            "zero_axis": lambda a: np.zeros((5, 0, 3)),
        },
        nan=OK,
        inf=OK,
        nan_ok=True,  # volumes may hold NaN / inf; they propagate to what samples them
    )
    return r


def _recipes_grid_new() -> dict[str, Recipe]:
    r = {
        "shape_two_axes": Recipe(_val("shape", [5, 4]), RAISE),
        "shape_four_axes": Recipe(_val("shape", [5, 4, 3, 2]), RAISE),
        "shape_zero": Recipe(_val("shape", [0, 4, 3]), RAISE),
        "shape_negative": Recipe(_val("shape", [-1, 4, 3]), RAISE, overflow=True),
        "shape_2pow64": Recipe(_val("shape", [2**64, 4, 3]), RAISE, overflow=True),
        "shape_float": Recipe(_val("shape", [5.0, 4, 3]), RAISE),
        "shape_none": Recipe(_val("shape", None), RAISE),
        "shape_huge": Recipe(_val("shape", [2**20] * 3), OK),
        "shape_overflowing_product": Recipe(_val("shape", [2**32] * 3), RAISE),
        "shape_ndarray": Recipe(_val("shape", np.array(VOL_SHAPE)), SAME),
        "shape_tuple": Recipe(_val("shape", VOL_SHAPE), SAME),
    }
    r.update(_vec3_recipes("spacing", positive=True))
    r.update(_vec3_recipes("origin"))
    r.update(_direction_recipes())
    return r


def _recipes_grid_points(name: str) -> dict[str, Recipe]:
    return {**_points_recipes(name, empty=OK), **_extra_arg()}


def _recipes_sample() -> dict[str, Recipe]:
    r = _volume_data_recipes("data")
    r["data_fortran_float32"] = Recipe(
        _mod("data", lambda a: np.asfortranarray(a, dtype=np.float32)), OK
    )
    r.update(_points_recipes("points", empty=OK))
    r["points_outside"] = Recipe(_mod("points", lambda a: a + 1000.0), OK)
    r["order_2"] = Recipe(_val("order", 2), RAISE)
    r["order_256"] = Recipe(_val("order", 256), RAISE, overflow=True)
    r["order_negative"] = Recipe(_val("order", -1), RAISE, overflow=True)
    r["order_none"] = Recipe(_val("order", None), RAISE)
    r["fill_nan_outside"] = Recipe(
        _many(fill=lambda a: math.nan, points=lambda a: a["points"] + 1000.0), OK, allow_nan=True
    )
    r["fill_none"] = Recipe(_val("fill", None), RAISE)
    r["self_huge_grid"] = Recipe(
        _many(self=lambda a: _huge_grid(), data=lambda a: np.zeros((2, 2, 2))), RAISE
    )
    return r


def _recipes_voxelize() -> dict[str, Recipe]:
    r = _mesh_arg_recipes("mesh", open_mesh=RAISE)
    r["self_huge_grid"] = Recipe(_set("self", _huge_grid), RAISE, isolate=True)
    r.update(_extra_arg())
    return r


@cache
def _fit_model() -> Any:
    return sa.ShapeModel.build(sa.synth.femur_population(5, seed=1).meshes)


def _base_fit() -> dict[str, Any]:
    m = _fit_model()
    target = sa.Mesh(m.mean + [1.0, 0.5, -0.5], m.faces)
    return {
        "model": m._core,
        "faces": np.ascontiguousarray(m.faces, dtype=np.uint32),
        "target_mesh": target._core,
        "target_points": None,
        "init_rotation": np.eye(3),
        "init_scale": 1.0,
        "init_translation": np.zeros(3),
        "landmark_vertices": None,
        "landmark_points": None,
        "n_modes": None,
        "pose": "similarity",
        "pose_prior": None,
        "regularization": 1.0,
        "trim": None,
        "huber": None,
        "max_distance": None,
        "symmetric": True,
        "landmark_weight": None,
        "max_target_points": None,
        "max_iterations": 3,
        "tolerance": None,
    }


def _check_fit(out: Any, a: dict[str, Any]) -> None:
    v = _fit_model().n_points
    _arr(out["vertices"], (v, 3), "vertices")
    _arr(out["model_points"], (v, 3), "model_points")
    _arr(out["rotation"], (3, 3), "rotation")
    assert out["scale"] > 0 and out["iterations"] >= 1
    assert np.isfinite(out["history"]).all()


def _fit_fp(out: Any) -> Any:
    return (out["vertices"], out["beta"])


def _recipes_fit() -> dict[str, Recipe]:
    pts = {"target_mesh": lambda a: None, "target_points": lambda a: _fit_model().mean.copy()}
    r: dict[str, Recipe] = {
        "model_none": Recipe(_val("model", None), RAISE),
        "model_2d": Recipe(
            _set("model", lambda: sa.ShapeModel.build(_rng().normal(size=(4, 6, 2)))._core), RAISE
        ),
        "faces_out_of_range": Recipe(_mod("faces", lambda a: a + 100000), RAISE),
        "faces_4_columns": Recipe(
            _mod("faces", lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]])), RAISE
        ),
        "faces_int64": Recipe(_mod("faces", lambda a: a.astype(np.int64)), RAISE),
        "no_target": Recipe(_val("target_mesh", None), RAISE),
        "both_targets": Recipe(_val("target_points", np.ones((10, 3))), RAISE),
        "target_points_valid": Recipe(_many(**pts), OK),
        "target_points_three": Recipe(
            _many(**{**pts, "target_points": lambda a: np.ones((3, 3))}), RAISE
        ),
        "target_points_nan": Recipe(
            _many(**{**pts, "target_points": lambda a: _poke(_fit_model().mean, np.nan)}), RAISE
        ),
        "target_points_4x2": Recipe(
            _many(**{**pts, "target_points": lambda a: np.ones((4, 2))}), RAISE
        ),
        "target_mesh_ndarray": Recipe(_val("target_mesh", np.zeros((3, 3))), RAISE),
        "init_rotation_not_a_rotation": Recipe(_mod("init_rotation", lambda a: 2.0 * a), RAISE),
        "init_rotation_nan": Recipe(_mod("init_rotation", partial(_poke, value=np.nan)), RAISE),
        "init_rotation_2x2": Recipe(_val("init_rotation", np.eye(2)), RAISE),
        "init_translation_nan": Recipe(_val("init_translation", np.array([np.nan, 0, 0])), RAISE),
        "init_translation_2": Recipe(_val("init_translation", np.zeros(2)), RAISE),
        "landmarks_mismatch": Recipe(
            _many(
                landmark_vertices=lambda a: np.array([0, 1], dtype=np.uint32),
                landmark_points=lambda a: np.zeros((3, 3)),
            ),
            RAISE,
        ),
        "landmarks_out_of_range": Recipe(
            _many(
                landmark_vertices=lambda a: np.array([0, 10**8], dtype=np.uint32),
                landmark_points=lambda a: np.zeros((2, 3)),
            ),
            RAISE,
        ),
        "landmarks_nan": Recipe(
            _many(
                landmark_vertices=lambda a: np.array([0, 1], dtype=np.uint32),
                landmark_points=lambda a: np.full((2, 3), np.nan),
            ),
            RAISE,
        ),
        "landmarks_valid": Recipe(
            _many(
                landmark_vertices=lambda a: np.array([0, 1, 2], dtype=np.uint32),
                landmark_points=lambda a: _fit_model().mean[:3] + 1.0,
            ),
            OK,
        ),
        "pose_bad": Recipe(_val("pose", "affine"), RAISE),
        "pose_rigid": Recipe(_val("pose", "rigid"), OK),
        "pose_fixed": Recipe(_val("pose", "fixed"), OK),
        "pose_prior_valid": Recipe(_val("pose_prior", (5.0, 2.0)), OK),
        "pose_prior_fixed": Recipe(
            _many(pose=lambda a: "fixed", pose_prior=lambda a: (5.0, 2.0)), OK
        ),
        "pose_prior_zero_rotation": Recipe(_val("pose_prior", (0.0, 2.0)), RAISE),
        "pose_prior_negative_translation": Recipe(_val("pose_prior", (5.0, -1.0)), RAISE),
        "pose_prior_nan": Recipe(_val("pose_prior", (np.nan, 2.0)), RAISE),
        "pose_prior_inf": Recipe(_val("pose_prior", (5.0, np.inf)), RAISE),
        "pose_prior_one_number": Recipe(_val("pose_prior", 5.0), RAISE),
        "pose_prior_three_numbers": Recipe(_val("pose_prior", (5.0, 2.0, 1.0)), RAISE),
        "trim_and_huber": Recipe(_many(trim=lambda a: 0.9, huber=lambda a: 1.0), RAISE),
        "max_target_points_three": Recipe(_val("max_target_points", 3), RAISE),
    }
    r.update(_float_recipes("init_scale", zero=RAISE, negative=RAISE))
    r.update(_float_recipes("regularization", zero=RAISE, negative=RAISE, none=OK))
    r.update(_float_recipes("trim", zero=RAISE, negative=RAISE, none=OK))
    r["trim_above_one"] = Recipe(_val("trim", 1.5), RAISE)
    r.update(_float_recipes("huber", zero=RAISE, negative=RAISE, none=OK))
    r.update(_float_recipes("max_distance", zero=RAISE, negative=RAISE, inf=OK, none=OK))
    r.update(_float_recipes("landmark_weight", negative=RAISE, none=OK))
    r.update(_float_recipes("tolerance", negative=RAISE, none=OK))
    r.update(_uint_recipes("n_modes", none=OK))
    r.update(_uint_recipes("max_iterations", none=OK))
    r["n_modes_huge"] = Recipe(_val("n_modes", 10**6), OK)
    return r


def _recipes_icp() -> dict[str, Recipe]:
    r = _points_recipes("source")
    r["source_two_points"] = Recipe(_mod("source", lambda a: np.ascontiguousarray(a[:2])), OK)
    r["target_mesh_ndarray"] = Recipe(_val("target_mesh", np.zeros((3, 3))), RAISE)
    r["no_target"] = Recipe(_val("target_mesh", None), RAISE)
    pts = {"target_mesh": lambda a: None, "target_points": lambda a: _femur()[0].copy()}
    r["target_points_valid"] = Recipe(_many(**pts), OK)
    for tag, fn in {
        "4x2": lambda a: np.ones((4, 2)),
        "1d": lambda a: _femur()[0].ravel().copy(),
        "nan": lambda a: _poke(_femur()[0], np.nan),
        "inf": lambda a: _poke(_femur()[0], np.inf),
        "empty": lambda a: np.zeros((0, 3)),
    }.items():
        r[f"target_points_{tag}"] = Recipe(_many(**{**pts, "target_points": fn}), RAISE)
    r["target_points_strided"] = Recipe(
        _many(**{**pts, "target_points": lambda a: _strided(_femur()[0])}), OK
    )
    normals = {**pts, "point_to_plane": lambda a: True}
    for tag, fn in {
        "wrong_rows": lambda a: np.ones((3, 3)),
        "4x2": lambda a: np.ones((4, 2)),
        "nan": lambda a: _poke(np.ones_like(_femur()[0]), np.nan),
        "zero": lambda a: np.zeros_like(_femur()[0]),
    }.items():
        r[f"target_normals_{tag}"] = Recipe(_many(**{**normals, "target_normals": fn}), RAISE)
    r["target_normals_valid"] = Recipe(
        _many(**{**normals, "target_normals": lambda a: sa.Mesh(*_femur()).vertex_normals.copy()}),
        OK,
    )
    r.update(
        _array_recipes(
            "init_rotation",
            2,
            {
                "2x2": lambda a: np.eye(2),
                "3x4": lambda a: np.ascontiguousarray(np.c_[a, np.zeros(3)]),
                "1d": lambda a: np.ascontiguousarray(a).ravel(),
                "not_a_rotation": lambda a: 2.0 * a,
                "reflection": lambda a: np.diag([1.0, 1.0, -1.0]),
                "zeros": lambda a: np.zeros((3, 3)),
            },
            none=OK,
        )
    )
    r.update(_float_recipes("init_scale", zero=RAISE, negative=RAISE))
    r.update(_vec3_recipes("init_translation", none=OK))
    r["scaling_none"] = Recipe(_val("scaling", None), OK)
    r["scaling_str"] = Recipe(_val("scaling", "yes"), RAISE)
    r.update(_uint_recipes("max_iterations", none=OK))
    r.update(_float_recipes("trim", zero=RAISE, negative=RAISE, none=None))
    r["trim_1.5"] = Recipe(_val("trim", 1.5), RAISE)
    r["trim_one"] = Recipe(_val("trim", 1.0), OK)
    r.update(_float_recipes("max_distance", inf=None, negative=RAISE, none=OK))
    r["max_distance_zero_no_matches"] = Recipe(_val("max_distance", 0.0), RAISE)
    r.update(_float_recipes("tolerance", negative=RAISE, inf=OK, none=OK))
    r.update(_extra_arg())
    return r


def _recipes_nonrigid() -> dict[str, Recipe]:
    r = {}
    for name in ("template", "target"):
        r.update(_mesh_arg_recipes(name))
    lv = partial(np.array, dtype=np.uint32)
    for tag, value in {
        "out_of_range": lv([0, 1, 99]),
        "u32_max": lv([0, 1, 2**32 - 1]),
        "2d": lv([[0, 1, 2]]),
        "fewer_than_points": lv([0, 1]),
    }.items():
        r[f"template_landmarks_{tag}"] = Recipe(_val("template_landmarks", value), RAISE)
    r["template_landmarks_int64"] = Recipe(
        _mod("template_landmarks", lambda a: a.astype(np.int64)), SAME
    )
    r["template_landmarks_strided"] = Recipe(_mod("template_landmarks", _strided), SAME)
    r["template_landmarks_only"] = Recipe(_val("target_landmarks", None), RAISE)
    cloud = lambda a: np.ascontiguousarray(_sphere_vertices(1.2))  # noqa: E731
    normals = lambda a: np.ascontiguousarray(_sphere_vertices(1.2) / 1.2)  # noqa: E731
    r["target_points"] = Recipe(_many(target=cloud, target_normals=normals), OK)
    r["target_points_no_normals"] = Recipe(_many(target=cloud), RAISE)
    r["target_normals_with_mesh"] = Recipe(_many(target_normals=normals), RAISE)
    r["target_normals_short"] = Recipe(
        _many(target=cloud, target_normals=lambda a: normals(a)[:5].copy()), RAISE
    )
    r["target_normals_nan"] = Recipe(
        _many(target=cloud, target_normals=lambda a: normals(a) * np.nan), RAISE
    )
    r["target_points_empty"] = Recipe(
        _many(target=lambda a: np.zeros((0, 3)), target_normals=lambda a: np.zeros((0, 3))), RAISE
    )
    r["no_landmarks"] = Recipe(
        _many(template_landmarks=lambda a: None, target_landmarks=lambda a: None), OK
    )
    r["empty_landmarks"] = Recipe(
        _many(template_landmarks=lambda a: lv([]), target_landmarks=lambda a: np.zeros((0, 3))),
        OK,
    )
    r.update(
        _array_recipes(
            "target_landmarks",
            2,
            {
                "3x2": lambda a: np.ascontiguousarray(a[:, :2]),
                "9x1": lambda a: np.ascontiguousarray(a.reshape(9, 1)),
                "1x9": lambda a: np.ascontiguousarray(a.reshape(1, 9)),
                "1d": lambda a: np.ascontiguousarray(a).ravel(),
            },
        )
    )
    r.pop("target_landmarks_empty")
    r["target_landmarks_none"] = Recipe(_val("target_landmarks", None), RAISE)
    for tag, value, expect, overflow in [
        ("empty", [], RAISE, False),
        ("negative_stiffness", [(-10.0, 1.0, 3)], RAISE, False),
        ("negative_landmark_weight", [(10.0, -1.0, 3)], RAISE, False),
        ("nan", [(math.nan, 1.0, 3)], RAISE, False),
        ("inf", [(math.inf, 1.0, 3)], RAISE, False),
        ("zero_iterations", [(10.0, 1.0, 0)], OK, False),
        ("negative_iterations", [(10.0, 1.0, -3)], RAISE, True),
        ("fractional_iterations", [(10.0, 1.0, 2.5)], RAISE, False),
        ("pairs", [(10.0, 1.0)], RAISE, False),
        ("quadruples", [(10.0, 1.0, 3, 0.0)], RAISE, False),
        ("array", np.array([[10.0, 1.0, 3.0], [2.0, 1.0, 3.0]]), SAME, False),
        ("lists", [[10.0, 1.0, 3], [2.0, 1.0, 3]], SAME, False),
        ("none_is_default", None, OK, False),
        ("str", "stiff", RAISE, False),
    ]:
        r[f"stiffness_{tag}"] = Recipe(_val("stiffness", value), expect, overflow=overflow)
    r.update(_float_recipes("gamma", negative=RAISE, none=OK))
    r.update(_float_recipes("distance_threshold", inf=None, zero=RAISE, negative=RAISE, none=OK))
    r.update(_float_recipes("normal_threshold", inf=OK, none=OK))
    r["exclude_boundary_none"] = Recipe(_val("exclude_boundary", None), OK)
    r["exclude_boundary_str"] = Recipe(_val("exclude_boundary", "yes"), RAISE)
    r.update(_uint_recipes("affine_iterations", zero=OK, none=OK))
    r.update(_float_recipes("tolerance", negative=RAISE, inf=OK, none=OK))
    r.update(_float_recipes("symmetric_cell", negative=RAISE, none=OK))
    r["symmetric_cell_half"] = Recipe(_val("symmetric_cell", 0.5), OK)
    r["callback_not_callable"] = Recipe(_val("callback", 5), RAISE)
    r["callback_returns_false"] = Recipe(_val("callback", lambda info: False), OK)

    def boom(info: dict[str, Any]) -> None:
        raise ValueError("stop from callback")

    r["callback_raises_valueerror"] = Recipe(_val("callback", boom), RAISE)
    r.update(_extra_arg())
    return r


def _recipes_view_new() -> dict[str, Recipe]:
    r = _matrix_recipes()
    for side in ("width", "height"):
        r.update(_uint_recipes(side))
    r["width_2pow40"] = Recipe(_val("width", 2**40), OK)
    r["mirrored_true"] = Recipe(_val("mirrored", True), OK)
    r["mirrored_false"] = Recipe(_val("mirrored", False), SAME)
    r["mirrored_str"] = Recipe(_val("mirrored", "yes"), RAISE)
    iso = np.array(_femur_iso())
    r["front_iso"] = Recipe(_val("front", iso), SAME)
    r["front_and_mirrored"] = Recipe(_many(front=lambda a: iso, mirrored=lambda a: True), RAISE)
    r["front_nan"] = Recipe(_val("front", np.array([np.nan, 0.0, 0.0])), RAISE)
    r["front_2"] = Recipe(_val("front", np.zeros(2)), RAISE)
    r["front_source"] = Recipe(_set("front", lambda: np.asarray(_femur_view().source)), RAISE)
    return r


def _recipes_from_intrinsics() -> dict[str, Recipe]:
    square = {
        "3x4": lambda a: np.ascontiguousarray(np.c_[a, np.zeros(3)]),
        "2x2": lambda a: np.ascontiguousarray(a[:2, :2]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "zeros": np.zeros_like,
    }
    r = _array_recipes("K", 2, square)
    r["K_not_upper_triangular"] = Recipe(_mod("K", lambda a: a + a.T), OK)
    r.update(
        _array_recipes(
            "R",
            2,
            {
                **square,
                "not_a_rotation": lambda a: 2.0 * a,
                "reflection": lambda a: a @ np.diag([1.0, 1.0, -1.0]),
            },
        )
    )
    r.update(_vec3_recipes("t"))
    for side in ("width", "height"):
        r.update(_uint_recipes(side))
    return r


def _recipes_view_points(name: str, d: int) -> dict[str, Recipe]:
    return {**_points_recipes(name, d=d, empty=OK), **_extra_arg()}


def _recipes_drr() -> dict[str, Recipe]:
    r = _volume_data_recipes("data")
    r.update(_grid_arg_recipes("grid"))
    r["grid_of_another_shape"] = Recipe(_set("grid", _femur_grid), RAISE)
    r.update(_view_arg_recipes("view"))
    r.update(_huge_image_recipes("view", RAISE))
    incl = partial(np.ones, VOL_SHAPE, dtype=bool)
    r["include_all_true"] = Recipe(_set("include", incl), SAME)
    r["include_all_true_strided"] = Recipe(_set("include", lambda: _strided(incl())), SAME)
    r["include_all_true_fortran"] = Recipe(_set("include", lambda: _fortran(incl())), SAME)
    r["include_and_data_fortran"] = Recipe(
        _many(include=lambda a: _fortran(incl()), data=lambda a: _fortran(a["data"])), SAME
    )
    r["include_all_false"] = Recipe(_set("include", lambda: np.zeros(VOL_SHAPE, dtype=bool)), OK)
    r["include_wrong_shape"] = Recipe(
        _set("include", lambda: np.ones((2, 2, 2), dtype=bool)), RAISE
    )
    r["include_transposed_shape"] = Recipe(
        _set("include", lambda: np.ones(VOL_SHAPE[::-1], dtype=bool)), RAISE
    )
    r["include_int64"] = Recipe(_set("include", lambda: np.ones(VOL_SHAPE, dtype=np.int64)), OK)
    r["method_bogus"] = Recipe(_val("method", "bogus"), RAISE)
    r["method_none"] = Recipe(_val("method", None), RAISE)
    trilinear = {"method": lambda a: "trilinear"}
    r["trilinear"] = Recipe(_many(**trilinear), OK)
    for tag, value in {"zero": 0.0, "negative": -0.5, "nan": math.nan, "inf": math.inf}.items():
        r[f"trilinear_step_{tag}"] = Recipe(_many(**trilinear, step=lambda a, v=value: v), RAISE)
    r["step_none"] = Recipe(_val("step", None), RAISE)
    r.update(_float_recipes("mu_water", negative=RAISE, none=None))
    r["mu_water_none_identity"] = Recipe(_val("mu_water", None), OK)
    r.update(_extra_arg())
    return r


def _recipes_images(ndim: int, *, mask: bool, extra: dict[str, Recipe]) -> dict[str, Recipe]:
    r: dict[str, Recipe] = {}
    for name in ("a", "b"):
        if ndim == 1:
            wrong = {
                "fewer": lambda x: np.ascontiguousarray(x[:-1]),
                "2d": lambda x: np.ascontiguousarray(x).reshape(5, -1),
            }
        else:
            wrong = {
                "other_shape": lambda x: np.ascontiguousarray(x[:, :-1]),
                "transposed_shape": lambda x: np.ascontiguousarray(x.reshape(x.shape[::-1])),
                "1d": lambda x: np.ascontiguousarray(x).ravel(),
                "3d": lambda x: np.ascontiguousarray(x)[None],
            }
        # images may hold NaN / inf (the Python layer passes them on: finite=False)
        r.update(_array_recipes(name, ndim, wrong, nan=OK, inf=OK, nan_ok=True))
    r["both_empty"] = Recipe(_many(a=lambda a: _empty(a["a"]), b=lambda a: _empty(a["b"])), RAISE)
    r["both_constant"] = Recipe(
        _many(a=lambda a: np.ones_like(a["a"]), b=lambda a: np.ones_like(a["b"])), OK
    )
    if mask:
        n = 30
        m = partial(np.ones, n, dtype=bool)
        r["mask_wrong_length"] = Recipe(_set("mask", partial(np.ones, n - 1, dtype=bool)), RAISE)
        r["mask_2d"] = Recipe(_set("mask", lambda: np.ones((5, 6), dtype=bool)), RAISE)
        r["mask_all_true"] = Recipe(_set("mask", m), SAME)
        r["mask_all_true_strided"] = Recipe(_set("mask", lambda: _strided(m())), SAME)
        r["mask_all_false"] = Recipe(_set("mask", lambda: np.zeros(n, dtype=bool)), OK)
        r["mask_int64"] = Recipe(_set("mask", lambda: np.ones(n, dtype=np.int64)), OK)
    r.update(extra)
    return r


def _recipes_mi() -> dict[str, Recipe]:
    extra = dict(_uint_recipes("bins"))
    extra["bins_one"] = Recipe(_val("bins", 1), RAISE)
    extra["bins_huge"] = Recipe(_val("bins", 2**31), RAISE, isolate=True)
    return _recipes_images(1, mask=True, extra=extra)


MESH_NOARG = (
    "vertex_normals",
    "face_normals",
    "edges",
    "adjacency",
    "boundary_loops",
    "loop_subdivide",
)


def _rotation() -> np.ndarray:
    c, s = math.cos(0.4), math.sin(0.4)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@cache
def _similarity() -> Any:
    return _core.SimilarityCore(_rotation(), 1.5, np.array([1.0, -2.0, 0.5]))


def _base_similarity_new() -> dict[str, Any]:
    return {"rotation": _rotation(), "scale": 1.5, "translation": np.array([1.0, -2.0, 0.5])}


def _check_similarity_core(t: Any, a: dict[str, Any]) -> None:
    _arr(t.rotation, (3, 3), "rotation")
    _arr(t.translation, (3,), "translation")
    _arr(t.matrix, (4, 4), "matrix")
    assert t.scale > 0


def _similarity_fp(t: Any) -> Any:
    return (t.matrix,)


def _recipes_similarity_new() -> dict[str, Recipe]:
    square = {
        "2x2": lambda a: np.ascontiguousarray(a[:2, :2]),
        "3x4": lambda a: np.ascontiguousarray(np.c_[a, np.zeros(3)]),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "not_orthogonal": lambda a: 2.0 * a,
        "zeros": np.zeros_like,
    }
    r = _array_recipes("rotation", 2, square)
    r["rotation_reflection"] = Recipe(_mod("rotation", lambda a: a @ np.diag([1.0, 1.0, -1.0])), OK)
    r.update(_float_recipes("scale", zero=RAISE, negative=RAISE))
    r.update(_vec3_recipes("translation"))
    return r


def _recipes_similarity_from_matrix() -> dict[str, Recipe]:
    wrong = {
        "3x4": lambda a: np.ascontiguousarray(a[:3]),
        "1x1": lambda a: np.ones((1, 1)),
        "1d": lambda a: np.ascontiguousarray(a).ravel(),
        "not_a_similarity": lambda a: np.diag([1.0, 2.0, 3.0, 1.0]),
        "zeros": np.zeros_like,
    }
    return _array_recipes("matrix", 2, wrong)


def _check_apply(out: Any, a: dict[str, Any]) -> None:
    _arr(out, (_rows(a, "points", 3), 3), "points")


# --- X-ray reconstruction: contour extraction, triangulation, contour-based 2D/3D ---------


@cache
def _recon_views() -> tuple[Any, Any]:
    m = _fit_model()
    iso = tuple(float(x) for x in m.mean.reshape(-1, 3).mean(axis=0))
    return tuple(
        sa.View.from_c_arm(1000.0, 700.0, 2.0, (64, 64), primary_angle=a, isocenter=iso)
        for a in (0.0, 90.0)
    )


@cache
def _recon_images() -> tuple[np.ndarray, ...]:
    m = _fit_model()
    mesh = sa.Mesh(m.mean.reshape(-1, 3) + [1.0, -1.0, 0.5], m.faces)
    return tuple(sa.project_mask(mesh, v).astype(np.float64) for v in _recon_views())


def _recon_templates() -> list[Any]:
    m = _fit_model()
    cs = sa.silhouette(sa.Mesh(m.mean.reshape(-1, 3), m.faces), _recon_views()[0], True)
    return [
        (
            np.ascontiguousarray(c.points),
            np.ascontiguousarray(c.vertices, dtype=np.uint32),
            c.closed,
        )
        for c in cs
    ]


def _extract_kw() -> dict[str, Any]:
    return {
        "n_nodes": 40,
        "search": 5.0,
        "step": 1.0,
        "smoothness": 0.3,
        "polarity": "bright",
        "sweeps": 2,
    }


def _base_extract() -> dict[str, Any]:
    return {
        "image": _recon_images()[0].copy(),
        "templates": _recon_templates(),
        **_extract_kw(),
        "sigma": 1.0,
    }


def _check_extract(out: Any, a: dict[str, Any]) -> None:
    k = len(out["points"])
    for name, shape in [("points", (k, 2)), ("template", (k, 2)), ("normals", (k, 2))]:
        _arr(out[name], shape, name)
    for name in ("offsets", "vertices", "contour", "confidence"):
        assert len(out[name]) == k, name
    assert ((out["confidence"] >= 0) & (out["confidence"] <= 1)).all()


def _extract_fp(out: Any) -> Any:
    return (out["points"], out["confidence"])


def _option_recipes() -> dict[str, Recipe]:
    r: dict[str, Recipe] = {}
    r.update(_uint_recipes("n_nodes"))
    r["n_nodes_two"] = Recipe(_val("n_nodes", 2), RAISE)
    r.update(_float_recipes("search", negative=RAISE, zero=OK))
    r["search_huge"] = Recipe(_val("search", 1e9), RAISE)
    r.update(_float_recipes("step", negative=RAISE, zero=RAISE))
    r.update(_float_recipes("smoothness", negative=RAISE, zero=OK))
    r["polarity_bad"] = Recipe(_val("polarity", "up"), RAISE)
    r["polarity_dark"] = Recipe(_val("polarity", "dark"), OK)
    r["polarity_any"] = Recipe(_val("polarity", "any"), OK)
    r["polarity_none"] = Recipe(_val("polarity", None), RAISE)
    r.update(_uint_recipes("sweeps"))
    return r


def _recipes_extract() -> dict[str, Recipe]:
    r = _array_recipes(
        "image", 2, {"1d": lambda a: a.reshape(-1), "3d": lambda a: a[..., None]}, empty=RAISE
    )
    r.update(_option_recipes())
    r.update(_float_recipes("sigma", negative=RAISE, zero=OK))
    r["templates_empty"] = Recipe(_val("templates", []), OK)
    r["templates_none"] = Recipe(_val("templates", None), RAISE)
    r["templates_bad_tuple"] = Recipe(_val("templates", [(1, 2)]), RAISE)
    r["templates_vertex_count"] = Recipe(
        _mod("templates", lambda t: [(p, v[:-1], c) for p, v, c in t]), RAISE
    )
    r["templates_nan"] = Recipe(
        _mod("templates", lambda t: [(_poke(p, np.nan), v, c) for p, v, c in t]), RAISE
    )
    r["templates_open"] = Recipe(_mod("templates", lambda t: [(p, v, False) for p, v, c in t]), OK)
    r.update(_extra_arg())
    return r


def _base_triangulate() -> dict[str, Any]:
    views = _recon_views()
    x = np.array([[3.0, -2.0, 5.0]]) + _fit_model().mean.reshape(-1, 3).mean(axis=0)
    return {
        "views": [v._core for v in views],
        "pixels": np.ascontiguousarray(np.vstack([v.project(x) for v in views])),
    }


def _check_triangulate(out: Any, a: dict[str, Any]) -> None:
    _arr(out, (3,), "point")


def _recipes_triangulate() -> dict[str, Recipe]:
    r = _points_recipes("pixels", 2)
    r["pixels_one_row"] = Recipe(_mod("pixels", lambda a: np.ascontiguousarray(a[:1])), RAISE)
    r["views_one"] = Recipe(_mod("views", lambda v: v[:1]), RAISE)
    r["views_none"] = Recipe(_val("views", None), RAISE)
    r["views_matrix"] = Recipe(_val("views", [_femur_matrix(), _femur_matrix()]), RAISE)
    r["views_same"] = Recipe(_mod("views", lambda v: [v[0], v[0]]), RAISE)
    r.update(_extra_arg())
    return r


def _base_limbs() -> dict[str, Any]:
    """Two lines of 6 samples (a ring of 12 around the model's centre) scored in the first
    reconstruction view's image gradient."""
    view = _recon_views()[0]
    gy, gx = np.gradient(_recon_images()[0])
    centre = _fit_model().mean.reshape(-1, 3).mean(axis=0)
    a = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    limbs = centre + 20.0 * np.c_[np.cos(a), np.sin(a), np.zeros(12)]
    return {
        "view": view._core,
        "gx": np.ascontiguousarray(gx),
        "gy": np.ascontiguousarray(gy),
        "limbs": limbs,
        "inner": np.tile(centre, (12, 1)),
        "keep": np.ones(12, dtype=bool),
        "samples": 6,
        "sign": 1.0,
        "max_weight": 4.0,
    }


def _check_limbs(out: Any, a: dict[str, Any]) -> None:
    n = _rows(a, "limbs", 3)
    assert _rows(a, "inner", 3) == n, "succeeded with inner points not one per sample"
    assert _shape_of(a, "keep") == (n,), "succeeded with a keep mask not one per sample"
    assert _shape_of(a, "gx") == _shape_of(a, "gy"), "succeeded with gradients of two shapes"
    assert a["samples"] >= 2 and n % a["samples"] == 0, "succeeded with partial lines"
    v, w = out
    _arr(v, (n,), "agreement")
    _arr(w, (n,), "weight")
    assert ((v >= 0) & (v <= 1)).all() and ((w >= 0) & (w <= a["max_weight"])).all()


def _recipes_limbs() -> dict[str, Recipe]:
    r = _view_arg_recipes("view")
    for name in ("gx", "gy"):
        wrong = {
            "other_shape": lambda x: np.ascontiguousarray(x[:, :-1]),
            "1d": lambda x: np.ascontiguousarray(x).ravel(),
            "3d": lambda x: np.ascontiguousarray(x)[None],
        }
        r.update(_array_recipes(name, 2, wrong))
    # a point that is not finite is a sample not seen (weight 0), not an error
    for name in ("limbs", "inner"):
        r.update(_points_recipes(name, nan=OK, inf=OK))
        r[f"{name}_fewer"] = Recipe(_mod(name, lambda x: np.ascontiguousarray(x[:-1])), RAISE)
    r["keep_fewer"] = Recipe(_mod("keep", lambda k: np.ascontiguousarray(k[:-1])), RAISE)
    r["keep_2d"] = Recipe(_mod("keep", lambda k: k.reshape(2, 6)), RAISE)
    r["keep_float"] = Recipe(_mod("keep", lambda k: k.astype(np.float64)), RAISE)
    r["keep_none"] = Recipe(_val("keep", None), RAISE)
    r["keep_all_false"] = Recipe(_mod("keep", np.zeros_like), OK)
    r["samples_zero"] = Recipe(_val("samples", 0), RAISE)
    r["samples_one"] = Recipe(_val("samples", 1), RAISE)
    r["samples_not_dividing"] = Recipe(_val("samples", 5), RAISE)
    r["samples_negative"] = Recipe(_val("samples", -1), RAISE, overflow=True)
    r["samples_none"] = Recipe(_val("samples", None), RAISE)
    r.update(_float_recipes("sign", zero=RAISE, negative=OK))
    r["sign_half"] = Recipe(_val("sign", 0.5), RAISE)
    r.update(_float_recipes("max_weight", zero=RAISE, negative=RAISE))
    r.update(_extra_arg())
    return r


def _base_tubes() -> dict[str, Any]:
    """Three tubes of 4 stations seen from a source 700 mm away."""
    rng = _rng()
    d = rng.normal(size=(3, 3))
    return {
        "source": np.array([0.0, -700.0, 0.0]),
        "points": rng.normal(scale=10.0, size=(3, 3)),
        "directions": d / np.linalg.norm(d, axis=1, keepdims=True),
        "stations": np.tile(np.linspace(-20.0, 20.0, 4), (3, 1)),
        "radii": np.full((3, 4), 8.0),
    }


def _check_tubes(out: Any, a: dict[str, Any]) -> None:
    p = _rows(a, "points", 3)
    assert _rows(a, "directions", 3) == p, "succeeded with directions not one per point"
    sh = _shape_of(a, "stations")
    assert sh[0] == p and _shape_of(a, "radii") == sh, "succeeded with stations/radii mismatch"
    limbs, axis = out
    _arr(limbs, (2 * p * sh[1], 3), "limbs")
    _arr(axis, (2 * p * sh[1], 3), "axis")
    assert np.isfinite(limbs).all() and np.isfinite(axis).all()


def _recipes_tubes() -> dict[str, Recipe]:
    r = _vec3_recipes("source")
    r.update(_points_recipes("points"))
    r.update(_points_recipes("directions"))
    r["directions_fewer"] = Recipe(
        _mod("directions", lambda x: np.ascontiguousarray(x[:-1])), RAISE
    )
    for name in ("stations", "radii"):
        wrong = {
            "fewer_rows": lambda x: np.ascontiguousarray(x[:-1]),
            "fewer_columns": lambda x: np.ascontiguousarray(x[:, :-1]),
            "1d": lambda x: np.ascontiguousarray(x).ravel(),
            "3d": lambda x: np.ascontiguousarray(x)[None],
        }
        r.update(_array_recipes(name, 2, wrong))
    r["both_no_columns"] = Recipe(
        _many(stations=lambda a: np.zeros((3, 0)), radii=lambda a: np.zeros((3, 0))), RAISE
    )
    r.update(_extra_arg())
    return r


def _base_inside_tubes() -> dict[str, Any]:
    """Twelve points around three cones, four per cone."""
    rng = _rng()
    d = rng.normal(size=(3, 3))
    return {
        "points": rng.normal(scale=10.0, size=(12, 3)),
        "samples": 4,
        "starts": rng.normal(scale=5.0, size=(3, 3)),
        "directions": d / np.linalg.norm(d, axis=1, keepdims=True),
        "lengths": np.full(3, 30.0),
        "start_radii": np.full(3, 8.0),
        "end_radii": np.full(3, 5.0),
        "margin": -1.0,
    }


def _check_inside_tubes(out: Any, a: dict[str, Any]) -> None:
    p = _rows(a, "starts", 3)
    assert _rows(a, "directions", 3) == p, "succeeded with directions not one per tube"
    for name in ("lengths", "start_radii", "end_radii"):
        assert _shape_of(a, name) == (p,), f"succeeded with `{name}` not one per tube"
    n = _rows(a, "points", 3)
    assert n == p * a["samples"], "succeeded with points not `samples` per tube"
    _arr(out, (n,), "inside", np.bool_)


def _recipes_inside_tubes() -> dict[str, Recipe]:
    r = _points_recipes("points")
    r.update(_uint_recipes("samples"))
    r["samples_other"] = Recipe(_val("samples", 3), RAISE)
    r.update(_points_recipes("starts"))
    r.update(_points_recipes("directions"))
    for name in ("lengths", "start_radii", "end_radii"):
        wrong = {
            "fewer": lambda x: np.ascontiguousarray(x[:-1]),
            "2d": lambda x: np.ascontiguousarray(x)[None],
        }
        r.update(_array_recipes(name, 1, wrong))
    r["lengths_zero"] = Recipe(_mod("lengths", lambda x: 0.0 * x), OK)
    r["lengths_negative"] = Recipe(_mod("lengths", lambda x: -x), OK)
    r.update(_float_recipes("margin"))
    r.update(_extra_arg())
    return r


def _base_reconstruct() -> dict[str, Any]:
    m = _fit_model()
    return {
        "model": m._core,
        "faces": np.ascontiguousarray(m.faces, dtype=np.uint32),
        "images": [im.copy() for im in _recon_images()],
        "views": [v._core for v in _recon_views()],
        "init_rotation": np.eye(3),
        "init_scale": 1.0,
        "init_translation": np.zeros(3),
        "n_modes": None,
        "pose": "similarity",
        "regularization": 1.0,
        "pose_iterations": 2,
        "max_iterations": 4,
        "tolerance": 0.02,
        "sigma": 1.0,
        "min_confidence": 0.05,
        **_extract_kw(),
        "n_starts": 2,
        "start_spread": (6.0, 4.0),
        "centre_search": 40.0,
    }


def _check_reconstruct(out: Any, a: dict[str, Any]) -> None:
    v = _fit_model().n_points
    _arr(out["vertices"], (v, 3), "vertices")
    _arr(out["model_points"], (v, 3), "model_points")
    _arr(out["rotation"], (3, 3), "rotation")
    assert out["scale"] > 0 and 1 <= out["iterations"] <= a["max_iterations"]
    assert len(out["contours"]) == len(a["images"]) == len(out["residuals_px"])
    assert np.isfinite(out["history"]).all()


def _reconstruct_fp(out: Any) -> Any:
    return (out["vertices"], out["beta"])


def _recipes_reconstruct() -> dict[str, Recipe]:
    r: dict[str, Recipe] = {
        "model_none": Recipe(_val("model", None), RAISE),
        "model_2d": Recipe(
            _set("model", lambda: sa.ShapeModel.build(_rng().normal(size=(4, 6, 2)))._core), RAISE
        ),
        "faces_out_of_range": Recipe(_mod("faces", lambda a: a + 100000), RAISE),
        "faces_int64": Recipe(_mod("faces", lambda a: a.astype(np.int64)), RAISE),
        "images_empty_list": Recipe(_many(images=lambda a: [], views=lambda a: []), RAISE),
        "images_fewer": Recipe(_mod("images", lambda v: v[:1]), RAISE),
        "images_wrong_size": Recipe(
            _mod("images", lambda v: [np.ascontiguousarray(v[0][:10]), v[1]]), RAISE
        ),
        "images_nan": Recipe(_mod("images", lambda v: [_poke(v[0], np.nan), v[1]]), RAISE),
        "images_inf": Recipe(_mod("images", lambda v: [_poke(v[0], np.inf), v[1]]), RAISE),
        "images_blank": Recipe(_mod("images", lambda v: [np.zeros_like(x) for x in v]), RAISE),
        "images_fortran": Recipe(_mod("images", lambda v: [_fortran(x) for x in v]), SAME),
        "images_none": Recipe(_val("images", None), RAISE),
        "views_matrix": Recipe(_mod("views", lambda v: [_femur_matrix(), v[1]]), RAISE),
        "init_behind": Recipe(_val("init_translation", np.array([0.0, -5000.0, 0.0])), RAISE),
        "init_rotation_not_a_rotation": Recipe(_mod("init_rotation", lambda a: 2.0 * a), RAISE),
        "init_rotation_nan": Recipe(_mod("init_rotation", partial(_poke, value=np.nan)), RAISE),
        "init_translation_2": Recipe(_val("init_translation", np.zeros(2)), RAISE),
        "init_scale_zero": Recipe(_val("init_scale", 0.0), RAISE),
        "init_scale_nan": Recipe(_val("init_scale", math.nan), RAISE),
        "n_modes_zero": Recipe(_val("n_modes", 0), RAISE),
        "n_modes_huge": Recipe(_val("n_modes", 10**6), OK),
        "pose_rigid": Recipe(_val("pose", "rigid"), OK),
        "pose_fixed": Recipe(_val("pose", "fixed"), OK),
        "pose_bad": Recipe(_val("pose", "affine"), RAISE),
        "max_iterations_zero": Recipe(_val("max_iterations", 0), RAISE),
        "pose_iterations_zero": Recipe(_val("pose_iterations", 0), OK),
        "min_confidence_two": Recipe(_val("min_confidence", 2.0), RAISE),
        "min_confidence_nan": Recipe(_val("min_confidence", math.nan), RAISE),
        "regularization_zero": Recipe(_val("regularization", 0.0), RAISE),
        "regularization_nan": Recipe(_val("regularization", math.nan), RAISE),
        "tolerance_negative": Recipe(_val("tolerance", -1.0), RAISE),
        "tolerance_nan": Recipe(_val("tolerance", math.nan), RAISE),
        "sigma_negative": Recipe(_val("sigma", -1.0), RAISE),
        "n_starts_zero": Recipe(_val("n_starts", 0), RAISE),
        "n_starts_huge": Recipe(_val("n_starts", 1000), RAISE),
        "n_starts_negative": Recipe(_val("n_starts", -1), RAISE, overflow=True),
        "start_spread_nan": Recipe(_val("start_spread", (math.nan, 1.0)), RAISE),
        "start_spread_negative": Recipe(_val("start_spread", (1.0, -1.0)), RAISE),
        "start_spread_one": Recipe(_val("start_spread", (1.0,)), RAISE),
        "start_spread_zero": Recipe(_val("start_spread", (0.0, 0.0)), OK),
        "centre_search_nan": Recipe(_val("centre_search", math.nan), RAISE),
        "centre_search_negative": Recipe(_val("centre_search", -1.0), RAISE),
        "centre_search_zero": Recipe(_val("centre_search", 0.0), OK),
        "centre_search_huge": Recipe(_val("centre_search", 1e300), OK),
    }
    r.update(_option_recipes())
    r.update(_extra_arg())
    return r


SPECS: dict[str, Spec] = {
    # SimilarityCore
    "SimilarityCore": Spec(
        _base_similarity_new, _check_similarity_core, _recipes_similarity_new(), _similarity_fp
    ),
    "SimilarityCore.from_matrix": Spec(
        lambda: {"matrix": _similarity().matrix},
        _check_similarity_core,
        _recipes_similarity_from_matrix(),
        _similarity_fp,
    ),
    "SimilarityCore.apply": Spec(
        lambda: {"self": _similarity(), "points": _femur()[0][:5].copy()},
        _check_apply,
        _points_recipes("points", empty=OK),
    ),
    "SimilarityCore.inverse": Spec(
        lambda: {"self": _similarity()}, _check_similarity_core, _extra_arg(), _similarity_fp
    ),
    "SimilarityCore.compose": Spec(
        lambda: {"self": _similarity(), "other": _similarity()},
        _check_similarity_core,
        {
            "other_none": Recipe(_val("other", None), RAISE),
            "other_ndarray": Recipe(_set("other", lambda: np.eye(4)), RAISE),
            "other_2d": Recipe(
                _set("other", lambda: _core.SimilarityCore(np.eye(2), 1.0, np.zeros(2))), RAISE
            ),
        },
        _similarity_fp,
    ),
    # module functions
    "procrustes_fit": Spec(_base_procrustes, _check_procrustes, _recipes_procrustes()),
    "gpa": Spec(_base_gpa, _check_gpa, _recipes_gpa()),
    "farthest_point_sampling": Spec(_base_fps, _check_fps, _recipes_fps()),
    "estimate_normals": Spec(
        lambda: {"points": np.ascontiguousarray(_sphere_vertices(1.0)), "k": 10},
        lambda out, a: np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-9),
        {**_points_recipes("points"), **_uint_recipes("k", zero=RAISE)},
    ),
    "icp": Spec(_base_icp, _check_icp, _recipes_icp()),
    "fit": Spec(_base_fit, _check_fit, _recipes_fit(), _fit_fp),
    "surface_distances": Spec(
        lambda: {
            "vertices": np.ascontiguousarray(_sphere_vertices(1.0)),
            "faces": np.ascontiguousarray(sa.Mesh(OCTA_V, OCTA_F).subdivide(1).faces, np.uint32),
            "points": _rng().normal(size=(30, 3)),
        },
        _check_surface_distances,
        {
            **_points_recipes("vertices"),
            **_points_recipes("points", empty=OK),
            "faces_out_of_range": Recipe(_mod("faces", lambda a: a + 100000), RAISE),
            "faces_4_columns": Recipe(
                _mod("faces", lambda a: np.ascontiguousarray(np.c_[a, a[:, :1]])), RAISE
            ),
            "faces_int64": Recipe(_mod("faces", lambda a: a.astype(np.int64)), RAISE),
            "faces_empty": Recipe(_val("faces", np.zeros((0, 3), np.uint32)), RAISE),
        },
    ),
    "nonrigid_icp": Spec(_base_nonrigid, _check_nonrigid, _recipes_nonrigid()),
    "nonrigid_default_schedule": Spec(dict, _check_schedule, _extra_arg()),
    "kernels": Spec(dict, _check_kernels, _extra_arg()),
    "silhouette": Spec(
        lambda: {"mesh": _mesh(), "view": _femur_view(), "outer_only": True},
        _check_silhouette,
        {
            **_mesh_arg_recipes("mesh"),
            **_view_arg_recipes("view"),
            **_huge_image_recipes("view", OK),
            "outer_only_false": Recipe(_val("outer_only", False), OK),
            "outer_only_none": Recipe(_val("outer_only", None), RAISE),
            **_extra_arg(),
        },
    ),
    "render_depth": Spec(
        _base_render_depth,
        _check_render_depth,
        {
            **_mesh_arg_recipes("mesh"),
            **_float_recipes("fx", zero=RAISE, negative=RAISE),
            **_float_recipes("fy", zero=RAISE, negative=RAISE),
            **_float_recipes("cx"),
            **_float_recipes("cy"),
            **_uint_recipes("width"),
            **_uint_recipes("height"),
            "huge_image": Recipe(
                _many(width=lambda a: 2**31, height=lambda a: 2**31), RAISE, isolate=True
            ),
            **_array_recipes(
                "rotation",
                2,
                {
                    "2x3": lambda r: np.ascontiguousarray(r[:2]),
                    "scaled": lambda r: 2.0 * r,
                    "1d": lambda r: np.ascontiguousarray(r).ravel(),
                },
            ),
            **_array_recipes("centre", 1, {"2": lambda c: c[:2].copy()}),
        },
        lambda out: (np.nan_to_num(out[0], nan=-1.0), out[1]),
    ),
    "depth_mesh": Spec(
        _base_depth_mesh,
        _check_depth_mesh,
        {
            "depth_nan": Recipe(_mod("depth", lambda d: np.full_like(d, np.nan)), RAISE),
            "depth_wrong_shape": Recipe(
                _mod("depth", lambda d: np.ascontiguousarray(d[:-1])), RAISE
            ),
            "depth_float64": Recipe(_mod("depth", lambda d: d.astype(np.float64)), RAISE),
            "depth_fortran": Recipe(_mod("depth", lambda d: np.asfortranarray(d)), RAISE),
            "depth_none": Recipe(_val("depth", None), RAISE),
            **_float_recipes("fx", zero=RAISE, negative=RAISE),
            **_float_recipes("cy"),
            **_uint_recipes("width"),
            **_uint_recipes("height"),
            **_array_recipes("centre", 1, {"2": lambda c: c[:2].copy()}),
            **_float_recipes("max_jump", zero=RAISE, negative=RAISE, inf=OK),
        },
    ),
    "skinning_weights": Spec(
        _base_skinning,
        _check_skinning,
        {
            **_mesh_arg_recipes("mesh"),
            **_points_recipes("heads"),
            **_points_recipes("tails"),
            **_array_recipes("head_radii", 1, {"1": lambda r: r[:1].copy()}),
            "tail_radii_zero": Recipe(_mod("tail_radii", lambda r: 0 * r), RAISE),
            "tail_radii_short": Recipe(_mod("tail_radii", lambda r: r[:1].copy()), RAISE),
            "open_ends_short": Recipe(_mod("open_ends", lambda r: r[:1].copy()), RAISE),
            "open_ends_float": Recipe(_mod("open_ends", lambda r: r.astype(np.float64)), RAISE),
            **_uint_recipes("smoothing", zero=OK),
        },
    ),
    "blend_skinning": Spec(
        _base_blend,
        _check_blend,
        {
            **_points_recipes("vertices"),
            **_array_recipes(
                "weights",
                2,
                {
                    "rows": lambda w: np.ascontiguousarray(w[:-1]),
                    "cols": lambda w: np.ascontiguousarray(w[:, :1]),
                },
            ),
            "transforms_3x3": Recipe(
                _mod("transforms", lambda t: np.ascontiguousarray(t[:, :, :3])), RAISE
            ),
            "transforms_nan": Recipe(_mod("transforms", lambda t: t * np.nan), RAISE),
            "transforms_one": Recipe(
                _mod("transforms", lambda t: np.ascontiguousarray(t[:1])), RAISE
            ),
            "transforms_none": Recipe(_val("transforms", None), RAISE),
        },
    ),
    "project_mask": Spec(
        lambda: {"mesh": _mesh(), "view": _femur_view()},
        _check_mask,
        {
            **_mesh_arg_recipes("mesh"),
            **_view_arg_recipes("view"),
            **_huge_image_recipes("view", RAISE),
            **_extra_arg(),
        },
    ),
    "drr": Spec(_base_drr, _check_drr, _recipes_drr()),
    "mesh_drr": Spec(
        lambda: {"mesh": _mesh(), "view": _femur_view(), "mu": 0.05},
        _check_mesh_drr,
        {
            **_mesh_arg_recipes("mesh", open_mesh=RAISE),
            **_view_arg_recipes("view"),
            **_huge_image_recipes("view", RAISE),
            "mu_nan": Recipe(_val("mu", math.nan), RAISE),
            "mu_inf": Recipe(_val("mu", -math.inf), RAISE),
            "mu_negative": Recipe(_val("mu", -0.02), RAISE),
            "mu_huge": Recipe(_val("mu", 1e300), RAISE),
            "mu_str": Recipe(_val("mu", "1"), RAISE),
            "mu_none": Recipe(_val("mu", None), RAISE),
            **_extra_arg(),
        },
    ),
    "extract_contour": Spec(_base_extract, _check_extract, _recipes_extract(), _extract_fp),
    "triangulate": Spec(_base_triangulate, _check_triangulate, _recipes_triangulate()),
    "reconstruct_from_contours": Spec(
        _base_reconstruct, _check_reconstruct, _recipes_reconstruct(), _reconstruct_fp
    ),
    "ncc": Spec(_base_ncc, _check_similarity(-1.0, 1.0), _recipes_images(1, mask=True, extra={})),
    "gradient_correlation": Spec(
        _base_gc, _check_similarity(-1.0, 1.0), _recipes_images(2, mask=False, extra={})
    ),
    "mutual_information": Spec(_base_mi, _check_similarity(0.0, math.inf), _recipes_mi()),
    "limb_agreement": Spec(_base_limbs, _check_limbs, _recipes_limbs()),
    "tube_limbs": Spec(_base_tubes, _check_tubes, _recipes_tubes()),
    "inside_tubes": Spec(_base_inside_tubes, _check_inside_tubes, _recipes_inside_tubes()),
    # GridCore
    "GridCore": Spec(_base_grid_new, _check_grid_new, _recipes_grid_new(), _grid_fp),
    "GridCore.index_to_world": Spec(
        lambda: {"self": _vol_grid(), "index": np.array([[0.0, 0, 0], [1.5, 2.0, 0.5]])},
        _check_per_row("index", 3, 3),
        _recipes_grid_points("index"),
    ),
    "GridCore.world_to_index": Spec(
        lambda: {"self": _vol_grid(), "points": _vol_points()},
        _check_per_row("points", 3, 3),
        _recipes_grid_points("points"),
    ),
    "GridCore.sample": Spec(_base_sample, _check_sample, _recipes_sample()),
    "GridCore.voxelize": Spec(
        lambda: {"self": _femur_grid(), "mesh": _mesh()}, _check_voxelize, _recipes_voxelize()
    ),
    # PcaModel
    # streamed PCA (GramAccumulator, StreamedModes)
    "GramAccumulator": Spec(
        lambda: {"n_shapes": 6, "n_coords": 30},
        lambda acc, a: _check_columns_done(acc, 0),
        {
            **_uint_recipes("n_shapes"),
            **_uint_recipes("n_coords"),
            "n_shapes_one": Recipe(_val("n_shapes", 1), RAISE),
            "n_shapes_huge": Recipe(_val("n_shapes", 2**40), RAISE, isolate=True),
        },
        lambda acc: acc.columns_done,
    ),
    "GramAccumulator.add_columns": Spec(
        lambda: {"self": _core.GramAccumulator(6, 30), "block": _stream_block()},
        lambda out, a: _check_block_added(out, a),
        {
            **_array_recipes(
                "block",
                2,
                {
                    "1d": lambda b: np.ascontiguousarray(b).ravel(),
                    "wrong_rows": lambda b: np.ascontiguousarray(b[:5]),
                    "too_wide": lambda b: np.hstack([b, b[:, :11]]),
                },
            ),
        },
    ),
    "GramAccumulator.from_gram": Spec(
        _base_from_gram,
        lambda acc, a: _check_columns_done(acc, len(a["mean"])),
        {
            **_array_recipes(
                "gram",
                2,
                {
                    "not_square": lambda g: np.ascontiguousarray(g[:, :5]),
                    "1d": lambda g: np.ascontiguousarray(g).ravel(),
                },
            ),
            **_array_recipes("mean", 1, {"2d": lambda m: m[None]}),
            **_float_recipes("total_ss", negative=RAISE),
            **_float_recipes("max_abs"),
        },
        lambda acc: acc.columns_done,
    ),
    "GramAccumulator.finish": Spec(
        lambda: {"self": _full_accumulator(), "n_modes": None, "variance_kept": None},
        lambda modes, a: _check_streamed_modes(modes, a["n_modes"]),
        {
            **_uint_recipes("n_modes", none=None),
            "n_modes_huge": Recipe(_val("n_modes", 10**9), OK),
            **_float_recipes("variance_kept", zero=RAISE, negative=RAISE, none=None),
            "variance_kept_above_one": Recipe(_val("variance_kept", 1.5), RAISE),
            "incomplete": Recipe(_set("self", _half_accumulator), RAISE),
        },
        lambda modes: modes.n_modes,
    ),
    "StreamedModes.add_columns": Spec(
        lambda: {"self": _full_accumulator().finish(), "block": _stream_block()},
        _check_block_added,
        {
            **_array_recipes(
                "block",
                2,
                {
                    "wrong_rows": lambda b: np.ascontiguousarray(b[:5]),
                    "too_wide": lambda b: np.hstack([b, b[:, :11]]),
                },
            ),
        },
    ),
    "StreamedModes.finish": Spec(
        _streamed_modes_filled,
        lambda m, a: _check_pca_model(m, 6, 30),
        {"incomplete": Recipe(_set("self", lambda: _full_accumulator().finish()), RAISE)},
        _pca_fp,
    ),
    "PcaModel.fit": Spec(_base_pca_fit, _check_pca_fit, _recipes_pca_fit(), _pca_fp),
    "PcaModel.from_parts": Spec(
        _base_pca_from_parts, _check_pca_from_parts, _recipes_pca_from_parts(), _pca_fp
    ),
    "PcaModel.project": Spec(
        lambda: {"self": _pca(), "shapes": _pca_data()[:3] + 0.1},
        _check_pca_project,
        _recipes_pca_project(),
    ),
    "PcaModel.instance": Spec(
        lambda: {"self": _pca(), "beta": np.linspace(-1, 1, 2 * _pca().n_modes).reshape(2, -1)},
        _check_pca_instance,
        _recipes_pca_instance(),
    ),
    "PcaModel.sample": Spec(
        lambda: {"self": _pca(), "n": 3, "seed": 7}, _check_pca_sample, _recipes_pca_sample()
    ),
    "PcaModel.posterior": Spec(
        _base_pca_posterior, _check_pca_posterior, _recipes_pca_posterior(), _pca_fp
    ),
    "PcaModel.point_std": Spec(
        lambda: {"self": _pca(), "dim": 3}, _check_point_std, _recipes_point_std()
    ),
    "PcaModel.point_covariance": Spec(
        lambda: {"self": _pca(), "index": 1, "dim": 3},
        _check_point_covariance,
        _recipes_point_covariance(),
    ),
    "PcaModel.truncate": Spec(
        lambda: {"self": _pca(), "k": 2}, _check_pca_truncate, _recipes_pca_truncate(), _pca_fp
    ),
    # RbfCore
    "RbfCore": Spec(_rbf_args, _check_rbf, _recipes_rbf(), _rbf_fp),
    "RbfCore.evaluate": Spec(
        lambda: {"self": _rbf(), "points": _rng().normal(size=(7, 3))},
        _check_per_row("points", 3, 2),
        {**_points_recipes("points", empty=OK, nan=OK, inf=OK), **_extra_arg()},
    ),
    # MeshCore
    "MeshCore": Spec(_base_mesh_new, _check_mesh_new, _recipes_mesh_new(), _mesh_fp),
    "MeshCore.closest_points": Spec(
        _base_points_method, _check_closest, _recipes_points_method("closest_points")
    ),
    **{
        f"MeshCore.{m}": Spec(
            _base_points_method, _check_per_row("points", 3, None, dt), _recipes_points_method(m)
        )
        for m, dt in [
            ("contains", np.bool_),
            ("contains_exact", np.bool_),
            ("winding_number", np.float64),
            ("signed_distance", np.float64),
        ]
    },
    "MeshCore.with_vertices": Spec(
        lambda: {"self": _mesh(), "vertices": _femur()[0] * 1.1},
        _check_with_vertices,
        {
            **_points_recipes("vertices"),
            "vertices_one_fewer": Recipe(
                _mod("vertices", lambda a: np.ascontiguousarray(a[:-1])), RAISE
            ),
            "vertices_collapsed": Recipe(_mod("vertices", lambda a: np.ones_like(a)), RAISE),
            **_self_recipes(),
            **_extra_arg(),
        },
        _mesh_fp,
    ),
    "MeshCore.ray_cast": Spec(_base_rays, _check_ray_cast, _recipes_rays()),
    "MeshCore.ray_cast_all": Spec(_base_rays, _check_ray_cast_all, _recipes_rays()),
    **{
        f"MeshCore.{m}": Spec(lambda: {"self": _mesh()}, _check_noarg(m), _recipes_noarg())
        for m in MESH_NOARG
    },
    # ViewCore
    "ViewCore": Spec(_base_view_new, _check_view_new, _recipes_view_new(), _view_fp),
    "rasterize_tetrahedra": Spec(
        _base_raster,
        _check_raster,
        {
            **_grid_arg_recipes("grid"),
            **_points_recipes("nodes"),
            "nodes_few": Recipe(_mod("nodes", lambda p: np.ascontiguousarray(p[:5])), RAISE),
            "tets_flat": Recipe(_set("tets", lambda: CUBE_TETS[:, [0, 1, 2, 2]].copy()), RAISE),
            "tets_flat_skipped": Recipe(
                _many(
                    tets=lambda a: CUBE_TETS[:, [0, 1, 2, 2]].copy(),
                    skip_degenerate=lambda a: True,
                ),
                OK,
            ),
            "tets_3_cols": Recipe(_set("tets", lambda: CUBE_TETS[:, :3].copy()), RAISE),
            "tets_int64": Recipe(_mod("tets", lambda t: t.astype(np.int64)), RAISE),
            "tets_out_of_range": Recipe(_mod("tets", lambda t: t + 100), RAISE),
            "tets_none": Recipe(_val("tets", None), RAISE),
            "outside_grid": Recipe(_mod("nodes", lambda p: p + 1e3), OK),
            "skip_degenerate_none": Recipe(_val("skip_degenerate", None), RAISE),
        },
    ),
    "bernstein_basis": Spec(
        lambda: {"barycentric": _rng().dirichlet(np.ones(4), 7), "degree": 2},
        _check_basis,
        {
            **_array_recipes(
                "barycentric",
                2,
                {"n_by_3": lambda a: np.ascontiguousarray(a[:, :3]), "1d": lambda a: a[0].copy()},
                empty=OK,
            ),
            **_uint_recipes("degree"),
            "degree_7": Recipe(_val("degree", 7), RAISE),
        },
    ),
    "bernstein_multi_indices": Spec(
        lambda: {"degree": 3},
        lambda out, a: (
            None if out.shape == (20, 4) and (out.sum(1) == 3).all() else pytest.fail(str(out))
        ),
        {**_uint_recipes("degree"), "degree_7": Recipe(_val("degree", 7), RAISE)},
    ),
    # PiecewiseAffineCore
    "PiecewiseAffineCore": Spec(
        _base_pwa_new,
        _check_pwa_new,
        {
            **_points_recipes("points", 2),
            "points_collinear": Recipe(
                _val("points", np.array([[0.0, 0], [1, 1], [2, 2], [3, 3]])), RAISE
            ),
            "triangles_out_of_range": Recipe(
                _val("triangles", np.array([[0, 1, 9]], dtype=np.uint32)), RAISE
            ),
            "triangles_zero_area": Recipe(
                _val("triangles", np.array([[0, 1, 1]], dtype=np.uint32)), RAISE
            ),
            "triangles_empty": Recipe(_val("triangles", np.zeros((0, 3), np.uint32)), RAISE),
            "triangles_4_cols": Recipe(_val("triangles", np.zeros((2, 4), np.uint32)), RAISE),
            "triangles_int64": Recipe(_mod("triangles", lambda t: t.astype(np.int64)), RAISE),
            "triangles_none": Recipe(_val("triangles", None), RAISE),
            "outside_frame": Recipe(_mod("points", lambda p: p + 100.0), RAISE),
            **_uint_recipes("width"),
            **_uint_recipes("height"),
            "huge_frame": Recipe(_many(width=lambda a: 2**40, height=lambda a: 2**40), RAISE),
        },
        lambda out: (out.size, out.pixels.tolist()),
    ),
    "PiecewiseAffineCore.positions": Spec(
        lambda: {"self": _piecewise_affine(), "points": SQUARE * 2.0},
        lambda out, a: None if out.shape == (a["self"].size, 2) else pytest.fail(str(out.shape)),
        _points_recipes("points", 2),
    ),
    "PiecewiseAffineCore.warp": Spec(
        _base_pwa_warp,
        _check_pwa_warp,
        {
            **_points_recipes("points", 2),
            **_array_recipes(
                "image",
                2,
                {"1d": lambda a: np.ascontiguousarray(a).ravel(), "3d": lambda a: a[None]},
                nan=OK,
                inf=OK,
                nan_ok=True,
            ),
            "image_bool": Recipe(_mod("image", lambda a: a > 3), RAISE),
            "image_one_pixel": Recipe(_val("image", np.ones((1, 1))), OK),
        },
    ),
    "PiecewiseAffineCore.paint": Spec(
        lambda: {
            "self": _piecewise_affine(),
            "values": np.ones(_piecewise_affine().size),
            "fill": 0.0,
        },
        lambda out, a: None if out.shape == (10, 12) else pytest.fail(str(out.shape)),
        {
            **_array_recipes(
                "values",
                1,
                {"short": lambda v: v[:-1].copy(), "2d": lambda v: v[None]},
                nan=OK,
                inf=OK,
                nan_ok=True,
            ),
            **_float_recipes("fill", nan=OK, inf=OK, nan_ok=True),
        },
    ),
    "ViewCore.from_intrinsics": Spec(
        _base_from_intrinsics, _check_view_new, _recipes_from_intrinsics(), _view_fp
    ),
    "ViewCore.decompose": Spec(lambda: {"self": _femur_view()}, _check_decompose, _extra_arg()),
    "ViewCore.project": Spec(
        lambda: {"self": _femur_view(), "points": _femur()[0][:5].copy()},
        _check_project,
        _recipes_view_points("points", 3),
    ),
    "ViewCore.ray_directions": Spec(
        lambda: {
            "self": _femur_view(),
            "pixels": np.array([[0.0, 0.0], [8.0, 6.0], [15.5, 11.0], [3.0, 9.0]]),
        },
        _check_ray_directions,
        _recipes_view_points("pixels", 2),
    ),
}

# a valid instance of each class, to read its properties
INSTANCES: dict[str, Callable[[], Any]] = {
    "PiecewiseAffineCore": _piecewise_affine,
    "GramAccumulator": _full_accumulator,
    "StreamedModes": lambda: _full_accumulator().finish(),
    "GridCore": _vol_grid,
    "MeshCore": _mesh,
    "PcaModel": _pca,
    "RbfCore": _rbf,
    "SimilarityCore": _similarity,
    "ViewCore": _femur_view,
}


# --------------------------------------------------------------------------------------------
# the walk


def _is_exception_class(obj: Any) -> bool:
    return inspect.isclass(obj) and issubclass(obj, BaseException)


def _has_constructor(cls: type) -> bool:
    """pyo3 classes without ``#[new]`` have no text signature (and refuse instantiation)."""
    return getattr(cls, "__text_signature__", None) is not None


def _stub_names() -> set[str]:
    """Callables declared in ``_core.pyi`` (exception classes are not bindings: left out)."""
    names = set()
    exceptions: set[str] = set()
    for node in ast.parse(STUB.read_text()).body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            bases = [ast.unparse(b) for b in node.bases]
            if any(
                b in exceptions or _is_exception_class(getattr(builtins, b, None)) for b in bases
            ):
                exceptions.add(node.name)
                continue
            for sub in node.body:
                if not isinstance(sub, ast.FunctionDef):
                    continue
                if sub.name in ("__new__", "__init__"):
                    names.add(node.name)
                is_prop = any(
                    isinstance(d, ast.Name) and d.id == "property" for d in sub.decorator_list
                )
                if not sub.name.startswith("_") and not is_prop:
                    names.add(f"{node.name}.{sub.name}")
    return names


def _runtime_names() -> set[str]:
    names = set()
    for n in dir(_core):
        if n.startswith("_"):
            continue
        obj = getattr(_core, n)
        if _is_exception_class(obj):
            continue  # ShapeatlasError & co: raised by the bindings, not bindings themselves
        if inspect.isclass(obj):
            if _has_constructor(obj):
                names.add(n)
            for m, attr in vars(obj).items():
                if not m.startswith("_") and callable(attr):
                    names.add(f"{n}.{m}")
        elif callable(obj):
            names.add(n)
    return names


def _properties() -> list[str]:
    out = []
    for n in dir(_core):
        obj = getattr(_core, n)
        if not n.startswith("_") and inspect.isclass(obj) and not _is_exception_class(obj):
            out += [f"{n}.{m}" for m, a in vars(obj).items() if inspect.isgetsetdescriptor(a)]
    return sorted(out)


RUNTIME = _runtime_names()
WALK = sorted(RUNTIME | _stub_names())


def _resolve(name: str) -> Any:
    obj: Any = _core
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


@cache
def _parameters(name: str) -> dict[str, inspect.Parameter]:
    return dict(inspect.signature(_resolve(name)).parameters)


def _call(name: str, args: dict[str, Any]) -> Any:
    """Call by the signature: keyword-only parameters by keyword, the rest positionally."""
    params = _parameters(name)
    pos, kw = [], {}
    for k, v in args.items():
        p = params.get(k)
        if p is not None and p.kind is inspect.Parameter.KEYWORD_ONLY:
            kw[k] = v
        else:
            pos.append(v)
    return _resolve(name)(*pos, **kw)


@cache
def _valid_output(name: str) -> Any:
    """The fingerprint of the valid call (its arguments checked against the signature)."""
    spec = SPECS[name]
    args = spec.base()
    assert list(args) == list(_parameters(name)), (
        f"the valid arguments of _core.{name} ({list(args)}) no longer match its signature "
        f"({list(_parameters(name))}): update SPECS"
    )
    return spec.fingerprint(_call(name, args))


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__module__}.{type(exc).__qualname__}: {exc}"


def run_case(name: str, recipe_name: str) -> None:
    """Run one bad call and assert on what escapes (also the entry point of subprocess runs)."""
    spec = SPECS[name]
    recipe = spec.recipes[recipe_name]
    try:
        expected = _valid_output(name)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as e:  # a panic in the valid call too
        pytest.fail(
            f"the valid call of _core.{name} fails ({_describe(e)}): fix its base arguments in "
            "SPECS first (bad-argument cases would pass vacuously)"
        )
    allowed: tuple[type[Exception], ...] = (ValueError, TypeError)
    if recipe.overflow:
        allowed += (OverflowError,)
    exc: BaseException | None = None
    try:
        # building the bad argument may itself be refused (a bad object that cannot exist)
        args = recipe.mutate(dict(spec.base()))
        out = _call(name, args)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as e:  # PanicException is a BaseException
        exc = e
    where = f"_core.{name} [{recipe_name}]"
    if exc is not None:
        what = f"{where} raised {_describe(exc)}"
        if not isinstance(exc, Exception):
            pytest.fail(f"{what} -- a BaseException that is not an Exception (a Rust panic)")
        if "internal error" in str(exc):
            pytest.fail(f"{what} -- the bindings' panic catcher: a Rust panic, not validation")
        if not isinstance(exc, allowed):
            names = "/".join(t.__name__ for t in allowed)
            pytest.fail(f"{what} -- expected {names}")
        return
    if recipe.expect == RAISE:
        pytest.fail(f"{where} succeeded silently on an invalid input, returning {_summary(out)}")
    fp = spec.fingerprint(out)
    if recipe.expect == SAME:
        try:
            _assert_same(fp, expected)
        except AssertionError as e:
            raise AssertionError(
                f"{where} accepted the same values in another layout/dtype/container but "
                f"returned a different result (misread memory?): {e}"
            ) from None
        return
    if not recipe.allow_nan:
        assert not _has_nan(fp), f"{where} succeeded with NaN in its output: {_summary(fp)}"
    try:
        spec.check(out, args)
    except AssertionError as e:
        raise AssertionError(f"{where} succeeded with a wrong output: {e}") from None


CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (1 << 30, 1 << 30))
sys.path.insert(0, {here!r})
import test_core_guard as t
t.run_case({name!r}, {recipe!r})
"""


_CHILDREN: dict[tuple[str, str], subprocess.Popen[str]] = {}


def _isolated_cases() -> list[tuple[str, str]]:
    return [
        (n, r)
        for n in WALK
        if n in RUNTIME and n in SPECS
        for r, recipe in SPECS[n].recipes.items()
        if recipe.isolate or (n, r) in CRASHES
    ]


def _spawn(name: str, recipe_name: str) -> subprocess.Popen[str]:
    code = CHILD.format(here=str(Path(__file__).parent), name=name, recipe=recipe_name)
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "RUST_BACKTRACE": "0"},
    )


def _run_isolated(name: str, recipe_name: str) -> None:
    """Run the case in a child interpreter; the children of all such cases start together on
    the first one (they mostly wait for an allocation to fail)."""
    if not _CHILDREN:
        _CHILDREN.update({case: _spawn(*case) for case in _isolated_cases()})
    proc = _CHILDREN.pop((name, recipe_name), None) or _spawn(name, recipe_name)
    try:
        _, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"_core.{name} [{recipe_name}] hung (> 60 s) in a subprocess")
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    failed = [ln for ln in lines if ln.startswith(("Failed:", "AssertionError", "E "))]
    tail = "\n".join(failed or lines[-8:])
    crashed = f" (killed by signal {-proc.returncode}: the interpreter crashed)"
    assert proc.returncode == 0 and "PanicException" not in stderr, (
        f"_core.{name} [{recipe_name}] in a subprocess: return code {proc.returncode}"
        f"{crashed if proc.returncode < 0 else ''}\n{tail}"
    )


def _missing(name: str) -> str | None:
    if name not in RUNTIME:
        return (
            f"_core.{name} is declared in _core.pyi but the compiled module has no such "
            "callable: update the stub (tests/test_stubs.py checks it)"
        )
    if name not in SPECS:
        return (
            f"no argument recipe for _core.{name}: add a Spec (valid arguments, output check, "
            "bad-argument recipes) to SPECS in tests/test_core_guard.py"
        )
    return None


def _cases() -> list[Any]:
    out = []
    for name in WALK:
        if name not in RUNTIME:
            out.append(pytest.param(name, None, id=f"{name}-STUB_ONLY"))
        elif name not in SPECS:
            out.append(pytest.param(name, None, id=f"{name}-NO_RECIPE"))
        else:
            out += [pytest.param(name, r, id=f"{name}-{r}") for r in SPECS[name].recipes]
    return out


# --------------------------------------------------------------------------------------------
# tests


@pytest.fixture(scope="module", autouse=True)
def _reap_children():
    """Kill the subprocesses of isolated cases that this run did not select."""
    yield
    for proc in _CHILDREN.values():
        proc.kill()
        proc.communicate()
    _CHILDREN.clear()


def test_every_callable_has_a_recipe():
    missing = [m for m in map(_missing, WALK) if m]
    assert not missing, "\n".join(missing)
    stale = sorted(set(SPECS) - RUNTIME)
    assert not stale, f"SPECS names callables that _core no longer has: {stale}"


@pytest.mark.parametrize("name", WALK)
def test_valid_call_succeeds(name):
    """Each callable's valid arguments match its signature and the call succeeds, well-formed."""
    if msg := _missing(name):
        pytest.fail(msg)
    spec = SPECS[name]
    out = _call(name, spec.base())
    assert not _has_nan(spec.fingerprint(out)), _summary(spec.fingerprint(out))
    spec.check(out, spec.base())
    _valid_output(name)  # the signature check


@pytest.mark.parametrize("prop", _properties())
def test_properties_readable(prop):
    cls, attr = prop.split(".")
    assert cls in INSTANCES, f"add a valid instance of _core.{cls} to INSTANCES"
    value = getattr(INSTANCES[cls](), attr)
    assert not _has_nan(value), f"_core.{prop} holds NaN: {_summary(value)}"


@pytest.mark.parametrize(("name", "recipe"), _cases())
def test_bad_arguments(name, recipe):
    if recipe is None:
        pytest.fail(_missing(name) or name)
    if SPECS[name].recipes[recipe].isolate or (name, recipe) in CRASHES:
        _run_isolated(name, recipe)
    else:
        run_case(name, recipe)
