//! Projected silhouettes: the contour generator of a mesh seen from a view's source — the
//! edges between a face that faces the source and one that faces away, plus the mesh's
//! boundary edges — chained into polylines, every point tied to its mesh vertex (the 2D
//! templates with 2D–3D correspondence).

use super::View;
use crate::mesh::patches::{faces_point, FacePatches, PatchFacing, FACING_SLACK};
use crate::mesh::{TriMesh, NO_FACE, P3};
use faer::MatRef;
use rayon::prelude::*;
use std::ops::Range;

/// One chained contour.
#[derive(Debug, Clone, PartialEq)]
pub struct Contour {
    /// Mesh vertex of each point, `(M,)`.
    pub vertices: Vec<u32>,
    /// Pixel coordinates `(u, v)` of each point, `(M, 2)`.
    pub points: Vec<[f64; 2]>,
    /// World position of each point, `(M, 3)`.
    pub points3d: Vec<P3>,
    /// For each point, the mesh edge to the next point (`(M, 2)` vertex pairs; for an open
    /// contour the last entry repeats the last segment; where [`gap`](Self::gap) is set, the
    /// two vertices the outer contour jumps between).
    pub mesh_edges: Vec<[u32; 2]>,
    /// Whether the polyline is closed (the last point connects to the first).
    pub closed: bool,
    /// Per segment: whether it is a boundary edge of the mesh (an open end such as a cut
    /// femoral shaft), not a front/back-facing fold.
    pub on_boundary: Vec<bool>,
    /// Per segment: whether it bridges two pieces of the outer contour (`outer_only`) where
    /// the projected contour curves cross — not a mesh edge.
    pub gap: Vec<bool>,
}

/// The silhouette of `mesh` seen in `view`.
///
/// * `outer_only`: keep only the edges on the outer boundary of the projected shape (those
///   next to which a ray from the source misses the mesh), chained and closed across the
///   crossings of the projected contour curves — the outer contour templates of 2D/3D femur reconstruction (Dong et al.).
///
/// Edges with an end behind the source are ignored: a view that sees the mesh outside its
/// image still gives its contours (in pixels beyond the image).
///
/// The contours depend on the geometry alone, in a fixed order: open chains from their end
/// and junction vertices in vertex order, then loops from their first edge in the
/// [`Topology`](crate::mesh::Topology)'s order. The first few silhouettes of a mesh test
/// every face's plane; a mesh seen in more builds its face patches, whose normal cones decide
/// most faces a patch at a time — with the same result.
///
/// # Errors
/// [`crate::Error::InvalidArgument`] naming `view` when the whole mesh lies behind the
/// source (see [`View::check_sees`]).
pub fn silhouette(mesh: &TriMesh, view: &View, outer_only: bool) -> crate::Result<Vec<Contour>> {
    Ok(silhouette_packed(mesh, view, outer_only)?.contours())
}

