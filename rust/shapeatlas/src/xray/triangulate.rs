//! Triangulation: the world point whose distance to the back-projected rays of its pixels in
//! several calibrated views is least (2D landmarks clicked on two views → a 3D landmark).

use super::View;
use crate::error::{Error, Result};
use crate::mesh::P3;

/// The point minimizing the sum of squared distances to the rays through `pixels[i]` in
/// `views[i]` (`Σ (I − dᵢdᵢᵀ)` solved against `Σ (I − dᵢdᵢᵀ) sᵢ`).
///
/// # Errors
/// [`Error::TooFew`] for fewer than 2 views; [`Error::Shape`] when `pixels` and `views`
/// differ in length; [`Error::NonFinite`] for a non-finite pixel; [`Error::InvalidArgument`]
/// naming `views` when the rays are (nearly) parallel, or when the point lies behind a
/// source.
pub fn triangulate(views: &[&View], pixels: &[[f64; 2]]) -> Result<P3> {
    if views.len() < 2 {
        return Err(Error::TooFew {
            name: "views",
            min: 2,
            what: "views",
            got: views.len(),
        });
    }
    if pixels.len() != views.len() {
        return Err(Error::Shape {
            name: "pixels",
            expected: format!("({}, 2) (one pixel per view)", views.len()),
            got: format!("({}, 2)", pixels.len()),
        });
    }
    if let Some(i) = pixels.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::NonFinite {
            name: "pixels",
            row: i,
        });
    }
    let (a, b) = ray_normal_equations(views, pixels);
    let eig = a.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if !(lo > 1e-6 * hi) {
        return Err(Error::InvalidArgument {
            name: "views",
            expected: "views whose rays through the pixels intersect at an angle".into(),
            got: format!("(nearly) parallel rays (eigenvalues {lo:.2e} … {hi:.2e})"),
        });
    }
    let x = a.lu().solve(&b).ok_or_else(|| Error::InvalidArgument {
        name: "views",
        expected: "views whose rays through the pixels intersect at an angle".into(),
        got: "a singular system".into(),
    })?;
    let x = [x[0], x[1], x[2]];
    // rays from one source meet only at that source
    let scale = views
        .iter()
        .map(|v| crate::vec3::norm(v.source()))
        .fold(1.0, f64::max);
    if let Some(i) = views
        .iter()
        .position(|v| crate::vec3::norm(crate::vec3::sub(x, v.source())) <= 1e-6 * scale)
    {
        return Err(Error::InvalidArgument {
            name: "views",
            expected: "views whose rays through the pixels intersect at an angle".into(),
            got: format!("rays that meet at the source of view {i} (the same source twice?)"),
        });
    }
    if let Some(i) = views.iter().position(|v| v.project_point(x).1 <= 0.0) {
        return Err(Error::InvalidArgument {
            name: "pixels",
            expected: "pixels whose rays meet in front of every source".into(),
            got: format!("a point behind the source of view {i}"),
        });
    }
    Ok(x)
}

/// The normal equations `A x = b` of the point nearest (in the sum of squared distances) the
/// rays through `pixels[k]` in `views[k]`: `A = Σ (I − d dᵀ)`, `b = Σ (I − d dᵀ) s` over the
/// rays' unit directions `d` and sources `s` (`views` and `pixels` of one length, checked by
/// the callers).
pub(crate) fn ray_normal_equations(
    views: &[&View],
    pixels: &[[f64; 2]],
) -> (nalgebra::Matrix3<f64>, nalgebra::Vector3<f64>) {
    let mut a = nalgebra::Matrix3::<f64>::zeros();
    let mut b = nalgebra::Vector3::<f64>::zeros();
    for (v, px) in views.iter().zip(pixels) {
        let d = nalgebra::Vector3::from(v.ray_direction(*px));
        let s = nalgebra::Vector3::from(v.source());
        let m = nalgebra::Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * s;
    }
    (a, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_point_seen_in_two_views() {
        let k = [[1000.0, 0.0, 128.0], [0.0, 1000.0, 128.0], [0.0, 0.0, 1.0]];
        let a = View::from_intrinsics(
            k,
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [0.0, 0.0, 600.0],
            256,
            256,
        )
        .unwrap();
        let b = View::from_intrinsics(
            k,
            [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
            [0.0, 0.0, 600.0],
            256,
            256,
        )
        .unwrap();
        let x = [12.0, -7.0, 30.0];
        let px = [a.project_point(x).0, b.project_point(x).0];
        let y = triangulate(&[&a, &b], &px).unwrap();
        for i in 0..3 {
            assert!((x[i] - y[i]).abs() < 1e-9);
        }
        assert!(matches!(
            triangulate(&[&a, &a], &[px[0], px[0]]),
            Err(Error::InvalidArgument { name: "views", .. })
        ));
        assert!(matches!(
            triangulate(&[&a], &[px[0]]),
            Err(Error::TooFew { .. })
        ));
    }
}
