"""Bodies seen by depth cameras (seed 001, issue 12): a pinhole depth camera, its depth images
and point clouds, and a Kinect-like sensor noise model.

The depth image is rendered in Rust (``shapeatlas::body::render_depth``) by z-buffer
rasterization, which gives exactly the first hit of the ray through each pixel centre of a
pinhole camera (its depth along the optical axis), in parallel over bands of rows.

The skeleton, skinning, template fitting and position specification of issue 12 are not
built yet.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .._checks import as_array, check_positive_int, check_real
from .._core import ShapeatlasError
from ..mesh import Mesh, MeshLike, as_mesh

__all__ = ["DepthCamera", "merge_scans", "scan_mesh"]


def _pose(pose: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotation and centre of a ``(4, 4)`` camera-to-world transform."""
    p = np.eye(4) if pose is None else as_array(pose, "pose")
    if p.shape != (4, 4):
        raise ShapeatlasError(f"Expected `pose` to have shape (4, 4), got {p.shape}")
    r = np.ascontiguousarray(p[:3, :3])
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ShapeatlasError(
            "Expected `pose` to hold a rotation (orthonormal, det +1) in its upper-left 3 x 3, "
            f"got det {np.linalg.det(r):.6g}"
        )
    if not np.allclose(p[3], [0, 0, 0, 1]):
        raise ShapeatlasError(f"Expected the last row of `pose` to be [0, 0, 0, 1], got {p[3]}")
    return r, np.ascontiguousarray(p[:3, 3])


