"""Automatic initialization of a proximal-femur model from calibrated X-ray images (Dong et
al. §IV): a geometric femur — a sphere for the head, a truncated cone for the neck, a cylinder
for the shaft — fitted to the images by an estimation-of-distribution algorithm with
partitioned sampling (shaft → neck → head, Algorithm 1), then the statistical model aligned to
it (the same primitives found on its mean shape → a similarity transform).

Observation model: each primitive's silhouette is computed analytically in every view (the
limb of a sphere is a circle, the limbs of a cylinder or a cone two generator lines), the
parts of it that lie inside another primitive (not on the union's surface) are dropped, and
every remaining sample scores how well the image's smoothed gradient across the silhouette
agrees with a bright (or dark) inside and a dark (bright) outside — the seed's
"interior/exterior" intensity model, summed over samples and views. Particles are re-drawn
from a kernel density estimate of the best ones (the seed's non-parametric density
estimation); the image is smoothed coarse to fine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import check_positive_int
from ._core import ShapeatlasError
from .model import ShapeModel, check_surface_model
from .procrustes import SimilarityTransform
from .xray import View

__all__ = [
    "FemurPrimitives",
    "femur_primitives",
    "initialize_from_primitives",
    "mean_shape_primitives",
]


@dataclass(frozen=True)
class FemurPrimitives:
    """The geometric femur: head sphere, neck (truncated cone from ``neck_base`` to the head
    centre) and shaft (cylinder), in world coordinates (mm).

    Attributes
    ----------
    head_centre : (3,) float64
    head_radius : float
    neck_base : (3,) float64
        The neck axis's point at the shaft (the neck axis runs from here to the head centre).
    neck_axis : (3,) float64
        Unit vector from the neck base towards the head centre.
    neck_radii : (2,) float64
        Neck radius at its base and at the head.
    shaft_point : (3,) float64
        The point of the shaft axis nearest the neck base.
    shaft_axis : (3,) float64
        Unit vector along the shaft, pointing distally (away from the head).
    shaft_radius : float
    score : float
        The observation score of the result (the mean edge agreement of its silhouette
        samples, in [0, 1]).
    history : list of float
        The best score of each generation, all stages in turn.
    """

    head_centre: NDArray[np.float64]
    head_radius: float
    neck_base: NDArray[np.float64]
    neck_axis: NDArray[np.float64]
    neck_radii: NDArray[np.float64]
    shaft_point: NDArray[np.float64]
    shaft_axis: NDArray[np.float64]
    shaft_radius: float
    score: float = 0.0
    history: list[float] = field(default_factory=list, compare=False)

    def __post_init__(self) -> None:
        for name in ("head_centre", "neck_base", "neck_axis", "shaft_point", "shaft_axis"):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != (3,) or not np.isfinite(a).all():
                raise ShapeatlasError(
                    f"Expected `{name}` to be 3 finite numbers, got {np.shape(getattr(self, name))}"
                )
            if name.endswith("_axis"):
                norm = float(np.linalg.norm(a))
                if not norm > 0:
                    raise ShapeatlasError(f"Expected `{name}` to be a nonzero vector")
                a = a / norm
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        radii = np.array(self.neck_radii, dtype=np.float64)
        if radii.shape != (2,) or not (np.isfinite(radii).all() and (radii > 0).all()):
            raise ShapeatlasError(f"Expected `neck_radii` to be 2 positive numbers, got {radii}")
        radii.setflags(write=False)
        object.__setattr__(self, "neck_radii", radii)
        for name in ("head_radius", "shaft_radius"):
            r = getattr(self, name)
            if isinstance(r, bool) or not isinstance(r, (int, float, np.integer, np.floating)):
                raise TypeError(f"Expected `{name}` to be a real number, got {type(r).__name__}")
            if not (math.isfinite(r) and r > 0):
                raise ShapeatlasError(f"Expected `{name}` to be positive and finite, got {r}")
            object.__setattr__(self, name, float(r))
        c = abs(float(self.neck_axis @ self.shaft_axis))
        if c > math.cos(math.radians(5.0)):
            raise ShapeatlasError(
                "Expected `neck_axis` and `shaft_axis` at an angle (they fix the femur's "
                f"frame), got {math.degrees(math.acos(min(c, 1.0))):.1f}° apart"
            )

    @property
    def neck_length(self) -> float:
        """Distance from the neck base to the head centre (mm)."""
        return float(np.linalg.norm(self.head_centre - self.neck_base))

    @property
    def neck_shaft_angle(self) -> float:
        """Angle between the neck axis and the distal shaft axis (degrees; ~125–135 in
        adults)."""
        c = float(np.clip(self.neck_axis @ self.shaft_axis, -1.0, 1.0))
        return math.degrees(math.acos(c))

    def transformed(self, transform: SimilarityTransform) -> FemurPrimitives:
        """The same primitives moved by a similarity transform (points mapped, axes rotated,
        radii scaled).

        Examples
        --------
        >>> import numpy as np
        >>> import shapeatlas as sa
        >>> g = sa.FemurPrimitives(np.zeros(3), 22.0, np.array([-40.0, 0, -20]),
        ...     np.array([0.87, 0, 0.5]), np.array([14.0, 13.0]), np.array([-40.0, 0, -20]),
        ...     np.array([0, 0, -1.0]), 13.0)
        >>> round(g.transformed(sa.SimilarityTransform(np.eye(3), 2.0, [0, 0, 5.0])).head_radius)
        44
        """
        if not isinstance(transform, SimilarityTransform) or transform.dim != 3:
            raise TypeError(
                f"Expected `transform` to be a 3D shapeatlas.SimilarityTransform, got "
                f"{type(transform).__name__}"
            )
        r, k = transform.rotation, transform.scale

        def pt(x: NDArray[np.float64]) -> NDArray[np.float64]:
            return transform.apply(np.asarray(x, dtype=np.float64)[None])[0]

        return FemurPrimitives(
            head_centre=pt(self.head_centre),
            head_radius=k * self.head_radius,
            neck_base=pt(self.neck_base),
            neck_axis=r @ self.neck_axis,
            neck_radii=k * np.asarray(self.neck_radii),
            shaft_point=pt(self.shaft_point),
            shaft_axis=r @ self.shaft_axis,
            shaft_radius=k * self.shaft_radius,
            score=self.score,
            history=list(self.history),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready values (lists and floats)."""
        return {
            "head_centre": self.head_centre.tolist(),
            "head_radius": self.head_radius,
            "neck_base": self.neck_base.tolist(),
            "neck_axis": self.neck_axis.tolist(),
            "neck_radii": self.neck_radii.tolist(),
            "neck_length": self.neck_length,
            "neck_shaft_angle": self.neck_shaft_angle,
            "shaft_point": self.shaft_point.tolist(),
            "shaft_axis": self.shaft_axis.tolist(),
            "shaft_radius": self.shaft_radius,
            "score": self.score,
        }