/// [`silhouette`], packed into flat arrays ([`PackedSilhouette`]).
///
/// # Errors
/// As [`silhouette`].
pub fn silhouette_packed(
    mesh: &TriMesh,
    view: &View,
    outer_only: bool,
) -> crate::Result<PackedSilhouette> {
    view.check_sees("view", mesh.vertices().iter().copied())?;
    let s = view.source();
    let verts = mesh.vertices();
    // the fold and boundary edges, in the topology's order whichever way they were found (so
    // that the chains are a function of the geometry alone)
    let ids = match mesh.silhouette_patches() {
        Some(patches) => contour_edges_by_patch(patches, s),
        None => contour_edges_by_face(mesh, s),
    };
    // edges with an end behind the source are left out (the depth row of `P`)
    let w = view.matrix()[2];
    let in_front = |v: u32| {
        let x = verts[v as usize];
        w[0] * x[0] + w[1] * x[1] + w[2] * x[2] + w[3] > 0.0
    };
    let (te, tf) = (mesh.topology().edges(), mesh.topology().edge_face_pairs());
    let mut edges: Vec<([u32; 2], bool)> = ids
        .iter()
        .map(|&e| (te[e as usize], tf[e as usize][1] == NO_FACE))
        .filter(|(e, _)| in_front(e[0]) && in_front(e[1]))
        .collect();
    if outer_only && !edges.is_empty() {
        // the BVH built once here, not by the first of the parallel ray casts
        mesh.parry();
        let keep: Vec<bool> = edges
            .par_iter()
            .map(|(e, _)| on_outer_boundary(mesh, view, *e))
            .collect();
        edges = edges
            .into_iter()
            .zip(keep)
            .filter(|(_, k)| *k)
            .map(|(e, _)| e)
            .collect();
    }
    let mut chains = chain(&edges);
    let px = |v: u32| view.project_point(verts[v as usize]).0;
    if outer_only {
        chains = Chains::from_vec(close_gaps(chains.into_vec(), &px));
    }
    // packed: the chains' flat arrays, and each point's pixel, position and next edge
    let mut mesh_edges = Vec::with_capacity(chains.vs.len());
    for i in 0..chains.len() {
        let vs = &chains.vs[chains.vs_off[i]..chains.vs_off[i + 1]];
        let m = vs.len();
        mesh_edges.extend(vs.windows(2).map(|w| [w[0], w[1]]));
        mesh_edges.push(if chains.closed[i] {
            [vs[m - 1], vs[0]]
        } else if m >= 2 {
            [vs[m - 2], vs[m - 1]]
        } else {
            [vs[0], vs[0]]
        });
    }
    Ok(PackedSilhouette {
        points: chains.vs.iter().map(|&v| px(v)).collect(),
        points3d: chains.vs.iter().map(|&v| verts[v as usize]).collect(),
        mesh_edges,
        on_boundary: chains.segs.iter().map(|k| *k == Seg::Boundary).collect(),
        gap: chains.segs.iter().map(|k| *k == Seg::Gap).collect(),
        offsets: chains.vs_off,
        segment_offsets: chains.seg_off,
        vertices: chains.vs,
        closed: chains.closed,
    })
}

/// The fold and boundary edges seen from `s` (their topology indices, ascending), by a plane
/// test of every face and a look at every edge: no patches to build, for a mesh seen once.
fn contour_edges_by_face(mesh: &TriMesh, s: P3) -> Vec<u32> {
    // the patches' test (`faces_point`); one more byte (2,
    // neither facing) stands for a missing face, so that one comparison finds the boundary
    // edges (`[f, NO_FACE]`) and never a non-manifold one (`[NO_FACE, NO_FACE]`)
    let planes = mesh.face_planes();
    let nf = planes.len() as u32;
    let mut facing: Vec<u8> = planes
        .iter()
        .map(|p| faces_point(p[0], p[1], p[2], p[3], s) as u8)
        .collect();
    facing.push(2);
    // branch-free (which edges differ is not predictable): each edge index is written, and
    // kept when its faces differ, a block at a time
    let mut out = Vec::new();
    let mut block = [0u32; 1024];
    for (c, pairs) in mesh.topology().edge_face_pairs().chunks(1024).enumerate() {
        let mut len = 0;
        for (k, &[a, b]) in pairs.iter().enumerate() {
            block[len] = (c * 1024 + k) as u32;
            len += usize::from(facing[a.min(nf) as usize] != facing[b.min(nf) as usize]);
        }
        out.extend_from_slice(&block[..len]);
    }
    out
}

