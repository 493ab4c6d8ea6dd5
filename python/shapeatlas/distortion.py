"""C-arm image distortion (seed 000, "C-arm Distortion"; issue 14 §3): bivariate Bernstein
polynomial distortion fields fitted to the beads of a calibration phantom, undistortion of
images and points, and a statistical model of the fields over the C-arm's poses (PCA of the
coefficient vectors) that recovers a new pose's whole field from a few beads.

A field maps pixel coordinates ``(u, v)`` (u = column, v = row, as :meth:`View.project`
gives them) of the ideal (pinhole) image to those of the distorted one:
``(u_d, v_d) = Σᵢⱼ cᵢⱼ Bᵢ(ũ) Bⱼ(ṽ)``, ``Bᵢ`` the Bernstein polynomials of degree ``n`` and
``ũ, ṽ`` the coordinates scaled to ``[0, 1]`` over the image (clamped to it, the seed's
TrimToBox). A :class:`Distortion` holds that map and the reverse one, fitted separately by
least squares to the same bead correspondences.

The maths is small dense least squares on (n + 1)² coefficients, and sampling a field over an
image is two small matrix products (the tensor-product basis), so numpy is its home.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from math import comb
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from ._checks import as_array, as_points, check_positive_int, check_real
from ._core import ShapeatlasError

__all__ = [
    "Distortion",
    "DistortionModel",
    "detect_beads",
    "match_beads",
]


def _bernstein(t: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """(len(t), n + 1) the Bernstein basis of degree ``n`` at ``t`` (clamped to [0, 1])."""
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0)[:, None]
    i = np.arange(n + 1)
    c = np.array([comb(n, k) for k in i], dtype=np.float64)
    return c * t**i * (1.0 - t) ** (n - i)


def _check_shape(shape: Any) -> tuple[int, int]:
    if not (isinstance(shape, (tuple, list)) and len(shape) == 2):
        raise ShapeatlasError(f"Expected `shape` to be (height, width), got {shape!r}")
    h, w = (check_positive_int(x, "shape", minimum=2) for x in shape)
    return h, w


class Distortion:
    """A C-arm image distortion: the Bernstein polynomial maps ideal → distorted pixels and
    back, over an image of ``shape = (height, width)``. Immutable.

    Build one with :meth:`fit` (bead correspondences), :meth:`calibrate` (a phantom image),
    or :meth:`DistortionModel.recover` (a few beads and a model of the C-arm).

    Parameters
    ----------
    forward, inverse : (n + 1, n + 1, 2) array_like
        Coefficients ``c[i, j]`` (pixels) of the ideal → distorted and distorted → ideal maps
        (``i`` along u, ``j`` along v).
    shape : (height, width)

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> g = np.stack(np.meshgrid(np.linspace(0, 255, 12), np.linspace(0, 255, 12)), -1)
    >>> ideal = g.reshape(-1, 2)
    >>> distorted = ideal + 1e-4 * (ideal - 128) ** 2
    >>> d = sa.Distortion.fit(ideal, distorted, (256, 256), degree=3)
    >>> float(np.abs(d.distort_points(ideal) - distorted).max()) < 1e-9
    True
    """

    __slots__ = ("_forward", "_inverse", "_shape", "_rms")

    def __init__(self, forward: Any, inverse: Any, shape: Any, rms: float = float("nan")) -> None:
        f, b = as_array(forward, "forward"), as_array(inverse, "inverse")
        if f.ndim != 3 or f.shape[0] != f.shape[1] or f.shape[2] != 2 or f.shape[0] < 2:
            raise ShapeatlasError(
                f"Expected `forward` to have shape (n + 1, n + 1, 2), n >= 1, got {f.shape}"
            )
        if b.shape != f.shape:
            raise ShapeatlasError(f"Expected `inverse` to have shape {f.shape}, got {b.shape}")
        self._shape = _check_shape(shape)
        self._forward, self._inverse = f.copy(), b.copy()
        for a in (self._forward, self._inverse):
            a.setflags(write=False)
        self._rms = float(rms)

    def __reduce__(self) -> Any:
        return (Distortion, (self._forward, self._inverse, self._shape, self._rms))

    def __repr__(self) -> str:
        h, w = self._shape
        return f"Distortion(degree={self.degree}, shape=({h}, {w}))"

    # ------------------------------------------------------------------ properties

    @property
    def degree(self) -> int:
        """Degree ``n`` of the Bernstein polynomials."""
        return self._forward.shape[0] - 1

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the images."""
        return self._shape

    @property
    def forward(self) -> NDArray[np.float64]:
        """(n + 1, n + 1, 2) coefficients of the ideal → distorted map (pixels)."""
        return self._forward

    @property
    def inverse(self) -> NDArray[np.float64]:
        """(n + 1, n + 1, 2) coefficients of the distorted → ideal map (pixels)."""
        return self._inverse

    @property
    def rms(self) -> float:
        """RMS residual (pixels) of the forward map at the beads it was fitted to (NaN when
        it was not fitted)."""
        return self._rms

    def vector(self) -> NDArray[np.float64]:
        """The coefficients as one vector ``(2 · 2 (n + 1)²,)``: forward then inverse (what
        :class:`DistortionModel` models)."""
        return np.concatenate([self._forward.ravel(), self._inverse.ravel()])

    @classmethod
    def from_vector(cls, vector: Any, shape: Any, degree: int) -> Distortion:
        """The distortion of :meth:`vector`'s layout."""
        n = check_positive_int(degree, "degree") + 1
        v = as_array(vector, "vector").reshape(-1)
        if v.shape != (4 * n * n,):
            raise ShapeatlasError(
                f"Expected `vector` to have {4 * n * n} values (degree {n - 1}), got {v.size}"
            )
        half = 2 * n * n
        return cls(v[:half].reshape(n, n, 2), v[half:].reshape(n, n, 2), shape)

    # ------------------------------------------------------------------ fitting

    def _basis(self, uv: NDArray[np.float64]) -> NDArray[np.float64]:
        return _design(uv, self._shape, self.degree)

    @classmethod
    def fit(cls, ideal: Any, distorted: Any, shape: Any, degree: int = 5) -> Distortion:
        """Fit both maps to bead correspondences by least squares.

        Parameters
        ----------
        ideal : (N, 2) array_like
            Where the beads would be without distortion (the phantom's known grid projected
            by the view), pixels ``(u, v)``.
        distorted : (N, 2) array_like
            Where they are in the image (:func:`detect_beads`).
        shape : (height, width)
        degree : int
            Of the Bernstein polynomials (1–10); needs ``N >= (degree + 1)²`` beads spread
            over the image.

        Raises
        ------
        ValueError
            Naming ``ideal`` for too few beads, or beads that do not determine the
            polynomial (all on a line, a corner only).
        """
        n = check_positive_int(degree, "degree")
        if n > 10:
            raise ShapeatlasError(f"Expected `degree` in [1, 10], got {n}")
        hw = _check_shape(shape)
        p = as_points(ideal, "ideal", dim=2)
        q = as_points(distorted, "distorted", dim=2, n=p.shape[0])
        need = (n + 1) ** 2
        if len(p) < need:
            raise ShapeatlasError(
                f"Expected `ideal` to hold at least {need} beads for degree {n}, got {len(p)} "
                "(lower `degree`, or detect more beads)"
            )
        fwd, rms = _lstsq(_design(p, hw, n), q, "ideal", n)
        inv, _ = _lstsq(_design(q, hw, n), p, "distorted", n)
        return cls(fwd, inv, hw, rms)

    @classmethod
    def calibrate(
        cls,
        image: Any,
        expected: Any,
        *,
        degree: int = 5,
        polarity: str = "dark",
        max_distance: float | None = None,
    ) -> Distortion:
        """Detect the beads of a phantom image, match them to where they are expected, and
        fit the distortion.

        Parameters
        ----------
        image : (H, W) array_like
            The phantom's image.
        expected : (M, 2) array_like
            The beads' ideal positions (pixels ``(u, v)``).
        degree : int
        polarity : {"dark", "bright"}
            Beads darker (raw detector intensities, radio-opaque beads) or brighter than the
            background.
        max_distance : float, optional
            Pixels; matches farther apart are dropped (default: 0.4 × the smallest spacing of
            the expected beads).

        Raises
        ------
        ValueError
            Naming ``image`` when fewer beads than the degree needs are detected and matched.
        """
        img = as_array(image, "image")
        if img.ndim != 2:
            raise ShapeatlasError(f"Expected `image` to have shape (H, W), got {img.shape}")
        exp = as_points(expected, "expected", dim=2)
        found = detect_beads(img, polarity=polarity)
        i, j = match_beads(found, exp, max_distance=max_distance)
        need = (int(degree) + 1) ** 2
        if len(i) < need:
            raise ShapeatlasError(
                f"Expected `image` to show at least {need} of the {len(exp)} beads for degree "
                f"{degree}, got {len(found)} detected and {len(i)} matched"
            )
        return cls.fit(exp[j], found[i], img.shape, degree)

    # ------------------------------------------------------------------ evaluation

    def distort_points(self, ideal: Any) -> NDArray[np.float64]:
        """(N, 2) distorted pixels of ideal pixels ``(u, v)`` (e.g. of :meth:`View.project`)."""
        p = as_points(ideal, "ideal", dim=2, min_points=0)
        return self._basis(p) @ self._forward.reshape(-1, 2)

    def undistort_points(self, distorted: Any) -> NDArray[np.float64]:
        """(N, 2) ideal pixels of distorted ones (e.g. detected in the image)."""
        p = as_points(distorted, "distorted", dim=2, min_points=0)
        return self._basis(p) @ self._inverse.reshape(-1, 2)

    def _grid_map(self, coef: NDArray[np.float64]) -> NDArray[np.float64]:
        """(H, W, 2) the map sampled at every pixel: the tensor-product basis makes it two
        small matrix products."""
        h, w = self._shape
        n = self.degree
        bu = _bernstein(np.arange(w) / (w - 1), n)  # (W, n+1)
        bv = _bernstein(np.arange(h) / (h - 1), n)  # (H, n+1)
        return np.einsum("vj,ijc,ui->vuc", bv, coef, bu)

    def displacement(self) -> NDArray[np.float64]:
        """(H, W, 2) the distortion vector map: distorted − ideal at every ideal pixel."""
        h, w = self._shape
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        return self._grid_map(self._forward) - np.stack([u, v], axis=-1)

    def _resample(self, image: Any, coef: NDArray[np.float64], order: int) -> NDArray[Any]:
        img = as_array(image, "image", finite=False)
        if img.shape != self._shape:
            raise ShapeatlasError(f"Expected `image` to have shape {self._shape}, got {img.shape}")
        m = self._grid_map(coef)
        out = ndimage.map_coordinates(
            img, [m[..., 1], m[..., 0]], order=order, mode="constant", cval=np.nan
        )
        return out.astype(
            np.asarray(image).dtype if np.asarray(image).dtype.kind == "f" else np.float64
        )

    def undistort(self, image: Any, order: int = 1) -> NDArray[Any]:
        """The image corrected to the ideal (pinhole) geometry: each pixel takes the value at
        its distorted position (interpolation of ``order`` 0–5; NaN outside the image)."""
        return self._resample(image, self._forward, order)

    def distort(self, image: Any, order: int = 1) -> NDArray[Any]:
        """An ideal image (a DRR) as this C-arm would show it."""
        return self._resample(image, self._inverse, order)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (:meth:`from_dict` reads them back)."""
        return {
            "shape": list(self._shape),
            "degree": self.degree,
            "forward": self._forward.tolist(),
            "inverse": self._inverse.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Distortion:
        """The distortion of :meth:`to_dict`."""
        missing = [k for k in ("shape", "forward", "inverse") if k not in d]
        if missing:
            raise ShapeatlasError(f"Expected the keys {missing} in the distortion, got {sorted(d)}")
        return cls(d["forward"], d["inverse"], tuple(d["shape"]))


def _design(uv: NDArray[np.float64], shape: tuple[int, int], n: int) -> NDArray[np.float64]:
    """(N, (n + 1)²) the tensor-product Bernstein basis at pixels ``uv``, column ``i (n+1) + j``."""
    h, w = shape
    bu = _bernstein(uv[:, 0] / (w - 1), n)
    bv = _bernstein(uv[:, 1] / (h - 1), n)
    return (bu[:, :, None] * bv[:, None, :]).reshape(len(uv), -1)


def _lstsq(
    a: NDArray[np.float64], b: NDArray[np.float64], name: str, n: int
) -> tuple[NDArray[np.float64], float]:
    coef, _, rank, sv = np.linalg.lstsq(a, b, rcond=None)
    if rank < a.shape[1] or sv[-1] < 1e-10 * sv[0]:
        raise ShapeatlasError(
            f"Expected `{name}` to spread over the image enough to determine a degree-{n} "
            f"polynomial, got rank {rank} of {a.shape[1]} (beads on a line or in one corner)"
        )
    rms = float(np.sqrt(np.mean(np.sum((a @ coef - b) ** 2, axis=1))))
    return np.asarray(coef, dtype=np.float64).reshape(n + 1, n + 1, 2), rms


def detect_beads(
    image: Any, *, polarity: str = "dark", sigma: float = 1.0, threshold: float = 0.5
) -> NDArray[np.float64]:
    """(N, 2) sub-pixel centroids ``(u, v)`` of the beads of a phantom image.

    The image is smoothed (Gaussian, ``sigma`` pixels), its contrast against the background
    (the median) taken with ``polarity``, and the connected regions above ``threshold`` × the
    strongest contrast are the beads; each centroid is weighted by the contrast.

    Parameters
    ----------
    image : (H, W) array_like
    polarity : {"dark", "bright"}
    sigma : float
    threshold : float
        Fraction in (0, 1) of the strongest contrast.

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> from shapeatlas.distortion import detect_beads
    >>> beads = sa.synth.bead_grid((128, 128), n=4)
    >>> found = detect_beads(sa.synth.bead_phantom_image(beads, (128, 128), noise=0.0))
    >>> len(found), bool(np.abs(np.sort(found, axis=0) - np.sort(beads, axis=0)).max() < 0.1)
    (16, True)
    """
    img = as_array(image, "image")
    if img.ndim != 2:
        raise ShapeatlasError(f"Expected `image` to have shape (H, W), got {img.shape}")
    if polarity not in ("dark", "bright"):
        raise ShapeatlasError(f"Expected `polarity` to be 'dark' or 'bright', got {polarity!r}")
    s = check_real(sigma, "sigma")
    t = check_real(threshold, "threshold")
    if not 0 < t < 1:
        raise ShapeatlasError(f"Expected `threshold` in (0, 1), got {threshold}")
    smooth = ndimage.gaussian_filter(img, s) if s > 0 else img
    contrast = np.median(smooth) - smooth if polarity == "dark" else smooth - np.median(smooth)
    top = float(contrast.max())
    if not top > 0:
        return np.zeros((0, 2))
    mask = contrast > t * top
    labels, n = ndimage.label(mask)
    if n == 0:
        return np.zeros((0, 2))
    idx = np.arange(1, n + 1)
    w = np.where(mask, contrast, 0.0)
    total = ndimage.sum(w, labels, idx)
    v, u = np.indices(img.shape, dtype=np.float64)
    cu = ndimage.sum(w * u, labels, idx) / total
    cv = ndimage.sum(w * v, labels, idx) / total
    return np.stack([cu, cv], axis=1)


def match_beads(
    detected: Any, expected: Any, *, max_distance: float | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pairs of detected and expected beads: the assignment of least total distance
    (Hungarian), pairs farther than ``max_distance`` dropped.

    Returns
    -------
    (detected index (K,), expected index (K,))

    Examples
    --------
    >>> import numpy as np
    >>> from shapeatlas.distortion import match_beads
    >>> expected = np.array([[10.0, 10.0], [50.0, 10.0], [10.0, 50.0]])
    >>> detected = expected[[2, 0, 1]] + 0.3
    >>> i, j = match_beads(detected, expected)
    >>> i.tolist(), j.tolist()
    ([0, 1, 2], [2, 0, 1])
    """
    d = as_points(detected, "detected", dim=2, min_points=0)
    e = as_points(expected, "expected", dim=2)
    if max_distance is None:
        if len(e) < 2:
            raise ShapeatlasError("Expected `max_distance` with fewer than 2 expected beads")
        from scipy.spatial import cKDTree

        spacing = float(cKDTree(e).query(e, k=2)[0][:, 1].min())
        md = 0.4 * spacing
    else:
        md = check_real(max_distance, "max_distance")
    if len(d) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    cost = np.linalg.norm(d[:, None, :] - e[None, :, :], axis=2)
    big = 1e6 * (md + 1.0)
    i, j = linear_sum_assignment(np.where(cost <= md, cost, big))
    ok = cost[i, j] <= md
    return i[ok].astype(np.int64), j[ok].astype(np.int64)


