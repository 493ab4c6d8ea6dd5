//! Projected silhouettes: the contour generator of a mesh seen from a view's source — the
//! edges between a face that faces the source and one that faces away, plus the mesh's
//! boundary edges — chained into polylines, every point tied to its mesh vertex (seed 002's 2D
//! templates with 2D–3D correspondence).

use super::View;
use crate::mesh::{TriMesh, NO_FACE, P3};
use faer::MatRef;
use rayon::prelude::*;
use std::collections::HashMap;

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
    /// contour the last entry repeats the last segment).
    pub mesh_edges: Vec<[u32; 2]>,
    /// Whether the polyline is closed (the last point connects to the first).
    pub closed: bool,
    /// Per segment: whether it is a boundary edge of the mesh (an open end such as a cut
    /// femoral shaft), not a front/back-facing fold.
    pub on_boundary: Vec<bool>,
}

/// The silhouette of `mesh` seen in `view`.
///
/// * `outer_only`: keep only the edges on the outer boundary of the projected shape (those
///   next to which a ray from the source misses the mesh), chained and closed across the
///   crossings of the projected contour curves — seed 002's outer templates.
///
/// Edges with an end behind the source are ignored: a view that does not see the mesh gives
/// no contours.
pub fn silhouette(mesh: &TriMesh, view: &View, outer_only: bool) -> Vec<Contour> {
    let s = view.source();
    let verts = mesh.vertices();
    // a face faces the source when the source is in front of its plane
    let facing: Vec<bool> = mesh
        .face_planes()
        .par_iter()
        .with_min_len(16384)
        .map(|p| p[0] * s[0] + p[1] * s[1] + p[2] * s[2] > p[3])
        .collect();
    let topo = mesh.topology();
    let in_front = |v: u32| view.project_point(verts[v as usize]).1 > 0.0;
    let mut edges: Vec<([u32; 2], bool)> = topo
        .edges()
        .par_iter()
        .with_min_len(16384)
        .zip(topo.edge_face_pairs())
        .filter_map(|(e, fp)| {
            let boundary = match *fp {
                [f, NO_FACE] if f != NO_FACE => true,
                [a, b] if a != NO_FACE && facing[a as usize] != facing[b as usize] => false,
                _ => return None,
            };
            (in_front(e[0]) && in_front(e[1])).then_some((*e, boundary))
        })
        .collect();
    if outer_only && !edges.is_empty() {
        let keep: Vec<bool> = edges.par_iter().map(|(e, _)| on_outer_boundary(mesh, view, *e)).collect();
        edges = edges.into_iter().zip(keep).filter(|(_, k)| *k).map(|(e, _)| e).collect();
    }
    let mut chains = chain(&edges);
    let px = |v: u32| view.project_point(verts[v as usize]).0;
    if outer_only {
        chains = close_gaps(chains, &px);
    }
    chains
        .into_iter()
        .map(|(vs, closed, bnd)| {
            let m = vs.len();
            let mesh_edges = (0..m)
                .map(|i| {
                    if i + 1 < m {
                        [vs[i], vs[i + 1]]
                    } else if closed {
                        [vs[i], vs[0]]
                    } else if m >= 2 {
                        [vs[m - 2], vs[m - 1]]
                    } else {
                        [vs[0], vs[0]]
                    }
                })
                .collect();
            Contour {
                points: vs.iter().map(|&v| px(v)).collect(),
                points3d: vs.iter().map(|&v| verts[v as usize]).collect(),
                vertices: vs,
                mesh_edges,
                closed,
                on_boundary: bnd,
            }
        })
        .collect()
}

/// Whether a ray from the source just beside the projected edge misses the mesh on one side.
fn on_outer_boundary(mesh: &TriMesh, view: &View, e: [u32; 2]) -> bool {
    let verts = mesh.vertices();
    let (a, b) = (view.project_point(verts[e[0] as usize]).0, view.project_point(verts[e[1] as usize]).0);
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

type Chain = (Vec<u32>, bool, Vec<bool>);

/// Chains edges into polylines: open chains between vertices of degree ≠ 2 first, then loops.
fn chain(edges: &[([u32; 2], bool)]) -> Vec<Chain> {
    let mut adj: HashMap<u32, Vec<(u32, usize)>> = HashMap::new();
    for (i, (e, _)) in edges.iter().enumerate() {
        adj.entry(e[0]).or_default().push((e[1], i));
        adj.entry(e[1]).or_default().push((e[0], i));
    }
    let mut used = vec![false; edges.len()];
    let mut out = Vec::new();
    let mut starts: Vec<u32> = adj
        .iter()
        .filter(|(_, n)| n.len() != 2)
        .map(|(v, _)| *v)
        .collect();
    starts.sort_unstable();
    let walk = |start: u32, used: &mut Vec<bool>| -> Option<Chain> {
        let mut vs = vec![start];
        let mut bnd = Vec::new();
        let mut cur = start;
        loop {
            let next = adj[&cur].iter().find(|(_, ei)| !used[*ei]).copied();
            let Some((nv, ei)) = next else { break };
            used[ei] = true;
            bnd.push(edges[ei].1);
            if nv == start {
                return Some((vs, true, bnd));
            }
            vs.push(nv);
            cur = nv;
            if adj[&cur].len() != 2 {
                break;
            }
        }
        (vs.len() > 1).then_some((vs, false, bnd))
    };
    for &s in &starts {
        while adj[&s].iter().any(|(_, ei)| !used[*ei]) {
            if let Some(c) = walk(s, &mut used) {
                out.push(c);
            }
        }
    }
    for i in 0..edges.len() {
        if !used[i] {
            if let Some(c) = walk(edges[i].0[0], &mut used) {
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
                    cur.2.push(false); // the gap
                    cur.0.extend(c.0);
                    cur.2.extend(c.2);
                }
                _ => {
                    cur.1 = cur.0.len() > 2;
                    if cur.1 {
                        cur.2.push(false);
                    }
                    closed.push(cur);
                    break;
                }
            }
        }
    }
    closed
}