/// As [`contour_edges_by_face`], with the normal cones of the face patches: a patch that
/// wholly faces the source (or wholly faces away) has no contour edge inside; only the edges
/// of mixed patches and the edges between patches of different facing are tested face by
/// face.
fn contour_edges_by_patch(patches: &FacePatches, s: P3) -> Vec<u32> {
    let mut status: Vec<PatchFacing> = (0..patches.len()).map(|p| patches.classify(p, s)).collect();
    // each face's facing as a byte, in patch order: filled for uniform patches, a plane test
    // per face (once) for the others — which turn out uniform after all when the cone test
    // was only conservative
    // one more byte for "no face" (see `FacePatches::edge_faces`), equal to no facing
    let sentinel = patches.padded_len();
    let mut facing = vec![0u8; sentinel + 1 + FACING_SLACK];
    facing[sentinel] = 2;
    // (one thread: for two, rayon's hand-over cost more than the half it saved on a
    // 38k-face vertebra)
    patches.facing(s, 0, &mut status, &mut facing[..sentinel]);
    // the edges to test: every edge of a mixed patch, the edges between patches of different
    // facing, the boundary edges (merged into runs, patches being contiguous)
    let mut runs: Vec<Range<usize>> = Vec::new();
    let mut add = |r: Range<usize>| match runs.last_mut() {
        Some(last) if last.end == r.start => last.end = r.end,
        _ if r.is_empty() => {}
        _ => runs.push(r),
    };
    for p in 0..patches.len() {
        if status[p] == PatchFacing::Mixed {
            add(patches.patch_range(p));
        } else {
            for (q, es) in patches.patch_groups(p) {
                if q == u32::MAX || status[q as usize] != status[p] {
                    add(es);
                }
            }
        }
    }
    // the candidates: faces of different facing (or a boundary edge, against the sentinel)
    let mut candidates: Vec<u32> = Vec::new();
    for r in runs {
        patches.differing(&facing, r, &mut candidates);
    }
    // back to the topology's order: the candidates' edge indices as bits, read in order
    let ids = patches.edge_ids();
    let mut bits = vec![0u64; ids.len().div_ceil(64)];
    for &k in &candidates {
        let e = ids[k as usize] as usize;
        bits[e / 64] |= 1 << (e % 64);
    }
    let mut out = Vec::with_capacity(candidates.len());
    for (w, &word) in bits.iter().enumerate() {
        let mut x = word;
        while x != 0 {
            out.push((64 * w) as u32 + x.trailing_zeros());
            x &= x - 1;
        }
    }
    out
}

/// The contours of a silhouette in flat arrays (see [`Contour`] for the fields): contour `i`
/// holds the points `offsets[i]..offsets[i + 1]` and the segments
/// `segment_offsets[i]..segment_offsets[i + 1]` — thousands of fragments of a noisy surface
/// cost a few vectors, not six each.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PackedSilhouette {
    /// `(n + 1,)` point offsets.
    pub offsets: Vec<usize>,
    /// `(n + 1,)` segment offsets.
    pub segment_offsets: Vec<usize>,
    /// `(P,)` mesh vertex of each point.
    pub vertices: Vec<u32>,
    /// `(P, 2)` pixels.
    pub points: Vec<[f64; 2]>,
    /// `(P, 3)` world positions.
    pub points3d: Vec<P3>,
    /// `(P, 2)` the mesh edge from each point to the next.
    pub mesh_edges: Vec<[u32; 2]>,
    /// `(n,)` whether each contour is closed.
    pub closed: Vec<bool>,
    /// `(S,)` per segment: a mesh boundary edge.
    pub on_boundary: Vec<bool>,
    /// `(S,)` per segment: a bridge of the outer contour.
    pub gap: Vec<bool>,
}

impl PackedSilhouette {
    /// Number of contours.
    pub fn len(&self) -> usize {
        self.closed.len()
    }

    /// Whether there is no contour.
    pub fn is_empty(&self) -> bool {
        self.closed.is_empty()
    }

    /// Contour `i` as its own vectors.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn contour(&self, i: usize) -> Contour {
        let (a, b) = (self.offsets[i], self.offsets[i + 1]);
        let (sa, sb) = (self.segment_offsets[i], self.segment_offsets[i + 1]);
        Contour {
            vertices: self.vertices[a..b].to_vec(),
            points: self.points[a..b].to_vec(),
            points3d: self.points3d[a..b].to_vec(),
            mesh_edges: self.mesh_edges[a..b].to_vec(),
            closed: self.closed[i],
            on_boundary: self.on_boundary[sa..sb].to_vec(),
            gap: self.gap[sa..sb].to_vec(),
        }
    }

    /// Every contour as its own vectors.
    pub fn contours(&self) -> Vec<Contour> {
        (0..self.len()).map(|i| self.contour(i)).collect()
    }
}