@dataclass(frozen=True, eq=False)
class DistortionModel:
    """A statistical model of a C-arm's distortion over its poses: the mean and principal
    modes of the coefficient vectors (:meth:`Distortion.vector`) of distortions calibrated at
    many poses (the seed: 120 images, one every 3° along the propeller axis; three modes hold
    99 % of the variation).

    Attributes
    ----------
    mean : (P,) float64
    basis : (P, K) float64
        Orthonormal modes.
    variances : (K,) float64
    shape : (height, width)
    degree : int
    """

    mean: NDArray[np.float64]
    basis: NDArray[np.float64]
    variances: NDArray[np.float64]
    shape: tuple[int, int]
    degree: int

    @classmethod
    def build(
        cls, distortions: Sequence[Distortion], n_modes: int | None = None
    ) -> DistortionModel:
        """PCA of the distortions' coefficient vectors (same shape and degree), keeping
        ``n_modes`` modes (default: those holding 99.9 % of the variance)."""
        ds = list(distortions)
        if len(ds) < 2:
            raise ShapeatlasError(f"Expected `distortions` to hold at least 2, got {len(ds)}")
        for k, d in enumerate(ds):
            if not isinstance(d, Distortion):
                raise TypeError(
                    f"Expected `distortions[{k}]` to be a Distortion, got {type(d).__name__}"
                )
            if d.shape != ds[0].shape or d.degree != ds[0].degree:
                raise ShapeatlasError(
                    f"Expected `distortions[{k}]` to have shape {ds[0].shape} and degree "
                    f"{ds[0].degree} like the first, got {d.shape} and {d.degree}"
                )
        x = np.stack([d.vector() for d in ds])
        mean = x.mean(axis=0)
        _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
        var = s**2 / (len(ds) - 1)
        if n_modes is None:
            frac = np.cumsum(var) / max(var.sum(), 1e-300)
            k = int(np.searchsorted(frac, 0.999) + 1)
        else:
            k = check_positive_int(n_modes, "n_modes")
        k = min(k, len(var))
        return cls(mean, vt[:k].T.copy(), var[:k].copy(), ds[0].shape, ds[0].degree)

    @property
    def explained(self) -> NDArray[np.float64]:
        """(K,) cumulative fraction of the kept variance per mode (of the kept modes)."""
        return np.cumsum(self.variances) / self.variances.sum()

    def instance(self, beta: Any) -> Distortion:
        """The distortion of standardized mode weights ``beta (K,)``."""
        b = as_array(beta, "beta").reshape(-1)
        if b.shape != self.variances.shape:
            raise ShapeatlasError(
                f"Expected `beta` to have shape {self.variances.shape}, got {b.shape}"
            )
        v = self.mean + self.basis @ (np.sqrt(self.variances) * b)
        return Distortion.from_vector(v, self.shape, self.degree)

    def recover(self, ideal: Any, distorted: Any, *, noise: float = 0.1) -> Distortion:
        """The whole distortion of a new pose from a few beads: the mode weights that best
        explain ``distorted ≈ forward(ideal)`` under the model's Gaussian prior (MAP, bead
        noise ``noise`` pixels), in closed form.

        Parameters
        ----------
        ideal, distorted : (M, 2) array_like
            A few bead correspondences (pixels ``(u, v)``); a handful suffices for three modes.
        noise : float
            Standard deviation of the bead positions, pixels.
        """
        p = as_points(ideal, "ideal", dim=2)
        q = as_points(distorted, "distorted", dim=2, n=p.shape[0])
        sd = check_real(noise, "noise")
        if not sd > 0:
            raise ShapeatlasError(f"Expected `noise` to be positive, got {noise}")
        n = self.degree + 1
        a = _design(p, self.shape, self.degree)  # (M, n²)
        half = 2 * n * n
        # forward part of mean and modes, as (n², 2) blocks
        mean_f = self.mean[:half].reshape(n * n, 2)
        modes_f = self.basis[:half].reshape(n * n, 2, -1) * np.sqrt(self.variances)
        # residual r = q - A mean_f = Σ_k β_k A modes_f[:, :, k]
        r = (q - a @ mean_f).ravel()
        g = np.einsum("mp,pck->mck", a, modes_f).reshape(-1, len(self.variances))
        lhs = g.T @ g / sd**2 + np.eye(len(self.variances))
        beta = np.linalg.solve(lhs, g.T @ r / sd**2)
        return self.instance(beta)
