//! Edges, adjacency and boundary loops of a triangle mesh.

use std::collections::HashMap;

/// Marks a missing face in [`Topology::edge_face_pairs`].
pub const NO_FACE: u32 = u32::MAX;

/// The combinatorial structure of a mesh, computed once.
#[derive(Debug, Clone)]
pub struct Topology {
    n_vertices: usize,
    /// unique undirected edges `(a < b)`, sorted
    edges: Vec<[u32; 2]>,
    /// for each edge, the faces that contain it (usually 1 or 2), in face order (CSR: edge
    /// `e` has `ef[ef_ptr[e]..ef_ptr[e + 1]]`)
    ef_ptr: Vec<u32>,
    ef: Vec<u32>,
    /// for each edge, how many faces traverse it `a → b` and `b → a`
    edge_dirs: Vec<[u32; 2]>,
    /// for each edge, its two faces (`NO_FACE` where missing; both for non-manifold edges)
    face_pairs: Vec<[u32; 2]>,
    /// vertex adjacency (CSR): neighbours of `v` are `adj[adj_ptr[v]..adj_ptr[v + 1]]`
    adj_ptr: Vec<usize>,
    adj: Vec<u32>,
    /// faces around each vertex (CSR)
    vf_ptr: Vec<usize>,
    vf: Vec<u32>,
}