/// Whether a ray from the source just beside the projected edge misses the mesh on one side.
fn on_outer_boundary(mesh: &TriMesh, view: &View, e: [u32; 2]) -> bool {
    let verts = mesh.vertices();
    let (a, b) = (
        view.project_point(verts[e[0] as usize]).0,
        view.project_point(verts[e[1] as usize]).0,
    );
    let d = [b[0] - a[0], b[1] - a[1]];
    let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
    let n = if len > 0.0 {
        [-d[1] / len, d[0] / len]
    } else {
        [1.0, 0.0]
    };
    let delta = if len > 0.0 {
        (0.25 * len).clamp(1e-3, 0.25)
    } else {
        0.25
    };
    let s = view.source();
    let misses = |side: f64| {
        let q = [mid[0] + side * delta * n[0], mid[1] + side * delta * n[1]];
        let dir = view.ray_direction(q);
        let o = [s[0], s[1], s[2]];
        let om = MatRef::from_row_major_slice(&o, 1, 3);
        let dm = MatRef::from_row_major_slice(&dir, 1, 3);
        mesh.ray_cast(om, dm, f64::INFINITY)
            .map(|(t, _)| t[0].is_infinite())
            .unwrap_or(false)
    };
    misses(1.0) != misses(-1.0) || (misses(1.0) && misses(-1.0))
}

/// What a segment of a chain is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Seg {
    Fold,
    Boundary,
    Gap,
}

type Chain = (Vec<u32>, bool, Vec<Seg>);

/// Chains in flat arrays: chain `i` has the vertices `vs[vs_off[i]..vs_off[i + 1]]` and the
/// segments `segs[seg_off[i]..seg_off[i + 1]]`.
#[derive(Debug, Clone)]
struct Chains {
    vs: Vec<u32>,
    vs_off: Vec<usize>,
    segs: Vec<Seg>,
    seg_off: Vec<usize>,
    closed: Vec<bool>,
}

impl Chains {
    fn with_capacity(n_edges: usize) -> Self {
        Self {
            vs: Vec::with_capacity(n_edges + 16),
            vs_off: vec![0],
            segs: Vec::with_capacity(n_edges),
            seg_off: vec![0],
            closed: Vec::new(),
        }
    }

    fn len(&self) -> usize {
        self.closed.len()
    }

    /// Ends the chain begun at `vs.len() == v0` (kept when it is closed or has two points).
    fn finish(&mut self, v0: usize, s0: usize, closed: bool) {
        if closed || self.vs.len() - v0 > 1 {
            self.vs_off.push(self.vs.len());
            self.seg_off.push(self.segs.len());
            self.closed.push(closed);
        } else {
            self.vs.truncate(v0);
            self.segs.truncate(s0);
        }
    }

    fn into_vec(self) -> Vec<Chain> {
        (0..self.len())
            .map(|i| {
                (
                    self.vs[self.vs_off[i]..self.vs_off[i + 1]].to_vec(),
                    self.closed[i],
                    self.segs[self.seg_off[i]..self.seg_off[i + 1]].to_vec(),
                )
            })
            .collect()
    }

    fn from_vec(chains: Vec<Chain>) -> Self {
        let mut c = Self::with_capacity(0);
        for (vs, closed, segs) in chains {
            let (v0, s0) = (c.vs.len(), c.segs.len());
            c.vs.extend(vs);
            c.segs.extend(segs);
            c.finish(v0, s0, closed);
        }
        c
    }
}

