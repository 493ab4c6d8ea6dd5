"""Fitting the VerSe L1 atlas to a left-out vertebra: accuracy over every fold, and speed
against the same alternation written with numpy + scipy's cKDTree.

For each of the 10 vertebrae: the atlas of the other 9 (``build_atlas``), fitted to the
left-out raw mesh (its own tessellation, ~20,000 vertices, its own pose):
- full surface, model only and with ``refine="rbf"``;
- half the surface (one side of a plane through the centroid, across each principal axis),
  and separately the vertebral body alone (the anterior 40 % of the vertebra along the
  patient's antero-posterior axis, LPS y: the body, in front of the canal), completed with
  ``complete`` from a rigid start on the 10 landmarks; the error over the whole true shape,
  the error of the part not observed on its own (mean distance of the unobserved true points
  to the completed surface), and the calibration of the result's uncertainty (fraction of
  vertices within 2 × ``FitResult.vertex_std`` of the true surface); and the body with the 10
  landmarks as constraints of the fit (``complete(..., landmarks=...)``: 7 of them lie on the
  arch, so this is not the body alone); the body alone again with the pose kept from the
  landmark start (``pose=None``), as the halves, with a pose prior about the landmark start
  (``pose_prior=(3, 2)``: 3° and 2 mm standard deviations), with ``fit``'s noise variance of
  1 mm² instead of ``complete``'s default (``complete_noise_variance``, 215–283 mm² here; 1 was
  the former default), and the mean shape placed by the
  landmarks for reference;
- the 10 landmarks alone (posterior mean).
Errors are mean symmetric surface distances (mm), by our BVH on both sides.

Speed (fold 0): ``sa.fit`` against a numpy/cKDTree implementation of the same objective —
nearest points both ways, weighted Procrustes, and the regularized least-squares update of
the mode weights — run for the same number of iterations, final distances printed side by
side. 2 cores.
"""

from __future__ import annotations

import os
import sys
import time
import warnings

import numpy as np
from _common import best_of, machine, report
from scipy.spatial import cKDTree

import shapeatlas as sa

DATA = os.environ.get(
    "SHAPEATLAS_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")
)
SUBJECTS = ["010", "013", "016", "018", "022", "023", "024", "026", "030", "041"]


def surface_distance(vertices, faces, target: sa.Mesh) -> float:
    a = target.closest_points(vertices).distance.mean()
    b = sa.Mesh(vertices, faces).closest_points(target.vertices).distance.mean()
    return 0.5 * (a + b)


#: the vertebral body: the anterior fraction of the vertebra along LPS y (antero-posterior)
BODY = 0.40


def vertebral_body(points: np.ndarray) -> np.ndarray:
    """(N,) bool: the points of the vertebral body (the anterior 40 % along LPS y)."""
    y = points[:, 1]
    return y < y.min() + BODY * np.ptp(y)


def unobserved_error(vertices, faces, unobserved) -> float:
    """Mean distance of the true points that were not observed to the completed surface."""
    return float(sa.Mesh(vertices, faces).closest_points(unobserved).distance.mean())


