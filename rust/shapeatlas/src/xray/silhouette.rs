//! Projected silhouettes: the contour generator of a mesh seen from a view's source — the
//! edges between a face that faces the source and one that faces away, plus the mesh's
//! boundary edges — chained into polylines, every point tied to its mesh vertex (the 2D
//! templates with 2D–3D correspondence).

use super::View;
use crate::mesh::patches::{EdgeRecord, PatchFacing};
use crate::mesh::{TriMesh, P3};
use faer::MatRef;
use rayon::prelude::*;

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
    // Faces patches with normal cones: a patch that wholly faces the source (or wholly faces
    // away) has no contour edge inside; only the edges of mixed patches and the edges between
    // patches of different facing are tested face by face.
    let patches = mesh.face_patches();
    let mut status: Vec<PatchFacing> = (0..patches.len()).map(|p| patches.classify(p, s)).collect();
    // each face's facing as one bit, in patch order: whole words for uniform patches, a
    // plane test per face (once) for the others — which turn out uniform after all when the
    // cone test was only conservative
    let bits: Vec<u64> = (0..patches.len())
        .map(|p| match status[p] {
            PatchFacing::Front => u64::MAX,
            PatchFacing::Back => 0,
            PatchFacing::Mixed => {
                let b = patches.facing_bits(p, s);
                let full = patches.full_mask(p);
                if b == 0 {
                    status[p] = PatchFacing::Back;
                    0
                } else if b == full {
                    status[p] = PatchFacing::Front;
                    u64::MAX
                } else {
                    b
                }
            }
        })
        .collect();
    let facing = |pos: u32| (bits[(pos >> 6) as usize] >> (pos & 63)) & 1 == 1;
    let in_front = |v: u32| view.project_point(verts[v as usize]).1 > 0.0;
    let test = |r: &EdgeRecord| -> Option<([u32; 2], bool)> {
        let [fa, fb, v0, v1] = *r;
        if fa == u32::MAX {
            return None; // non-manifold
        }
        let boundary = if fb == u32::MAX {
            true
        } else if facing(fa) != facing(fb) {
            false
        } else {
            return None;
        };
        (in_front(v0) && in_front(v1)).then_some(([v0, v1], boundary))
    };
    let mut edges: Vec<([u32; 2], bool)> = Vec::new();
    for p in 0..patches.len() {
        let (internal, groups) = patches.patch_edges(p);
        let mixed = status[p] == PatchFacing::Mixed;
        if mixed {
            edges.extend(internal.iter().filter_map(test));
        }
        for (q, es) in groups {
            // between two patches facing the same uniform way there is no contour edge
            let same = !mixed && q != u32::MAX && status[q as usize] == status[p];
            if !same {
                edges.extend(es.iter().filter_map(test));
            }
        }
    }
    if outer_only && !edges.is_empty() {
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
        chains = close_gaps(chains, &px);
    }
    // packed: every contour's points in flat arrays, with offsets
    let n_points: usize = chains.iter().map(|c| c.0.len()).sum();
    let n_segments: usize = chains.iter().map(|c| c.2.len()).sum();
    let mut out = PackedSilhouette {
        offsets: Vec::with_capacity(chains.len() + 1),
        segment_offsets: Vec::with_capacity(chains.len() + 1),
        vertices: Vec::with_capacity(n_points),
        points: Vec::with_capacity(n_points),
        points3d: Vec::with_capacity(n_points),
        mesh_edges: Vec::with_capacity(n_points),
        closed: Vec::with_capacity(chains.len()),
        on_boundary: Vec::with_capacity(n_segments),
        gap: Vec::with_capacity(n_segments),
    };
    out.offsets.push(0);
    out.segment_offsets.push(0);
    for (vs, closed, kinds) in chains {
        let m = vs.len();
        out.mesh_edges.extend((0..m).map(|i| {
            if i + 1 < m {
                [vs[i], vs[i + 1]]
            } else if closed {
                [vs[i], vs[0]]
            } else if m >= 2 {
                [vs[m - 2], vs[m - 1]]
            } else {
                [vs[0], vs[0]]
            }
        }));
        out.points.extend(vs.iter().map(|&v| px(v)));
        out.points3d.extend(vs.iter().map(|&v| verts[v as usize]));
        out.vertices.extend_from_slice(&vs);
        out.closed.push(closed);
        out.on_boundary
            .extend(kinds.iter().map(|k| *k == Seg::Boundary));
        out.gap.extend(kinds.iter().map(|k| *k == Seg::Gap));
        out.offsets.push(out.vertices.len());
        out.segment_offsets.push(out.on_boundary.len());
    }
    Ok(out)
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