impl Topology {
    /// The topology of `faces` over `n_vertices` vertices.
    ///
    /// # Panics
    /// With 1.4e9 faces or more (the edge-face offsets are `u32`).
    pub fn new(n_vertices: usize, faces: &[[u32; 3]]) -> Self {
        // every face side as (undirected edge key, face and direction), sorted: the sides of
        // an edge are then adjacent, edges in (a, b) order and their faces in face order
        // face indices are u32 with a direction bit, and the edge-face offsets u32
        assert!(
            3 * faces.len() < u32::MAX as usize,
            "at most 1.4e9 faces (got {})",
            faces.len()
        );
        // sorted in O(F + V): bucketed by their smaller vertex (a counting sort, in face
        // order), then each bucket — the few sides at one vertex — sorted on its own (the
        // order a sort of all the pairs gives; one sort of the 3F pairs was most of the time)
        let side = |f: &[u32; 3], k: usize| (f[k], f[(k + 1) % 3]);
        let mut start = vec![0usize; n_vertices + 1];
        for f in faces {
            for k in 0..3 {
                let (a, b) = side(f, k);
                start[a.min(b) as usize + 1] += 1;
            }
        }
        for v in 0..n_vertices {
            start[v + 1] += start[v];
        }
        let mut sides: Vec<(u64, u32)> = vec![(0, 0); 3 * faces.len()];
        let mut fill = start.clone();
        for (fi, f) in faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = side(f, k);
                let key = (u64::from(a.min(b)) << 32) | u64::from(a.max(b));
                let slot = &mut fill[a.min(b) as usize];
                sides[*slot] = (key, ((fi as u32) << 1) | u32::from(a > b));
                *slot += 1;
            }
        }
        for w in start.windows(2) {
            sides[w[0]..w[1]].sort_unstable();
        }
        debug_assert!(sides.windows(2).all(|w| w[0] < w[1]));
        let mut edges: Vec<[u32; 2]> = Vec::with_capacity(faces.len() * 3 / 2 + 3);
        let mut ef_ptr: Vec<u32> = Vec::with_capacity(faces.len() * 3 / 2 + 4);
        let mut ef: Vec<u32> = Vec::with_capacity(sides.len());
        let mut edge_dirs: Vec<[u32; 2]> = Vec::with_capacity(faces.len() * 3 / 2 + 3);
        ef_ptr.push(0);
        let mut i = 0;
        while i < sides.len() {
            let key = sides[i].0;
            let mut dirs = [0u32; 2];
            while i < sides.len() && sides[i].0 == key {
                ef.push(sides[i].1 >> 1);
                dirs[(sides[i].1 & 1) as usize] += 1;
                i += 1;
            }
            edges.push([(key >> 32) as u32, key as u32]);
            edge_dirs.push(dirs);
            ef_ptr.push(ef.len() as u32);
        }
        drop(sides);

        let mut deg = vec![0usize; n_vertices];
        for e in &edges {
            deg[e[0] as usize] += 1;
            deg[e[1] as usize] += 1;
        }
        let adj_ptr = prefix(&deg);
        let mut fill = adj_ptr.clone();
        let mut adj = vec![0u32; adj_ptr[n_vertices]];
        for e in &edges {
            adj[fill[e[0] as usize]] = e[1];
            fill[e[0] as usize] += 1;
            adj[fill[e[1] as usize]] = e[0];
            fill[e[1] as usize] += 1;
        }
        let mut fdeg = vec![0usize; n_vertices];
        for f in faces {
            for &v in f {
                fdeg[v as usize] += 1;
            }
        }
        let vf_ptr = prefix(&fdeg);
        let mut fill = vf_ptr.clone();
        let mut vf = vec![0u32; vf_ptr[n_vertices]];
        for (fi, f) in faces.iter().enumerate() {
            for &v in f {
                vf[fill[v as usize]] = fi as u32;
                fill[v as usize] += 1;
            }
        }
        let face_pairs = ef_ptr
            .windows(2)
            .map(|w| {
                let f = &ef[w[0] as usize..w[1] as usize];
                match f.len() {
                    1 => [f[0], NO_FACE],
                    2 => [f[0], f[1]],
                    _ => [NO_FACE, NO_FACE],
                }
            })
            .collect();
        Self {
            n_vertices,
            edges,
            ef_ptr,
            ef,
            edge_dirs,
            face_pairs,
            adj_ptr,
            adj,
            vf_ptr,
            vf,
        }
    }

    /// Unique undirected edges `(a, b)` with `a < b`, sorted, `(E, 2)`.
    pub fn edges(&self) -> &[[u32; 2]] {
        &self.edges
    }
    /// The faces on each edge, in face order (same order as [`edges`](Self::edges)).
    pub fn edge_faces(&self) -> impl ExactSizeIterator<Item = &[u32]> + '_ {
        self.ef_ptr
            .windows(2)
            .map(|w| &self.ef[w[0] as usize..w[1] as usize])
    }
    /// The faces on edge `e`, in face order.
    ///
    /// # Panics
    /// If `e` is not an edge index.
    pub fn faces_of_edge(&self, e: usize) -> &[u32] {
        &self.ef[self.ef_ptr[e] as usize..self.ef_ptr[e + 1] as usize]
    }
    /// The faces of each edge as a flat pair: `[f, NO_FACE]` on the boundary, `[NO_FACE,
    /// NO_FACE]` for a non-manifold edge (more than two faces).
    pub fn edge_face_pairs(&self) -> &[[u32; 2]] {
        &self.face_pairs
    }
    /// The neighbours of vertex `v`.
    pub fn neighbours(&self, v: usize) -> &[u32] {
        &self.adj[self.adj_ptr[v]..self.adj_ptr[v + 1]]
    }
    /// The faces around vertex `v`.
    pub fn vertex_faces(&self, v: usize) -> &[u32] {
        &self.vf[self.vf_ptr[v]..self.vf_ptr[v + 1]]
    }
    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.n_vertices
    }
    /// Whether every edge has exactly two faces.
    pub fn is_closed(&self) -> bool {
        self.edge_faces().all(|f| f.len() == 2)
    }
    /// Whether every edge shared by two faces is traversed once in each direction.
    pub fn is_consistently_oriented(&self) -> bool {
        self.edge_dirs
            .iter()
            .zip(self.edge_faces())
            .all(|(d, f)| f.len() != 2 || (d[0] == 1 && d[1] == 1))
    }
    /// Whether every edge has one or two faces (a manifold surface, possibly with boundary).
    pub fn is_edge_manifold(&self) -> bool {
        self.edge_faces().all(|f| f.len() <= 2)
    }
    /// Edges with exactly one face.
    pub fn boundary_edges(&self) -> Vec<[u32; 2]> {
        self.edges
            .iter()
            .zip(self.edge_faces())
            .filter(|(_, f)| f.len() == 1)
            .map(|(e, _)| *e)
            .collect()
    }
    /// Per-vertex flag: on a boundary edge.
    pub fn boundary_vertices(&self) -> Vec<bool> {
        let mut b = vec![false; self.n_vertices];
        for e in self.boundary_edges() {
            b[e[0] as usize] = true;
            b[e[1] as usize] = true;
        }
        b
    }
    /// The boundary as closed loops of vertex indices (each loop listed once, in the order of
    /// the boundary edges as the faces traverse them). Non-manifold boundary vertices (where
    /// several loops touch) are visited by each loop that passes through them.
    pub fn boundary_loops(&self, faces: &[[u32; 3]]) -> Vec<Vec<u32>> {
        // directed boundary edges as the single face traverses them
        let mut next: HashMap<u32, Vec<u32>> = HashMap::new();
        let mut count = 0usize;
        for (e, f) in self.edges.iter().zip(self.edge_faces()) {
            if f.len() != 1 {
                continue;
            }
            let face = faces[f[0] as usize];
            let (a, b) = (e[0], e[1]);
            let forward = (0..3).any(|k| face[k] == a && face[(k + 1) % 3] == b);
            let (s, t) = if forward { (a, b) } else { (b, a) };
            next.entry(s).or_default().push(t);
            count += 1;
        }
        let mut loops = Vec::new();
        let mut used = 0usize;
        let mut starts: Vec<u32> = next.keys().copied().collect();
        starts.sort_unstable();
        for s in starts {
            while next.get(&s).is_some_and(|v| !v.is_empty()) {
                let mut lp = vec![s];
                let mut cur = s;
                while let Some(t) = next.get_mut(&cur).and_then(|v| v.pop()) {
                    used += 1;
                    if t == s {
                        break;
                    }
                    lp.push(t);
                    cur = t;
                    if used > count {
                        break;
                    }
                }
                loops.push(lp);
            }
        }
        loops
    }
}

