//! Face patches with bounding normal cones, for view-dependent facing queries (silhouettes):
//! a patch whose faces all face towards — or all away from — a point is decided with one test
//! instead of one per face (Sander et al. 2000's normal-cone culling).

use super::{dot, norm, sub, TriMesh, NO_FACE, P3};
use std::ops::Range;
use std::sync::Arc;

/// Faces per patch (64 was faster than 16, 32 and 128 on the VerSe vertebrae).
pub(crate) const PATCH: usize = 64;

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

/// The combinatorial part of [`FacePatches`]: which faces form each patch and how the edges
/// are grouped by patch. It depends on the geometry it was made from (faces in Morton order
/// within classes of normals) but holds for any vertices on the same faces, so a deformed
/// instance of a mesh reuses it and recomputes only the cones.
#[derive(Debug)]
pub(crate) struct PatchLayout {
    /// number of faces
    n_faces: usize,
    /// the faces in patch order: patch `p` holds `order[64 p .. 64 (p + 1)]`
    order: Vec<u32>,
    /// per patch, the edges assigned to it (those whose first face is in it): internal edges
    /// (both faces in the patch) `ptr[p]..split[p]`, then the others up to `ptr[p + 1]`
    /// grouped by the patch of their other face (`groups[gptr[p]..gptr[p + 1]]`: `(patch, end)`)
    ptr: Vec<u32>,
    split: Vec<u32>,
    /// per edge, in that order: the positions (in patch order, see [`FacePatches::facing`])
    /// of its two faces; a missing face (a boundary edge) is the sentinel position
    /// [`padded_len`](FacePatches::padded_len), and both faces of a non-manifold edge are
    /// (so that one facing comparison finds boundary edges and never a non-manifold one)
    edge_faces: Vec<[u32; 2]>,
    /// per edge, in that order: its index in the mesh's [`Topology`](super::Topology)
    edge_ids: Vec<u32>,
    gptr: Vec<u32>,
    groups: Vec<(u32, u32)>,
}

impl PatchLayout {
    fn new(mesh: &TriMesh) -> Self {
        let faces = mesh.faces();
        let verts = mesh.vertices();
        let centroids: Vec<P3> = faces.iter().map(|f| centroid(verts, f)).collect();
        // faces in Morton order within six classes of normals (the dominant axis and its
        // sign): a patch's normal cone stays narrow on meshes whose neighbouring faces turn
        // sharply (marching-cubes staircases), so more patches are decided as a whole — a
        // quarter fewer edges tested, 9 % less time on the VerSe vertebrae
        let planes = mesh.face_planes();
        let mut order = super::morton_order(&centroids);
        let class = |f: u32| {
            let n = planes[f as usize];
            let (ax, ay, az) = (n[0].abs(), n[1].abs(), n[2].abs());
            let (k, sgn) = if ax >= ay && ax >= az {
                (0, n[0] < 0.0)
            } else if ay >= az {
                (1, n[1] < 0.0)
            } else {
                (2, n[2] < 0.0)
            };
            2 * k + sgn as u8
        };
        order.sort_by_key(|&f| class(f));
        let n_p = faces.len().div_ceil(PATCH);
        let mut face_patch = vec![0u32; faces.len()];
        let mut face_pos = vec![0u32; faces.len()];
        for (k, &f) in order.iter().enumerate() {
            face_pos[f as usize] = k as u32;
            face_patch[f as usize] = (k / PATCH) as u32;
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
        let sentinel = (n_p * PATCH) as u32;
        let record = |e: u32| -> ([u32; 2], u32) {
            let fp = pairs[e as usize];
            let pos = |f: u32| {
                if f == NO_FACE || fp[0] == NO_FACE {
                    sentinel
                } else {
                    face_pos[f as usize]
                }
            };
            ([pos(fp[0]), pos(fp[1])], e)
        };
        let mut ptr = Vec::with_capacity(n_p + 1);
        let mut split = Vec::with_capacity(n_p);
        let mut edges: Vec<([u32; 2], u32)> = Vec::with_capacity(pairs.len());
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
        debug_assert!(edges
            .iter()
            .all(|e| e.0[0] <= sentinel && e.0[1] <= sentinel));
        Self {
            n_faces: faces.len(),
            order,
            ptr,
            split,
            edge_faces: edges.iter().map(|e| e.0).collect(),
            edge_ids: edges.iter().map(|e| e.1).collect(),
            gptr,
            groups,
        }
    }
}

fn centroid(verts: &[P3], f: &[u32; 3]) -> P3 {
    let [a, b, c] = f.map(|i| verts[i as usize]);
    [
        (a[0] + b[0] + c[0]) / 3.0,
        (a[1] + b[1] + c[1]) / 3.0,
        (a[2] + b[2] + c[2]) / 3.0,
    ]
}

#[derive(Debug, Clone)]
pub(crate) struct FacePatches {
    /// which faces and edges belong to each patch
    layout: Arc<PatchLayout>,
    /// face planes `n · x = d` in patch order, one column per coefficient: patch `p` holds
    /// positions `64 p .. 64 (p + 1)`; the last patch is padded with planes that no point
    /// faces (`n = 0`, `d = +∞`)
    nx: Vec<f64>,
    ny: Vec<f64>,
    nz: Vec<f64>,
    d: Vec<f64>,
    /// per patch: centre, unit cone axis, cone half-angle, min and max of `n·c − d` over its faces
    centre: Vec<P3>,
    axis: Vec<P3>,
    /// cosine and sine of the cone half-angle (`cos = -1`: no cone)
    cone: Vec<[f64; 2]>,
    e_range: Vec<[f64; 2]>,
}

impl FacePatches {
    pub(crate) fn new(mesh: &TriMesh) -> Self {
        Self::with_layout(mesh, Arc::new(PatchLayout::new(mesh)))
    }

