"""Smoke test of the installed wheel (run from outside the source tree, no Rust toolchain on
PATH): the extension loads, and a model is built, saved, loaded, fitted and rendered."""

import os
import shutil
import subprocess
import tempfile
from importlib.resources import files

import numpy as np

import shapeatlas as sa

assert shutil.which("cargo") is None, "cargo is on PATH: this is not a toolchain-free check"
root = os.environ.get("SHAPEATLAS_ROOT", "")
source_tree = os.path.join(root, "python")
assert root and not sa.__file__.startswith(source_tree), f"imported from {sa.__file__}"
assert "site-packages" in sa.__file__, f"not the installed wheel: {sa.__file__}"
pop = sa.synth.femur_population(8, seed=3)
model = sa.ShapeModel.build(pop.meshes)
with tempfile.TemporaryDirectory() as tmp:
    path = os.path.join(tmp, "model.h5")
    model.save(path)
    back = sa.ShapeModel.load(path)
    np.testing.assert_allclose(back.mean, model.mean)
    out = subprocess.run(
        ["shapeatlas", "info", path], capture_output=True, text=True, check=True
    ).stdout
    assert "modes" in out, out
fit = sa.fit(model, pop.vertices[2])
d = float(np.linalg.norm(fit.vertices - pop.vertices[2], axis=1).mean())
assert d < 0.5, d
view = sa.View.from_c_arm(1000.0, 600.0, 1.0, (32, 32))
vol = sa.voxelize(model.mesh(), shape=(40, 40, 80), spacing=2.0, origin=(-40.0, -40.0, -80.0))
img = sa.drr(vol, view)
assert img.shape == (32, 32) and img.max() > 0
# the package data files are in the wheel
for name in ("smpl_skeleton.json", "smpl_coarse.npz"):
    assert files("shapeatlas.body").joinpath(name).is_file(), f"{name} is not in the wheel"
print(f"wheel OK: shapeatlas {sa.__version__} from {os.path.dirname(sa.__file__)}")
