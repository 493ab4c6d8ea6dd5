//! Closest points on a deforming model surface, without rebuilding a BVH each iteration: the
//! nearest model vertex (a k-d tree, cheap to rebuild), then the closest point on the faces
//! around it (the vertex's one-ring). Exact whenever the closest surface point lies on a face
//! of the nearest vertex, which is the case for the well-shaped meshes of shape models.

use crate::mesh::P3;
use crate::spatial::KdTree;
use crate::vec3::{dot, sub};
use rayon::prelude::*;

/// The model's faces around each vertex, computed once per fit.
pub(super) struct OneRings {
    start: Vec<usize>,
    faces: Vec<u32>,
}

impl OneRings {
    pub fn new(n_vertices: usize, faces: &[[u32; 3]]) -> Self {
        let mut count = vec![0usize; n_vertices + 1];
        for f in faces {
            for &v in f {
                count[v as usize + 1] += 1;
            }
        }
        for i in 0..n_vertices {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut out = vec![0u32; count[n_vertices]];
        for (fi, f) in faces.iter().enumerate() {
            for &v in f {
                out[fill[v as usize]] = fi as u32;
                fill[v as usize] += 1;
            }
        }
        Self {
            start: count,
            faces: out,
        }
    }

    fn of(&self, v: usize) -> &[u32] {
        &self.faces[self.start[v]..self.start[v + 1]]
    }
}

/// A closest surface point: `(face, barycentric, distance)`.
pub(super) type SurfacePoint = (u32, [f64; 3], f64);

/// The closest point of each query on the surface `(vertices, faces)`.
///
/// `hints (queries.len(),)`: for each query, a vertex near its answer (the answer of the
/// previous iteration; `u32::MAX`: none, then the previous query's answer bounds the search),
/// overwritten with the nearest vertex found. Hints only bound the search: the answer is the
/// same without them.
///
/// # Panics
/// If `hints` and `queries` differ in length.
pub(super) fn closest_on_surface(
    vertices: &[P3],
    faces: &[[u32; 3]],
    rings: &OneRings,
    queries: &[P3],
    hints: &mut [u32],
) -> Vec<SurfacePoint> {
    assert_eq!(hints.len(), queries.len(), "one hint per query");
    let tree = KdTree::new(vertices.to_vec());
    let mut out: Vec<SurfacePoint> =
        vec![(u32::MAX, [1.0, 0.0, 0.0], f64::INFINITY); queries.len()];
    out.par_chunks_mut(QUERY_CHUNK)
        .zip(queries.par_chunks(QUERY_CHUNK))
        .zip(hints.par_chunks_mut(QUERY_CHUNK))
        .for_each(|((out, queries), hints)| {
            let mut previous = u32::MAX;
            for ((o, &q), h) in out.iter_mut().zip(queries).zip(hints.iter_mut()) {
                let hint = if *h == u32::MAX { previous } else { *h };
                let (v, _) = tree
                    .nearest_from(q, hint as usize)
                    .unwrap_or((0, f64::INFINITY));
                (*h, previous) = (v as u32, v as u32);
                let mut best: SurfacePoint = (u32::MAX, [1.0, 0.0, 0.0], f64::INFINITY);
                for &fi in rings.of(v) {
                    let f = faces[fi as usize];
                    let (b, d2) = closest_on_triangle(
                        q,
                        vertices[f[0] as usize],
                        vertices[f[1] as usize],
                        vertices[f[2] as usize],
                    );
                    if d2 < best.2 {
                        best = (fi, b, d2);
                    }
                }
                *o = (best.0, best.1, best.2.sqrt());
            }
        });
    out
}

/// Queries per parallel task of [`closest_on_surface`].
const QUERY_CHUNK: usize = 256;

/// Barycentric coordinates of the point of triangle `abc` closest to `p`, and the squared
/// distance (Ericson, *Real-Time Collision Detection*, 5.1.5).
pub(super) fn closest_on_triangle(p: P3, a: P3, b: P3, c: P3) -> ([f64; 3], f64) {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    let bary = if d1 <= 0.0 && d2 <= 0.0 {
        [1.0, 0.0, 0.0]
    } else {
        let bp = sub(p, b);
        let (d3, d4) = (dot(ab, bp), dot(ac, bp));
        if d3 >= 0.0 && d4 <= d3 {
            [0.0, 1.0, 0.0]
        } else {
            let vc = d1 * d4 - d3 * d2;
            if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
                let v = d1 / (d1 - d3);
                [1.0 - v, v, 0.0]
            } else {
                let cp = sub(p, c);
                let (d5, d6) = (dot(ab, cp), dot(ac, cp));
                if d6 >= 0.0 && d5 <= d6 {
                    [0.0, 0.0, 1.0]
                } else {
                    let vb = d5 * d2 - d1 * d6;
                    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
                        let w = d2 / (d2 - d6);
                        [1.0 - w, 0.0, w]
                    } else {
                        let va = d3 * d6 - d5 * d4;
                        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
                            let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
                            [0.0, 1.0 - w, w]
                        } else {
                            let den = 1.0 / (va + vb + vc);
                            let (v, w) = (vb * den, vc * den);
                            [1.0 - v - w, v, w]
                        }
                    }
                }
            }
        }
    };
    let x: P3 = std::array::from_fn(|d| bary[0] * a[d] + bary[1] * b[d] + bary[2] * c[d]);
    let r = sub(p, x);
    (bary, dot(r, r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Rng;

    #[test]
    fn triangle_closest_point_is_the_brute_force_minimum() {
        let mut rng = Rng::new(4);
        for _ in 0..200 {
            let pt = |r: &mut Rng| [r.normal(), r.normal(), r.normal()];
            let (a, b, c, p) = (pt(&mut rng), pt(&mut rng), pt(&mut rng), pt(&mut rng));
            let (_, d2) = closest_on_triangle(p, a, b, c);
            let mut best = f64::INFINITY;
            for i in 0..=200 {
                for j in 0..=(200 - i) {
                    let (u, v) = (i as f64 / 200.0, j as f64 / 200.0);
                    let x: P3 = std::array::from_fn(|d| (1.0 - u - v) * a[d] + u * b[d] + v * c[d]);
                    let r = sub(p, x);
                    best = best.min(dot(r, r));
                }
            }
            assert!(
                d2 <= best + 1e-12 && d2 >= best - 1e-3 * (1.0 + best),
                "{d2} vs {best}"
            );
        }
    }
}
