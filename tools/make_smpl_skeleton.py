"""Generate ``python/shapeatlas/body/smpl_skeleton.json``: the Kinect-v1-like skeleton (20
joints) and named surface landmarks of the SMPL template topology, as vertex indices.

Each joint is the centroid of a ring of vertices: the vertices of one limb (or of the torso)
within a thin slab across it, found once on the SMPL male template in its T-pose (y up, x to
the body's left, z forward, metres). Any mesh with SMPL topology (the female template, a fitted
or posed body) then has its joints at the same rings. Landmarks are single vertices (the most
prominent vertex of a small region), as the anatomical reference points of seed 001.

Run: ``python tools/make_smpl_skeleton.py HUMAN_MAN_OBJ`` with the SMPL male template of
``../shared/data/body-templates-odedstein/human/``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parents[1] / "python" / "shapeatlas" / "body" / "smpl_skeleton.json"


def faces_digest(faces: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(faces, dtype="<i4").tobytes()).hexdigest()[:16]


def main(path: str) -> None:
    m = trimesh.load(path, process=False)
    v = np.asarray(m.vertices)
    x, y, z = v.T
    # the legs part at about y = 0.72 (the inner thighs reach x = 0 above it)
    crotch = 0.72

    def slab(axis: int, at: float, keep: np.ndarray, half: float = 0.012) -> list[int]:
        sel = np.nonzero(keep & (np.abs(v[:, axis] - at) < half))[0]
        assert len(sel) >= 6, (axis, at, len(sel))
        return sorted(int(i) for i in sel)

    arm = lambda s: (s * x > 0.15) & (y > 1.25)  # noqa: E731
    leg = lambda s: (s * x > 0.005) & (y < crotch)  # noqa: E731
    torso = np.abs(x) < 0.2
    rings: dict[str, list[int]] = {}
    parents: dict[str, str | None] = {}
    rings["hip_center"] = slab(1, crotch + 0.18, torso)
    parents["hip_center"] = None
    rings["spine"] = slab(1, crotch + 0.40, torso)
    parents["spine"] = "hip_center"
    rings["shoulder_center"] = slab(1, 1.42, np.abs(x) < 0.09)
    parents["shoulder_center"] = "spine"
    rings["head"] = slab(1, 1.66, np.abs(x) < 0.12)
    parents["head"] = "shoulder_center"
    for side, s in (("left", 1.0), ("right", -1.0)):
        for name, at, parent in (
            ("shoulder", 0.20, "shoulder_center"),
            ("elbow", 0.46, "shoulder"),
            ("wrist", 0.71, "elbow"),
            ("hand", 0.80, "wrist"),
        ):
            rings[f"{name}_{side}"] = slab(0, s * at, arm(s))
            parents[f"{name}_{side}"] = (
                parent if parent == "shoulder_center" else f"{parent}_{side}"
            )
        for name, at, parent in (
            ("hip", crotch - 0.02, "hip_center"),
            ("knee", 0.49, "hip"),
            ("ankle", 0.085, "knee"),
        ):
            rings[f"{name}_{side}"] = slab(1, at, leg(s))
            parents[f"{name}_{side}"] = parent if parent == "hip_center" else f"{parent}_{side}"
        foot = leg(s) & (y < 0.05) & (z > 0.06)
        rings[f"foot_{side}"] = sorted(int(i) for i in np.nonzero(foot)[0])
        parents[f"foot_{side}"] = f"ankle_{side}"

    def most(region: np.ndarray, score: np.ndarray) -> int:
        idx = np.nonzero(region)[0]
        return int(idx[np.argmax(score[idx])])

    head = (y > 1.5) & (np.abs(x) < 0.1)
    landmarks = {
        "nose": most(head & (np.abs(x) < 0.01), z),
        "chin": most(head & (np.abs(x) < 0.01) & (y < 1.58) & (y > 1.53), z),
        "sternal_notch": most((np.abs(x) < 0.01) & (np.abs(y - 1.45) < 0.02), z),
        "xiphoid": most((np.abs(x) < 0.01) & (np.abs(y - 1.22) < 0.01), z),
        "navel": most((np.abs(x) < 0.01) & (np.abs(y - (crotch + 0.35)) < 0.02), -np.abs(z - 0.1)),
        "pubis": most((np.abs(x) < 0.01) & (np.abs(y - (crotch + 0.1)) < 0.02), z),
        "c7": most((np.abs(x) < 0.01) & (np.abs(y - 1.5) < 0.02), -z),
        "sacrum": most((np.abs(x) < 0.01) & (np.abs(y - (crotch + 0.2)) < 0.02), -z),
    }
    for side, s in (("left", 1.0), ("right", -1.0)):
        landmarks[f"nipple_{side}"] = most(
            (s * x > 0.06) & (s * x < 0.14) & (np.abs(y - 1.3) < 0.04), z
        )
        landmarks[f"patella_{side}"] = most(leg(s) & (np.abs(y - 0.5) < 0.03), z)
        landmarks[f"acromion_{side}"] = most(arm(s) & (np.abs(s * x - 0.2) < 0.02), y)
        landmarks[f"olecranon_{side}"] = most(arm(s) & (np.abs(s * x - 0.46) < 0.02), -z)
        landmarks[f"heel_{side}"] = most(leg(s) & (y < 0.06), -z)
        landmarks[f"iliac_crest_{side}"] = most(
            (s * x > 0.0) & (np.abs(y - (crotch + 0.3)) < 0.02), s * x
        )
    out = {
        "description": "Kinect-v1-like skeleton and anatomical landmarks of the SMPL template "
        "topology (6,890 vertices), as vertex indices; made by tools/make_smpl_skeleton.py "
        "on the SMPL male template (y up, x to the body's left, z forward)",
        "n_vertices": int(len(v)),
        "faces_sha256": faces_digest(np.asarray(m.faces)),
        "joints": [{"name": n, "parent": parents[n], "vertices": rings[n]} for n in rings],
        "landmarks": landmarks,
    }
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}: {len(rings)} joints, {len(landmarks)} landmarks")
    for n, r in rings.items():
        print(n, len(r), v[r].mean(axis=0).round(3))


if __name__ == "__main__":
    main(sys.argv[1])
