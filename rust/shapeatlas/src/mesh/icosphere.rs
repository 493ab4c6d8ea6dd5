//! The icosphere: a regular triangulation of a sphere.

use super::{norm, TriMesh, P3};

impl TriMesh {
    /// An icosphere of radius `r` centred at the origin: the icosahedron subdivided `level`
    /// times (each triangle into four) and projected on the sphere — `20 · 4^level` faces,
    /// consistently oriented outwards (as `trimesh.creation.icosphere`, whose vertex order it
    /// does not keep).
    ///
    /// # Panics
    /// If `r` is not finite and positive.
    pub fn icosphere(r: f64, level: usize) -> TriMesh {
        assert!(
            r.is_finite() && r > 0.0,
            "icosphere radius must be finite and positive"
        );
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let mut v: Vec<P3> = vec![
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ];
        let mut f: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..level {
            let mut mid = std::collections::HashMap::new();
            let mut nf = Vec::new();
            let mut midpoint = |a: u32, b: u32, v: &mut Vec<P3>| -> u32 {
                let key = (a.min(b), a.max(b));
                *mid.entry(key).or_insert_with(|| {
                    let (p, q) = (v[a as usize], v[b as usize]);
                    v.push([
                        (p[0] + q[0]) / 2.0,
                        (p[1] + q[1]) / 2.0,
                        (p[2] + q[2]) / 2.0,
                    ]);
                    (v.len() - 1) as u32
                })
            };
            for &[a, b, c] in &f {
                let ab = midpoint(a, b, &mut v);
                let bc = midpoint(b, c, &mut v);
                let ca = midpoint(c, a, &mut v);
                nf.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            f = nf;
        }
        for p in v.iter_mut() {
            let n = norm(*p);
            *p = [p[0] * r / n, p[1] * r / n, p[2] * r / n];
        }
        TriMesh::from_vec(v, f).expect("an icosphere is a valid mesh")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_a_closed_outward_sphere() {
        for level in 0..4 {
            let m = TriMesh::icosphere(2.5, level);
            assert_eq!(m.faces().len(), 20 * 4usize.pow(level as u32));
            assert!(m.topology().is_closed() && m.topology().is_consistently_oriented());
            for v in m.vertices() {
                assert!((norm(*v) - 2.5).abs() < 1e-12);
            }
            // signed volume: positive (outward normals), towards 4/3 π r³ as it is refined
            let vol: f64 = m
                .faces()
                .iter()
                .map(|f| {
                    let [a, b, c] = f.map(|i| m.vertices()[i as usize]);
                    super::super::dot(a, super::super::cross(b, c)) / 6.0
                })
                .sum();
            let sphere = 4.0 / 3.0 * std::f64::consts::PI * 2.5f64.powi(3);
            assert!(vol > 0.0 && vol < sphere);
            if level == 3 {
                assert!(vol > 0.98 * sphere, "{vol} vs {sphere}");
            }
        }
    }
}
