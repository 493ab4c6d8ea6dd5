//! Ray casts: the first hit of each ray, or every hit along it.

use super::{dot, norm, query_points, query_vectors, sub, TriMesh, P3};
use crate::error::{Error, Result};
use faer::MatRef;
use parry3d_f64::math::{Point, Vector};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::CompositeShapeRef;
use rayon::prelude::*;

/// Every hit of every ray: hits of ray `i` are `distance[offsets[i]..offsets[i + 1]]` (sorted
/// by distance) with their faces.
#[derive(Debug, Clone, PartialEq)]
pub struct RayHits {
    /// Start of each ray's hits, `(M + 1,)`.
    pub offsets: Vec<usize>,
    /// Distances along the (normalized) ray directions.
    pub distances: Vec<f64>,
    /// Faces hit.
    pub faces: Vec<u32>,
}

fn rays(
    origins: MatRef<'_, f64>,
    directions: MatRef<'_, f64>,
    max_distance: f64,
) -> Result<Vec<(P3, P3)>> {
    if !(max_distance >= 0.0) {
        return Err(Error::InvalidArgument {
            name: "max_distance",
            expected: "a non-negative distance (or infinity)".into(),
            got: format!("{max_distance}"),
        });
    }
    let o = query_points("origins", origins)?;
    let d = query_vectors("directions", directions)?;
    if d.len() != o.len() {
        return Err(Error::Shape {
            name: "directions",
            expected: format!("({}, 3)", o.len()),
            got: format!("({}, 3)", d.len()),
        });
    }
    o.into_iter()
        .zip(d)
        .enumerate()
        .map(|(i, (o, d))| {
            // scaled by the largest component first: a 1e300-long direction is a direction
            let m = d[0].abs().max(d[1].abs()).max(d[2].abs());
            let d = if m > 0.0 { d.map(|c| c / m) } else { d };
            let n = norm(d);
            if n > 0.0 {
                Ok((o, [d[0] / n, d[1] / n, d[2] / n]))
            } else {
                Err(Error::InvalidArgument {
                    name: "directions",
                    expected: "non-zero direction vectors".into(),
                    got: format!("a zero vector in row {i}"),
                })
            }
        })
        .collect()
}

/// Möller–Trumbore: distance along `d` (unit) to the triangle, if hit within `[0, max]`.
#[inline]
pub(crate) fn ray_triangle(o: P3, d: P3, a: P3, b: P3, c: P3, max: f64) -> Option<f64> {
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let p = super::cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, a);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = super::cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t >= 0.0 && t <= max).then_some(t)
}

impl TriMesh {
    /// The first hit of each ray: `(distance, face)` per ray, `f64::INFINITY` and `u32::MAX`
    /// for a miss. Directions need not be unit vectors; distances are Euclidean.
    ///
    /// * `origins`, `directions`: `(M, 3)`.
    /// * `max_distance`: hits farther than this are ignored.
    ///
    /// # Errors
    /// [`Error::Shape`], [`Error::NonFinite`], [`Error::InvalidArgument`] for a zero direction.
    pub fn ray_cast(
        &self,
        origins: MatRef<'_, f64>,
        directions: MatRef<'_, f64>,
        max_distance: f64,
    ) -> Result<(Vec<f64>, Vec<u32>)> {
        let r = rays(origins, directions, max_distance)?;
        let shape = CompositeShapeRef(self.parry());
        let hits: Vec<(f64, u32)> = r
            .par_iter()
            .with_min_len(64)
            .map(|(o, d)| {
                let ray = Ray::new(Point::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]));
                match shape.cast_local_ray_and_get_normal(&ray, max_distance, false) {
                    Some((face, hit)) => (hit.time_of_impact, face),
                    None => (f64::INFINITY, u32::MAX),
                }
            })
            .collect();
        Ok(hits.into_iter().unzip())
    }

    /// Every hit of each ray within `max_distance`, sorted by distance. A ray through an edge
    /// or vertex shared by several faces counts one hit there.
    ///
    /// # Errors
    /// As [`ray_cast`](Self::ray_cast).
    pub fn ray_cast_all(
        &self,
        origins: MatRef<'_, f64>,
        directions: MatRef<'_, f64>,
        max_distance: f64,
    ) -> Result<RayHits> {
        let r = rays(origins, directions, max_distance)?;
        let per_ray: Vec<Vec<(f64, u32)>> = r
            .par_iter()
            .with_min_len(16)
            .map(|(o, d)| {
                let ray = Ray::new(Point::new(o[0], o[1], o[2]), Vector::new(d[0], d[1], d[2]));
                let mut hits: Vec<(f64, u32)> = self
                    .parry()
                    .bvh()
                    .leaves(|node| node.cast_ray(&ray, max_distance) < f64::MAX)
                    .filter_map(|f| {
                        let [a, b, c] = self.faces[f as usize].map(|i| self.vertices[i as usize]);
                        ray_triangle(*o, *d, a, b, c, max_distance).map(|t| (t, f))
                    })
                    .collect();
                hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                // a ray through a shared edge or vertex crosses the surface once
                let mut kept: Vec<(f64, u32)> = Vec::with_capacity(hits.len());
                for h in hits {
                    if let Some(last) = kept.last() {
                        let close = (h.0 - last.0).abs() <= 1e-9 * (1.0 + h.0.abs());
                        let fa = self.faces[last.1 as usize];
                        let fb = self.faces[h.1 as usize];
                        if close && fa.iter().any(|v| fb.contains(v)) {
                            continue;
                        }
                    }
                    kept.push(h);
                }
                kept
            })
            .collect();
        let mut out = RayHits {
            offsets: vec![0],
            distances: Vec::new(),
            faces: Vec::new(),
        };
        for h in per_ray {
            for (t, f) in h {
                out.distances.push(t);
                out.faces.push(f);
            }
            out.offsets.push(out.distances.len());
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_meshes::cube;
    use super::*;

    #[test]
    fn rays_through_a_cube() {
        let c = cube([0.0; 3], [1.0; 3]);
        let o = [0.5, 0.5, -1.0, 0.3, 0.4, 0.5, 5.0, 5.0, 5.0];
        let d = [0.0, 0.0, 2.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let om = MatRef::from_row_major_slice(&o, 3, 3);
        let dm = MatRef::from_row_major_slice(&d, 3, 3);
        let (t, f) = c.ray_cast(om, dm, f64::INFINITY).unwrap();
        assert!((t[0] - 1.0).abs() < 1e-12);
        assert!((t[1] - 0.7).abs() < 1e-12);
        assert!(t[2].is_infinite() && f[2] == u32::MAX);
        let all = c.ray_cast_all(om, dm, f64::INFINITY).unwrap();
        assert_eq!(all.offsets, vec![0, 2, 3, 3]);
        assert!((all.distances[0] - 1.0).abs() < 1e-12 && (all.distances[1] - 2.0).abs() < 1e-12);
        let (t, _) = c.ray_cast(om, dm, 0.5).unwrap();
        assert!(t[0].is_infinite());
        let zero = [0.0; 9];
        assert!(c
            .ray_cast(om, MatRef::from_row_major_slice(&zero, 3, 3), 1.0)
            .is_err());
    }
}