/// Chains edges into polylines: open chains between vertices of degree ≠ 2 first, then loops.
fn chain(edges: &[([u32; 2], bool)]) -> Vec<Chain> {
    // Edge ends sorted by vertex (packed keys: vertex, edge, side), so the ends at a vertex
    // form a group; each end knows its group and the other end of its edge: walking is O(1)
    // per step, with no hashing.
    let n = edges.len();
    // sorted by vertex: a counting sort (O(V + E)) when the contour has many edges for the
    // range of vertex ids (a noisy surface's thousands of fragments), else a comparison sort;
    // within a vertex the ends stay in edge order, then side order — the packed keys' order
    let key =
        |i: usize, side: usize| ((edges[i].0[side] as u64) << 32) | ((i as u64) << 1) | side as u64;
    let max_v = edges
        .iter()
        .map(|(e, _)| e[0].max(e[1]) as usize)
        .max()
        .unwrap_or(0);
    let ends: Vec<u64> = if 16 * n >= max_v {
        let mut start = vec![0u32; max_v + 2];
        for (e, _) in edges {
            start[e[0] as usize + 1] += 1;
            start[e[1] as usize + 1] += 1;
        }
        for v in 0..=max_v {
            start[v + 1] += start[v];
        }
        let mut ends = vec![0u64; 2 * n];
        for (i, (e, _)) in edges.iter().enumerate() {
            for side in 0..2 {
                let slot = &mut start[e[side] as usize];
                ends[*slot as usize] = key(i, side);
                *slot += 1;
            }
        }
        ends
    } else {
        let mut ends: Vec<u64> = (0..n).flat_map(|i| [key(i, 0), key(i, 1)]).collect();
        ends.sort_unstable();
        ends
    };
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
    let mut out = Vec::new();
    let walk = |first: usize, used: &mut Vec<bool>| -> Option<Chain> {
        let start = vertex(first);
        let mut vs = vec![start];
        let mut bnd = Vec::new();
        let (mut g0, mut gn) = group[first];
        loop {
            let next = (g0..g0 + gn).map(|j| j as usize).find(|&j| !used[edge(j)]);
            let Some(j) = next else { break };
            let ei = edge(j);
            used[ei] = true;
            bnd.push(if edges[ei].1 {
                Seg::Boundary
            } else {
                Seg::Fold
            });
            let o = other[j] as usize;
            let nv = vertex(o);
            if nv == start {
                return Some((vs, true, bnd));
            }
            vs.push(nv);
            (g0, gn) = group[o];
            if gn != 2 {
                break;
            }
        }
        (vs.len() > 1).then_some((vs, false, bnd))
    };
    // chains start at the vertices that are not on exactly two contour edges (ends,
    // junctions), in vertex order; what is left are closed loops
    for &g in &starts {
        let (g0, gn) = group[g];
        while (g0..g0 + gn).any(|j| !used[edge(j as usize)]) {
            if let Some(c) = walk(g, &mut used) {
                out.push(c);
            }
        }
    }
    for i in 0..n {
        if !used[i] {
            if let Some(c) = walk(at[i][0] as usize, &mut used) {
                out.push(c);
            }
        }
    }
    out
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
    use crate::mesh::NO_FACE;
    use std::collections::HashSet;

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
        // a bumpy, non-convex closed surface
        let base = sphere(10.0, 4);
        let verts: Vec<P3> = base
            .vertices()
            .iter()
            .map(|v| {
                let r = 1.0 + 0.25 * (3.0 * v[0] / 10.0).sin() * (2.0 * v[1] / 10.0).cos();
                [v[0] * r * 1.4, v[1] * r, v[2] * r * 0.8]
            })
            .collect();
        let mesh = TriMesh::from_vec(verts, base.faces().to_vec()).unwrap();
        let sources: [P3; 4] = [
            [0.0, -300.0, 0.0],
            [120.0, 80.0, -60.0],
            [0.0, 0.0, 14.0],
            [2.0, 1.0, 0.5],
        ];
        for (i, src) in sources.iter().enumerate() {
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
            let got: HashSet<[u32; 2]> = silhouette(&mesh, &view, false)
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
            let want: HashSet<[u32; 2]> = brute(&mesh, *src)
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