# ---------------------------------------------------------------------------------------------
# parameter vector (one row per particle):
#   0:3 shaft point c, 3:6 shaft direction d (unit), 6 shaft radius,
#   7:10 neck base j, 10:13 head centre h, 13 neck base radius, 14 neck top radius,
#   15 head radius
_C, _D, _RS, _J, _H, _RB, _RT, _RH = (
    slice(0, 3),
    slice(3, 6),
    6,
    slice(7, 10),
    slice(10, 13),
    13,
    14,
    15,
)
_NPAR = 16
_SHAFT_RUNS = 2  # independent searches for the shaft
_SHAFT_PRIOR = (9.0, 19.0)  # mm: the shaft radius drawn (an adult femur's: 11–17 mm)
_SHAFT_STEP = 2.0  # mm between shaft stations
_NECK_SPAN = (0.3, 0.62)  # the scored part of the neck, as fractions of its length
_N_NECK = 12
_N_HEAD = 48
_W_NECK = 100.0  # the neck's and the head's weights (about their silhouettes' length, px)
_W_HEAD = 180.0
_MAX_LENGTH = 4.0  # px: the most a limb sample weighs (its length in the image)
_BLEND = 3.0  # mm: samples this close inside another primitive are dropped too
_FAR = 1e9  # mm: the length of a tube that ends nowhere in view