class DepthCamera:
    """A pinhole depth camera (OpenCV convention: it looks along its ``+z``, image ``x`` to the
    right and ``y`` down; the centre of pixel ``(row 0, column 0)`` is ``(u, v) = (0, 0)``).

    Parameters
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels.
    width, height : int
        Image size in pixels.
    pose : (4, 4) array_like, optional
        Camera-to-world transform: its rotation's columns are the camera's axes in the world,
        its translation the camera centre (default: the identity).

    Examples
    --------
    >>> import numpy as np, trimesh
    >>> import shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=0.3)
    >>> cam = sa.DepthCamera.looking_at(eye=(0, 0, 2), target=(0, 0, 0))
    >>> depth = cam.render(ball)
    >>> round(float(np.nanmin(depth)), 2)
    1.7
    """

    __slots__ = ("_fx", "_fy", "_cx", "_cy", "_width", "_height", "_rotation", "_centre")

    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        pose: Any = None,
    ) -> None:
        for name, f in (("fx", fx), ("fy", fy)):
            if not check_real(f, name) > 0:
                raise ShapeatlasError(f"Expected `{name}` to be a positive focal length, got {f}")
        self._fx, self._fy = float(fx), float(fy)
        self._cx, self._cy = check_real(cx, "cx"), check_real(cy, "cy")
        self._width = check_positive_int(width, "width")
        self._height = check_positive_int(height, "height")
        self._rotation, self._centre = _pose(pose)
        for a in (self._rotation, self._centre):
            a.setflags(write=False)

    @classmethod
    def kinect(cls, pose: Any = None) -> DepthCamera:
        """A Kinect-v1-like camera: 640 × 480, focal length 525 px."""
        return cls(525.0, 525.0, 319.5, 239.5, 640, 480, pose)

    @classmethod
    def looking_at(
        cls,
        eye: Any,
        target: Any,
        up: Any = (0.0, 1.0, 0.0),
        *,
        fx: float = 525.0,
        fy: float | None = None,
        width: int = 640,
        height: int = 480,
    ) -> DepthCamera:
        """A camera at ``eye`` looking at ``target``, image "up" towards ``up`` (3,)."""
        e, t, u = (
            as_array(x, n).reshape(-1) for x, n in ((eye, "eye"), (target, "target"), (up, "up"))
        )
        z = t - e
        if not np.linalg.norm(z) > 0:
            raise ShapeatlasError("Expected `target` to differ from `eye`")
        z = z / np.linalg.norm(z)
        x = np.cross(z, -u)  # image y runs down: "up" is -y
        if not np.linalg.norm(x) > 1e-9:
            raise ShapeatlasError("Expected `up` not to be parallel to the viewing direction")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        pose = np.eye(4)
        pose[:3, :3] = np.stack([x, y, z], axis=1)
        pose[:3, 3] = e
        return cls(
            fx, fx if fy is None else fy, (width - 1) / 2, (height - 1) / 2, width, height, pose
        )

    def __reduce__(self) -> Any:
        return (
            DepthCamera,
            (self._fx, self._fy, self._cx, self._cy, self._width, self._height, self.pose),
        )

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` of the images."""
        return (self._height, self._width)

    @property
    def intrinsics(self) -> NDArray[np.float64]:
        """(3, 3) the camera matrix ``K``."""
        return np.array([[self._fx, 0, self._cx], [0, self._fy, self._cy], [0, 0, 1.0]])

    @property
    def pose(self) -> NDArray[np.float64]:
        """(4, 4) camera-to-world transform."""
        p = np.eye(4)
        p[:3, :3], p[:3, 3] = self._rotation, self._centre
        return p

    @property
    def centre(self) -> NDArray[np.float64]:
        """(3,) the camera centre in the world."""
        return self._centre

    def directions(self, rows: Any = None, cols: Any = None) -> NDArray[np.float64]:
        """(N, 3) world directions of the rays through pixel centres ``(rows, cols)`` (all
        pixels, row-major, by default), scaled so that their camera ``z`` is 1: a point at
        depth ``z`` is ``centre + z * direction``."""
        if rows is None or cols is None:
            rows, cols = (a.ravel() for a in np.indices(self.shape))
        r, c = np.asarray(rows, dtype=np.float64), np.asarray(cols, dtype=np.float64)
        cam = np.stack([(c - self._cx) / self._fx, (r - self._cy) / self._fy, np.ones_like(r)], 1)
        return cam @ self._rotation.T

    def _camera(
        self,
    ) -> tuple[float, float, float, float, int, int, NDArray[np.float64], NDArray[np.float64]]:
        """The camera as the core's functions take it."""
        return (
            self._fx,
            self._fy,
            self._cx,
            self._cy,
            self._width,
            self._height,
            self._rotation,
            self._centre,
        )

    def _render(self, mesh: MeshLike) -> tuple[NDArray[np.float32], NDArray[np.uint32]]:
        depth, face = _core.render_depth(as_mesh(mesh)._core, *self._camera())
        if not np.isfinite(depth).any():
            raise ShapeatlasError(
                "Expected `camera` to see the mesh, got no pixel hit (the mesh is outside the "
                "field of view or behind the camera)"
            )
        return depth, face

    def render_faces(self, mesh: MeshLike) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
        """The depth image ``(height, width)`` float32 (depth along the optical axis, in the
        mesh's units; NaN where nothing is hit) and the face seen at each pixel (int64, -1:
        none).

        Raises
        ------
        ValueError
            Naming ``camera`` when no pixel sees the mesh (outside the field of view, or
            behind the camera): an all-NaN image is not a scan.
        """
        depth, face = self._render(mesh)
        faces = face.astype(np.int64)
        faces[face == np.iinfo(np.uint32).max] = -1
        return depth, faces

    def render(self, mesh: MeshLike) -> NDArray[np.float32]:
        """The depth image ``(height, width)`` float32 of ``mesh`` (NaN: nothing hit)."""
        return self._render(mesh)[0]

    def _check_depth(self, depth: Any) -> NDArray[np.float64]:
        d = as_array(depth, "depth", finite=False)
        if d.shape != self.shape:
            raise ShapeatlasError(f"Expected `depth` to have shape {self.shape}, got {d.shape}")
        valid = np.isfinite(d) & (d > 0)
        if not valid.any():
            raise ShapeatlasError("Expected `depth` to hold some valid (finite, positive) depths")
        return d

    def mesh(self, depth: Any, max_jump: float = 0.02) -> Mesh:
        """The surface of a depth image: a vertex per valid pixel (row-major order; the
        isolated ones are left out) and two triangles per 2 × 2 block of valid pixels whose
        depths differ by at most ``max_jump`` relative to the nearest, facing the camera.

        The outline of the scan, its holes and its occlusion edges become the mesh's boundary,
        which :func:`shapeatlas.nonrigid_icp` and :func:`shapeatlas.body.fit` then ignore.

        Parameters
        ----------
        depth : (height, width) array_like
            NaN or non-positive: no measurement.
        max_jump : float
            Relative depth difference (``max(z) / min(z) − 1``) above which neighbouring
            pixels are not joined: 0.02 cuts a 4 cm step at 2 m but keeps a surface seen at
            75° from a Kinect.
        """
        d = self._check_depth(depth)
        j = check_real(max_jump, "max_jump")
        v, f, _ = _core.depth_mesh(np.ascontiguousarray(d, dtype=np.float32), *self._camera(), j)
        return Mesh(v, f)

    def to_dict(self) -> dict[str, Any]:
        """The camera as plain JSON-able values (:meth:`from_dict` reads them back)."""
        return {
            "fx": self._fx,
            "fy": self._fy,
            "cx": self._cx,
            "cy": self._cy,
            "width": self._width,
            "height": self._height,
            "pose": self.pose.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DepthCamera:
        """A camera from :meth:`to_dict`'s keys ``fx, fy, cx, cy, width, height, pose``."""
        missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in d]
        if missing:
            raise ShapeatlasError(
                f"Expected the camera to have the keys {missing}, got {sorted(d)}"
            )
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], d["width"], d["height"], d.get("pose"))

    def points(self, depth: Any) -> NDArray[np.float64]:
        """(N, 3) world points of the valid pixels of ``depth`` (row-major order)."""
        d = self._check_depth(depth)
        rows, cols = np.nonzero(np.isfinite(d) & (d > 0))
        return self._centre + d[rows, cols, None] * self.directions(rows, cols)

    def scan(
        self,
        mesh: MeshLike,
        *,
        units: float = 1.0,
        axial: tuple[float, float] = (0.0012, 0.0019),
        grazing: float = 75.0,
        holes: float = 0.01,
        seed: Any = None,
    ) -> NDArray[np.float32]:
        """A simulated sensor depth image of ``mesh``: the rendered depth with Kinect-like
        faults (Nguyen, Izadi & Lovell 2012).

        Parameters
        ----------
        units : float
            Metres per mesh unit (1 for metres, 0.001 for millimetres): the noise model is in
            metres.
        axial : (a, b)
            Axial noise ``σ(z) = a + b (z − 0.4)²`` metres, seeded Gaussian.
        grazing : float
            Pixels whose ray meets the surface at more than this angle from its normal
            (degrees) drop out (NaN).
        holes : float
            Fraction of the remaining pixels dropped at random.
        seed : int or numpy Generator, optional

        Returns
        -------
        (height, width) float32, NaN where there is no measurement.
        """
        m = as_mesh(mesh)
        depth, face = self.render_faces(m)
        u = check_real(units, "units")
        if not u > 0:
            raise ShapeatlasError(f"Expected `units` to be positive, got {units}")
        a, b = (check_real(x, "axial") for x in axial)
        g = check_real(grazing, "grazing")
        h = check_real(holes, "holes")
        if not 0 <= h < 1:
            raise ShapeatlasError(f"Expected `holes` to be a fraction in [0, 1), got {holes}")
        rng = np.random.default_rng(seed)
        hit = face >= 0
        out = depth.astype(np.float64)
        # incidence: the ray direction against the face normal
        rows, cols = np.nonzero(hit)
        rays = self.directions(rows, cols)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        normals = m.face_normals[face[rows, cols]]
        cos = np.abs((rays * normals).sum(axis=1))
        z_m = out[rows, cols] * u
        sigma = (a + b * (z_m - 0.4) ** 2) / u
        noisy = out[rows, cols] + rng.normal(size=len(rows)) * sigma
        drop = (cos < np.cos(np.deg2rad(g))) | (rng.random(len(rows)) < h)
        noisy[drop] = np.nan
        out[rows, cols] = noisy
        return out.astype(np.float32)


def merge_scans(cameras: Sequence[DepthCamera], depths: Sequence[Any]) -> NDArray[np.float64]:
    """One ``(N, 3)`` world point cloud of several cameras' depth images.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=0.3)
    >>> cams = [sa.DepthCamera.looking_at(eye=(0, 0, s), target=(0, 0, 0), width=64, height=48)
    ...         for s in (1.5, -1.5)]
    >>> cloud = sa.body.merge_scans(cams, [c.render(ball) for c in cams])
    >>> cloud.shape[1], bool(cloud[:, 2].min() < -0.2 and cloud[:, 2].max() > 0.2)
    (3, True)
    """
    if len(cameras) != len(depths):
        raise ShapeatlasError(
            f"Expected one depth image per camera ({len(cameras)}), got {len(depths)}"
        )
    if not cameras:
        raise ShapeatlasError("Expected at least one camera")
    return np.concatenate([c.points(d) for c, d in zip(cameras, depths, strict=True)])


def scan_mesh(
    cameras: Sequence[DepthCamera], depths: Sequence[Any], max_jump: float = 0.02
) -> Mesh:
    """One mesh of several cameras' depth images (each triangulated by
    :meth:`DepthCamera.mesh`, in the world frame): the target of :func:`shapeatlas.body.fit`.

    Examples
    --------
    >>> import trimesh, shapeatlas as sa
    >>> ball = trimesh.creation.icosphere(3, radius=0.3)
    >>> cam = sa.DepthCamera.looking_at(eye=(0, 0, 1.5), target=(0, 0, 0), width=64, height=48)
    >>> surface = sa.body.scan_mesh([cam], [cam.render(ball)])
    >>> bool(len(surface.faces) > 100 and surface.vertices[:, 2].min() > 0.0)
    True
    """
    if len(cameras) != len(depths):
        raise ShapeatlasError(
            f"Expected one depth image per camera ({len(cameras)}), got {len(depths)}"
        )
    if not cameras:
        raise ShapeatlasError("Expected at least one camera")
    parts = [c.mesh(d, max_jump) for c, d in zip(cameras, depths, strict=True)]
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return Mesh(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=True)]),
    )
