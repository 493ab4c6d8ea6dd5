//! Which points lie inside tubes (truncated cones): the femur initialization's test of a
//! primitive's limb samples against the other primitives (`shapeatlas.femur_primitives`: a
//! sample inside another part of the bone is not on the union's silhouette).

use crate::error::{check_finite_rows, Error, Result};
use crate::mesh::P3;
use rayon::prelude::*;

/// Whether each of `P · samples` points lies inside its tube (point `k` belongs to tube
/// `k / samples`).
///
/// - `points (P·samples, 3)`: the points, tube by tube;
/// - `starts (P, 3)`: the centre of each tube's first end;
/// - `directions (P, 3)`: each axis's unit direction, from the first end to the second;
/// - `lengths (P,)`: the distance between the two ends (≤ 0: an empty tube);
/// - `start_radii (P,)`, `end_radii (P,)`: the radius at either end, linear between;
/// - `margin`: added to the radius (negative: only points deeper inside than `-margin`).
///
/// With `t = (x − a)·d` and `ρ` the distance of `x` from the axis, `x` is inside when
/// `0 < t < length` and `ρ < r₀ + (r₁ − r₀)·t/length + margin`.
///
/// # Errors
/// [`Error::TooFew`] for `samples == 0`; [`Error::Shape`] when the arguments do not have one
/// row per tube or `points` does not have `P · samples` rows; [`Error::NonFinite`] for a NaN
/// or infinite value (the row is the point's or the tube's), also in `margin`.
#[allow(clippy::too_many_arguments)]
pub fn inside_tubes(
    points: &[P3],
    samples: usize,
    starts: &[P3],
    directions: &[P3],
    lengths: &[f64],
    start_radii: &[f64],
    end_radii: &[f64],
    margin: f64,
) -> Result<Vec<bool>> {
    if samples == 0 {
        return Err(Error::TooFew {
            name: "samples",
            min: 1,
            what: "points per tube",
            got: 0,
        });
    }
    let p = starts.len();
    if points.len() != p * samples {
        return Err(Error::Shape {
            name: "points",
            expected: format!("({}, 3) ({p} tubes × {samples})", p * samples),
            got: format!("({}, 3)", points.len()),
        });
    }
    if directions.len() != p {
        return Err(Error::Shape {
            name: "directions",
            expected: format!("({p}, 3) (one per tube)"),
            got: format!("({}, 3)", directions.len()),
        });
    }
    for (name, len) in [
        ("lengths", lengths.len()),
        ("start_radii", start_radii.len()),
        ("end_radii", end_radii.len()),
    ] {
        if len != p {
            return Err(Error::Shape {
                name,
                expected: format!("({p},) (one per tube)"),
                got: format!("({len},)"),
            });
        }
    }
    check_finite_rows("points", points.as_flattened(), 3)?;
    check_finite_rows("starts", starts.as_flattened(), 3)?;
    check_finite_rows("directions", directions.as_flattened(), 3)?;
    check_finite_rows("lengths", lengths, 1)?;
    check_finite_rows("start_radii", start_radii, 1)?;
    check_finite_rows("end_radii", end_radii, 1)?;
    check_finite_rows("margin", &[margin], 1)?;
    let mut out = vec![false; points.len()];
    out.par_chunks_mut(samples)
        .zip(points.par_chunks(samples))
        .enumerate()
        .with_min_len(64)
        .for_each(|(i, (o, x))| {
            let (a, d, len) = (starts[i], directions[i], lengths[i]);
            if !(len > 0.0) {
                return;
            }
            let (r0, dr) = (start_radii[i], end_radii[i] - start_radii[i]);
            for (o, x) in o.iter_mut().zip(x) {
                let rel = [x[0] - a[0], x[1] - a[1], x[2] - a[2]];
                let t = rel[0] * d[0] + rel[1] * d[1] + rel[2] * d[2];
                if !(t > 0.0 && t < len) {
                    continue;
                }
                let q = [rel[0] - t * d[0], rel[1] - t * d[1], rel[2] - t * d[2]];
                let radius = r0 + dr * (t / len) + margin;
                // ρ < radius without the square root (ρ² < radius², radius > 0)
                *o = radius > 0.0 && q[0] * q[0] + q[1] * q[1] + q[2] * q[2] < radius * radius;
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cone_contains_what_its_radius_says() {
        // a cone along z from the origin, radius 10 at z = 0 to 4 at z = 30
        let a = [[0.0, 0.0, 0.0]];
        let d = [[0.0, 0.0, 1.0]];
        let pts = [
            [9.0, 0.0, 0.1],  // inside near the base
            [0.0, 6.5, 15.0], // radius there 7: inside
            [0.0, 7.5, 15.0], // outside
            [0.0, 0.0, -0.1], // before the start
            [0.0, 0.0, 30.1], // after the end
            [4.5, 0.0, 29.9], // radius there ~4.02: outside
            [3.0, 3.0, 29.0], // ρ 4.24, radius 4.2: outside
            [2.0, 2.0, 29.0], // inside
        ];
        let inside = inside_tubes(&pts, 8, &a, &d, &[30.0], &[10.0], &[4.0], 0.0).unwrap();
        assert_eq!(
            inside,
            [true, true, false, false, false, false, false, true]
        );
        // a margin of -1 (deeper inside only) drops the first two, +1 admits the third
        let m = inside_tubes(&pts, 8, &a, &d, &[30.0], &[10.0], &[4.0], -1.0).unwrap();
        assert!(!m[0] && !m[1] && m[7]);
        let m = inside_tubes(&pts, 8, &a, &d, &[30.0], &[10.0], &[4.0], 1.0).unwrap();
        assert!(m[2] && m[6]);
        // an empty tube holds nothing; a margin deeper than the radius neither
        let m = inside_tubes(&pts, 8, &a, &d, &[0.0], &[10.0], &[4.0], 0.0).unwrap();
        assert!(m.iter().all(|&b| !b));
        let m = inside_tubes(&pts, 8, &a, &d, &[30.0], &[10.0], &[4.0], -20.0).unwrap();
        assert!(m.iter().all(|&b| !b));
    }

    #[test]
    fn points_are_grouped_by_tube() {
        // two tubes: the same point is inside the first and not the second
        let pts = [[0.0, 0.0, 5.0], [0.0, 0.0, 5.0]];
        let a = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]];
        let d = [[0.0, 0.0, 1.0]; 2];
        let r = inside_tubes(&pts, 1, &a, &d, &[10.0; 2], &[1.0; 2], &[1.0; 2], 0.0).unwrap();
        assert_eq!(r, [true, false]);
    }

    #[test]
    fn arguments_are_checked() {
        let (a, d) = ([[0.0; 3]], [[0.0, 0.0, 1.0]]);
        let x = [[0.0; 3]; 2];
        let e = inside_tubes(&x, 0, &a, &d, &[1.0], &[1.0], &[1.0], 0.0).unwrap_err();
        assert!(e.to_string().contains("`samples`"), "{e}");
        let e = inside_tubes(&x, 1, &a, &d, &[1.0], &[1.0], &[1.0], 0.0).unwrap_err();
        assert!(e.to_string().contains("`points`"), "{e}");
        let e = inside_tubes(&x, 2, &a, &[], &[1.0], &[1.0], &[1.0], 0.0).unwrap_err();
        assert!(e.to_string().contains("`directions`"), "{e}");
        let e = inside_tubes(&x, 2, &a, &d, &[1.0], &[], &[1.0], 0.0).unwrap_err();
        assert!(e.to_string().contains("`start_radii`"), "{e}");
        let bad = [[0.0; 3], [0.0, f64::NAN, 0.0]];
        let e = inside_tubes(&bad, 2, &a, &d, &[1.0], &[1.0], &[1.0], 0.0).unwrap_err();
        assert!(
            e.to_string().contains("`points`") && e.to_string().contains("row 1"),
            "{e}"
        );
        let e = inside_tubes(&x, 2, &a, &d, &[1.0], &[1.0], &[1.0], f64::NAN).unwrap_err();
        assert!(e.to_string().contains("`margin`"), "{e}");
    }
}
