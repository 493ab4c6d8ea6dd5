"""Skeletons of body meshes: joints, bones, linear-blend-skinning weights, posing by forward
kinematics, and the per-bone transforms of seed 001's skeleton-driven initialization.

A :class:`Skeleton` is a tree of named joints. Its bones are the segments from each joint's
parent to the joint; a bone is driven by its parent joint (the one it rotates about). The SMPL
template topology has a shipped definition (:meth:`Skeleton.smpl`): each of its 20
Kinect-v1-like joints is the centroid of a ring of vertices, so the same definition gives the
joints of any mesh with that topology (the male and female templates, a posed or fitted body).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .._checks import as_array, check_real
from .._core import ShapeatlasError
from ..mesh import Mesh, MeshLike, as_mesh
from ..procrustes import procrustes, rotation_from_vector

__all__ = [
    "SMPL_N_VERTICES",
    "SMPL_SIZES",
    "PosedBody",
    "Skeleton",
    "example_pose",
    "rotation",
    "smpl_landmarks",
]

SMPL_N_VERTICES = 6890
"""Vertices of the SMPL template topology."""
_SMPL_N_EDGES = 20664  # 13,776 faces of a closed surface: 3 F / 2 edges
SMPL_SIZES = (SMPL_N_VERTICES, SMPL_N_VERTICES + _SMPL_N_EDGES)
"""Vertex counts of the SMPL topology, as is and once Loop-subdivided."""


@cache
def _smpl_definition() -> dict[str, Any]:
    path = Path(__file__).with_name("smpl_skeleton.json")
    return dict(json.loads(path.read_text()))


def _check_smpl(vertices: NDArray[np.float64], name: str) -> None:
    n = len(vertices)
    if n not in SMPL_SIZES:
        raise ShapeatlasError(
            f"Expected `{name}` to have the SMPL template topology ({SMPL_N_VERTICES} vertices, "
            f"or {SMPL_N_VERTICES + _SMPL_N_EDGES} after one Loop subdivision), got {n} vertices"
        )


def smpl_landmarks(mesh: MeshLike) -> dict[str, NDArray[np.float64]]:
    """Named anatomical landmarks (nose, chin, sternal notch, navel, nipples, patellae, heels,
    …; 20 in all) of a mesh with the SMPL topology: one vertex each, ``name → (3,)``."""
    v = np.asarray(as_mesh(mesh).vertices)
    _check_smpl(v, "mesh")
    return {k: v[i].copy() for k, i in _smpl_definition()["landmarks"].items()}


def rotation(axis: Any, degrees: float) -> NDArray[np.float64]:
    """(3, 3) the rotation by ``degrees`` about ``axis`` (3,) (right-handed).

    Examples
    --------
    >>> import numpy as np, shapeatlas as sa
    >>> sa.body.rotation([0, 0, 1], 90).round(12) @ [1.0, 0.0, 0.0]
    array([0., 1., 0.])
    """
    a = as_array(axis, "axis").reshape(-1)
    if a.shape != (3,) or not np.linalg.norm(a) > 0:
        raise ShapeatlasError(f"Expected `axis` to be a non-zero (3,) vector, got {a}")
    return rotation_from_vector(np.deg2rad(check_real(degrees, "degrees")) * a / np.linalg.norm(a))


def example_pose() -> dict[str, NDArray[np.float64]]:
    """The pose of issue 12's posed targets for the SMPL skeleton (rest pose: T-pose, y up,
    x to the body's left, z forward): both arms 40° down, the left knee bent 30°, the torso
    twisted 20° to the left at the spine.

    Examples
    --------
    >>> import shapeatlas as sa
    >>> pose = sa.body.example_pose()
    >>> all(r.shape == (3, 3) for r in pose.values())
    True
    """
    return {
        "shoulder_left": rotation((0, 0, 1), -40.0),
        "shoulder_right": rotation((0, 0, 1), 40.0),
        "knee_left": rotation((1, 0, 0), 30.0),
        "spine": rotation((0, 1, 0), 20.0),
    }


def _as_rotation(r: Any, name: str) -> NDArray[np.float64]:
    """A (3, 3) rotation from a matrix or a rotation vector (radians)."""
    a = as_array(r, name)
    if a.shape == (3,):
        angle = float(np.linalg.norm(a))
        return np.eye(3) if angle == 0 else rotation(a, np.rad2deg(angle))
    if a.shape != (3, 3):
        raise ShapeatlasError(
            f"Expected `{name}` to be a (3, 3) rotation or a (3,) rotation vector, got {a.shape}"
        )
    if not np.allclose(a.T @ a, np.eye(3), atol=1e-6) or np.linalg.det(a) < 0:
        raise ShapeatlasError(f"Expected `{name}` to be a rotation (orthonormal, det +1)")
    return a


def _minimal_rotation(u: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation taking the direction ``u`` to ``w`` about ``u × w`` (seed 001, eqs 6–10)."""
    u, w = u / np.linalg.norm(u), w / np.linalg.norm(w)
    axis = np.cross(u, w)
    s, c = float(np.linalg.norm(axis)), float(np.clip(u @ w, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # opposite: half a turn about any axis perpendicular to u
        p = np.cross(u, np.eye(3)[np.argmin(np.abs(u))])
        return rotation(p, 180.0)
    return rotation(axis, np.rad2deg(np.arctan2(s, c)))


class PosedBody(NamedTuple):
    """Result of :meth:`Skeleton.pose`."""

    mesh: Mesh
    """The posed mesh (same faces)."""
    skeleton: Skeleton
    """The posed skeleton."""


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A tree of named joints.

    Parameters
    ----------
    joints : (J, 3) array_like
        Joint positions.
    parents : (J,) array_like of int
        Index of each joint's parent, ``-1`` for the root (exactly one).
    names : sequence of J str
        Unique joint names.
    rings : sequence of J index arrays, optional
        For skeletons defined on a mesh topology: the vertices whose centroid is each joint
        (then :meth:`at` gives the joints of any mesh with that topology).
    """

    joints: NDArray[np.float64]
    parents: NDArray[np.int64]
    names: tuple[str, ...]
    rings: tuple[NDArray[np.int64], ...] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        j = as_array(self.joints, "joints")
        if j.ndim != 2 or j.shape[1] != 3 or len(j) < 2:
            raise ShapeatlasError(f"Expected `joints` to have shape (J, 3), J >= 2, got {j.shape}")
        n = len(j)
        p = np.asarray(self.parents)
        if p.shape != (n,) or not np.issubdtype(p.dtype, np.integer):
            raise ShapeatlasError(
                f"Expected `parents` to be ({n},) integers (one per joint), got {p.shape} {p.dtype}"
            )
        p = p.astype(np.int64)
        if (p < -1).any() or (p >= n).any() or (p == -1).sum() != 1:
            raise ShapeatlasError(
                f"Expected `parents` to hold joint indices in [0, {n}) and exactly one -1 (the "
                f"root), got {p.tolist()}"
            )
        names = tuple(str(x) for x in self.names)
        if len(names) != n or len(set(names)) != n:
            raise ShapeatlasError(f"Expected `names` to be {n} unique names, got {list(names)}")
        # acyclic: every joint reaches the root
        for i in range(n):
            k, seen = i, 0
            while p[k] != -1:
                k, seen = int(p[k]), seen + 1
                if seen > n:
                    raise ShapeatlasError(f"Expected `parents` to form a tree, got a cycle at {i}")
        rings = None
        if self.rings is not None:
            if len(self.rings) != n:
                raise ShapeatlasError(
                    f"Expected `rings` to hold {n} index arrays, got {len(self.rings)}"
                )
            rings = tuple(np.asarray(r, dtype=np.int64) for r in self.rings)
            for r in rings:
                r.setflags(write=False)
        j = j.copy()
        j.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "joints", j)
        object.__setattr__(self, "parents", p)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "rings", rings)

    # ---------------------------------------------------------------- construction

    @classmethod
    def smpl(cls, mesh: MeshLike) -> Skeleton:
        """The 20-joint Kinect-v1-like skeleton of a mesh with the SMPL template topology
        (``hip_center, spine, shoulder_center, head`` and ``shoulder, elbow, wrist, hand, hip,
        knee, ankle, foot`` ``_left``/``_right``), each joint the centroid of its ring.

        Raises
        ------
        ValueError
            Naming ``mesh`` when it does not have 6,890 vertices (or 27,554, once
            Loop-subdivided: the first 6,890 are the original ones).
        """
        d = _smpl_definition()
        names = [j["name"] for j in d["joints"]]
        index = {n: i for i, n in enumerate(names)}
        parents = [-1 if j["parent"] is None else index[j["parent"]] for j in d["joints"]]
        rings = [np.asarray(j["vertices"], dtype=np.int64) for j in d["joints"]]
        v = np.asarray(as_mesh(mesh).vertices)
        _check_smpl(v, "mesh")
        joints = np.stack([v[r].mean(axis=0) for r in rings])
        return cls(joints, np.asarray(parents), tuple(names), tuple(rings))

    def at(self, mesh: MeshLike) -> Skeleton:
        """This skeleton's joints on another mesh of the same topology (the ring centroids).

        Raises
        ------
        ValueError
            When the skeleton has no rings, or ``mesh`` is too small for them.
        """
        if self.rings is None:
            raise ShapeatlasError(
                "Expected a skeleton defined by vertex rings (e.g. Skeleton.smpl), got one "
                "with joints only"
            )
        v = np.asarray(as_mesh(mesh).vertices)
        top = max(int(r.max()) for r in self.rings)
        if len(v) <= top:
            raise ShapeatlasError(
                f"Expected `mesh` to have more than {top} vertices (the skeleton's rings), "
                f"got {len(v)}"
            )
        joints = np.stack([v[r].mean(axis=0) for r in self.rings])
        return Skeleton(joints, self.parents, self.names, self.rings)

    def with_joints(self, joints: Any) -> Skeleton:
        """The same tree with other joint positions ``(J, 3)``."""
        j = as_array(joints, "joints")
        if j.shape != self.joints.shape:
            raise ShapeatlasError(
                f"Expected `joints` to have shape {self.joints.shape}, got {j.shape}"
            )
        return Skeleton(j, self.parents, self.names, self.rings)

    def __reduce__(self) -> Any:
        return (Skeleton, (self.joints, self.parents, self.names, self.rings))

    def with_noise(self, sigma: float, seed: Any = None) -> Skeleton:
        """The skeleton with seeded isotropic Gaussian noise of standard deviation ``sigma``
        (world units) on every joint, as a sensor's joints are (Kinect: about 2 cm)."""
        sd = check_real(sigma, "sigma")
        if not sd >= 0:
            raise ShapeatlasError(f"Expected `sigma` to be >= 0, got {sigma}")
        rng = np.random.default_rng(seed)
        return self.with_joints(self.joints + rng.normal(scale=sd, size=self.joints.shape))

    # ---------------------------------------------------------------- structure

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ShapeatlasError(
                f"Expected a joint name among {list(self.names)}, got {name!r}"
            ) from None

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.joints[self.index(name)]

    @property
    def bones(self) -> NDArray[np.int64]:
        """(B, 2) ``(parent, child)`` joint indices of the bones, ``B = J − 1``."""
        child = np.nonzero(self.parents >= 0)[0]
        return np.stack([self.parents[child], child], axis=1)

    def check_matches(self, other: Skeleton, name: str = "scan_skeleton") -> None:
        """Raise unless ``other`` has the same joint names and tree."""
        if other.names != self.names or not np.array_equal(other.parents, self.parents):
            raise ShapeatlasError(
                f"Expected `{name}` to have the joints {list(self.names)} with the same parents, "
                f"got {list(other.names)}"
            )

    # ---------------------------------------------------------------- skinning

    def radii(self, mesh: MeshLike) -> NDArray[np.float64]:
        """(J,) the limb radius at each joint: its distance to the nearest point of ``mesh``
        (a joint lies inside its limb), or for a skeleton with rings, the mean distance of its
        ring's vertices when that is larger."""
        m = as_mesh(mesh)
        d = m.closest_points(self.joints).distance
        if self.rings is not None and len(m.vertices) > max(int(r.max()) for r in self.rings):
            # a ring's mean distance to its centroid (a joint near the surface, such as the
            # hand's in the palm, would otherwise get a tiny radius)
            ring = np.array(
                [
                    np.linalg.norm(m.vertices[r] - j, axis=1).mean()
                    for r, j in zip(self.rings, self.joints, strict=True)
                ]
            )
            d = np.maximum(d, ring)
        return np.maximum(d, 1e-3 * float(np.ptp(m.vertices, axis=0).max()))

    def weights(self, mesh: MeshLike, smoothing: int = 10) -> NDArray[np.float64]:
        """(V, B) linear-blend-skinning weights of ``mesh`` for :attr:`bones` (rows sum to 1).

        Each vertex starts on its nearest bone in units of the limb radius there (the radii of
        :meth:`radii` at the two ends, interpolated; the bone of a leaf joint goes on past it,
        to hold the fingers, toes and the top of the head), which keeps the chest's side on
        the spine rather than on the upper arm; ``smoothing`` rounds of diffusion over the
        mesh's edges
        then blend the weights across the joints (Rust, ``shapeatlas::body::skinning``).
        """
        m = as_mesh(mesh)
        if isinstance(smoothing, bool) or not isinstance(smoothing, (int, np.integer)):
            raise TypeError(f"Expected `smoothing` to be an int, got {type(smoothing).__name__}")
        if smoothing < 0:
            raise ShapeatlasError(f"Expected `smoothing` to be >= 0, got {smoothing}")
        r = self.radii(m)
        b = self.bones
        return _core.skinning_weights(
            m._core,
            np.ascontiguousarray(self.joints[b[:, 0]]),
            np.ascontiguousarray(self.joints[b[:, 1]]),
            np.ascontiguousarray(r[b[:, 0]]),
            np.ascontiguousarray(r[b[:, 1]]),
            ~np.isin(b[:, 1], self.parents),
            int(smoothing),
        )

    # ---------------------------------------------------------------- kinematics

    def _rotations(self, rotations: Mapping[str, Any] | Any) -> NDArray[np.float64]:
        n = len(self)
        out = np.tile(np.eye(3), (n, 1, 1))
        if isinstance(rotations, Mapping):
            for k, r in rotations.items():
                out[self.index(k)] = _as_rotation(r, f"rotations[{k!r}]")
            return out
        a = as_array(rotations, "rotations")
        if a.shape not in ((n, 3, 3), (n, 3)):
            raise ShapeatlasError(
                f"Expected `rotations` to be a mapping name → rotation, or to have shape "
                f"({n}, 3, 3) or ({n}, 3), got {a.shape}"
            )
        for i in range(n):
            out[i] = _as_rotation(a[i], f"rotations[{i}]")
        return out

    def forward(self, rotations: Mapping[str, Any] | Any) -> NDArray[np.float64]:
        """(J, 3, 4) the world transform of each joint's frame for local ``rotations`` (each
        joint rotates its subtree about itself, in the rest pose's axes): a mapping ``name →``
        (3, 3) rotation or (3,) rotation vector (radians; joints left out do not turn), or an
        array (J, 3, 3) / (J, 3)."""
        r = self._rotations(rotations)
        n = len(self)
        g = np.zeros((n, 3, 4))
        done = np.zeros(n, dtype=bool)
        order: list[int] = []
        while len(order) < n:
            for i in range(n):
                if not done[i] and (self.parents[i] < 0 or done[self.parents[i]]):
                    order.append(i)
                    done[i] = True
        for i in order:
            local = np.zeros((3, 4))
            local[:, :3] = r[i]
            local[:, 3] = self.joints[i] - r[i] @ self.joints[i]
            p = self.parents[i]
            if p < 0:
                g[i] = local
            else:
                g[i, :, :3] = g[p, :, :3] @ local[:, :3]
                g[i, :, 3] = g[p, :, :3] @ local[:, 3] + g[p, :, 3]
        return g

    def pose(
        self,
        mesh: MeshLike,
        rotations: Mapping[str, Any] | Any,
        *,
        weights: Any = None,
    ) -> PosedBody:
        """``mesh`` posed by linear blend skinning: each bone moves with its parent joint's
        frame of :meth:`forward`, each vertex with the weighted blend of its bones.

        Parameters
        ----------
        mesh : Mesh or trimesh.Trimesh
            In this skeleton's rest pose.
        rotations : mapping or array
            As :meth:`forward`.
        weights : (V, B) array_like, optional
            Default :meth:`weights` of ``mesh``.

        Returns
        -------
        PosedBody
            The posed mesh and skeleton.
        """
        m = as_mesh(mesh)
        w = self.weights(m) if weights is None else self._check_weights(weights, m)
        g = self.forward(rotations)
        heads = self.bones[:, 0]
        v = _core.blend_skinning(
            np.ascontiguousarray(m.vertices), w, np.ascontiguousarray(g[heads])
        )
        # a joint moves with its parent's frame (the root with its own)
        joints = np.empty_like(self.joints)
        for i in range(len(self)):
            f = g[self.parents[i]] if self.parents[i] >= 0 else g[i]
            joints[i] = f[:, :3] @ self.joints[i] + f[:, 3]
        return PosedBody(m.with_vertices(v), self.with_joints(joints))

    def _check_weights(self, weights: Any, mesh: Mesh) -> NDArray[np.float64]:
        w = np.ascontiguousarray(as_array(weights, "weights"))
        want = (len(mesh.vertices), len(self) - 1)
        if w.shape != want:
            raise ShapeatlasError(f"Expected `weights` to have shape {want}, got {w.shape}")
        return w

    def bone_transforms(self, target: Skeleton) -> NDArray[np.float64]:
        """(B, 3, 4) the affine map of each bone onto the same bone of ``target`` (seed 001,
        eqs 5–10).

        First the skeleton is moved by the similarity that best maps its joints onto
        ``target``'s (the seed's step 1, the marker term minimized). Then for the bone from
        joint ``i`` to ``j``: a rotation ``r`` about ``(vⱼ − vᵢ) × (v'ⱼ − v'ᵢ)`` by the angle
        between them, a scale ``s = |v'ⱼ − v'ᵢ| / |vⱼ − vᵢ|`` along the bone only, and the
        translation that takes ``vᵢ`` to ``v'ᵢ``: ``p ↦ v'ᵢ + r (I + (s − 1) û ûᵀ)(p − vᵢ)``.
        Two points leave the turn about the bone's own axis open; where ``j`` has children that
        branch off that axis (the shoulders, for the spine's bone), ``r`` also takes the turn
        about the bone that best aligns them (a torso twist), which the seed's formula alone
        would miss.
        """
        self.check_matches(target, "target")
        # the body's placement from the root and the joints next to it (the pelvis), whose
        # relative positions do not change with the pose; its size from the bone lengths
        # (the spread of the joints would change with the pose)
        root = int(np.nonzero(self.parents < 0)[0][0])
        near = np.nonzero((self.parents == root) | (np.arange(len(self)) == root))[0]
        g = procrustes(self.joints[near], target.joints[near], scaling=False)
        bone_length = lambda j: np.linalg.norm(j[self.bones[:, 1]] - j[self.bones[:, 0]], axis=1)  # noqa: E731
        scale = bone_length(target.joints).sum() / bone_length(self.joints).sum()
        ga = scale * g.rotation
        pivot = self.joints[near].mean(axis=0)
        shift = g.rotation @ pivot + g.translation - ga @ pivot
        src = self.joints @ ga.T + shift
        dst = target.joints
        children = [np.nonzero(self.parents == k)[0] for k in range(len(self))]
        out = np.zeros((len(self) - 1, 3, 4))
        for b, (i, j) in enumerate(self.bones):
            u, w = src[j] - src[i], dst[j] - dst[i]
            lu, lw = float(np.linalg.norm(u)), float(np.linalg.norm(w))
            if not (lu > 0 and lw > 0):
                raise ShapeatlasError(
                    f"Expected the bone {self.names[i]} → {self.names[j]} to have a length in "
                    f"both skeletons, got {lu:.3g} and {lw:.3g}"
                )
            r = _minimal_rotation(u, w)
            wh = w / lw
            # the turn about the bone that best aligns the children (perpendicular parts)
            # only from children that branch off (more than 45° from the bone in both
            # skeletons): the direction of a child along the bone (the elbow past the
            # shoulder) changes with the joint's own rotation, not with the bone's twist
            num = den = 0.0
            used = False
            for c in children[j]:
                a0, t0 = r @ (src[c] - src[j]), dst[c] - dst[j]
                a, t = a0 - (a0 @ wh) * wh, t0 - (t0 @ wh) * wh
                na, nt = float(np.linalg.norm(a)), float(np.linalg.norm(t))
                if na > 0.7 * np.linalg.norm(a0) and nt > 0.7 * np.linalg.norm(t0):
                    num += float(np.cross(a, t) @ wh)
                    den += float(a @ t)
                    used = True
            if used:
                r = rotation(wh, np.rad2deg(np.arctan2(num, den))) @ r
            uh = u / lu
            a_bone = r @ (np.eye(3) + (lw / lu - 1.0) * np.outer(uh, uh))
            out[b, :, :3] = a_bone @ ga
            out[b, :, 3] = dst[i] - a_bone @ src[i] + a_bone @ shift
        return out

    def deform(self, mesh: MeshLike, target: Skeleton, *, weights: Any = None) -> Mesh:
        """``mesh`` carried onto ``target`` by the blend of :meth:`bone_transforms` (skeletal
        subspace deformation): the skeleton-driven initial deformation of seed 001."""
        m = as_mesh(mesh)
        w = self.weights(m) if weights is None else self._check_weights(weights, m)
        t = self.bone_transforms(target)
        return m.with_vertices(_core.blend_skinning(np.ascontiguousarray(m.vertices), w, t))

    def body_frame(self) -> NDArray[np.float64]:
        """(3, 3) the body's axes as columns — left, up, forward — from ``hip_right →
        hip_left`` and ``hip_center → shoulder_center`` (SMPL joint names)."""
        up = self["shoulder_center"] - self["hip_center"]
        up = up / np.linalg.norm(up)
        left = self["hip_left"] - self["hip_right"]
        left = left - (left @ up) * up
        left = left / np.linalg.norm(left)
        return np.stack([left, up, np.cross(left, up)], axis=1)


def _as_skeleton(s: Any, name: str) -> Skeleton:
    if not isinstance(s, Skeleton):
        raise TypeError(
            f"Expected `{name}` to be a shapeatlas.body.Skeleton, got {type(s).__name__}"
        )
    return s
