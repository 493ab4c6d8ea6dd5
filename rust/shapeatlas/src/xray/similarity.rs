//! Image similarity measures for intensity-based 2D/3D registration.

use crate::error::{Error, Result};

fn check(name: &'static str, a: &[f64], b: &[f64], mask: Option<&[bool]>) -> Result<()> {
    if a.len() != b.len() {
        return Err(Error::Shape {
            name,
            expected: format!("{} values, as the first image", a.len()),
            got: format!("{} values", b.len()),
        });
    }
    if let Some(m) = mask {
        if m.len() != a.len() {
            return Err(Error::Shape {
                name: "mask",
                expected: format!("{} values, as the images", a.len()),
                got: format!("{} values", m.len()),
            });
        }
    }
    if a.is_empty() {
        return Err(Error::TooFew {
            name,
            min: 1,
            what: "pixels",
            got: 0,
        });
    }
    Ok(())
}

/// Normalized cross-correlation of two images (any shape, same length), over `mask` if
/// given and over the pixels finite in both: in `[-1, 1]`; 0 when either image is constant.
///
/// # Errors
/// [`Error::Shape`] on different sizes, [`Error::TooFew`] for empty images.
pub fn normalized_cross_correlation(a: &[f64], b: &[f64], mask: Option<&[bool]>) -> Result<f64> {
    check("b", a, b, mask)?;
    let sel = |i: usize| mask.is_none_or(|m| m[i]) && a[i].is_finite() && b[i].is_finite();
    let (mut sa, mut sb, mut n) = (0.0, 0.0, 0.0);
    for i in 0..a.len() {
        if sel(i) {
            sa += a[i];
            sb += b[i];
            n += 1.0;
        }
    }
    if n == 0.0 {
        return Ok(0.0);
    }
    let (ma, mb) = (sa / n, sb / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..a.len() {
        if sel(i) {
            let (x, y) = (a[i] - ma, b[i] - mb);
            sab += x * y;
            saa += x * x;
            sbb += y * y;
        }
    }
    Ok(if saa > 0.0 && sbb > 0.0 {
        sab / (saa * sbb).sqrt()
    } else {
        0.0
    })
}

/// Gradient correlation (Penney et al. 1998): the mean of the NCCs of the horizontal and of
/// the vertical central-difference gradients of two `(height, width)` images.
///
/// # Errors
/// As [`normalized_cross_correlation`], and [`Error::Shape`] if `width` does not divide the
/// length or an image is smaller than 3 × 3.
pub fn gradient_correlation(a: &[f64], b: &[f64], width: usize) -> Result<f64> {
    check("b", a, b, None)?;
    if width < 3 || !a.len().is_multiple_of(width) || a.len() / width < 3 {
        return Err(Error::Shape {
            name: "a",
            expected: "a 2D image of at least 3 × 3 pixels".into(),
            got: format!("{} values with width {width}", a.len()),
        });
    }
    let h = a.len() / width;
    let grad = |img: &[f64]| {
        let mut gx = Vec::with_capacity((h - 2) * (width - 2));
        let mut gy = Vec::with_capacity((h - 2) * (width - 2));
        for i in 1..h - 1 {
            for j in 1..width - 1 {
                gx.push(0.5 * (img[i * width + j + 1] - img[i * width + j - 1]));
                gy.push(0.5 * (img[(i + 1) * width + j] - img[(i - 1) * width + j]));
            }
        }
        (gx, gy)
    };
    let (ax, ay) = grad(a);
    let (bx, by) = grad(b);
    Ok(0.5
        * (normalized_cross_correlation(&ax, &bx, None)?
            + normalized_cross_correlation(&ay, &by, None)?))
}

/// Mutual information (nats) of two images from their joint histogram with `bins` equal
/// bins over each image's range.
///
/// # Errors
/// As [`normalized_cross_correlation`], and [`Error::InvalidArgument`] for fewer than 2 bins.
pub fn mutual_information(a: &[f64], b: &[f64], bins: usize, mask: Option<&[bool]>) -> Result<f64> {
    check("b", a, b, mask)?;
    if bins < 2 {
        return Err(Error::InvalidArgument {
            name: "bins",
            expected: "at least 2 bins".into(),
            got: bins.to_string(),
        });
    }
    let sel = |i: usize| mask.is_none_or(|m| m[i]);
    let range = |x: &[f64]| {
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        for i in 0..x.len() {
            if sel(i) && x[i].is_finite() {
                lo = lo.min(x[i]);
                hi = hi.max(x[i]);
            }
        }
        (lo, hi)
    };
    let (alo, ahi) = range(a);
    let (blo, bhi) = range(b);
    let bin = |v: f64, lo: f64, hi: f64| {
        if hi > lo {
            (((v - lo) / (hi - lo) * bins as f64) as usize).min(bins - 1)
        } else {
            0
        }
    };
    let mut joint = crate::error::try_vec(
        "bins",
        crate::error::checked_count("bins", bins, bins)?,
        0.0f64,
    )?;
    let mut n = 0.0;
    for i in 0..a.len() {
        if sel(i) && a[i].is_finite() && b[i].is_finite() {
            joint[bin(a[i], alo, ahi) * bins + bin(b[i], blo, bhi)] += 1.0;
            n += 1.0;
        }
    }
    if n == 0.0 {
        return Ok(0.0);
    }
    let mut pa = vec![0.0; bins];
    let mut pb = vec![0.0; bins];
    for x in 0..bins {
        for y in 0..bins {
            let p = joint[x * bins + y] / n;
            pa[x] += p;
            pb[y] += p;
        }
    }
    let mut mi = 0.0;
    for x in 0..bins {
        for y in 0..bins {
            let p = joint[x * bins + y] / n;
            if p > 0.0 {
                mi += p * (p / (pa[x] * pb[y])).ln();
            }
        }
    }
    Ok(mi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_on_known_images() {
        let a: Vec<f64> = (0..100)
            .map(|i| {
                let (r, c) = ((i / 10) as f64, (i % 10) as f64);
                (0.7 * c + 0.3 * r).sin() + 0.1 * r * c
            })
            .collect();
        let b: Vec<f64> = a.iter().map(|x| 3.0 * x - 2.0).collect();
        assert!((normalized_cross_correlation(&a, &b, None).unwrap() - 1.0).abs() < 1e-12);
        let c: Vec<f64> = a.iter().map(|x| -x).collect();
        assert!((normalized_cross_correlation(&a, &c, None).unwrap() + 1.0).abs() < 1e-12);
        assert!((gradient_correlation(&a, &b, 10).unwrap() - 1.0).abs() < 1e-12);
        let mi_self = mutual_information(&a, &a, 8, None).unwrap();
        let mi_b = mutual_information(&a, &b, 8, None).unwrap();
        assert!((mi_self - mi_b).abs() < 1e-12 && mi_self > 1.0);
        assert!(normalized_cross_correlation(&a, &b[..50], None).is_err());
    }
}
