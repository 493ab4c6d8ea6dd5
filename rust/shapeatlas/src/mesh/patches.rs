//! Face patches with bounding normal cones, for view-dependent facing queries (silhouettes):
//! a patch whose faces all face towards — or all away from — a point is decided with one test
//! instead of one per face (Sander et al. 2000's normal-cone culling).

use super::{dot, norm, sub, TriMesh, NO_FACE, P3};

/// Faces per patch (at most 64: a patch's facings are the bits of one `u64`).
const PATCH: usize = 64;
const _: () = assert!(PATCH <= 64);

/// Which way the faces of a patch face a given point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PatchFacing {
    /// Every face faces the point.
    Front,
    /// Every face faces away from it.
    Back,
    /// Decide face by face.
    Mixed,
}

/// An edge as the silhouette tests it: the positions (in patch order, see
/// [`FacePatches::facing_bits`]) of its two faces (`u32::MAX`: none) and its two vertices.
pub(crate) type EdgeRecord = [u32; 4];

#[derive(Debug, Clone)]
pub(crate) struct FacePatches {
    /// number of faces
    n_faces: usize,
    /// face planes in patch order: patch `p` holds positions `64 p .. 64 (p + 1)`
    planes: Vec<[f64; 4]>,
    /// per patch: centre, unit cone axis, cone half-angle, min and max of `n·c − d` over its faces
    centre: Vec<P3>,
    axis: Vec<P3>,
    /// cosine and sine of the cone half-angle (`cos = -1`: no cone)
    cone: Vec<[f64; 2]>,
    e_range: Vec<[f64; 2]>,
    /// per patch, the edges assigned to it (those whose first face is in it): internal edges
    /// (both faces in the patch) `edges[ptr[p]..split[p]]`, then the others up to `ptr[p + 1]`
    /// grouped by the patch of their other face (`groups[gptr[p]..gptr[p + 1]]`: `(patch, end)`)
    ptr: Vec<u32>,
    split: Vec<u32>,
    edges: Vec<EdgeRecord>,
    gptr: Vec<u32>,
    groups: Vec<(u32, u32)>,
}

