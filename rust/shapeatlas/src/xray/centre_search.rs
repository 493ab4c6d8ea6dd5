//! A reconstruction's start moved onto the bone: in every view, the shift of the start's
//! projected mask that covers the most bone, and the 3D translation whose projections make
//! those shifts.
//!
//! The contour fit's first stage pulls each silhouette node to the nearest image edge. From
//! a start 10 mm away, the nearest edges of a vertebra are often the wrong ones (the body's
//! outline matched to the processes'), and the pose that follows them is turned and shifted
//! (BENCHMARKS.md, "The start centred on the bone"). The bone's region is found from much
//! farther: a translation of the mask changes how much of the bright bone it covers at every
//! pixel of its area, not only at its edges.

use super::{Polarity, View};
use crate::error::{Error, Result};
use crate::mesh::P3;

/// Width (pixels) of the band around the mask whose mean the mask's is compared with.
pub const BAND: usize = 6;

/// The integer shift `(du, dv)` (pixels, `du² + dv² ≤ radius²`) of the `(height, width)`
/// row-major `mask` that moves it onto the bone: the local maximum reached by steepest ascent
/// from no shift (over the 8 neighbouring shifts) of the contrast between the image's `pixels`
/// under the shifted mask and in a band [`BAND`] pixels wide around it (mean inside minus mean
/// in the band; the sign flipped for [`Polarity::DarkInside`]). Pixels shifted off the image
/// count as the image's mean.
///
/// A local maximum near no shift, not the largest within the radius: in a chest the brightest
/// region within reach may be another bone, and a band rather than the whole image as
/// reference, for the same reason. `[0, 0]` for an empty mask, [`Polarity::Any`] or a radius
/// under 1; a radius beyond the image's diagonal searches as far as the diagonal (the mask is
/// then off the image).
///
/// Each row's runs of mask (and band) pixels are summed from the image rows' prefix sums, so a
/// shift costs one subtraction per run.
///
/// # Panics
/// If `mask` or `pixels` is not `width · height` long.
pub fn best_mask_shift(
    mask: &[bool],
    pixels: &[f64],
    width: usize,
    height: usize,
    radius: f64,
    polarity: Polarity,
) -> [f64; 2] {
    assert_eq!(mask.len(), width * height, "mask is not width × height");
    assert_eq!(pixels.len(), width * height, "pixels is not width × height");
    let sign = match polarity {
        Polarity::BrightInside => 1.0,
        Polarity::DarkInside => -1.0,
        Polarity::Any => return [0.0, 0.0],
    };
    if !(radius >= 1.0) || width == 0 || height == 0 {
        return [0.0, 0.0];
    }
    let mean = pixels.iter().sum::<f64>() / pixels.len() as f64;
    // prefix[i][j] = Σ_{k < j} ±(pixel[i][k] − mean), one row of width + 1 per image row
    let stride = width + 1;
    let mut prefix = vec![0.0; stride * height];
    for i in 0..height {
        let row = &pixels[i * width..(i + 1) * width];
        let out = &mut prefix[i * stride..(i + 1) * stride];
        for j in 0..width {
            out[j + 1] = out[j] + sign * (row[j] - mean);
        }
    }
    let inside = runs(mask, width, height);
    if inside.is_empty() {
        return [0.0, 0.0];
    }
    let grown = dilate(mask, width, height, BAND);
    let band_mask: Vec<bool> = grown.iter().zip(mask).map(|(&g, &m)| g && !m).collect();
    let band = runs(&band_mask, width, height);
    let count = |r: &[(usize, usize, usize)]| r.iter().map(|&(_, a, b)| b - a).sum::<usize>();
    let (n_in, n_band) = (count(&inside) as f64, count(&band).max(1) as f64);
    let (w, h) = (width as i64, height as i64);
    let sum = |r: &[(usize, usize, usize)], du: i64, dv: i64| -> f64 {
        let mut s = 0.0;
        for &(i, j0, j1) in r {
            let ii = i as i64 + dv;
            if ii < 0 || ii >= h {
                continue;
            }
            let a = (j0 as i64 + du).clamp(0, w) as usize;
            let b = (j1 as i64 + du).clamp(0, w) as usize;
            let row = &prefix[ii as usize * stride..];
            s += row[b] - row[a];
        }
        s
    };
    let score = |du: i64, dv: i64| sum(&inside, du, dv) / n_in - sum(&band, du, dv) / n_band;
    // no farther than the diagonal (a huge radius would overflow the shifts)
    let radius = radius.min((width as f64).hypot(height as f64) + 1.0);
    // the shifts scored so far (the ascent visits a few hundred of the disc's shifts)
    let mut seen: std::collections::HashMap<(i64, i64), f64> = std::collections::HashMap::new();
    let mut at = |du: i64, dv: i64| -> Option<f64> {
        if ((du * du + dv * dv) as f64) > radius * radius {
            return None;
        }
        Some(*seen.entry((du, dv)).or_insert_with(|| score(du, dv)))
    };
    let (mut du, mut dv) = (0i64, 0i64);
    let mut here = at(0, 0).unwrap_or(f64::NEG_INFINITY);
    loop {
        let mut next = None;
        for (a, b) in [
            (-1, -1),
            (0, -1),
            (1, -1),
            (-1, 0),
            (1, 0),
            (-1, 1),
            (0, 1),
            (1, 1),
        ] {
            if let Some(s) = at(du + a, dv + b) {
                if s > here && next.is_none_or(|(t, _, _)| s > t) {
                    next = Some((s, du + a, dv + b));
                }
            }
        }
        match next {
            Some((s, a, b)) => (here, du, dv) = (s, a, b),
            None => break,
        }
    }
    [du as f64, dv as f64]
}

