//! Robust counting of the crossings of a surface by lines parallel to the z axis.
//!
//! A line `(x, y, ·)` crosses a triangle iff `(x, y)` is inside the triangle's projection on
//! the xy-plane. With edge functions computed canonically (the same bits for an edge whatever
//! triangle asks) and the top-left rule for points exactly on an edge or vertex, every point
//! of the plane is inside exactly one triangle of each sheet of a closed surface, so the
//! parity of the number of crossings above (or below) a point tells inside from outside —
//! also for lines that pass exactly through vertices and edges (as grid lines do through
//! meshes made by marching cubes on the same grid).

use super::P3;

/// `(b − a) × (p − a)` with `a, b` taken in a canonical (lexicographic) order, so that both
/// triangles of an edge compute bit-identical values up to the sign.
#[inline]
fn edge_fn(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let swap = (b[0], b[1]) < (a[0], a[1]);
    let (u, v) = if swap { (b, a) } else { (a, b) };
    let e = (v[0] - u[0]) * (p[1] - u[1]) - (v[1] - u[1]) * (p[0] - u[0]);
    if swap {
        -e
    } else {
        e
    }
}

/// The top-left rule for the edge `a → b` of a counter-clockwise triangle.
#[inline]
fn owns_boundary(a: [f64; 2], b: [f64; 2]) -> bool {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    dy < 0.0 || (dy == 0.0 && dx < 0.0)
}

/// A triangle projected on the xy-plane, counter-clockwise, with its z values.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Projected {
    p: [[f64; 2]; 3],
    z: [f64; 3],
    area2: f64,
    /// xy bounding box `(min, max)`
    pub lo: [f64; 2],
    pub hi: [f64; 2],
}

impl Projected {
    /// The projection of a triangle, or `None` when it is seen edge-on (zero projected area).
    pub(crate) fn new(t: [P3; 3]) -> Option<Self> {
        let mut p = t.map(|v| [v[0], v[1]]);
        let mut z = t.map(|v| v[2]);
        let mut area2 = edge_fn(p[0], p[1], p[2]);
        if area2 == 0.0 {
            return None;
        }
        if area2 < 0.0 {
            p.swap(1, 2);
            z.swap(1, 2);
            area2 = -area2;
        }
        let lo = [
            p[0][0].min(p[1][0]).min(p[2][0]),
            p[0][1].min(p[1][1]).min(p[2][1]),
        ];
        let hi = [
            p[0][0].max(p[1][0]).max(p[2][0]),
            p[0][1].max(p[1][1]).max(p[2][1]),
        ];
        Some(Self {
            p,
            z,
            area2,
            lo,
            hi,
        })
    }

    /// The z of the triangle above/below `q` if `q` is inside its projection (top-left rule).
    #[inline]
    pub(crate) fn crossing(&self, q: [f64; 2]) -> Option<f64> {
        let [a, b, c] = self.p;
        let w0 = edge_fn(b, c, q);
        let w1 = edge_fn(c, a, q);
        let w2 = edge_fn(a, b, q);
        let inside =
            |w: f64, u: [f64; 2], v: [f64; 2]| w > 0.0 || (w == 0.0 && owns_boundary(u, v));
        if inside(w0, b, c) && inside(w1, c, a) && inside(w2, a, b) {
            let s = w0 + w1 + w2;
            let s = if s > 0.0 { s } else { self.area2 };
            Some((w0 * self.z[0] + w1 * self.z[1] + w2 * self.z[2]) / s)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_edges_and_vertices_are_counted_once() {
        // a fan of 6 triangles around the origin in the plane z = 1; lattice points on the
        // edges and at the centre must be covered exactly once
        let n = 6;
        let ring: Vec<P3> = (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                [2.0 * a.cos(), 2.0 * a.sin(), 1.0]
            })
            .collect();
        let tris: Vec<Projected> = (0..n)
            .map(|k| Projected::new([[0.0, 0.0, 1.0], ring[k], ring[(k + 1) % n]]).unwrap())
            .collect();
        for q in [
            [0.0, 0.0],
            [1.0, 0.0],
            [-1.0, 0.0],
            [0.5, 0.0],
            [0.3, 0.2],
            [-0.7, -0.1],
        ] {
            let hits = tris.iter().filter_map(|t| t.crossing(q)).count();
            assert_eq!(hits, 1, "{q:?}");
        }
        // a square split along its diagonal, both orientations
        let sq = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 2.0],
            [0.0, 1.0, 1.0],
        ];
        let t1 = Projected::new([sq[0], sq[1], sq[2]]).unwrap();
        let t2 = Projected::new([sq[0], sq[3], sq[2]]).unwrap();
        let q = [0.5, 0.5];
        assert_eq!(
            t1.crossing(q).is_some() as u8 + t2.crossing(q).is_some() as u8,
            1
        );
        let z = t1.crossing(q).or(t2.crossing(q)).unwrap();
        assert!((z - 1.0).abs() < 1e-12);
        assert!(Projected::new([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 1.0]]).is_none());
    }
}
