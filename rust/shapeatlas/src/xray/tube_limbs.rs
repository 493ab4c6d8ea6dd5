//! The limb lines of tubes (cylinders, truncated cones) seen from a point: at each station
//! along a tube's axis, the two points of its cross-section circle whose tangent planes pass
//! through the source — the silhouette generators of the femur initialization's neck and
//! shaft (seed 002 §IV, `shapeatlas.femur_primitives`).

use crate::error::{check_finite_rows, Error, Result};
use crate::mesh::P3;
use rayon::prelude::*;

/// Limb points of tubes (see [`tube_limbs`]): `(P, 2, T)` points, tube by tube, the left line
/// then the right, station by station; and the axis point of each.
#[derive(Clone, Debug, Default)]
pub struct TubeLimbs {
    /// `(P·2·T, 3)` the limb points.
    pub limbs: Vec<P3>,
    /// `(P·2·T, 3)` the axis point each limb point belongs to (inside the tube).
    pub axis: Vec<P3>,
}

/// The two limb lines of `P` tubes seen from `source`.
///
/// - `points (P, 3)`: a point on each tube's axis;
/// - `directions (P, 3)`: each axis's unit direction;
/// - `stations (P·T,)`: the signed distances along the axis, `T` per tube;
/// - `radii (P·T,)`: the tube's radius at each station.
///
/// At axis point `x`, with `w` the direction from `x` to the source orthogonal to the axis
/// (length `ρ`, unit `ŵ`) and `b = d × ŵ`, the limb points are
/// `x + r (cos α ŵ ± sin α b)` with `cos α = clamp(r / ρ, 0, 0.999)`: the tangent planes
/// through the source (for a cone, those of the cylinder of its local radius).
///
/// # Errors
/// [`Error::Shape`] when `directions` does not have one row per point, or `stations` and
/// `radii` do not have `P · samples` values; [`Error::TooFew`] for `samples == 0`;
/// [`Error::NonFinite`] for a NaN or infinite value (the row is the tube's).
pub fn tube_limbs(
    source: P3,
    points: &[P3],
    directions: &[P3],
    stations: &[f64],
    radii: &[f64],
    samples: usize,
) -> Result<TubeLimbs> {
    if samples == 0 {
        return Err(Error::TooFew {
            name: "samples",
            min: 1,
            what: "stations per tube",
            got: 0,
        });
    }
    let p = points.len();
    if directions.len() != p {
        return Err(Error::Shape {
            name: "directions",
            expected: format!("({p}, 3) (one per point)"),
            got: format!("({}, 3)", directions.len()),
        });
    }
    for (name, len) in [("stations", stations.len()), ("radii", radii.len())] {
        if len != p * samples {
            return Err(Error::Shape {
                name,
                expected: format!("({p}, {samples})"),
                got: format!("{len} values"),
            });
        }
    }
    // the first non-finite value of each argument, by its row (a tube)
    check_finite_rows("source", &source, 3)?;
    check_finite_rows("points", points.as_flattened(), 3)?;
    check_finite_rows("directions", directions.as_flattened(), 3)?;
    check_finite_rows("stations", stations, samples)?;
    check_finite_rows("radii", radii, samples)?;
    let t = samples;
    let mut limbs = vec![[0.0; 3]; 2 * p * t];
    let mut axis = vec![[0.0; 3]; 2 * p * t];
    limbs
        .par_chunks_mut(2 * t)
        .zip(axis.par_chunks_mut(2 * t))
        .enumerate()
        .for_each(|(i, (l, x))| {
            let (a, d) = (points[i], directions[i]);
            for k in 0..t {
                let (s, r) = (stations[i * t + k], radii[i * t + k]);
                let ax: P3 = std::array::from_fn(|j| a[j] + s * d[j]);
                let w0: P3 = std::array::from_fn(|j| source[j] - ax[j]);
                let along = w0[0] * d[0] + w0[1] * d[1] + w0[2] * d[2];
                let w: P3 = std::array::from_fn(|j| w0[j] - along * d[j]);
                let rho = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt().max(1e-9);
                let wu: P3 = std::array::from_fn(|j| w[j] / rho);
                let b = [
                    d[1] * wu[2] - d[2] * wu[1],
                    d[2] * wu[0] - d[0] * wu[2],
                    d[0] * wu[1] - d[1] * wu[0],
                ];
                let ca = (r / rho).clamp(0.0, 0.999);
                let sa = (1.0 - ca * ca).sqrt();
                l[k] = std::array::from_fn(|j| ax[j] + r * (ca * wu[j] + sa * b[j]));
                l[t + k] = std::array::from_fn(|j| ax[j] + r * (ca * wu[j] - sa * b[j]));
                x[k] = ax;
                x[t + k] = ax;
            }
        });
    Ok(TubeLimbs { limbs, axis })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dot(a: P3, b: P3) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    fn sub(a: P3, b: P3) -> P3 {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }

    #[test]
    fn limb_points_are_on_the_tube_and_their_tangent_planes_meet_the_source() {
        let s = [10.0, -700.0, 40.0];
        let d = {
            let v = [0.3, 0.2, -0.9];
            let n = dot(v, v).sqrt();
            [v[0] / n, v[1] / n, v[2] / n]
        };
        let a = [5.0, 2.0, -3.0];
        let stations = [-40.0, 0.0, 25.0];
        let radii = [12.0, 11.0, 9.5];
        let r = tube_limbs(s, &[a], &[d], &stations, &radii, 3).unwrap();
        assert_eq!(r.limbs.len(), 6);
        for side in 0..2 {
            for k in 0..3 {
                let (q, x) = (r.limbs[side * 3 + k], r.axis[side * 3 + k]);
                let rel = sub(q, x);
                // in the cross-section plane, at the radius
                assert!(dot(rel, d).abs() < 1e-9);
                assert!((dot(rel, rel).sqrt() - radii[k]).abs() < 1e-9);
                // the surface normal (rel) is orthogonal to the ray from the source
                let ray = sub(q, s);
                assert!(dot(rel, ray).abs() < 1e-6 * dot(ray, ray).sqrt() * radii[k]);
                // the axis point is the given station
                assert!(dot(sub(x, a), d) - stations[k] < 1e-9);
            }
        }
        // the two lines are on either side of the plane through the axis and the source
        let e = sub(r.limbs[0], r.limbs[3]);
        assert!(dot(e, e).sqrt() > 10.0);
    }

    #[test]
    fn shapes_are_checked() {
        let d = [[0.0, 0.0, 1.0]];
        let e = tube_limbs([0.0; 3], &[[0.0; 3]], &d, &[1.0, 2.0], &[1.0], 2).unwrap_err();
        assert!(e.to_string().contains("`radii`"), "{e}");
        let e = tube_limbs([0.0; 3], &[[0.0; 3]], &[], &[1.0], &[1.0], 1).unwrap_err();
        assert!(e.to_string().contains("`directions`"), "{e}");
        let e = tube_limbs([0.0; 3], &[[0.0; 3]], &d, &[], &[], 0).unwrap_err();
        assert!(e.to_string().contains("`samples`"), "{e}");
        let two = [[0.0; 3], [1.0, 0.0, f64::NAN]];
        let e = tube_limbs([0.0; 3], &two, &[d[0], d[0]], &[1.0; 2], &[1.0; 2], 1).unwrap_err();
        assert!(
            e.to_string().contains("`points`") && e.to_string().contains("row 1"),
            "{e}"
        );
        let e =
            tube_limbs([0.0; 3], &two[..1], &d, &[1.0, f64::INFINITY], &[1.0; 2], 2).unwrap_err();
        assert!(
            e.to_string().contains("`stations`") && e.to_string().contains("row 0"),
            "{e}"
        );
    }
}