/// Each row's runs of `true` (row, first column, one past the last).
fn runs(mask: &[bool], width: usize, height: usize) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::new();
    for i in 0..height {
        let row = &mask[i * width..(i + 1) * width];
        let mut j = 0;
        while j < width {
            if row[j] {
                let j0 = j;
                while j < width && row[j] {
                    j += 1;
                }
                out.push((i, j0, j));
            } else {
                j += 1;
            }
        }
    }
    out
}

/// `mask` grown by `b` pixels in every direction (a square of side `2b + 1`).
fn dilate(mask: &[bool], width: usize, height: usize, b: usize) -> Vec<bool> {
    let mut rows = vec![false; mask.len()];
    for i in 0..height {
        for j in 0..width {
            if mask[i * width + j] {
                let (a, c) = (j.saturating_sub(b), (j + b).min(width - 1));
                rows[i * width + a..=i * width + c].fill(true);
            }
        }
    }
    let mut out = vec![false; mask.len()];
    for i in 0..height {
        for j in 0..width {
            if rows[i * width + j] {
                for ii in i.saturating_sub(b)..=(i + b).min(height - 1) {
                    out[ii * width + j] = true;
                }
            }
        }
    }
    out
}

/// The point whose projection in every view is `pixels[k]` (least squares over the rays), held
/// near `point` where the rays leave it free (one view: the point of the ray nearest
/// `point`).
///
/// # Errors
/// [`Error::InvalidArgument`] when `views` and `pixels` differ in length or are empty;
/// [`Error::Numerical`] when the rays' normal equations cannot be solved.
pub fn move_to_pixels(views: &[&View], pixels: &[[f64; 2]], point: P3) -> Result<P3> {
    if views.is_empty() || views.len() != pixels.len() {
        return Err(Error::InvalidArgument {
            name: "pixels",
            expected: "one pixel per view, at least one view".into(),
            got: format!("{} pixels for {} views", pixels.len(), views.len()),
        });
    }
    // Σ_k (I − r rᵀ) (x − s_k) + ε (x − point) = 0
    let eps = 1e-6 * views.len() as f64;
    let (a, b) = super::triangulate::ray_normal_equations(views, pixels);
    let a = a + nalgebra::Matrix3::identity() * eps;
    let b = b + nalgebra::Vector3::from(point) * eps;
    a.lu()
        .solve(&b)
        .filter(|x| x.iter().all(|v| v.is_finite()))
        .map(|x| [x[0], x[1], x[2]])
        .ok_or_else(|| Error::Numerical {
            what: "move_to_pixels",
            detail: "the rays' normal equations are singular".into(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bright disc of radius 10 at (cx, cy) on a dark image, with a ramp across it.
    fn disc_image(w: usize, h: usize, cx: f64, cy: f64) -> Vec<f64> {
        (0..h)
            .flat_map(|i| (0..w).map(move |j| (i, j)))
            .map(|(i, j)| {
                let d = ((j as f64 - cx).powi(2) + (i as f64 - cy).powi(2)).sqrt();
                0.01 * j as f64 + if d <= 10.0 { 5.0 } else { 1.0 }
            })
            .collect()
    }

    fn disc_mask(w: usize, h: usize, cx: f64, cy: f64) -> Vec<bool> {
        (0..h)
            .flat_map(|i| (0..w).map(move |j| (i, j)))
            .map(|(i, j)| ((j as f64 - cx).powi(2) + (i as f64 - cy).powi(2)).sqrt() <= 10.0)
            .collect()
    }

    #[test]
    fn the_mask_moves_onto_the_bright_region() {
        let (w, h) = (80, 60);
        let image = disc_image(w, h, 45.0, 25.0);
        let mask = disc_mask(w, h, 30.0, 33.0);
        let d = best_mask_shift(&mask, &image, w, h, 25.0, Polarity::BrightInside);
        assert_eq!(d, [15.0, -8.0]);
        // dark bone: the inverted image gives the same shift
        let inverted: Vec<f64> = image.iter().map(|x| -x).collect();
        let d = best_mask_shift(&mask, &inverted, w, h, 25.0, Polarity::DarkInside);
        assert_eq!(d, [15.0, -8.0]);
        // a radius far beyond the image searches to its diagonal: the same ascent
        for huge in [1e4, 1e300, f64::INFINITY] {
            let d = best_mask_shift(&mask, &image, w, h, huge, Polarity::BrightInside);
            assert_eq!(d, [15.0, -8.0], "radius {huge}");
        }
    }

    #[test]
    fn the_shift_is_a_local_maximum_of_the_contrast_by_brute_force() {
        let (w, h) = (60, 50);
        // two bright discs: the mask starts nearer the dimmer one, and climbs to it
        let image: Vec<f64> = (0..h)
            .flat_map(|i| (0..w).map(move |j| (i as f64, j as f64)))
            .map(|(i, j)| {
                let a = ((j - 20.0).powi(2) + (i - 25.0).powi(2)).sqrt() <= 8.0;
                let b = ((j - 45.0).powi(2) + (i - 25.0).powi(2)).sqrt() <= 8.0;
                1.0 + 2.0 * f64::from(u8::from(a)) + 6.0 * f64::from(u8::from(b))
            })
            .collect();
        let mask = disc_mask(w, h, 16.0, 22.0);
        let d = best_mask_shift(&mask, &image, w, h, 40.0, Polarity::BrightInside);
        assert!(
            (d[0] - 4.0).abs() <= 1.0 && (d[1] - 3.0).abs() <= 1.0,
            "{d:?}"
        );
        // the contrast there, by brute force, is no less than at any neighbouring shift
        let mean = image.iter().sum::<f64>() / image.len() as f64;
        let grown = dilate(&mask, w, h, BAND);
        let contrast = |du: i64, dv: i64| {
            let (mut si, mut ni, mut sb, mut nb) = (0.0, 0.0, 0.0, 0.0);
            for i in 0..h as i64 {
                for j in 0..w as i64 {
                    let k = (i * w as i64 + j) as usize;
                    let (ii, jj) = (i + dv, j + du);
                    let v = if (0..h as i64).contains(&ii) && (0..w as i64).contains(&jj) {
                        image[(ii * w as i64 + jj) as usize] - mean
                    } else {
                        0.0
                    };
                    if mask[k] {
                        si += v;
                        ni += 1.0;
                    } else if grown[k] {
                        sb += v;
                        nb += 1.0;
                    }
                }
            }
            si / ni - sb / nb
        };
        let (du, dv) = (d[0] as i64, d[1] as i64);
        let c = contrast(du, dv);
        for a in -1..=1 {
            for b in -1..=1 {
                assert!(contrast(du + a, dv + b) <= c + 1e-12);
            }
        }
        // a radius too small to reach it stops at its edge
        let d = best_mask_shift(&mask, &image, w, h, 2.0, Polarity::BrightInside);
        assert!(d[0] * d[0] + d[1] * d[1] <= 4.0 && d != [0.0, 0.0], "{d:?}");
    }

    #[test]
    fn nothing_to_move_gives_no_shift() {
        let (w, h) = (20, 10);
        let image = vec![1.0; w * h];
        let none = vec![false; w * h];
        assert_eq!(
            best_mask_shift(&none, &image, w, h, 5.0, Polarity::BrightInside),
            [0.0, 0.0]
        );
        let some = disc_mask(w, h, 10.0, 5.0);
        // a flat image: every shift ties, the smallest is kept
        assert_eq!(
            best_mask_shift(&some, &image, w, h, 5.0, Polarity::BrightInside),
            [0.0, 0.0]
        );
        assert_eq!(
            best_mask_shift(&some, &image, w, h, 0.0, Polarity::BrightInside),
            [0.0, 0.0]
        );
        assert_eq!(
            best_mask_shift(&some, &image, w, h, 5.0, Polarity::Any),
            [0.0, 0.0]
        );
    }

    /// A view from `source` along the third row of `r`, 700 from the origin.
    fn view(r: [[f64; 3]; 3]) -> View {
        let k = [[2000.0, 0.0, 127.5], [0.0, 2000.0, 127.5], [0.0, 0.0, 1.0]];
        View::from_intrinsics(k, r, [0.0, 0.0, 700.0], 256, 256).unwrap()
    }

    #[test]
    fn two_views_triangulate_and_one_view_keeps_the_depth() {
        let ap = view([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        let lat = view([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]);
        let x: P3 = [10.0, -5.0, 20.0];
        let start: P3 = [0.0, 3.0, -2.0];
        let px = [ap.project_point(x).0, lat.project_point(x).0];
        let got = move_to_pixels(&[&ap, &lat], &px, start).unwrap();
        for d in 0..3 {
            assert!((got[d] - x[d]).abs() < 1e-4, "{got:?} vs {x:?}");
        }
        // one view: on the ray through the pixel, at the point nearest the start
        let got = move_to_pixels(&[&ap], &px[..1], start).unwrap();
        assert!((ap.project_point(got).0[0] - px[0][0]).abs() < 1e-3);
        assert!((ap.project_point(got).0[1] - px[0][1]).abs() < 1e-3);
        let (s, r) = (ap.source(), ap.ray_direction(px[0]));
        let along: f64 = (0..3).map(|d| (start[d] - s[d]) * r[d]).sum();
        for d in 0..3 {
            assert!((got[d] - (s[d] + along * r[d])).abs() < 1e-4);
        }
        assert!(move_to_pixels(&[&ap, &lat], &px[..1], start).is_err());
    }
}
