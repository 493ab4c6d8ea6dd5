//! Closest points on the surface: point, distance, face and barycentric coordinates.

use super::{query_points, TriMesh, P3};
use crate::error::Result;
use faer::MatRef;
use parry3d_f64::math::Point;
use parry3d_f64::query::PointQueryWithLocation;
use rayon::prelude::*;

/// Result of [`TriMesh::closest_points`], one entry per query point.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosestPoints {
    /// Closest surface points, `(M, 3)`.
    pub points: Vec<P3>,
    /// Euclidean distances, `(M,)`.
    pub distances: Vec<f64>,
    /// Index of the face the closest point lies on, `(M,)`.
    pub faces: Vec<u32>,
    /// Barycentric coordinates of the closest point in that face (sum 1), `(M, 3)`.
    pub barycentric: Vec<P3>,
}

impl TriMesh {
    /// The closest point on the surface to each of `points (M, 3)`.
    ///
    /// # Errors
    /// [`crate::Error::Shape`] if `points` is not `(M, 3)`, [`crate::Error::NonFinite`].
    pub fn closest_points(&self, points: MatRef<'_, f64>) -> Result<ClosestPoints> {
        let q = query_points("points", points)?;
        Ok(self.closest_points_of(&q))
    }

    /// As [`closest_points`](Self::closest_points), for points already validated.
    pub(crate) fn closest_points_of(&self, q: &[P3]) -> ClosestPoints {
        let res = in_morton_order(q, |i| self.closest_point(q[i]));
        let mut out = ClosestPoints {
            points: Vec::with_capacity(q.len()),
            distances: Vec::with_capacity(q.len()),
            faces: Vec::with_capacity(q.len()),
            barycentric: Vec::with_capacity(q.len()),
        };
        for (c, d, f, b) in res {
            out.points.push(c);
            out.distances.push(d);
            out.faces.push(f);
            out.barycentric.push(b);
        }
        out
    }

    /// The closest point on the surface to each of `q` that lies within `max_distance` of
    /// it (`None` beyond), as `(point, distance, face, barycentric)`. `hints` holds a face per
    /// query (or nothing): one near the query, such as its previous match in an iterative
    /// fit. Its distance bounds the search from the start, so the BVH walk prunes sooner;
    /// the answer is the same closest point.
    pub(crate) fn closest_points_within(
        &self,
        q: &[P3],
        max_distance: f64,
        hints: &[u32],
    ) -> Vec<Option<(P3, f64, u32, P3)>> {
        in_morton_order(q, |i| {
            self.closest_point_within(q[i], max_distance, hints.get(i).copied())
        })
    }

    /// [`closest_point`](Self::closest_point) within `max_distance`, the search bounded by
    /// the distance to the face `hint` where one is given.
    fn closest_point_within(
        &self,
        p: P3,
        max_distance: f64,
        hint: Option<u32>,
    ) -> Option<(P3, f64, u32, P3)> {
        use parry3d_f64::query::PointQuery;
        let pt = Point::new(p[0], p[1], p[2]);
        let mut bound = max_distance;
        if let Some(f) = hint.filter(|&f| (f as usize) < self.faces.len()) {
            let [a, b, c] = self.faces[f as usize].map(|v| {
                let v = self.vertices[v as usize];
                Point::new(v[0], v[1], v[2])
            });
            let d = parry3d_f64::shape::Triangle::new(a, b, c).distance_to_local_point(&pt, false);
            // a hair above the face's own distance, so the search finds it (or a nearer one)
            bound = bound.min(d * (1.0 + 1e-9) + 1e-300);
        }
        let mesh = self.parry();
        let found = mesh
            .project_local_point_and_get_location_with_max_dist(&pt, false, bound)
            .or_else(|| {
                (bound < max_distance)
                    .then(|| {
                        mesh.project_local_point_and_get_location_with_max_dist(
                            &pt,
                            false,
                            max_distance,
                        )
                    })
                    .flatten()
            })?;
        let (proj, (face, loc)) = found;
        let c = [proj.point.x, proj.point.y, proj.point.z];
        // (interior of a solid, not used with solid = false: the projection's coordinates)
        let bary = loc
            .barycentric_coordinates()
            .unwrap_or_else(|| barycentric_of(self, face, c));
        let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        Some((c, d, face, bary))
    }

    /// Closest point, distance, face, barycentric coordinates of one point.
    #[inline]
    pub(crate) fn closest_point(&self, p: P3) -> (P3, f64, u32, P3) {
        // (parry's unbounded search is its bounded one at `f64::MAX`)
        self.closest_point_within(p, f64::MAX, None)
            .expect("a mesh has a face within f64::MAX of a finite point")
    }
}

/// `f(i)` for each query `i` of `q` (in parallel), evaluated in the Morton order of the
/// queries (neighbouring queries walk the same BVH nodes) and returned in their own order.
fn in_morton_order<T: Send + Clone>(q: &[P3], f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let order = morton_order(q);
    let sorted: Vec<T> = order
        .par_iter()
        .with_min_len(64)
        .map(|&i| f(i as usize))
        .collect();
    let mut res: Vec<Option<T>> = vec![None; q.len()];
    for (k, &i) in order.iter().enumerate() {
        res[i as usize] = Some(sorted[k].clone());
    }
    res.into_iter()
        .map(|r| r.expect("each query once"))
        .collect()
}

