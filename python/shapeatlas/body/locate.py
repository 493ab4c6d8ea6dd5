"""Position specification (seed 001 §3.3): a laser spot found in RGB frames by frame
differencing and a colour threshold, carried through the depth image onto the fitted body and
named by the nearest anatomical reference point."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .._checks import as_array, check_real
from .._core import ShapeatlasError
from ..mesh import Mesh, as_mesh
from .depth_camera import DepthCamera
from .fit import BodyFit
from .skeleton import SMPL_SIZES, Skeleton, smpl_landmarks

__all__ = ["Location", "Spot", "detect_spots", "locate", "references"]


@dataclass(frozen=True)
class Spot:
    """A laser spot found in a frame.

    Attributes
    ----------
    frame : int
        Index of the frame.
    pixel : (2,) float64
        Sub-pixel ``(row, col)`` of the spot: the centroid of the brightening, weighted by it.
    strength : float
        The largest brightening of the red channel (same units as the frames).
    size : int
        Pixels in the spot.
    """

    frame: int
    pixel: NDArray[np.float64]
    strength: float
    size: int


@dataclass(frozen=True)
class Location:
    """A laser spot located on the fitted body.

    Attributes
    ----------
    spot : Spot
    sensor_point : (3,) float64
        The spot's 3D point from the depth image (sensor/world frame).
    point : (3,) float64
        Its closest point on the fitted body's surface.
    reference : str
        The nearest named reference point (joint or landmark).
    offset : (3,) float64
        ``point − reference`` in the body's own axes (left, up, forward; see
        :meth:`Skeleton.body_frame`).
    distance : float
        ``|point − reference|``.
    """

    spot: Spot
    sensor_point: NDArray[np.float64]
    point: NDArray[np.float64]
    reference: str
    offset: NDArray[np.float64]
    distance: float


def _frames(frames: Sequence[Any], shape: tuple[int, int] | None) -> list[NDArray[np.float64]]:
    out = []
    for i, f in enumerate(frames):
        a = np.asarray(f)
        if a.ndim != 3 or a.shape[2] < 3:
            raise ShapeatlasError(
                f"Expected `frames[{i}]` to be an RGB image (H, W, 3), got shape {a.shape}"
            )
        if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise TypeError(f"Expected `frames[{i}]` to hold numbers, got {a.dtype}")
        if shape is None:
            shape = a.shape[:2]
        if a.shape[:2] != shape:
            raise ShapeatlasError(
                f"Expected `frames[{i}]` to have the size {shape} of the first frame, "
                f"got {a.shape[:2]}"
            )
        af = a[..., :3].astype(np.float64)
        if not np.isfinite(af).all():
            raise ShapeatlasError(f"Expected `frames[{i}]` to hold finite values")
        out.append(af)
    return out


def detect_spots(
    frames: Sequence[Any],
    *,
    threshold: float = 40.0,
    redness: float = 40.0,
    shape: tuple[int, int] | None = None,
) -> list[Spot | None]:
    """The laser spot of each frame, by background subtraction against the previous frame.

    A pixel belongs to a spot when its red channel rose by more than ``threshold`` since the
    previous frame and it is red (``r − max(g, b) > redness``); the largest connected group
    of such pixels is the spot, its centroid weighted by the rise. Frame 0 (no previous frame)
    and frames where nothing qualifies give ``None``.

    Parameters
    ----------
    frames : sequence of (H, W, 3) arrays
        RGB frames (uint8 0–255, or floats on the same scale as the thresholds).
    threshold, redness : float
        In the frames' units.
    shape : (H, W), optional
        The size every frame must have (default: the first frame's).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> before = np.zeros((40, 60, 3), dtype=np.uint8)
    >>> after = before.copy()
    >>> after[10:13, 20:23, 0] = 255
    >>> spots = sa.body.detect_spots([before, after])
    >>> spots[0] is None, [round(float(c), 3) for c in spots[1].pixel]
    (True, [11.0, 21.0])
    """
    if len(frames) < 2:
        raise ShapeatlasError(
            f"Expected `frames` to hold at least 2 frames (a spot is found against the previous "
            f"one), got {len(frames)}"
        )
    thr = check_real(threshold, "threshold")
    red = check_real(redness, "redness")
    fs = _frames(frames, shape)
    out: list[Spot | None] = [None]
    for k in range(1, len(fs)):
        cur, prev = fs[k], fs[k - 1]
        rise = cur[..., 0] - prev[..., 0]
        mask = (rise > thr) & (cur[..., 0] - np.maximum(cur[..., 1], cur[..., 2]) > red)
        if not mask.any():
            out.append(None)
            continue
        labels, n = ndimage.label(mask)
        sizes = ndimage.sum(mask, labels, index=np.arange(1, n + 1))
        best = int(np.argmax(sizes)) + 1
        rows, cols = np.nonzero(labels == best)
        w = rise[rows, cols]
        pixel = np.array([(rows * w).sum(), (cols * w).sum()]) / w.sum()
        out.append(Spot(k, pixel, float(w.max()), len(rows)))
    return out


def references(fitted: BodyFit | Any) -> dict[str, NDArray[np.float64]]:
    """The named reference points of a fitted body (a :class:`BodyFit`, or a mesh with the
    SMPL topology): its skeleton's joints and, for the SMPL topology, the 20 surface
    landmarks of :func:`smpl_landmarks` (``name → (3,)``)."""
    surface, skeleton = _body(fitted)
    refs = {n: j.copy() for n, j in zip(skeleton.names, skeleton.joints, strict=True)}
    if len(surface.vertices) in SMPL_SIZES:
        refs.update(smpl_landmarks(surface))
    return refs


def _body(fitted: BodyFit | Any) -> tuple[Mesh, Skeleton]:
    """The surface and skeleton of a fit, or of a mesh with the SMPL topology."""
    if isinstance(fitted, BodyFit):
        return fitted.mesh, fitted.skeleton
    m = as_mesh(fitted, "fitted")
    return m, Skeleton.smpl(m)


_default_references = references


def _depth_at(depth: NDArray[np.float64], pixel: NDArray[np.float64], window: int) -> float:
    r, c = (int(round(x)) for x in pixel)
    h = window // 2
    patch = depth[max(r - h, 0) : r + h + 1, max(c - h, 0) : c + h + 1]
    ok = patch[np.isfinite(patch) & (patch > 0)]
    return float(np.median(ok)) if len(ok) else float("nan")


def locate(
    frames: Sequence[Any],
    depth: Any,
    camera: DepthCamera,
    fitted: BodyFit | Any,
    references: Mapping[str, Any] | None = None,
    *,
    threshold: float = 40.0,
    redness: float = 40.0,
    window: int = 5,
) -> list[Location | None]:
    """Locate the laser spots of ``frames`` on the fitted body (seed 001 §3.3).

    For each frame: the spot (:func:`detect_spots`) → its depth (the median of the valid
    depths in a ``window`` × ``window`` patch, robust to the sensor's noise and holes) → the
    3D point on the ray through the spot's sub-pixel centre (sensor frame; the body was
    fitted in the same frame) → the closest point on the fitted surface → the nearest
    reference point and the offset from it in the body's axes.

    Parameters
    ----------
    frames : sequence of (H, W, 3) arrays
        RGB frames of the camera, ``(H, W)`` = ``camera.shape``.
    depth : (H, W) array_like
        The depth image registered to the frames (NaN: no measurement).
    camera : DepthCamera
    fitted : BodyFit, or a mesh with the SMPL topology
        The body fitted to this camera's scan (:func:`shapeatlas.body.fit`), or its saved
        surface.
    references : mapping name → (3,), optional
        Default :func:`references` of ``fitted`` (joints and SMPL landmarks).
    threshold, redness : float
        As :func:`detect_spots`.
    window : int
        Odd size of the depth patch.

    Returns
    -------
    list of Location or None
        One per frame; ``None`` where no spot was found (frame 0 always), or where the depth
        image has no measurement around the spot.
    """
    if not isinstance(camera, DepthCamera):
        raise TypeError(f"Expected `camera` to be a DepthCamera, got {type(camera).__name__}")
    surface, skeleton = _body(fitted)
    d = as_array(depth, "depth", finite=False)
    if d.shape != camera.shape:
        raise ShapeatlasError(f"Expected `depth` to have shape {camera.shape}, got {d.shape}")
    if not (np.isfinite(d) & (d > 0)).any():
        raise ShapeatlasError("Expected `depth` to hold some valid (finite, positive) depths")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ShapeatlasError(f"Expected `window` to be a positive int, got {window!r}")
    refs = _default_references(fitted) if references is None else dict(references)
    if not refs:
        raise ShapeatlasError("Expected `references` to name at least one point")
    names = list(refs)
    ref_pts = np.stack([as_array(refs[n], f"references[{n!r}]").reshape(3) for n in names])
    frame = skeleton.body_frame() if "hip_center" in skeleton.names else np.eye(3)
    spots = detect_spots(frames, threshold=threshold, redness=redness, shape=camera.shape)
    out: list[Location | None] = []
    for spot in spots:
        if spot is None:
            out.append(None)
            continue
        z = _depth_at(d, spot.pixel, int(window))
        if not np.isfinite(z):
            out.append(None)
            continue
        ray = camera.directions([spot.pixel[0]], [spot.pixel[1]])[0]
        p_sensor = camera.centre + z * ray
        p = surface.closest_points(p_sensor[None]).points[0]
        dist = np.linalg.norm(ref_pts - p, axis=1)
        k = int(np.argmin(dist))
        out.append(
            Location(spot, p_sensor, p, names[k], frame.T @ (p - ref_pts[k]), float(dist[k]))
        )
    return out