/// Chains edges into polylines: open chains between vertices of degree ≠ 2 first, then loops.
fn chain(edges: &[([u32; 2], bool)]) -> Chains {
    // Edge ends sorted by vertex (packed keys: vertex, edge, side), so the ends at a vertex
    // form a group; each end knows its group and the other end of its edge: walking is O(1)
    // per step, with no hashing.
    let n = edges.len();
    // sorted by vertex: a stable radix sort of the ends on their vertex bits (8 at a time),
    // O(E) without touching an array the size of the mesh; generated in edge, side order, the
    // ends at a vertex stay in that order — the packed keys' order
    let key =
        |i: usize, side: usize| ((edges[i].0[side] as u64) << 32) | ((i as u64) << 1) | side as u64;
    let max_v = edges.iter().map(|(e, _)| e[0].max(e[1])).max().unwrap_or(0);
    let mut ends: Vec<u64> = (0..n).flat_map(|i| [key(i, 0), key(i, 1)]).collect();
    radix_sort_by_vertex(&mut ends, 32 - max_v.leading_zeros());
    debug_assert!(ends.windows(2).all(|w| w[0] < w[1]));
    let vertex = |k: usize| (ends[k] >> 32) as u32;
    let edge = |k: usize| ((ends[k] & 0xffff_ffff) >> 1) as usize;
    let mut group = vec![(0u32, 0u32); ends.len()]; // (first end, count) of each end's vertex
    let mut other = vec![0u32; ends.len()]; // the end at the edge's other vertex
    let mut at = vec![[0u32; 2]; n]; // each edge's two ends, by side
    let mut starts: Vec<usize> = Vec::new(); // groups not of exactly two ends
    let mut k = 0;
    while k < ends.len() {
        let v = vertex(k);
        let mut m = k + 1;
        while m < ends.len() && vertex(m) == v {
            m += 1;
        }
        for j in k..m {
            group[j] = (k as u32, (m - k) as u32);
            at[edge(j)][(ends[j] & 1) as usize] = j as u32;
        }
        if m - k != 2 {
            starts.push(k);
        }
        k = m;
    }
    for (i, a) in at.iter().enumerate() {
        debug_assert!(edge(a[0] as usize) == i && edge(a[1] as usize) == i);
        other[a[0] as usize] = a[1];
        other[a[1] as usize] = a[0];
    }
    let mut used = vec![false; n];
    let mut out = Chains::with_capacity(n);
    let walk = |first: usize, used: &mut Vec<bool>, out: &mut Chains| {
        let (v0, s0) = (out.vs.len(), out.segs.len());
        let start = vertex(first);
        out.vs.push(start);
        let (mut g0, mut gn) = group[first];
        let mut closed = false;
        loop {
            let next = (g0..g0 + gn).map(|j| j as usize).find(|&j| !used[edge(j)]);
            let Some(j) = next else { break };
            let ei = edge(j);
            used[ei] = true;
            out.segs.push(if edges[ei].1 {
                Seg::Boundary
            } else {
                Seg::Fold
            });
            let o = other[j] as usize;
            let nv = vertex(o);
            if nv == start {
                closed = true;
                break;
            }
            out.vs.push(nv);
            (g0, gn) = group[o];
            if gn != 2 {
                break;
            }
        }
        out.finish(v0, s0, closed);
    };
    // chains start at the vertices that are not on exactly two contour edges (ends,
    // junctions), in vertex order; what is left are closed loops
    for &g in &starts {
        let (g0, gn) = group[g];
        while (g0..g0 + gn).any(|j| !used[edge(j as usize)]) {
            walk(g, &mut used, &mut out);
        }
    }
    for i in 0..n {
        if !used[i] {
            walk(at[i][0] as usize, &mut used, &mut out);
        }
    }
    out
}