class _ViewData:
    """One view's smoothed image gradients at each scale, normalized."""

    def __init__(self, image: NDArray[np.float64], view: View, sigmas: tuple[float, ...]):
        from scipy import ndimage

        self.view = view
        self.source = np.asarray(view.source, dtype=np.float64)
        self.grads: dict[float, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        img = np.asarray(image, dtype=np.float64)
        for s in sigmas:
            gy = ndimage.gaussian_filter(img, s, order=(1, 0))
            gx = ndimage.gaussian_filter(img, s, order=(0, 1))
            # edges count by their presence, not their strength: a strong edge that is not
            # bone (skin, a table, a phantom's box) must not outweigh the bone's own; the
            # scale is the image's typical gradient (noise and soft tissue)
            # (never below 2% of the strong edges: a noise-free image has no noise floor)
            mag = np.hypot(gx, gy)
            ref = max(3.0 * float(np.median(mag)), 0.02 * float(np.percentile(mag, 99)))
            if not ref > 0:
                raise ShapeatlasError("Expected `images` with some contrast, got a flat image")
            self.grads[s] = (np.ascontiguousarray(gx / ref), np.ascontiguousarray(gy / ref))

    def score(
        self,
        x: NDArray[np.float64],
        inner: NDArray[np.float64],
        keep: NDArray[np.bool_],
        sigma: float,
        sign: float,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-sample edge agreement (...,) in [0, 1] of limb points ``x (..., 3)``, and each
        sample's weight (its length in the image, px, capped; zero where not scored);
        ``inner (..., 3)`` is a point on the inside of each (its projection fixes the outward
        normal's side); ``keep`` masks the samples on the union's surface."""
        shape = x.shape[:-1]
        gx, gy = self.grads[sigma]
        v, w = _core.limb_agreement(
            self.view._core,
            gx,
            gy,
            np.ascontiguousarray(x.reshape(-1, 3)),
            np.ascontiguousarray(np.broadcast_to(inner, x.shape).reshape(-1, 3)),
            np.ascontiguousarray(np.broadcast_to(keep, shape).reshape(-1)),
            shape[-1],
            sign,
            _MAX_LENGTH,
        )
        return v.reshape(shape), w.reshape(shape)


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _perp_basis(d: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (..., 3) orthogonal to unit ``d`` and to each other."""
    a = np.where((np.abs(d[..., 0]) < 0.9)[..., None], np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    e1 = _unit(np.cross(d, a))
    return e1, np.cross(d, e1)


def _sphere_limb(h, r, s, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Limb points (P, k, 3) of spheres (centres h (P, 3), radii r (P,)) seen from s."""
    u = h - s
    dist = np.linalg.norm(u, axis=-1)
    u = u / dist[:, None]
    rr = np.minimum(r, 0.99 * dist)
    q = h - (rr * rr / dist)[:, None] * u
    rho = rr * np.sqrt(1.0 - (rr / dist) ** 2)
    e1, e2 = _perp_basis(u)
    a = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    ring = np.cos(a)[None, :, None] * e1[:, None, :] + np.sin(a)[None, :, None] * e2[:, None, :]
    return q[:, None, :] + rho[:, None, None] * ring, np.broadcast_to(h[:, None, :], ring.shape)


def _tube_limbs(a, d, t, r, s) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The two limb lines (P, 2, T, 3) of tubes with axis points a (P, 3), unit directions
    d (P, 3), stations t (P, T) and radii r (P, T), seen from s; and their axis points
    (:func:`_core.tube_limbs`)."""
    p, n = np.shape(t)
    limbs, axis = _core.tube_limbs(
        np.asarray(s, dtype=np.float64),
        np.ascontiguousarray(a, dtype=np.float64),
        np.ascontiguousarray(d, dtype=np.float64),
        np.ascontiguousarray(t, dtype=np.float64),
        np.ascontiguousarray(r, dtype=np.float64),
    )
    return limbs.reshape(p, 2, n, 3), axis.reshape(p, 2, n, 3)


def _inside_sphere(x, h, r):
    return np.linalg.norm(x - h, axis=-1) < r - _BLEND


def _inside_tube(x, a, d, length, r0, r1, margin: float = -_BLEND):
    """Whether x (P, ..., 3) lies inside the truncated cones from a (P, 3) along unit d (P, 3)
    over [0, length (P,)], radii r0 (P,) to r1 (P,), by more than ``-margin``
    (:func:`_core.inside_tubes`)."""
    p = len(a)
    flat = np.ascontiguousarray(x.reshape(-1, 3), dtype=np.float64)
    inside = _core.inside_tubes(
        flat,
        len(flat) // p,
        np.ascontiguousarray(a, dtype=np.float64),
        np.ascontiguousarray(d, dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(length, (p,)), dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(r0, (p,)), dtype=np.float64),
        np.ascontiguousarray(np.broadcast_to(r1, (p,)), dtype=np.float64),
        margin,
    )
    return inside.reshape(x.shape[:-1])


def _beside_shaft(x, X):
    """Whether the neck's samples x (P, ..., 3) of particles X are hidden by the shaft: the
    shaft ends one radius proximal of the neck's foot (the trochanter region), and samples
    within _BLEND of its surface below that end are dropped (the shaft as a tube from that
    end down, longer than anything in view)."""
    c, d, rs = X[:, _C], X[:, _D], X[:, _RS]
    j, h = X[:, _J], X[:, _H]
    foot = np.einsum("pk,pk->p", j - c, d)
    up = np.where(np.einsum("pk,pk->p", h - j, d) > 0, 1.0, -1.0)
    top = c + (foot + up * rs)[:, None] * d
    return _inside_tube(x, top, -up[:, None] * d, _FAR, rs, rs, _BLEND)


class _Scorer:
    def __init__(self, views: list[_ViewData], sign: float, extent: float):
        self.views = views
        self.sign = sign
        self.extent = extent

    def _shaft_line(self, X, vd: _ViewData, sigma: float) -> tuple[Any, Any]:
        """The shaft alone, before the neck is placed: the whole axis line through the field
        of view."""
        p = len(X)
        n = int(2 * self.extent / _SHAFT_STEP) + 1
        t = np.broadcast_to(np.linspace(-self.extent, self.extent, n), (p, n))
        return self._tube(X[:, _C], X[:, _D], t, X[:, _RS], None, vd, sigma)

    def _shaft_distal(self, X, vd: _ViewData, sigma: float) -> tuple[Any, Any]:
        """The shaft once the neck is placed: the half line distal of the neck's foot, from
        1.5 shaft radii below it, less what lies inside the neck."""
        c, d, rs = X[:, _C], X[:, _D], X[:, _RS]
        j, h = X[:, _J], X[:, _H]
        foot = np.einsum("pk,pk->p", j - c, d)
        a = c + foot[:, None] * d
        distal = np.where((np.einsum("pk,pk->p", h - j, d) > 0)[:, None], -d, d)
        n = int(self.extent / _SHAFT_STEP) + 1
        t = np.broadcast_to(np.linspace(0.0, self.extent, n), (len(X), n)) + 1.5 * rs[:, None]
        return self._tube(a, distal, t, rs, X, vd, sigma)

    def _tube(self, a, d, t, rs, neck_of, vd: _ViewData, sigma: float) -> tuple[Any, Any]:
        """Score the shaft's limbs (axis points a, directions d, stations t, radii rs), less
        the samples inside the neck of particles ``neck_of`` (None: no neck yet)."""
        r = np.broadcast_to(rs[:, None], t.shape)
        limb, axis = _tube_limbs(a, d, t, r, vd.source)
        keep = np.ones(limb.shape[:-1], dtype=bool)
        if neck_of is not None:
            j, h = neck_of[:, _J], neck_of[:, _H]
            nl = np.linalg.norm(h - j, axis=-1)
            keep &= ~_inside_tube(limb, j, _unit(h - j), nl, neck_of[:, _RB], neck_of[:, _RT])
        return vd.score(limb, axis, keep, sigma, self.sign)

    def _neck(self, X, vd: _ViewData, sigma: float, *, head: bool) -> tuple[Any, Any]:
        """The neck's limbs, less the samples inside the shaft and, with ``head``, inside the
        head sphere (not yet placed while the neck is sampled)."""
        j, h = X[:, _J], X[:, _H]
        v = h - j
        nl = np.linalg.norm(v, axis=-1)
        n = v / np.maximum(nl, 1e-9)[:, None]
        f = np.linspace(*_NECK_SPAN, _N_NECK)
        t = nl[:, None] * f[None, :]
        r = X[:, _RB][:, None] * (1 - f) + X[:, _RT][:, None] * f
        limb, axis = _tube_limbs(j, n, t, r, vd.source)
        keep = ~_beside_shaft(limb, X)
        if head:
            keep &= ~_inside_sphere(limb, h[:, None, None, :], X[:, _RH][:, None, None])
        return vd.score(limb, axis, keep, sigma, self.sign)

    def _head(self, X, vd: _ViewData, sigma: float) -> tuple[Any, Any]:
        j, h, rh = X[:, _J], X[:, _H], X[:, _RH]
        limb, centre = _sphere_limb(h, rh, vd.source, _N_HEAD)
        nl = np.linalg.norm(h - j, axis=-1)
        keep = ~_inside_tube(limb, j, _unit(h - j), nl, X[:, _RB], X[:, _RT])
        return vd.score(limb[:, None], centre[:, None], keep[:, None], sigma, self.sign)

    def __call__(self, X: NDArray[np.float64], stage: int, sigma: float) -> NDArray[np.float64]:
        """Score (P,) of particles at ``stage`` (0 shaft, 1 + neck, 2 + head).

        Each part scores in each view; once the shaft is found, a part's score is half the
        sum over the views and half their geometric mean (times their number): a 3D
        primitive is seen in every view, and one that explains one image's edges and none of
        the other's is not the bone."""
        parts: list[list[NDArray[np.float64]]] = [[], [], []]
        for vd in self.views:
            v, w = (self._shaft_line if stage == 0 else self._shaft_distal)(X, vd, sigma)
            s = v * w
            # a shaft is a pair of parallel edges: each station scores the geometric mean of
            # its two limbs (one strong edge and nothing opposite is not a bone)
            parts[0].append(2.0 * np.sqrt(s[:, 0] * s[:, 1]).sum(axis=1))
            if stage >= 1:
                # a pair of edges too; the neck and the head score their mean agreement
                # (times a fixed weight, about their length in pixels): a longer neck or a
                # larger head must not score more by its size alone
                v, w = self._neck(X, vd, sigma, head=stage >= 2)
                s = v * w
                pair = np.sqrt(s[:, 0] * s[:, 1]).sum(axis=1)
                parts[1].append(
                    _W_NECK * pair / np.maximum(np.sqrt(w[:, 0] * w[:, 1]).sum(axis=1), 1e-9)
                )
            if stage >= 2:
                v, w = self._head(X, vd, sigma)
                parts[2].append(
                    _W_HEAD * (v * w).sum(axis=(1, 2)) / np.maximum(w.sum(axis=(1, 2)), 1e-9)
                )
        total = np.zeros(len(X))
        for per_view in parts:
            if per_view:
                a = np.stack(per_view)
                if stage == 0:
                    # the shaft alone, from the prior: most draws miss a view, and the sum
                    # still ranks them (the geometric mean would be flat)
                    total += a.sum(axis=0)
                else:
                    # half the sum (it still ranks the draws that miss a view) and half the
                    # geometric mean (a part explained in one view only loses that half)
                    geo = len(a) * np.exp(np.log(np.maximum(a, 1e-9)).mean(axis=0))
                    total += 0.5 * (a.sum(axis=0) + geo)
        return total - self._penalty(X, stage)

    def mean_agreement(self, X: NDArray[np.float64], sigma: float) -> float:
        """The length-weighted mean agreement (in [0, 1]) of all the silhouette samples."""
        num = den = 0.0
        for vd in self.views:
            for v, w in (
                self._shaft_distal(X, vd, sigma),
                self._neck(X, vd, sigma, head=True),
                self._head(X, vd, sigma),
            ):
                num += float((v * w).sum())
                den += float(w.sum())
        return num / den if den > 0 else 0.0

    @staticmethod
    def _penalty(X: NDArray[np.float64], stage: int) -> NDArray[np.float64]:
        """The constraints between the parts (the graphical model's potentials), as a large
        penalty outside the anatomical ranges."""
        bad = (X[:, _RS] < 7.0) | (X[:, _RS] > 22.0)
        if stage >= 1:
            c, d = X[:, _C], X[:, _D]
            j, h = X[:, _J], X[:, _H]
            rel = j - c
            radial = np.linalg.norm(rel - np.einsum("pk,pk->p", rel, d)[:, None] * d, axis=-1)
            n = _unit(h - j)
            # the angle between the neck and the distal shaft axis: 105°–160°
            cos_prox = np.abs(np.einsum("pk,pk->p", n, d))
            nl = np.linalg.norm(h - j, axis=-1)
            bad |= radial > 0.6 * X[:, _RS]
            bad |= (cos_prox < math.cos(math.radians(75.0))) | (
                cos_prox > math.cos(math.radians(20.0))
            )
            bad |= (nl < 25.0) | (nl > 90.0)
            bad |= (nl < 2.5 * X[:, _RS]) | (nl > 5.5 * X[:, _RS])
            # anatomical proportions: neck length 2.5–5.5, neck radii 0.6–1.5, head radius
            # 1.2–2.5 shaft radii
            rs = X[:, _RS]
            for k in (_RB, _RT):
                bad |= (X[:, k] < 0.6 * rs) | (X[:, k] > 1.5 * rs)
        if stage >= 2:
            bad |= (X[:, _RH] < 1.05 * X[:, _RT]) | (X[:, _RH] < 1.2 * X[:, _RS])
            bad |= X[:, _RH] > 2.5 * X[:, _RS]
        return np.where(bad, 1e6, 0.0)


def _normalize(X: NDArray[np.float64]) -> NDArray[np.float64]:
    X = X.copy()
    X[:, _D] = _unit(X[:, _D])
    return X


def _eda(
    scorer: _Scorer,
    X: NDArray[np.float64],
    stage: int,
    sigma: float,
    cols: NDArray[np.int64],
    rng: np.random.Generator,
    n_generations: int,
    elite: float,
    history: list[float],
    floor: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Estimation of distribution on the columns ``cols`` of the particles ``X``: weight,
    keep the best, re-draw from their kernel density estimate (Gaussian kernels, Silverman's
    bandwidth on each parameter, never below ``floor``)."""
    n = len(X)
    best_x, best_s = X[0], -np.inf
    for _ in range(n_generations):
        s = scorer(X, stage, sigma)
        order = np.argsort(-s)
        if s[order[0]] > best_s:
            best_s, best_x = float(s[order[0]]), X[order[0]].copy()
        history.append(best_s)
        m = max(4, int(elite * n))
        top = X[order[:m]]
        w = s[order[:m]] - s[order[m - 1]] + 1e-9
        w /= w.sum()
        mean = w @ top[:, cols]
        std = np.sqrt(np.maximum(w @ (top[:, cols] - mean) ** 2, 0.0))
        bw = np.maximum(1.06 * std * m ** (-0.2), floor)
        pick = rng.choice(m, size=n - 1, p=w)
        new = top[pick].copy()
        new[:, cols] += rng.standard_normal((n - 1, len(cols))) * bw
        X = _normalize(np.vstack([best_x[None], new]))
        # the shaft point slides along its axis to the point nearest the previous best
        c, d = X[:, _C], X[:, _D]
        ref = best_x[_C]
        X[:, _C] = c - np.einsum("pk,pk->p", c - ref, d)[:, None] * d
    s = scorer(X, stage, sigma)
    i = int(np.argmax(s))
    history.append(float(max(s[i], best_s)))
    return X if s[i] >= best_s else np.vstack([best_x[None], X[1:]])


def _shaft_ends(scorer: _Scorer, x: NDArray[np.float64], sigma: float) -> tuple[float, float]:
    """Where the fitted shaft's edges stop along its axis (the axial coordinates, from the
    shaft point, of the longest run of stations whose two limbs both agree in the mean over
    the views): one end is the proximal end of the shaft, near the neck."""
    per_view = []
    for vd in scorer.views:
        v, w = scorer._shaft_line(x[None], vd, sigma)
        per_view.append(np.sqrt(v[0, 0] * v[0, 1]) * (w[0, 0] > 0) * (w[0, 1] > 0))
    station = np.mean(per_view, axis=0)
    t = np.linspace(-scorer.extent, scorer.extent, len(station))
    good = station > 0.3 * max(float(station.max()), 1e-9)
    best_len, best = 0, (0, len(t) - 1)
    start = None
    for i, g in enumerate(np.r_[good, False]):
        if g and start is None:
            start = i
        elif not g and start is not None:
            if i - start > best_len:
                best_len, best = i - start, (start, i - 1)
            start = None
    return float(t[best[0]]), float(t[best[1]])


def _sample_neck(
    X: NDArray[np.float64], rng: np.random.Generator, ends: tuple[float, float]
) -> NDArray[np.float64]:
    """Neck parameters for each particle from the prior given its shaft: the neck's foot
    from three shaft radii beyond to 2.5 inside either end of the shaft's edges (the head's
    side is not known yet), any azimuth, neck–shaft angle, length, radii."""
    p = len(X)
    c, d, rs = X[:, _C], X[:, _D], X[:, _RS]
    side = rng.random(p) < 0.5
    # (the medial edge leaves the shaft below the neck axis's foot: beyond the run's end too)
    inward = rng.uniform(-3.0, 2.5, p) * rs
    t = np.where(side, ends[1] - inward, ends[0] + inward)
    foot = c + t[:, None] * d
    # the proximal direction: out of the shaft at the end the foot is near
    prox = np.where(side[:, None], d, -d)
    e1, e2 = _perp_basis(d)
    psi = rng.uniform(0, 2 * np.pi, p)
    radial = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    ang = np.deg2rad(180.0 - rng.uniform(115.0, 145.0, p))  # from the proximal direction
    n = np.cos(ang)[:, None] * prox + np.sin(ang)[:, None] * radial
    j = foot + (rng.uniform(0.0, 0.4, p) * rs)[:, None] * radial
    length = rng.uniform(35.0, 70.0, p)
    X = X.copy()
    X[:, _J] = j
    X[:, _H] = j + length[:, None] * n
    X[:, _RB] = rs * rng.uniform(0.8, 1.3, p)
    X[:, _RT] = rs * rng.uniform(0.8, 1.3, p)
    return X


def femur_primitives(
    images: list[Any],
    views: list[View],
    *,
    n_particles: int = 400,
    n_generations: int = 25,
    polarity: str = "bright",
    seed: int | None = 0,
) -> FemurPrimitives:
    """Fit the geometric proximal femur (head sphere, neck cone, shaft cylinder) to calibrated
    X-ray images, with no initial guess (Dong et al. Algorithm 1).

    Parameters
    ----------
    images : list of (H, W) arrays
        One image per view (e.g. DRRs, or radiographs with bone ``polarity``).
    views : list of View
        Two or more calibrated views of the proximal femur (head, neck and shaft in every one).
    n_particles : int
        Particles per generation.
    n_generations : int
        Generations per stage (shaft, neck, head, then a joint refinement at fine scale).
    polarity : {"bright", "dark"}
        Bone brighter than its surroundings (a DRR, a radiograph as displayed) or darker (raw
        detector intensities).
    seed : int, optional
        Seed of the particles.

    Returns
    -------
    FemurPrimitives
        Head centre and radius, neck axis and radii, shaft axis and radius (world mm).

    Raises
    ------
    ValueError
        Fewer than two views, images and views of different counts or sizes, NaN pixels, a
        flat image.

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> femur = sa.synth.femur_scans(1, seed=3)[0][0]
    >>> ct = sa.synth.ct_phantom(femur, spacing=2.0, margin=30.0)
    >>> iso = femur.vertices.mean(axis=0)
    >>> views = [sa.View.from_c_arm(1000.0, 700.0, 1.2, (256, 256), primary_angle=a,
    ...                             isocenter=iso) for a in (0.0, 90.0)]
    >>> g = sa.femur_primitives([sa.drr(ct, v) for v in views], views, n_particles=200)
    >>> 110 < g.neck_shaft_angle < 145
    True
    """
    from .reconstruct import _image, _views, triangulate

    vs = _views(views)
    if len(vs) < 2:
        raise ShapeatlasError(
            f"Expected at least two `views` (one view does not fix the depth), got {len(vs)}"
        )
    if not isinstance(images, (list, tuple)) or len(images) != len(vs):
        raise ShapeatlasError(
            f"Expected one image per view in `images` ({len(vs)}), got "
            f"{len(images) if isinstance(images, (list, tuple)) else type(images).__name__}"
        )
    n_particles = check_positive_int(n_particles, "n_particles", minimum=20)
    n_generations = check_positive_int(n_generations, "n_generations")
    if polarity not in ("bright", "dark"):
        raise ShapeatlasError(f"Expected `polarity` to be 'bright' or 'dark', got {polarity!r}")
    imgs = [_image(im, f"images[{i}]", v) for i, (im, v) in enumerate(zip(images, vs, strict=True))]
    sigmas = (4.0, 2.0, 1.0)
    data = [_ViewData(im, v, sigmas) for im, v in zip(imgs, vs, strict=True)]
    rng = np.random.default_rng(seed)

    iso = triangulate([np.array([[(v.width - 1) / 2, (v.height - 1) / 2]]) for v in vs], vs)[0]
    # the field of view at the isocentre: the spread of the corner rays there
    fov = []
    for v in vs:
        corners = np.array([[0.0, 0.0], [v.width - 1.0, v.height - 1.0]])
        o, dirs = v.rays(corners)
        depth = np.linalg.norm(iso - v.source)
        fov.append(float(np.linalg.norm((o + depth * dirs)[0] - (o + depth * dirs)[1])))
    extent = 0.5 * min(fov) / math.sqrt(2.0)
    scorer = _Scorer(data, 1.0 if polarity == "bright" else -1.0, extent)
    history: list[float] = []

    # stage 0: the shaft, from the prior (uniform in the field of view, any direction), in
    # independent runs (the prior over a line in 3D is large, and strong straight edges that
    # are not bone are local optima): each a wide first draw, then the EDA; the best run's
    # population goes on
    n = n_particles
    shaft_cols = np.r_[0:7]
    mm = 0.5
    floor_s = np.array([mm, mm, mm, 0.005, 0.005, 0.005, 0.2])
    runs = []
    for _ in range(_SHAFT_RUNS):
        m = 4 * n
        X = np.zeros((m, _NPAR))
        X[:, _C] = iso + rng.uniform(-0.6, 0.6, (m, 3)) * extent
        X[:, _D] = _unit(rng.standard_normal((m, 3)))
        X[:, _RS] = rng.uniform(*_SHAFT_PRIOR, m)
        X = _eda(
            scorer,
            X,
            0,
            sigmas[0],
            shaft_cols,
            rng,
            max(1, n_generations // 3),
            0.05,
            history,
            floor_s,
        )
        X = X[np.argsort(-scorer(X, 0, sigmas[0]))[:n]]
        X = _eda(scorer, X, 0, sigmas[0], shaft_cols, rng, n_generations, 0.2, history, floor_s)
        X = _eda(
            scorer, X, 0, sigmas[1], shaft_cols, rng, n_generations // 2, 0.2, history, floor_s
        )
        runs.append((float(scorer(X, 0, sigmas[1]).max()), X))
    X = max(runs, key=lambda r: r[0])[1]

    # stage 1: the neck given the shaft, and the head given the neck (partitioned sampling:
    # each particle's neck drawn from the prior around its shaft, its head around its neck's
    # end), weighted by all three; the shaft keeps moving in a narrow kernel
    best = X[np.argmax(scorer(X, 0, sigmas[1]))]
    m = 3 * n
    X = _sample_neck(np.tile(best, (m, 1)), rng, _shaft_ends(scorer, best, sigmas[1]))
    X[:, _RH] = X[:, _RT] * rng.uniform(1.1, 2.0, m)
    cols = np.r_[0:16]
    floor = np.r_[floor_s, [mm] * 6, 0.2, 0.2, 0.2]
    X = _eda(scorer, X, 2, sigmas[0], cols, rng, n_generations, 0.1, history, floor)
    X = X[np.argsort(-scorer(X, 2, sigmas[0]))[:n]]
    X = _eda(scorer, X, 2, sigmas[1], cols, rng, n_generations, 0.2, history, floor)
    # joint refinement at the finest scale, narrow kernels
    X = _eda(scorer, X, 2, sigmas[2], cols, rng, n_generations, 0.2, history, floor / 5)

    s = scorer(X, 2, sigmas[2])
    b = X[int(np.argmax(s))]
    if not np.isfinite(s.max()) or s.max() <= 0:
        raise ShapeatlasError(
            "Expected `images` to show a femur (no edge agrees with any silhouette)"
        )
    c, d, j, h = b[_C], b[_D], b[_J], b[_H]
    if (h - j) @ d > 0:
        d = -d
    foot = c + ((j - c) @ d) * d
    return FemurPrimitives(
        head_centre=h.copy(),
        head_radius=float(b[_RH]),
        neck_base=j.copy(),
        neck_axis=_unit(h - j),
        neck_radii=np.array([b[_RB], b[_RT]]),
        shaft_point=foot,
        shaft_axis=d.copy(),
        shaft_radius=float(b[_RS]),
        score=scorer.mean_agreement(b[None], sigmas[2]),
        history=history,
    )


def initialize_from_primitives(
    model: ShapeModel,
    primitives: FemurPrimitives,
    *,
    model_primitives: FemurPrimitives | None = None,
    seed: int | None = 0,
) -> SimilarityTransform:
    """The similarity transform that aligns a femur model's mean shape with a geometric femur
    fitted to images (Dong et al. §IV.D).

    The model's own primitives are found on its mean shape (its silhouette masks in two
    synthetic views, fitted by :func:`femur_primitives`, so both sides are measured the same
    way) unless given. Both define a frame — origin at the head centre, the shaft axis and the
    offset (the perpendicular from the shaft axis to the head centre) spanning its x–y plane:
    the best-measured parts, where the neck's own axis is the least certain — and the scale is
    the seed's ratio
    ``(R_H + D_HC)_images / (R_H + D_HC)_model`` of head radius plus head-centre-to-shaft-axis
    distance.

    Parameters
    ----------
    model : ShapeModel
        A 3D surface model of the proximal femur (head, neck and shaft in its mean).
    primitives : FemurPrimitives
        From :func:`femur_primitives` on the patient's images.
    model_primitives : FemurPrimitives, optional
        The model's own (model coordinates), from :func:`mean_shape_primitives`; default:
        measured on its mean shape now.
    seed : int, optional
        Seed of the measurement on the mean shape.

    Returns
    -------
    SimilarityTransform
        Model → world, the ``init`` of :func:`reconstruct_from_xrays`.

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(6, seed=0, resolution=3.0)
    >>> model = sa.ShapeModel.build(pop.meshes)
    >>> mine = sa.FemurPrimitives(np.array([40.0, 8, 30]), 23.0, np.array([3.0, 0, 0]),
    ...     np.array([0.76, 0.16, 0.62]), np.array([14.0, 14.0]), np.zeros(3),
    ...     np.array([0, 0, -1.0]), 13.5)
    >>> moved = sa.SimilarityTransform(np.eye(3), 1.1, [5.0, -20.0, 12.0])
    >>> init = sa.initialize_from_primitives(model, mine.transformed(moved),
    ...                                      model_primitives=mine)
    >>> round(init.scale, 6), np.round(init.translation, 6).tolist()
    (1.1, [5.0, -20.0, 12.0])

    With ``model_primitives`` left out, the model's own are measured on its mean
    (:func:`mean_shape_primitives`, ~15 s: measure them once for many patients).
    """
    check_surface_model(model)
    if not isinstance(primitives, FemurPrimitives):
        raise TypeError(
            f"Expected `primitives` to be a shapeatlas.FemurPrimitives, got "
            f"{type(primitives).__name__}"
        )
    mp = model_primitives if model_primitives is not None else _model_primitives(model, seed)
    if not isinstance(mp, FemurPrimitives):
        raise TypeError(
            f"Expected `model_primitives` to be a shapeatlas.FemurPrimitives, got "
            f"{type(mp).__name__}"
        )

    def offset(g: FemurPrimitives) -> NDArray[np.float64]:
        # from the shaft axis to the head centre, perpendicular to the axis
        rel = g.head_centre - g.shaft_point
        return rel - (rel @ g.shaft_axis) * g.shaft_axis

    def frame(g: FemurPrimitives) -> NDArray[np.float64]:
        # the best-measured parts: the shaft axis and the head centre (the neck's own axis,
        # a short cone, is the least certain of the fit)
        y = g.shaft_axis
        x = offset(g)
        n = float(np.linalg.norm(x))
        if not n > 1e-6 * max(g.head_radius, 1.0):
            raise ShapeatlasError(
                "Expected the head centre off the shaft axis in `primitives` and "
                "`model_primitives` (the offset fixes the femur's frame)"
            )
        x = x / n
        return np.stack([x, y, np.cross(x, y)], axis=1)

    def reach(g: FemurPrimitives) -> float:
        return g.head_radius + float(np.linalg.norm(offset(g)))

    rot = frame(primitives) @ frame(mp).T
    scale = reach(primitives) / reach(mp)
    t = primitives.head_centre - scale * rot @ mp.head_centre
    return SimilarityTransform(rot, scale, t)


def mean_shape_primitives(model: ShapeModel, *, seed: int | None = 0) -> FemurPrimitives:
    """The geometric femur of a femur model's mean shape, in model coordinates: measure it
    once and pass it as ``model_primitives`` to :func:`initialize_from_primitives` for every
    patient.

    A CT phantom of the mean (in air), two DRRs of it 90° apart, through
    :func:`femur_primitives` (measured the way a patient's are), then refined by least-squares
    sphere and cylinder fits to the mean surface's head and shaft (the regions the image fit
    found). About as long as one :func:`femur_primitives` call.

    Parameters
    ----------
    model : ShapeModel
        A 3D surface model of the proximal femur (head, neck and shaft in its mean).
    seed : int, optional
        Seed of the image fit.

    Returns
    -------
    FemurPrimitives

    Examples
    --------
    >>> import numpy as np
    >>> import shapeatlas as sa
    >>> pop = sa.synth.femur_population(6, seed=0, resolution=3.0)
    >>> model = sa.ShapeModel.build(pop.meshes)
    >>> g = sa.mean_shape_primitives(model)
    >>> bool(20 < g.head_radius < 27 and 110 < g.neck_shaft_angle < 140)
    True
    """
    check_surface_model(model)
    return _model_primitives(model, seed)


def _model_primitives(model: ShapeModel, seed: int | None) -> FemurPrimitives:
    from .mesh import Mesh
    from .synth import ct_phantom
    from .xray import drr

    v = model.mean.reshape(-1, 3)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    size = float(np.max(v.max(axis=0) - v.min(axis=0)))
    # the whole bone in a 256² image with a margin: pixel size on the detector
    px = 1.25 * size / 256 * (1000.0 / 700.0)
    views = [
        View.from_c_arm(1000.0, 700.0, px, (256, 256), primary_angle=a, isocenter=centre)
        for a in (0.0, 90.0)
    ]
    # the bone alone (air around it): no box edges to mistake for bone
    ct = ct_phantom(
        Mesh(v, model.faces), spacing=max(0.5, size / 200.0), margin=5.0, tissue_hu=-1000.0
    )
    g = femur_primitives([drr(ct, w) for w in views], views, seed=seed)
    return _refine_on_surface(g, v)


def _fit_sphere(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Least-squares sphere (algebraic: ``|x|² = 2 c·x + k``) through points (n, 3)."""
    a = np.c_[2.0 * x, np.ones(len(x))]
    sol, *_ = np.linalg.lstsq(a, (x * x).sum(axis=1), rcond=None)
    c = sol[:3]
    return c, float(np.sqrt(max(sol[3] + c @ c, 0.0)))


def _refine_on_surface(g: FemurPrimitives, v: NDArray[np.float64]) -> FemurPrimitives:
    """Sphere and cylinder fits to the mean shape's own head and shaft regions (the regions
    found by the image fit ``g``): the model's primitives measured on its surface."""
    h, rh, d = g.head_centre, g.head_radius, g.shaft_axis
    for _ in range(3):
        rel = v - h
        dist = np.linalg.norm(rel, axis=1)
        # the cap away from the neck, near the sphere
        cap = (np.abs(dist - rh) < 0.25 * rh) & (rel @ g.neck_axis > -0.2 * rh)
        if cap.sum() < 20:
            break
        h, rh = _fit_sphere(v[cap])
    c, rs = g.shaft_point, g.shaft_radius
    for _ in range(3):
        rel = v - c
        t = rel @ d
        radial = np.linalg.norm(rel - t[:, None] * d, axis=1)
        # below the trochanters and above the distal end
        region = (t > 2.5 * rs) & (t < 0.75 * t.max()) & (radial < 1.6 * rs)
        if region.sum() < 20:
            break
        x = v[region]
        mid = x.mean(axis=0)
        d_new = np.linalg.svd(x - mid, full_matrices=False)[2][0]
        d = d_new if d_new @ d > 0 else -d_new
        rel = x - mid
        rs = float(np.linalg.norm(rel - (rel @ d)[:, None] * d, axis=1).mean())
        # the shaft point: the axis's point nearest the neck base
        c = mid + ((g.neck_base - mid) @ d) * d
    return FemurPrimitives(
        head_centre=h,
        head_radius=rh,
        neck_base=g.neck_base,
        neck_axis=_unit(h - g.neck_base),
        neck_radii=g.neck_radii,
        shaft_point=c,
        shaft_axis=d,
        shaft_radius=rs,
        score=g.score,
        history=g.history,
    )