impl FacePatches {
    pub(crate) fn new(mesh: &TriMesh) -> Self {
        let faces = mesh.faces();
        let verts = mesh.vertices();
        let centroids: Vec<P3> = faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| verts[i as usize]);
                [
                    (a[0] + b[0] + c[0]) / 3.0,
                    (a[1] + b[1] + c[1]) / 3.0,
                    (a[2] + b[2] + c[2]) / 3.0,
                ]
            })
            .collect();
        let order = super::morton_order(&centroids);
        let n_p = faces.len().div_ceil(PATCH);
        let mut face_patch = vec![0u32; faces.len()];
        let mut centre = Vec::with_capacity(n_p);
        let mut axis = Vec::with_capacity(n_p);
        let mut cone = Vec::with_capacity(n_p);
        let mut e_range = Vec::with_capacity(n_p);
        let planes = mesh.face_planes();
        let mut face_pos = vec![0u32; faces.len()];
        for (k, &f) in order.iter().enumerate() {
            face_pos[f as usize] = k as u32;
        }
        for (p, chunk) in order.chunks(PATCH).enumerate() {
            let mut c = [0.0; 3];
            let mut a = [0.0; 3];
            for &f in chunk {
                face_patch[f as usize] = p as u32;
                for d in 0..3 {
                    c[d] += centroids[f as usize][d] / chunk.len() as f64;
                    a[d] += planes[f as usize][d];
                }
            }
            let l = norm(a);
            let (ax, al) = if l > 1e-12 {
                let ax = [a[0] / l, a[1] / l, a[2] / l];
                let min_cos = chunk
                    .iter()
                    .map(|&f| {
                        let pl = planes[f as usize];
                        dot(ax, [pl[0], pl[1], pl[2]])
                    })
                    .fold(1.0f64, f64::min);
                let al = min_cos.clamp(-1.0, 1.0).acos() + 1e-9;
                (
                    ax,
                    if al < std::f64::consts::PI {
                        [al.cos(), al.sin()]
                    } else {
                        [-1.0, 0.0]
                    },
                )
            } else {
                ([0.0, 0.0, 1.0], [-1.0, 0.0])
            };
            let mut er = [f64::INFINITY, f64::NEG_INFINITY];
            for &f in chunk {
                let pl = planes[f as usize];
                let e = pl[0] * c[0] + pl[1] * c[1] + pl[2] * c[2] - pl[3];
                er[0] = er[0].min(e);
                er[1] = er[1].max(e);
            }
            centre.push(c);
            axis.push(ax);
            cone.push(al);
            e_range.push(er);
        }
        // edges by patch; the external ones grouped by the patch of their other face
        let pairs = mesh.topology().edge_face_pairs();
        let mut internal: Vec<Vec<u32>> = vec![Vec::new(); n_p];
        let mut external: Vec<Vec<(u32, u32)>> = vec![Vec::new(); n_p];
        for (e, fp) in pairs.iter().enumerate() {
            if fp[0] == NO_FACE {
                // non-manifold edges: never part of a silhouette, but keep them visible
                external[0].push((u32::MAX, e as u32));
                continue;
            }
            let p = face_patch[fp[0] as usize] as usize;
            let q = if fp[1] == NO_FACE {
                u32::MAX
            } else {
                face_patch[fp[1] as usize]
            };
            if q as usize == p {
                internal[p].push(e as u32);
            } else {
                external[p].push((q, e as u32));
            }
        }
        let all_edges = mesh.topology().edges();
        let record = |e: u32| -> EdgeRecord {
            let fp = pairs[e as usize];
            let pos = |f: u32| {
                if f == NO_FACE {
                    u32::MAX
                } else {
                    face_pos[f as usize]
                }
            };
            let [v0, v1] = all_edges[e as usize];
            [pos(fp[0]), pos(fp[1]), v0, v1]
        };
        let mut ptr = Vec::with_capacity(n_p + 1);
        let mut split = Vec::with_capacity(n_p);
        let mut edges = Vec::with_capacity(pairs.len());
        let mut gptr = Vec::with_capacity(n_p + 1);
        let mut groups = Vec::new();
        ptr.push(0u32);
        gptr.push(0u32);
        for p in 0..n_p {
            edges.extend(internal[p].iter().map(|&e| record(e)));
            split.push(edges.len() as u32);
            let ext = &mut external[p];
            ext.sort_unstable();
            for (k, &(q, e)) in ext.iter().enumerate() {
                edges.push(record(e));
                if k + 1 == ext.len() || ext[k + 1].0 != q {
                    groups.push((q, edges.len() as u32));
                }
            }
            ptr.push(edges.len() as u32);
            gptr.push(groups.len() as u32);
        }
        Self {
            n_faces: faces.len(),
            planes: order.iter().map(|&f| planes[f as usize]).collect(),
            centre,
            axis,
            cone,
            e_range,
            ptr,
            split,
            edges,
            gptr,
            groups,
        }
    }

    /// Number of patches.
    pub(crate) fn len(&self) -> usize {
        self.centre.len()
    }

    /// How the faces of patch `p` face the point `s` (conservative: `Mixed` when unsure).
    ///
    /// For a face of the patch, `n · s − d = n · (s − c) + e` with `e ∈ [e_min, e_max]` and the
    /// angle between `n` and `s − c` within the cone's half-angle `α` of the angle `θ` between
    /// the axis and `s − c`; so `n · s − d` lies in
    /// `[|s − c| cos(min(π, θ + α)) + e_min, |s − c| cos(max(0, θ − α)) + e_max]`.
    #[inline]
    pub(crate) fn classify(&self, p: usize, s: P3) -> PatchFacing {
        let [ca, sa] = self.cone[p];
        if ca <= -1.0 {
            return PatchFacing::Mixed;
        }
        let u = sub(s, self.centre[p]);
        let l = norm(u);
        if !(l > 0.0) {
            return PatchFacing::Mixed;
        }
        let ct = (dot(self.axis[p], u) / l).clamp(-1.0, 1.0);
        let st = (1.0 - ct * ct).max(0.0).sqrt();
        // cos(θ + α), or −1 once θ + α ≥ π (θ ≥ π − α ⟺ cos θ ≤ −cos α)
        let lo_cos = if ct <= -ca { -1.0 } else { ct * ca - st * sa };
        // cos(θ − α), or 1 when θ ≤ α
        let hi_cos = if ct >= ca { 1.0 } else { ct * ca + st * sa };
        let [e0, e1] = self.e_range[p];
        let lo = l * lo_cos + e0;
        let hi = l * hi_cos + e1;
        // a margin for rounding: near-ties are decided face by face
        let tol = 1e-9 * (l + e0.abs() + e1.abs());
        if lo > tol {
            PatchFacing::Front
        } else if hi < -tol {
            PatchFacing::Back
        } else {
            PatchFacing::Mixed
        }
    }

    /// The bits of [`facing_bits`](Self::facing_bits) that stand for faces of patch `p`.
    #[inline]
    pub(crate) fn full_mask(&self, p: usize) -> u64 {
        let len = ((p + 1) * PATCH).min(self.n_faces) - p * PATCH;
        if len >= 64 {
            u64::MAX
        } else {
            (1u64 << len) - 1
        }
    }

    /// Bit `i` set when face `64 p + i` (in patch order) faces the point `s`.
    #[inline]
    pub(crate) fn facing_bits(&self, p: usize, s: P3) -> u64 {
        let end = ((p + 1) * PATCH).min(self.n_faces);
        let mut bits = 0u64;
        for (i, pl) in self.planes[p * PATCH..end].iter().enumerate() {
            let front = pl[0] * s[0] + pl[1] * s[1] + pl[2] * s[2] > pl[3];
            bits |= (front as u64) << i;
        }
        bits
    }

    /// The internal edges of patch `p`, and its other edges grouped by the patch of their
    /// other face (`u32::MAX` for boundary and non-manifold edges).
    #[inline]
    pub(crate) fn patch_edges(
        &self,
        p: usize,
    ) -> (&[EdgeRecord], impl Iterator<Item = (u32, &[EdgeRecord])>) {
        let (a, m) = (self.ptr[p] as usize, self.split[p] as usize);
        let gs = &self.groups[self.gptr[p] as usize..self.gptr[p + 1] as usize];
        let mut start = m;
        let it = gs.iter().map(move |&(q, end)| {
            let r = &self.edges[start..end as usize];
            start = end as usize;
            (q, r)
        });
        (&self.edges[a..m], it)
    }
}