/// Sorts `keys` stably by their bits `32 .. 32 + bits` (LSD radix, 8-bit digits). Each pass
/// works on four quarters of the keys at once, each with its own counters (stable: quarter
/// `q`'s slots of a digit follow those of the quarters before it), so that runs of keys with
/// the same digit — the ends of consecutive contour edges — do not serialize on one counter.
fn radix_sort_by_vertex(keys: &mut Vec<u64>, bits: u32) {
    const DIGIT: u32 = 8;
    const B: usize = 1 << DIGIT;
    const Q: usize = 4;
    let n = keys.len();
    let quarter = n.div_ceil(Q);
    let mut buf = vec![0u64; n];
    let mut shift = 32;
    while shift < 32 + bits {
        let digit = |k: u64| ((k >> shift) & (B as u64 - 1)) as usize;
        let mut count = [[0u32; B]; Q];
        for (q, part) in keys.chunks(quarter.max(1)).enumerate() {
            for &k in part {
                count[q][digit(k)] += 1;
            }
        }
        // exclusive prefix over (digit, quarter)
        let mut sum = 0u32;
        for d in 0..B {
            for c in count.iter_mut() {
                (c[d], sum) = (sum, sum + c[d]);
            }
        }
        let [c0, c1, c2, c3] = &mut count;
        let (k0, rest) = keys.split_at(quarter.min(n));
        let (k1, rest) = rest.split_at(quarter.min(rest.len()));
        let (k2, k3) = rest.split_at(quarter.min(rest.len()));
        // the four quarters in lockstep (the last ones may be shorter)
        for i in 0..quarter {
            for (c, part) in [
                (&mut *c0, k0),
                (&mut *c1, k1),
                (&mut *c2, k2),
                (&mut *c3, k3),
            ] {
                if let Some(&k) = part.get(i) {
                    let slot = &mut c[digit(k)];
                    buf[*slot as usize] = k;
                    *slot += 1;
                }
            }
        }
        std::mem::swap(keys, &mut buf);
        shift += DIGIT;
    }
}