/// Indices of `q` sorted along a Morton (Z-order) curve of their bounding box.
pub(crate) fn morton_order(q: &[P3]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in q {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    let spread = |v: u64| -> u64 {
        let mut x = v & 0x1f_ffff;
        x = (x | (x << 32)) & 0x1f00000000ffff;
        x = (x | (x << 16)) & 0x1f0000ff0000ff;
        x = (x | (x << 8)) & 0x100f00f00f00f00f;
        x = (x | (x << 4)) & 0x10c30c30c30c30c3;
        (x | (x << 2)) & 0x1249249249249249
    };
    let mut keyed: Vec<(u64, u32)> = q
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let mut code = 0u64;
            for d in 0..3 {
                let ext = hi[d] - lo[d];
                let t = if ext > 0.0 { (p[d] - lo[d]) / ext } else { 0.0 };
                code |= spread((t * 2_097_151.0) as u64) << d;
            }
            (code, i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Barycentric coordinates of a point `c` of face `f` (least squares in the face plane).
pub(crate) fn barycentric_of(mesh: &TriMesh, f: u32, c: P3) -> P3 {
    use super::{dot, sub};
    let [a, b, cc] = mesh.faces[f as usize].map(|i| mesh.vertices[i as usize]);
    let (v0, v1, v2) = (sub(b, a), sub(cc, a), sub(c, a));
    let (d00, d01, d11) = (dot(v0, v0), dot(v0, v1), dot(v1, v1));
    let (d20, d21) = (dot(v2, v0), dot(v2, v1));
    let den = d00 * d11 - d01 * d01;
    let v = (d11 * d20 - d01 * d21) / den;
    let w = (d00 * d21 - d01 * d20) / den;
    [1.0 - v - w, v, w]
}

#[cfg(test)]
mod tests {
    use super::super::test_meshes::{cube, sphere};
    use super::*;

    #[test]
    fn closest_points_on_a_sphere_and_a_cube() {
        let s = sphere(2.0, 4);
        let q = [[3.0, 0.1, -0.2], [0.1, 0.2, 0.3], [-5.0, 4.0, 1.0]];
        let flat: Vec<f64> = q.iter().flatten().copied().collect();
        let r = s
            .closest_points(MatRef::from_row_major_slice(&flat, 3, 3))
            .unwrap();
        for (i, p) in q.iter().enumerate() {
            let n = super::super::norm(*p);
            // the polyhedral sphere is within 1% of the true one
            assert!((r.distances[i] - (n - 2.0).abs()).abs() < 0.02 * 2.0);
            // the point is the barycentric combination of its face
            let f = s.faces()[r.faces[i] as usize];
            let b = r.barycentric[i];
            assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            for d in 0..3 {
                let x: f64 = (0..3).map(|k| b[k] * s.vertices()[f[k] as usize][d]).sum();
                assert!((x - r.points[i][d]).abs() < 1e-9);
            }
        }
        let c = cube([0.0; 3], [1.0; 3]);
        let flat = [0.5, 0.5, 3.0, 0.2, 0.9, 0.5, 2.0, 2.0, 2.0];
        let r = c
            .closest_points(MatRef::from_row_major_slice(&flat, 3, 3))
            .unwrap();
        assert!((r.distances[0] - 2.0).abs() < 1e-12);
        assert!((r.distances[1] - 0.1).abs() < 1e-12);
        assert!((r.distances[2] - 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(r.points[2], [1.0, 1.0, 1.0]);
    }

    #[test]
    fn closest_points_within_a_distance_and_from_hints() {
        let s = sphere(2.0, 4);
        let mut rng = crate::random::Rng::new(7);
        // points from the centre to twice the radius, in every direction
        let q: Vec<P3> = (0..500)
            .map(|_| {
                let v = [0, 1, 2].map(|_| rng.normal());
                let r = 4.0 * rng.uniform() / super::super::norm(v);
                v.map(|c| c * r)
            })
            .collect();
        let all = s.closest_points_of(&q);
        let max = 0.5;
        let plain = s.closest_points_within(&q, max, &[]);
        // hints: the true faces, faces far away, and indices out of range
        let nf = s.faces().len() as u32;
        let near: Vec<u32> = all.faces.clone();
        let far: Vec<u32> = all.faces.iter().map(|f| (f + nf / 2) % nf).collect();
        let bad: Vec<u32> = vec![u32::MAX; q.len()];
        for hints in [&near[..], &far[..], &bad[..]] {
            let got = s.closest_points_within(&q, max, hints);
            for i in 0..q.len() {
                if all.distances[i] < max {
                    let (c, d, f, b) = got[i].expect("within the distance");
                    assert_eq!(d, all.distances[i]);
                    assert_eq!((c, f, b), (all.points[i], all.faces[i], all.barycentric[i]));
                } else {
                    assert!(got[i].is_none(), "{} beyond {max}", all.distances[i]);
                }
                assert_eq!(got[i], plain[i]);
            }
        }
        assert!(all.distances.iter().filter(|&&d| d < max).count() > 100);
        assert!(all.distances.iter().filter(|&&d| d >= max).count() > 100);
    }
}