fn prefix(deg: &[usize]) -> Vec<usize> {
    let mut p = Vec::with_capacity(deg.len() + 1);
    p.push(0);
    let mut s = 0;
    for d in deg {
        s += d;
        p.push(s);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::super::test_meshes::{cube, sphere};
    use super::*;

    #[test]
    fn closed_meshes_have_no_boundary() {
        let c = cube([0.0; 3], [1.0; 3]);
        let t = c.topology();
        assert_eq!(t.edges().len(), 18);
        assert!(t.is_closed() && t.is_consistently_oriented());
        assert!(t.boundary_loops(c.faces()).is_empty());
        let s = sphere(1.0, 2);
        // Euler: V - E + F = 2
        let (v, e, f) = (
            s.vertices().len(),
            s.topology().edges().len(),
            s.faces().len(),
        );
        assert_eq!(v as i64 - e as i64 + f as i64, 2);
        for i in 0..v {
            assert!(s.topology().neighbours(i).len() >= 5);
        }
    }

    #[test]
    fn an_open_strip_has_one_loop() {
        // a 3 x 2 grid of quads, split into triangles
        let mut faces = Vec::new();
        for j in 0..2u32 {
            for i in 0..3u32 {
                let a = j * 4 + i;
                faces.push([a, a + 1, a + 5]);
                faces.push([a, a + 5, a + 4]);
            }
        }
        let t = Topology::new(12, &faces);
        assert!(!t.is_closed());
        assert!(t.is_consistently_oriented());
        let loops = t.boundary_loops(&faces);
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 10);
        let b = t.boundary_vertices();
        assert_eq!(b.iter().filter(|&&x| x).count(), 10);
        assert!(!b[5] && !b[6]);
    }
}