/// Joins open chains end to end (nearest ends in the image first) into closed loops.
fn close_gaps(chains: Vec<Chain>, px: &dyn Fn(u32) -> [f64; 2]) -> Vec<Chain> {
    let (mut closed, mut open): (Vec<Chain>, Vec<Chain>) = chains.into_iter().partition(|c| c.1);
    let dist = |a: u32, b: u32| {
        if a == b {
            return 0.0;
        }
        let (p, q) = (px(a), px(b));
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
    };
    while let Some(mut cur) = open.pop() {
        loop {
            let end = *cur.0.last().expect("chains are not empty");
            let start = cur.0[0];
            // best continuation: another chain's end (either direction), or closing on itself
            let mut best: Option<(f64, usize, bool)> = None;
            for (i, c) in open.iter().enumerate() {
                let (d0, d1) = (dist(end, c.0[0]), dist(end, *c.0.last().unwrap()));
                if best.is_none_or(|b| d0 < b.0) {
                    best = Some((d0, i, false));
                }
                if best.is_none_or(|b| d1 < b.0) {
                    best = Some((d1, i, true));
                }
            }
            let self_d = dist(end, start);
            match best {
                Some((d, i, rev)) if d < self_d => {
                    let mut c = open.swap_remove(i);
                    if rev {
                        c.0.reverse();
                        c.2.reverse();
                    }
                    if c.0[0] == end {
                        // chains meeting at a junction vertex: no bridge, no repeated point
                        c.0.remove(0);
                    } else {
                        cur.2.push(Seg::Gap);
                    }
                    cur.0.extend(c.0);
                    cur.2.extend(c.2);
                }
                _ => {
                    if end == start && cur.0.len() > 1 {
                        cur.0.pop(); // the loop came back to its first vertex
                    } else {
                        cur.2.push(Seg::Gap);
                    }
                    cur.1 = true;
                    // a loop needs three distinct points to enclose anything
                    if cur.0.len() >= 3 {
                        closed.push(cur);
                    }
                    break;
                }
            }
        }
    }
    closed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::test_meshes::sphere;
    use std::collections::HashSet;

    #[test]
    fn radix_sort_of_the_ends_is_stable_and_sorted() {
        let mut rng = crate::random::Rng::new(7);
        for (n, max_v) in [
            (0usize, 1u32),
            (1, 5),
            (7, 3),
            (1000, 40),
            (3001, 70_000),
            (4096, 1 << 20),
        ] {
            // keys as the chaining makes them: vertex, then the running (edge, side) index
            let keys: Vec<u64> = (0..n)
                .map(|i| ((rng.next_u64() % max_v as u64) << 32) | i as u64)
                .collect();
            let mut got = keys.clone();
            radix_sort_by_vertex(&mut got, 32 - max_v.leading_zeros());
            let mut want = keys;
            want.sort_unstable(); // the low bits are distinct and increasing: stable = sorted
            assert_eq!(got, want, "n = {n}, max_v = {max_v}");
        }
    }

    /// Contour edges by brute force: every edge whose two faces disagree on facing the source.
    fn brute(mesh: &TriMesh, s: P3) -> HashSet<[u32; 2]> {
        let facing: Vec<bool> = mesh
            .face_planes()
            .iter()
            .map(|p| p[0] * s[0] + p[1] * s[1] + p[2] * s[2] > p[3])
            .collect();
        let t = mesh.topology();
        t.edges()
            .iter()
            .zip(t.edge_face_pairs())
            .filter(|(_, fp)| fp[1] == NO_FACE || facing[fp[0] as usize] != facing[fp[1] as usize])
            .map(|(e, _)| *e)
            .collect()
    }

    #[test]
    fn normal_cone_culling_finds_exactly_the_contour_edges() {
        // a bumpy, non-convex closed surface, and the same with holes (boundary edges, found
        // against the facing array's sentinel)
        let mut meshes = corpus();
        meshes.truncate(2);
        assert!(!meshes[1].topology().boundary_edges().is_empty());
        for mesh in meshes {
            // the first few silhouettes test every face, later ones the patches' cones
            check_against_brute_force(&mesh);
            assert!(!mesh.has_face_patches());
            mesh.face_patches();
            check_against_brute_force(&mesh);
        }
    }

    /// Four cameras around the origin: far, oblique, close and inside the bumpy sphere.
    fn views() -> Vec<(P3, View)> {
        let sources: [P3; 4] = [
            [0.0, -300.0, 0.0],
            [120.0, 80.0, -60.0],
            [0.0, 0.0, 14.0],
            [2.0, 1.0, 0.5],
        ];
        sources
            .iter()
            .map(|src| {
                // camera looking from `src` at the origin
                let z = {
                    let l = (src[0] * src[0] + src[1] * src[1] + src[2] * src[2]).sqrt();
                    [-src[0] / l, -src[1] / l, -src[2] / l]
                };
                let up = if z[2].abs() < 0.9 {
                    [0.0, 0.0, 1.0]
                } else {
                    [1.0, 0.0, 0.0]
                };
                let x = crate::mesh::cross(z, up);
                let xl = crate::mesh::norm(x);
                let x = [x[0] / xl, x[1] / xl, x[2] / xl];
                let y = crate::mesh::cross(z, x);
                let r = [x, y, z];
                let t: P3 = [0, 1, 2].map(|k| -crate::mesh::dot(r[k], *src));
                let view = View::from_intrinsics(
                    [[800.0, 0.0, 256.0], [0.0, 800.0, 256.0], [0.0, 0.0, 1.0]],
                    r,
                    t,
                    512,
                    512,
                )
                .unwrap();
                (*src, view)
            })
            .collect()
    }

    /// The bumpy sphere of the brute-force test, closed, holed (every 7th face left out), and
    /// with noise on its vertices (hundreds of fragments).
    fn corpus() -> Vec<TriMesh> {
        let base = sphere(10.0, 4);
        let mut rng = crate::random::Rng::new(3);
        let bumpy: Vec<P3> = base
            .vertices()
            .iter()
            .map(|v| {
                let r = 1.0 + 0.25 * (3.0 * v[0] / 10.0).sin() * (2.0 * v[1] / 10.0).cos();
                [v[0] * r * 1.4, v[1] * r, v[2] * r * 0.8]
            })
            .collect();
        let noisy: Vec<P3> = bumpy
            .iter()
            .map(|v| std::array::from_fn(|i| v[i] + 0.15 * rng.normal()))
            .collect();
        let holed: Vec<[u32; 3]> = base
            .faces()
            .iter()
            .enumerate()
            .filter(|(k, _)| k % 7 != 3)
            .map(|(_, f)| *f)
            .collect();
        vec![
            TriMesh::from_vec(bumpy.clone(), base.faces().to_vec()).unwrap(),
            TriMesh::from_vec(bumpy, holed).unwrap(),
            TriMesh::from_vec(noisy, base.faces().to_vec()).unwrap(),
        ]
    }

    #[test]
    fn the_chains_do_not_depend_on_how_the_edges_were_found() {
        for mesh in corpus() {
            for (i, (src, view)) in views().into_iter().enumerate() {
                // a mesh seen for the first time: a plane test of every face
                let fresh =
                    TriMesh::from_vec(mesh.vertices().to_vec(), mesh.faces().to_vec()).unwrap();
                let by_face = silhouette_packed(&fresh, &view, false).unwrap();
                assert!(!fresh.has_face_patches(), "view {i}");
                // the same edges by the patches' normal cones, and the same chains
                assert_eq!(
                    contour_edges_by_face(&mesh, src),
                    contour_edges_by_patch(mesh.face_patches(), src),
                    "view {i}"
                );
                assert_eq!(silhouette_packed(&mesh, &view, false).unwrap(), by_face);
                // and with the patch layout of another shape (a fitting loop's iterate)
                let other: Vec<P3> = mesh
                    .vertices()
                    .iter()
                    .map(|v| [v[1] * 0.7, -v[0] * 1.2, v[2] + 0.3 * v[0]])
                    .collect();
                let other = mesh.with_vertices(other).unwrap();
                other.face_patches();
                let iterate = other.with_vertices(mesh.vertices().to_vec()).unwrap();
                iterate.face_patches();
                assert_eq!(silhouette_packed(&iterate, &view, false).unwrap(), by_face);
                // (the last source is inside the closed surfaces: nothing there)
                assert!(i == 3 || !by_face.is_empty(), "view {i}");
            }
        }
    }

    #[test]
    fn a_mesh_seen_again_builds_its_patches() {
        let mesh = sphere(10.0, 3);
        let (_, view) = views().swap_remove(0);
        let first = silhouette_packed(&mesh, &view, false).unwrap();
        for k in 0..crate::mesh::SILHOUETTES_BEFORE_PATCHES {
            assert!(!mesh.has_face_patches(), "after {k}");
            assert_eq!(silhouette_packed(&mesh, &view, false).unwrap(), first);
        }
        assert!(mesh.has_face_patches());
    }

    fn check_against_brute_force(mesh: &TriMesh) {
        for (i, (src, view)) in views().into_iter().enumerate() {
            let src = &src;
            let got: HashSet<[u32; 2]> = silhouette(mesh, &view, false)
                .unwrap()
                .iter()
                .flat_map(|c| {
                    let n = if c.closed {
                        c.vertices.len()
                    } else {
                        c.vertices.len() - 1
                    };
                    (0..n).map(move |k| {
                        let (a, b) = (c.vertices[k], c.vertices[(k + 1) % c.vertices.len()]);
                        [a.min(b), a.max(b)]
                    })
                })
                .collect();
            // in front of the source only
            let want: HashSet<[u32; 2]> = brute(mesh, *src)
                .into_iter()
                .filter(|e| {
                    e.iter()
                        .all(|&v| view.project_point(mesh.vertices()[v as usize]).1 > 0.0)
                })
                .collect();
            assert_eq!(got, want, "view {i}");
        }
    }
}