    /// The patches of `layout` (made from a mesh with the same faces) with the cones and
    /// planes of `mesh`'s vertices.
    pub(crate) fn with_layout(mesh: &TriMesh, layout: Arc<PatchLayout>) -> Self {
        debug_assert_eq!(layout.n_faces, mesh.faces().len());
        let faces = mesh.faces();
        let verts = mesh.vertices();
        let planes = mesh.face_planes();
        let order = &layout.order;
        let n_p = faces.len().div_ceil(PATCH);
        // per patch: centre, cone axis, cone (cos, sin), range of n·c − d
        let cone_of = |chunk: &[u32]| -> (P3, P3, [f64; 2], [f64; 2]) {
            let mut c = [0.0; 3];
            let mut a = [0.0; 3];
            for &f in chunk {
                let m = centroid(verts, &faces[f as usize]);
                for d in 0..3 {
                    c[d] += m[d] / chunk.len() as f64;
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
            (c, ax, al, er)
        };
        let cones: Vec<(P3, P3, [f64; 2], [f64; 2])> = if n_p >= 128 {
            use rayon::prelude::*;
            order
                .par_chunks(PATCH)
                .with_min_len(64)
                .map(cone_of)
                .collect()
        } else {
            order.chunks(PATCH).map(cone_of).collect()
        };
        let centre = cones.iter().map(|x| x.0).collect();
        let axis = cones.iter().map(|x| x.1).collect();
        let cone = cones.iter().map(|x| x.2).collect();
        let e_range = cones.iter().map(|x| x.3).collect();
        let padded = n_p * PATCH;
        let column = |k: usize, pad: f64| -> Vec<f64> {
            let mut c: Vec<f64> = order.iter().map(|&f| planes[f as usize][k]).collect();
            c.resize(padded, pad);
            c
        };
        Self {
            nx: column(0, 0.0),
            ny: column(1, 0.0),
            nz: column(2, 0.0),
            d: column(3, f64::INFINITY),
            centre,
            axis,
            cone,
            e_range,
            layout,
        }
    }

    /// The face and edge grouping (shared by meshes with the same faces).
    pub(crate) fn layout(&self) -> &Arc<PatchLayout> {
        &self.layout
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

    /// Number of faces in patch `p`.
    #[inline]
    pub(crate) fn patch_len(&self, p: usize) -> usize {
        ((p + 1) * PATCH).min(self.layout.n_faces) - p * PATCH
    }

    /// Length of the facing array of [`facing`](Self::facing): whole patches. Also the
    /// position that stands for "no face" in [`edge_faces`](Self::edge_faces).
    pub(crate) fn padded_len(&self) -> usize {
        self.nx.len()
    }

    /// The facing of the faces of the patches `first .. first + status.len()` towards `s`, in
    /// patch order: `out[i] = 1` when the face at position `64 first + i` faces the point,
    /// else 0. `status` (one per patch, from [`classify`](Self::classify)) says which patches
    /// are decided as a whole; the others are tested face by face and turned `Front`/`Back`
    /// when all their faces agree after all.
    ///
    /// # Panics
    /// If the patches are out of range or `out.len() != 64 status.len()`.
    pub(crate) fn facing(&self, s: P3, first: usize, status: &mut [PatchFacing], out: &mut [u8]) {
        assert!(first + status.len() <= self.len());
        assert_eq!(out.len(), PATCH * status.len());
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above)
            unsafe { facing_avx2(self, s, first, status, out) };
            return;
        }
        facing_generic(self, s, first, status, out);
    }

    /// All the edges of patch `p` (internal, then grouped), a range of
    /// [`edge_faces`](Self::edge_faces).
    #[inline]
    pub(crate) fn patch_range(&self, p: usize) -> Range<usize> {
        self.layout.ptr[p] as usize..self.layout.ptr[p + 1] as usize
    }

    /// The edges of patch `p` shared with other patches, grouped by the patch of their other
    /// face (`u32::MAX` for boundary and non-manifold edges), as ranges of
    /// [`edge_faces`](Self::edge_faces) and [`edge_ids`](Self::edge_ids) (its internal
    /// edges come first in [`patch_range`](Self::patch_range)).
    #[inline]
    pub(crate) fn patch_groups(&self, p: usize) -> impl Iterator<Item = (u32, Range<usize>)> + '_ {
        let l = &self.layout;
        let gs = &l.groups[l.gptr[p] as usize..l.gptr[p + 1] as usize];
        let mut start = l.split[p] as usize;
        gs.iter().map(move |&(q, end)| {
            let r = start..end as usize;
            start = end as usize;
            (q, r)
        })
    }

