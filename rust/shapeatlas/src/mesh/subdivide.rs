//! Loop subdivision (Loop 1987), with the usual boundary rules: body-model fitting (Mano et al.) raises the resolution
//! of the fitted template this way.

use super::{TriMesh, P3};
use crate::error::Result;
use std::collections::HashMap;

fn lerp_add(acc: &mut P3, p: P3, w: f64) {
    for d in 0..3 {
        acc[d] += w * p[d];
    }
}

impl TriMesh {
    /// One step of Loop subdivision: every face becomes four. The new vertices are the old
    /// ones (moved by the Loop rule), `0..V`, followed by one vertex per edge in the order of
    /// [`Topology::edges`](super::Topology::edges), so `V + E` vertices and `4 F` faces.
    /// Boundary (and non-manifold) edges get midpoints and boundary vertices the cubic B-spline
    /// rule `3/4 v + 1/8 (b₁ + b₂)`, so open surfaces keep their boundary curves.
    ///
    /// # Errors
    /// Never for a valid mesh (the result is validated like any mesh).
    pub fn loop_subdivide(&self) -> Result<TriMesh> {
        let t = &self.topology;
        let nv = self.vertices.len();
        let edges = t.edges();
        let index: HashMap<(u32, u32), usize> = edges
            .iter()
            .enumerate()
            .map(|(i, e)| ((e[0], e[1]), i))
            .collect();
        let edge_id = |a: u32, b: u32| index[&(a.min(b), a.max(b))];

        // edge points
        let mut new_v: Vec<P3> = Vec::with_capacity(nv + edges.len());
        new_v.resize(nv, [0.0; 3]);
        let mut crease = vec![false; nv];
        let mut crease_nb: Vec<Vec<u32>> = vec![Vec::new(); nv];
        for (e, faces) in edges.iter().zip(t.edge_faces()) {
            let (a, b) = (self.vertices[e[0] as usize], self.vertices[e[1] as usize]);
            let mut p = [0.0; 3];
            if faces.len() == 2 {
                lerp_add(&mut p, a, 3.0 / 8.0);
                lerp_add(&mut p, b, 3.0 / 8.0);
                for &f in faces {
                    let opp = self.faces[f as usize]
                        .iter()
                        .copied()
                        .find(|&v| v != e[0] && v != e[1])
                        .expect("a face has a vertex off each of its edges");
                    lerp_add(&mut p, self.vertices[opp as usize], 1.0 / 8.0);
                }
            } else {
                lerp_add(&mut p, a, 0.5);
                lerp_add(&mut p, b, 0.5);
                crease[e[0] as usize] = true;
                crease[e[1] as usize] = true;
                crease_nb[e[0] as usize].push(e[1]);
                crease_nb[e[1] as usize].push(e[0]);
            }
            new_v.push(p);
        }
        // vertex points
        for v in 0..nv {
            let p = self.vertices[v];
            let mut q = [0.0; 3];
            if crease[v] {
                if crease_nb[v].len() == 2 {
                    lerp_add(&mut q, p, 0.75);
                    for &b in &crease_nb[v] {
                        lerp_add(&mut q, self.vertices[b as usize], 0.125);
                    }
                } else {
                    q = p; // a corner: keep it
                }
            } else {
                let nb = t.neighbours(v);
                let n = nb.len();
                if n == 0 {
                    q = p;
                } else {
                    let c = 3.0 / 8.0 + 0.25 * (std::f64::consts::TAU / n as f64).cos();
                    let beta = (5.0 / 8.0 - c * c) / n as f64;
                    lerp_add(&mut q, p, 1.0 - n as f64 * beta);
                    for &b in nb {
                        lerp_add(&mut q, self.vertices[b as usize], beta);
                    }
                }
            }
            new_v[v] = q;
        }
        let mut faces = Vec::with_capacity(self.faces.len() * 4);
        for &[a, b, c] in self.faces.iter() {
            let ab = (nv + edge_id(a, b)) as u32;
            let bc = (nv + edge_id(b, c)) as u32;
            let ca = (nv + edge_id(c, a)) as u32;
            faces.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        TriMesh::from_vec(new_v, faces)
    }
}

#[cfg(test)]
mod tests {
    use super::super::norm;
    use super::super::test_meshes::{cube, sphere};

    #[test]
    fn subdivision_converges_to_a_smooth_closed_surface() {
        let s = sphere(1.0, 1);
        let s2 = s.loop_subdivide().unwrap().loop_subdivide().unwrap();
        assert_eq!(s2.faces().len(), s.faces().len() * 16);
        assert!(s2.is_watertight());
        // Loop shrinks a polyhedral sphere slightly but keeps it round
        let r: Vec<f64> = s2.vertices().iter().map(|v| norm(*v)).collect();
        let (lo, hi) = r
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(hi - lo < 0.02 && lo > 0.85, "{lo} {hi}");
        let c = cube([0.0; 3], [1.0; 3]).loop_subdivide().unwrap();
        assert_eq!(c.vertices().len(), 8 + 18);
        assert!(c.volume() > 0.0 && c.volume() < 1.0);
    }

    #[test]
    fn boundaries_stay_on_their_curve() {
        // a flat open strip: everything stays in the plane, boundary midpoints exactly
        let v = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 1.0, 0.0],
        ];
        let f = vec![[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]];
        let m = super::TriMesh::from_vec(v, f).unwrap();
        let s = m.loop_subdivide().unwrap();
        assert!(s.vertices().iter().all(|p| p[2] == 0.0));
        assert_eq!(s.topology().boundary_loops(s.faces()).len(), 1);
        // corner (0,0) has two boundary neighbours (1,0) and (0,1): 3/4 v + 1/8 (b1 + b2)
        let p = s.vertices()[0];
        assert!((p[0] - 0.125).abs() < 1e-12 && (p[1] - 0.125).abs() < 1e-12);
    }
}