def numpy_fit(model: sa.ShapeModel, target_points, init: sa.SimilarityTransform, iterations: int):
    """The same alternation, the way it is written with numpy and cKDTree."""
    phi = model.basis * np.sqrt(model.variance)  # (3V, K)
    mu = model.mean.reshape(-1)
    k = phi.shape[1]
    tree_t = cKDTree(target_points)
    rot, scale, trans = init.rotation, init.scale, init.translation
    beta = np.zeros(k)
    for _ in range(iterations):
        x = (mu + phi @ beta).reshape(-1, 3)
        y = scale * x @ rot.T + trans
        # model -> target and target -> model nearest points
        _, j = tree_t.query(y)
        _, i = cKDTree(y).query(target_points)
        src = np.vstack([x, x[i]])
        dst = np.vstack([target_points[j], target_points])
        w = np.r_[np.ones(len(x)), np.full(len(i), len(x) / len(i))]
        # weighted Procrustes (Umeyama)
        ws = w / w.sum()
        cs, cd = ws @ src, ws @ dst
        h = ((src - cs) * ws[:, None]).T @ (dst - cd)
        u, s, vt = np.linalg.svd(h)
        dfix = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T))])
        rot = vt.T @ dfix @ u.T
        scale = float((s * np.diag(dfix)).sum() / (ws @ ((src - cs) ** 2).sum(axis=1)))
        trans = cd - scale * rot @ cs
        # regularized least squares for the mode weights, in model space
        q = (dst - trans) @ rot / scale
        rows = np.r_[np.arange(len(x)), i]
        a_rows = phi.reshape(-1, 3, k)[rows]  # (M, 3, K)
        res = q - mu.reshape(-1, 3)[rows]
        f = scale**2 * w
        a = np.einsum("m,mdk,mdl->kl", f, a_rows, a_rows) + np.eye(k)
        b = np.einsum("m,mdk,md->k", f, a_rows, res)
        beta = np.linalg.solve(a, b)
    x = (mu + phi @ beta).reshape(-1, 3)
    return scale * x @ rot.T + trans


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    print(machine())
    folder = os.path.join(DATA, "verse-l1-vertebrae")
    meshes = [os.path.join(folder, "raw", f"sub-verse{s}_segment_20.ply") for s in SUBJECTS]
    lms = [m[:-4] + ".json" for m in meshes]
    folds = range(len(SUBJECTS)) if "--quick" not in sys.argv else range(1)
    rows = []
    for i in folds:
        keep = [j for j in range(len(SUBJECTS)) if j != i]
        atlas = sa.build_atlas(
            [meshes[j] for j in keep],
            os.path.join(folder, "ref_20.ply"),
            os.path.join(folder, "ref_20.json"),
            [lms[j] for j in keep],
            progress=False,
        )
        raw = sa.io.read_mesh(meshes[i])
        target = sa.Mesh(raw.vertices, raw.faces)
        _, landmarks = sa.io.read_landmarks(lms[i])
        landmarks = np.asarray(landmarks)
        t = time.perf_counter()
        res = sa.fit(atlas, target)
        t_fit = time.perf_counter() - t
        full = surface_distance(res.model_vertices, atlas.faces, target)
        rbf = surface_distance(sa.fit(atlas, target, refine="rbf").vertices, atlas.faces, target)
        init = sa.procrustes(atlas.mean[atlas.landmark_vertices], landmarks, scaling=False)
        v = target.vertices
        c = v.mean(axis=0)
        _, _, vt = np.linalg.svd(v - c, full_matrices=False)
        halves, unseen, calib, halves_kept = [], [], [], []
        for axis in range(3):
            seen = (v - c) @ vt[axis] > 0
            r = sa.complete(atlas, v[seen], init=init)
            halves.append(surface_distance(r.vertices, atlas.faces, target))
            unseen.append(unobserved_error(r.vertices, atlas.faces, v[~seen]))
            d = target.closest_points(r.vertices).distance
            calib.append(float(np.mean(d < 2 * r.vertex_std)))
            # the same with the landmarks' pose kept (``pose=None``)
            r = sa.complete(atlas, v[seen], init=init, pose=None)
            halves_kept.append(surface_distance(r.vertices, atlas.faces, target))
        seen = vertebral_body(v)
        noise = sa.fitting.complete_noise_variance(atlas)
        r = sa.complete(atlas, v[seen], init=init)
        body = surface_distance(r.vertices, atlas.faces, target)
        body_unseen = unobserved_error(r.vertices, atlas.faces, v[~seen])
        # the same with the pose kept from the landmarks (``pose=None``): the body alone is
        # near-symmetric about its axis and, left to set the pose, turns the arch with it
        r = sa.complete(atlas, v[seen], init=init, pose=None)
        body_kept = surface_distance(r.vertices, atlas.faces, target)
        body_kept_unseen = unobserved_error(r.vertices, atlas.faces, v[~seen])
        # held near the landmarks' pose by a prior (3°, 2 mm), and with fit's noise variance
        r = sa.complete(atlas, v[seen], init=init, pose_prior=(3.0, 2.0))
        body_prior = surface_distance(r.vertices, atlas.faces, target)
        body_prior_unseen = unobserved_error(r.vertices, atlas.faces, v[~seen])
        r = sa.complete(atlas, v[seen], init=init, regularization=1.0)
        body_reg1 = surface_distance(r.vertices, atlas.faces, target)
        # the reference: the mean shape placed by the landmarks
        mean_placed = surface_distance(init.apply(atlas.mean.reshape(-1, 3)), atlas.faces, target)
        lv = atlas.landmark_vertices
        # the body and the 10 landmarks as constraints of the fit (7 of them are on the arch:
        # not the body alone, but what a surgeon with the exposed body and points digitized
        # on the arch has)
        r = sa.complete(atlas, v[seen], init=init, landmarks=(lv, landmarks))
        body_lm = surface_distance(r.vertices, atlas.faces, target)
        body_lm_unseen = unobserved_error(r.vertices, atlas.faces, v[~seen])
        to_model = sa.procrustes(landmarks, atlas.mean[lv], scaling=False)
        post = atlas.posterior(to_model.apply(landmarks), lv, noise_variance=4.0)
        lm_err = surface_distance(to_model.inverse().apply(post.mean), atlas.faces, target)
        rows.append(
            (SUBJECTS[i], full, rbf, *halves, float(np.mean(calib)), lm_err, t_fit)
            + (*unseen, body, body_unseen, body_lm, body_lm_unseen)
            + (body_kept, body_kept_unseen, mean_placed, *halves_kept)
            + (body_prior, body_prior_unseen, body_reg1)
        )
        print(
            f"fold {SUBJECTS[i]}: full {full:.3f} mm, rbf {rbf:.3f}, half {np.round(halves, 3)} "
            f"(unobserved part {np.round(unseen, 3)}), body alone {body:.3f} (unobserved part "
            f"{body_unseen:.3f}), body alone with the pose kept {body_kept:.3f} (unobserved "
            f"part {body_kept_unseen:.3f}; the mean placed by the landmarks {mean_placed:.3f}), "
            f"with the pose prior {body_prior:.3f} (unobserved part {body_prior_unseen:.3f}), "
            f"with noise variance 1 {body_reg1:.3f} (the default {noise:.0f} mm²), "
            f"body + landmarks {body_lm:.3f} (unobserved part "
            f"{body_lm_unseen:.3f}), calibration {np.mean(calib):.2f}, landmarks {lm_err:.3f}, fit "
            f"{t_fit:.3f} s ({res.iterations} iterations)",
            flush=True,
        )
        if i == folds[0]:
            pts = np.ascontiguousarray(target.vertices)
            t0 = sa.SimilarityTransform(np.eye(3), 1.0, pts.mean(axis=0) - atlas.mean.mean(axis=0))
            ours = sa.fit(atlas, pts, init=t0)
            # both sides in alternating rounds, best of each (this VM's speed drifts by tens
            # of per cent over seconds: alternating gives both the same conditions)
            t_ours = t_theirs = float("inf")
            for _ in range(6):
                t, _ = best_of(lambda a=atlas, p=pts, t0=t0: sa.fit(a, p, init=t0), 3)
                t_ours = min(t_ours, t)
                t, theirs_v = best_of(
                    lambda a=atlas, p=pts, t0=t0, n=ours.iterations: numpy_fit(a, p, t0, n), 1
                )
                t_theirs = min(t_theirs, t)
            report(
                f"fit, 5,000-vertex atlas to a {len(pts):,}-point target ({ours.iterations} "
                "iterations)",
                t_ours,
                t_theirs,
                "numpy + cKDTree alternation",
                ">= 10x",
            )
            print(
                f"  final distance: ours {surface_distance(ours.vertices, atlas.faces, target):.3f}"
                f" mm, numpy {surface_distance(theirs_v, atlas.faces, target):.3f} mm"
            )
    a = np.array([r[1:] for r in rows])
    print(
        f"mean over {len(rows)} folds: full {a[:, 0].mean():.3f} mm, rbf {a[:, 1].mean():.3f}, "
        f"half {a[:, 2:5].mean(axis=0).round(3)} (worst {a[:, 2:5].max():.3f}), calibration "
        f"{a[:, 5].mean():.2f} (lowest fold {a[:, 5].min():.2f}, highest {a[:, 5].max():.2f}), "
        f"landmarks {a[:, 6].mean():.3f}, fit {a[:, 7].mean():.3f} s"
    )
    print(
        f"  unobserved parts of the halves {a[:, 8:11].mean(axis=0).round(3)}; body alone "
        f"{a[:, 11].mean():.3f} (worst {a[:, 11].max():.3f}, {int((a[:, 11] > 1.5).sum())} "
        f"folds above 1.5), its unobserved part "
        f"{a[:, 12].mean():.3f}; body + landmarks {a[:, 13].mean():.3f} (worst "
        f"{a[:, 13].max():.3f}), its unobserved part {a[:, 14].mean():.3f}"
    )
    print(
        f"  body alone with the pose kept from the landmarks {a[:, 15].mean():.3f} (worst "
        f"{a[:, 15].max():.3f}), its unobserved part {a[:, 16].mean():.3f}; the mean shape "
        f"placed by the landmarks {a[:, 17].mean():.3f}; the halves with the pose kept "
        f"{a[:, 18:21].mean(axis=0).round(3)}"
    )
    print(
        f"  body alone with the pose prior (3°, 2 mm) {a[:, 21].mean():.3f} (worst "
        f"{a[:, 21].max():.3f}, {int((a[:, 21] > 1.5).sum())} folds above 1.5), its unobserved "
        f"part {a[:, 22].mean():.3f}; with noise variance 1 (fit's) {a[:, 23].mean():.3f} (worst "
        f"{a[:, 23].max():.3f})"
    )


if __name__ == "__main__":
    main()