    /// Per edge (in the order of [`patch_range`](Self::patch_range)): the positions of its
    /// two faces in patch order; [`padded_len`](Self::padded_len) stands for no face (both
    /// for a non-manifold edge).
    #[inline]
    pub(crate) fn edge_faces(&self) -> &[[u32; 2]] {
        &self.layout.edge_faces
    }

    /// Appends to `out` the edges of `range` (of [`edge_faces`](Self::edge_faces)) whose two
    /// faces differ in `facing` — the output of [`facing`](Self::facing) followed by the
    /// sentinel's byte (a value that is neither 0 nor 1) and [`FACING_SLACK`] bytes.
    ///
    /// # Panics
    /// If `facing.len() != self.padded_len() + 1 + FACING_SLACK`.
    pub(crate) fn differing(&self, facing: &[u8], range: Range<usize>, out: &mut Vec<u32>) {
        assert_eq!(facing.len(), self.padded_len() + 1 + FACING_SLACK);
        let ef = &self.edge_faces()[range.clone()];
        #[cfg(target_arch = "x86_64")]
        if crate::simd::avx512_available() && facing.len() < i32::MAX as usize {
            // SAFETY: the CPU has AVX-512F; every position in `edge_faces` is at most the
            // sentinel `padded_len()` (by construction), so each 4-byte gather stays inside
            // `facing`.
            unsafe { differing_avx512(ef, facing, range.start as u32, out) };
            return;
        }
        for (k, &[a, b]) in ef.iter().enumerate() {
            if facing[a as usize] != facing[b as usize] {
                out.push((range.start + k) as u32);
            }
        }
    }

