//! Vertex normals.

use super::{cross, dot, norm, sub, TriMesh, P3};

impl TriMesh {
    /// Unit vertex normals, the face normals around each vertex weighted by the face's angle
    /// at the vertex (Thürmer & Wüthrich 1998), `(V, 3)`. A vertex with no faces gets `(0,0,0)`.
    /// Computed on first use.
    pub fn vertex_normals(&self) -> &[P3] {
        self.vertex_normals
            .get_or_init(|| vertex_normals_of(&self.vertices, &self.faces))
    }
}

/// Angle-weighted unit vertex normals of any vertex positions over `faces` (degenerate faces
/// contribute nothing).
pub fn vertex_normals_of(vertices: &[P3], faces: &[[u32; 3]]) -> Vec<P3> {
    {
        let mut n = vec![[0.0; 3]; vertices.len()];
        for f in faces {
            let [a, b, c] = f.map(|i| vertices[i as usize]);
            let fnn = cross(sub(b, a), sub(c, a));
            let l = norm(fnn);
            if !(l > 0.0) {
                continue;
            }
            let fnorm = [fnn[0] / l, fnn[1] / l, fnn[2] / l];
            for k in 0..3 {
                let (a, b, c) = (
                    vertices[f[k] as usize],
                    vertices[f[(k + 1) % 3] as usize],
                    vertices[f[(k + 2) % 3] as usize],
                );
                let (u, v) = (sub(b, a), sub(c, a));
                let angle = norm(cross(u, v)).atan2(dot(u, v));
                let acc = &mut n[f[k] as usize];
                for d in 0..3 {
                    acc[d] += angle * fnorm[d];
                }
            }
        }
        for v in n.iter_mut() {
            let l = norm(*v);
            if l > 0.0 {
                *v = [v[0] / l, v[1] / l, v[2] / l];
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_meshes::sphere;

    #[test]
    fn sphere_normals_point_outwards() {
        let s = sphere(3.0, 3);
        for (v, n) in s.vertices().iter().zip(s.vertex_normals().iter().copied()) {
            let r = super::norm(*v);
            let cos = super::dot(*v, n) / r;
            assert!(cos > 0.999, "{cos}");
        }
    }
}
