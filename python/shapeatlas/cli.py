"""The ``shapeatlas`` command line."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["main"]


def _write_json_atomic(path: str, obj: Any) -> None:
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=2)
        f.write("\n")
    os.replace(tmp, path)


def cmd_demo(args: argparse.Namespace) -> int:
    """Synthetic femurs → shape model → report (PNG + JSON) in ``--out``."""
    from . import ShapeModel, synth
    from .plots import plot_modes

    out = args.out
    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()
    pop = synth.femur_population(args.n, seed=args.seed, resolution=args.resolution)
    t_pop = time.perf_counter() - t0
    print(
        f"generated {len(pop)} synthetic proximal femurs ({pop.vertices.shape[1]} vertices, "
        f"{pop.faces.shape[0]} faces, in correspondence) in {t_pop:.1f} s"
    )
    t0 = time.perf_counter()
    model = ShapeModel.build(pop.meshes)
    t_model = time.perf_counter() - t0
    ratio = model.explained_variance_ratio
    cum = np.cumsum(ratio)
    print(f"built {model!r} in {t_model:.2f} s ({model.method})")
    print("explained variance by mode:")
    for i in range(min(8, model.n_modes)):
        print(f"  mode {i + 1:2d}: {100 * ratio[i]:6.2f}%   cumulative {100 * cum[i]:6.2f}%")
    # leave-nothing-out reconstruction error with the first modes, as a sanity figure
    errs = {}
    for k in (1, 3, 5):
        if k <= model.n_modes:
            m = model.truncate(k)
            rec = m.reconstruct(pop.vertices)
            errs[str(k)] = float(np.linalg.norm(rec - pop.vertices, axis=2).mean())
    png = plot_modes(model, os.path.join(out, "modes.png"), n_modes=3)
    metrics = {
        "n_shapes": len(pop),
        "n_vertices": int(pop.vertices.shape[1]),
        "n_faces": int(pop.faces.shape[0]),
        "seed": args.seed,
        "n_modes": model.n_modes,
        "method": model.method,
        "explained_variance_ratio": [float(r) for r in ratio],
        "cumulative_explained_variance": [float(c) for c in cum],
        "mode_std_mm": [float(s) for s in model.std],
        "mean_vertex_error_mm_by_modes": errs,
        "parameters": {k: [float(x) for x in v] for k, v in pop.parameters.items()},
        "timing_s": {"population": t_pop, "model": t_model},
    }
    _write_json_atomic(os.path.join(out, "metrics.json"), metrics)
    model.mesh().export(os.path.join(out, "mean.ply"))
    print(f"wrote {png}, {os.path.join(out, 'metrics.json')}, {os.path.join(out, 'mean.ply')}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``shapeatlas`` command."""
    p = argparse.ArgumentParser(
        prog="shapeatlas",
        description="Statistical shape atlases and deformable registration of anatomy.",
    )
    from . import __version__

    p.add_argument("--version", action="version", version=f"shapeatlas {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="build a shape model of synthetic femurs and write a report")
    d.add_argument("--out", default="demo-output", help="output folder (default: demo-output)")
    d.add_argument("-n", "--n", type=int, default=30, help="number of femurs (default: 30)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    d.add_argument(
        "--resolution", type=float, default=2.0, help="template grid spacing in mm (default: 2)"
    )
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shapeatlas`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError) as exc:
        print(f"shapeatlas {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