    /// Per edge (in the order of [`patch_range`](Self::patch_range)): its index in the
    /// mesh's topology.
    #[inline]
    pub(crate) fn edge_ids(&self) -> &[u32] {
        &self.layout.edge_ids
    }
}

/// Whether the face of the plane `[nx, ny, nz, d]` (`[n, n · v₀]`, see
/// [`TriMesh::face_planes`]) faces the point `s`: the one expression of the facing test, so
/// that the silhouettes made with and without the patches decide every face alike (scalars,
/// so that the patches' loop stays vectorized).
#[inline(always)]
pub(crate) fn faces_point(nx: f64, ny: f64, nz: f64, d: f64, s: P3) -> bool {
    nx * s[0] + ny * s[1] + nz * s[2] > d
}

/// Bytes of slack [`FacePatches::differing`] needs after the sentinel of the facing array (its vector path
/// reads 4 bytes per face position).
pub(crate) const FACING_SLACK: usize = 3;

/// [`FacePatches::differing`], 16 edges at a time: both faces' bytes gathered as 32-bit words, compared in
/// their low byte, the indices of the differing edges compress-stored.
///
/// # Safety
/// The CPU has AVX-512F; every position in `ef` is below `facing.len() - 3`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn differing_avx512(ef: &[[u32; 2]], facing: &[u8], start: u32, out: &mut Vec<u32>) {
    use std::arch::x86_64::*;
    let n = ef.len();
    out.reserve(n);
    let flat = ef.as_flattened();
    let even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
    let odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
    let iota = _mm512_set_epi32(15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0);
    let low = _mm512_set1_epi32(0xff);
    let base = facing.as_ptr();
    let mut len = out.len();
    let mut k = 0;
    while k + 16 <= n {
        // SAFETY: `flat[2k .. 2k + 32]` is in bounds; the gathers stay inside `facing` (the
        // caller's guarantee); `out` has room for `n` more.
        unsafe {
            let lo = _mm512_loadu_si512(flat.as_ptr().add(2 * k).cast());
            let hi = _mm512_loadu_si512(flat.as_ptr().add(2 * k + 16).cast());
            let a = _mm512_permutex2var_epi32(lo, even, hi);
            let b = _mm512_permutex2var_epi32(lo, odd, hi);
            let fa = _mm512_i32gather_epi32::<1>(a, base.cast());
            let fb = _mm512_i32gather_epi32::<1>(b, base.cast());
            let x = _mm512_and_si512(_mm512_xor_si512(fa, fb), low);
            let m = _mm512_test_epi32_mask(x, x);
            let ids = _mm512_add_epi32(_mm512_set1_epi32((start + k as u32) as i32), iota);
            _mm512_mask_compressstoreu_epi32(out.as_mut_ptr().add(len).cast(), m, ids);
            len += m.count_ones() as usize;
        }
        k += 16;
    }
    // SAFETY: the first `len` entries were written above (or before).
    unsafe { out.set_len(len) };
    for (j, &[a, b]) in ef[k..].iter().enumerate() {
        if facing[a as usize] != facing[b as usize] {
            out.push(start + (k + j) as u32);
        }
    }
}

#[inline(always)]
fn facing_generic(
    fp: &FacePatches,
    s: P3,
    first: usize,
    status: &mut [PatchFacing],
    out: &mut [u8],
) {
    for (k, (st, o)) in status
        .iter_mut()
        .zip(out.chunks_exact_mut(PATCH))
        .enumerate()
    {
        let p = first + k;
        match *st {
            PatchFacing::Front => o.fill(1),
            PatchFacing::Back => o.fill(0),
            PatchFacing::Mixed => {
                let r = p * PATCH..(p + 1) * PATCH;
                let (nx, ny, nz, d) = (
                    &fp.nx[r.clone()],
                    &fp.ny[r.clone()],
                    &fp.nz[r.clone()],
                    &fp.d[r],
                );
                for i in 0..PATCH {
                    o[i] = faces_point(nx[i], ny[i], nz[i], d[i], s) as u8;
                }
                let n = fp.patch_len(p);
                let front = o[..n].iter().map(|&x| x as usize).sum::<usize>();
                if front == 0 {
                    *st = PatchFacing::Back;
                } else if front == n {
                    *st = PatchFacing::Front;
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn facing_avx2(fp: &FacePatches, s: P3, first: usize, status: &mut [PatchFacing], out: &mut [u8]) {
    facing_generic(fp, s, first, status, out)
}
